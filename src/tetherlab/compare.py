"""Side by side: run every method × variant on one scenario and compare their Results.

:func:`compare` is thin orchestration over :mod:`tetherlab.runner` (the worker processes) and
:mod:`tetherlab.evaluate` (the reference, the scores, the formatter):

1. plan the runs (every available method × variant) and check the request before any solving
   (unknown methods, an unknown ``--reference``, an output folder that cannot be written);
2. the reference: the closed form of :func:`tetherlab.reference.reference_for` where the
   scenario has one, else the converged reference of physics.md §8.1
   (:func:`tetherlab.evaluate.converged_reference`: M1 at Δt/4, read from the on-disk cache or
   run beside the methods and then cached);
3. run the methods (static state solved once here, longest jobs first, interruptible);
4. put the Results on the common grid, score each against the reference and each other;
5. write ``logs/<scenario>/`` (or ``--out``): ``comparison.md`` / ``comparison.csv`` (status or
   error, wall time, the time step actually used and the run statistics, warnings, the end
   loads at chosen times, the errors against the method's documented tolerance),
   ``pairwise.csv``, ``end_loads.png``, ``shapes.png``, ``reference_difference.png``,
   ``comparison.rrd`` and ``results/<method>.npz``; with a vehicle (any lower end but a free
   one) also the vehicle table (in ``comparison.md`` and ``vehicle.csv``,
   :mod:`tetherlab.vehicle_report`) and ``vehicle_depth.png``, ``vehicle_pull.png``,
   ``vehicle_thrust.png`` (:func:`tetherlab.figures.vehicle_figures`).

Interrupted (SIGINT/SIGTERM), it keeps the Results that had finished, writes their tables
marked INCOMPLETE (no figures, no recording) and :func:`compare_cli` returns 130 / 143.

Nothing here knows which solver made a Result: everything goes through the Result contract
and :mod:`tetherlab.solvers`. The Fig. 9 metric of the tank test is
:func:`tetherlab.evaluate.observation_errors` (tables and figures: :mod:`tetherlab.observations`).
"""

from __future__ import annotations

import io
import logging
import os
import signal
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_write_text
from tetherlab.evaluate import (  # noqa: F401  (re-exported: the comparison's vocabulary)
    END_QUANTITIES,
    STEADY_WINDOW,
    Reference,
    Score,
    cached_reference,
    closed_form_reference,
    common_grid,
    converged_name,
    converged_overrides,
    csv_text,
    declared_time_step,
    file_label,
    fmt,
    markdown_table,
    method_tolerance,
    observation_errors,
    pairwise_differences,
    percent,
    resample,
    result_reference,
    score,
    stats_cells,
    stats_table,
    store_reference,
)
from tetherlab.result import Result
from tetherlab.observations import OBSERVED_QUANTITIES, ObservationTable, fig9, observation_tables  # noqa: F401
from tetherlab.runner import Job, Run, RunList, run_methods  # noqa: F401  (re-exported)
from tetherlab.scenario import Scenario, ScenarioError, load_scenario
from tetherlab.vehicle_report import vehicle_markdown, vehicle_rows

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: reference modes of :func:`compare` (besides a planned run's label)
REFERENCE_MODES: tuple[str, ...] = ("auto", "closed", "converged", "none")


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------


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
    table_times : list of float
        Times at which the end loads are tabulated, s.
    pairwise_rms : dict
        (label_a, label_b) -> RMS of T_a − T_b over the common grid, N.
    files : dict
        What was written: name -> Path.
    timings : dict
        Wall times, s: ``total``, ``methods``, ``postprocess``, ``logging`` and each part.
    reference_error : str or None
        Why the converged reference failed, if it did.
    reference_source : str
        ``"closed form"``, ``"cache"`` or ``"computed"`` (or ``""``).
    declared : dict
        label -> (dt, rule) the method declared before solving.
    interrupted : int or None
        The signal that stopped the runs (the tables are then marked incomplete).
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
    reference_source: str = ""
    declared: dict[str, tuple[float, str]] = field(default_factory=dict)
    interrupted: int | None = None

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
        """128 + signal when interrupted (130 SIGINT, 143 SIGTERM); else 0 when at least one
        method finished, 1 when every method failed."""
        if self.interrupted:
            return 128 + int(self.interrupted)
        return 0 if any(r.ok for r in self.runs) else 1

    def markdown(self) -> str:
        """The comparison tables as Markdown."""
        return comparison_markdown(self)


# ---------------------------------------------------------------------------------------
# planning and checking the request
# ---------------------------------------------------------------------------------------


def plan_runs(methods: Sequence[str] | None = None, variants: Sequence[str] | None = None) -> list[tuple[str, str | None]]:
    """Every (method, variant) to run.

    Parameters
    ----------
    methods : sequence of str, optional
        Default: :func:`tetherlab.solvers.available_methods`. A registered method that does
        not import is still planned (its run then fails and is reported).
    variants : sequence of str, optional
        Restrict methods that offer several variants to these (methods with one variant
        always run it).

    Returns
    -------
    list of (method, variant)
        ``variant`` None for a method's single variant.

    Raises
    ------
    ScenarioError
        For a method name that is not registered.
    """
    from tetherlab import solvers

    names = list(methods) if methods else solvers.available_methods()
    unknown = [n for n in names if n not in solvers.METHODS]
    if unknown:
        raise ScenarioError("command line", "--methods", ",".join(unknown), f"registered methods among {sorted(solvers.METHODS)}")
    out: list[tuple[str, str | None]] = []
    for name in names:
        try:
            offered = solvers.variants(name)
        except (ImportError, KeyError, AttributeError):
            out.append((name, None))
            continue
        if len(offered) == 1:
            out.append((name, None if offered[0] == "default" else offered[0]))
            continue
        chosen = [v for v in offered if variants is None or v in variants] or [offered[0]]
        out.extend((name, v) for v in chosen)
    return out


def _label(method: str, variant: str | None) -> str:
    return f"{method}[{variant}]" if variant else method


def reference_mode(reference: str | None, plan: Sequence[tuple[str, str | None]]) -> str:
    """The reference mode (one of :data:`REFERENCE_MODES`) or a planned run's label.

    Raises
    ------
    ScenarioError
        For anything else, before any solving.
    """
    mode = reference or "auto"
    if mode.lower() in REFERENCE_MODES:
        return mode.lower()
    labels = [_label(m, v) for m, v in plan]
    if mode in labels:
        return mode
    raise ScenarioError("command line", "--reference", mode, f"one of {', '.join(REFERENCE_MODES)} or a planned run among {labels}")


def prepare_out_dir(out_dir: str | Path) -> Path:
    """Create the output folder and check that it can be written, before any solving.

    Raises
    ------
    ScenarioError
        When it names a file, cannot be created or is not writable.
    """
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ScenarioError("command line", "--out", str(path), "a folder (it names a file)") from None
    except OSError as exc:
        raise ScenarioError("command line", "--out", str(path), f"a folder that can be created ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ScenarioError("command line", "--out", str(path), "a writable folder")
    return path


# ---------------------------------------------------------------------------------------
# the whole comparison
# ---------------------------------------------------------------------------------------


def _jobs(scenario: Scenario, plan: Sequence[tuple[str, str | None]], options: Mapping[str, dict[str, Any]] | None) -> list[Job]:
    return [Job(m, v, dict((options or {}).get(m, {})) or None) for m, v in plan]


def _score_all(cmp: Comparison, good: Sequence[Run]) -> None:
    if cmp.reference is None:
        return
    for r in good:
        try:
            cmp.scores[r.label] = score(r.result, cmp.reference, method_tolerance(r.method)[0])  # type: ignore[arg-type]
        except ValueError as exc:
            log.warning("%s not scored: %s", r.label, exc)


def _body_capable(
    scenario: Scenario, plan: list[tuple[str, str | None]], announce: Callable[[str], None] | None
) -> list[tuple[str, str | None]]:
    """The planned runs whose method can solve the scenario's lower end (before any solving).

    A body lower end (``[lower_end] kind = "body"``) is left out for a method without a body
    model, with one announced line; when no planned method has one, the refusal is raised.

    Raises
    ------
    ScenarioError
        Every planned method lacks the body model the scenario needs.
    """
    from tetherlab import solvers

    kept: list[tuple[str, str | None]] = []
    refused: dict[str, ScenarioError] = {}
    for method, variant in plan:
        try:
            solvers.check_body_support(solvers.method_spec(method), scenario)
        except ScenarioError as exc:
            refused.setdefault(method, exc)
            continue
        except (ImportError, AttributeError):
            pass  # planned anyway: its run fails and is reported (plan_runs)
        kept.append((method, variant))
    if refused and not kept:
        raise next(iter(refused.values()))
    if announce is not None:
        for method in refused:
            announce(f"{method}: left out: it has no body model for this scenario's lower end (docs/vehicle.md)")
    return kept


def _announce_plan(
    announce: Callable[[str], None], scenario: Scenario, jobs: Sequence[Job],
    declared: Mapping[str, tuple[float, str]], cached: bool,
) -> None:
    """One line per planned job before any solving: its declared time step and rule, or where the
    reference comes from (run beside the methods, or read from the cache when ``cached``)."""
    for j in jobs:
        if j.reference:
            announce(f"reference: {converged_name(scenario)}, run beside the methods (then cached)")
        else:
            dt, rule = declared.get(j.label, (float("nan"), "not declared"))
            announce(f"{j.label}: time step {fmt(dt)} s ({rule})")
    if cached:
        announce(f"reference: {converged_name(scenario)}, read from the cache")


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
    announce: Callable[[str], None] | None = None,
    scheduler: str | None = None,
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
        ``"closed"``: the closed form only; ``"converged"``: the converged M1 (physics.md §8.1);
        ``"none"``; or a planned run's label (e.g. ``"shooting"``) to score the others against it.
    out_dir : path, optional
        Default ``logs/<scenario name>/`` under the current directory.
    parallel : bool
        Separate processes (spawn) when there is more than one core.
    table_times : sequence of float, optional
        Times of the end-load table (default: the first and last common output time), s.
    options : dict, optional
        Per-method options, ``{"lumped": {...}}``.
    progress : bool
        Progress bar over the runs.
    write : bool
        False skips every file (the Comparison is still returned).
    announce : callable, optional
        Receives one line per planned run, before any solving: the time step the method
        declares and its rule (and where the reference comes from).
    scheduler : str, optional
        Run on Dask through :class:`tetherlab.executor.Executor` (the executor of
        ``tetherlab sweep``): a scheduler address or ``"local"``; default
        ``$TETHERLAB_SCHEDULER`` when set, else spawned processes (:mod:`tetherlab.runner`).

    Raises
    ------
    ScenarioError
        Before any solving: an unknown method, an unknown reference, an unwritable ``out_dir``.
    """
    t_all = _time.perf_counter()
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    plan = _body_capable(scenario, plan_runs(methods, variants), announce)
    mode = reference_mode(reference, plan)
    out = Path(out_dir) if out_dir is not None else Path("logs") / scenario.name
    if write:
        prepare_out_dir(out)
    jobs = _jobs(scenario, plan, options)
    closed = closed_form_reference(scenario) if mode in ("auto", "closed") else None
    want_converged = mode == "converged" or (mode == "auto" and closed is None)
    ref_result = cached_reference(scenario) if want_converged else None
    if want_converged and ref_result is None:
        jobs.append(Job("shooting", None, None, converged_overrides(scenario), reference=True))
    declared = {j.label: d for j in jobs if not j.reference and (d := declared_time_step(scenario, j.method, j.variant, j.options))}
    if announce is not None:
        _announce_plan(announce, scenario, jobs, declared, cached=want_converged and ref_result is not None)
    t0 = _time.perf_counter()
    runs = run_methods(scenario, jobs, parallel=parallel, progress=progress, scheduler=scheduler)
    t_methods = _time.perf_counter() - t0
    ref_run = runs.pop() if jobs[-1].reference else None
    if ref_run is not None and ref_run.result is not None:
        ref_result = ref_run.result
        store_reference(scenario, ref_result)

    t_post = _time.perf_counter()
    good = [r for r in runs if r.ok]
    time, sigma = common_grid(scenario, [r.result for r in good] + ([ref_result] if ref_result is not None else []))  # type: ignore[misc]
    for r in good:
        r.result = resample(r.result, time, sigma)  # type: ignore[arg-type]
    ref: Reference | None = None
    source = ""
    if closed is not None:
        ref, source = closed_form_reference(scenario, time, sigma), "closed form"
    elif want_converged and ref_result is not None:
        ref = result_reference(ref_result, time, sigma, name=converged_name(scenario), kind="converged")
        source = "computed" if ref_run is not None else "cache"
    elif mode not in REFERENCE_MODES:
        match = [r for r in good if r.label == mode]
        if match:
            ref, source = result_reference(match[0].result, time, sigma, name=f"method {mode}"), "run"  # type: ignore[arg-type]
    if table_times is None:
        table_times = [float(time[0]), float(time[-1])] if time.size else []
    results = {r.label: r.result for r in good}
    cmp = Comparison(scenario, list(runs), ref, {}, pairwise_differences(results), [float(t) for t in table_times],  # type: ignore[arg-type]
                     pairwise_rms=pairwise_differences(results, rms=True), reference_source=source,  # type: ignore[arg-type]
                     declared=declared, interrupted=runs.interrupted)
    _score_all(cmp, good)
    if ref_run is not None:
        cmp.timings["reference_run"] = ref_run.wall_time
        cmp.reference_error = ref_run.error
    elif mode not in REFERENCE_MODES and ref is None:
        cmp.reference_error = f"the reference run {mode} did not finish"
    t_post = _time.perf_counter() - t_post
    t_log = 0.0
    if write:
        t1 = _time.perf_counter()
        write_outputs(cmp, out)
        t_log = _time.perf_counter() - t1
    cmp.timings.update({"methods": t_methods, "postprocess": t_post, "logging": t_log, "total": _time.perf_counter() - t_all})
    return cmp


# ---------------------------------------------------------------------------------------
# tables and files
# ---------------------------------------------------------------------------------------


def _time_index(time: FloatArray, t: float) -> int:
    return int(np.argmin(np.abs(time - t)))


def _status(r: Run) -> str:
    if r.ok:
        return "ok"
    return "interrupted" if r.interrupted else "failed"


def summary_rows(cmp: Comparison) -> list[dict[str, Any]]:
    """One flat row per run: status, the run statistics, scores, end loads at the table times (the CSV)."""
    rows = []
    for r in cmp.runs:
        res = r.result
        row: dict[str, Any] = {"method": r.label, "status": _status(r), "error": r.error or ""}
        row["wall_time_s"] = res.meta.get("wall_time_s") if res is not None else r.wall_time
        decl = cmp.declared.get(r.label)
        row["dt_declared_s"] = decl[0] if decl else None
        st = stats_cells(res)
        row.update({k: v for k, v in st.items() if k != "warnings"})
        row["warnings"] = "; ".join(st["warnings"])
        sc = cmp.scores.get(r.label)
        row["end_tension_rel_error"] = sc.tension_error if sc else None
        row["tension_max_diff_N"] = sc.tension_max if sc else None
        row["tension_rms_diff_N"] = sc.tension_rms if sc else None
        row["position_rms_m"] = sc.shape_error if sc else None
        row["tolerance"] = sc.tolerance if sc else method_tolerance(r.method)[0]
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


def _incomplete_note(cmp: Comparison) -> str:
    name = signal.Signals(cmp.interrupted).name if cmp.interrupted else ""
    done = [r.label for r in cmp.runs if r.ok]
    left = [r.label for r in cmp.runs if r.interrupted]
    return (f"**INCOMPLETE: interrupted by {name}.** Finished: {', '.join(done) or 'none'}; "
            f"not finished: {', '.join(left) or 'none'}.\n\n")


def _reference_line(cmp: Comparison) -> str:
    if cmp.reference is None:
        err = cmp.reference_error
        return "Reference: none" + (f" (the reference failed: {err})" if err else "") + "\n\n"
    ref = cmp.reference
    out = f"Reference: **{ref.name}**"
    if cmp.reference_source in ("cache", "computed"):
        out += " (read from the cache)" if cmp.reference_source == "cache" else f" (computed, wall time {fmt(cmp.timings.get('reference_run'), 3)} s; cached)"
    if not bool(np.all(ref.valid)) and ref.scored_times.size:
        t = ref.scored_times
        out += f" (steady; scored over t = {t[0]:g} … {t[-1]:g} s)"
    if ref.average:
        out += "; compared with each method's mean over the window"
    return out + "\n\n"


def _summary_table(cmp: Comparison, rows: Sequence[dict[str, Any]]) -> str:
    closed = cmp.reference is not None and cmp.reference.closed_form
    body = []
    for row in rows:
        status = "ok" if row["status"] == "ok" else f"{row['status'].upper()}: {row['error']}"
        tol = percent(row["tolerance"]) if closed else "—"
        body.append([row["method"], status, fmt(row["wall_time_s"], 3), fmt(row["dt_used_s"]), fmt(row["time_steps"]),
                     fmt(row["nonlinear_iterations"]), percent(row["end_tension_rel_error"]), tol, fmt(row["within_tolerance"]),
                     fmt(row["tension_max_diff_N"]), fmt(row["tension_rms_diff_N"]), fmt(row["position_rms_m"]), row["warnings"] or "—"])
    head = ["method", "status", "wall time (s)", "Δt used (s)", "time steps", "iterations", "end-T rel. error", "tolerance",
            "within", "max ΔT (N)", "RMS ΔT (N)", "RMS Δr (m)", "warnings"]
    return markdown_table(head, body, "llrrrrrrlrrrl")


def _end_load_tables(cmp: Comparison, rows: Sequence[dict[str, Any]]) -> str:
    out = io.StringIO()
    for t in cmp.table_times:
        out.write(f"\nEnd loads at t = {t:g} s (lower end / upper end; — = not modelled)\n\n")
        body = [[row["method"]] + [f"{fmt(row[f'{q}_lower_t{t:g}'])} / {fmt(row[f'{q}_upper_t{t:g}'])}" for q, _ in END_QUANTITIES]
                for row in rows if row["status"] == "ok"]
        if cmp.reference is not None:
            k = _time_index(cmp.reference.time, t)
            cells = []
            for q, _ in END_QUANTITIES:
                f = cmp.reference.fields.get(q)
                cells.append("— / —" if f is None else f"{fmt(f[k, 0])} / {fmt(f[k, -1])}")
            body.append(["reference"] + cells)
        out.write(markdown_table(["method"] + [f"{q} ({u})" for q, u in END_QUANTITIES], body))
    return out.getvalue()


def comparison_markdown(cmp: Comparison) -> str:
    """The comparison tables (summary, run statistics, end loads, pairwise) as Markdown."""
    sc = cmp.scenario
    out = io.StringIO()
    out.write(f"# Comparison on `{sc.name}`\n\n{sc.description}\n\n")
    if cmp.interrupted:
        out.write(_incomplete_note(cmp))
    out.write(_reference_line(cmp))
    rows = summary_rows(cmp)
    out.write(_summary_table(cmp, rows))
    if cmp.declared:
        out.write("\nTime step each method declared before solving: "
                  + "; ".join(f"{lab} {fmt(dt)} s ({rule})" for lab, (dt, rule) in cmp.declared.items()) + "\n")
    out.write("\nRun statistics (from each Result's RunStats)\n\n")
    out.write(stats_table([r.label for r in cmp.runs], [r.result for r in cmp.runs]))
    out.write(_end_load_tables(cmp, rows))
    if not sc.lower_end_free:
        out.write(vehicle_markdown(vehicle_rows(cmp)))
    labels = [r.label for r in cmp.runs if r.ok]
    if len(labels) > 1:
        out.write("\nPairwise tension differences over all times and σ, max |ΔT| / RMS ΔT (N)\n\n")
        body = [[a] + ["0" if a == b else f"{fmt(cmp.pairwise[(a, b)])} / {fmt(cmp.pairwise_rms.get((a, b)))}" for b in labels]
                for a in labels]
        out.write(markdown_table([""] + labels, body))
    return out.getvalue()


def reference_curves(cmp: Comparison) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Per run, the tension difference to the reference along s at the valid time of largest |ΔT|."""
    curves: dict[str, tuple[FloatArray, FloatArray]] = {}
    ref = cmp.reference
    if ref is None:
        return curves
    idx = np.flatnonzero(ref.valid)
    for r in cmp.runs:
        if r.result is None or idx.size == 0:
            continue
        d = r.result.tension[idx] - ref.fields["tension"][idx]
        k = int(np.argmax(np.max(np.abs(d), axis=1)))
        curves[f"{r.label} (t = {ref.time[idx[k]]:g} s)"] = (ref.sigma * r.result.length[idx[k]], d[k])
    return curves


def _write_figures(cmp: Comparison, out_dir: Path, files: dict[str, Path]) -> None:
    from tetherlab import figures

    results = cmp.results
    if not results:
        return
    ref_ends = None
    if cmp.reference is not None:
        ref = cmp.reference
        ref_ends = {q: (ref.time[ref.valid], f[ref.valid, 0], f[ref.valid, -1]) for q, f in ref.fields.items()}
    name = cmp.scenario.name
    files["end_loads"] = figures.end_loads_comparison(results, out_dir / "end_loads.png", reference=ref_ends, title=f"{name}: end loads, all methods")
    files["shapes"] = figures.shape_snapshots(results, out_dir / "shapes.png", title=f"{name}: shape snapshots")
    if cmp.reference is not None:
        files["reference_difference"] = figures.reference_difference(
            reference_curves(cmp), out_dir / "reference_difference.png", title=f"{name}: tension minus {cmp.reference.name}")
    with_vehicle = [r for r in results if r.has_vehicle_series()]
    if with_vehicle and not cmp.scenario.lower_end_free:
        ref = cmp.reference
        ref_vehicle = None
        if ref is not None and ref.vehicle:
            ok = np.asarray(ref.valid, dtype=bool)
            ref_vehicle = (ref.time[ok], {k: v[ok] for k, v in ref.vehicle.items()})
        files.update(figures.vehicle_figures(with_vehicle, out_dir, reference=ref_vehicle, title=name))


def write_outputs(cmp: Comparison, out_dir: Path) -> dict[str, Path]:
    """Write the tables, Results, figures and the rerun recording of a Comparison (interrupted:
    tables and Results only).

    Returns
    -------
    dict
        name -> path; also stored in ``cmp.files``. Part timings go to ``cmp.timings``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    t = _time.perf_counter()
    files["markdown"] = atomic_write_text(out_dir / "comparison.md", cmp.markdown())
    files["csv"] = atomic_write_text(out_dir / "comparison.csv", csv_text(summary_rows(cmp)))
    labels = [r.label for r in cmp.runs if r.ok]
    pw = [{"method": a, "statistic": stat, **{b: (0.0 if a == b else table.get((a, b))) for b in labels}}
          for stat, table in (("max_abs_dT_N", cmp.pairwise), ("rms_dT_N", cmp.pairwise_rms)) for a in labels]
    files["pairwise"] = atomic_write_text(out_dir / "pairwise.csv", csv_text(pw))
    vrows = vehicle_rows(cmp) if not cmp.scenario.lower_end_free else []
    if vrows:
        files["vehicle"] = atomic_write_text(out_dir / "vehicle.csv", csv_text(vrows))
    cmp.timings["log_tables"] = _time.perf_counter() - t
    t = _time.perf_counter()
    for r in cmp.runs:
        if r.result is not None:
            files[f"result:{r.label}"] = r.result.save(out_dir / "results" / f"{file_label(r.label)}.npz")
    cmp.timings["log_results"] = _time.perf_counter() - t
    if not cmp.interrupted:
        t = _time.perf_counter()
        _write_figures(cmp, out_dir, files)
        cmp.timings["log_figures"] = _time.perf_counter() - t
        t = _time.perf_counter()
        if cmp.results:
            from tetherlab.rerun_log import write_recording

            files["rrd"] = write_recording(cmp.results, cmp.scenario, out_dir / "comparison.rrd")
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
        0 when at least one method finished (failures are in the table), 1 when all failed,
        130 / 143 when interrupted by SIGINT / SIGTERM.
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
        announce=lambda line: print(line, flush=True),
        scheduler=getattr(args, "scheduler", None),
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
    if cmp.interrupted:
        done = [r.label for r in cmp.runs if r.ok]
        print(f"interrupted by {signal.Signals(cmp.interrupted).name}: finished {', '.join(done) or 'nothing'}; "
              f"the tables of what finished are in {cmp.files.get('markdown', 'no file')} (marked INCOMPLETE)", flush=True)
    return cmp.exit_status
