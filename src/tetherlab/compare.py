"""Side by side: run every method × variant on one scenario and compare their Results.

:func:`compare` runs the methods (in separate processes when there is more than one core),
puts the Results on a common grid (the scenario's output times and σ grid), scores each
against a reference — the closed form of :func:`tetherlab.reference.reference_for` where the
scenario has one, else the converged reference of physics.md §8.1 (:func:`converged_reference`,
M1 at a finer Δt) — and against each other, and writes ``logs/<scenario>/``:

* ``comparison.md`` / ``comparison.csv`` — per method: status (or the error), wall time, steps,
  iterations, the end loads at chosen times, the max and RMS differences to the reference,
  the relative end-tension error against the method's documented tolerance
  (:data:`TOLERANCES`); ``pairwise.csv`` — the max |ΔT| between every two methods;
* ``end_loads.png``, ``shapes.png``, ``reference_difference.png``;
* ``comparison.rrd`` — one rerun recording with all methods; ``results/<method>.npz``.

Nothing here knows which solver made a Result: everything goes through the Result contract
and :mod:`tetherlab.solvers` (``available_methods``, ``variants``, ``run``).

The Fig. 9 metric of the tank test (physics.md §7.2 C: mean over the final 10 s at the
observation points, relative to the closed form) is :func:`observation_errors`.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import multiprocessing
import os
import time as _time
import traceback
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_write_text
from tetherlab.reference import (
    TANK_AVERAGE_WINDOW,
    TANK_OBSERVATION_POINTS,
    reference_for,
)
from tetherlab.result import LOAD_FIELDS, Result
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers import solver_counts  # noqa: F401  (re-exported: compare.solver_counts)

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: Documented tolerance of each method against a closed form: the largest relative error of
#: the end tensions (both ends, every time where the reference holds). The methods' own test
#: suites assert these on the catenaries (M1 0.5 % two media; M2/M3 0.5 % at N ≥ 40; M4
#: 0.5 % in air at 41 vertices, 1 % across the waterline where the medium switches inside a
#: segment). A key ``"method[variant]"`` overrides the method's entry.
TOLERANCES: dict[str, float] = {
    "shooting": 0.005,
    "lumped": 0.005,
    "boxfd": 0.005,
    "mujoco": 0.01,
}
#: Fig. 9 tolerances of M1 on tank_pinned (issue 5): points 2–4 and point 1 (near the free end)
FIG9_TOLERANCE = 0.02
FIG9_TOLERANCE_POINT1 = 0.05
#: averaging window of the tank test's error metric (physics.md §7.2 C: the final 10 s), s
STEADY_WINDOW = TANK_AVERAGE_WINDOW
#: an end whose reference tension is below this fraction of the largest is a free end
_FREE_END_FRACTION = 1e-9
#: Δt refinement of the converged reference (physics.md §8.1)
REFERENCE_REFINEMENT = 4
#: the loads reported at the ends, with units
END_QUANTITIES: tuple[tuple[str, str], ...] = (
    ("tension", "N"),
    ("shear_normal", "N"),
    ("shear_binormal", "N"),
    ("moment_torsion", "N·m"),
    ("moment_normal", "N·m"),
    ("moment_binormal", "N·m"),
)


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------


@dataclass
class Run:
    """One method × variant on one scenario: its Result, or the error it failed with.

    Attributes
    ----------
    method, variant : str
        ``variant`` is None for the method's only variant.
    result : Result or None
        None when the method failed.
    error : str or None
        The failure message (``SolverError`` text, or the exception type and message).
    wall_time : float
        Wall time of the run including process start-up, s.
    """

    method: str
    variant: str | None
    result: Result | None = None
    error: str | None = None
    wall_time: float = float("nan")

    @property
    def label(self) -> str:
        """``method`` or ``method[variant]``."""
        return f"{self.method}[{self.variant}]" if self.variant else self.method

    @property
    def ok(self) -> bool:
        return self.result is not None


@dataclass
class Reference:
    """A reference on the common grid.

    Attributes
    ----------
    name : str
        What it is (e.g. ``"closed form: two-media catenary"``, ``"converged shooting, dt/4"``).
    time : ndarray, shape (nt,)
    sigma : ndarray, shape (ns,)
    fields : dict of ndarray, each shape (nt, ns)
        At least ``tension``; any of the six loads and ``force_magnitude`` where defined.
    position : ndarray, shape (nt, ns, 3), or None
    valid : ndarray of bool, shape (nt,)
        Times at which the reference holds (a steady closed form holds only after the
        current ramp: the final :data:`STEADY_WINDOW` seconds).
    closed_form : bool
        True for a closed form (the method tolerances apply), False for a converged solution.
    scalars : dict
        Named scalars of the reference (H, sag, terminal angle …).
    """

    name: str
    time: FloatArray
    sigma: FloatArray
    fields: dict[str, FloatArray]
    position: FloatArray | None = None
    valid: NDArray[np.bool_] | None = None
    closed_form: bool = True
    scalars: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.valid is None:
            self.valid = np.ones(self.time.shape, dtype=bool)


@dataclass
class Score:
    """One Run against the reference (all on the common grid).

    Attributes
    ----------
    end_tension_error : float
        max over valid times and both ends of |T − T_ref| / |T_ref| (an end where the reference
        carries no tension, the tank's free end, is left out).
    tension_max, tension_rms : float
        max and RMS of |T − T_ref| over valid times and all σ, N.
    position_rms : float
        RMS distance to the reference shape, m (NaN without a reference shape).
    within : bool or None
        ``end_tension_error <= tolerance`` for a closed form; None when no tolerance applies.
    tolerance : float
    """

    end_tension_error: float
    tension_max: float
    tension_rms: float
    position_rms: float
    tolerance: float = float("nan")
    within: bool | None = None


@dataclass
class Comparison:
    """Everything :func:`compare` produced.

    Attributes
    ----------
    scenario : Scenario
    runs : list of Run
    reference : Reference or None
    scores : dict
        label -> Score (successful runs, when there is a reference).
    pairwise : dict
        (label_a, label_b) -> max |T_a − T_b| over the common grid, N.
    pairwise_rms : dict
        (label_a, label_b) -> RMS of T_a − T_b over the common grid, N.
    table_times : list of float
        Times at which the end loads are tabulated, s.
    files : dict
        What was written: name -> Path.
    timings : dict
        Wall times, s: ``total``, ``methods`` (pool until the last method finished),
        ``logging`` (tables, figures, recording, npz), and each part.
    reference_error : str or None
        Why the converged reference failed, if it did.
    """

    scenario: Scenario
    runs: list[Run]
    reference: Reference | None
    scores: dict[str, Score]
    pairwise: dict[tuple[str, str], float]
    table_times: list[float]
    pairwise_rms: dict[tuple[str, str], float] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    reference_error: str | None = None

    @property
    def results(self) -> list[Result]:
        """Results of the successful runs (common grid)."""
        return [r.result for r in self.runs if r.result is not None]

    def run(self, label: str) -> Run:
        """The Run with this label (``method`` or ``method[variant]``)."""
        for r in self.runs:
            if r.label == label:
                return r
        raise KeyError(f"no run {label!r}; runs are {[r.label for r in self.runs]}")

    @property
    def exit_status(self) -> int:
        """0 when at least one method finished, 1 when every method failed."""
        return 0 if any(r.ok for r in self.runs) else 1

    def markdown(self) -> str:
        """The comparison tables as Markdown."""
        return comparison_markdown(self)


# ---------------------------------------------------------------------------------------
# running the methods
# ---------------------------------------------------------------------------------------


def plan_runs(methods: Sequence[str] | None = None, variants: Sequence[str] | None = None) -> list[tuple[str, str | None]]:
    """Every (method, variant) to run.

    Parameters
    ----------
    methods : sequence of str, optional
        Default: :func:`tetherlab.solvers.available_methods`. An unknown or non-importable
        method is still planned (its run then fails and is reported).
    variants : sequence of str, optional
        Restrict methods that offer several variants to these (methods with one variant
        always run it).

    Returns
    -------
    list of (method, variant)
        ``variant`` None for a method's single variant.
    """
    from tetherlab import solvers

    names = list(methods) if methods else solvers.available_methods()
    out: list[tuple[str, str | None]] = []
    for name in names:
        try:
            offered = solvers.variants(name)
        except (ImportError, KeyError):
            out.append((name, None))
            continue
        if len(offered) == 1:
            out.append((name, None if offered[0] == "default" else offered[0]))
            continue
        chosen = [v for v in offered if variants is None or v in variants] or [offered[0]]
        out.extend((name, v) for v in chosen)
    return out


def _scenario_payload(scenario: Scenario) -> tuple[dict[str, Any], str | None]:
    return scenario.raw, str(scenario.source) if scenario.source is not None else None


def _execute(
    payload: tuple[dict[str, Any], str | None],
    method: str,
    variant: str | None,
    options: dict[str, Any] | None,
    overrides: dict[str, Any] | None,
    progress: bool = False,
) -> dict[str, Any]:
    """Run one method (in a worker process or in-process); never raises.

    Returns
    -------
    dict
        ``{"result": Result | None, "error": str | None, "wall_time": float}``.
    """
    from tetherlab import solvers

    start = _time.perf_counter()
    try:
        scenario = Scenario.from_dict(payload[0], payload[1])
        if overrides:
            scenario = scenario.override(overrides)
        result = solvers.run(scenario, method, variant=variant, options=options, progress=progress)
        return {"result": result, "error": None, "wall_time": _time.perf_counter() - start}
    except solvers.SolverError as exc:
        msg = str(exc)
    except Exception as exc:  # noqa: BLE001 -- reported in the table, the other methods still run
        msg = f"{type(exc).__name__}: {exc}"
        log.debug("method %s failed:\n%s", method, traceback.format_exc())
    return {"result": None, "error": msg, "wall_time": _time.perf_counter() - start}


@dataclass(frozen=True)
class Job:
    """One unit of work for :func:`run_methods`.

    Attributes
    ----------
    method, variant : str
    options : dict, optional
        Method options (merged over the scenario's ``[methods.<name>]``).
    overrides : dict, optional
        Scenario overrides for this job (e.g. a finer Δt for the converged reference).
    """

    method: str
    variant: str | None = None
    options: dict[str, Any] | None = None
    overrides: dict[str, Any] | None = None


def run_methods(
    scenario: Scenario,
    jobs: Sequence[Job | tuple[str, str | None]],
    *,
    parallel: bool = True,
    max_workers: int | None = None,
    progress: bool = False,
) -> list[Run]:
    """Run jobs, each in its own spawned process when ``parallel`` and there is more than one core.

    Each worker process runs a single job (``max_tasks_per_child=1``): MuJoCo's passive-force
    callback (``mjcb_passive``) is process-global, so no two simulations share a process.

    Parameters
    ----------
    scenario : Scenario
    jobs : sequence of Job or (method, variant)
    parallel : bool
        False runs the jobs in this process, one after another.
    max_workers : int, optional
        Default: min(cores, jobs).
    progress : bool
        A progress bar over finished jobs (tqdm; silent when output is not a terminal); when
        serial, also each method's own progress bar.

    Returns
    -------
    list of Run
        In the order of ``jobs``; failed jobs carry their error.
    """
    from tqdm.auto import tqdm

    jobs = [j if isinstance(j, Job) else Job(j[0], j[1]) for j in jobs]
    payload = _scenario_payload(scenario)
    cores = os.cpu_count() or 1
    workers = max_workers or min(cores, len(jobs))
    outcomes: list[dict[str, Any] | None] = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=f"compare {scenario.name}", unit="run", disable=None if progress else True)
    if parallel and workers > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, max_tasks_per_child=1) as pool:
            futures = {
                pool.submit(_execute, payload, j.method, j.variant, j.options, j.overrides): k for k, j in enumerate(jobs)
            }
            for fut in as_completed(futures):
                k = futures[fut]
                try:
                    outcomes[k] = fut.result()
                except Exception as exc:  # noqa: BLE001 -- a worker that died (segfault, OOM) is a failed run
                    outcomes[k] = {"result": None, "error": f"worker process failed: {type(exc).__name__}: {exc}", "wall_time": float("nan")}
                bar.set_postfix_str(jobs[k].method)
                bar.update()
        # a worker that crashed breaks the whole pool: rerun each affected job alone so that
        # only the job that crashes is reported as failed
        for k, out in enumerate(outcomes):
            if out is not None and out["result"] is None and "BrokenProcessPool" in str(out["error"]):
                j = jobs[k]
                with ProcessPoolExecutor(max_workers=1, mp_context=ctx, max_tasks_per_child=1) as solo:
                    try:
                        outcomes[k] = solo.submit(_execute, payload, j.method, j.variant, j.options, j.overrides).result()
                    except Exception as exc:  # noqa: BLE001 -- the job itself kills its process
                        outcomes[k]["error"] = f"worker process died: {type(exc).__name__}: {exc}"
    else:
        for k, j in enumerate(jobs):  # in process: each method may show its own progress bar
            outcomes[k] = _execute(payload, j.method, j.variant, j.options, j.overrides, progress)
            bar.update()
    bar.close()
    runs = []
    for j, out in zip(jobs, outcomes):
        assert out is not None
        runs.append(Run(j.method, j.variant, out["result"], out["error"], out["wall_time"]))
    return runs


# ---------------------------------------------------------------------------------------
# common grid and references
# ---------------------------------------------------------------------------------------


def _interp_time(t_new: FloatArray, t: FloatArray, data: FloatArray) -> FloatArray:
    """Linear interpolation along axis 0 (time) of an array of any trailing shape."""
    if t.shape == t_new.shape and np.allclose(t, t_new, rtol=0, atol=1e-12):
        return data.copy()
    flat = data.reshape(t.size, -1)
    out = np.empty((t_new.size, flat.shape[1]))
    for j in range(flat.shape[1]):
        out[:, j] = np.interp(t_new, t, flat[:, j])
    return out.reshape((t_new.size,) + data.shape[1:])


def _interp_sigma(s_new: FloatArray, s: FloatArray, data: FloatArray) -> FloatArray:
    """Linear interpolation along axis 1 (σ) of a (nt, ns, ...) array."""
    if s.shape == s_new.shape and np.allclose(s, s_new, rtol=0, atol=1e-12):
        return data.copy()
    moved = np.moveaxis(data, 1, -1)
    flat = moved.reshape(-1, s.size)
    out = np.array([np.interp(s_new, s, row) for row in flat])
    return np.moveaxis(out.reshape(moved.shape[:-1] + (s_new.size,)), -1, 1)


def resample(result: Result, time: FloatArray, sigma: FloatArray) -> Result:
    """A Result on another (time, σ) grid, by linear interpolation in σ, then in time.

    Parameters
    ----------
    result : Result
    time : ndarray, shape (nt,)
        Must lie inside the Result's time span (no extrapolation).
    sigma : ndarray, shape (ns,)

    Raises
    ------
    ValueError
        If ``time`` reaches outside the Result's output times.
    """
    time = np.asarray(time, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(result.time))))
    if time.min() < result.time[0] - tol or time.max() > result.time[-1] + tol:
        raise ValueError(
            f"{result.method}: output times {result.time[0]:g}…{result.time[-1]:g} s do not cover {time.min():g}…{time.max():g} s"
        )
    kw: dict[str, Any] = {}
    for name in ("length", "wet_length", "entry_angle"):
        kw[name] = _interp_time(time, result.time, getattr(result, name))
    kw["position"] = _interp_time(time, result.time, _interp_sigma(sigma, result.sigma, result.position))
    for name in LOAD_FIELDS + ("twist",):
        kw[name] = _interp_time(time, result.time, _interp_sigma(sigma, result.sigma, getattr(result, name)))
    return Result(time=time, sigma=sigma, meta=dict(result.meta), **kw)


def common_grid(scenario: Scenario, results: Sequence[Result]) -> tuple[FloatArray, FloatArray]:
    """The common (time, σ) grid: the scenario's output times inside every Result's span, its σ grid."""
    t = scenario.output_times()
    if results:
        lo = max(float(r.time[0]) for r in results)
        hi = min(float(r.time[-1]) for r in results)
        t = t[(t >= lo - 1e-9) & (t <= hi + 1e-9)]
    return t, scenario.sigma()


def reference_from_result(result: Result, time: FloatArray, sigma: FloatArray, name: str) -> Reference:
    """A converged Result as the Reference (every modelled load, |F| and the shape)."""
    r = resample(result, time, sigma)
    fields = {n: getattr(r, n) for n in LOAD_FIELDS if n not in r.not_modelled}
    fields["force_magnitude"] = r.force_magnitude()
    return Reference(name=name, time=r.time, sigma=r.sigma, fields=fields, position=r.position, closed_form=False,
                     scalars={"dt": float(result.meta.get("settings", {}).get("dt", float("nan")))})


#: reference field names → Result field names (where they differ)
_REFERENCE_FIELD_NAMES: dict[str, str] = {"resultant_force": "force_magnitude"}


def closed_form_reference(scenario: Scenario, time: FloatArray, sigma: FloatArray, ref: Any = None) -> Reference | None:
    """The closed form of :func:`tetherlab.reference.reference_for` on the common grid, or None.

    Every field the reference defines as a callable of s (``tension`` always; ``position``,
    ``resultant_force`` → ``force_magnitude``, … where defined) is evaluated at s = σ ℓ(t).
    The reference holds over its ``window`` (the whole run for static cases, the final 10 s
    of the tank test after the current ramp): ``Reference.valid``.

    Parameters
    ----------
    scenario : Scenario
    time, sigma : ndarray
        The common grid.
    ref : tetherlab.reference.Reference, optional
        Default: ``reference_for(scenario)``.
    """
    if ref is None:
        ref = reference_for(scenario)
        if ref is None:
            return None
    ell = scenario.motion.length(time)
    s = np.outer(ell, sigma)
    fields: dict[str, FloatArray] = {}
    position = None
    for key, fn in ref.fields.items():
        vals = np.array([np.asarray(fn(row), dtype=float) for row in s])
        if key == "position":
            position = vals
        else:
            fields[_REFERENCE_FIELD_NAMES.get(key, key)] = vals
    lo, hi = ref.window
    valid = (time >= lo - 1e-9) & (time <= hi + 1e-9)
    scalars = {k: float(v) for k, v in ref.scalars.items()}
    return Reference(name=f"closed form: {ref.description}", time=time, sigma=sigma, fields=fields, position=position,
                     valid=valid, closed_form=True, scalars=scalars)


def converged_job(scenario: Scenario, refine: int = REFERENCE_REFINEMENT, method: str = "shooting") -> Job:
    """The converged-reference run of physics.md §8.1: M1 with Δt / ``refine``."""
    return Job(method, None, None, {"simulation": {"dt": scenario.simulation.dt / refine}})


def converged_reference(scenario: Scenario, refine: int = REFERENCE_REFINEMENT, *, method: str = "shooting") -> Result:
    """The converged reference of physics.md §8.1: M1 (shooting) with Δt / ``refine``.

    Parameters
    ----------
    scenario : Scenario
    refine : int
        Δt refinement factor over the scenario's Δt.
    method : str
        The method that provides it (M1 by the decision of §8.1).

    Raises
    ------
    SolverError
        If the refined run fails.
    """
    from tetherlab import solvers

    fine = scenario.override(converged_job(scenario, refine, method).overrides or {})
    result = solvers.run(fine, method)
    result.meta["reference_refinement"] = refine
    return result


# ---------------------------------------------------------------------------------------
# scores
# ---------------------------------------------------------------------------------------


def tolerance_for(label: str, method: str) -> float:
    """Documented closed-form tolerance of a run (``TOLERANCES[label]``, else ``[method]``, else NaN)."""
    return float(TOLERANCES.get(label, TOLERANCES.get(method, float("nan"))))


def score(result: Result, reference: Reference, tolerance: float = float("nan")) -> Score:
    """A Result (on the reference's grid) against the reference.

    Parameters
    ----------
    result : Result
        Already on ``reference.time`` × ``reference.sigma`` (see :func:`resample`).
    reference : Reference
    tolerance : float
        Allowed ``end_tension_error`` (NaN: none; only closed forms get a verdict).
    """
    v = np.asarray(reference.valid, dtype=bool)
    T, Tr = result.tension[v], reference.fields["tension"][v]
    d = T - Tr
    # a free end carries no tension (tank test): relative errors only where the reference is loaded
    floor = _FREE_END_FRACTION * float(np.max(np.abs(Tr))) if Tr.size else 0.0
    ends = [np.abs(d[:, j]) / np.abs(Tr[:, j]) for j in (0, -1) if np.all(np.abs(Tr[:, j]) > floor)]
    end_err = float(np.max(np.concatenate(ends))) if ends and d.size else float("nan")
    pos_rms = float("nan")
    if reference.position is not None:
        dp = np.linalg.norm(result.position[v] - reference.position[v], axis=-1)
        pos_rms = float(np.sqrt(np.mean(dp**2)))
    within = None
    if reference.closed_form and math.isfinite(tolerance):
        within = bool(end_err <= tolerance)
    return Score(
        end_tension_error=end_err,
        tension_max=float(np.max(np.abs(d))) if d.size else float("nan"),
        tension_rms=float(np.sqrt(np.mean(d**2))) if d.size else float("nan"),
        position_rms=pos_rms,
        tolerance=tolerance,
        within=within,
    )


def pairwise_differences(results: Mapping[str, Result], rms: bool = False) -> dict[tuple[str, str], float]:
    """max |T_a − T_b| (or, with ``rms``, the RMS of T_a − T_b) over the common grid for every
    ordered pair of labels (a ≠ b), N."""
    out: dict[tuple[str, str], float] = {}
    for a, ra in results.items():
        for b, rb in results.items():
            if a != b:
                d = ra.tension - rb.tension
                out[(a, b)] = float(np.sqrt(np.mean(d**2)) if rms else np.max(np.abs(d)))
    return out


# ---------------------------------------------------------------------------------------
# Fig. 9 metric
# ---------------------------------------------------------------------------------------


def observation_values(result: Result, points: Sequence[float], quantity: str = "tension") -> FloatArray:
    """A quantity over time at distances ``points`` (m) from the lower end; shape (nt, npoints)."""
    return np.stack([result.at_arc_length(quantity, float(s), "lower") for s in points], axis=1)


def observation_errors(
    result: Result,
    points: Sequence[float],
    reference_values: Sequence[float],
    *,
    quantity: str = "tension",
    window: float = STEADY_WINDOW,
) -> FloatArray:
    """The paper's tank-test error per point: |mean_last_window(T_k) − T_ref(s_k)| / T_ref(s_k).

    Parameters
    ----------
    result : Result
    points : sequence of float
        Distances from the free (lower) end, m.
    reference_values : sequence of float
        Closed-form value at each point, N.
    quantity : str
        ``tension`` or ``force_magnitude`` (the clamped rig's gauges read |F|).
    window : float
        Averaging window at the end of the run, s (physics.md §7.2 C: 10 s).

    Returns
    -------
    ndarray, shape (npoints,)
        Relative errors (fractions).
    """
    vals = observation_values(result, points, quantity)
    sel = result.time >= result.time[-1] - window - 1e-9
    mean = vals[sel].mean(axis=0)
    ref = np.asarray(reference_values, dtype=float)
    return np.abs(mean - ref) / np.abs(ref)


#: the Fig. 9 quantities: Result field -> reference field (the clamped rig's gauges read |F|)
OBSERVED_QUANTITIES: dict[str, str] = {"tension": "tension", "force_magnitude": "resultant_force"}


@dataclass
class ObservationTable:
    """Fig. 9 of the paper, rerun: error per observation point per method (physics.md §7.2 C).

    Attributes
    ----------
    scenario : str
    quantity : str
        ``tension`` or ``force_magnitude``.
    points : tuple of float
        Distances from the free end, m.
    reference_values : ndarray, shape (npoints,)
        Closed-form values at the points, N.
    reference_name : str
    window : (float, float)
        Averaging window, s.
    series : dict
        label -> (time (nt,), values (nt, npoints)) on the common time grid.
    errors : dict
        label -> relative error per point (npoints,), NaN where the method does not model
        the quantity.
    rms_between : dict
        (label_a, label_b) -> RMS difference of the time series per point (npoints,), N.
    failures : dict
        label -> error message of the runs that failed.
    """

    scenario: str
    quantity: str
    points: tuple[float, ...]
    reference_values: FloatArray
    reference_name: str
    window: tuple[float, float]
    series: dict[str, tuple[FloatArray, FloatArray]]
    errors: dict[str, FloatArray]
    rms_between: dict[tuple[str, str], FloatArray]
    failures: dict[str, str]

    def markdown(self) -> str:
        """The table laid out like the paper's: one row per point, one error column per method."""
        labels = list(self.errors)
        out = io.StringIO()
        out.write(f"Fig. 9 on `{self.scenario}`: {self.quantity}, relative error of the mean over "
                  f"t = {self.window[0]:g} … {self.window[1]:g} s against {self.reference_name}\n\n")
        out.write("| point | s from free end (m) | reference (N) | " + " | ".join(labels) + " |\n")
        out.write("|---:|---:|---:|" + "---:|" * len(labels) + "\n")
        for j, s in enumerate(self.points):
            cells = [(_fmt(100 * self.errors[lab][j], 3) + " %") if math.isfinite(self.errors[lab][j]) else "—" for lab in labels]
            out.write(f"| {j + 1} | {s:.2f} | {_fmt(self.reference_values[j])} | " + " | ".join(cells) + " |\n")
        for lab, err in self.failures.items():
            out.write(f"\n{lab}: FAILED: {err}\n")
        if len(labels) > 1:
            out.write("\nRMS difference between the methods' time series (N), per point 1–4\n\n")
            out.write("| methods | " + " | ".join(f"point {j + 1}" for j in range(len(self.points))) + " |\n")
            out.write("|---|" + "---:|" * len(self.points) + "\n")
            for (a, b), v in self.rms_between.items():
                out.write(f"| {a} vs {b} | " + " | ".join(_fmt(x) for x in v) + " |\n")
        return out.getvalue()

    def rows(self) -> list[dict[str, Any]]:
        """Flat rows (point, s, reference, one error column per method) for the CSV."""
        return [
            {"scenario": self.scenario, "quantity": self.quantity, "point": j + 1, "s_m": s,
             "reference_N": float(self.reference_values[j]),
             **{f"error_{lab}": float(self.errors[lab][j]) for lab in self.errors}}
            for j, s in enumerate(self.points)
        ]


def observation_tables(
    scenario: Scenario,
    runs: Sequence[Run],
    points: Sequence[float] = TANK_OBSERVATION_POINTS,
    *,
    reference: Any = None,
) -> list[ObservationTable]:
    """Fig. 9 tables for a tank scenario: one per quantity the closed form defines.

    Parameters
    ----------
    scenario : Scenario
        A free-lower-end scenario with a closed form (tank_pinned: tension; tank_clamped:
        tension W s and the resultant |F|).
    runs : sequence of Run
    points : sequence of float
        Observation points, m from the free end.
    reference : tetherlab.reference.Reference, optional
        Default ``reference_for(scenario)``.

    Raises
    ------
    ValueError
        If the scenario has no closed-form reference.
    """
    ref = reference if reference is not None else reference_for(scenario)
    if ref is None:
        raise ValueError(f"scenario {scenario.name!r} has no closed-form reference for Fig. 9")
    good = [r for r in runs if r.ok]
    time, _ = common_grid(scenario, [r.result for r in good])  # type: ignore[misc]
    pts = np.asarray(points, dtype=float)
    window = (float(ref.window[0]), float(ref.window[1]))
    tables = []
    for quantity, ref_key in OBSERVED_QUANTITIES.items():
        if ref_key not in ref.fields:
            continue
        ref_vals = np.asarray(ref.fields[ref_key](pts), dtype=float)
        series: dict[str, tuple[FloatArray, FloatArray]] = {}
        errors: dict[str, FloatArray] = {}
        for r in good:
            res = r.result
            assert res is not None
            needed = ("tension", "shear_normal", "shear_binormal") if quantity == "force_magnitude" else ("tension",)
            if any(n in res.not_modelled for n in needed):
                errors[r.label] = np.full(pts.size, np.nan)
                continue
            vals = observation_values(res, pts, quantity)
            series[r.label] = (time, _interp_time(time, res.time, vals))
            errors[r.label] = observation_errors(res, pts, ref_vals, quantity=quantity, window=window[1] - window[0])
        labels = list(series)
        rms = {
            (a, b): np.sqrt(np.mean((series[a][1] - series[b][1]) ** 2, axis=0))
            for i, a in enumerate(labels) for b in labels[i + 1:]
        }
        tables.append(ObservationTable(
            scenario=scenario.name, quantity=quantity, points=tuple(float(p) for p in pts), reference_values=ref_vals,
            reference_name=f"closed form ({ref.description})", window=window, series=series, errors=errors,
            rms_between=rms, failures={r.label: str(r.error) for r in runs if not r.ok},
        ))
    return tables


def fig9(
    scenario: Scenario | str | Path,
    methods: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    parallel: bool = True,
    *,
    progress: bool = False,
) -> tuple[list[ObservationTable], dict[str, Path]]:
    """Run every method × variant on a tank scenario and write its Fig. 9 tables and figures.

    Writes ``fig9_<scenario>.md``, ``fig9_<scenario>.csv`` and
    ``fig9_<scenario>_<quantity>.png`` (the quantity over time at the four points, every
    method, the closed form beside) into ``out_dir`` (default ``logs/fig9/``).

    Returns
    -------
    tables : list of ObservationTable
    files : dict
        name -> path written.
    """
    from tetherlab import figures

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    runs = run_methods(scenario, plan_runs(methods, variants), parallel=parallel, progress=progress)
    tables = observation_tables(scenario, runs)
    out = Path(out_dir) if out_dir is not None else Path("logs") / "fig9"
    files: dict[str, Path] = {}
    for tab in tables:
        files[f"figure:{tab.quantity}"] = figures.observation_series(
            tab.series, tab.points, list(tab.reference_values), out / f"fig9_{scenario.name}_{tab.quantity}.png",
            quantity=tab.quantity.replace("_", " "), window=tab.window,
            title=f"{scenario.name}: {tab.quantity.replace('_', ' ')} at the observation points",
        )
    files["markdown"] = atomic_write_text(out / f"fig9_{scenario.name}.md", "\n".join(t.markdown() for t in tables))
    files["csv"] = atomic_write_text(out / f"fig9_{scenario.name}.csv", _csv_text([row for t in tables for row in t.rows()]))
    return tables, files


# ---------------------------------------------------------------------------------------
# the whole comparison
# ---------------------------------------------------------------------------------------


def compare(
    scenario: Scenario | str | Path,
    methods: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    reference: str | None = None,
    out_dir: str | Path | None = None,
    parallel: bool = True,
    *,
    table_times: Sequence[float] | None = None,
    options: Mapping[str, dict[str, Any]] | None = None,
    progress: bool = False,
    write: bool = True,
) -> Comparison:
    """Run every method × variant on one scenario and compare them.

    Parameters
    ----------
    scenario : Scenario or path
    methods : sequence of str, optional
        Default: every available method.
    variants : sequence of str, optional
        Restrict multi-variant methods to these variants (default: all).
    reference : str, optional
        ``None`` / ``"auto"``: the closed form if the scenario has one, else the converged M1;
        ``"closed"``: the closed form only (none if there is none); ``"converged"``: the
        converged M1 (physics.md §8.1); ``"none"``; or a method label among the runs
        (e.g. ``"shooting"``) to score the others against it.
    out_dir : path, optional
        Default ``logs/<scenario name>/``.
    parallel : bool
        Separate processes (spawn) when there is more than one core.
    table_times : sequence of float, optional
        Times of the end-load table (default: the first and last common output time).
    options : dict, optional
        Per-method options, ``{"lumped": {...}}``.
    progress : bool
        Progress bar over the runs.
    write : bool
        False skips every file (tables, figures, recording) — the Comparison is still returned.

    Returns
    -------
    Comparison
    """
    t_all = _time.perf_counter()
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    plan = plan_runs(methods, variants)
    jobs = [Job(m, v, dict((options or {}).get(m, {})) or None) for m, v in plan]
    mode = (reference or "auto").lower()
    ref_obj = reference_for(scenario) if mode in ("auto", "closed") else None
    want_converged = mode == "converged" or (mode == "auto" and ref_obj is None)
    if want_converged:
        jobs.append(converged_job(scenario))
    t0 = _time.perf_counter()
    runs = run_methods(scenario, jobs, parallel=parallel, progress=progress)
    t_methods = _time.perf_counter() - t0
    ref_run = runs.pop() if want_converged else None

    t_post = _time.perf_counter()
    good = [r for r in runs if r.ok]
    time, sigma = common_grid(scenario, [r.result for r in good] + ([ref_run.result] if ref_run and ref_run.ok else []))  # type: ignore[misc]
    for r in good:
        r.result = resample(r.result, time, sigma)  # type: ignore[arg-type]
    ref: Reference | None = None
    if ref_obj is not None:
        ref = closed_form_reference(scenario, time, sigma, ref_obj)
    elif want_converged and ref_run is not None:
        if ref_run.ok:
            dt = scenario.simulation.dt / REFERENCE_REFINEMENT
            ref = reference_from_result(ref_run.result, time, sigma, f"converged shooting (dt = {dt:g} s)")  # type: ignore[arg-type]
        else:
            log.warning("converged reference failed: %s", ref_run.error)
    elif mode not in ("auto", "closed", "converged", "none"):
        match = [r for r in good if r.label == reference]
        if not match:
            raise KeyError(f"reference {reference!r} is neither a mode (auto, closed, converged, none) nor a run among {[r.label for r in runs]}")
        ref = reference_from_result(match[0].result, time, sigma, f"method {reference}")  # type: ignore[arg-type]

    scores: dict[str, Score] = {}
    if ref is not None:
        for r in good:
            scores[r.label] = score(r.result, ref, tolerance_for(r.label, r.method))  # type: ignore[arg-type]
    pairwise = pairwise_differences({r.label: r.result for r in good})  # type: ignore[misc]
    if table_times is None:
        table_times = [float(time[0]), float(time[-1])] if time.size else []
    pairwise_rms = pairwise_differences({r.label: r.result for r in good}, rms=True)  # type: ignore[misc]
    cmp = Comparison(scenario, runs, ref, scores, pairwise, [float(t) for t in table_times], pairwise_rms=pairwise_rms)
    if ref_run is not None:
        cmp.timings["reference_run"] = ref_run.wall_time
        cmp.reference_error = ref_run.error
    t_post = _time.perf_counter() - t_post
    t_log = 0.0
    if write:
        t1 = _time.perf_counter()
        write_outputs(cmp, Path(out_dir) if out_dir is not None else Path("logs") / scenario.name)
        t_log = _time.perf_counter() - t1
    cmp.timings.update({"methods": t_methods, "postprocess": t_post, "logging": t_log, "total": _time.perf_counter() - t_all})
    return cmp


# ---------------------------------------------------------------------------------------
# tables and files
# ---------------------------------------------------------------------------------------


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(xf):
        return "—"
    return f"{xf:.{digits}g}"


def _time_index(time: FloatArray, t: float) -> int:
    return int(np.argmin(np.abs(time - t)))


def summary_rows(cmp: Comparison) -> list[dict[str, Any]]:
    """One flat row per run: status, costs, scores, end loads at the table times (the CSV)."""
    rows = []
    for r in cmp.runs:
        row: dict[str, Any] = {"method": r.label, "status": "ok" if r.ok else "failed", "error": r.error or ""}
        res = r.result
        steps, iters = solver_counts(res.meta) if res is not None else (None, None)
        row["wall_time_s"] = res.meta.get("wall_time_s") if res is not None else r.wall_time
        row["steps"] = steps
        row["iterations"] = iters
        sc = cmp.scores.get(r.label)
        row["end_tension_rel_error"] = sc.end_tension_error if sc else None
        row["tension_max_diff_N"] = sc.tension_max if sc else None
        row["tension_rms_diff_N"] = sc.tension_rms if sc else None
        row["position_rms_m"] = sc.position_rms if sc else None
        row["tolerance"] = sc.tolerance if sc else tolerance_for(r.label, r.method)
        row["within_tolerance"] = sc.within if sc else None
        for t in cmp.table_times:
            for q, _unit in END_QUANTITIES:
                for end, idx in (("lower", 0), ("upper", -1)):
                    key = f"{q}_{end}_t{t:g}"
                    if res is None or q in res.not_modelled:
                        row[key] = None
                    else:
                        row[key] = float(getattr(res, q)[_time_index(res.time, t), idx])
        rows.append(row)
    return rows


def comparison_markdown(cmp: Comparison) -> str:
    """The comparison tables (summary, end loads, pairwise) as Markdown."""
    sc = cmp.scenario
    out = io.StringIO()
    out.write(f"# Comparison on `{sc.name}`\n\n{sc.description}\n\n")
    if cmp.reference is not None:
        out.write(f"Reference: **{cmp.reference.name}**")
        if not bool(np.all(cmp.reference.valid)):
            t = cmp.reference.time[cmp.reference.valid]
            out.write(f" (steady; scored over t = {t[0]:g} … {t[-1]:g} s)")
        out.write("\n\n")
    else:
        err = cmp.reference_error
        out.write("Reference: none" + (f" (converged reference failed: {err})" if err else "") + "\n\n")
    if "reference_run" in cmp.timings:
        out.write(f"Converged-reference run (M1, Δt/{REFERENCE_REFINEMENT}): wall time {cmp.timings['reference_run']:.3g} s"
                  + (f", FAILED: {cmp.reference_error}" if cmp.reference_error else "") + "\n\n")
    rows = summary_rows(cmp)
    out.write("| method | status | wall time (s) | steps | iterations | end-T rel. error | tolerance | within | max ΔT (N) | RMS ΔT (N) | RMS Δr (m) |\n")
    out.write("|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|\n")
    for row in rows:
        status = "ok" if row["status"] == "ok" else f"FAILED: {row['error']}".replace("|", "/").replace("\n", " ")
        rel = row["end_tension_rel_error"]
        out.write(
            f"| {row['method']} | {status} | {_fmt(row['wall_time_s'], 3)} | {_fmt(row['steps'])} | {_fmt(row['iterations'])} | "
            f"{(_fmt(100 * rel, 3) + ' %') if rel is not None and math.isfinite(rel) else '—'} | "
            f"{(_fmt(100 * row['tolerance'], 3) + ' %') if row['tolerance'] is not None and math.isfinite(row['tolerance']) and cmp.reference is not None and cmp.reference.closed_form else '—'} | "
            f"{_fmt(row['within_tolerance'])} | {_fmt(row['tension_max_diff_N'])} | {_fmt(row['tension_rms_diff_N'])} | {_fmt(row['position_rms_m'])} |\n"
        )
    for t in cmp.table_times:
        out.write(f"\nEnd loads at t = {t:g} s (lower end / upper end; — = not modelled)\n\n")
        out.write("| method | " + " | ".join(f"{q} ({u})" for q, u in END_QUANTITIES) + " |\n")
        out.write("|---|" + "---:|" * len(END_QUANTITIES) + "\n")
        for row in rows:
            if row["status"] != "ok":
                continue
            cells = [f"{_fmt(row[f'{q}_lower_t{t:g}'])} / {_fmt(row[f'{q}_upper_t{t:g}'])}" for q, _ in END_QUANTITIES]
            out.write(f"| {row['method']} | " + " | ".join(cells) + " |\n")
        if cmp.reference is not None:
            k = _time_index(cmp.reference.time, t)
            cells = []
            for q, _ in END_QUANTITIES:
                f = cmp.reference.fields.get(q)
                cells.append("— / —" if f is None else f"{_fmt(f[k, 0])} / {_fmt(f[k, -1])}")
            out.write("| reference | " + " | ".join(cells) + " |\n")
    labels = [r.label for r in cmp.runs if r.ok]
    if len(labels) > 1:
        out.write("\nPairwise tension differences over all times and σ, max |ΔT| / RMS ΔT (N)\n\n")
        out.write("| | " + " | ".join(labels) + " |\n|---|" + "---:|" * len(labels) + "\n")
        for a in labels:
            cells = ["0" if a == b else f"{_fmt(cmp.pairwise[(a, b)])} / {_fmt(cmp.pairwise_rms.get((a, b)))}" for b in labels]
            out.write(f"| {a} | " + " | ".join(cells) + " |\n")
    return out.getvalue()




def _csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()))
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buf.getvalue()


def reference_curves(cmp: Comparison) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Per run, the tension difference to the reference along s at the valid time of largest |ΔT|."""
    curves: dict[str, tuple[FloatArray, FloatArray]] = {}
    ref = cmp.reference
    if ref is None:
        return curves
    idx = np.flatnonzero(ref.valid)
    for r in cmp.runs:
        if r.result is None:
            continue
        d = r.result.tension[idx] - ref.fields["tension"][idx]
        k = int(np.argmax(np.max(np.abs(d), axis=1)))
        s = ref.sigma * r.result.length[idx[k]]
        curves[f"{r.label} (t = {ref.time[idx[k]]:g} s)"] = (s, d[k])
    return curves


def write_outputs(cmp: Comparison, out_dir: Path) -> dict[str, Path]:
    """Write the tables, figures, Results and the rerun recording of a Comparison.

    Returns
    -------
    dict
        name -> path; also stored in ``cmp.files``. Part timings go to ``cmp.timings``.
    """
    from tetherlab import figures
    from tetherlab.rerun_log import write_recording

    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    t = _time.perf_counter()
    files["markdown"] = atomic_write_text(out_dir / "comparison.md", cmp.markdown())
    files["csv"] = atomic_write_text(out_dir / "comparison.csv", _csv_text(summary_rows(cmp)))
    labels = [r.label for r in cmp.runs if r.ok]
    pw = [{"method": a, "statistic": stat, **{b: (0.0 if a == b else table.get((a, b))) for b in labels}}
          for stat, table in (("max_abs_dT_N", cmp.pairwise), ("rms_dT_N", cmp.pairwise_rms)) for a in labels]
    files["pairwise"] = atomic_write_text(out_dir / "pairwise.csv", _csv_text(pw))
    cmp.timings["log_tables"] = _time.perf_counter() - t
    results = cmp.results
    t = _time.perf_counter()
    for r in cmp.runs:
        if r.result is not None:
            files[f"result:{r.label}"] = r.result.save(out_dir / "results" / f"{figures.file_label(r.label)}.npz")
    cmp.timings["log_results"] = _time.perf_counter() - t
    t = _time.perf_counter()
    if results:
        ref_ends = None
        if cmp.reference is not None:
            ref = cmp.reference
            ref_ends = {}
            for q, f in ref.fields.items():
                tt = ref.time[ref.valid]
                ref_ends[q] = (tt, f[ref.valid, 0], f[ref.valid, -1])
        title = f"{cmp.scenario.name}: end loads, all methods"
        files["end_loads"] = figures.end_loads_comparison(results, out_dir / "end_loads.png", reference=ref_ends, title=title)
        files["shapes"] = figures.shape_snapshots(results, out_dir / "shapes.png", title=f"{cmp.scenario.name}: shape snapshots")
        if cmp.reference is not None:
            files["reference_difference"] = figures.reference_difference(
                reference_curves(cmp), out_dir / "reference_difference.png",
                title=f"{cmp.scenario.name}: tension minus {cmp.reference.name}")
    cmp.timings["log_figures"] = _time.perf_counter() - t
    t = _time.perf_counter()
    if results:
        files["rrd"] = write_recording(results, cmp.scenario, out_dir / "comparison.rrd")
    cmp.timings["log_rerun"] = _time.perf_counter() - t
    cmp.files = files
    return files


def compare_cli(args: Any) -> int:
    """``tetherlab compare``: run, print the table, write ``logs/<scenario>/``.

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario``, ``methods`` (comma-separated or None), ``variants``, ``reference``,
        ``out``, ``serial``, ``quiet``.

    Returns
    -------
    int
        0 when at least one method finished (failures are in the table), 1 when all failed.
    """
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if getattr(args, "methods", None) else None
    variants = [v.strip() for v in args.variants.split(",") if v.strip()] if getattr(args, "variants", None) else None
    cmp = compare(
        args.scenario,
        methods=methods,
        variants=variants,
        reference=getattr(args, "reference", None),
        out_dir=getattr(args, "out", None),
        parallel=not getattr(args, "serial", False),
        progress=not getattr(args, "quiet", False),
    )
    print(cmp.markdown())
    for name, p in cmp.files.items():
        if not name.startswith("result:"):
            print(f"{name}: {p}")
    tm = cmp.timings
    parts = ", ".join(f"{k[4:]} {tm[k]:.2f} s" for k in ("log_tables", "log_results", "log_figures", "log_rerun") if k in tm)
    share = 100.0 * tm["logging"] / tm["total"] if tm["total"] > 0 else float("nan")
    print(f"wall time {tm['total']:.2f} s: methods {tm['methods']:.2f} s, writing outputs {tm['logging']:.2f} s "
          f"({share:.1f} %: {parts})")
    return cmp.exit_status
