"""M2, the Du-style lumped-mass baseline (RK4).

``method`` declares it (``METHOD``, ``solve``; the registry in :mod:`tetherlab.solvers` names it); the
other modules of this package are its own and no other method imports them.
"""
