"""M3's damped Newton iteration on the box equations of one time level (:mod:`tetherlab.solvers.boxfd`).

The Jacobian is banded (block-bidiagonal), built by forward differences with two-colour
grouping (:func:`_boxfd_kernels.banded_jacobian`) and factorised by LAPACK's banded LU
(``dgbtrf``). With ``reuse_jacobian`` the factorisation is kept across iterations and time
steps while the scaled Newton step contracts by at least 1/REUSE_CONTRACTION per iteration; it
is refreshed otherwise, on a failed line search, and whenever Δt, θ_t or the node count
change. Backtracking (Armijo) line search on the scaled residual; convergence when the scaled
Newton step is below ``newton_tol``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgbtrf as _dgbtrf
from scipy.linalg.lapack import dgbtrs as _dgbtrs

from tetherlab.solvers import SolverError
from tetherlab.solvers import _boxfd_kernels as K

if TYPE_CHECKING:
    from tetherlab.solvers.boxfd import _Problem

FloatArray = NDArray[np.float64]

_NAME = "boxfd"
#: a scaled residual this small counts as converged even if the line search stalls (round-off)
RESIDUAL_FLOOR = 1e-11
#: a reused Jacobian is refreshed when the scaled Newton step shrinks by less than this factor
REUSE_CONTRACTION = 0.3
#: Armijo constant of the line search: accept when ‖R‖² ≤ (1 − c λ) ‖R₀‖²
ARMIJO = 1e-4
#: Newton iterations allowed for the one-off static refinement (``max_newton`` is per time step)
STATIC_MAX_NEWTON = 30


def newton(
    pb: "_Problem",
    X0: FloatArray,
    args: tuple[Any, ...],
    *,
    static: bool,
    step: int,
    time: float,
) -> tuple[FloatArray, int, float]:
    """Damped Newton on the box equations of one time level.

    Parameters
    ----------
    pb : _Problem
    X0 : ndarray, shape (nn, nc)
        Starting iterate.
    args : tuple
        The arguments of :func:`_boxfd_kernels.residual` after X.
    static, step, time
        Which equations, and where (for the error messages).

    Returns
    -------
    X : ndarray, shape (nn, nc)
    iterations : int
    residual : float
        Final scaled residual norm (∞).

    Raises
    ------
    SolverError
        No convergence, singular Jacobian, failed line search or non-finite residual, with the
        step, the time and the residual norm.
    """
    prm = args[7]
    nn, nc = X0.shape
    xsc = pb.static_xsc() if static else pb.xsc
    xsc_full = np.tile(xsc, nn)
    kl, ku = pb.band
    tol = float(pb.opts["newton_tol"])
    cnt = pb.counts
    X = np.ascontiguousarray(X0, dtype=float).copy()
    R = K.residual(X, *args)
    cnt["residuals"] += 1
    what = "static box equations" if static else "box equations"
    if not np.all(np.isfinite(R)):
        raise SolverError(_NAME, f"non-finite residual of the {what} at the predictor", time=time, step=step)
    rnorm = float(np.max(np.abs(R)))
    max_it = max(STATIC_MAX_NEWTON, int(pb.opts["max_newton"])) if static else int(pb.opts["max_newton"])
    reuse = bool(pb.opts["reuse_jacobian"]) and not static
    key = (nn, float(prm[K.P_DT]), float(prm[K.P_THETA]))
    force_fresh = not reuse or pb.lu is None or pb.lu[0] != key
    prev_dnorm = math.inf
    dnorm = math.inf
    for it in range(1, max_it + 1):
        cnt["newton"] += 1
        fresh = force_fresh
        if fresh:
            ab = K.banded_jacobian(X, R, xsc, *args)
            cnt["jacobians"] += 1
            cnt["residuals"] += 2 * nc  # two-colour grouping
            lu, piv, info = _dgbtrf(np.vstack([np.zeros((kl, ab.shape[1])), ab]), kl, ku)
            if info != 0:
                raise SolverError(_NAME, f"singular Jacobian of the {what} at Newton iteration {it} (LAPACK info {info})",
                                  time=time, step=step, residual=rnorm)
            pb.lu = (key, lu, piv) if reuse else None
            force_fresh = not reuse
        elif it == 1:
            assert pb.lu is not None
            _, lu, piv = pb.lu
        dx, info = _dgbtrs(lu, kl, ku, -R, piv)
        if info != 0 or not np.all(np.isfinite(dx)):
            raise SolverError(_NAME, f"singular Jacobian of the {what} at Newton iteration {it}",
                              time=time, step=step, residual=rnorm)
        dX = dx.reshape(nn, nc)
        merit0 = float(R @ R)
        lam = 1.0
        accepted = False
        for _ in range(int(pb.opts["max_halvings"])):
            Xt = X + lam * dX
            Rt = K.residual(Xt, *args)
            cnt["residuals"] += 1
            mt = float(Rt @ Rt)
            if np.isfinite(mt) and mt <= (1.0 - ARMIJO * lam) * merit0:
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            if rnorm < RESIDUAL_FLOOR:
                cnt["floor"] += 1
                return X, it, rnorm
            if not fresh:  # a stale Jacobian: refresh it and try again
                force_fresh = True
                continue
            raise SolverError(_NAME, f"line search failed on the {what} at Newton iteration {it} "
                              f"(no decrease down to step {lam:.2e})", time=time, step=step, residual=rnorm)
        X, R = Xt, Rt
        rnorm = float(np.max(np.abs(R)))
        dnorm = float(np.max(np.abs(lam * dx / xsc_full)))
        if dnorm < tol:
            return X, it, rnorm
        if not fresh and (lam < 1.0 or dnorm > REUSE_CONTRACTION * prev_dnorm):
            force_fresh = True  # the reused Jacobian converges too slowly
        prev_dnorm = dnorm
    raise SolverError(_NAME, f"Newton iteration on the {what} did not converge in {max_it} iterations "
                      f"(last scaled step {dnorm:.3e}, tolerance {tol:.1e})", time=time, step=step, residual=rnorm)
