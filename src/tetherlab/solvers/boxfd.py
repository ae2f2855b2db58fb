"""M3: the Wang–Sun-style Ablow–Schechter box scheme (physics.md §5).

The PDE set of physics.md §2.3, written as R(Y, ∂sY, ∂tY) = 0, is evaluated at the centre of
every space–time cell [s_{j−1}, s_j] × [t_{i−1}, t_i] with the box averages

    Ȳ = θ_t (Y^i_j + Y^i_{j−1})/2 + (1−θ_t)(Y^{i−1}_j + Y^{i−1}_{j−1})/2,
    ∂sY ≈ θ_t (Y^i_j − Y^i_{j−1})/Δs^i_j + (1−θ_t)(Y^{i−1}_j − Y^{i−1}_{j−1})/Δs^{i−1}_j,
    ∂tY ≈ [(Y^i_j + Y^i_{j−1}) − (Y^{i−1}_j + Y^{i−1}_{j−1})]/(2Δt) − ṡ_c ∂sY,

(θ_t = ½ is Ablow & Schechter; ṡ_c ≠ 0 only for the growing top cell, whose centre moves in
s). All nodes of one time level are solved together by Newton's method: the Jacobian is
banded (block-bidiagonal), built by forward differences with two-colour grouping and
factorised by LAPACK's banded LU (``dgbtrf``); the factorisation is reused across iterations
and time steps while the scaled Newton step contracts by at least ~3× per iteration (option
``reuse_jacobian``; it is refreshed otherwise, on a failed line search, and whenever Δt, θ_t
or the node count change); predictor X⁰ = 2X^{i−1} − X^{i−2} (scaled for unequal
steps); backtracking line search on the scaled residual; convergence when the scaled Newton
step is below ``newton_tol``.

Variants
--------
``like-for-like``
    the 12-unknown bending system (T, Sn, Sb, Mt, Mn, Mb, θ, φ, γ, u, v, w), E1–E12.
``published``
    the flexible 6-unknown system (T, u, v, w, θ, φ) of Wang & Sun (EI = GJ = 0, γ ≡ 0);
    shears, moments and twist are NaN and listed in ``meta["not_modelled"]``.

Boundary conditions (physics.md §5 table): at the vehicle A(u,v,w)ᵀ = V_v, γ = γ_v (roll),
M_n = M_b = 0 (pinned) or θ, φ fixed (clamped); at the winch A(u,v,w)ᵀ = −ℓ̇ t, γ = 0 (or
swivel M_t = 0), θ, φ fixed at the initial tangent (clamped) or M_n = M_b = 0 (pinned). A
free lower end (tank) has T = S_n = S_b = M_t = M_n = M_b = 0 (like-for-like); in the flexible
variant T = 0 and the end's own normal balance μ_n a_n = f_n, μ_n a_b = f_b (the limit of
T φ' = μ_n a_n − f_n and −T c_φ θ' = μ_n a_b − f_b as T → 0), time-centred at the end node.

Euler-angle singularity (physics.md §1.3): the angles are measured in a constant
*parametrization frame* P. P is the identity unless the initial static cable is steeper
than 60° somewhere (the tank's vertical cable, the two-point cable in a current); then P
has its z-axis normal to the plane of the cable (the smallest principal direction of the
static tangents, or horizontal and across the current / the x-axis for a straight vertical
cable) and its reference tangent y_P along the mean cable direction, so a planar cable has
φ_P ≡ 0 and is never near the singularity. Gravity, current and boundary data are expressed
in P; outputs are turned back to the global frame. The twist conditions are imposed in P
through a constant offset at each end (exact for planar motion; for P ≠ I and
out-of-plane motion the offset is frozen at the initial state).

Initial state: :func:`tetherlab.statics.static_state` interpolated to the nodes with
u = v = w = 0, then refined by one Newton solve of the *static* box equations, in which the
positions (x, y, z) replace the velocities as unknowns and the end positions replace the
velocity conditions (pinned–pinned for the bending variant; the winch clamp angle is then the
refined static tangent).

Variable length: the top cell has the variable length l_N(t) = ℓ(t) − s_{N−1}; a node is
inserted at l0 above node N−1 when l_N ≥ 1.5 l0 and node N−1 is removed when l_N < 0.5 l0
(physics.md §3, the same rule as M2). The inserted node is placed on the chord with its state
interpolated linearly; that state does not satisfy the discrete equations exactly, and the
centred scheme (θ_t = ½, no numerical dissipation) would carry the disturbance on as a
growing two-step oscillation, so the step after an insertion or removal is a backward-Euler
box step (θ_t = 1; option ``restart_steps``), which damps it. Measured on paper_acceleration:
without it the winch-end shear oscillates by ±10 N within 2.5 s of the first insertion; with
it the end tensions stay within 0.6 % of M1 over the whole run. Positions are integrated by the trapezoidal rule
from the velocities; the winch-end drift |r_N − r_w| and the closure of the shape
|r_v + Σ Δs (1+ε) t − r_w| are reported in ``meta``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgbtrf as _dgbtrf
from scipy.linalg.lapack import dgbtrs as _dgbtrs

from tetherlab.frames import geometric_frame, project_loads, unit
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers import _boxfd_kernels as K
from tetherlab.statics import StaticsError, static_state

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: the variants (first = default)
VARIANTS: tuple[str, ...] = ("like-for-like", "published")
METHOD = "boxfd"

#: options and their defaults
DEFAULT_OPTIONS: dict[str, Any] = {
    "theta_t": 0.5,  # off-centring in time, 0.5 = Ablow–Schechter
    "newton_tol": 1e-10,  # ‖ΔX‖∞ in scaled variables
    "max_newton": 20,  # iterations per time step
    "max_halvings": 12,  # line-search step halvings
    "parametrization": "auto",  # "auto" | "global" | "plane"
    "steep_limit_deg": 60.0,  # auto: use a plane frame when the static cable is steeper
    "restart_steps": 1,
    "reuse_jacobian": True,  # keep the factorised Jacobian across iterations and steps while it converges  # fully implicit (θ_t = 1) steps after a node insertion / removal
}
#: a scaled residual this small counts as converged even if the line search stalls (round-off)
_RESIDUAL_FLOOR = 1e-11
#: a reused Jacobian is refreshed when the scaled Newton step shrinks by less than this factor
_REUSE_CONTRACTION = 0.3
#: Newton iterations allowed for the one-off static refinement (``max_newton`` is per time step)
_STATIC_MAX_NEWTON = 30
#: top-cell rule (physics.md §3, as M2): insert a node when l_N ≥ INSERT_FACTOR·l0, remove one when
#: l_N < MERGE_FACTOR·l0
INSERT_FACTOR = 1.5
MERGE_FACTOR = 0.5


# ---------------------------------------------------------------------------------------
# set-up
# ---------------------------------------------------------------------------------------


def _options(options: dict[str, Any] | None, source: Any = None) -> dict[str, Any]:
    """Options merged over :data:`DEFAULT_OPTIONS`, validated (ScenarioError names the bad one)."""
    opts = dict(DEFAULT_OPTIONS)
    for k, v in (options or {}).items():
        if k not in DEFAULT_OPTIONS:
            raise ScenarioError(source, f"[methods.boxfd] {k}", v, f"one of the options {sorted(DEFAULT_OPTIONS)}")
        opts[k] = v
    th = opts["theta_t"]
    if isinstance(th, bool) or not isinstance(th, (int, float)) or not 0.5 <= float(th) <= 1.0:
        raise ScenarioError(None, "[methods.boxfd] theta_t", th, "a number in [0.5, 1] (0.5 = Ablow–Schechter)")
    if opts["parametrization"] not in ("auto", "global", "plane"):
        raise ScenarioError(None, "[methods.boxfd] parametrization", opts["parametrization"], "'auto', 'global' or 'plane'")
    for k in ("newton_tol",):
        if not isinstance(opts[k], (int, float)) or not float(opts[k]) > 0:
            raise ScenarioError(None, f"[methods.boxfd] {k}", opts[k], "a positive number")
    if isinstance(opts["restart_steps"], bool) or not isinstance(opts["restart_steps"], int) or opts["restart_steps"] < 0:
        raise ScenarioError(None, "[methods.boxfd] restart_steps", opts["restart_steps"], "a non-negative integer")
    if not isinstance(opts["reuse_jacobian"], bool):
        raise ScenarioError(None, "[methods.boxfd] reuse_jacobian", opts["reuse_jacobian"], "true or false")
    for k in ("max_newton", "max_halvings"):
        if isinstance(opts[k], bool) or not isinstance(opts[k], int) or opts[k] < 1:
            raise ScenarioError(None, f"[methods.boxfd] {k}", opts[k], "a positive integer")
    return opts


def parametrization_frame(tangents: FloatArray, current: FloatArray, steep_limit: float, mode: str) -> FloatArray:
    """The constant frame P in which the Euler angles are measured (physics.md §1.3).

    Parameters
    ----------
    tangents : ndarray, shape (n, 3)
        Unit tangents of the initial static state (global).
    current : ndarray, shape (3,)
        Direction of the current (zeros for still water).
    steep_limit : float
        "auto": the identity is kept while every |elevation| is below this, rad.
    mode : {"auto", "global", "plane"}

    Returns
    -------
    ndarray, shape (3, 3)
        Columns x_P, y_P, z_P (global components), right-handed; a vector's P components
        are Pᵀ v.
    """
    if mode == "global":
        return np.eye(3)
    elev = np.arcsin(np.clip(np.abs(tangents[:, 2]), 0.0, 1.0))
    if mode == "auto" and float(np.max(elev)) < steep_limit:
        return np.eye(3)
    scatter = tangents.T @ tangents / tangents.shape[0]
    w, v = np.linalg.eigh(scatter)
    mean = unit(np.sum(tangents, axis=0))
    if w[1] > 1e-6 * w[2]:  # a curved cable: normal of its best-fit plane
        zP = v[:, 0]
    else:  # straight: horizontal and across the current, or across the cable
        ch = np.cross(np.array([0.0, 0.0, 1.0]), current)
        if np.linalg.norm(ch) < 1e-12:
            ch = np.cross(mean, np.array([0.0, 0.0, 1.0]))
        if np.linalg.norm(ch) < 1e-12:
            ch = np.array([1.0, 0.0, 0.0])
        zP = unit(ch - (ch @ mean) * mean)
    yP = unit(mean - (mean @ zP) * zP)
    xP = np.cross(yP, zP)
    return np.column_stack([xP, yP, zP])


def _angles(tP: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Azimuth θ and elevation φ of unit tangents given in P components, rad."""
    return np.arctan2(-tP[..., 0], tP[..., 1]), np.arcsin(np.clip(tP[..., 2], -1.0, 1.0))


def _frames_np(th: FloatArray, ph: FloatArray, ga: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, n, b) of arrays of angles, each (n, 3), P components (physics.md §1.3)."""
    ct, st, cp, sp, cg, sg = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph), np.cos(ga), np.sin(ga)
    t = np.stack([-cp * st, cp * ct, sp], axis=-1)
    n = np.stack([sg * ct + cg * sp * st, sg * st - cg * sp * ct, cg * cp], axis=-1)
    b = np.stack([cg * ct - sg * sp * st, cg * st + sg * sp * ct, -sg * cp], axis=-1)
    return t, n, b


def _global_twist(P: FloatArray, tP: FloatArray, nP: FloatArray) -> FloatArray:
    """Twist of the material frame relative to the global geometric frame, rad; shape (n,)."""
    tg = tP @ P.T
    ng = nP @ P.T
    n0, b0 = geometric_frame(tg)
    return np.arctan2(np.sum(ng * b0, axis=-1), np.sum(ng * n0, axis=-1))


def _twist_offset(P: FloatArray, tP: FloatArray, tilt: FloatArray) -> float:
    """Global twist of the P-geometric frame (γ_P = 0) at one end, rad.

    The global geometric frame is itself undefined for a vertical tangent (frames.py falls
    back to the x-axis, 90° away from its limit), so at a (near-)vertical end the offset is
    taken at the tangent tilted slightly toward ``tilt`` (upstream, the way the tangent of a
    cable swept by the current turns; x without a current). Then the material frame ends up with
    n in the vertical plane of the swing (S_n, M_b in-plane), as for every other end.
    """
    tg = P @ tP
    if abs(tg[2]) > math.cos(1e-3):
        d = tilt if np.linalg.norm(tilt) > 0.0 else np.array([1.0, 0.0, 0.0])
        tg = unit(tg + 1e-3 * unit(d))
        tP = P.T @ tg
    th, ph = _angles(tP)
    _, nP, _ = _frames_np(np.atleast_1d(th), np.atleast_1d(ph), np.zeros(1))
    return float(_global_twist(P, np.atleast_2d(tP), nP)[0])


@dataclass
class _Problem:
    """Everything fixed for one run."""

    sc: Scenario
    flex: bool
    nc: int
    P: FloatArray
    prm: FloatArray
    flg: NDArray[np.int64]
    vec: FloatArray
    xsc: FloatArray
    l0: float
    opts: dict[str, Any]
    twist_offset: tuple[float, float] = (0.0, 0.0)
    stats: dict[str, Any] = field(default_factory=dict)
    lu: tuple[Any, FloatArray, NDArray[np.int32]] | None = None

    @property
    def nb0(self) -> int:
        return 3 if self.flex else 6

    @property
    def band(self) -> tuple[int, int]:
        return self.nb0 + self.nc - 1, 2 * self.nc - 1 - self.nb0

    def row_scales(self, nn: int, static: bool) -> FloatArray:
        """Row scales of the residual: each row divided by its natural size."""
        F, M, V, ell = self.xsc[0], (self.xsc[3] if not self.flex else 1.0), self.vscale, self.sc.cable.length
        l0 = self.l0
        if self.flex:
            cell = np.array([l0 / F, l0 / F, l0 / F] + ([1.0] * 3 if static else [l0 / V] * 3))
            up = np.full(3, 1.0 / ell if static else 1.0 / V)
            low = np.array([1.0 / F, l0 / F, l0 / F]) if self.flg[K.F_FREE] == 1 else up.copy()
        else:
            cell = np.array([l0 / F] * 3 + [l0 / M] * 3 + ([1.0] * 3 if static else [l0 / V] * 3) + [l0] * 3)
            if self.flg[K.F_FREE] == 1:
                low = np.array([1.0 / F] * 3 + [1.0 / M] * 3)
            else:
                low = np.array([1.0 / ell if static else 1.0 / V] * 3 + [1.0, 1.0 / M, 1.0 / M])
                if self.flg[K.F_LCLAMP] == 1:
                    low[4:6] = 1.0
            up = np.array([1.0 / ell if static else 1.0 / V] * 3 + [1.0 / M if self.flg[K.F_SWIVEL] == 1 else 1.0, 1.0 / M, 1.0 / M])
            if self.flg[K.F_UCLAMP] == 1:
                up[4:6] = 1.0
        return np.concatenate([low, np.tile(cell, nn - 1), up])

    @property
    def vscale(self) -> float:
        return float(self.stats["vscale"])


def _setup(scenario: Scenario, variant: str, opts: dict[str, Any]) -> tuple[_Problem, Any]:
    flex = variant == "published"
    cable = scenario.cable.flexible() if flex else scenario.cable
    if not flex and (cable.EI <= 0.0 or cable.GJ <= 0.0):
        raise SolverError(
            METHOD,
            f"the like-for-like (bending) variant needs EI > 0 and GJ > 0 (EI = {cable.EI}, GJ = {cable.GJ}); "
            "use the published (flexible) variant",
        )
    sc_static = scenario
    if flex and not scenario.cable.is_flexible:
        sc_static = scenario.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0}})
    try:
        st = static_state(sc_static)
    except StaticsError as exc:
        raise SolverError(METHOD, f"no initial static state: {exc}", time=scenario.t_start, step=0) from None

    env = scenario.environment
    cur = env.current.velocity
    P = parametrization_frame(st.tangent, np.asarray(cur, dtype=float), math.radians(float(opts["steep_limit_deg"])),
                              str(opts["parametrization"]))
    prm = np.zeros(K.N_PRM)
    prm[K.P_THETA] = float(opts["theta_t"])
    prm[K.P_EA] = cable.EA
    prm[K.P_EI] = cable.EI if not flex else 1.0
    prm[K.P_GJ] = cable.GJ if not flex else 1.0
    prm[K.P_MU_T] = cable.mass_per_length  # no tangential added mass (physics.md §2.2)
    prm[K.P_CA] = cable.added_mass
    prm[K.P_RHO_W] = env.water_density
    prm[K.P_RHO_A] = env.air_density
    prm[K.P_D] = cable.diameter
    prm[K.P_CN] = cable.drag_normal
    prm[K.P_CB] = cable.drag_binormal
    prm[K.P_CTL] = cable.drag_tangential * cable.tangential_drag_length
    prm[K.P_MASS] = cable.mass_per_length
    prm[K.P_AREA] = cable.area
    prm[K.P_G] = env.gravity
    flg = np.zeros(K.N_FLG, dtype=np.int64)
    flg[K.F_FLEX] = int(flex)
    flg[K.F_FREE] = int(scenario.lower_end_free)
    flg[K.F_LCLAMP] = int((not flex) and scenario.lower_end.bending == "clamped")
    flg[K.F_UCLAMP] = int((not flex) and scenario.winch.bending == "clamped")
    flg[K.F_SWIVEL] = int(scenario.winch.torsion == "swivel")
    flg[K.F_ANISO] = int(cable.drag_binormal != cable.drag_normal or cable.drag_law == "componentwise")
    flg[K.F_COMPWISE] = int(cable.drag_law == "componentwise")
    vec = np.zeros((K.N_VEC, 3))
    vec[K.V_EZ] = P.T @ np.array([0.0, 0.0, 1.0])

    ell0 = float(scenario.motion.length(scenario.t_start))
    N = int(scenario.simulation.segments)
    l0 = ell0 / N
    Fsc = max(1.0, float(np.max(np.linalg.norm(st.force, axis=1))))
    Msc = max(Fsc * l0, float(np.max(np.linalg.norm(st.moment, axis=1))), 1e-6)
    t_grid = np.linspace(scenario.t_start, scenario.simulation.duration, 201)
    speeds = [0.1, float(np.max(np.abs(scenario.motion.length_rate(t_grid))))]
    if not scenario.lower_end_free:
        speeds.append(float(np.max(np.linalg.norm(scenario.motion.vehicle_velocity(t_grid), axis=-1))))
    speeds.append(float(np.linalg.norm(cur)))
    vsc = max(speeds)
    if flex:
        xsc = np.array([Fsc, vsc, vsc, vsc, 1.0, 1.0])
    else:
        xsc = np.array([Fsc, Fsc, Fsc, Msc, Msc, Msc, 1.0, 1.0, 1.0, vsc, vsc, vsc])
    pb = _Problem(sc=scenario, flex=flex, nc=6 if flex else 12, P=P, prm=prm, flg=flg, vec=vec, xsc=xsc, l0=l0, opts=opts)
    pb.stats["vscale"] = vsc
    return pb, st


# ---------------------------------------------------------------------------------------
# Newton iteration over the whole grid
# ---------------------------------------------------------------------------------------


def _newton(
    pb: _Problem,
    X0: FloatArray,
    args: tuple[Any, ...],
    *,
    static: bool,
    step: int,
    time: float,
) -> tuple[FloatArray, int, float]:
    """Damped Newton on the box equations of one time level.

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
    Xo, ds_n, ds_o, cmove, r_old, prm, vec, flg, rsc = args
    nn, nc = X0.shape
    xsc_full = np.tile(pb.xsc if not static else _static_xsc(pb), nn)
    xsc = pb.xsc if not static else _static_xsc(pb)
    kl, ku = pb.band
    tol = float(pb.opts["newton_tol"])
    X = np.ascontiguousarray(X0, dtype=float).copy()
    R = K.residual(X, Xo, ds_n, ds_o, cmove, r_old, prm, vec, flg, rsc)
    what = "static box equations" if static else "box equations"
    if not np.all(np.isfinite(R)):
        raise SolverError(METHOD, f"non-finite residual of the {what} at the predictor", time=time, step=step)
    rnorm = float(np.max(np.abs(R)))
    max_it = max(_STATIC_MAX_NEWTON, int(pb.opts["max_newton"])) if static else int(pb.opts["max_newton"])
    reuse = bool(pb.opts["reuse_jacobian"]) and not static
    key = (nn, float(prm[K.P_DT]), float(prm[K.P_THETA]))
    force_fresh = not reuse or pb.lu is None or pb.lu[0] != key
    prev_dnorm = math.inf
    dnorm = math.inf
    for it in range(1, max_it + 1):
        fresh = force_fresh
        if fresh:
            ab = K.banded_jacobian(X, R, xsc, Xo, ds_n, ds_o, cmove, r_old, prm, vec, flg, rsc)
            lu, piv, info = _dgbtrf(np.vstack([np.zeros((kl, ab.shape[1])), ab]), kl, ku)
            pb.stats["jacobians"] = pb.stats.get("jacobians", 0) + 1
            if info != 0:
                raise SolverError(METHOD, f"singular Jacobian of the {what} at Newton iteration {it} (LAPACK info {info})",
                                  time=time, step=step, residual=rnorm)
            pb.lu = (key, lu, piv) if reuse else None
            force_fresh = not reuse
        elif it == 1:
            assert pb.lu is not None
            _, lu, piv = pb.lu
        dx, info = _dgbtrs(lu, kl, ku, -R, piv)
        if info != 0 or not np.all(np.isfinite(dx)):
            raise SolverError(METHOD, f"singular Jacobian of the {what} at Newton iteration {it}",
                              time=time, step=step, residual=rnorm)
        dX = dx.reshape(nn, nc)
        merit0 = float(R @ R)
        lam = 1.0
        accepted = False
        for _ in range(int(pb.opts["max_halvings"])):
            Xt = X + lam * dX
            Rt = K.residual(Xt, Xo, ds_n, ds_o, cmove, r_old, prm, vec, flg, rsc)
            mt = float(Rt @ Rt)
            if np.isfinite(mt) and mt <= (1.0 - 1e-4 * lam) * merit0:
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            if rnorm < _RESIDUAL_FLOOR:
                return X, it, rnorm
            if not fresh:  # a stale Jacobian: refresh it and try again
                force_fresh = True
                continue
            raise SolverError(METHOD, f"line search failed on the {what} at Newton iteration {it} "
                              f"(no decrease down to step {lam:.2e})", time=time, step=step, residual=rnorm)
        X, R = Xt, Rt
        rnorm = float(np.max(np.abs(R)))
        dnorm = float(np.max(np.abs(lam * dx / xsc_full)))
        if dnorm < tol:
            return X, it, rnorm
        if not fresh and (lam < 1.0 or dnorm > _REUSE_CONTRACTION * prev_dnorm):
            force_fresh = True  # the reused Jacobian converges too slowly
        prev_dnorm = dnorm
    raise SolverError(METHOD, f"Newton iteration on the {what} did not converge in {max_it} iterations "
                      f"(last scaled step {dnorm:.3e}, tolerance {tol:.1e})", time=time, step=step, residual=rnorm)


def _static_xsc(pb: _Problem) -> FloatArray:
    x = pb.xsc.copy()
    ell = pb.sc.cable.length
    if pb.flex:
        x[1:4] = ell
    else:
        x[9:12] = ell
    return x


# ---------------------------------------------------------------------------------------
# initial state
# ---------------------------------------------------------------------------------------


def _initial_state(pb: _Problem, st: Any) -> tuple[FloatArray, FloatArray, FloatArray, dict[str, Any]]:
    """Static state on the nodes, refined by the static box equations.

    Returns
    -------
    X : ndarray, shape (N+1, nc)
        Dynamic-layout unknowns (velocities zero).
    r : ndarray, shape (N+1, 3)
        Node positions, P components.
    ds : ndarray, shape (N,)
        Cell lengths.
    info : dict
    """
    sc = pb.sc
    P = pb.P
    N = int(sc.simulation.segments)
    ell0 = float(sc.motion.length(sc.t_start))
    s = np.linspace(0.0, ell0, N + 1)
    ds = np.diff(s)
    itp = st.interpolate(s)
    tP = itp["tangent"] @ P
    FP = itp["force"] @ P
    MP = itp["moment"] @ P
    r = itp["position"] @ P
    th, ph = _angles(tP)
    th = np.unwrap(th)
    # twist offsets: global twist of the P frame at γ_P = 0 at both ends
    # a free lower end is swept downstream, so the tangent (pointing up from it) tilts upstream
    tilt = -np.asarray(sc.environment.current.velocity, dtype=float)
    tilt[2] = 0.0
    pb.twist_offset = (_twist_offset(P, tP[0], tilt), _twist_offset(P, tP[-1], tilt))
    g0 = np.array(pb.twist_offset)
    gv = 0.0 if sc.lower_end_free else float(sc.motion.roll_angle(sc.t_start))
    gamma = np.linspace(gv - g0[0], -g0[-1], N + 1) if not sc.lower_end_free else np.full(N + 1, -g0[-1])
    t, n, b = _frames_np(th, ph, gamma)
    T = np.sum(FP * t, axis=1)
    if pb.flex:
        Xs = np.column_stack([T, r, th, ph])
    else:
        Xs = np.column_stack([
            T, np.sum(FP * n, axis=1), np.sum(FP * b, axis=1),
            np.sum(MP * t, axis=1), np.sum(MP * n, axis=1), np.sum(MP * b, axis=1),
            th, ph, gamma, r,
        ])
    prm = pb.prm.copy()
    prm[K.P_GAM_V] = gv - pb.twist_offset[0]
    prm[K.P_GAM_W] = -pb.twist_offset[1]
    flg = pb.flg.copy()
    flg[K.F_STATIC] = 1
    flg[K.F_LCLAMP] = 0  # the static state is pinned–pinned (physics.md §2.5 note 2)
    flg[K.F_UCLAMP] = 0
    vec = pb.vec.copy()
    vec[K.V_UC] = P.T @ sc.environment.current.at(sc.t_start)
    vec[K.V_RV] = r[0]
    vec[K.V_RW] = P.T @ np.asarray(sc.winch.position, dtype=float)
    if not sc.lower_end_free:
        vec[K.V_RV] = P.T @ np.asarray(sc.motion.vehicle_position(sc.t_start), dtype=float)
    rsc = pb.row_scales(N + 1, static=True)
    zeros = np.zeros(N)
    args = (Xs.copy(), ds, ds, zeros, np.zeros((N + 1, 3)), prm, vec, flg, rsc)
    Xr, its, res = _newton(pb, Xs, args, static=True, step=0, time=sc.t_start)
    ip = 1 if pb.flex else 9
    r = Xr[:, ip:ip + 3].copy()
    X = Xr.copy()
    X[:, ip:ip + 3] = 0.0
    ith = 4 if pb.flex else 6
    # the clamp angles are those of the refined static state
    pb.prm[K.P_TH_V], pb.prm[K.P_PH_V] = X[0, ith], X[0, ith + 1]
    pb.prm[K.P_TH_W], pb.prm[K.P_PH_W] = X[-1, ith], X[-1, ith + 1]
    info = {
        "static_newton_iterations": its,
        "static_residual": res,
        "static_tension_change_N": float(np.max(np.abs(Xr[:, 0] - T))),
        "statics_method": st.info.get("method"),
    }
    return X, r, ds, info


# ---------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------


def _snapshot(pb: _Problem, X: FloatArray, r: FloatArray) -> tuple[FloatArray, dict[str, FloatArray], FloatArray | None]:
    """Global positions, material-frame loads and twist of the nodes."""
    P = pb.P
    pos = r @ P.T
    if pb.flex:
        t, n, _ = _frames_np(X[:, 4], X[:, 5], np.zeros(X.shape[0]))
        return pos, {"tension": X[:, 0].copy()}, None
    t, n, b = _frames_np(X[:, 6], X[:, 7], X[:, 8])
    F = X[:, 0:1] * t + X[:, 1:2] * n + X[:, 2:3] * b
    M = X[:, 3:4] * t + X[:, 4:5] * n + X[:, 5:6] * b
    tg = t @ P.T
    twist_raw = _global_twist(P, t, n)
    # continuous twist: γ_P plus the (wrapped) frame offset
    gam = X[:, 8] + np.angle(np.exp(1j * (twist_raw - X[:, 8])))
    loads = project_loads(F @ P.T, M @ P.T, tg, gam)
    return pos, loads, gam


def _closure(pb: _Problem, X: FloatArray, r: FloatArray, ds: FloatArray) -> tuple[float, float]:
    """Shape closure |r_0 + Σ Δs (1+ε̄) t̄ − r_N| and the largest per-cell |Δr/Δs − (1+ε̄) t̄|."""
    ith = 4 if pb.flex else 6
    Yb = 0.5 * (X[1:] + X[:-1])
    t, _, _ = _frames_np(Yb[:, ith], Yb[:, ith + 1], np.zeros(Yb.shape[0]) if pb.flex else Yb[:, 8])
    chord = (1.0 + Yb[:, 0:1] / pb.prm[K.P_EA]) * t * ds[:, None]
    compat = float(np.max(np.linalg.norm((r[1:] - r[:-1]) - chord, axis=1) / ds))
    closure = float(np.linalg.norm(r[0] + chord.sum(axis=0) - r[-1]))
    return closure, compat


def _time_grid(sc: Scenario) -> FloatArray:
    """Step times from t_start to the last output time, hitting every output time."""
    dt = sc.simulation.dt
    outs = sc.output_times()
    t0 = sc.t_start
    t_end = float(outs[-1])
    if t_end <= t0:
        return np.array([t0])
    n = int(math.ceil((t_end - t0) / dt - 1e-9))
    grid = np.concatenate([t0 + dt * np.arange(n + 1), outs[outs > t0]])
    grid = np.unique(np.minimum(grid, t_end))
    keep = [grid[0]]
    for tt in grid[1:]:
        if tt - keep[-1] > 1e-6 * dt:
            keep.append(tt)
        else:
            keep[-1] = max(keep[-1], tt)
    return np.array(keep)


# ---------------------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------------------


def solve(
    scenario: Scenario,
    *,
    variant: str | None = None,
    options: dict[str, Any] | None = None,
    progress: bool = False,
) -> Result:
    """Run the box scheme on a scenario.

    Parameters
    ----------
    scenario : Scenario
    variant : {"like-for-like", "published"}, optional
        Bending (12 unknowns per node) or flexible (6); default like-for-like.
    options : dict, optional
        ``theta_t`` (0.5…1, default 0.5), ``newton_tol`` (1e-10, scaled step),
        ``max_newton`` (20, per step), ``max_halvings`` (12), ``parametrization``
        ("auto" | "global" | "plane"), ``steep_limit_deg`` (60), ``restart_steps`` (1:
        backward-Euler steps after a node insertion or removal), ``reuse_jacobian`` (True).
    progress : bool
        Show a progress bar.

    Returns
    -------
    Result
        On ``scenario.output_times()``; meta holds Newton statistics, the winch drift, the
        shape closure, the node insertions and removals and the parametrization frame.

    Raises
    ------
    SolverError
        A Newton failure (step, time, residual norm and reason) or an unsupported set-up.
    ScenarioError
        Unknown or invalid options.
    """
    variant = VARIANTS[0] if variant is None else variant
    if variant not in VARIANTS:
        raise ScenarioError(None, "variant", variant, f"one of {list(VARIANTS)}")
    opts = _options(options, scenario.source)
    sc = scenario
    pb, st = _setup(sc, variant, opts)
    X, r, ds, info = _initial_state(pb, st)
    nc = pb.nc
    flex = pb.flex
    P = pb.P
    motion = sc.motion
    l0 = pb.l0
    times = _time_grid(sc)
    outs = sc.output_times()
    rec = ResultRecorder(sc.sigma())
    out_idx = 0
    drift = 0.0
    closure_max = 0.0
    compat_max = 0.0

    def record(t: float, X: FloatArray, r: FloatArray, ds: FloatArray) -> None:
        nonlocal drift, closure_max, compat_max
        s_nodes = np.concatenate([[0.0], np.cumsum(ds)])
        pos, loads, gam = _snapshot(pb, X, r)
        twist = gam if gam is not None else np.full(X.shape[0], np.nan)
        rec.record(t, float(s_nodes[-1]), s_nodes, pos, loads, twist=twist)
        drift = max(drift, float(np.linalg.norm(pos[-1] - np.asarray(sc.winch.position))))
        c, k = _closure(pb, X, r, ds)
        closure_max = max(closure_max, c)
        compat_max = max(compat_max, k)

    while out_idx < outs.size and outs[out_idx] < times[0] - 1e-9:
        out_idx += 1
    if out_idx < outs.size and abs(outs[out_idx] - times[0]) < 1e-9:
        record(float(outs[out_idx]), X, r, ds)
        out_idx += 1

    X1, X2 = X.copy(), None
    dt_prev = None
    iters: list[int] = []
    inserted = removed = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=times.size - 1, desc=f"boxfd[{variant}]", unit="step", leave=False)
    free = sc.lower_end_free
    restart = 0
    for k in range(1, times.size):
        t_old, t_new = float(times[k - 1]), float(times[k])
        dt = t_new - t_old
        ell_new = float(motion.length(t_new))
        ds_n = ds.copy()
        ds_n[-1] = ell_new - float(np.sum(ds[:-1]))
        if ds_n[-1] <= 0.05 * l0:
            raise SolverError(METHOD, f"top cell collapsed (l_N = {ds_n[-1]:.3g} m): retrieval faster than one cell per step",
                              time=t_new, step=k)
        cmove = np.zeros(ds.size)
        cmove[-1] = (ds_n[-1] - ds[-1]) / (2.0 * dt)
        prm = pb.prm.copy()
        prm[K.P_DT] = dt
        if restart > 0:  # damp the disturbance of the interpolated node (backward-Euler box step)
            prm[K.P_THETA] = 1.0
            restart -= 1
        prm[K.P_LDOT_N] = 0.0 if free else float(motion.length_rate(t_new))
        prm[K.P_LDOT_O] = 0.0 if free else float(motion.length_rate(t_old))
        prm[K.P_GAM_V] = (0.0 if free else float(motion.roll_angle(t_new))) - pb.twist_offset[0]
        prm[K.P_GAM_W] = -pb.twist_offset[1]
        vec = pb.vec.copy()
        t_mid = prm[K.P_THETA] * t_new + (1.0 - prm[K.P_THETA]) * t_old
        vec[K.V_UC] = P.T @ sc.environment.current.at(t_mid)
        if not free:
            vec[K.V_VV] = P.T @ np.asarray(motion.vehicle_velocity(t_new), dtype=float)
        rsc = pb.row_scales(X1.shape[0], static=False)
        if X2 is None or dt_prev is None:
            X0 = X1.copy()
        else:
            X0 = X1 + (X1 - X2) * (dt / dt_prev)
        args = (X1, ds_n, ds, cmove, r, prm, vec, pb.flg, rsc)
        Xn, its, _res = _newton(pb, X0, args, static=False, step=k, time=t_new)
        iters.append(its)
        r_new = K.advance_positions(Xn, X1, r, dt, prm[K.P_LDOT_N], prm[K.P_LDOT_O], prm[K.P_EA], flex)
        X2, X1, r, ds, dt_prev = X1, Xn, r_new, ds_n, dt
        # variable length: insert / remove a node below the winch (physics.md §3)
        if ds[-1] >= INSERT_FACTOR * l0:
            f_new = l0 / ds[-1]
            f_old = min(l0 / (ds[-1] - 2.0 * cmove[-1] * dt), 1.0)
            X1 = np.insert(X1, -1, X1[-2] + f_new * (X1[-1] - X1[-2]), axis=0)
            X2 = np.insert(X2, -1, X2[-2] + f_old * (X2[-1] - X2[-2]), axis=0)
            r = np.insert(r, -1, r[-2] + f_new * (r[-1] - r[-2]), axis=0)
            ds = np.concatenate([ds[:-1], [l0, ds[-1] - l0]])
            inserted += 1
            restart = int(opts["restart_steps"])
        elif ds[-1] < MERGE_FACTOR * l0 and ds.size > 2:
            X1 = np.delete(X1, -2, axis=0)
            X2 = np.delete(X2, -2, axis=0)
            r = np.delete(r, -2, axis=0)
            ds = np.concatenate([ds[:-2], [ds[-2] + ds[-1]]])
            removed += 1
            restart = int(opts["restart_steps"])
        X1 = np.ascontiguousarray(X1)
        X2 = np.ascontiguousarray(X2)
        r = np.ascontiguousarray(r)
        while out_idx < outs.size and abs(outs[out_idx] - t_new) < 1e-9 * max(1.0, abs(t_new)):
            record(float(outs[out_idx]), X1, r, ds)
            out_idx += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if out_idx < outs.size:  # pragma: no cover - the time grid hits every output time
        raise SolverError(METHOD, f"output time {outs[out_idx]} was not reached", time=float(times[-1]))

    meta: dict[str, Any] = {
        "method": METHOD,
        "variant": variant,
        "theta_t": float(opts["theta_t"]),
        "options": opts,
        "unknowns_per_node": nc,
        "parametrization_frame": P.tolist(),
        "segments_initial": int(sc.simulation.segments),
        "segments_final": int(ds.size),
        "nodes_inserted": inserted,
        "nodes_removed": removed,
        "nominal_ds_m": l0,
        "winch_drift_m": drift,
        "shape_closure_m": closure_max,
        "cell_compatibility_max": compat_max,
        "step_stats": {
            "steps": len(iters),
            "newton_iterations_mean": float(np.mean(iters)) if iters else 0.0,
            "newton_iterations_max": int(np.max(iters)) if iters else 0,
            "jacobian_evaluations": int(pb.stats.get("jacobians", 0)),
        },
        "twist_offsets_rad": list(pb.twist_offset),
        **info,
    }
    log.info(
        "boxfd[%s] %s: %d steps, %.2f Newton iterations per step, %d Jacobians, %d nodes inserted, %d removed",
        variant, sc.name, len(iters), meta["step_stats"]["newton_iterations_mean"],
        meta["step_stats"]["jacobian_evaluations"], inserted, removed,
    )
    if flex:
        meta["not_modelled"] = ["shear_normal", "shear_binormal", "moment_torsion", "moment_normal",
                                "moment_binormal", "twist"]
    return rec.build(meta)
