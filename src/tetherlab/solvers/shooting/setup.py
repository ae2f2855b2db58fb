"""M1's set-up: options, validation, the RK4 grid, the node problems and the static start.

The static start (:func:`static_start`) is M1's own static solve (:func:`static_solve`, the
shooting at one node with ∂/∂t dropped) started from the shared static state
:func:`tetherlab.statics.static_state`. When the default segmentation does not converge it is
retried with two and four times the segments from the same shared state; when that fails too,
the shared static state itself, sampled on M1's grid, is the initial time level. Every retry
and the fallback are written into the run's warnings.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import geometric_frame, unit
from tetherlab.loads import LoadParams, load_params
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import Option, OptionSet, SolverError, validate_options
from tetherlab.solvers.shooting import kernel as K
from tetherlab.solvers.shooting.history import _NO_HISTORY
from tetherlab.solvers.shooting.newton import _Shooter
from tetherlab.solvers.shooting.node import NodeProblem, NodeSolution, _NewtonFailure, kappa_length, segment_nodes
from tetherlab.statics import StaticsError, StaticState, static_state

FloatArray = NDArray[np.float64]

NAME = "shooting"

#: the options schema (checked by :func:`tetherlab.solvers.validate_options`)
OPTIONS: tuple[Option, ...] = (
    Option("shooting", str, "auto", "-", "shooting variant (auto: single while κℓ ≤ kappa_l_max, else multiple)",
           choices=("auto", "single", "multiple")),
    Option("kappa_l_max", float, 15.0, "-", "auto rule: single shooting while κℓ ≤ this", low=1.0, high=40.0),
    Option("segment_kappa", float, 8.0, "-", "multiple shooting: segments of length ≲ segment_kappa/κ",
           low=1.0, high=20.0),
    Option("ms_segments", int, 0, "-", "number of multiple-shooting segments (0: from segment_kappa)", low=0, high=500),
    Option("ds", float, 0.25, "m", "largest RK4 step in s", low=1e-4, high=10.0),
    Option("kappa_h_max", float, 0.15, "-", "largest κ·ds of the implicit step (RK4 accuracy on the stiff modes)",
           low=0.01, high=1.0),
    Option("min_steps", int, 40, "-", "fewest RK4 steps along the cable", low=4, high=100_000),
    Option("max_steps", int, 4000, "-", "most RK4 steps along the cable", low=4, high=100_000),
    Option("tol_position", float, 1e-8, "m", "Newton tolerance on the end-position residual (how far an end may "
           "miss its support)", low=1e-13, high=1e-4),
    Option("tol_angle", float, 1e-9, "rad", "Newton tolerance on angle residuals (and moments × ℓ/EI)",
           low=1e-13, high=1e-5),
    Option("tol_continuity", float, 1e-10, "-", "multiple shooting: tolerance on the continuity residuals, "
           "scaled by ℓ, the largest force and EI/ℓ", low=1e-14, high=1e-6),
    Option("max_newton", int, 30, "-", "most Newton iterations per time step", low=1, high=500),
    Option("fd_step", float, 1e-8, "-", "relative step of the forward-difference Jacobian", low=1e-12, high=1e-4),
    Option("reuse_jacobian", bool, True, "-", "reuse the previous (frozen) Jacobian while each Newton iteration halves the residual"),
    Option("inertia", bool, True, "-", "false: the quasi-steady sub-case (drag kept, inertia dropped)"),
)


def check_options(scenario: Scenario, options: dict[str, Any] | None) -> dict[str, Any]:
    """Defaults merged with ``options`` through the shared validator (ScenarioError on a bad one)."""
    return validate_options(OptionSet(NAME, OPTIONS), options, scenario.source)


def numerical_par(opts: dict[str, Any], t: float, dynamic: bool) -> FloatArray:
    """The kernel's numerical parameters at time t (the BDF slots are set per step)."""
    par = np.zeros(K.N_PAR)
    par[K.P_INERTIA] = 1.0 if opts["inertia"] else 0.0
    par[K.P_DYN] = 1.0 if dynamic else 0.0
    par[K.P_TIME] = t
    return par


def mu_n_water(scenario: Scenario) -> float:
    """Normal inertia m + C_a ρ_w A per unit length in water, kg/m (for the κ estimates)."""
    return float(scenario.loads.normal_inertia(np.array([1.0]))[0])


def free_flexible(scenario: Scenario) -> bool:
    """The flexible limit (EI = 0) with a free lower end: F = 0 at the tip (series start)."""
    return scenario.cable.EI == 0.0 and scenario.lower_end_free


#: largest static κℓ = √(T_top/EI)·ℓ of a rod with a free lower end that M1 accepts (see :func:`validate`)
FREE_ROD_KAPPA_L_MAX = 30.0


def validate(scenario: Scenario) -> None:
    """Refuse, before any solving, what M1 cannot represent (ScenarioError says what to use).

    A rod with a free lower end whose bending boundary layer √(EI/T) is a small fraction of
    ℓ (κℓ = √(T_top/EI)·ℓ > :data:`FREE_ROD_KAPPA_L_MAX`, T_top = |W| ℓ the hanging weight)
    is refused: the implicit step makes κ ≈ √(T/EI) at the top, the shooting then needs
    many full-state segments and its Newton iteration stalls (EI = 1e-3 N·m² on the 2.5 m
    tank section, κℓ ≈ 220: no result in 10 min). Its flexible limit EI = 0 is solved instead
    (the series start at the free end), with an error O(√(EI/T)/ℓ) from the neglected bending.
    """
    c = scenario.cable
    if scenario.lower_end_free and c.EI > 0.0:
        ell = float(scenario.motion.length(scenario.t_start))
        Ww, Wa = (abs(float(w)) for w in scenario.loads.net_weight(np.array([1.0, 0.0])))
        dry = min(max(float(scenario.winch.position[2]), 0.0), ell)  # hanging straight down from the top
        W = (Ww * (ell - dry) + Wa * dry) / ell
        kl = math.sqrt(W * ell / c.EI) * ell
        if kl > FREE_ROD_KAPPA_L_MAX:
            EI_min = W * ell**3 / FREE_ROD_KAPPA_L_MAX**2
            raise ScenarioError(
                scenario.source, "[cable] bending_stiffness", c.EI,
                f"bending_stiffness ≥ {EI_min:.3g} N·m² for shooting with a free lower end (here κℓ = √(Wℓ/EI)·ℓ = "
                f"{kl:.0f} > {FREE_ROD_KAPPA_L_MAX:g}: the bending boundary layer √(EI/T) ≈ {ell / kl:.2g} m is too thin "
                f"for its shooting), or bending_stiffness = 0 and torsional_stiffness = 0 (the flexible limit, which "
                f"shooting solves from the free end; bending error O(√(EI/T)/ℓ) ≈ {1.0 / kl:.1g}), or --method lumped or boxfd")
    if c.EI > 0.0 and c.GJ == 0.0 and not scenario.lower_end_free and scenario.winch.torsion == "fixed":
        raise ScenarioError(scenario.source, "[cable] torsional_stiffness", 0.0,
                            "GJ > 0 with a torsion-fixed winch, or [winch] torsion = \"swivel\"")
    if c.EI == 0.0 and (c.drag_binormal != c.drag_normal or c.drag_law == "componentwise"):
        raise ScenarioError(scenario.source, "[cable] drag_binormal", c.drag_binormal,
                            "drag_binormal = drag_normal and the cross-flow law in the flexible limit (no material frame)")


def kappa_l_flexible_free(T: FloatArray, s: FloatArray, mu_n: float, dt: float, c: float) -> float:
    """∫ κ ds of a flexible cable whose tension vanishes at a free end, κ² = c μ_n/(T Δt²).

    κ ∝ 1/√T is singular at the tip (T ≈ g s), but integrable; the midpoint rule on the
    node tensions gives the integral to O(1) at the tip, enough for the segment count.
    """
    Tm = np.maximum(0.5 * (T[1:] + T[:-1]), 1e-12)
    return float(sum(kappa_length(0.0, float(Ti), mu_n, dt, c, float(hi)) for Ti, hi in zip(Tm, np.diff(s))))


def n_rk4_steps(scenario: Scenario, opts: dict[str, Any], ell_max: float, dt: float) -> int:
    """RK4 steps along the cable: ds ≤ ``ds`` and κ·ds ≤ ``kappa_h_max``.

    The implicit step turns the ODE in s into a stiff one with growth rate κ (largest where
    the tension is lowest, estimated from the initial static state); RK4 resolves it to
    O((κ ds)⁴), and this error is fed back through the 1/Δt² of the BDF acceleration. For a
    flexible cable with a free end (T → 0 at the tip) κ is taken at half the largest tension:
    the tip's singular κ ∝ 1/√s spans only the first steps, which the series start covers.
    """
    n = max(int(opts["min_steps"]), math.ceil(ell_max / opts["ds"]))
    st = static_state(scenario)
    T_abs = np.linalg.norm(st.force, axis=1)
    T_min = float(np.min(T_abs))
    mu_n = mu_n_water(scenario)
    if free_flexible(scenario):
        T_min = 0.5 * float(np.max(T_abs))
    elif scenario.cable.EI == 0.0:
        T_min = max(T_min, 1e-6)
    kappa = kappa_length(scenario.cable.EI, T_min, mu_n, dt, 2.25, 1.0)
    n = max(n, math.ceil(ell_max * kappa / opts["kappa_h_max"]))
    if n > opts["max_steps"]:
        raise ScenarioError(scenario.source, "[methods.shooting] max_steps", opts["max_steps"],
                            f"at least {n} RK4 steps (κ = {kappa:.3g} 1/m at Δt = {dt} s, κ·ds ≤ {opts['kappa_h_max']})")
    return n


def make_problem(scenario: Scenario, opts: dict[str, Any], lp: LoadParams, par: FloatArray, t: float, ell: float,
                 n_steps: int, hist: tuple[FloatArray, FloatArray, FloatArray], t_lower_ref: FloatArray,
                 t_upper: FloatArray, static: bool, force_scale: float,
                 breaks: FloatArray | None = None) -> NodeProblem:
    """The node problem at time t (static: both ends pinned, as in the shared statics)."""
    c = scenario.cable
    flexible = c.EI == 0.0
    if scenario.lower_end_free:
        lower = "free"
    else:
        lower = "pinned" if static else scenario.lower_end.bending
    return NodeProblem(
        length=ell, n_steps=n_steps, lower=lower,
        upper_bending="pinned" if static else scenario.winch.bending,
        upper_torsion=scenario.winch.torsion, flexible=flexible,
        r_lower=np.zeros(3) if scenario.lower_end_free else np.asarray(scenario.motion.vehicle_position(t), dtype=float),
        r_upper=np.asarray(scenario.winch.position, dtype=float),
        t_lower_ref=t_lower_ref, t_upper=t_upper,
        twist_lower=0.0 if scenario.lower_end_free else float(scenario.motion.roll_angle(t)),
        lp=lp, par=par, hist=hist, breaks=np.zeros(0) if breaks is None else np.sort(np.asarray(breaks, dtype=float)),
        EI=c.EI, GJ=c.GJ, force_scale=force_scale,
        tol_position=opts["tol_position"], tol_angle=opts["tol_angle"], tol_continuity=opts["tol_continuity"],
    )


# ---------------------------------------------------------------------------------------
# the static solve
# ---------------------------------------------------------------------------------------


def static_solve(scenario: Scenario, options: dict[str, Any] | None = None, *,
                 upper_tangent: FloatArray | None = None, upper_bending: str | None = None,
                 lower_twist: float | None = None, guess: dict[str, FloatArray] | None = None,
                 n_steps: int | None = None, segments: int | None = None,
                 shooter: _Shooter | None = None) -> NodeSolution:
    """M1's own static solve at ``scenario.t_start`` (the shooting at one node with ∂/∂t dropped).

    By default pinned–pinned, started from :func:`tetherlab.statics.static_state`. The
    keywords give other boundary data for tests (e.g. a horizontally clamped cantilever).

    Parameters
    ----------
    scenario : Scenario
    options : dict, optional
        Shooting options (see :data:`OPTIONS`).
    upper_tangent : ndarray, shape (3,), optional
        Clamp tangent at s = ℓ (implies ``upper_bending = "clamped"`` unless given).
    upper_bending : {"clamped", "pinned"}, optional
    lower_twist : float, optional
        γ at the vehicle, rad (default γ_v(t_start)).
    guess : dict, optional
        ``p`` (unknowns at s = 0) and/or ``lower_tangent``: replaces the statics guess.
    n_steps : int, optional
        RK4 steps along the cable (default from the options ``ds`` and ``min_steps``).
    segments : int, optional
        Shooting segments (default: the κℓ rule of the options).
    shooter : _Shooter, optional
        Reused (its counters accumulate the shots).

    Returns
    -------
    NodeSolution

    Raises
    ------
    SolverError
        No convergence (step 0).
    """
    validate(scenario)
    opts = check_options(scenario, options)
    t0 = scenario.t_start
    lp = load_params(scenario)
    par = numerical_par(opts, t0, dynamic=False)
    ell = float(scenario.motion.length(t0))
    if n_steps is None:
        n_steps = max(int(opts["min_steps"]), math.ceil(ell / opts["ds"]))
    if guess is None or "p" not in guess:
        st = static_state(scenario)
        y_low = np.concatenate([st.position[0], st.tangent[0], st.force[0], st.moment[0], np.zeros(3)])
        t_ref = unit(st.tangent[0])
        Fs = max(float(np.max(np.linalg.norm(st.force, axis=1))), 1e-6)
        t_up = unit(st.tangent[-1])
    else:
        st = None
        y_low = None
        t_ref = unit(np.asarray(guess.get("lower_tangent", upper_tangent if upper_tangent is not None else [0, 1, 0]), dtype=float))
        Fs = max(abs(scenario.loads.net_weight(np.array([1.0]))[0]) * ell, scenario.cable.EI / ell**2, 1e-3)
        t_up = t_ref
    if upper_tangent is not None:
        t_up = unit(np.asarray(upper_tangent, dtype=float))
    pb = make_problem(scenario, opts, lp, par, t0, ell, n_steps, _NO_HISTORY, t_ref, t_up, True, Fs)
    if upper_tangent is not None or upper_bending is not None:
        pb.upper_bending = upper_bending or "clamped"
    if lower_twist is not None:
        pb.twist_lower = float(lower_twist)
    if guess is not None and "p" in guess:
        p0 = np.asarray(guess["p"], dtype=float)
        if pb.lower != "free":
            pb.force_scale = max(pb.force_scale, float(np.linalg.norm(p0[0:3])))
    elif pb.flexible:
        p0 = (st.position[0] if pb.lower == "free" else st.force[0]).copy()
    else:
        p0 = pb.p_of_state(y_low)
    if segments is None:
        segments = static_segments(pb, opts, Fs)
    sh = shooter if shooter is not None else _Shooter(opts)
    x0 = p0
    if segments > 1:
        x0 = _interior_guess_from_static(pb, p0, st, segments)
    try:
        x, it, nj, res = sh.solve(pb, x0, segments)
    except _NewtonFailure as exc:
        raise SolverError(NAME, f"static start-up: {exc.reason}", time=t0 + 0.0, step=0, residual=exc.residual) from None
    sol = sh.finish(pb, x, segments)
    sol.iterations, sol.jacobians, sol.residual = it, nj, res
    return sol


def static_segments(pb: NodeProblem, opts: dict[str, Any], T_est: float) -> int:
    """Shooting segments of the static solve by the κℓ rule (κ² = T/EI)."""
    kl = kappa_length(pb.EI, T_est, 0.0, math.inf, 1.0, pb.length)
    if opts["shooting"] == "multiple" or (opts["shooting"] == "auto" and kl > opts["kappa_l_max"]):
        return opts["ms_segments"] or max(2, math.ceil(kl / opts["segment_kappa"]))
    return 1


def _interior_guess_from_static(pb: NodeProblem, p0: FloatArray, st: StaticState | None, segments: int) -> FloatArray:
    """Unknowns for multiple shooting: p0, then the shared static state at the interior nodes."""
    Kseg, nodes = segment_nodes(pb, segments)
    parts = [p0]
    for j in range(1, Kseg):
        s = nodes[j] * pb.h
        if st is None:
            raise ScenarioError(None, "[methods.shooting] shooting", "multiple", "single shooting with a custom guess")
        g = st.interpolate(np.array([s]))
        t = g["tangent"][0]
        n0, _ = geometric_frame(t)
        y = np.concatenate([g["position"][0], t, g["force"][0], g["moment"][0], n0])
        parts.append(y[:pb.ny] if not pb.flexible else np.concatenate([g["position"][0], g["force"][0]]))
    return np.concatenate(parts)


# ---------------------------------------------------------------------------------------
# the static start of a run
# ---------------------------------------------------------------------------------------


def static_start(scenario: Scenario, opts: dict[str, Any], n_steps: int, shooter: _Shooter,
                 warnings: list[str]) -> NodeSolution:
    """The initial time level: M1's static solve, retried with more segments, else the shared state.

    Parameters
    ----------
    scenario : Scenario
    opts : dict
        Validated options.
    n_steps : int
        RK4 steps of the run.
    shooter : _Shooter
        Counts the shots.
    warnings : list of str
        Appended: each retry and the fallback, with the reason.

    Returns
    -------
    NodeSolution

    Raises
    ------
    SolverError
        When neither M1's solve nor the shared static state gives a start.
    """
    try:
        return static_solve(scenario, opts, n_steps=n_steps, shooter=shooter)
    except SolverError as exc:
        first = exc
    except StaticsError as exc:  # no guess: the shared static state itself failed
        raise SolverError(NAME, f"static start-up: the shared static state failed: {exc}",
                          time=scenario.t_start, step=0) from None
    try:
        st = static_state(scenario)
    except StaticsError as exc:
        raise SolverError(NAME, f"static start-up: {first.reason}; the shared static state failed too: {exc}",
                          time=scenario.t_start, step=0, residual=first.residual) from None
    ell = float(scenario.motion.length(scenario.t_start))
    Fs = max(float(np.max(np.linalg.norm(st.force, axis=1))), 1e-6)
    probe = make_problem(scenario, opts, load_params(scenario), numerical_par(opts, scenario.t_start, False),
                         scenario.t_start, ell, n_steps, _NO_HISTORY, unit(st.tangent[0]), unit(st.tangent[-1]), True, Fs)
    base = max(2, static_segments(probe, opts, Fs))
    reason = first.reason.removeprefix("static start-up: ")
    why = reason
    for seg in (2 * base, 4 * base):
        try:
            sol = static_solve(scenario, opts, n_steps=n_steps, segments=seg, shooter=shooter)
        except SolverError as exc:
            reason = exc.reason.removeprefix("static start-up: ")
            continue
        warnings.append(f"static start: M1's own static solve failed with the default segments ({why}); "
                        f"converged with {seg} segments")
        return sol
    warnings.append(f"static start: M1's own static solve failed ({reason}, up to {4 * base} segments); "
                    f"started from the shared static state ({st.info.get('method', 'statics')}) sampled on M1's grid")
    return node_from_static(st, n_steps, flexible=scenario.cable.EI == 0.0)


def node_from_static(st: StaticState, n_steps: int, flexible: bool) -> NodeSolution:
    """The shared static state as a NodeSolution on M1's grid (n_steps + 1 nodes, twist 0)."""
    s = np.linspace(0.0, st.length, n_steps + 1)

    def state_at(sv: FloatArray) -> FloatArray:
        g = st.interpolate(sv)
        if flexible:
            return np.hstack([g["position"], g["force"]])
        n0, _ = geometric_frame(g["tangent"])
        return np.hstack([g["position"], g["tangent"], g["force"], g["moment"], n0])

    y = state_at(s)
    cross_s = np.asarray(st.info.get("crossings", []), dtype=float)
    crossings = np.zeros((0, 1 + y.shape[1]))
    if cross_s.size:
        yc = state_at(cross_s)
        yc[:, 2] = 0.0
        crossings = np.hstack([cross_s[:, None], yc])
    p = y[0, 0:3] if flexible else y[0, 6:9]
    return NodeSolution(s=s, y=y, p=p.copy(), wet_length=st.wet_length, entry_angle=st.entry_angle, iterations=0,
                        jacobians=0, residual=math.nan, segments=0, flexible=flexible, crossings=crossings)
