"""M1, the paper's method: BDF in time, shooting in arc length.

``method`` declares it (``METHOD``, ``solve``; the registry in :mod:`tetherlab.solvers` names it); the
other modules of this package are its own and no other method imports them.
"""
