"""Accuracy against cost: resolution sweeps, convergence orders, scaling, MoorDyn, regression baselines.

``tetherlab bench`` (:func:`bench_cli`) answers "what accuracy does each method buy for what cost"
with measurements anyone can rerun:

* **Sweeps** (:func:`sweep`): for each method × variant × scenario, runs over the resolution —
  segments N (space) at fixed Δt, and for dynamic scenarios Δt (time) at fixed N — scored against
  the scenario's reference (:func:`target_for`): the closed form of :func:`tetherlab.reference.
  reference_for` when there is one (averaged over its time window, as the reference prescribes),
  otherwise the converged reference of physics.md §8.1 (:func:`tetherlab.compare.
  converged_reference`: M1 at Δt / ``CONVERGED_REFINEMENT``, scored at every output time). Per point: the max relative end-tension error, the RMS
  shape error, the wall time (median of repeats, from ``meta["wall_time_s"]``), steps and
  iterations (whatever the method reports in ``meta``).
* **Orders** (:func:`observed_order`): least-squares slope of log error against log h.
* **Scaling** (:func:`scaling`): wall time per simulated second against N, with the fitted exponent.
* **MoorDyn** (:func:`moordyn_section`): MoorDyn beside M2 at the same N and Δt (speed ratio and
  tension difference), when the optional peer is installed.
* **Report** (:func:`write_report`): ``logs/bench/<timestamp>/results.json`` (machine and package
  versions included), ``table.md`` and PNG plots (Pareto: error against wall time; convergence with
  reference slopes; scaling), all written atomically.
* **Regression baselines** (:func:`compute_baselines`, :func:`check_regression`): per method,
  variant and reference scenario the error metrics at fixed quick resolutions, kept in
  ``comparisons/baselines.json``; ``tests/test_regression.py`` reruns them and fails on growth
  beyond ``REGRESSION_REL_TOL`` relative plus ``REGRESSION_ABS_FLOOR``.

Nothing here knows a method's internals: resolution goes in through
``scenario.override({"simulation": {"segments": N, "dt": Δt}})`` and results come out through the
:class:`~tetherlab.result.Result` contract. Timings are reported, never asserted.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
import platform
import statistics
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_savefig, atomic_write_text, jsonable
from tetherlab.result import Result
from tetherlab.scenario import Scenario, load_scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------
# configuration (named, module-level)
# ---------------------------------------------------------------------------------------

#: repository root (the package is installed editable from ``src/``)
REPO_ROOT: Path = Path(__file__).resolve().parents[2]
#: committed scenario files
SCENARIO_DIR: Path = REPO_ROOT / "comparisons" / "scenarios"
#: the accuracy-regression baselines
BASELINES_PATH: Path = REPO_ROOT / "comparisons" / "baselines.json"
#: default output folder of ``tetherlab bench``
BENCH_LOG_DIR: Path = REPO_ROOT / "logs" / "bench"

#: scenarios of ``bench --quick`` (closed forms only: no converged reference to compute)
QUICK_SCENARIOS: tuple[str, ...] = ("catenary_two_media", "current_two_point")
#: scenarios of a full ``bench``
FULL_SCENARIOS: tuple[str, ...] = (
    "catenary_air",
    "catenary_two_media",
    "current_two_point",
    "catenary_submerged",
    "tank_pinned",
    "paper_acceleration",
)
#: segment counts of the space sweep
QUICK_SEGMENTS: tuple[int, ...] = (10, 20, 40)
FULL_SEGMENTS: tuple[int, ...] = (10, 20, 40, 80, 160)
#: Δt of the time sweep, as factors of the scenario's [simulation] dt (dynamic scenarios only)
#: (halvings, so that every Δt divides the output interval and the reference's output times match)
QUICK_DT_FACTORS: tuple[float, ...] = (1.0, 0.5)
FULL_DT_FACTORS: tuple[float, ...] = (1.0, 0.5, 0.25)
#: methods whose time step is their own documented option rather than [simulation] dt:
#: method -> (option name, meta key of the step it used); the time sweep scales that option
#: (M2: its RK4 step, default a safety factor times the axial stability limit, physics.md §4)
OWN_TIME_STEP: dict[str, tuple[str, str]] = {"lumped": ("dt", "dt_s")}
#: duration of dynamic scenarios in the sweeps, s (None: the scenario's own)
QUICK_DYNAMIC_DURATION: float = 5.0
FULL_DYNAMIC_DURATION: float | None = None
#: the converged reference (physics.md §8.1): M1 at this many times finer Δt
CONVERGED_METHOD: str = "shooting"
CONVERGED_REFINEMENT: int = 8
#: repeats per point (wall time = median); a point slower than REPEAT_WALL_LIMIT s runs once
QUICK_REPEATS: int = 3
FULL_REPEATS: int = 5
REPEAT_WALL_LIMIT: float = 5.0
#: scaling study: N values, scenario (paper geometry and motion, realistic flexible tether: every
#: method's default variant applies), simulated time d (s; each N runs d and 2d)
SCALING_SEGMENTS: tuple[int, ...] = (25, 50, 100, 200)
SCALING_SCENARIO: str = "flexible_tether"
QUICK_SCALING_DURATION: float = 0.5
#: documented method options in the scaling study, which measures the time stepping only: M2's
#: initial relaxation (option relax) is skipped, so its seconds of set-up (and their jitter on a
#: loaded machine) do not swamp the difference wall(2d) − wall(d)
SCALING_OPTIONS: dict[str, dict[str, Any]] = {"lumped": {"relax": False}}
FULL_SCALING_DURATION: float = 1.0
#: MoorDyn beside M2: scenario, N values and the common RK4 step (s), stable for the finest N
MOORDYN_SCENARIO: str = "catenary_submerged"
MOORDYN_SEGMENTS: tuple[int, ...] = (20, 40, 80)
MOORDYN_DT: float = 1.0e-4
#: simulated time d of each MoorDyn / M2 run (None: the scenario's 2 s); runs over d and 2d
QUICK_MOORDYN_DURATION: float | None = None
FULL_MOORDYN_DURATION: float | None = 10.0

#: accuracy regression: (scenario, segments) run at the scenario's dt, per method and variant
#: (tank_pinned is the closed form that also applies with bending: every variant meets one case)
REGRESSION_CASES: tuple[tuple[str, int], ...] = (("catenary_two_media", 20), ("current_two_point", 20), ("tank_pinned", 20))
#: documented method options per (scenario, method) in the regression cases: M2's axial softening
#: (physics.md §4, option EA_numerical), where the true EA would need millions of RK4 steps: on the
#: 30 s tank run (the free-hanging tension does not depend on EA) and in the current (stretch at
#: 11.7 N over 12 m: 1.4e-5 m at 1e7 N)
REGRESSION_OPTIONS: dict[tuple[str, str], dict[str, Any]] = {
    ("tank_pinned", "lumped"): {"EA_numerical": 1.0e6},
    ("current_two_point", "lumped"): {"EA_numerical": 1.0e7},
}
#: ``bench --quick`` uses the regression cases' options (a full bench runs every method as is)
QUICK_METHOD_OPTIONS: dict[tuple[str, str], dict[str, Any]] = REGRESSION_OPTIONS
#: an error may grow by this fraction of its baseline …
REGRESSION_REL_TOL: float = 0.10
#: … plus this absolute floor (relative tension error: 1, shape error: m)
REGRESSION_ABS_FLOOR: dict[str, float] = {"tension_error": 1.0e-4, "shape_error": 1.0e-4}
#: the metrics every point reports
METRICS: tuple[str, ...] = ("tension_error", "shape_error")
#: errors below this are at the reference's own accuracy and excluded from order fits
ORDER_FIT_FLOOR: dict[str, float] = {"tension_error": 1.0e-7, "shape_error": 1.0e-7}

Runner = Callable[..., Result]


# ---------------------------------------------------------------------------------------
# scenarios and targets
# ---------------------------------------------------------------------------------------


def scenario_by_name(name: str | Path) -> Scenario:
    """Load ``comparisons/scenarios/<name>.toml``, or a scenario file by path."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return load_scenario(p)
    return load_scenario(SCENARIO_DIR / f"{name}.toml")


def with_resolution(scenario: Scenario, segments: int | None = None, dt: float | None = None, duration: float | None = None) -> Scenario:
    """The scenario with ``[simulation] segments``, ``dt`` and/or ``duration`` replaced.

    The output interval becomes the nearest whole number of the new Δt (at least one, at most the
    duration).
    """
    sim = scenario.simulation
    ch: dict[str, Any] = {}
    if segments is not None:
        ch["segments"] = int(segments)
    new_dt = float(dt) if dt is not None else sim.dt
    new_dur = float(duration) if duration is not None else sim.duration
    if dt is not None:
        ch["dt"] = new_dt
    if duration is not None:
        ch["duration"] = new_dur
    # the output interval stays a whole number of steps (M1 outputs at its time nodes) and
    # within the duration
    k = max(1, int(round(sim.output_interval / new_dt)))
    if new_dur > 0 and k * new_dt > new_dur * (1 + 1e-9):
        k = max(1, int(math.floor(new_dur / new_dt + 1e-9)))
    if dt is not None or duration is not None:
        ch["output_interval"] = k * new_dt
    return scenario.override({"simulation": ch}) if ch else scenario


def is_static(scenario: Scenario) -> bool:
    """True when nothing is prescribed to move: vehicle at rest (or free), fixed length, no roll.

    A current with a ramp still counts as static: its closed form is the steady state.
    """
    traj_rest = scenario.lower_end_free or scenario.motion.trajectory.kind == "rest"
    return bool(traj_rest and scenario.winch.payout == "fixed" and scenario.motion.roll.rate == 0.0)


@dataclass
class Target:
    """What a method is scored against.

    Attributes
    ----------
    label : str
        Human-readable origin (closed form name, or the converged run's settings).
    kind : {"closed_form", "converged"}
    tension : callable
        ``tension(times (nt,), lengths (nt,), sigma (ns,)) -> (nt, ns)`` in N.
    position : callable or None
        ``position(times, lengths, sigma) -> (nt, ns, 3)`` in m (None: shape not scored).
    window : (float, float) or None
        Scenario-clock window of the output times that are scored (None: all of them).
    average : bool
        Average the method's fields over the window before comparing (the closed forms'
        contract, :attr:`tetherlab.reference.Reference.window`); otherwise the worst time counts.
    info : dict
        Named scalars of the reference (JSON-serialisable).
    """

    label: str
    kind: str
    tension: Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
    position: Callable[[FloatArray, FloatArray, FloatArray], FloatArray] | None
    window: tuple[float, float] | None = None
    average: bool = False
    info: dict[str, Any] = field(default_factory=dict)


def closed_form_target(scenario: Scenario) -> Target | None:
    """The target of :func:`tetherlab.reference.reference_for` (None when there is no closed form).

    Scored as the reference prescribes: the method's end tensions and shape averaged over the
    reference's time window, then compared.
    """
    from tetherlab.reference import reference_for

    ref = reference_for(scenario)
    if ref is None:
        return None

    def tension(times: FloatArray, lengths: FloatArray, sigma: FloatArray) -> FloatArray:
        return np.array([np.asarray(ref.tension(sigma * ell), dtype=float).reshape(-1) for ell in lengths])

    position = None
    if ref.has_position:

        def position(times: FloatArray, lengths: FloatArray, sigma: FloatArray) -> FloatArray:
            return np.array([np.asarray(ref.position(sigma * ell), dtype=float).reshape(-1, 3) for ell in lengths])

    info = {str(k): float(v) for k, v in ref.scalars.items()}
    return Target(
        label=f"{ref.case}: {ref.description}",
        kind="closed_form",
        tension=tension,
        position=position,
        window=(float(ref.window[0]), float(ref.window[1])),
        average=True,
        info=info,
    )


_CONVERGED_CACHE: dict[str, Result] = {}


def converged_result(scenario: Scenario, refinement: int = CONVERGED_REFINEMENT) -> Result:
    """The converged reference of physics.md §8.1, from :func:`tetherlab.compare.converged_reference`
    (M1 at Δt / ``refinement``), cached in-process by scenario content and refinement."""
    from tetherlab.compare import converged_reference

    key = json.dumps([scenario.raw, refinement], sort_keys=True, default=str)
    if key not in _CONVERGED_CACHE:
        _CONVERGED_CACHE[key] = converged_reference(scenario, refinement, method=CONVERGED_METHOD)
    return _CONVERGED_CACHE[key]


def converged_target(scenario: Scenario, refinement: int = CONVERGED_REFINEMENT) -> Target:
    """Target from :func:`converged_result`, scored at every output time (worst time counts)."""
    ref = converged_result(scenario, refinement)

    def _rows(times: FloatArray) -> NDArray[np.int64]:
        idx = np.array([int(np.argmin(np.abs(ref.time - t))) for t in times])
        off = np.abs(ref.time[idx] - times)
        if np.any(off > 1e-9 * max(1.0, float(np.max(np.abs(times))))):
            raise ValueError(f"converged reference has no output at t = {float(times[int(np.argmax(off))]):.6g} s")
        return idx

    def _on(field_: FloatArray, times: FloatArray, sigma: FloatArray) -> FloatArray:
        idx = _rows(times)
        data = field_[idx]
        if sigma.shape == ref.sigma.shape and np.allclose(sigma, ref.sigma):
            return data
        if data.ndim == 2:
            return np.array([np.interp(sigma, ref.sigma, row) for row in data])
        return np.array([[np.interp(sigma, ref.sigma, row[:, k]) for k in range(3)] for row in data]).transpose(0, 2, 1)

    sim = scenario.simulation
    label = f"converged {CONVERGED_METHOD} (N = {sim.segments}, dt = {sim.dt / refinement:g} s)"
    return Target(
        label=label,
        kind="converged",
        tension=lambda t, l, s: _on(ref.tension, t, s),
        position=lambda t, l, s: _on(ref.position, t, s),
        info={"refinement": refinement, "wall_time_s": float(ref.meta.get("wall_time_s", float("nan")))},
    )


def target_for(scenario: Scenario) -> Target:
    """The closed form when there is one, else the converged M1 reference."""
    t = closed_form_target(scenario)
    if t is not None:
        return t
    return converged_target(scenario)


# ---------------------------------------------------------------------------------------
# scoring one Result
# ---------------------------------------------------------------------------------------


def score(result: Result, target: Target) -> dict[str, float]:
    """Error metrics of one Result against a target.

    Returns
    -------
    dict
        ``tension_error``: max over both ends (and, without averaging, over the scored times) of
        |T − T_ref| / |T_ref| (1; at a free end, where T_ref = 0, relative to the other end's
        T_ref); ``shape_error``: RMS over σ (and scored times) of |r − r_ref|
        (m; NaN without a reference shape).

    Raises
    ------
    ValueError
        If no output time falls in the target's window.
    """
    t = result.time
    if target.window is not None:
        eps = 1e-9 * max(1.0, float(np.max(np.abs(t))))
        mask = (t >= target.window[0] - eps) & (t <= target.window[1] + eps)
    else:
        mask = np.ones(t.shape, dtype=bool)
    if not np.any(mask):
        raise ValueError(f"no output time of {result.method} in the reference window {target.window}")
    ends = [0, -1]
    tension = result.tension[mask][:, ends]
    position = result.position[mask]
    times = t[mask]
    lengths = result.length[mask]
    if target.average:
        tension = tension.mean(axis=0, keepdims=True)
        position = position.mean(axis=0, keepdims=True)
        times = times[-1:]
        lengths = lengths.mean(keepdims=True)
    t_ref = target.tension(times, lengths, result.sigma)[:, ends]
    # a free end has T_ref = 0: its error is taken relative to the other end's tension
    scale = np.max(np.abs(t_ref), axis=1, keepdims=True)
    denom = np.where(np.abs(t_ref) > 1e-9 * scale, np.abs(t_ref), scale)
    out = {"tension_error": float(np.max(np.abs(tension - t_ref) / denom))}
    if target.position is not None:
        p_ref = target.position(times, lengths, result.sigma)
        d = np.linalg.norm(position - p_ref, axis=-1)
        out["shape_error"] = float(np.sqrt(np.mean(d**2)))
    else:
        out["shape_error"] = float("nan")
    return out


# ---------------------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------------------


@dataclass
class Point:
    """One run of one method at one resolution, scored."""

    method: str
    variant: str | None
    scenario: str
    sweep: str  # "space" | "time" | "regression"
    segments: int
    dt: float
    h: float  # the swept step: ℓ/N (space) or Δt (time)
    tension_error: float = float("nan")
    shape_error: float = float("nan")
    wall_time_s: float = float("nan")
    wall_times_s: list[float] = field(default_factory=list)
    steps: int | None = None
    iterations: int | None = None
    status: str = "ok"
    error: str | None = None
    target: str = ""
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.method}[{self.variant}]" if self.variant else self.method


def _default_runner() -> Runner:
    from tetherlab.solvers import run

    return run


def solver_counts(meta: dict[str, Any]) -> tuple[int | None, int | None]:
    """(steps, iterations) a method reports in its meta: :func:`tetherlab.compare.solver_counts`."""
    from tetherlab.compare import solver_counts as _counts

    return _counts(meta)


def run_point(
    scenario: Scenario,
    method: str,
    variant: str | None,
    target: Target,
    *,
    sweep: str,
    h: float,
    repeats: int = 1,
    runner: Runner | None = None,
    options: dict[str, Any] | None = None,
) -> Point:
    """Run one method at the scenario's resolution ``repeats`` times and score it.

    A run slower than :data:`REPEAT_WALL_LIMIT` is not repeated. A method failure (any exception)
    gives a Point with ``status="failed"`` and the message, never a number.
    """
    runner = runner or _default_runner()
    sim = scenario.simulation
    pt = Point(method=method, variant=variant, scenario=scenario.name, sweep=sweep, segments=sim.segments, dt=sim.dt, h=h,
               target=target.label, options=dict(options or {}))
    result: Result | None = None
    try:
        for k in range(max(1, repeats)):
            result = runner(scenario, method, variant=variant, options=options)
            pt.wall_times_s.append(float(result.meta.get("wall_time_s", float("nan"))))
            if pt.wall_times_s[-1] > REPEAT_WALL_LIMIT:
                break
        assert result is not None
        pt.wall_time_s = float(statistics.median(pt.wall_times_s))
        pt.steps, pt.iterations = solver_counts(result.meta)
        m = score(result, target)
        pt.tension_error = m["tension_error"]
        pt.shape_error = m["shape_error"]
        if not math.isfinite(pt.tension_error):
            raise ValueError("the tension error is not finite")
    except Exception as exc:  # a failing method is reported, the others still run
        pt.status = "failed"
        pt.error = f"{type(exc).__name__}: {exc}"
        log.warning("%s on %s (N = %d, dt = %g) failed: %s", pt.label, scenario.name, pt.segments, pt.dt, pt.error)
    return pt


def sweep(
    scenario: Scenario,
    method: str,
    variant: str | None,
    target: Target,
    *,
    segments: Sequence[int] = QUICK_SEGMENTS,
    dt_factors: Sequence[float] = (),
    repeats: int = 1,
    warmup: bool = True,
    runner: Runner | None = None,
    options: dict[str, Any] | None = None,
) -> list[Point]:
    """Space sweep (N at the scenario's Δt) and, if ``dt_factors``, time sweep (Δt at its N).

    Parameters
    ----------
    warmup : bool
        Run the coarsest point once untimed first (JIT compilation, caches).
    """
    runner = runner or _default_runner()
    ell = float(scenario.motion.length(scenario.t_start))
    points: list[Point] = []
    if warmup and segments:
        try:
            runner(with_resolution(scenario, segments=min(segments)), method, variant=variant, options=options)
        except Exception:  # reported by the timed run below
            pass
    for n in segments:
        sc = with_resolution(scenario, segments=n)
        points.append(run_point(sc, method, variant, target, sweep="space", h=ell / n, repeats=repeats, runner=runner, options=options))
    dt0 = scenario.simulation.dt
    own = OWN_TIME_STEP.get(method)
    own_dt = None
    if own is not None and dt_factors:
        try:  # the method's own default step, read from its meta
            res = runner(scenario, method, variant=variant, options=options)
            own_dt = float(res.meta[own[1]])
        except Exception as exc:
            log.warning("%s: could not read its own time step (%s)", method, exc)
    for f in dt_factors:
        sc = with_resolution(scenario, dt=dt0 * f)
        opts = dict(options or {})
        h = dt0 * f
        if own_dt is not None:
            opts[own[0]] = own_dt * f
            h = own_dt * f
        points.append(run_point(sc, method, variant, target, sweep="time", h=h, repeats=repeats, runner=runner, options=opts))
    return points


def observed_order(points: Iterable[Point], metric: str = "tension_error", sweep_kind: str = "space") -> float:
    """Least-squares slope of log(error) against log(h) over the successful points of one sweep.

    Points with an error below :data:`ORDER_FIT_FLOOR` are left out. NaN with fewer than two.
    """
    pts = [p for p in points if p.sweep == sweep_kind and p.status == "ok"]
    h = np.array([p.h for p in pts], dtype=float)
    e = np.array([getattr(p, metric) for p in pts], dtype=float)
    ok = np.isfinite(e) & (e > ORDER_FIT_FLOOR[metric]) & (h > 0)
    if np.count_nonzero(ok) < 2 or np.unique(h[ok]).size < 2:
        return float("nan")
    slope = np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0]
    return float(slope)


def pareto_front(points: Sequence[Point], metric: str = "tension_error") -> list[Point]:
    """Points not dominated in (wall time, error): nothing else is both faster and more accurate."""
    ok = [p for p in points if p.status == "ok" and math.isfinite(getattr(p, metric)) and math.isfinite(p.wall_time_s)]
    front = []
    for p in ok:
        dominated = any(
            (q.wall_time_s <= p.wall_time_s and getattr(q, metric) <= getattr(p, metric))
            and (q.wall_time_s < p.wall_time_s or getattr(q, metric) < getattr(p, metric))
            for q in ok
        )
        if not dominated:
            front.append(p)
    return sorted(front, key=lambda p: p.wall_time_s)


# ---------------------------------------------------------------------------------------
# scaling
# ---------------------------------------------------------------------------------------


@dataclass
class ScalingRow:
    """Cost per simulated second at one N.

    ``cost_per_sim_s`` is the marginal cost (wall(2d) − wall(d)) / d, which leaves out what does
    not grow with the simulated time (static state, relaxation, set-up); ``total_per_sim_s`` is
    wall(2d) / 2d. Both wall times are medians of repeats.
    """

    method: str
    variant: str | None
    segments: int
    duration: float
    wall_time_s: float
    wall_time_double_s: float
    cost_per_sim_s: float
    total_per_sim_s: float
    status: str = "ok"
    error: str | None = None


def _median_wall(runner: Runner, sc: Scenario, method: str, variant: str | None, repeats: int) -> float:
    walls = []
    for _ in range(max(1, repeats)):
        res = runner(sc, method, variant=variant, options=SCALING_OPTIONS.get(method))
        walls.append(float(res.meta.get("wall_time_s", float("nan"))))
        if walls[-1] > REPEAT_WALL_LIMIT:
            break
    return float(statistics.median(walls))


def scaling(
    methods: Sequence[tuple[str, str | None]],
    *,
    scenario: Scenario | None = None,
    segments: Sequence[int] = SCALING_SEGMENTS,
    duration: float = QUICK_SCALING_DURATION,
    repeats: int = 1,
    runner: Runner | None = None,
) -> tuple[list[ScalingRow], dict[str, float]]:
    """Wall time per simulated second against N for each method, and the fitted exponent p in
    cost ∝ N^p (least squares on log–log of the marginal cost).

    Each N runs over ``duration`` and ``2 × duration`` (see :class:`ScalingRow`), with the options
    of :data:`SCALING_OPTIONS`.

    Returns
    -------
    rows : list of ScalingRow
    exponents : dict
        ``"method[variant]" -> p`` (NaN with fewer than two successful points).
    """
    runner = runner or _default_runner()
    base = scenario if scenario is not None else scenario_by_name(SCALING_SCENARIO)
    rows: list[ScalingRow] = []
    exps: dict[str, float] = {}
    for method, variant in methods:
        label = f"{method}[{variant}]" if variant else method
        try:  # warm-up (JIT), untimed
            runner(with_resolution(base, segments=min(segments), duration=duration), method, variant=variant,
                   options=SCALING_OPTIONS.get(method))
        except Exception:
            pass
        mrows = []
        for n in segments:
            try:
                w1 = _median_wall(runner, with_resolution(base, segments=n, duration=duration), method, variant, repeats)
                w2 = _median_wall(runner, with_resolution(base, segments=n, duration=2 * duration), method, variant, repeats)
                marginal = (w2 - w1) / duration
                row = ScalingRow(method, variant, n, duration, w1, w2, marginal if marginal > 0 else float("nan"), w2 / (2 * duration))
                if not marginal > 0:
                    row.error = "wall time did not grow with the simulated time (timing noise)"
            except Exception as exc:
                nan = float("nan")
                row = ScalingRow(method, variant, n, duration, nan, nan, nan, nan, "failed", f"{type(exc).__name__}: {exc}")
                log.warning("scaling: %s at N = %d failed: %s", label, n, row.error)
            mrows.append(row)
        rows.extend(mrows)
        good = [r for r in mrows if r.status == "ok" and math.isfinite(r.cost_per_sim_s)]
        if len(good) >= 2:
            exps[label] = float(np.polyfit(np.log([r.segments for r in good]), np.log([r.cost_per_sim_s for r in good]), 1)[0])
        else:
            exps[label] = float("nan")
    return rows, exps


# ---------------------------------------------------------------------------------------
# MoorDyn beside M2
# ---------------------------------------------------------------------------------------


def moordyn_section(
    segments: Sequence[int] = MOORDYN_SEGMENTS,
    dt: float = MOORDYN_DT,
    repeats: int = 3,
    scenario: Scenario | None = None,
    duration: float | None = None,
) -> dict[str, Any]:
    """MoorDyn and M2 at the same N and Δt on the submerged catenary; or why it was skipped.

    Returns
    -------
    dict
        ``status`` ("ok" | "skipped" | "failed"), ``reason``, ``rows`` (see
        :func:`tetherlab.peers.moordyn_peer.compare_with_lumped`) and the closed-form end tensions.
    """
    from tetherlab.peers.moordyn_peer import compare_with_lumped, moordyn_available
    from tetherlab.solvers import available_methods

    if not moordyn_available():
        return {"status": "skipped", "reason": "moordyn is not installed (pip install tetherlab[peers])", "rows": []}
    if "lumped" not in available_methods():
        return {"status": "skipped", "reason": "the lumped method (M2) does not import", "rows": []}
    sc = scenario if scenario is not None else scenario_by_name(MOORDYN_SCENARIO)
    out: dict[str, Any] = {"status": "ok", "reason": None, "scenario": sc.name, "dt": dt, "rows": []}
    tgt = closed_form_target(sc)
    if tgt is not None:
        ell = np.array([float(sc.motion.length(sc.t_start))])
        tt = tgt.tension(np.zeros(1), ell, np.array([0.0, 1.0]))[0]
        out["closed_form_tension_lower"], out["closed_form_tension_upper"] = float(tt[0]), float(tt[1])
    try:
        for n in segments:
            row = compare_with_lumped(sc, n, dt, repeats=repeats, duration=duration)
            if tgt is not None:
                row["lumped_vs_closed_form"] = max(
                    abs(row["tension_lower_lumped"] / out["closed_form_tension_lower"] - 1),
                    abs(row["tension_upper_lumped"] / out["closed_form_tension_upper"] - 1),
                )
                row["moordyn_vs_closed_form"] = max(
                    abs(row["tension_lower_moordyn"] / out["closed_form_tension_lower"] - 1),
                    abs(row["tension_upper_moordyn"] / out["closed_form_tension_upper"] - 1),
                )
            out["rows"].append(row)
    except Exception as exc:
        out["status"] = "failed"
        out["reason"] = f"{type(exc).__name__}: {exc}"
        log.warning("MoorDyn comparison failed: %s", out["reason"])
    return out


# ---------------------------------------------------------------------------------------
# the whole bench
# ---------------------------------------------------------------------------------------


@dataclass
class BenchConfig:
    """What one bench run covers (see the module constants for the defaults)."""

    methods: list[tuple[str, str | None]]
    scenarios: list[str]
    segments: tuple[int, ...] = QUICK_SEGMENTS
    dt_factors: tuple[float, ...] = QUICK_DT_FACTORS
    dynamic_duration: float | None = QUICK_DYNAMIC_DURATION
    repeats: int = QUICK_REPEATS
    scaling_segments: tuple[int, ...] = SCALING_SEGMENTS
    scaling_duration: float = QUICK_SCALING_DURATION
    moordyn_segments: tuple[int, ...] = MOORDYN_SEGMENTS
    quick: bool = True
    #: documented method options per (scenario, method); shown in the table
    method_options: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    moordyn_duration: float | None = QUICK_MOORDYN_DURATION

    @classmethod
    def default(cls, methods: Sequence[str] | None = None, scenarios: Sequence[str] | None = None, quick: bool = True) -> "BenchConfig":
        """Every available method and each of its variants, on the quick or full scenario set."""
        return cls(
            methods=method_variants(methods),
            scenarios=list(scenarios) if scenarios else list(QUICK_SCENARIOS if quick else FULL_SCENARIOS),
            segments=QUICK_SEGMENTS if quick else FULL_SEGMENTS,
            dt_factors=QUICK_DT_FACTORS if quick else FULL_DT_FACTORS,
            dynamic_duration=QUICK_DYNAMIC_DURATION if quick else FULL_DYNAMIC_DURATION,
            repeats=QUICK_REPEATS if quick else FULL_REPEATS,
            scaling_segments=SCALING_SEGMENTS,
            scaling_duration=QUICK_SCALING_DURATION if quick else FULL_SCALING_DURATION,
            moordyn_segments=MOORDYN_SEGMENTS,
            quick=quick,
            method_options=dict(QUICK_METHOD_OPTIONS) if quick else {},
            moordyn_duration=QUICK_MOORDYN_DURATION if quick else FULL_MOORDYN_DURATION,
        )


def method_variants(methods: Sequence[str] | None = None) -> list[tuple[str, str | None]]:
    """(method, variant) pairs for the given (default: all available) methods, every variant."""
    from tetherlab.solvers import available_methods, variants

    names = list(methods) if methods else available_methods()
    out: list[tuple[str, str | None]] = []
    for name in names:
        for v in variants(name):
            out.append((name, None if v == "default" else v))
    return out


def run_bench(config: BenchConfig, runner: Runner | None = None, with_moordyn: bool = True) -> dict[str, Any]:
    """Run sweeps, orders, scaling and the MoorDyn comparison; return the JSON-ready report."""
    runner = runner or _default_runner()
    points: list[Point] = []
    targets: dict[str, dict[str, Any]] = {}
    for name in config.scenarios:
        sc = scenario_by_name(name)
        dynamic = not is_static(sc)
        if dynamic and config.dynamic_duration is not None and sc.simulation.duration > config.dynamic_duration:
            sc = with_resolution(sc, duration=config.dynamic_duration)
        try:
            tgt = target_for(sc)
        except Exception as exc:
            log.warning("no reference for %s: %s", name, exc)
            targets[sc.name] = {"label": None, "error": f"{type(exc).__name__}: {exc}"}
            continue
        targets[sc.name] = {"label": tgt.label, "kind": tgt.kind, "info": tgt.info}
        for method, variant in config.methods:
            points.extend(
                sweep(
                    sc,
                    method,
                    variant,
                    tgt,
                    segments=config.segments,
                    dt_factors=config.dt_factors if dynamic else (),
                    repeats=config.repeats,
                    runner=runner,
                    options=config.method_options.get((name, method)),
                )
            )
    orders = []
    for name in dict.fromkeys(p.scenario for p in points):
        for method, variant in config.methods:
            mine = [p for p in points if p.scenario == name and p.method == method and p.variant == variant]
            for kind in ("space", "time"):
                if not any(p.sweep == kind for p in mine):
                    continue
                orders.append(
                    {
                        "scenario": name,
                        "method": method,
                        "variant": variant,
                        "sweep": kind,
                        **{f"order_{m}": observed_order(mine, m, kind) for m in METRICS},
                    }
                )
    srows: list[ScalingRow] = []
    exps: dict[str, float] = {}
    if config.scaling_segments:
        default_variants = []
        seen = set()
        for method, variant in config.methods:
            if method not in seen:
                seen.add(method)
                default_variants.append((method, variant))
        srows, exps = scaling(
            default_variants, segments=config.scaling_segments, duration=config.scaling_duration, repeats=config.repeats, runner=runner
        )
    md = (
        moordyn_section(segments=config.moordyn_segments, repeats=config.repeats, duration=config.moordyn_duration)
        if with_moordyn and config.moordyn_segments
        else {"status": "skipped", "reason": "not requested", "rows": []}
    )
    return {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine_info(),
        "versions": package_versions(),
        "config": jsonable({**asdict(config), "method_options": {f"{k[0]}/{k[1]}": v for k, v in config.method_options.items()}}),
        "targets": targets,
        "points": [jsonable(asdict(p)) for p in points],
        "orders": jsonable(orders),
        "scaling": {"rows": [jsonable(asdict(r)) for r in srows], "exponents": jsonable(exps)},
        "moordyn": jsonable(md),
    }


# ---------------------------------------------------------------------------------------
# report: JSON, Markdown, plots
# ---------------------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    """Platform, CPU and the BLAS-related environment of this run."""
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "OPENBLAS_L2_SIZE": os.environ.get("OPENBLAS_L2_SIZE"),
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def package_versions() -> dict[str, str | None]:
    """Versions of tetherlab and the packages whose code is timed."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for pkg in ("tetherlab", "numpy", "scipy", "numba", "mujoco", "dm-control", "moordyn", "matplotlib"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out




def _fmt(v: Any, spec: str = ".3e") -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return format(v, spec) if math.isfinite(v) else "—"
    return str(v)


def markdown_report(report: dict[str, Any]) -> str:
    """The Markdown tables of a bench report: Pareto table per scenario, orders, scaling, MoorDyn."""
    out = [f"# tetherlab bench — {report['created']}", ""]
    m = report["machine"]
    out.append(f"Machine: {m['processor']} ({m['cpu_count']} cores), Python {m['python']}; "
               + ", ".join(f"{k} {v}" for k, v in report["versions"].items() if v))
    out.append("")
    pts = [Point(**p) if not isinstance(p, Point) else p for p in report["points"]]
    for name in dict.fromkeys(p.scenario for p in pts):
        tgt = report["targets"].get(name, {})
        out += [f"## {name}", "", f"Reference: {tgt.get('label')} ({tgt.get('kind')})", ""]
        mine = [p for p in pts if p.scenario == name]
        front = {id(p) for p in pareto_front([_nan_safe(p) for p in mine])}
        out.append("| method | sweep | N | Δt (s) | max rel. end-tension error | RMS shape error (m) | wall time (s) | steps | iterations | Pareto | options |")
        out.append("|---|---|---:|---:|---:|---:|---:|---:|---:|:-:|---|")
        safe = [_nan_safe(p) for p in mine]
        for p in safe:
            if p.status != "ok":
                out.append(f"| {p.label} | {p.sweep} | {p.segments} | {p.dt:g} | failed: {p.error} | | | | | | {_opts(p)} |")
                continue
            out.append(
                f"| {p.label} | {p.sweep} | {p.segments} | {p.dt:g} | {_fmt(p.tension_error)} | {_fmt(p.shape_error)} | "
                f"{_fmt(p.wall_time_s, '.4f')} | {_fmt(p.steps)} | {_fmt(p.iterations)} | {'★' if id(p) in front else ''} | {_opts(p)} |"
            )
        out.append("")
    if report["orders"]:
        out += ["## Observed orders (slope of log error against log h)", ""]
        out.append("| scenario | method | sweep | order (end tension) | order (shape) |")
        out.append("|---|---|---|---:|---:|")
        for o in report["orders"]:
            lab = f"{o['method']}[{o['variant']}]" if o["variant"] else o["method"]
            out.append(f"| {o['scenario']} | {lab} | {o['sweep']} | {_fmt(o['order_tension_error'], '.2f')} | {_fmt(o['order_shape_error'], '.2f')} |")
        out.append("")
    sc = report["scaling"]
    if sc["rows"]:
        out += ["## Scaling: marginal wall time per simulated second against N", "",
                f"Scenario {SCALING_SCENARIO}; (wall(2d) − wall(d)) / d, set-up and relaxation excluded; "
                f"options {SCALING_OPTIONS}.", ""]
        ns = sorted({r["segments"] for r in sc["rows"]})
        out.append("| method | " + " | ".join(f"N = {n}" for n in ns) + " | exponent p (cost ∝ N^p) |")
        out.append("|---|" + "---:|" * (len(ns) + 1))
        labels = dict.fromkeys((r["method"], r["variant"]) for r in sc["rows"])
        for method, variant in labels:
            lab = f"{method}[{variant}]" if variant else method
            cells = []
            for n in ns:
                r = next((r for r in sc["rows"] if r["method"] == method and r["variant"] == variant and r["segments"] == n), None)
                cells.append(_fmt(r["cost_per_sim_s"], ".4g") if r and r["status"] == "ok" else "failed")
            out.append(f"| {lab} | " + " | ".join(cells) + f" | {_fmt(sc['exponents'].get(lab), '.2f')} |")
        out.append("")
    md = report["moordyn"]
    out += ["## MoorDyn beside M2 (lumped), same N and Δt", ""]
    if md["status"] != "ok":
        out += [f"{md['status']}: {md.get('reason')}", ""]
    else:
        d_ = md["rows"][0].get("duration") if md["rows"] else None
        out.append(f"Scenario {md['scenario']}, Δt = {md['dt']:g} s, d = {_fmt(d_, 'g')} s; closed-form end tensions "
                   f"{_fmt(md.get('closed_form_tension_lower'), '.4f')} / {_fmt(md.get('closed_form_tension_upper'), '.4f')} N.")
        out.append("")
        out.append("Speed: cost of the time stepping per simulated second, each code's initial equilibrium excluded "
                   "(M2: (wall(2d) − wall(d))/d; MoorDyn: time in its Step calls / d); totals over d include it.")
        out.append("")
        out.append("| N | M2 (s/s) | MoorDyn (s/s) | M2 / MoorDyn | M2 total (s) | MoorDyn total (s) | T lower M2 / MD (N) | T upper M2 / MD (N) | rel. diff | M2 vs closed form | MD vs closed form |")
        out.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in md["rows"]:
            out.append(
                f"| {r['segments']} | {_fmt(r['marginal_lumped_s_per_s'], '.4f')} | {_fmt(r['marginal_moordyn_s_per_s'], '.4f')} | "
                f"{_fmt(r['speed_ratio'], '.2f')} | {r['wall_lumped_s']:.4f} | {r['wall_moordyn_s']:.4f} | "
                f"{r['tension_lower_lumped']:.4f} / {r['tension_lower_moordyn']:.4f} | {r['tension_upper_lumped']:.4f} / {r['tension_upper_moordyn']:.4f} | "
                f"{r['tension_rel_diff']:.2e} | {_fmt(r.get('lumped_vs_closed_form'), '.2e')} | {_fmt(r.get('moordyn_vs_closed_form'), '.2e')} |"
            )
        out.append("")
    return "\n".join(out) + "\n"


def _opts(p: Point) -> str:
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in (p.options or {}).items())


def _nan_safe(p: Point) -> Point:
    """JSON turns NaN into None; turn it back for arithmetic."""
    for name in ("tension_error", "shape_error", "wall_time_s", "h", "dt"):
        if getattr(p, name) is None:
            setattr(p, name, float("nan"))
    return p


def write_plots(report: dict[str, Any], out_dir: Path) -> list[Path]:
    """Pareto (error against wall time) and convergence (error against h, with slope-1 and
    slope-2 guides and the observed orders) per scenario, and the scaling plot. PNG, atomic."""
    from matplotlib.figure import Figure

    paths: list[Path] = []
    pts = [_nan_safe(Point(**p)) for p in report["points"]]
    for name in dict.fromkeys(p.scenario for p in pts):
        mine = [p for p in pts if p.scenario == name and p.status == "ok"]
        labels = list(dict.fromkeys(p.label for p in mine))
        # Pareto
        fig = Figure(figsize=(11, 4.5))
        for k, metric in enumerate(METRICS):
            ax = fig.add_subplot(1, 2, k + 1)
            for lab in labels:
                q = [p for p in mine if p.label == lab and math.isfinite(getattr(p, metric)) and getattr(p, metric) > 0]
                if q:
                    ax.loglog([p.wall_time_s for p in q], [getattr(p, metric) for p in q], "o", label=lab)
            front = [p for p in pareto_front(mine, metric) if getattr(p, metric) > 0]
            if front:
                ax.loglog([p.wall_time_s for p in front], [getattr(p, metric) for p in front], "k--", lw=0.8, label="Pareto front")
            ax.set_xlabel("wall time (s, median of repeats)")
            ax.set_ylabel("max rel. end-tension error" if metric == "tension_error" else "RMS shape error (m)")
            ax.grid(True, which="both", alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
        fig.suptitle(f"{name}: error against cost")
        paths.append(atomic_savefig(fig, out_dir / f"pareto_{name}.png"))
        # convergence
        kinds = [k for k in ("space", "time") if any(p.sweep == k for p in mine)]
        if not kinds:
            continue
        fig = Figure(figsize=(11, 4.5 * len(kinds)))
        for r, kind in enumerate(kinds):
            for k, metric in enumerate(METRICS):
                ax = fig.add_subplot(len(kinds), 2, 2 * r + k + 1)
                hs: list[float] = []
                for lab in labels:
                    q = [p for p in mine if p.label == lab and p.sweep == kind and math.isfinite(getattr(p, metric)) and getattr(p, metric) > 0]
                    if not q:
                        continue
                    order = observed_order(q, metric, kind)
                    ax.loglog([p.h for p in q], [getattr(p, metric) for p in q], "o-", label=f"{lab} (order {_fmt(order, '.2f')})")
                    hs += [p.h for p in q]
                    e_ref = getattr(q[-1], metric)
                    h_ref = q[-1].h
                if hs:
                    hh = np.array([min(hs), max(hs)])
                    for slope, style in ((1, ":"), (2, "-.")):
                        ax.loglog(hh, e_ref * (hh / h_ref) ** slope, "k" + style, lw=0.8, label=f"slope {slope}")
                    ax.legend(fontsize=7)
                ax.set_xlabel("Δs = ℓ/N (m)" if kind == "space" else "Δt (s)")
                ax.set_ylabel("max rel. end-tension error" if metric == "tension_error" else "RMS shape error (m)")
                ax.grid(True, which="both", alpha=0.3)
        fig.suptitle(f"{name}: convergence")
        paths.append(atomic_savefig(fig, out_dir / f"convergence_{name}.png"))
    rows = report["scaling"]["rows"]
    if rows:
        fig = Figure(figsize=(6, 4.5))
        ax = fig.add_subplot(1, 1, 1)
        for method, variant in dict.fromkeys((r["method"], r["variant"]) for r in rows):
            lab = f"{method}[{variant}]" if variant else method
            q = [r for r in rows if r["method"] == method and r["variant"] == variant and r["status"] == "ok" and r["cost_per_sim_s"]]
            if q:
                p = report["scaling"]["exponents"].get(lab)
                ax.loglog([r["segments"] for r in q], [r["cost_per_sim_s"] for r in q], "o-", label=f"{lab} (p = {_fmt(p, '.2f')})")
        ax.set_xlabel("segments N")
        ax.set_ylabel("wall time per simulated second (s/s)")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        ax.set_title("cost against resolution")
        paths.append(atomic_savefig(fig, out_dir / "scaling.png"))
    return paths


def write_report(report: dict[str, Any], out_dir: str | Path) -> dict[str, Any]:
    """Write ``results.json``, ``table.md`` and the plots into ``out_dir``.

    Returns
    -------
    dict
        ``json``, ``table`` (Paths) and ``plots`` (list of Paths).
    """
    out = Path(out_dir)
    j = atomic_write_text(out / "results.json", json.dumps(jsonable(report), indent=1, allow_nan=False) + "\n")
    t = atomic_write_text(out / "table.md", markdown_report(report))
    plots = write_plots(report, out)
    return {"json": j, "table": t, "plots": plots}


# ---------------------------------------------------------------------------------------
# accuracy regression
# ---------------------------------------------------------------------------------------


def regression_point(
    method: str, variant: str | None, scenario_name: str, segments: int, runner: Runner | None = None
) -> Point:
    """One regression case: the method at ``segments`` (scenario's Δt, options of
    :data:`REGRESSION_OPTIONS`), against the closed form."""
    sc = with_resolution(scenario_by_name(scenario_name), segments=segments)
    tgt = closed_form_target(sc)
    if tgt is None:
        raise ValueError(f"regression scenario {scenario_name!r} has no closed-form reference")
    ell = float(sc.motion.length(sc.t_start))
    opts = REGRESSION_OPTIONS.get((scenario_name, method))
    return run_point(sc, method, variant, tgt, sweep="regression", h=ell / segments, repeats=1, runner=runner, options=opts)


def compute_baselines(methods: Sequence[str] | None = None, runner: Runner | None = None) -> list[dict[str, Any]]:
    """Baseline entries for the given (default: available) methods, every variant, every case.

    A run that fails is recorded with ``status = "failed"`` and its message (a variant that refuses
    a case by design, or a method that cannot run it yet), so the file shows it and the regression
    test checks that it still fails until the baselines are rewritten.
    """
    entries = []
    for method, variant in method_variants(methods):
        for name, n in REGRESSION_CASES:
            p = regression_point(method, variant, name, n, runner)
            entries.append(
                {
                    "method": method,
                    "variant": variant,
                    "scenario": name,
                    "segments": n,
                    "dt": p.dt,
                    "options": REGRESSION_OPTIONS.get((name, method), {}),
                    "status": p.status,
                    "error": p.error,
                    "tension_error": _round(p.tension_error),
                    "shape_error": _round(p.shape_error),
                }
            )
    return entries


def _round(v: float) -> float | None:
    return float(f"{v:.6g}") if v is not None and math.isfinite(v) else None


def load_baselines(path: str | Path = BASELINES_PATH) -> dict[str, Any]:
    """The baselines file: ``{"tolerance": {...}, "cases": [...], "entries": [...]}``."""
    p = Path(path)
    if not p.exists():
        return {"tolerance": _tolerance(), "cases": [list(c) for c in REGRESSION_CASES], "entries": []}
    return json.loads(p.read_text())


def _tolerance() -> dict[str, Any]:
    return {"relative": REGRESSION_REL_TOL, "absolute_floor": dict(REGRESSION_ABS_FLOOR)}


def update_baselines(methods: Sequence[str] | None = None, path: str | Path = BASELINES_PATH, runner: Runner | None = None) -> dict[str, Any]:
    """Recompute the entries of the given (default: available) methods and rewrite the file.

    Entries of other methods are kept, so a method that does not import here keeps its baseline.
    Entries are sorted (method, variant, scenario), so the diff shows exactly what changed.
    """
    old = load_baselines(path)
    new_entries = compute_baselines(methods, runner)
    redone = {e["method"] for e in new_entries}
    kept = [e for e in old.get("entries", []) if e["method"] not in redone]
    entries = sorted(kept + new_entries, key=lambda e: (e["method"], e["variant"] or "", e["scenario"], e["segments"]))
    data = {
        "about": "Accuracy-regression baselines (tetherlab bench --update-baselines); errors against the closed forms "
        "of tetherlab.reference at fixed quick resolutions. tension_error: max relative end-tension error; "
        "shape_error: RMS position error, m. Checked by tests/test_regression.py.",
        "tolerance": _tolerance(),
        "cases": [list(c) for c in REGRESSION_CASES],
        "versions": package_versions(),
        "entries": entries,
    }
    atomic_write_text(Path(path), json.dumps(data, indent=1, allow_nan=False) + "\n")
    return data


@dataclass
class RegressionRow:
    """One metric of one baseline entry, rerun."""

    method: str
    variant: str | None
    scenario: str
    metric: str
    baseline: float | None
    now: float | None
    limit: float | None
    regressed: bool
    note: str = ""


def check_entry(
    entry: dict[str, Any],
    point: Point,
    rel_tol: float = REGRESSION_REL_TOL,
    abs_floor: dict[str, float] | None = None,
) -> list[RegressionRow]:
    """Compare a rerun point with its baseline entry: regressed when
    ``now > baseline·(1 + rel_tol) + abs_floor[metric]``, when the run failed, or when a metric the
    baseline had is now missing."""
    floor = REGRESSION_ABS_FLOOR if abs_floor is None else abs_floor
    rows = []
    for metric in METRICS:
        base = entry.get(metric)
        now = getattr(point, metric)
        now = None if now is None or not math.isfinite(now) else float(now)
        if point.status != "ok":
            rows.append(RegressionRow(entry["method"], entry["variant"], entry["scenario"], metric, base, None, None, True, f"run failed: {point.error}"))
            continue
        if base is None:
            rows.append(RegressionRow(entry["method"], entry["variant"], entry["scenario"], metric, None, now, None, False, "no baseline value"))
            continue
        limit = float(base) * (1.0 + rel_tol) + floor[metric]
        if now is None:
            rows.append(RegressionRow(entry["method"], entry["variant"], entry["scenario"], metric, base, None, limit, True, "metric missing"))
            continue
        note = "improved: consider --update-baselines" if now < 0.5 * float(base) - floor[metric] else ""
        rows.append(RegressionRow(entry["method"], entry["variant"], entry["scenario"], metric, float(base), now, limit, now > limit, note))
    return rows


def regression_table(rows: Sequence[RegressionRow]) -> str:
    """Markdown table of regression rows (regressed ones marked)."""
    out = ["| method | scenario | metric | baseline | now | limit | verdict | note |", "|---|---|---|---:|---:|---:|---|---|"]
    for r in rows:
        lab = f"{r.method}[{r.variant}]" if r.variant else r.method
        out.append(
            f"| {lab} | {r.scenario} | {r.metric} | {_fmt(r.baseline)} | {_fmt(r.now)} | {_fmt(r.limit)} | "
            f"{'REGRESSED' if r.regressed else 'ok'} | {r.note} |"
        )
    return "\n".join(out)


def check_regression_entries(entries: Sequence[dict[str, Any]], runner: Runner | None = None) -> list[RegressionRow]:
    """Rerun baseline entries; rows for all metrics (see :func:`check_entry`).

    An entry whose method does not import gives regressed rows ("method not importable").
    """
    from tetherlab.solvers import available_methods

    avail = set(available_methods())
    rows: list[RegressionRow] = []
    for e in entries:
        if e["method"] not in avail:
            rows += [RegressionRow(e["method"], e["variant"], e["scenario"], m, e.get(m), None, None, True, "method not importable") for m in METRICS]
            continue
        rows += check_entry(e, regression_point(e["method"], e["variant"], e["scenario"], e["segments"], runner))
    return rows


def check_regression(path: str | Path = BASELINES_PATH, runner: Runner | None = None) -> list[RegressionRow]:
    """Rerun every entry of the baselines file (:func:`check_regression_entries`)."""
    return check_regression_entries(load_baselines(path)["entries"], runner)


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------


def _split(s: str | None) -> list[str] | None:
    return [x.strip() for x in s.split(",") if x.strip()] if s else None


def bench_cli(args: Any) -> int:
    """``tetherlab bench [--methods a,b] [--scenarios x,y] [--quick] [--update-baselines] [--out DIR]``.

    Returns
    -------
    int
        0 on success; 1 if every point failed (or, with ``--update-baselines``, if an entry failed).
    """
    methods = _split(getattr(args, "methods", None))
    scenarios = _split(getattr(args, "scenarios", None))
    if getattr(args, "update_baselines", False):
        data = update_baselines(methods)
        rows = [e for e in data["entries"]]
        print(f"baselines written to {BASELINES_PATH} ({len(rows)} entries)")
        for e in rows:
            lab = f"{e['method']}[{e['variant']}]" if e["variant"] else e["method"]
            print(f"  {lab:<28}{e['scenario']:<22}N = {e['segments']:<4}tension {_fmt(e['tension_error'])}  shape {_fmt(e['shape_error'])}  {e['status']}")
        return 1 if any(e["status"] != "ok" for e in rows) else 0
    config = BenchConfig.default(methods, scenarios, quick=bool(getattr(args, "quick", False)))
    if not config.methods:
        print("no method is available", file=sys.stderr)
        return 1
    report = run_bench(config)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out_dir = Path(args.out) if getattr(args, "out", None) else BENCH_LOG_DIR / stamp
    written = write_report(report, out_dir)
    print(written["table"].read_text())
    print(f"results written to {written['json']}, {written['table']} and {len(written['plots'])} plots in {out_dir}")
    ok = [p for p in report["points"] if p["status"] == "ok"]
    return 0 if ok or not report["points"] else 1
