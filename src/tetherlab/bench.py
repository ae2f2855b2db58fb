"""Accuracy against cost: resolution sweeps, convergence orders, scaling, MoorDyn, regression.

``tetherlab bench`` (:func:`bench_cli`) answers "what accuracy does each method buy for what
cost" with measurements anyone can rerun. It is thin orchestration over
:mod:`tetherlab.evaluate` (the reference, the error metrics, the formatter); the plots are in
:mod:`tetherlab.figures`, the regression baselines in :mod:`tetherlab.regression`.

* **Sweeps** (:func:`sweep`): per method × variant × scenario, over the resolution — segments N
  at fixed Δt, and for dynamic scenarios Δt at fixed N — scored against the scenario's
  reference (:func:`tetherlab.evaluate.reference_for_scenario`: the closed form, else the
  cached converged reference). Per point: the errors, the method's declared tolerance and the
  verdict against a closed form, the wall time (median of repeats), the time step actually
  used and the counts from ``result.stats``, and its warnings.
* **Time steps.** The time sweep scales ``[simulation] dt``; a method that declares its own
  step as an option named ``dt`` (unit s) gets that option scaled from its declared step
  (:func:`tetherlab.evaluate.declared_time_step`). ``h`` is the step actually used.
* **Orders** (:func:`observed_order`), **scaling** (:func:`scaling`: stepping wall time per
  simulated second against N, fitted exponent), **MoorDyn** beside M2 (:func:`moordyn_section`).
* **Report** (:func:`write_report`): ``results.json``, ``table.md`` and PNG plots under
  ``./logs/bench/<timestamp>/`` or ``--out``, all written atomically.

Scenarios are found by path, in ``./comparisons/scenarios/`` of the current directory, or
among the scenarios shipped with the package (:func:`tetherlab.resources.scenario_path`).
Nothing here knows a method's internals. Timings are reported, never asserted.
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import signal
import statistics
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from tetherlab import evaluate
from tetherlab.atomic import jsonable
from tetherlab.evaluate import METRICS, Reference, Runner
from tetherlab.result import Result
from tetherlab.scenario import Scenario, ScenarioError, load_scenario

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------
# configuration (study parameters, named)
# ---------------------------------------------------------------------------------------

#: scenario folder looked up under the current directory before the shipped scenarios
LOCAL_SCENARIO_DIR: Path = Path("comparisons") / "scenarios"
#: default output folder of ``tetherlab bench`` (under the current directory)
BENCH_LOG_DIR: Path = Path("logs") / "bench"
#: scenarios of ``bench --quick`` (closed forms only: no converged reference to compute)
QUICK_SCENARIOS: tuple[str, ...] = ("catenary_two_media", "current_two_point")
#: scenarios of a full ``bench``
FULL_SCENARIOS: tuple[str, ...] = (
    "catenary_air", "catenary_two_media", "current_two_point", "catenary_submerged", "tank_pinned", "paper_acceleration",
)
#: segment counts of the space sweep
QUICK_SEGMENTS: tuple[int, ...] = (10, 20, 40)
FULL_SEGMENTS: tuple[int, ...] = (10, 20, 40, 80, 160)
#: Δt of the time sweep as factors of the declared step (halvings: every Δt divides the output interval)
QUICK_DT_FACTORS: tuple[float, ...] = (1.0, 0.5)
FULL_DT_FACTORS: tuple[float, ...] = (1.0, 0.5, 0.25)
#: duration of dynamic scenarios in the sweeps, s (None: the scenario's own)
QUICK_DYNAMIC_DURATION: float = 5.0
FULL_DYNAMIC_DURATION: float | None = None
#: repeats per point (wall time = median); a point slower than REPEAT_WALL_LIMIT s runs once
QUICK_REPEATS: int = 3
FULL_REPEATS: int = 5
REPEAT_WALL_LIMIT: float = 5.0
#: scaling study: N values, scenario (paper geometry, realistic flexible tether), simulated time, s
SCALING_SEGMENTS: tuple[int, ...] = (20, 40, 80, 160)
SCALING_SCENARIO: str = "flexible_tether"
QUICK_SCALING_DURATION: float = 0.5
FULL_SCALING_DURATION: float = 1.0
#: MoorDyn beside M2: scenario, N values and the common RK4 step (s), stable for the finest N
MOORDYN_SCENARIO: str = "catenary_submerged"
MOORDYN_SEGMENTS: tuple[int, ...] = (20, 40, 80)
MOORDYN_DT: float = 1.0e-4
#: simulated time d of each MoorDyn / M2 run (None: the scenario's 2 s); runs over d and 2d
QUICK_MOORDYN_DURATION: float | None = None
FULL_MOORDYN_DURATION: float | None = 10.0
#: errors below this are at the reference's own accuracy and excluded from order fits
ORDER_FIT_FLOOR: dict[str, float] = {"tension_error": 1.0e-7, "shape_error": 1.0e-7}


# ---------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------


def scenario_path(name: str | Path) -> Path:
    """Where a scenario is: a path as given, ``./comparisons/scenarios/<name>.toml``, or the
    package's shipped scenario of that name.

    Raises
    ------
    ScenarioError
        When there is no such scenario.
    """
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    local = LOCAL_SCENARIO_DIR / f"{name}.toml"
    if local.is_file():
        return local
    try:
        from tetherlab.resources import scenario_path as shipped

        return Path(shipped(str(name)))
    except (ImportError, FileNotFoundError, KeyError, ValueError):
        raise ScenarioError("command line", "--scenarios", str(name),
                            f"a scenario file, or a name in {LOCAL_SCENARIO_DIR}/ or among the shipped scenarios") from None


def scenario_by_name(name: str | Path) -> Scenario:
    """Load a scenario by path or name (:func:`scenario_path`)."""
    return load_scenario(scenario_path(name))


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


def method_variants(methods: Sequence[str] | None = None) -> list[tuple[str, str | None]]:
    """(method, variant) pairs for the given (default: all available) methods, every variant.

    Raises
    ------
    ScenarioError
        For a method name that is not registered.
    """
    from tetherlab.solvers import METHODS, available_methods, variants

    names = list(methods) if methods else available_methods()
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ScenarioError("command line", "--methods", ",".join(unknown), f"registered methods among {sorted(METHODS)}")
    return [(name, None if v == "default" else v) for name in names for v in variants(name)]


# ---------------------------------------------------------------------------------------
# one point
# ---------------------------------------------------------------------------------------


@dataclass
class Point:
    """One run of one method at one resolution, scored (metrics: :mod:`tetherlab.evaluate`)."""

    method: str
    variant: str | None
    scenario: str
    sweep: str  # "space" | "time" | "regression"
    segments: int
    dt: float  # the scenario's [simulation] dt, s
    h: float  # the swept step: ℓ/N (space) or the time step used (time)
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
    dt_used: float | None = None
    dt_rule: str | None = None
    warnings: list[str] = field(default_factory=list)
    tolerance: float | None = None
    within: bool | None = None
    #: the vehicle metrics of :data:`tetherlab.evaluate.VEHICLE_METRICS` (NaN where not modelled)
    vehicle: dict[str, float] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.method}[{self.variant}]" if self.variant else self.method


def _default_runner() -> Runner:
    from tetherlab.solvers import run

    return run


def run_point(scenario: Scenario, method: str, variant: str | None, reference: Reference, *, sweep: str, h: float,
              repeats: int = 1, runner: Runner | None = None, options: dict[str, Any] | None = None) -> Point:
    """Run one method at the scenario's resolution ``repeats`` times and score it.

    A run slower than :data:`REPEAT_WALL_LIMIT` is not repeated. A method failure (any exception)
    gives a Point with ``status="failed"`` and the message, never a number.
    """
    runner = runner or _default_runner()
    sim = scenario.simulation
    pt = Point(method=method, variant=variant, scenario=scenario.name, sweep=sweep, segments=sim.segments, dt=sim.dt, h=h,
               target=reference.name, options=dict(options or {}))
    try:
        result: Result | None = None
        for _ in range(max(1, repeats)):
            result = runner(scenario, method, variant=variant, options=options)
            pt.wall_times_s.append(float(result.meta.get("wall_time_s", float("nan"))))
            if pt.wall_times_s[-1] > REPEAT_WALL_LIMIT:
                break
        assert result is not None
        pt.wall_time_s = float(statistics.median(pt.wall_times_s))
        st = evaluate.stats_cells(result)
        pt.steps, pt.iterations = st["time_steps"], st["nonlinear_iterations"]
        pt.dt_used, pt.dt_rule, pt.warnings = st["dt_used_s"], st["dt_rule"], st["warnings"]
        tol = evaluate.method_tolerance(method)[0]
        sc = evaluate.score(result, reference, tol)
        pt.tension_error, pt.shape_error = sc.tension_error, sc.shape_error
        pt.tolerance = tol if math.isfinite(tol) else None
        pt.within = sc.within
        pt.vehicle = {m: float(getattr(sc, m)) for m in evaluate.VEHICLE_METRICS}
        if not math.isfinite(pt.tension_error):
            raise ValueError("the tension error is not finite")
    except Exception as exc:  # noqa: BLE001 -- a failing method is reported, the others still run
        pt.status = "failed"
        pt.error = f"{type(exc).__name__}: {exc}"
        log.warning("%s on %s (N = %d, dt = %g) failed: %s", pt.label, scenario.name, pt.segments, pt.dt, pt.error)
    return pt


def _own_step_option(method: str) -> bool:
    """True when the method declares its time step as an option named ``dt`` in seconds."""
    try:
        from tetherlab.solvers import method_spec

        return any(o.name == "dt" and o.unit == "s" for o in method_spec(method).options)
    except Exception:  # noqa: BLE001 -- undeclared: the scenario's dt is what is swept
        return False


def sweep(scenario: Scenario, method: str, variant: str | None, reference: Reference, *,
          segments: Sequence[int] = QUICK_SEGMENTS, dt_factors: Sequence[float] = (), repeats: int = 1,
          warmup: bool = True, runner: Runner | None = None, options: dict[str, Any] | None = None) -> list[Point]:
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
        except Exception:  # noqa: BLE001 -- reported by the timed run below
            pass
    for n in segments:
        sc = with_resolution(scenario, segments=n)
        points.append(run_point(sc, method, variant, reference, sweep="space", h=ell / n, repeats=repeats, runner=runner, options=options))
    dt0 = scenario.simulation.dt
    declared = evaluate.declared_time_step(scenario, method, variant, options) if dt_factors else None
    own = declared is not None and _own_step_option(method)
    for f in dt_factors:
        sc = with_resolution(scenario, dt=dt0 * f)
        opts = dict(options or {})
        if own:
            opts["dt"] = declared[0] * f  # type: ignore[index]
        step = evaluate.declared_time_step(sc, method, variant, opts)
        h = step[0] if step is not None else dt0 * f
        points.append(run_point(sc, method, variant, reference, sweep="time", h=h, repeats=repeats, runner=runner, options=opts or None))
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
    return float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0])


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

    ``cost_per_sim_s`` is the stepping wall time per simulated second: ``result.stats``'
    ``stepping_wall_time`` / d when the method reports it, else the marginal cost
    (wall(2d) − wall(d)) / d; either leaves out the set-up (static state, relaxation,
    compilation). ``total_per_sim_s`` is wall(d) / d. Wall times are medians of repeats.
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
    dt_used: float | None = None
    time_steps: int | None = None

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per second of stepping wall time (1 / ``cost_per_sim_s``)."""
        return 1.0 / self.cost_per_sim_s if self.cost_per_sim_s and math.isfinite(self.cost_per_sim_s) else float("nan")

    @property
    def per_step_s(self) -> float:
        """Stepping wall time per time step, s (NaN without a step count)."""
        if not self.time_steps or not math.isfinite(self.cost_per_sim_s):
            return float("nan")
        return self.cost_per_sim_s * self.duration / self.time_steps


def _median_run(runner: Runner, sc: Scenario, method: str, variant: str | None, repeats: int
                ) -> tuple[float, float, dict[str, Any]]:
    """(median wall, median stepping wall or NaN, the last run's statistics) over repeats."""
    walls, steps = [], []
    st: dict[str, Any] = {}
    for _ in range(max(1, repeats)):
        res = runner(sc, method, variant=variant)
        walls.append(float(res.meta.get("wall_time_s", float("nan"))))
        st = evaluate.stats_cells(res)
        steps.append(float(st["stepping_wall_s"]) if st["stepping_wall_s"] else float("nan"))
        if walls[-1] > REPEAT_WALL_LIMIT:
            break
    return float(statistics.median(walls)), float(statistics.median(steps)), st


def _scaling_row(runner: Runner, base: Scenario, method: str, variant: str | None, n: int, duration: float, repeats: int) -> ScalingRow:
    nan = float("nan")
    try:
        w1, s1, st = _median_run(runner, with_resolution(base, segments=n, duration=duration), method, variant, repeats)
        extra = {"dt_used": st["dt_used_s"], "time_steps": st["time_steps"]}
        if math.isfinite(s1) and s1 > 0:
            return ScalingRow(method, variant, n, duration, w1, nan, s1 / duration, w1 / duration, **extra)
        w2, _, _ = _median_run(runner, with_resolution(base, segments=n, duration=2 * duration), method, variant, repeats)
        marginal = (w2 - w1) / duration
        row = ScalingRow(method, variant, n, duration, w1, w2, marginal if marginal > 0 else nan, w1 / duration, **extra)
        if not marginal > 0:
            row.error = "wall time did not grow with the simulated time (timing noise)"
        return row
    except Exception as exc:  # noqa: BLE001 -- reported in the table
        log.warning("scaling: %s at N = %d failed: %s", method, n, exc)
        return ScalingRow(method, variant, n, duration, nan, nan, nan, nan, "failed", f"{type(exc).__name__}: {exc}")


def scaling(methods: Sequence[tuple[str, str | None]], *, scenario: Scenario | None = None,
            segments: Sequence[int] = SCALING_SEGMENTS, duration: float = QUICK_SCALING_DURATION, repeats: int = 1,
            runner: Runner | None = None) -> tuple[list[ScalingRow], dict[str, float]]:
    """Stepping cost against N for each method (:class:`ScalingRow`), and the fitted exponent p
    of the **cost per time step** ∝ N^p (least squares on log–log; issue #10 target 7 asks
    p ≤ 1.1). The cost per simulated second also grows with an explicit method's step, which
    shrinks with N (M2: Δt ∝ 1/N); the report gives that exponent beside it
    (:func:`exponent`).

    Returns
    -------
    rows : list of ScalingRow
    exponents : dict
        ``"method[variant]" -> p`` per time step (NaN with fewer than two successful points).
    """
    runner = runner or _default_runner()
    base = scenario if scenario is not None else scenario_by_name(SCALING_SCENARIO)
    rows: list[ScalingRow] = []
    exps: dict[str, float] = {}
    for method, variant in methods:
        label = f"{method}[{variant}]" if variant else method
        try:  # warm-up (JIT), untimed
            runner(with_resolution(base, segments=min(segments), duration=duration), method, variant=variant)
        except Exception:  # noqa: BLE001 -- reported by the timed runs
            pass
        mrows = [_scaling_row(runner, base, method, variant, n, duration, repeats) for n in segments]
        rows.extend(mrows)
        exps[label] = exponent([(r.segments, r.per_step_s) for r in mrows if r.status == "ok"])
    return rows, exps


def exponent(points: Iterable[tuple[int, float | None]]) -> float:
    """p of cost ∝ N^p by least squares on log–log over the finite, positive (N, cost) pairs
    (NaN with fewer than two)."""
    good = [(n, c) for n, c in points if c is not None and math.isfinite(c) and c > 0.0]
    if len(good) < 2:
        return float("nan")
    return float(np.polyfit(np.log([n for n, _ in good]), np.log([c for _, c in good]), 1)[0])


# ---------------------------------------------------------------------------------------
# MoorDyn beside M2
# ---------------------------------------------------------------------------------------


def moordyn_section(segments: Sequence[int] = MOORDYN_SEGMENTS, dt: float = MOORDYN_DT, repeats: int = 3,
                    scenario: Scenario | None = None, duration: float | None = None) -> dict[str, Any]:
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
    ref = evaluate.closed_form_reference(sc)
    ends = None
    if ref is not None:
        ends = ref.fields["tension"][0, [0, -1]]
        out["closed_form_tension_lower"], out["closed_form_tension_upper"] = float(ends[0]), float(ends[1])
    try:
        for n in segments:
            row = compare_with_lumped(sc, n, dt, repeats=repeats, duration=duration)
            if ends is not None:
                for who in ("lumped", "moordyn"):
                    row[f"{who}_vs_closed_form"] = max(abs(row[f"tension_lower_{who}"] / ends[0] - 1),
                                                       abs(row[f"tension_upper_{who}"] / ends[1] - 1))
            out["rows"].append(row)
    except Exception as exc:  # noqa: BLE001 -- reported in the table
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
    #: method options per (scenario, method): the regression study's settings (baselines file)
    method_options: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    moordyn_duration: float | None = QUICK_MOORDYN_DURATION

    @classmethod
    def default(cls, methods: Sequence[str] | None = None, scenarios: Sequence[str] | None = None, quick: bool = True) -> "BenchConfig":
        """Every available method and each of its variants, on the quick or full scenario set;
        the quick bench uses the options recorded with the regression baselines."""
        from tetherlab.regression import study_options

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
            method_options=study_options() if quick else {},
            moordyn_duration=QUICK_MOORDYN_DURATION if quick else FULL_MOORDYN_DURATION,
        )


def _orders(points: Sequence[Point], methods: Sequence[tuple[str, str | None]]) -> list[dict[str, Any]]:
    orders = []
    for name in dict.fromkeys(p.scenario for p in points):
        for method, variant in methods:
            mine = [p for p in points if p.scenario == name and p.method == method and p.variant == variant]
            for kind in ("space", "time"):
                if any(p.sweep == kind for p in mine):
                    orders.append({"scenario": name, "method": method, "variant": variant, "sweep": kind,
                                   **{f"order_{m}": observed_order(mine, m, kind) for m in METRICS}})
    return orders


def run_bench(config: BenchConfig, runner: Runner | None = None, with_moordyn: bool = True,
              progress: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run sweeps, orders, scaling and the MoorDyn comparison; return the JSON-ready report.

    ``progress`` (optional) receives the points as they finish (``progress["points"]``), so an
    interrupted bench can still report what was done.
    """
    runner = runner or _default_runner()
    points: list[Point] = progress.setdefault("points", []) if progress is not None else []
    targets: dict[str, dict[str, Any]] = {}
    for name in config.scenarios:
        sc = scenario_by_name(name)
        dynamic = not is_static(sc)
        if dynamic and config.dynamic_duration is not None and sc.simulation.duration > config.dynamic_duration:
            sc = with_resolution(sc, duration=config.dynamic_duration)
        try:
            ref = evaluate.reference_for_scenario(sc)
            assert ref is not None
        except Exception as exc:  # noqa: BLE001 -- reported in the table
            log.warning("no reference for %s: %s", name, exc)
            targets[sc.name] = {"label": None, "error": f"{type(exc).__name__}: {exc}"}
            continue
        targets[sc.name] = {"label": ref.name, "kind": ref.kind, "info": ref.scalars}
        for method, variant in config.methods:
            points.extend(sweep(sc, method, variant, ref, segments=config.segments, dt_factors=config.dt_factors if dynamic else (),
                                repeats=config.repeats, runner=runner, options=config.method_options.get((name, method))))
    srows: list[ScalingRow] = []
    exps: dict[str, float] = {}
    if config.scaling_segments:
        defaults = list({m: (m, v) for m, v in reversed(config.methods)}.values())[::-1]
        srows, exps = scaling(defaults, segments=config.scaling_segments, duration=config.scaling_duration,
                              repeats=config.repeats, runner=runner)
    md = (moordyn_section(segments=config.moordyn_segments, repeats=config.repeats, duration=config.moordyn_duration)
          if with_moordyn and config.moordyn_segments else {"status": "skipped", "reason": "not requested", "rows": []})
    return make_report(config, points, targets, srows, exps, md)


def make_report(config: BenchConfig, points: Sequence[Point], targets: dict[str, Any], srows: Sequence[ScalingRow] = (),
                exps: dict[str, float] | None = None, md: dict[str, Any] | None = None, incomplete: str | None = None) -> dict[str, Any]:
    """The JSON-ready bench report (``incomplete``: why it stops short, e.g. an interrupt)."""
    from tetherlab.bench_report import machine_info, package_versions

    return {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "incomplete": incomplete,
        "machine": machine_info(),
        "versions": package_versions(),
        "config": jsonable({**asdict(config), "method_options": {f"{k[0]}/{k[1]}": v for k, v in config.method_options.items()}}),
        "targets": jsonable(targets),
        "points": [jsonable(asdict(p)) for p in points],
        "orders": jsonable(_orders(points, config.methods)),
        "scaling": {"rows": [jsonable({**asdict(r), "real_time_factor": r.real_time_factor, "per_step_s": r.per_step_s})
                             for r in srows], "exponents": jsonable(exps or {})},
        "moordyn": jsonable(md or {"status": "skipped", "reason": "not reached", "rows": []}),
    }


# report (tetherlab.bench_report, re-exported here)
# ---------------------------------------------------------------------------------------


def __getattr__(name: str) -> Any:
    """The report functions live in :mod:`tetherlab.bench_report` (imported on first use)."""
    if name in ("machine_info", "package_versions", "markdown_report", "write_report", "report_points", "verdict"):
        from tetherlab import bench_report

        return getattr(bench_report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------


def _split(s: str | None) -> list[str] | None:
    return [x.strip() for x in s.split(",") if x.strip()] if s else None


def _run_bench_on(config: BenchConfig, partial: dict[str, Any], scheduler: str | None) -> dict[str, Any]:
    """:func:`run_bench` here, or with every solve on Dask (``--scheduler ADDRESS`` / ``local`` /
    ``$TETHERLAB_SCHEDULER``) through :class:`tetherlab.executor.Executor`, one at a time."""
    from tetherlab.executor import ClusterRunner, Executor, wanted

    if not wanted(scheduler):
        return run_bench(config, progress=partial)
    with Executor(scheduler, workers=1) as ex:  # a local cluster of one: bench solves one at a time
        return run_bench(config, runner=ClusterRunner(ex), progress=partial)


def bench_cli(args: Any) -> int:
    """``tetherlab bench [--methods a,b] [--scenarios x,y] [--quick] [--update-baselines] [--out DIR]``.

    With ``--update-baselines``, ``--out`` names the baselines file to write (default
    ``./comparisons/baselines.json``, which must exist: run it in the repository).

    Returns
    -------
    int
        0 on success; 1 if every point failed (with ``--update-baselines``: if an entry failed,
        and then nothing is written); 130 / 143 when interrupted by SIGINT / SIGTERM (the points
        finished so far are written, marked incomplete).
    """
    from tetherlab import regression
    from tetherlab.bench_report import report_points, write_report
    from tetherlab.jobs import Interrupted, catch_signals

    methods = _split(getattr(args, "methods", None))
    scenarios = _split(getattr(args, "scenarios", None))
    if getattr(args, "update_baselines", False):
        path = Path(args.out) if getattr(args, "out", None) else regression.BASELINES_PATH
        if not getattr(args, "out", None) and not path.is_file():
            raise ScenarioError("command line", "--update-baselines", str(path),
                                "to run in the repository (where comparisons/baselines.json is), or --out FILE")
        return regression.update_baselines_cli(methods, path)
    config = BenchConfig.default(methods, scenarios, quick=bool(getattr(args, "quick", False)))
    for name in config.scenarios:
        scenario_path(name)  # every scenario exists, before any solving
    if not config.methods:
        print("no method is available", file=sys.stderr)
        return 1
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out_dir = Path(args.out) if getattr(args, "out", None) else BENCH_LOG_DIR / stamp
    from tetherlab.compare import prepare_out_dir

    prepare_out_dir(out_dir)
    partial: dict[str, Any] = {}
    signum = None
    with catch_signals(raise_in_main=True):
        try:
            report = _run_bench_on(config, partial, getattr(args, "scheduler", None))
        except Interrupted as exc:
            signum = exc.signum
    if signum is not None:
        name = signal.Signals(signum).name
        report = make_report(config, partial.get("points", []), {}, incomplete=f"interrupted by {name}")
        written = write_report(report, out_dir)
        done = sorted({f"{p.label} on {p.scenario}" for p in report_points(report) if p.status == "ok"})
        print(f"interrupted by {name}: finished {len(report['points'])} points ({', '.join(done) or 'none'}); "
              f"written to {written['table']} (marked INCOMPLETE)", flush=True)
        return 128 + signum
    written = write_report(report, out_dir)
    print(written["table"].read_text())
    print(f"results written to {written['json']}, {written['table']} and {len(written['plots'])} plots in {out_dir}")
    ok = [p for p in report["points"] if p["status"] == "ok"]
    return 0 if ok or not report["points"] else 1
