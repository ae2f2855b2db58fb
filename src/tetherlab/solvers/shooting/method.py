"""M1, the paper's method: backward differences in time, shooting in arc length.

At each time node t_i the rod equations become an ODE in s (physics.md §2.4, Form B:
positions are states, V^i = 𝒟r^i and a^i = 𝒟V^i with BDF1 on the first step and BDF2
after, the history r^{i-1}, r^{i-2}, V^{i-1}, V^{i-2} interpolated in s by cubic splines split
at each level's waterline crossings, where the curvature jumps).
The ODE is integrated from the vehicle end (s = 0) to the winch (s = ℓ) by a compiled
fixed-step RK4 (:mod:`tetherlab.solvers.shooting.kernel`) in global vectors (r, t, F, M and
the material normal d), which avoids the Euler-angle gimbal lock at a vertical tangent; the
medium switches sharply at z = 0 inside the step that crosses the surface.

The unknowns at s = 0 (physics.md §2.6) are found by damped Newton on the winch-end
residuals (position, tangent or moments, twist or torsion), with a forward-difference
Jacobian that is reused (frozen) across steps while it keeps converging (each iteration must
halve the residual, else it is recomputed), a quadratic predictor from the three previous steps
and residuals scaled by their tolerances; the residual evaluation that converges records the
solution, so no extra integration finishes a step. Implicit inertia makes single
shooting ill-conditioned when κℓ is large (EI κ⁴ − T κ² − c μ_n/Δt² = 0); multiple shooting
(segments ≲ 8/κ by default — 12/κ proved too long for the forward-difference Jacobian at
Δt = 0.025 s —, full states at the interior nodes, continuity residuals) is used then, chosen
per step by the κℓ rule (option ``shooting``); in ``auto`` mode a step that fails is retried
with twice and four times the segments. The RK4 step in s keeps κ·ds ≤ 0.15: the implicit
step makes the ODE in s stiff, and the RK4 error ∝ (κ ds)⁴ is fed back through 1/Δt².

Start-up (:func:`.setup.static_start`): the pinned–pinned static state from
:func:`tetherlab.statics.static_state` is the initial guess of M1's own static solve (same
shooting, ∂/∂t dropped), retried with more segments when it does not converge; failing that,
the shared static state itself is the initial level (a warning in ``Result.stats``). The
history starts at rest (r^{-1} = r^{-2} = r^0, V = 0). New material paid out at the winch gets the virtual
history r^j(s) = r_w + (s − ℓ^j) t_w, V^j(s) = V^j(ℓ^j) (physics.md §3).

Boundary conditions (physics.md §2.5): vehicle pinned (M⊥ = 0, tangent unknown) or clamped
(tangent fixed at the static one, moments unknown), twist γ(0) = γ_v(t); or a free lower
end (F = M = 0, position and tangent unknown; M_t ≡ 0, so the twist is a rigid turn, set by
γ(ℓ) = 0 after the solve); or a rigid body (``[lower_end] kind = "body"``, docs/vehicle.md §M1,
:mod:`.body`): pinned or clamped as a vehicle, but each shot solves the body's
BDF-discretised equation of motion for r(0) given the unknown F(0), with M1's BDF weights and
the body's history; the controller updates its held thrust at the sample instants after a step
is accepted. Winch clamped at the static tangent or pinned; torsion
fixed (γ = 0) or swivel (M_t = 0). Flexible limit (EI = GJ = 0): state (r, F), t = F/|F|;
with a free lower end F(0) = 0 and the tip tangent comes from the series F(s) = s g(t₀),
t₀ = g(t₀)/|g(t₀)| (:func:`.kernel.free_tip_tangent`), the unknowns being the tip
position; the shears, moments and twist are then not modelled (NaN).

The declaration :data:`METHOD` lists the options (:data:`.setup.OPTIONS`), the
time step (the scenario's ``[simulation] dt``; M1 outputs at its time nodes) and the
documented tolerance; ``Result.stats`` counts Newton iterations over every solve and, as
function evaluations, the shots (s-integrations of one segment, FD Jacobian columns included).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import load_params
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import MethodSpec, SolverError
from tetherlab.solvers.shooting import kernel as K
from tetherlab.solvers.shooting.body import BodyMarch
from tetherlab.solvers.shooting.history import _History, _history_of, _hv_at, _pack
from tetherlab.solvers.shooting.newton import _Shooter, _solve_with_fallback
from tetherlab.solvers.shooting.node import NodeSolution, _NewtonFailure, kappa_length
from tetherlab.solvers.shooting.setup import (
    NAME,
    OPTIONS,
    check_options,
    free_flexible,
    kappa_l_flexible_free,
    make_problem,
    mu_n_water,
    n_rk4_steps,
    numerical_par,
    static_solve,
    static_start,
    validate,
)
from tetherlab.statics import StaticsError, static_state

__all__ = ["METHOD", "OPTIONS", "VARIANTS", "NodeSolution", "kappa_length", "solve", "static_solve"]

FloatArray = NDArray[np.float64]

VARIANTS: tuple[str, ...] = ("default",)
#: the flexible limit models the tension only (S = M = 0 by assumption, no material frame)
_FLEXIBLE_FIELDS: frozenset[str] = frozenset({"tension"})
#: flexible cable with a free end: the κℓ of the segment rule is this times ∫κ ds. The tip's
#: κ ∝ 1/√s is under-resolved by RK4 in the first segment; measured on the tank case (Δt = 0.1 s,
#: ∫κ ds ≈ 33), segments 2.5 times shorter cut the Newton iterations from 18 to 7 per step
#: and remove every retry
_FREE_TIP_KAPPA_FACTOR = 2.5
#: flexible cable with both ends held: multiple-shooting segments this many times shorter than
#: segment_kappa/κ. Its κ = √(c μ_n/T)/Δt is the inertia of the implicit step (no bending): on
#: issue 10's flexible line (30 m, Δt = 0.1 s, κℓ ≈ 60) 8 segments failed at every step and were
#: retried with 16 (25 Newton iterations, ~950 shots a step); 15 segments converge first time
#: in 4 iterations (90 shots a step), same end tensions
_FLEXIBLE_SEGMENT_FACTOR = 2.0
#: at most this many per-step retry lines in Result.stats.warnings (then a count)
_MAX_RETRY_LINES = 10
#: ``auto`` mode: after a step that needed more segments than the κℓ rule chose, the following
#: steps start with that many for this many steps. Near kappa_l_max the rule's single shooting
#: can fail at every step (case A after 40 s at κℓ ≈ 14.5–15: 5–12 of 20 steps retried, each
#: retry ~30 wasted Newton iterations), so retrying it at each step only wastes the failed tries
_STICKY_STEPS = 50


def _time_step(scenario: Scenario, variant: str, options: dict[str, Any]) -> tuple[float, str]:
    """M1 steps at the scenario's ``[simulation] dt`` (its outputs are its time nodes)."""
    return float(scenario.simulation.dt), "scenario [simulation] dt"


def _models(scenario: Scenario, variant: str) -> frozenset[str]:
    """Every profile field for a rod; the tension only in the flexible limit (EI = 0)."""
    return _FLEXIBLE_FIELDS if scenario.cable.EI == 0.0 else frozenset(PROFILE_FIELDS)


@dataclass
class _TimeGrid:
    """The time nodes of a run and which of them are output times."""

    dt: float
    times: FloatArray  # (n_time + 1,) s
    lengths: FloatArray  # (n_time + 1,) ℓ(t), m
    want: dict[int, float]  # time-node index -> output time, s

    @property
    def n_time(self) -> int:
        return self.times.size - 1


def _time_grid(scenario: Scenario) -> _TimeGrid:
    """Time nodes t_start + i Δt; ScenarioError when an output time is not one of them."""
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
    return _TimeGrid(dt=dt, times=times, lengths=np.asarray(scenario.motion.length(times), dtype=float), want=want)


class _TimeMarch:
    """BDF1 then BDF2 steps from the static start, recording the output times."""

    def __init__(self, scenario: Scenario, opts: dict[str, Any], grid: _TimeGrid, n_steps: int,
                 sol0: NodeSolution) -> None:
        self.sc = scenario
        self.opts = opts
        self.grid = grid
        self.n_steps = n_steps
        self.lp = load_params(scenario)
        self.mu_n_w = mu_n_water(scenario)
        self.flexible = scenario.cable.EI == 0.0
        self.free_flex = free_flexible(scenario)
        self.recorder = ResultRecorder(scenario.sigma())
        self.stats: dict[str, list[Any]] = {"time": [], "iterations": [], "jacobians": [], "residual": [],
                                            "kappa_l": [], "shooting": []}
        self.t_up = sol0.tangent[-1].copy()
        self.t_low = sol0.tangent[0].copy()
        self.hist: list[_History] = [_history_of(sol0, np.zeros((sol0.s.size, 3)),
                                                 np.zeros((sol0.crossings.shape[0], 3)))]
        self.sols: list[NodeSolution] = [sol0]
        self.shooter = _Shooter(opts)
        #: (segments, steps left) after a retried step (see _STICKY_STEPS)
        self.sticky = (0, 0)
        self.Fs = max(float(np.max(np.linalg.norm(sol0.force, axis=1))), 1e-6)
        #: a rigid-body lower end (docs/vehicle.md §M1), started from the shared static state's F(0)
        self.body = (BodyMarch(scenario, grid.times, static_state(scenario).force[0])
                     if scenario.lower_end_body else None)
        self.record(0, sol0)

    def record(self, i: int, sol: NodeSolution) -> None:
        """Store node i if it is an output time (NaN for the fields the flexible limit lacks)."""
        if i not in self.grid.want:
            return
        if self.flexible:
            nan = np.full(sol.s.size, np.nan)
            loads = {"tension": sol.loads(np.zeros(sol.s.size))["tension"]}
            gam = nan
        else:
            gam = sol.twist()
            loads = sol.loads(gam)
        vehicle = None if self.body is None else self.body.series(sol.force[0], at_start=i == 0)
        self.recorder.record(self.grid.want[i], float(sol.s[-1]), sol.s, sol.position, loads, twist=gam,
                             wet_length=sol.wet_length, entry_angle=sol.entry_angle, vehicle=vehicle)

    def _kappa_l(self, bdf2: bool, ell: float) -> float:
        """κℓ of this step from the previous tensions (κ grows with T for a rod, as 1/√T flexible)."""
        prev = self.sols[-1]
        T_prev = np.linalg.norm(prev.force, axis=1)
        c = 2.25 if bdf2 else 1.0
        if self.free_flex:
            return _FREE_TIP_KAPPA_FACTOR * kappa_l_flexible_free(T_prev, prev.s, self.mu_n_w, self.grid.dt, c)
        T_kappa = float(np.min(T_prev)) if self.flexible else float(np.max(T_prev))
        return kappa_length(self.sc.cable.EI, T_kappa, self.mu_n_w, self.grid.dt, c, ell)

    def step(self, i: int) -> None:
        """Solve time node i and push it into the history."""
        dt = self.grid.dt
        t = float(self.grid.times[i])
        ell = float(self.grid.lengths[i])
        bdf2 = i >= 2
        if bdf2:
            cv, w1, w2 = 1.5 / dt, -2.0 / dt, 0.5 / dt
        else:
            cv, w1, w2 = 1.0 / dt, -1.0 / dt, 0.0
        levels = [self.hist[-1], self.hist[-2]] if bdf2 else [self.hist[-1]]
        par = numerical_par(self.opts, t, dynamic=True)
        par[K.P_CV] = cv
        par[K.P_BDF_A] = cv
        par[K.P_HW1] = w1
        par[K.P_HW2] = w2
        pb = make_problem(self.sc, self.opts, self.lp, par, t, ell, self.n_steps, _pack(levels), self.t_low,
                          self.t_up, False, self.Fs, breaks=np.concatenate([lv.cuts for lv in levels]))
        if self.body is not None:
            pb.body = self.body.shot_data(t, dt, bdf2)
            pb.r_lower = self.body.predicted_position(dt)
        kl = self._kappa_l(bdf2, ell)
        mode = self.opts["shooting"]
        if mode == "auto":
            mode = "single" if kl <= self.opts["kappa_l_max"] else "multiple"
        seg_kappa = self.opts["segment_kappa"]
        if self.flexible and not self.free_flex:
            seg_kappa /= _FLEXIBLE_SEGMENT_FACTOR
        segments = 1 if mode == "single" else (self.opts["ms_segments"] or max(2, math.ceil(kl / seg_kappa)))
        sticky, left = self.sticky
        if self.opts["shooting"] == "auto" and not self.opts["ms_segments"] and left > 0 and sticky > segments:
            segments = sticky
        try:
            sol = _solve_with_fallback(self.shooter, pb, self.sols, segments, kl, self.opts)
        except _NewtonFailure as exc:
            how = "single" if segments == 1 else f"multiple shooting, {segments} segments"
            raise SolverError(NAME, f"{exc.reason} ({how}, κℓ = {kl:.3g})", time=t, step=i,
                              residual=exc.residual) from None
        self.sticky = (sol.segments, _STICKY_STEPS) if sol.segments > segments else (sticky, max(left - 1, 0))
        V = cv * sol.position + _hv_at(levels, w1, w2, sol.s)
        xc = sol.crossings
        Vc = cv * xc[:, 1:4] + _hv_at(levels, w1, w2, xc[:, 0]) if xc.shape[0] else np.zeros((0, 3))
        self.hist.append(_history_of(sol, V, Vc))
        if len(self.hist) > 2:
            self.hist.pop(0)
        if self.body is not None:
            r0 = sol.position[0]
            a0, a1, a2 = (1.5, -2.0, 0.5) if bdf2 else (1.0, -1.0, 0.0)
            v0 = (a0 * r0 + a1 * self.body.r_hist[0] + a2 * self.body.r_hist[1]) / dt
            self.body.accept(i, t, r0, v0)
        self.sols.append(sol)
        if len(self.sols) > 3:
            self.sols.pop(0)
        for key, val in (("time", t), ("iterations", sol.iterations), ("jacobians", sol.jacobians),
                         ("residual", sol.residual), ("kappa_l", kl),
                         ("shooting", "single" if sol.segments == 1 else f"multiple:{sol.segments}")):
            self.stats[key].append(val)
        self.record(i, sol)


def solve(scenario: Scenario, *, variant: str | None = None, options: dict[str, Any] | None = None,
          progress: bool = False) -> Result:
    """Run M1 on a scenario (the solver contract of :mod:`tetherlab.solvers`).

    Parameters
    ----------
    scenario : Scenario
    variant : str, optional
        Only ``"default"``.
    options : dict, optional
        See :data:`OPTIONS` (checked by the shared validator; unknown keys raise ScenarioError).
    progress : bool
        tqdm progress bar.

    Returns
    -------
    Result
        Outputs at ``scenario.output_times()``; ``stats`` the run statistics; meta["step_stats"]
        holds per step the time, Newton iterations, Jacobian evaluations, residual
        (max |R|/tol), κℓ and the shooting variant used.

    Raises
    ------
    SolverError
        No convergence, singular Jacobian or a non-finite state, naming step, time, residual.
    ScenarioError
        Unknown variant, invalid options, output times off the time grid (before solving).
    """
    if variant not in (None, "default"):
        raise ScenarioError(scenario.source, "shooting variant", variant, f"one of {list(VARIANTS)}")
    wall0 = _time.perf_counter()
    opts = check_options(scenario, options)
    validate(scenario)
    grid = _time_grid(scenario)
    try:
        n_steps = n_rk4_steps(scenario, opts, float(np.max(grid.lengths)), grid.dt)
    except StaticsError as exc:
        raise SolverError(NAME, f"static start-up: the shared static state failed: {exc}", time=scenario.t_start,
                          step=0) from None
    # the shared static state's own warnings (e.g. its relaxation fallback) are the run's too
    warnings: list[str] = [str(w) for w in static_state(scenario).info.get("warnings", [])]
    start_shooter = _Shooter(opts)
    sol0 = static_start(scenario, opts, n_steps, start_shooter, warnings)
    march = _TimeMarch(scenario, opts, grid, n_steps, sol0)
    wall1 = _time.perf_counter()
    iterator: Any = range(1, grid.n_time + 1)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"shooting {scenario.name}", unit="step", leave=False)
    for i in iterator:
        march.step(i)
    wall2 = _time.perf_counter()
    retries = march.shooter.retries
    warnings += retries[:_MAX_RETRY_LINES]
    if len(retries) > _MAX_RETRY_LINES:
        warnings.append(f"… {len(retries) - _MAX_RETRY_LINES} more time steps retried with more segments")
    stats = RunStats(
        dt=grid.dt, dt_rule=_time_step(scenario, "default", opts)[1], time_steps=grid.n_time,
        nonlinear_iterations=start_shooter.iterations + march.shooter.iterations,
        function_evaluations=start_shooter.shots + march.shooter.shots,
        setup_wall_time=wall1 - wall0, stepping_wall_time=wall2 - wall1, warnings=warnings,
        round_off_stalls=start_shooter.stalls + march.shooter.stalls,
    )
    stats.note_static(static_state(scenario).info)
    st = march.stats
    meta = {
        "method": NAME,
        "scheme": "Form B, BDF1 then BDF2 in time, RK4 in s with a sharp waterline switch",
        "rk4_steps": n_steps,
        "static_start": {"iterations": sol0.iterations, "residual": sol0.residual, "segments": sol0.segments},
        "step_stats": st,
        "shooting_used": sorted(set(st["shooting"])),
        "kappa_l_max": max(st["kappa_l"]) if st["kappa_l"] else None,
        "flexible": march.flexible,
        "not_modelled": ["twist"] if march.flexible else [],
        "body": march.body is not None,
    }
    return march.recorder.build(meta, stats)


METHOD = MethodSpec(
    name=NAME,
    title="M1: the paper's method (BDF in time, shooting in s)",
    variants=VARIANTS,
    options=OPTIONS,
    time_step=_time_step,
    tolerance=1e-4,
    tolerance_note=("end tensions against the closed forms of the elastic two-media catenary and the two-point "
                    "cable in a current (physics.md §6.1, §6.5), default options, run to t = 2 s"),
    models=_models,
    solve=solve,
    supports_body=True,
)
