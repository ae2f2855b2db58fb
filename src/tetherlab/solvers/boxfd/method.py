"""M3: the Wang–Sun-style Ablow–Schechter box scheme (physics.md §5).

The PDE set of physics.md §2.3, written as R(Y, ∂sY, ∂tY) = 0, is evaluated at the centre of
every space–time cell [s_{j−1}, s_j] × [t_{i−1}, t_i] with the box averages

    Ȳ = θ_t (Y^i_j + Y^i_{j−1})/2 + (1−θ_t)(Y^{i−1}_j + Y^{i−1}_{j−1})/2,
    ∂sY ≈ θ_t (Y^i_j − Y^i_{j−1})/Δs^i_j + (1−θ_t)(Y^{i−1}_j − Y^{i−1}_{j−1})/Δs^{i−1}_j,
    ∂tY ≈ [(Y^i_j + Y^i_{j−1}) − (Y^{i−1}_j + Y^{i−1}_{j−1})]/(2Δt) − ṡ_c ∂sY,

(θ_t = ½ is Ablow & Schechter; ṡ_c ≠ 0 only for the growing top cell, whose centre moves in
s). All nodes of one time level are solved together by Newton's method: the Jacobian is
banded (block-bidiagonal), built by forward differences with two-colour grouping and
factorised by a compiled banded LU with partial pivoting (LAPACK's ``dgbtf2`` algorithm; the
whole iteration is one numba call, :mod:`.newton`); the factorisation is reused across iterations
and time steps while the scaled Newton step contracts by at least ~3× per iteration (option
``reuse_jacobian``; it is refreshed otherwise, on a failed line search, and whenever Δt, θ_t
or the node count change); predictor X⁰ = 2X^{i−1} − X^{i−2} (scaled for unequal
steps); backtracking line search on the scaled residual; convergence when the scaled Newton
step is below ``newton_tol``.

Variants
--------
``like-for-like`` (default)
    the 12-unknown bending system (T, Sn, Sb, Mt, Mn, Mb, θ, φ, γ, u, v, w), E1–E12, with the
    cable's EI and GJ; a flexible cable (EI = GJ = 0) runs the flexible equations below, the
    exact limit of E1–E12 (shears and moments vanish), as M2 does.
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
φ_P ≡ 0 and is never near the singularity. Boundary data are expressed in P; the loads are
evaluated in the global frame by :func:`tetherlab.loads.point_load` (the kernels turn each
cell's frame and velocity to global components); outputs are turned back to the global frame. The twist conditions are imposed in P
through a constant offset at each end (exact for planar motion; for P ≠ I and
out-of-plane motion the offset is frozen at the initial state).

Rigid-body lower end (``[lower_end] kind = "body"``, docs/vehicle.md §M3; :mod:`.body`):
the body block of the Newton system is condensed onto node 0 (v_v = V(0), r_v = r(0), both
advanced by the scheme's trapezoidal rule), and the three lower-end velocity rows become the
body's equation θ_t G^i + (1−θ_t) G^{i−1} = 0 (G = ``vehicle.residual`` with a = Δv/Δt and
F_teth = T t + S_n n + S_b b of node 0; :func:`.kernels._body_rows`), differentiated by
the same forward differences as the cable; the thrust is held within a step
(``vehicle.controller_update`` at each sample instant, from the state there). The first
``restart_steps`` steps are backward Euler (a released body's step load). The published
variant cannot run a slack tether (vehicle_drop: the pay-out needs compression), as with a
prescribed vehicle.

Initial state: :func:`tetherlab.statics.static_state` interpolated to the nodes with
u = v = w = 0 and a twist-free material frame (γ' = −θ' sin φ from the vehicle's imposed
twist), then refined by one Newton solve of the *static* box equations, in which the
positions (x, y, z) replace the velocities as unknowns and the end positions replace the
velocity conditions (pinned–pinned for the bending variant; the winch clamp angle is then the
refined static tangent). The static state is the rod's without twist (M_t = 0: the winch is a
swivel in the static solve), and the winch's twist condition is taken from it: the global
geometric frame flips where a slack cable's tangent passes the vertical, so imposing zero
global twist at both ends could twist the rod by π (issue #11's slack tether under water).

Variable length: the top cell has the variable length l_N(t) = ℓ(t) − s_{N−1}; a node is
inserted at l0 above node N−1 when l_N ≥ 1.5 l0 and node N−1 is removed when l_N < 0.5 l0
(physics.md §3, the same rule as M2). The inserted node is placed on the chord with its state
interpolated linearly; that state does not satisfy the discrete equations exactly, and the
centred scheme (θ_t = ½, no numerical dissipation) would carry the disturbance on as a
growing two-step oscillation, so the step after an insertion or removal is a backward-Euler
box step (θ_t = 1; option ``restart_steps``), which damps it. Measured on paper_acceleration:
without it the winch-end shear oscillates by ±10 N within 2.5 s of the first insertion; with
it the end tensions stay within 0.6 % of M1 over the whole run. Positions are integrated by
the trapezoidal rule from the velocities; the winch-end drift |r_N − r_w| and the closure of the shape
|r_v + Σ Δs (1+ε) t − r_w| are reported in ``meta``.

Time step: the scenario's ``[simulation] dt``, shortened where needed to land on every output
time (:func:`time_step`); ``result.stats`` holds the step used, the Newton iterations and
residual evaluations, and the set-up and stepping wall times.
"""

from __future__ import annotations

import logging
import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import load_params
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import MethodSpec, Option, SolverError, validate_options
from tetherlab.solvers.boxfd import body as B
from tetherlab.solvers.boxfd import geometry as G
from tetherlab.solvers.boxfd import kernels as K
from tetherlab.solvers.boxfd.geometry import parametrization_frame
from tetherlab.solvers.boxfd.newton import newton
from tetherlab.solvers.boxfd.problem import Problem
from tetherlab.statics import StaticsError, static_state

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: the ``--method`` key
NAME = "boxfd"
#: the variants (first = default)
VARIANTS: tuple[str, ...] = ("like-for-like", "published")
#: the options, checked by :func:`tetherlab.solvers.validate_options`
OPTIONS: tuple[Option, ...] = (
    Option("theta_t", float, 0.5, "-", "off-centring of the box in time: 0.5 = Ablow–Schechter (centred, "
           "second order, no numerical damping), 1 = backward Euler (first order, damped)", low=0.5, high=1.0),
    Option("newton_tol", float, 1e-10, "-", "Newton converges when the step ‖ΔX‖∞ in scaled variables "
           "(forces / the largest static force, velocities / the largest imposed speed) is below this",
           low=1e-14, high=1e-6),
    Option("max_newton", int, 20, "-", "Newton iterations allowed per time step", low=1, high=200),
    Option("max_halvings", int, 12, "-", "step halvings of the backtracking line search per Newton iteration",
           low=1, high=60),
    Option("parametrization", str, "auto", "-", "frame of the Euler angles: 'auto' (a plane frame when the static "
           "cable is steeper than steep_limit_deg), 'global' or 'plane'", choices=("auto", "global", "plane")),
    Option("steep_limit_deg", float, 60.0, "deg", "'auto' keeps the global frame while every static tangent "
           "elevation is below this", low=0.0, high=90.0),
    Option("restart_steps", int, 1, "-", "backward-Euler (θ_t = 1) steps after a node insertion or removal",
           low=0, high=100),
    Option("reuse_jacobian", bool, True, "-", "keep the factorised Jacobian across iterations and time steps "
           "while the Newton step contracts by at least ~3× per iteration"),
)
#: documented relative tolerance against the closed forms (tests/test_boxfd.py, TOL_CATENARY)
TOLERANCE = 0.005
#: the fields the flexible equations do not model (NaN in the Result)
FLEXIBLE_NOT_MODELLED: tuple[str, ...] = (
    "shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal", "twist",
)
#: top-cell rule (physics.md §3, as M2): insert a node when l_N ≥ INSERT_FACTOR·l0, remove one when
#: l_N < MERGE_FACTOR·l0
INSERT_FACTOR = 1.5
MERGE_FACTOR = 0.5
#: the run stops when the top cell shrinks below this fraction of l0 within one step
_COLLAPSE_FACTOR = 0.05
#: smallest speed scale of the velocity unknowns, m/s
_MIN_SPEED_SCALE = 0.1
#: two step times closer than this fraction of dt are merged (output times off the dt grid)
_MERGE_TIMES = 1e-6
#: a pay-out rate that jumps by more than this across a step time (m/s) is a kink of the law
_KINK_RATE = 1e-3
#: an end that drifts from its support (or a shape that does not close) by more than this
#: fraction of ℓ is a warning in ``result.stats``; beyond TOLERANCE·ℓ the run is an error
_BOUNDARY_WARN = 1e-3


def flexible_equations(scenario: Scenario, variant: str) -> bool:
    """True when the run uses the flexible 6-unknown equations: the published variant, or a
    flexible cable (EI = GJ = 0) under like-for-like."""
    return variant == "published" or scenario.cable.is_flexible


def models(scenario: Scenario, variant: str) -> frozenset[str]:
    """The profile fields this variant models on this scenario (the others are NaN)."""
    every = frozenset(PROFILE_FIELDS)
    return every - set(FLEXIBLE_NOT_MODELLED) if flexible_equations(scenario, variant) else every


# ---------------------------------------------------------------------------------------
# set-up
# ---------------------------------------------------------------------------------------


def _check_stiffness(scenario: Scenario, variant: str) -> None:
    """Refuse, before any solving, a cable the bending equations cannot take (one of EI, GJ zero)."""
    c = scenario.cable
    if flexible_equations(scenario, variant) or (c.EI > 0.0 and c.GJ > 0.0):
        return
    raise SolverError(
        NAME,
        f"the bending equations need EI > 0 and GJ > 0 (EI = {c.EI} N·m², GJ = {c.GJ} N·m²); give both, or set "
        "both to 0 for a flexible cable, or use the published (flexible) variant",
    )


def _scales(scenario: Scenario, st: Any, l0: float, flex: bool) -> tuple[FloatArray, float]:
    """Scales of the unknowns (forces, moments, angles, velocities) and the speed scale, m/s."""
    Fsc = max(1.0, float(np.max(np.linalg.norm(st.force, axis=1))))
    Msc = max(Fsc * l0, float(np.max(np.linalg.norm(st.moment, axis=1))), 1e-6)
    t_grid = np.linspace(scenario.t_start, scenario.simulation.duration, 201)
    speeds = [_MIN_SPEED_SCALE, float(np.max(np.abs(scenario.motion.length_rate(t_grid))))]
    if not scenario.lower_end_free:
        speeds.append(float(np.max(np.linalg.norm(scenario.motion.vehicle_velocity(t_grid), axis=-1))))
    speeds.append(float(np.linalg.norm(scenario.environment.current.velocity)))
    vsc = max(speeds)
    if flex:
        return np.array([Fsc, vsc, vsc, vsc, 1.0, 1.0]), vsc
    return np.array([Fsc, Fsc, Fsc, Msc, Msc, Msc, 1.0, 1.0, 1.0, vsc, vsc, vsc]), vsc


def _setup(scenario: Scenario, variant: str, opts: dict[str, Any], st: Any = None) -> tuple[Problem, Any]:
    """The fixed data of a run and its static state.

    ``st`` defaults to the shared static state (:func:`tetherlab.statics.static_state`); a test
    may give its own (e.g. a taut straight string, which no scenario can ask for).
    """
    _check_stiffness(scenario, variant)
    flex = flexible_equations(scenario, variant)
    cable = scenario.cable.flexible() if flex else scenario.cable
    sc_static = scenario
    if flex and not scenario.cable.is_flexible:
        sc_static = scenario.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0}})
    try:
        st = static_state(sc_static) if st is None else st
    except StaticsError as exc:
        raise SolverError(NAME, f"no initial static state: {exc}", time=scenario.t_start, step=0) from None

    cur = np.asarray(scenario.environment.current.velocity, dtype=float)
    P = np.ascontiguousarray(parametrization_frame(
        st.tangent, cur, math.radians(float(opts["steep_limit_deg"])), str(opts["parametrization"])))
    prm = np.zeros(K.N_PRM)
    prm[K.P_THETA] = float(opts["theta_t"])
    flg = np.zeros(K.N_FLG, dtype=np.int64)
    flg[K.F_FLEX] = int(flex)
    flg[K.F_FREE] = int(scenario.lower_end_free)
    flg[K.F_LCLAMP] = int((not flex) and scenario.lower_end.bending == "clamped")
    flg[K.F_UCLAMP] = int((not flex) and scenario.winch.bending == "clamped")
    flg[K.F_SWIVEL] = int(scenario.winch.torsion == "swivel")
    flg[K.F_BODY] = int(scenario.lower_end_body)
    vec = np.zeros((K.N_VEC, 3))
    vec[K.V_EZ] = P.T @ np.array([0.0, 0.0, 1.0])

    ell0 = float(scenario.motion.length(scenario.t_start))
    l0 = ell0 / int(scenario.simulation.segments)
    xsc, vsc = _scales(scenario, st, l0, flex)
    pb = Problem(sc=scenario, flex=flex, nc=6 if flex else 12, P=P, lp=load_params(cable, scenario.environment),
                  prm=prm, flg=flg, vec=vec, xsc=xsc, l0=l0, vscale=vsc, opts=opts, body=B.start(scenario, st))
    return pb, st


# ---------------------------------------------------------------------------------------
# initial state
# ---------------------------------------------------------------------------------------

def _nodal_state(pb: Problem, st: Any) -> tuple[FloatArray, FloatArray]:
    """A static state interpolated to the nodes, in the static layout (positions for velocities).

    Also fixes the twist offsets of the two ends (``pb.twist_offset``).

    Parameters
    ----------
    pb : Problem
    st : StaticState
        :func:`tetherlab.statics.static_state` (or any state with ``interpolate``).

    Returns
    -------
    Xs : ndarray, shape (N+1, nc)
        T, (S_n, S_b, M_t, M_n, M_b,) θ, φ, (γ,) x, y, z with P components.
    ds : ndarray, shape (N,)
        Cell lengths, m.
    """
    sc = pb.sc
    P = pb.P
    N = int(sc.simulation.segments)
    s = np.linspace(0.0, float(sc.motion.length(sc.t_start)), N + 1)
    itp = st.interpolate(s)
    tP = itp["tangent"] @ P
    FP = itp["force"] @ P
    MP = itp["moment"] @ P
    r = itp["position"] @ P
    th, ph = G.angles(tP)
    th = np.unwrap(th)
    # twist offsets: global twist of the P frame at γ_P = 0 at both ends
    # a free lower end is swept downstream, so the tangent (pointing up from it) tilts upstream
    tilt = -np.asarray(sc.environment.current.velocity, dtype=float)
    tilt[2] = 0.0
    pb.twist_offset = (G.twist_offset(P, tP[0], tilt), G.twist_offset(P, tP[-1], tilt))
    g0 = np.array(pb.twist_offset)
    gv = 0.0 if sc.lower_end_free else float(sc.motion.roll_angle(sc.t_start))
    # the static state has no torsion: a twist-free frame, γ' = −θ' sin φ (E12 with M_t = 0, per
    # cell), from the vehicle's imposed twist (or the winch's, above a free end)
    dgam = np.concatenate([[0.0], np.cumsum(-np.diff(th) * np.sin(0.5 * (ph[1:] + ph[:-1])))])
    gamma = dgam + (gv - g0[0]) if not sc.lower_end_free else dgam + (-g0[-1] - dgam[-1])
    t, n, b = G.frames(th, ph, gamma)
    T = np.sum(FP * t, axis=1)
    if pb.flex:
        return np.column_stack([T, r, th, ph]), np.diff(s)
    return np.column_stack([
        T, np.sum(FP * n, axis=1), np.sum(FP * b, axis=1),
        np.sum(MP * t, axis=1), np.sum(MP * n, axis=1), np.sum(MP * b, axis=1),
        th, ph, gamma, r,
    ]), np.diff(s)


def _refine_static(pb: Problem, Xs: FloatArray, ds: FloatArray) -> tuple[FloatArray, int, float]:
    """One Newton solve of the static box equations from Xs (pinned–pinned, ends at their supports).

    Returns the refined static-layout state, its Newton iterations and the final scaled residual.
    """
    sc = pb.sc
    P = pb.P
    nn = Xs.shape[0]
    gv = 0.0 if sc.lower_end_free else float(sc.motion.roll_angle(sc.t_start))
    prm = pb.prm.copy()
    prm[K.P_T_LOAD] = sc.t_start
    prm[K.P_GAM_V] = gv - pb.twist_offset[0]
    prm[K.P_GAM_W] = -pb.twist_offset[1]
    flg = pb.flg.copy()
    flg[K.F_STATIC] = 1
    flg[K.F_LCLAMP] = 0  # the static state is pinned–pinned (physics.md §2.5 note 2)
    flg[K.F_UCLAMP] = 0
    if not sc.lower_end_free:
        # torsion-free at the winch (M_t = 0 there, hence everywhere): the static state of the rod
        # without twist; the winch's twist condition is then taken from it (_dynamic_layout)
        flg[K.F_SWIVEL] = 1
    ip = 1 if pb.flex else 9
    vec = pb.vec.copy()
    vec[K.V_RV] = Xs[0, ip:ip + 3]
    vec[K.V_RW] = P.T @ np.asarray(sc.winch.position, dtype=float)
    if not sc.lower_end_free:
        vec[K.V_RV] = P.T @ np.asarray(sc.motion.vehicle_position(sc.t_start), dtype=float)
    rsc = pb.row_scales(nn, static=True)
    args = (Xs.copy(), ds, ds, np.zeros(nn - 1), np.zeros((nn, 3)), pb.lp, P, prm, vec, flg, rsc, pb.bp, pb.fmark)
    return newton(pb, Xs, args, static=True, step=0, time=sc.t_start)


def _dynamic_layout(pb: Problem, Xs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(X, r): the dynamic unknowns at rest (velocities zero) and the positions of a static-layout
    state; the clamp angles become those of this state."""
    ip = 1 if pb.flex else 9
    r = np.ascontiguousarray(Xs[:, ip:ip + 3])
    X = Xs.copy()
    X[:, ip:ip + 3] = 0.0
    ith = 4 if pb.flex else 6
    pb.prm[K.P_TH_V], pb.prm[K.P_PH_V] = X[0, ith], X[0, ith + 1]
    pb.prm[K.P_TH_W], pb.prm[K.P_PH_W] = X[-1, ith], X[-1, ith + 1]
    if not pb.flex and not pb.sc.lower_end_free:  # the winch holds the twist of the torsion-free state
        pb.twist_offset = (pb.twist_offset[0], -float(X[-1, 8]))
    return X, r


def _initial_state(pb: Problem, st: Any) -> tuple[FloatArray, FloatArray, FloatArray, dict[str, Any]]:
    """The shared static state on the nodes, refined by the static box equations.

    Returns
    -------
    X : ndarray, shape (N+1, nc)
        Dynamic-layout unknowns (velocities zero).
    r : ndarray, shape (N+1, 3)
        Node positions, P components.
    ds : ndarray, shape (N,)
        Cell lengths.
    info : dict
        The static refinement's Newton iterations and residual, the tension change it made, N,
        and the shared static solver's method.
    """
    Xs, ds = _nodal_state(pb, st)
    Xr, its, res = _refine_static(pb, Xs, ds)
    X, r = _dynamic_layout(pb, Xr)
    info = {
        "static_newton_iterations": its,
        "static_residual": res,
        "static_tension_change_N": float(np.max(np.abs(Xr[:, 0] - Xs[:, 0]))),
        "statics_method": st.info.get("method"),
    }
    return X, r, ds, info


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
        if tt - keep[-1] > _MERGE_TIMES * dt:
            keep.append(tt)
        else:
            keep[-1] = max(keep[-1], tt)
    return np.array(keep)



def time_step(scenario: Scenario, variant: str = "like-for-like", options: dict[str, Any] | None = None) -> tuple[float, str]:
    """The time step the run will use, s, and how it is chosen (callable before solving).

    The scenario's ``[simulation] dt``. The scenario puts every output time on that grid; should
    an output time fall between two steps, the step before it is shortened to land on it, and
    the smallest step is reported.
    """
    dt = float(scenario.simulation.dt)
    grid = _time_grid(scenario)
    smallest = float(np.min(np.diff(grid))) if grid.size > 1 else dt
    if smallest < dt * (1.0 - 2.0 * _MERGE_TIMES):
        return smallest, f"scenario [simulation] dt = {dt:g} s, shortened to {smallest:.4g} s to land on the output times"
    return dt, "scenario [simulation] dt"


# ---------------------------------------------------------------------------------------
# time stepping
# ---------------------------------------------------------------------------------------


@dataclass
class _March:
    """The state carried from one time level to the next, and the run's diagnostics."""

    X1: FloatArray  # unknowns at the last level, (nn, nc)
    r: FloatArray  # node positions, P components, (nn, 3)
    ds: FloatArray  # cell lengths, (nn − 1,)
    rec: ResultRecorder
    X2: FloatArray | None = None  # the level before (for the predictor)
    dt_prev: float | None = None
    restart: int = 0  # backward-Euler steps still to take after a remesh
    release: int = 0  # backward-Euler steps still to take at a body's release (the body's equation too)
    iters: list[int] = field(default_factory=list)
    inserted: int = 0
    removed: int = 0
    drift: float = 0.0  # largest |r_N − r_winch|, m
    vehicle_drift: float = 0.0  # largest |r_0 − r_vehicle(t)|, m (0 for a free end)
    closure: float = 0.0
    compat: float = 0.0

    def record(self, pb: Problem, t: float) -> None:
        """Add the current level to the Result as output time t."""
        s_nodes = np.concatenate([[0.0], np.cumsum(self.ds)])
        pos, loads, gam = G.snapshot(pb.P, pb.flex, self.X1, self.r)
        twist = gam if gam is not None else np.full(self.X1.shape[0], np.nan)
        self.rec.record(t, float(s_nodes[-1]), s_nodes, pos, loads, twist=twist,
                        vehicle=None if pb.body is None else B.series(pb, self.X1, self.r))
        self.drift = max(self.drift, float(np.linalg.norm(pos[-1] - np.asarray(pb.sc.winch.position))))
        if not pb.sc.lower_end_free and pb.body is None:  # a body's r_v is r(0) itself
            rv = np.asarray(pb.sc.motion.vehicle_position(t), dtype=float)
            self.vehicle_drift = max(self.vehicle_drift, float(np.linalg.norm(pos[0] - rv)))
        c, k = G.closure(pb.flex, pb.lp.axial_stiffness, self.X1, self.r, self.ds)
        self.closure = max(self.closure, c)
        self.compat = max(self.compat, k)


@dataclass
class _Drive:
    """The imposed motion on the step times, evaluated once (vectorised) for the whole run."""

    length: FloatArray  # ℓ(t_k), m
    length_rate: FloatArray  # ℓ̇(t_k), m/s (0 for a free lower end): the step ending at t_k
    roll: FloatArray  # γ_v(t_k), rad (0 for a free lower end)
    vehicle_velocity: FloatArray  # (nt, 3), global, m/s (zeros for a free lower end)
    rate_after: FloatArray | None = None  # ℓ̇(t_k⁺) for the step starting at t_k (None: = length_rate)

    @classmethod
    def on(cls, sc: Scenario, times: FloatArray) -> "_Drive":
        motion = sc.motion
        zero = np.zeros(times.size)
        if sc.lower_end_free:
            return cls(np.asarray(motion.length(times), dtype=float), zero, zero, np.zeros((times.size, 3)))
        rate = np.asarray(motion.length_rate(times), dtype=float)
        after = rate
        if sc.lower_end_body:  # (prescribed runs keep the central difference at a kink too)
            # a kink of a tabulated pay-out on a step time (its central difference is the mean of the
            # two sides): each step takes its own side's rate, so that Δt (ℓ̇⁺_{k−1} + ℓ̇⁻_k)/2 = Δℓ
            h = 1e-4
            left = (motion.length(times) - motion.length(times - h)) / h
            right = (motion.length(times + h) - motion.length(times)) / h
            kink = np.abs(right - left) > _KINK_RATE
            rate, after = np.where(kink, left, rate), np.where(kink, right, rate)
        return cls(np.asarray(motion.length(times), dtype=float), rate,
                   np.asarray(motion.roll_angle(times), dtype=float) * np.ones(times.size),
                   np.asarray(motion.vehicle_velocity(times), dtype=float).reshape(times.size, 3), after)


def _step(pb: Problem, m: _March, drive: _Drive, k: int, t_old: float, t_new: float) -> float:
    """Advance ``m`` from t_old = times[k−1] to t_new = times[k] by one box step; returns the top
    cell's centre speed, m/s."""
    free = pb.sc.lower_end_free
    dt = t_new - t_old
    ds_n = m.ds.copy()
    ds_n[-1] = float(drive.length[k]) - float(np.sum(m.ds[:-1]))
    if ds_n[-1] <= _COLLAPSE_FACTOR * pb.l0:
        raise SolverError(NAME, f"top cell collapsed (l_N = {ds_n[-1]:.3g} m): retrieval faster than one cell per step",
                          time=t_new, step=k)
    cmove = np.zeros(m.ds.size)
    cmove[-1] = (ds_n[-1] - m.ds[-1]) / (2.0 * dt)
    prm = pb.prm.copy()
    prm[K.P_DT] = dt
    prm[K.P_THETA_BODY] = 1.0 if m.release > 0 else prm[K.P_THETA]  # a body: θ_t, but 1 on its release
    if m.restart > 0 or m.release > 0:  # damp the disturbance of the interpolated node (backward-Euler box step)
        prm[K.P_THETA] = 1.0
        m.restart, m.release = max(m.restart - 1, 0), max(m.release - 1, 0)
    prm[K.P_T_LOAD] = prm[K.P_THETA] * t_new + (1.0 - prm[K.P_THETA]) * t_old
    prm[K.P_LDOT_N] = float(drive.length_rate[k])
    prm[K.P_LDOT_O] = float((drive.length_rate if drive.rate_after is None else drive.rate_after)[k - 1])
    prm[K.P_GAM_V] = float(drive.roll[k]) - pb.twist_offset[0]
    prm[K.P_GAM_W] = -pb.twist_offset[1]
    prm[K.P_T_NEW], prm[K.P_T_OLD] = t_new, t_old
    vec = pb.vec.copy()
    vec[K.V_THR] = 0.0 if pb.body is None else pb.body.thrust  # held within the step
    if not free:
        vec[K.V_VV] = pb.P.T @ drive.vehicle_velocity[k]
    nn = m.X1.shape[0]
    if nn not in pb.rsc_cache:  # the dynamic row scales depend on the node count only
        pb.rsc_cache[nn] = pb.row_scales(nn, static=False)
    rsc = pb.rsc_cache[nn]
    if m.X2 is None or m.dt_prev is None:
        X0 = m.X1.copy()
    else:  # linear extrapolation, scaled for unequal steps
        X0 = m.X1 + (m.X1 - m.X2) * (dt / m.dt_prev)
    args = (m.X1, ds_n, m.ds, cmove, m.r, pb.lp, pb.P, prm, vec, pb.flg, rsc, pb.bp, pb.fmark)
    Xn, its, _res = newton(pb, X0, args, static=False, step=k, time=t_new)
    m.iters.append(its)
    r_new = K.advance_positions(Xn, m.X1, m.r, dt, prm[K.P_LDOT_N], prm[K.P_LDOT_O], pb.lp.axial_stiffness, pb.flex)
    m.X2, m.X1, m.r, m.ds, m.dt_prev = m.X1, Xn, r_new, ds_n, dt
    return float(cmove[-1])


def _remesh(pb: Problem, m: _March, cmove_top: float, dt: float) -> None:
    """Variable length: insert or remove a node below the winch (physics.md §3, as M2)."""
    l0 = pb.l0
    ds = m.ds
    assert m.X2 is not None
    if ds[-1] >= INSERT_FACTOR * l0:
        f_new = l0 / ds[-1]
        f_old = min(l0 / (ds[-1] - 2.0 * cmove_top * dt), 1.0)
        m.X1 = np.insert(m.X1, -1, m.X1[-2] + f_new * (m.X1[-1] - m.X1[-2]), axis=0)
        m.X2 = np.insert(m.X2, -1, m.X2[-2] + f_old * (m.X2[-1] - m.X2[-2]), axis=0)
        m.r = np.insert(m.r, -1, m.r[-2] + f_new * (m.r[-1] - m.r[-2]), axis=0)
        m.ds = np.concatenate([ds[:-1], [l0, ds[-1] - l0]])
        m.inserted += 1
        m.restart = int(pb.opts["restart_steps"])
    elif ds[-1] < MERGE_FACTOR * l0 and ds.size > 2:
        m.X1 = np.delete(m.X1, -2, axis=0)
        m.X2 = np.delete(m.X2, -2, axis=0)
        m.r = np.delete(m.r, -2, axis=0)
        m.ds = np.concatenate([ds[:-2], [ds[-2] + ds[-1]]])
        m.removed += 1
        m.restart = int(pb.opts["restart_steps"])
    m.X1 = np.ascontiguousarray(m.X1)
    m.X2 = np.ascontiguousarray(m.X2)
    m.r = np.ascontiguousarray(m.r)


def _march(pb: Problem, m: _March, times: FloatArray, *, progress: bool, label: str) -> None:
    """Step through ``times``, recording every output time of the scenario."""
    outs = pb.sc.output_times()
    out_idx = 0
    while out_idx < outs.size and outs[out_idx] < times[0] - 1e-9:
        out_idx += 1
    if out_idx < outs.size and abs(outs[out_idx] - times[0]) < 1e-9:
        m.record(pb, float(outs[out_idx]))
        out_idx += 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=times.size - 1, desc=label, unit="step", leave=False)
    drive = _Drive.on(pb.sc, times)
    for k in range(1, times.size):
        t_old, t_new = float(times[k - 1]), float(times[k])
        cmove_top = _step(pb, m, drive, k, t_old, t_new)
        _remesh(pb, m, cmove_top, t_new - t_old)
        B.sample(pb, m.X1, m.r, times, k)  # the thrust held from t_new (recorded at t_new)
        while out_idx < outs.size and abs(outs[out_idx] - t_new) < 1e-9 * max(1.0, abs(t_new)):
            m.record(pb, float(outs[out_idx]))
            out_idx += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if out_idx < outs.size:  # pragma: no cover - the time grid hits every output time
        raise SolverError(NAME, f"output time {outs[out_idx]} was not reached", time=float(times[-1]))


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
        Bending (12 unknowns per node; flexible equations for a cable with EI = GJ = 0) or
        flexible (6); default like-for-like.
    options : dict, optional
        See :data:`OPTIONS` (``tetherlab.solvers.run`` passes them validated; they are checked
        again here for direct calls).
    progress : bool
        Show a progress bar.

    Returns
    -------
    Result
        On ``scenario.output_times()``; ``result.stats`` holds the step used and the Newton
        counts; meta the winch drift, the shape closure and the parametrization frame.

    Raises
    ------
    SolverError
        A Newton failure (step, time, residual norm and reason) or an unsupported set-up.
    ScenarioError
        Unknown or invalid options or variant.
    """
    variant = VARIANTS[0] if variant is None else variant
    if variant not in VARIANTS:
        raise ScenarioError(scenario.source, f"{NAME} variant", variant, f"one of {list(VARIANTS)}")
    opts = validate_options(METHOD, options or {}, scenario.source)
    t0 = _time.perf_counter()
    pb, st = _setup(scenario, variant, opts)
    X, r, ds, info = _initial_state(pb, st)
    B.begin(pb, X, r)
    m = _March(X1=X, r=r, ds=ds, rec=ResultRecorder(scenario.sigma()))
    m.release = B.start_steps(pb)  # a released body: its step response, damped like a remesh
    t1 = _time.perf_counter()
    times = _time_grid(scenario)
    _march(pb, m, times, progress=progress, label=f"{NAME}[{variant}]")
    t2 = _time.perf_counter()
    stats = _run_stats(pb, m, scenario, variant, t1 - t0, t2 - t1)
    stats.warnings.extend(str(w) for w in st.info.get("warnings", []))  # e.g. the relaxation fallback
    stats.note_static(st.info)
    stats.warnings.extend(_boundary_check(pb, m))
    meta = _meta(pb, m, variant, opts, info)
    log.info("%s[%s] %s: %d steps, %d Newton iterations, %d Jacobians, %d nodes inserted, %d removed",
             NAME, variant, scenario.name, stats.time_steps, stats.nonlinear_iterations, pb.counts["jacobians"],
             m.inserted, m.removed)
    return m.rec.build(meta, stats)


def _run_stats(
    pb: Problem, m: _March, scenario: Scenario, variant: str, setup_wall: float, stepping_wall: float,
) -> RunStats:
    """The run statistics; the Newton and residual counts include the static refinement of the initial state."""
    dt, rule = time_step(scenario, variant, pb.opts)
    return RunStats(
        dt=dt,
        dt_rule=rule,
        time_steps=len(m.iters),
        nonlinear_iterations=pb.counts["newton"],
        function_evaluations=pb.counts["residuals"],
        nodes_inserted=m.inserted,
        nodes_removed=m.removed,
        setup_wall_time=setup_wall,
        stepping_wall_time=stepping_wall,
        warnings=[],  # every Newton solve converges or raises SolverError; nothing of M3's stops at a cap
        round_off_stalls=int(pb.counts["floor"]),  # line searches accepted at the residual floor
    )


def _boundary_check(pb: Problem, m: _March) -> list[str]:
    """Warnings for ends off their supports or a shape that does not close (positions are
    integrated from the velocities, so they may drift); SolverError beyond the tolerance."""
    ell = float(np.max(pb.sc.motion.length(pb.sc.output_times())))
    out = []
    for what, miss in (("winch end", m.drift), ("vehicle end", m.vehicle_drift), ("shape closure", m.closure)):
        if miss > TOLERANCE * ell:
            raise SolverError(NAME, f"the {what} misses its support by {miss:.3g} m, more than {TOLERANCE:g} ℓ "
                              f"(ℓ = {ell:.4g} m)", residual=miss)
        if miss > _BOUNDARY_WARN * ell:
            out.append(f"the {what} misses its support by {miss:.3g} m (> {_BOUNDARY_WARN:g} ℓ)")
    return out


def _meta(pb: Problem, m: _March, variant: str, opts: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
    """Method-specific diagnostics of the run (the counts are in ``result.stats``)."""
    meta: dict[str, Any] = {
        "method": NAME,
        "variant": variant,
        "equations": "flexible" if pb.flex else "bending",
        "theta_t": float(opts["theta_t"]),
        "options": opts,
        "unknowns_per_node": pb.nc,
        "parametrization_frame": pb.P.tolist(),
        "segments_initial": int(pb.sc.simulation.segments),
        "segments_final": int(m.ds.size),
        "nodes_inserted": m.inserted,
        "nodes_removed": m.removed,
        "nominal_ds_m": pb.l0,
        "winch_drift_m": m.drift,
        "vehicle_drift_m": m.vehicle_drift,
        "shape_closure_m": m.closure,
        "cell_compatibility_max": m.compat,
        "newton_iterations_max": int(np.max(m.iters)) if m.iters else 0,
        "jacobian_evaluations": int(pb.counts["jacobians"]),
        # Newton solves that ended on a stalled line search with the scaled residual below
        # RESIDUAL_FLOOR (converged to round-off; typical of a static case at rest)
        "residual_floor_accepts": int(pb.counts["floor"]),
        "twist_offsets_rad": list(pb.twist_offset),
        **B.meta(pb),
        **info,
    }
    if pb.flex:
        meta["not_modelled"] = list(FLEXIBLE_NOT_MODELLED)
    return meta


METHOD = MethodSpec(
    name=NAME,
    title="M3: the Wang–Sun-style Ablow–Schechter box scheme (centred in s and t, Newton per time level)",
    variants=VARIANTS,
    options=OPTIONS,
    time_step=time_step,
    tolerance=TOLERANCE,
    tolerance_note="tension point by point and shape / ℓ against the closed forms of physics.md §6 "
                   "(catenary in one and two media, N = 40, static cases); 1 % for the two-point cable in a "
                   "current and the tank cases (§6.5, §6.6)",
    models=models,
    solve=solve,
    supports_body=True,
)
