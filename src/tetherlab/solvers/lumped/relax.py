"""Static start of the lumped-mass method (M2): the discrete equilibrium with the ends held.

Private to :mod:`.lumped`. The nodes arrive on the shared static state (the flexible one for
the flexible variant); :func:`relax` then solves the discrete statics F(r_free) = 0 at rest:

1. **Newton** on the free-node positions with the central-difference Jacobian assembled in
   compiled code (:func:`static_jacobian`), the no-compression switch off so
   that the residual is smooth (exact for a cable whose segments all end in tension). A step
   is halved until the force residual norm decreases; if that needs λ < 1/8, the search
   restarts and also accepts Deuflhard's natural monotonicity test,
   ‖J⁻¹F(x + λΔx)‖ ≤ (1 − λ/4)‖Δx‖. The second test is what lets a stiff flexible chain
   converge: its force norm is dominated by the axial springs, which grow quadratically with
   every transverse correction, so that a force-norm line search stalls at λ ≈ 1/64 (49
   iterations on paper_acceleration at N = 30, issue #10), whereas the correction norm is
   affine invariant (7 iterations).
2. **Dynamic relaxation** (kinetic damping: velocities zeroed at every kinetic-energy peak) with
   the switch back on, when Newton fails or leaves a segment in compression. It stops at the
   ``relax_tolerance`` or at its cap ``relax_time``; stopping at the cap is reported
   (``relax_capped``), and :func:`.lumped.solve` stores it as a warning in the Result.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams
from tetherlab.solvers import SolverError
from tetherlab.solvers.lumped import kernels as K
from tetherlab.solvers.lumped.model import LumpedModel
from tetherlab.solvers.lumped.settings import fixed_boundary


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
log = logging.getLogger(__name__)

NAME = "lumped"
#: s of pseudo-time between residual checks of the dynamic relaxation
RELAX_CHUNK = 0.25
#: a Newton correction below this fraction of a segment counts as converged (round-off floor of EA·ε)
NEWTON_STEP_FLOOR = 1e-11
#: largest node move of one Newton step, as a fraction of the cable length
NEWTON_MAX_MOVE = 0.05
#: Newton iterations before giving up (then dynamic relaxation)
NEWTON_MAX_ITER = 60
#: smallest damping factor of a Newton step
NEWTON_MIN_DAMPING = 1e-4
#: finite-difference step of the Jacobian, as a fraction of a segment
JACOBIAN_STEP = 1e-6


def free_slice(model: LumpedModel) -> slice:
    """Rows of the free nodes (the lower end too when it is free; never the winch)."""
    return slice(0 if model.ipar[K.I_FREE_BOTTOM] else 1, model.n - 1)


def static_force(model: LumpedModel, uc: FloatArray) -> FloatArray:
    """Total force on the free nodes at the current positions (velocities as they are), N; shape (3 m,)."""
    w = model._work
    K.nodal_forces(model.r, model.v, model.n, model.seg_len, 0.0, uc, model.lp, model.par, model.ipar,
                   model.t_top, model.t_bot, w)
    return w[0][free_slice(model)].ravel().copy()


def relax(model: LumpedModel) -> dict[str, Any]:
    """Relax the model's state to the static equilibrium of the discrete model with the ends held.

    Returns
    -------
    dict
        ``relax_method`` ("newton", "newton + dynamic relaxation" or "dynamic relaxation"),
        ``relax_iterations`` (Newton), ``relax_time_s`` (pseudo-time of the dynamic
        relaxation), ``relax_capped`` (it stopped at ``relax_time``), ``relax_residual``
        (largest nodal force over nodal weight in air), ``relax_converged``.

    Raises
    ------
    SolverError
        If the relaxed state is not finite.
    """
    sc = model.scenario
    s = model.settings
    uc = sc.environment.current.at(sc.t_start)
    info: dict[str, Any] = {"relax_method": "newton", "relax_time_s": 0.0, "relax_capped": False}
    r_save = model.r[: model.n].copy()
    ok, iters = newton(model, uc)
    info["relax_iterations"] = iters
    converged = ok
    eps = model.evaluate(uc)["seg_stretch"] / model.seg_len[: model.n - 1] - 1.0
    if not ok or (s.no_compression and np.any(eps < 0.0)):
        if not ok:
            model.r[: model.n] = r_save
        info["relax_method"] = "newton + dynamic relaxation" if ok else "dynamic relaxation"
        info["relax_time_s"], info["relax_capped"] = dynamic_relax(model, uc)
        converged = False
    residual = model.residual(uc)
    converged = converged or residual <= s.relax_tolerance
    model.v[: model.n] = 0.0
    if not np.isfinite(residual):
        raise SolverError("lumped", "relaxation produced a non-finite state", time=model.t, step=0)
    info["relax_residual"] = residual
    info["relax_converged"] = bool(converged)
    return info


def newton(model: LumpedModel, uc: FloatArray, max_iter: int = NEWTON_MAX_ITER) -> tuple[bool, int]:
    """Damped Newton on F(r_free) = 0 at rest (see the module docstring).

    Returns
    -------
    converged : bool
        The residual met ``relax_tolerance`` (or the correction reached the round-off floor).
    iterations : int
    """
    fs = free_slice(model)
    st = model.settings
    keep = int(model.ipar[K.I_NO_COMPRESSION])
    model.ipar[K.I_NO_COMPRESSION] = 0
    model.v[: model.n] = 0.0
    first = fs.start
    m = 3 * (fs.stop - fs.start)
    scale = np.repeat(np.maximum(model.evaluate(uc)["mass_axial"][fs] * max(model.lp.gravity, 1e-3), 1e-12), 3)
    h = JACOBIAN_STEP * st.l0
    f = np.empty(m)
    J = np.empty((m, m))
    ucf = np.ascontiguousarray(uc, dtype=float)
    length = float(np.sum(model.seg_len[: model.n - 1]))
    try:
        for it in range(max_iter + 1):
            static_jacobian(model.r, model.v, model.n, model.seg_len, ucf, model.lp, model.par, model.ipar,
                              model.t_top, model.t_bot, first, h, f, J, model._work)
            res = float(np.max(np.abs(f) / scale)) if m else 0.0
            if not math.isfinite(res):
                return False, it
            if res <= 0.1 * st.relax_tolerance:
                return True, it
            if it == max_iter:
                return res <= st.relax_tolerance, it
            x0 = model.r[fs].copy()
            try:
                dx = np.linalg.solve(J, -f)
            except np.linalg.LinAlgError:
                return False, it
            big = float(np.max(np.abs(dx)))
            if big < NEWTON_STEP_FLOOR * st.l0 and res <= 1e3 * st.relax_tolerance:
                # converged in position: the force residual is at its round-off floor (stiff EA)
                model.r[fs] = x0 + dx.reshape(-1, 3)
                return True, it + 1
            if not _damped_step(model, uc, fs, x0, dx, J, f, scale, NEWTON_MAX_MOVE * length):
                model.r[fs] = x0
                return False, it
        return False, max_iter
    finally:
        model.ipar[K.I_NO_COMPRESSION] = keep


def _damped_step(
    model: LumpedModel, uc: FloatArray, fs: slice, x0: FloatArray, dx: FloatArray,
    J: FloatArray, f: FloatArray, scale: FloatArray, max_move: float,
) -> bool:
    """Move the free nodes to x0 + λ dx; False if no admissible λ is found.

    First λ = 1, ½, ¼, ⅛ (capped at max_move/|dx|) on the force-residual norm alone; a shorter
    step is the stall signature of a stiff chain, so then λ = 2⁻ᵏ again from the top, accepting
    a step that lowers the force norm or passes the natural monotonicity test
    ‖J⁻¹F(x0 + λ dx)‖ ≤ (1 − λ/4)‖dx‖, down to NEWTON_MIN_DAMPING.
    """
    big = float(np.max(np.abs(dx)))
    lam0 = min(1.0, max_move / big) if big > 0 else 1.0
    norm_f = float(np.linalg.norm(f / scale))
    norm_dx = float(np.linalg.norm(dx))
    step = dx.reshape(-1, 3)
    for monotonicity in (False, True):
        lam = lam0
        lam_min = NEWTON_MIN_DAMPING if monotonicity else 0.125 * lam0
        while lam >= lam_min * (1.0 - 1e-12):
            model.r[fs] = x0 + lam * step
            fn = static_force(model, uc)
            if np.all(np.isfinite(fn)):
                if float(np.linalg.norm(fn / scale)) < norm_f:
                    return True
                if monotonicity and float(np.linalg.norm(np.linalg.solve(J, -fn))) <= (1.0 - 0.25 * lam) * norm_dx:
                    return True
            lam *= 0.5
    return False


def dynamic_relax(model: LumpedModel, uc: FloatArray) -> tuple[float, bool]:
    """Kinetic-damping relaxation with the ends held.

    Returns
    -------
    elapsed : float
        Pseudo-time used, s.
    capped : bool
        It stopped at ``relax_time`` with the residual above ``relax_tolerance``.
    """

    s = model.settings
    t0, steps0, dt0 = model.t, model.steps, model.dt_min
    hold = fixed_boundary(model.r[0].copy(), float(np.sum(model.seg_len[: model.n - 1])), uc)
    elapsed = 0.0
    residual = model.residual(uc)
    try:
        while residual > s.relax_tolerance and elapsed < s.relax_time:
            model.advance(model.t + RELAX_CHUNK, kinetic_damping=True, boundary=hold)
            elapsed += RELAX_CHUNK
            model.v[: model.n] = 0.0
            residual = model.residual(uc)
    finally:
        model.t, model.steps, model.dt_min = t0, steps0, dt0
    return elapsed, bool(residual > s.relax_tolerance)


@numba.njit(cache=True, error_model="numpy")
def static_jacobian(
    r: FloatArray,
    v: FloatArray,
    n: int,
    seg_len: FloatArray,
    uc: FloatArray,
    lp: LoadParams,
    par: FloatArray,
    ipar: IntArray,
    t_top: FloatArray,
    t_bot: FloatArray,
    first: int,
    h: float,
    f_out: FloatArray,
    J_out: FloatArray,
    work: tuple,
) -> None:
    """Static force on the free nodes and its central-difference Jacobian (the Newton start).

    Parameters
    ----------
    r, v, n, seg_len, uc, lp, par, ipar, t_top, t_bot, work : see :func:`.kernels.nodal_forces`
        (``r`` is perturbed and restored; the caller sets ``v`` to zero).
    first : int
        First free node (0 for a free lower end, else 1); the free nodes are first .. n−2.
    h : float
        Finite-difference step, m. Central differences: with a stiff EA the stretch of a
        transverse perturbation (∝ h²) would swamp a one-sided difference.
    f_out : ndarray, shape (m,), m = 3 (n − 1 − first)
        Output: the force on the free nodes, node-major, N.
    J_out : ndarray, shape (m, m)
        Output: ∂f/∂r of the free nodes, N/m.
    """
    force = work[0]
    K.nodal_forces(r, v, n, seg_len, 0.0, uc, lp, par, ipar, t_top, t_bot, work)
    m = 3 * (n - 1 - first)
    for i in range(first, n - 1):
        for c in range(3):
            f_out[3 * (i - first) + c] = force[i, c]
    for col in range(m):
        jn = first + col // 3
        cc = col % 3
        x0 = r[jn, cc]
        r[jn, cc] = x0 + h
        K.nodal_forces(r, v, n, seg_len, 0.0, uc, lp, par, ipar, t_top, t_bot, work)
        for i in range(first, n - 1):
            for c in range(3):
                J_out[3 * (i - first) + c, col] = force[i, c]
        r[jn, cc] = x0 - h
        K.nodal_forces(r, v, n, seg_len, 0.0, uc, lp, par, ipar, t_top, t_bot, work)
        for i in range(first, n - 1):
            for c in range(3):
                J_out[3 * (i - first) + c, col] = (J_out[3 * (i - first) + c, col] - force[i, c]) / (2.0 * h)
        r[jn, cc] = x0
    # leave the outputs of nodal_forces for the unperturbed state
    K.nodal_forces(r, v, n, seg_len, 0.0, uc, lp, par, ipar, t_top, t_bot, work)
