"""M3's damped Newton iteration on the box equations of one time level (:mod:`tetherlab.solvers.boxfd.method`).

The whole iteration is compiled (:func:`newton_kernel`): the Jacobian is banded
(block-bidiagonal), built by forward differences with two-colour grouping
(:func:`kernels.fd_jacobian`) and factorised by a banded LU with partial pivoting
(:func:`band_lu`, LAPACK's ``dgbtf2`` algorithm, the one ``dgbtrf`` uses at these bandwidths,
on the transposed band so that columns are contiguous).
With ``reuse_jacobian`` the factorisation is kept across iterations and time steps while the
scaled Newton step contracts by at least 1/REUSE_CONTRACTION per iteration; it is refreshed
otherwise, on a failed line search, and whenever Δt, θ_t or the node count change.
Backtracking (Armijo) line search on the scaled residual; convergence when the scaled Newton
step is below ``newton_tol``. :func:`newton` is the Python front: it keeps the factorisation
between calls and turns a failure code into a :class:`SolverError`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams
from tetherlab.solvers import SolverError
from tetherlab.solvers.boxfd import kernels as K
from tetherlab.vehicle import BodyParams

if TYPE_CHECKING:
    from tetherlab.solvers.boxfd.problem import Problem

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
#: outcome codes of :func:`newton_kernel`
OK, FLOOR, BAD_PREDICTOR, SINGULAR, SINGULAR_SOLVE, LINE_SEARCH, NO_CONVERGENCE = range(7)
#: indices of the counters array (int64) updated by :func:`newton_kernel`
C_JACOBIANS, C_RESIDUALS, C_NEWTON, C_FLOOR = range(4)


@numba.njit(cache=True)
def band_lu(ab: np.ndarray, kl: int, ku: int, piv: np.ndarray) -> int:
    """Banded LU with partial pivoting in place (LAPACK ``dgbtf2``, 0-based, column-major band).

    Parameters
    ----------
    ab : ndarray, shape (n, 2 kl + ku + 1)
        The transpose of LAPACK's band storage, so that a column of A is contiguous: A(i, j)
        at ``ab[j, kl + ku + i − j]`` on entry (entries 0..kl−1 of each row free for the
        fill-in); L and U in ``dgbtrf``'s layout (transposed) on return.
    kl, ku : int
        Sub- and super-diagonals.
    piv : ndarray of int64, shape (n,)
        Row interchanges (0-based), written.

    Returns
    -------
    int
        0, or 1 + the first column with a zero pivot (LAPACK's ``info``).
    """
    n = ab.shape[0]
    kv = ku + kl
    info = 0
    for j in range(ku + 1, min(kv, n)):
        for i in range(kv - j, kl):
            ab[j, i] = 0.0
    ju = 0
    for j in range(n):
        if j + kv < n:
            for i in range(kl):
                ab[j + kv, i] = 0.0
        km = min(kl, n - 1 - j)
        jp = 0
        best = abs(ab[j, kv])
        for i in range(1, km + 1):
            if abs(ab[j, kv + i]) > best:
                best = abs(ab[j, kv + i])
                jp = i
        piv[j] = jp + j
        if ab[j, kv + jp] != 0.0:
            ju = max(ju, min(j + ku + jp, n - 1))
            if jp != 0:
                for k in range(ju - j + 1):
                    tmp = ab[j + k, kv + jp - k]
                    ab[j + k, kv + jp - k] = ab[j + k, kv - k]
                    ab[j + k, kv - k] = tmp
            if km > 0:
                rp = 1.0 / ab[j, kv]
                for i in range(1, km + 1):
                    ab[j, kv + i] *= rp
                for q in range(1, ju - j + 1):
                    temp = -ab[j + q, kv - q]
                    if temp != 0.0:
                        for p in range(1, km + 1):
                            ab[j + q, kv + p - q] += ab[j, kv + p] * temp
        elif info == 0:
            info = j + 1
    return info


@numba.njit(cache=True)
def band_solve(ab: np.ndarray, kl: int, ku: int, piv: np.ndarray, b: np.ndarray) -> None:
    """Solve A x = b in place with the factors of :func:`band_lu` (LAPACK ``dgbtrs``, no transpose)."""
    n = ab.shape[0]
    kv = ku + kl
    if kl > 0:
        for j in range(n - 1):
            lm = min(kl, n - 1 - j)
            p = piv[j]
            if p != j:
                tmp = b[p]
                b[p] = b[j]
                b[j] = tmp
            bj = b[j]
            if bj != 0.0:
                for i in range(1, lm + 1):
                    b[j + i] -= ab[j, kv + i] * bj
    for j in range(n - 1, -1, -1):
        if b[j] != 0.0:
            b[j] = b[j] / ab[j, kv]
            temp = b[j]
            for i in range(j - 1, max(0, j - kv) - 1, -1):
                b[i] -= temp * ab[j, kv + i - j]


@numba.njit(cache=True)
def _norm_inf(R: np.ndarray) -> float:
    m = 0.0
    for k in range(R.shape[0]):
        a = abs(R[k])
        if a > m or a != a:
            m = a
    return m


@numba.njit(cache=True)
def _all_finite(a: np.ndarray) -> bool:
    for k in range(a.shape[0]):
        if not math.isfinite(a[k]):
            return False
    return True


@numba.njit(cache=True)
def _dot(a: np.ndarray) -> float:
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k] * a[k]
    return s


@numba.njit(cache=True)
def newton_kernel(
    X0: np.ndarray, xsc: np.ndarray, Xo: np.ndarray, ds_n: np.ndarray, ds_o: np.ndarray, cmove: np.ndarray,
    r_old: np.ndarray, lp: LoadParams, Pm: np.ndarray, prm: np.ndarray, vec: np.ndarray, flg: np.ndarray,
    rsc: np.ndarray, bp: BodyParams | None, fmark: bool | None, lu: np.ndarray, piv: np.ndarray, have_lu: bool,
    reuse: bool, tol: float, max_it: int, max_halvings: int, counts: np.ndarray,
) -> tuple:
    """Damped Newton on the box equations of one time level, compiled.

    Parameters
    ----------
    X0 : ndarray, shape (nn, nc)
        Starting iterate.
    xsc : ndarray, shape (nc,)
        Scales of the unknowns (convergence test and difference steps).
    Xo ... bp, fmark
        As :func:`kernels.residual`.
    lu : ndarray, shape (nn·nc, 2 kl + ku + 1); piv : ndarray of int64, shape (nn·nc,)
        The factorised Jacobian (kept between calls when ``reuse``); valid on entry when
        ``have_lu``, rewritten on every refresh.
    have_lu, reuse : bool
    tol : float
        Convergence: scaled Newton step ‖λ ΔX / x_sc‖∞ < tol.
    max_it, max_halvings : int
    counts : ndarray of int64, shape (4,)
        Jacobians, residual evaluations, Newton iterations, floor accepts (``C_*``), updated.

    Returns
    -------
    tuple (X, iterations, residual ∞-norm, last scaled step, last λ, code, factorised)
        ``code`` one of OK, FLOOR, BAD_PREDICTOR, SINGULAR, SINGULAR_SOLVE, LINE_SEARCH,
        NO_CONVERGENCE; ``factorised`` True when ``lu`` holds a valid factorisation on return.
    """
    flex = flg[K.F_FLEX] == 1
    nn, nc = X0.shape
    nb0 = 3 if flex else 6
    kl = nb0 + nc - 1
    ku = 2 * nc - 1 - nb0
    if flg[K.F_STATIC] == 1:
        fo = Xo
        Vo = Xo
    else:
        fo = K.node_frames(Xo, flex)
        Vo = K.frame_velocities(Xo, fo, flex)
    X = np.empty((nn, nc))
    for j in range(nn):
        for c in range(nc):
            X[j, c] = X0[j, c]
    R = K.residual_core(X, Xo, fo, Vo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
    counts[C_RESIDUALS] += 1
    rnorm = _norm_inf(R)
    if not _all_finite(R):
        return X, 0, rnorm, math.inf, 1.0, BAD_PREDICTOR, have_lu
    force_fresh = (not reuse) or (not have_lu)
    prev_dnorm = math.inf
    dnorm = math.inf
    lam = 1.0
    dx = np.empty(nn * nc)
    Xt = np.empty((nn, nc))
    for it in range(1, max_it + 1):
        counts[C_NEWTON] += 1
        fresh = force_fresh
        if fresh:
            K.fd_jacobian(lu, kl, X, R, xsc, Xo, fo, Vo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
            counts[C_JACOBIANS] += 1
            counts[C_RESIDUALS] += 2 * nc  # two-colour grouping
            have_lu = False
            if band_lu(lu, kl, ku, piv) != 0:
                return X, it, rnorm, dnorm, lam, SINGULAR, False
            have_lu = True
            force_fresh = not reuse
        for k in range(nn * nc):
            dx[k] = -R[k]
        band_solve(lu, kl, ku, piv, dx)
        if not _all_finite(dx):
            return X, it, rnorm, dnorm, lam, SINGULAR_SOLVE, have_lu
        merit0 = _dot(R)
        lam = 1.0
        accepted = False
        Rt = R
        for _ in range(max_halvings):
            for j in range(nn):
                for c in range(nc):
                    Xt[j, c] = X[j, c] + lam * dx[j * nc + c]
            Rt = K.residual_core(Xt, Xo, fo, Vo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
            counts[C_RESIDUALS] += 1
            mt = _dot(Rt)
            if math.isfinite(mt) and mt <= (1.0 - ARMIJO * lam) * merit0:
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            if rnorm < RESIDUAL_FLOOR:
                counts[C_FLOOR] += 1
                return X, it, rnorm, dnorm, lam, FLOOR, have_lu
            if not fresh:  # a stale Jacobian: refresh it and try again
                force_fresh = True
                continue
            return X, it, rnorm, dnorm, lam, LINE_SEARCH, have_lu
        for j in range(nn):
            for c in range(nc):
                X[j, c] = Xt[j, c]
        R = Rt
        rnorm = _norm_inf(R)
        dnorm = 0.0
        for j in range(nn):
            for c in range(nc):
                d = abs(lam * dx[j * nc + c] / xsc[c])
                if d > dnorm or d != d:
                    dnorm = d
        if dnorm < tol:
            return X, it, rnorm, dnorm, lam, OK, have_lu
        if not fresh and (lam < 1.0 or dnorm > REUSE_CONTRACTION * prev_dnorm):
            force_fresh = True  # the reused Jacobian converges too slowly
        prev_dnorm = dnorm
    return X, max_it, rnorm, dnorm, lam, NO_CONVERGENCE, have_lu


def newton(
    pb: "Problem",
    X0: FloatArray,
    args: tuple[Any, ...],
    *,
    static: bool,
    step: int,
    time: float,
) -> tuple[FloatArray, int, float]:
    """Damped Newton on the box equations of one time level (:func:`newton_kernel`).

    Parameters
    ----------
    pb : Problem
        Options, counters and the kept factorisation ``pb.lu`` = (key, factors, pivots).
    X0 : ndarray, shape (nn, nc)
        Starting iterate.
    args : tuple
        The arguments of :func:`kernels.residual` after X.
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
    kl, ku = pb.band
    reuse = bool(pb.opts["reuse_jacobian"]) and not static
    key = (nn, float(prm[K.P_DT]), float(prm[K.P_THETA]))
    if reuse and pb.lu is not None and pb.lu[0] == key:
        _, lu, piv = pb.lu
        have = True
    else:
        lu = np.zeros((nn * nc, 2 * kl + ku + 1))
        piv = np.zeros(nn * nc, dtype=np.int64)
        have = False
    max_it = max(STATIC_MAX_NEWTON, int(pb.opts["max_newton"])) if static else int(pb.opts["max_newton"])
    counts = np.zeros(4, dtype=np.int64)
    X, it, rnorm, dnorm, lam, code, have = newton_kernel(
        np.ascontiguousarray(X0, dtype=float), xsc, *args, lu, piv, have, reuse, float(pb.opts["newton_tol"]),
        max_it, int(pb.opts["max_halvings"]), counts)
    for name, c in (("jacobians", C_JACOBIANS), ("residuals", C_RESIDUALS), ("newton", C_NEWTON), ("floor", C_FLOOR)):
        pb.counts[name] += int(counts[c])
    pb.lu = (key, lu, piv) if reuse and have else None
    if code in (OK, FLOOR):
        return X, int(it), float(rnorm)
    what = "static box equations" if static else "box equations"
    msg = {
        BAD_PREDICTOR: f"non-finite residual of the {what} at the predictor",
        SINGULAR: f"singular Jacobian of the {what} at Newton iteration {it} (zero pivot)",
        SINGULAR_SOLVE: f"singular Jacobian of the {what} at Newton iteration {it}",
        LINE_SEARCH: f"line search failed on the {what} at Newton iteration {it} (no decrease down to step {lam:.2e})",
        NO_CONVERGENCE: f"Newton iteration on the {what} did not converge in {max_it} iterations "
                        f"(last scaled step {dnorm:.3e}, tolerance {float(pb.opts['newton_tol']):.1e})",
    }[code]
    t_min = float(np.min(X[:, 0]))
    if nc == 6 and t_min < 0.0:  # the flexible equations: no solution in compression
        msg += (f"; the last iterate has tension down to {t_min:.3g} N: the flexible equations carry no "
                "compression (a slack cable, e.g. paid out faster than its end recedes); the bending "
                "equations (like-for-like with EI, GJ > 0) can")
    raise SolverError(_NAME, msg, time=time, step=step, residual=None if code == BAD_PREDICTOR else float(rnorm))
