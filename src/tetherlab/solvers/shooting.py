"""M1, the paper's method: backward differences in time, shooting in arc length.

At each time node t_i the rod equations become an ODE in s (physics.md §2.4, Form B:
positions are states, V^i = 𝒟r^i and a^i = 𝒟V^i with BDF1 on the first step and BDF2
after, the history r^{i-1}, r^{i-2}, V^{i-1}, V^{i-2} interpolated in s by cubic splines split
at each level's waterline crossings, where the curvature jumps).
The ODE is integrated from the vehicle end (s = 0) to the winch (s = ℓ) by a compiled
fixed-step RK4 (:mod:`tetherlab.solvers._shooting_kernel`) in global vectors (r, t, F, M and
the material normal d), which avoids the Euler-angle gimbal lock at a vertical tangent; the
medium switches sharply at z = 0 inside the step that crosses the surface.

The unknowns at s = 0 (physics.md §2.6) are found by damped Newton on the winch-end
residuals (position, tangent or moments, twist or torsion), with a forward-difference
Jacobian that is reused across steps while it keeps converging, a linear predictor from the
two previous steps and residuals scaled by their tolerances. Implicit inertia makes single
shooting ill-conditioned when κℓ is large (EI κ⁴ − T κ² − c μ_n/Δt² = 0); multiple shooting
(segments ≲ 8/κ by default — 12/κ proved too long for the forward-difference Jacobian at
Δt = 0.025 s —, full states at the interior nodes, continuity residuals) is used then, chosen
per step by the κℓ rule (option ``shooting``); in ``auto`` mode a step that fails is retried
with twice and four times the segments. The RK4 step in s keeps κ·ds ≤ 0.15: the implicit
step makes the ODE in s stiff, and the RK4 error ∝ (κ ds)⁴ is fed back through 1/Δt².

Start-up: the pinned–pinned static state from :func:`tetherlab.statics.static_state` is the
initial guess of M1's own static solve (same shooting, ∂/∂t dropped); the history starts at
rest (r^{-1} = r^{-2} = r^0, V = 0). New material paid out at the winch gets the virtual
history r^j(s) = r_w + (s − ℓ^j) t_w, V^j(s) = V^j(ℓ^j) (physics.md §3).

Boundary conditions (physics.md §2.5): vehicle pinned (M⊥ = 0, tangent unknown) or clamped
(tangent fixed at the static one, moments unknown), twist γ(0) = γ_v(t); or a free lower
end (F = M = 0, position and tangent unknown; M_t ≡ 0, so the twist is a rigid turn, set by
γ(ℓ) = 0 after the solve). Winch clamped at the static tangent or pinned; torsion
fixed (γ = 0) or swivel (M_t = 0). Flexible limit (EI = GJ = 0): state (r, F), t = F/|F|.
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import geometric_frame, unit
from tetherlab.loads import LoadParams, load_params
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers import _shooting_kernel as K
from tetherlab.solvers._shooting_history import _NO_HISTORY, _History, _history_of, _hv_at, _pack
from tetherlab.solvers._shooting_newton import _Shooter, _solve_with_fallback
from tetherlab.solvers._shooting_node import NodeProblem, NodeSolution, _NewtonFailure, kappa_length
from tetherlab.statics import static_state

FloatArray = NDArray[np.float64]

VARIANTS: tuple[str, ...] = ("default",)
METHOD = "shooting"

#: option name -> (default, description)
OPTIONS: dict[str, tuple[Any, str]] = {
    "shooting": ("auto", "auto | single | multiple: shooting variant (auto: the κℓ rule)"),
    "kappa_l_max": (15.0, "auto rule: single shooting while κℓ ≤ this"),
    "segment_kappa": (8.0, "multiple shooting: segments of length ≲ segment_kappa/κ"),
    "ms_segments": (0, "number of multiple-shooting segments (0: from segment_kappa)"),
    "ds": (0.25, "largest RK4 step in s, m"),
    "kappa_h_max": (0.15, "largest κ·ds of the implicit step (RK4 accuracy on the stiff modes)"),
    "min_steps": (40, "fewest RK4 steps along the cable"),
    "max_steps": (4000, "most RK4 steps along the cable"),
    "tol_position": (1e-8, "Newton tolerance on the winch position residual, m"),
    "tol_angle": (1e-9, "Newton tolerance on angle residuals (and moments × ℓ/EI), rad"),
    "tol_continuity": (1e-10, "multiple shooting: tolerance on scaled continuity residuals"),
    "max_newton": (30, "largest number of Newton iterations per time step"),
    "fd_step": (1e-8, "relative step of the forward-difference Jacobian"),
    "reuse_jacobian": (True, "reuse the previous Jacobian while Newton keeps converging"),
    "inertia": (True, "false: the quasi-steady sub-case (drag kept, inertia dropped)"),
}


def _check_options(scenario: Scenario, options: dict[str, Any] | None) -> dict[str, Any]:
    opts = {k: v[0] for k, v in OPTIONS.items()}
    for key, value in (options or {}).items():
        if key not in OPTIONS:
            raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value,
                                f"one of the shooting options {sorted(OPTIONS)}")
        default = OPTIONS[key][0]
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "true or false")
        elif isinstance(default, str):
            if value not in ("auto", "single", "multiple"):
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "auto, single or multiple")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "a non-negative integer")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "a positive number")
            value = float(value)
        opts[key] = value
    return opts




# ---------------------------------------------------------------------------------------
# scenario → kernel parameters
# ---------------------------------------------------------------------------------------


def _numerical_par(opts: dict[str, Any], t: float, dynamic: bool) -> FloatArray:
    """The kernel's numerical parameters at time t (BDF slots zero; set per step)."""
    par = np.zeros(K.N_PAR)
    par[K.P_INERTIA] = 1.0 if opts["inertia"] else 0.0
    par[K.P_DYN] = 1.0 if dynamic else 0.0
    par[K.P_TIME] = t
    return par


def _mu_n_water(scenario: Scenario) -> float:
    """Normal inertia m + C_a ρ_w A per unit length in water, kg/m (for the κ estimates)."""
    return float(scenario.loads.normal_inertia(np.array([1.0]))[0])


# ---------------------------------------------------------------------------------------
# the time loop
# ---------------------------------------------------------------------------------------


def _problem(scenario: Scenario, opts: dict[str, Any], lp: LoadParams, par: FloatArray, t: float, ell: float, n_steps: int,
             hist: tuple[FloatArray, FloatArray, FloatArray], t_lower_ref: FloatArray, t_upper: FloatArray, static: bool,
             force_scale: float, breaks: FloatArray | None = None) -> NodeProblem:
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


def _validate(scenario: Scenario) -> None:
    c = scenario.cable
    if c.EI == 0.0 and scenario.lower_end_free:
        raise ScenarioError(scenario.source, "[cable] bending_stiffness", 0.0,
                            "EI > 0 with a free lower end (the flexible limit is singular at T = 0)")
    if c.EI > 0.0 and c.GJ == 0.0 and not scenario.lower_end_free and scenario.winch.torsion == "fixed":
        raise ScenarioError(scenario.source, "[cable] torsional_stiffness", 0.0,
                            "GJ > 0 with a torsion-fixed winch, or [winch] torsion = \"swivel\"")
    if c.EI == 0.0 and (c.drag_binormal != c.drag_normal or c.drag_law == "componentwise"):
        raise ScenarioError(scenario.source, "[cable] drag_binormal", c.drag_binormal,
                            "drag_binormal = drag_normal and the cross-flow law in the flexible limit (no material frame)")


def _n_steps(scenario: Scenario, opts: dict[str, Any], ell_max: float, dt: float) -> int:
    """RK4 steps along the cable: ds ≤ ``ds`` and κ·ds ≤ ``kappa_h_max``.

    The implicit step turns the ODE in s into a stiff one with growth rate κ (largest where
    the tension is lowest, estimated from the initial static state); RK4 resolves it to
    O((κ ds)⁴), and this error is fed back through the 1/Δt² of the BDF acceleration.
    """
    n = max(int(opts["min_steps"]), math.ceil(ell_max / opts["ds"]))
    st = static_state(scenario)
    T_min = float(np.min(np.linalg.norm(st.force, axis=1)))
    mu_n = _mu_n_water(scenario)
    if scenario.cable.EI == 0.0:
        T_min = max(T_min, 1e-6)
    kappa = kappa_length(scenario.cable.EI, T_min, mu_n, dt, 2.25, 1.0)
    n = max(n, math.ceil(ell_max * kappa / opts["kappa_h_max"]))
    if n > opts["max_steps"]:
        raise ScenarioError(scenario.source, "[methods.shooting] max_steps", opts["max_steps"],
                            f"at least {n} RK4 steps (κ = {kappa:.3g} 1/m at Δt = {dt} s, κ·ds ≤ {opts['kappa_h_max']})")
    return n


def static_solve(scenario: Scenario, options: dict[str, Any] | None = None, *,
                 upper_tangent: FloatArray | None = None, upper_bending: str | None = None,
                 lower_twist: float | None = None, guess: dict[str, FloatArray] | None = None,
                 n_steps: int | None = None) -> NodeSolution:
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

    Returns
    -------
    NodeSolution
    """
    _validate(scenario)
    opts = _check_options(scenario, options)
    t0 = scenario.t_start
    lp = load_params(scenario)
    par = _numerical_par(opts, t0, dynamic=False)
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
    pb = _problem(scenario, opts, lp, par, t0, ell, n_steps, _NO_HISTORY, t_ref, t_up, True, Fs)
    if upper_tangent is not None or upper_bending is not None:
        pb.upper_bending = upper_bending or "clamped"
    if lower_twist is not None:
        pb.twist_lower = float(lower_twist)
    if guess is not None and "p" in guess:
        p0 = np.asarray(guess["p"], dtype=float)
        if pb.lower != "free":
            pb.force_scale = max(pb.force_scale, float(np.linalg.norm(p0[0:3])))
    elif pb.flexible:
        p0 = st.force[0].copy()
    else:
        p0 = pb.p_of_state(y_low)
    T_est = Fs
    kl = kappa_length(pb.EI, T_est, 0.0, math.inf, 1.0, ell)
    sh = _Shooter(opts)
    segments = 1
    if opts["shooting"] == "multiple" or (opts["shooting"] == "auto" and kl > opts["kappa_l_max"]):
        segments = opts["ms_segments"] or max(2, math.ceil(kl / opts["segment_kappa"]))
    x0 = p0
    if segments > 1:
        x0 = _interior_guess_from_static(pb, p0, st, segments)
    try:
        x, it, nj, res = sh.solve(pb, x0, segments)
    except _NewtonFailure as exc:
        raise SolverError(METHOD, f"static start-up: {exc.reason}", time=t0 + 0.0, step=0, residual=exc.residual) from None
    sol = sh.finish(pb, x, segments)
    sol.iterations, sol.jacobians, sol.residual = it, nj, res
    return sol


def _interior_guess_from_static(pb: NodeProblem, p0: FloatArray, st: Any, segments: int) -> FloatArray:
    N = pb.n_steps
    Kseg = max(1, min(segments, N // 4))
    nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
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


def solve(scenario: Scenario, *, variant: str | None = None, options: dict[str, Any] | None = None,
          progress: bool = False) -> Result:
    """Run M1 on a scenario (the solver contract of :mod:`tetherlab.solvers`).

    Parameters
    ----------
    scenario : Scenario
    variant : str, optional
        Only ``"default"``.
    options : dict, optional
        See :data:`OPTIONS`; unknown keys raise ScenarioError.
    progress : bool
        tqdm progress bar.

    Returns
    -------
    Result
        Outputs at ``scenario.output_times()``; meta["step_stats"] holds per step the time,
        Newton iterations, Jacobian evaluations, residual (max |R|/tol), κℓ and the
        shooting variant used.

    Raises
    ------
    SolverError
        No convergence, singular Jacobian or a non-finite state, naming step, time, residual.
    ScenarioError
        Unknown or invalid options; output times off the time grid.
    """
    if variant not in (None, "default"):
        raise KeyError(f"method 'shooting' has no variant {variant!r}; it offers {list(VARIANTS)}")
    wall0 = _time.perf_counter()
    opts = _check_options(scenario, options)
    _validate(scenario)
    sim = scenario.simulation
    dt = sim.dt
    t_start = scenario.t_start
    n_time = round((sim.duration + sim.prerun) / dt)
    times = t_start + dt * np.arange(n_time + 1)
    out_times = scenario.output_times()
    out_steps = np.round((out_times - t_start) / dt).astype(int)
    off = np.abs(times[np.clip(out_steps, 0, n_time)] - out_times)
    if np.any(off > 1e-6 * dt) or np.any(out_steps > n_time):
        raise ScenarioError(scenario.source, "[simulation] output_interval", sim.output_interval,
                            f"a multiple of dt = {dt} s (M1 outputs at its time nodes)")
    want = {int(k): float(tt) for k, tt in zip(out_steps, out_times)}

    lengths = np.asarray(scenario.motion.length(times), dtype=float)
    ell_max = float(np.max(lengths))
    n_steps = _n_steps(scenario, opts, ell_max, dt)

    # static start-up (M1's own solve from the shared static state)
    sol0 = static_solve(scenario, options, n_steps=n_steps)
    recorder = ResultRecorder(scenario.sigma())
    stats: dict[str, list[Any]] = {"time": [], "iterations": [], "jacobians": [], "residual": [], "kappa_l": [],
                                   "shooting": []}

    def record(i: int, sol: NodeSolution) -> None:
        if i not in want:
            return
        gam = sol.twist()
        recorder.record(want[i], float(sol.s[-1]), sol.s, sol.position, sol.loads(gam), twist=gam,
                        wet_length=sol.wet_length, entry_angle=sol.entry_angle)

    record(0, sol0)
    t_up = sol0.tangent[-1].copy()
    t_low = sol0.tangent[0].copy()
    lp = load_params(scenario)
    mu_n_w = _mu_n_water(scenario)
    hist: list[_History] = [_history_of(sol0, np.zeros((sol0.s.size, 3)), np.zeros((sol0.crossings.shape[0], 3)))]
    sols: list[NodeSolution] = [sol0]
    shooter = _Shooter(opts)
    Fs = max(float(np.max(np.linalg.norm(sol0.force, axis=1))), 1e-6)
    iterator: Any = range(1, n_time + 1)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"shooting {scenario.name}", unit="step", leave=False)
    for i in iterator:
        t = float(times[i])
        ell = float(lengths[i])
        bdf2 = i >= 2
        if bdf2:
            cv, w1, w2 = 1.5 / dt, -2.0 / dt, 0.5 / dt
        else:
            cv, w1, w2 = 1.0 / dt, -1.0 / dt, 0.0
        levels = [hist[-1], hist[-2]] if bdf2 else [hist[-1]]
        par = _numerical_par(opts, t, dynamic=True)
        par[K.P_CV] = cv
        par[K.P_BDF_A] = cv
        par[K.P_HW1] = w1
        par[K.P_HW2] = w2

        pb = _problem(scenario, opts, lp, par, t, ell, n_steps, _pack(levels), t_low, t_up, False, Fs,
                      breaks=np.concatenate([lv.cuts for lv in levels]))

        # shooting variant by the κℓ rule
        # (κ grows with T for a rod, and as 1/√T in the flexible limit)
        T_prev = np.linalg.norm(sols[-1].force, axis=1)
        T_kappa = float(np.min(T_prev)) if pb.flexible else float(np.max(T_prev))
        kl = kappa_length(pb.EI, T_kappa, mu_n_w, dt, 2.25 if bdf2 else 1.0, ell)
        mode = opts["shooting"]
        if mode == "auto":
            mode = "single" if kl <= opts["kappa_l_max"] else "multiple"
        segments = 1 if mode == "single" else (opts["ms_segments"] or max(2, math.ceil(kl / opts["segment_kappa"])))
        try:
            sol = _solve_with_fallback(shooter, pb, sols, segments, kl, opts)
        except _NewtonFailure as exc:
            raise SolverError(METHOD, f"{exc.reason} ({'single' if segments == 1 else f'multiple shooting, {segments} segments'}, κℓ = {kl:.3g})",
                              time=t, step=i, residual=exc.residual) from None
        it, nj, res = sol.iterations, sol.jacobians, sol.residual
        V = cv * sol.position + _hv_at(levels, w1, w2, sol.s)
        xc = sol.crossings
        Vc = cv * xc[:, 1:4] + _hv_at(levels, w1, w2, xc[:, 0]) if xc.shape[0] else np.zeros((0, 3))
        hist.append(_history_of(sol, V, Vc))
        if len(hist) > 2:
            hist.pop(0)
        sols.append(sol)
        if len(sols) > 3:
            sols.pop(0)
        for key, val in (("time", t), ("iterations", it), ("jacobians", nj), ("residual", res), ("kappa_l", kl),
                         ("shooting", "single" if sol.segments == 1 else f"multiple:{sol.segments}")):
            stats[key].append(val)
        record(i, sol)
    meta = {
        "method": METHOD,
        "scheme": "Form B, BDF1 then BDF2 in time, RK4 in s with a sharp waterline switch",
        "rk4_steps": n_steps,
        "static_start": {"iterations": sol0.iterations, "residual": sol0.residual, "segments": sol0.segments},
        "step_stats": stats,
        "shooting_used": sorted(set(stats["shooting"])),
        "kappa_l_max": max(stats["kappa_l"]) if stats["kappa_l"] else None,
        "newton_iterations_total": int(sum(stats["iterations"])),
        "jacobians_total": int(sum(stats["jacobians"])),
        "solve_wall_time_s": _time.perf_counter() - wall0,
        "flexible": scenario.cable.EI == 0.0,
    }
    return recorder.build(meta)


