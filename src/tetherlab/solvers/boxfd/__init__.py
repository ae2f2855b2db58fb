"""M3, the Wang–Sun-style Ablow–Schechter box scheme (Newton).

``method`` declares it (``METHOD``, ``solve``; the registry in :mod:`tetherlab.solvers` names it); the
other modules of this package are its own and no other method imports them.
"""
