"""Sweeps: a grid of scenarios × methods, run on Dask, resumable, collected into one table.

A sweep file (TOML, documented in ``docs/sweeps.md``) names a ``base`` scenario, a ``[grid]``
of dotted scenario keys with their values, the methods (and variants) and the metrics to
collect. :func:`load_sweep` validates it like a scenario: every grid value is set into the
base scenario's TOML dict and checked by the scenario loader itself
(:meth:`tetherlab.scenario.Scenario.from_dict`), every option by the method's declaration
(:func:`tetherlab.solvers.resolve`), all before anything runs. Errors are
:class:`~tetherlab.scenario.ScenarioError` naming the sweep file, the key and the value.

Each case × method is a :class:`Task` keyed by the sha256 of the resolved scenario, the
method, the variant, the validated options, the tetherlab version and the solver code hash
(:func:`tetherlab.evaluate.code_hash`). Its Result and row live in a content-addressed
:class:`~tetherlab.sweep_store.Store` under the output folder, so a rerun computes only what
is missing. The tasks run through :class:`tetherlab.executor.Executor` (a Dask cluster).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import itertools
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tetherlab.scenario import Scenario, ScenarioError, _read_with_base
from tetherlab.sweep_task import DETERMINISTIC_METRICS, METRICS  # noqa: F401  (the sweep API names them)
from tetherlab.sweep_task import CODE_VERSION_ENV, _import_solvers, case_metrics, code_version, run_task

__all__ = ["CODE_VERSION_ENV", "METRICS", "DETERMINISTIC_METRICS", "SweepSpec", "Case", "Task", "SweepRun", "load_sweep",
           "build_sweep", "expand", "tasks", "task_key", "code_version", "case_metrics", "run_task", "run_sweep", "sweep_cli"]

log = logging.getLogger(__name__)

REFERENCES: tuple[str, ...] = ("closed", "none")
_TOP_KEYS = {"name", "description", "base", "methods", "variants", "metrics", "reference", "grid", "set", "options"}


@dataclass(frozen=True)
class GridAxis:
    """One grid key and its values (in the order given)."""

    key: str
    values: tuple[Any, ...]


@dataclass
class SweepSpec:
    """A validated sweep (see the module docstring and ``docs/sweeps.md``).

    Attributes
    ----------
    name, description : str
    source : str
        The sweep file, or ``"command line"``; named by every error.
    base : Path
        The base scenario file.
    base_data : dict
        The base scenario's TOML after ``base`` merging, with the ``[set]`` keys applied.
    grid : list of GridAxis
    fixed : dict
        ``[set]``: dotted keys applied to every case.
    methods : list of (method, variant)
    options : dict
        Method options per method (``[options.<method>]``).
    metrics : tuple of str
        Names from :data:`METRICS`.
    reference : str
        One of :data:`REFERENCES`.
    """

    name: str
    description: str
    source: str
    base: Path
    base_data: dict[str, Any]
    grid: list[GridAxis]
    fixed: dict[str, Any] = field(default_factory=dict)
    methods: list[tuple[str, str]] = field(default_factory=list)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    metrics: tuple[str, ...] = tuple(METRICS)
    reference: str = "closed"

    @property
    def grid_keys(self) -> list[str]:
        return [a.key for a in self.grid]


@dataclass
class Case:
    """One point of the grid: its values and its validated scenario."""

    index: int
    values: dict[str, Any]
    scenario: Scenario


@dataclass
class Task:
    """One case × method × variant, with its store key."""

    case: Case
    method: str
    variant: str
    options: dict[str, Any]
    resolved_options: dict[str, Any]
    key: str

    @property
    def label(self) -> str:
        return self.method if self.variant == "default" else f"{self.method}[{self.variant}]"


# ---------------------------------------------------------------------------------------
# dotted keys and values
# ---------------------------------------------------------------------------------------


def set_dotted(data: dict[str, Any], key: str, value: Any, source: str, where: str) -> None:
    """Set ``a.b.c = value`` in nested dicts, creating missing tables.

    Raises
    ------
    ScenarioError
        For an empty part, or a part that is a value, not a table (``where`` names the table
        of the sweep file, e.g. ``grid``).
    """
    parts = key.split(".")
    if any(not p.strip() for p in parts):
        raise ScenarioError(source, f"[{where}] {key}", value, "a dotted scenario key such as environment.current.speed")
    node = data
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            prefix = ".".join(parts[: i + 1])
            raise ScenarioError(source, f"[{where}] {key}", value,
                                f"a key inside a table; in the base scenario {prefix} = {nxt!r} is a value, not a table")
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def _scalar(text: str) -> Any:
    """A command-line grid value: integer, float, true/false, else the string itself."""
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            continue
    return t


def parse_grid_arg(text: str, source: str = "command line") -> GridAxis:
    """``KEY=V1,V2,...`` (``--grid``) as a :class:`GridAxis`."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise ScenarioError(source, "--grid", text, "KEY=V1,V2,... with a dotted scenario key, e.g. environment.current.speed=0.1,0.2")
    return GridAxis(key.strip(), tuple(_scalar(v) for v in values.split(",") if v.strip()))


def _axis(source: str, key: str, spec: Any) -> GridAxis:
    """A ``[grid]`` entry: a non-empty list of values, or ``{start, stop, num}`` (linspace)."""
    where = f"[grid] {key}"
    if isinstance(spec, dict):
        unknown = set(spec) - {"start", "stop", "num"}
        if unknown or not {"start", "stop", "num"} <= set(spec):
            raise ScenarioError(source, where, spec, "a list of values or a range {start, stop, num}")
        for k in ("start", "stop"):
            v = spec[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScenarioError(source, f"{where}.{k}", v, "a finite number")
        n = spec["num"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ScenarioError(source, f"{where}.num", n, "an integer ≥ 1")
        # 12 significant digits: 0.3, not linspace's 0.30000000000000004, in the table and the keys
        return GridAxis(key, tuple(float(f"{x:.12g}") for x in np.linspace(spec["start"], spec["stop"], n)))
    if not isinstance(spec, list) or not spec:
        raise ScenarioError(source, where, spec, "a non-empty list of values or a range {start, stop, num}")
    return GridAxis(key, tuple(spec))


# ---------------------------------------------------------------------------------------
# reading and validating a sweep
# ---------------------------------------------------------------------------------------


def _read_sweep_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ScenarioError(path, "file", str(path), "an existing sweep TOML file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, "file", str(path), f"a readable UTF-8 file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "file", str(path), f"valid TOML ({exc})") from None


def is_sweep_file(path: str | Path) -> bool:
    """True when the TOML file has a ``[grid]`` table (a sweep, not a scenario)."""
    try:
        return isinstance(tomllib.loads(Path(path).read_text(encoding="utf-8")).get("grid"), dict)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _string_list(source: str, key: str, value: Any) -> list[str]:
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ScenarioError(source, key, value, "a non-empty list of names")
    return list(value)


def _method_pairs(source: str, methods: Any, variants: Any) -> list[tuple[str, str]]:
    """``methods`` (list) and ``variants`` (table method -> list, or a list for every method)."""
    from tetherlab import solvers

    names = _string_list(source, "methods", methods) if methods is not None else solvers.available_methods()
    pairs: list[tuple[str, str]] = []
    for m in names:
        if m not in solvers.METHODS:
            raise ScenarioError(source, "methods", m, f"methods from {sorted(solvers.METHODS)}")
        offered = solvers.variants(m)
        if isinstance(variants, dict):
            chosen = _string_list(source, f"[variants] {m}", variants[m]) if m in variants else [offered[0]]
        elif variants is not None:
            chosen = [v for v in _string_list(source, "variants", variants) if v in offered] or [offered[0]]
        else:
            chosen = [offered[0]]
        for v in chosen:
            if v not in offered:
                raise ScenarioError(source, f"[variants] {m}", v, f"a variant of {m}: one of {list(offered)}")
            pairs.append((m, v))
    if isinstance(variants, dict):
        for m in variants:
            if m not in names:
                raise ScenarioError(source, f"[variants] {m}", variants[m], f"variants of a chosen method: {names}")
    return pairs


def build_sweep(source: str, base: Path, grid: list[GridAxis], *, name: str | None = None, description: str = "",
                fixed: dict[str, Any] | None = None, methods: Any = None, variants: Any = None,
                options: dict[str, Any] | None = None, metrics: Any = None, reference: str = "closed") -> SweepSpec:
    """Validate the parts of a sweep (from a file or the command line) into a :class:`SweepSpec`.

    Every grid value is checked alone on the base scenario here; :func:`expand` checks the
    combinations.

    Raises
    ------
    ScenarioError
        Naming ``source``, the key and the value.
    """
    try:
        base_data = _read_with_base(base, ())
    except ScenarioError as exc:
        raise ScenarioError(source, "base", str(base), f"a valid scenario file ({exc})") from None
    fixed = dict(fixed or {})
    for key, value in fixed.items():
        set_dotted(base_data, key, value, source, "set")
        _check_scenario(source, f"[set] {key}", value, base_data, base)
    if not grid:
        raise ScenarioError(source, "[grid]", {}, "at least one dotted scenario key with its values")
    seen: set[str] = set()
    for axis in grid:
        if axis.key in seen:
            raise ScenarioError(source, f"[grid] {axis.key}", list(axis.values), "each key once")
        seen.add(axis.key)
        if not axis.values:
            raise ScenarioError(source, f"[grid] {axis.key}", [], "at least one value")
        for v in axis.values:
            data = copy.deepcopy(base_data)
            set_dotted(data, axis.key, v, source, "grid")
            _check_scenario(source, f"[grid] {axis.key}", v, data, base)
    metric_names = tuple(_string_list(source, "metrics", metrics)) if metrics is not None else tuple(METRICS)
    for m in metric_names:
        if m not in METRICS:
            raise ScenarioError(source, "metrics", m, f"metrics from {list(METRICS)}")
    if reference not in REFERENCES:
        raise ScenarioError(source, "reference", reference, f"one of {list(REFERENCES)}")
    opts = options or {}
    if not isinstance(opts, dict) or not all(isinstance(v, dict) for v in opts.values()):
        raise ScenarioError(source, "[options]", opts, "tables [options.<method>] of method options")
    spec = SweepSpec(name=name or base.stem, description=description, source=source, base=base, base_data=base_data,
                     grid=list(grid), fixed=fixed, methods=_method_pairs(source, methods, variants),
                     options={k: dict(v) for k, v in opts.items()}, metrics=metric_names, reference=reference)
    for m in spec.options:
        if m not in {p[0] for p in spec.methods}:
            raise ScenarioError(source, f"[options.{m}]", spec.options[m], f"options of a chosen method: {sorted({p[0] for p in spec.methods})}")
    _check_options(spec, _check_scenario(source, "base", str(base), base_data, base))
    return spec


def _check_options(spec: SweepSpec, scenario: Scenario) -> None:
    """Every method's options (``[options.<method>]`` over the scenario's own) through its declaration."""
    from tetherlab import solvers

    for method, variant in spec.methods:
        try:
            solvers.resolve(scenario, method, variant, spec.options.get(method, {}))
        except ScenarioError as exc:
            raise ScenarioError(spec.source, f"[options.{method}] ({exc.key})", exc.value, exc.expected) from None


def _check_scenario(source: str, key: str, value: Any, data: dict[str, Any], base: Path) -> Scenario:
    """Validate ``data`` through the scenario loader; its error renamed to the sweep's key."""
    try:
        return Scenario.from_dict(data, base)
    except ScenarioError as exc:
        raise ScenarioError(source, key, value, f"{exc.expected} (scenario check of {exc.key} = {exc.value!r})") from None


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (``docs/sweeps.md``).

    Raises
    ------
    ScenarioError
        Naming the sweep file, the key and the value.
    """
    path = Path(path)
    data = _read_sweep_toml(path)
    src = str(path)
    for k in data:
        if k not in _TOP_KEYS:
            raise ScenarioError(src, k, data[k], f"no such key; allowed keys are {sorted(_TOP_KEYS)}")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise ScenarioError(src, "base", base if base is not None else "<missing>", "a scenario file (path relative to the sweep file) or a shipped scenario name")
    base_path = _resolve_base(path.parent, base)
    grid = data.get("grid")
    if not isinstance(grid, dict):
        raise ScenarioError(src, "[grid]", grid if grid is not None else "<missing>", "a table of dotted scenario keys and their values")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise ScenarioError(src, "[set]", fixed, "a table of dotted scenario keys and values")
    for k in ("name", "description", "reference"):
        if k in data and not isinstance(data[k], str):
            raise ScenarioError(src, k, data[k], "a string")
    return build_sweep(src, base_path, [_axis(src, k, v) for k, v in _flatten(grid, grid=True).items()], name=data.get("name", path.stem),
                       description=data.get("description", ""), fixed=_flatten(fixed), methods=data.get("methods"),
                       variants=data.get("variants"), options=data.get("options"), metrics=data.get("metrics"),
                       reference=data.get("reference", "closed"))


def _flatten(table: dict[str, Any], prefix: str = "", grid: bool = False) -> dict[str, Any]:
    """Nested TOML tables (``[set.simulation] duration = 20``, or an unquoted dotted key) → dotted
    keys; in ``[grid]`` a table of only ``start``/``stop``/``num`` is a range, not a table."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not (grid and v and set(v) <= {"start", "stop", "num"}):
            out.update(_flatten(v, key + ".", grid))
        else:
            out[key] = v
    return out


def _resolve_base(folder: Path, base: str) -> Path:
    """A base path relative to the sweep file, else a shipped scenario name."""
    p = folder / base
    if p.exists() or "/" in base or base.endswith(".toml"):
        return p
    from tetherlab.resources import scenario_path

    try:
        return scenario_path(base)
    except FileNotFoundError:
        return p


# ---------------------------------------------------------------------------------------
# cases and tasks
# ---------------------------------------------------------------------------------------


def expand(spec: SweepSpec) -> list[Case]:
    """Every combination of the grid values (first key slowest), each validated.

    Raises
    ------
    ScenarioError
        For a combination the scenario loader refuses (naming every grid value of it).
    """
    cases = []
    for i, combo in enumerate(itertools.product(*(a.values for a in spec.grid))):
        data = copy.deepcopy(spec.base_data)
        values = dict(zip(spec.grid_keys, combo))
        for k, v in values.items():
            set_dotted(data, k, v, spec.source, "grid")
        key = "[grid] " + ", ".join(spec.grid_keys)
        scenario = _check_scenario(spec.source, key, list(combo), data, spec.base)
        cases.append(Case(i, values, scenario))
    return cases


def task_key(scenario: Scenario, method: str, variant: str, options: dict[str, Any], version: dict[str, str]) -> str:
    """sha256 of the resolved scenario, method, variant, validated options and code version."""
    payload = {"scenario": scenario.raw, "method": method, "variant": variant, "options": options, **version}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def tasks(spec: SweepSpec, cases: list[Case]) -> list[Task]:
    """Every case × (method, variant), options validated by the method's declaration.

    Raises
    ------
    ScenarioError
        For a bad option (``[options.<method>] key``) or one set through the grid.
    """
    from tetherlab import solvers

    version = code_version()
    out = []
    for case in cases:
        for method, variant in spec.methods:
            opts = spec.options.get(method, {})
            try:
                _, variant, resolved = solvers.resolve(case.scenario, method, variant, opts)
            except ScenarioError as exc:
                raise ScenarioError(spec.source, f"[options.{method}] ({exc.key})", exc.value, exc.expected) from None
            out.append(Task(case, method, variant, dict(opts), resolved, task_key(case.scenario, method, variant, resolved, version)))
    return out


# ---------------------------------------------------------------------------------------
# running a sweep
# ---------------------------------------------------------------------------------------


@dataclass
class SweepRun:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    spec : SweepSpec
    cases : list of Case
    tasks : list of Task
    rows : list of dict
        The table rows, one per task, in task order.
    computed : list of str
        Keys computed by this run (the others were in the store already).
    lost : dict
        Key -> why it was not stored (its worker died too often, or runs other code).
    files : dict
        Output name -> path (``parquet``, ``csv``, figures, recordings).
    interrupted : int or None
        The signal that stopped the run.
    """

    spec: SweepSpec
    cases: list[Case]
    tasks: list[Task]
    rows: list[dict[str, Any]] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)
    lost: dict[str, str] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)
    interrupted: int | None = None

    @property
    def exit_status(self) -> int:
        """0 when some task finished (failures are rows), 1 when none did; 128 + signal when stopped."""
        if self.interrupted:
            return 128 + int(self.interrupted)
        return 0 if any(r["status"] == "ok" for r in self.rows) else 1


def _priority(store: Any, tasks_: list[Task]) -> dict[str, float]:
    """Longest first: the mean stored wall time of the same method label (0 when none is known)."""
    seen: dict[str, list[float]] = {}
    for t in tasks_:
        row = store.row(t.key)
        w = row["metrics"].get("wall_time") if row else None
        if isinstance(w, float) and math.isfinite(w):
            seen.setdefault(t.label, []).append(w)
    return {label: float(np.mean(v)) for label, v in seen.items()}


def _row(task: Task, stored: dict[str, Any] | None, spec: SweepSpec, lost: str | None = None) -> dict[str, Any]:
    """The flat table row of a task (``lost`` or ``missing`` when nothing is stored)."""
    row: dict[str, Any] = {"case": task.case.index, **task.case.values, "method": task.method, "variant": task.variant}
    if stored is None:
        row.update(status="lost" if lost else "missing", message=lost or "not computed (interrupted)")
        metrics: dict[str, Any] = {}
    else:
        row.update(status=stored["status"], message=stored.get("message", ""))
        metrics = stored["metrics"]
    row.update({m: float(metrics.get(m, float("nan"))) for m in spec.metrics})
    row["key"] = task.key
    return row


def run_sweep(spec: SweepSpec, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              rrd: bool = False, retry_failed: bool = False, progress: bool = True, figures: bool = True,
              executor: Any = None) -> SweepRun:
    """Run what is missing from the store on Dask, then write the table, figures and recordings.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The sweep's output folder (the store is ``out/store``).
    scheduler : str, optional
        A running Dask scheduler (default ``$TETHERLAB_SCHEDULER``, else a local cluster).
    workers : int, optional
        Worker processes of the local cluster.
    rrd : bool
        Also write one rerun recording per case.
    retry_failed : bool
        Compute the tasks stored as ``failed`` again.
    progress : bool
        A progress bar over the tasks (silent when not on a terminal).
    executor : tetherlab.executor.Executor, optional
        A started executor to run on (kept open; ``scheduler`` and ``workers`` are then unused).

    Returns
    -------
    SweepRun
        ``interrupted`` is set when SIGINT/SIGTERM stopped the work; the store then holds every
        task that finished, each complete.
    """
    from tetherlab.executor import Call, Executor
    from tetherlab.sweep_output import write_figures, write_recordings, write_table
    from tetherlab.sweep_store import Store

    out = Path(out)
    cases = expand(spec)
    run = SweepRun(spec, cases, tasks(spec, cases))
    store = Store(out / "store")
    todo: dict[str, Task] = {}
    for t in run.tasks:
        row = store.row(t.key)
        if row is None or (retry_failed and row["status"] == "failed"):
            todo.setdefault(t.key, t)
    log.info("sweep %s: %d cases, %d tasks, %d in the store, %d to compute", spec.name, len(cases), len(run.tasks),
             len(run.tasks) - len(todo), len(todo))
    if todo:
        version = code_version()
        prior = _priority(store, run.tasks)
        order = list(todo.values())
        calls = [Call(t.key, run_task, ((t.case.scenario.raw, str(t.case.scenario.source)), t.method, t.variant,
                                        t.options, tuple(METRICS), spec.reference, version), prior.get(t.label, 0.0))
                 for t in order]

        def done(i: int, outcome: dict[str, Any]) -> None:
            t = order[i]
            if outcome.get("lost"):
                log.warning("%s on case %d not stored: %s", t.label, t.case.index, outcome.get("error"))
                run.lost[t.key] = str(outcome.get("error"))
                return
            if store.has(t.key) and not retry_failed:  # exactly once: never a second copy
                return
            metrics = dict(outcome.get("metrics") or {})
            metrics.setdefault("wall_time", outcome.get("wall_time", float("nan")))
            row = {"method": t.method, "variant": t.variant, "status": "ok" if outcome.get("result") is not None else "failed",
                   "message": outcome.get("error") or "", "metrics": metrics, "scenario": t.case.scenario.name,
                   "values": t.case.values}
            store.write(t.key, row, outcome.get("result"), t.case.scenario.raw)
            run.computed.append(t.key)

        with contextlib.nullcontext(executor) if executor is not None else Executor(scheduler, workers) as ex:
            ex.warm_up(_import_solvers)  # imports (and numba caches) before the first task
            run.interrupted = ex.run(calls, done, desc=f"sweep {spec.name}", progress=progress)
    run.rows = [_row(t, store.row(t.key), spec, run.lost.get(t.key)) for t in run.tasks]
    run.files.update(write_table(run.rows, spec.grid_keys, spec.metrics, out))
    if run.interrupted:
        return run
    if figures:
        for p in write_figures(run.rows, spec.grid_keys, spec.metrics, out):
            run.files[f"figure {p.stem}"] = p
    if rrd:
        for p in write_recordings(cases, run.tasks, store, out):
            run.files[f"recording {p.stem}"] = p
    return run


def sweep_cli(args: Any) -> int:
    """``tetherlab sweep``: validate everything, run what is missing, print the table and files.

    Parameters
    ----------
    args : argparse.Namespace
        ``sweep`` (a sweep file, or a base scenario with ``grid``), ``grid`` (list of
        ``KEY=V1,V2``), ``methods``, ``variants``, ``metrics``, ``out``, ``scheduler``,
        ``workers``, ``rrd``, ``retry_failed``, ``quiet``.

    Returns
    -------
    int
        0 when at least one task finished, 1 when none did.

    Raises
    ------
    ScenarioError
        Bad input (exit 2), before any cluster is started.
    tetherlab.jobs.Interrupted
        When SIGINT/SIGTERM stopped the sweep (exit 130/143); the store is consistent.
    """
    from tetherlab.cli import CLI_SOURCE, resolve_scenario
    from tetherlab.jobs import Interrupted

    spec = _spec_from_args(args, CLI_SOURCE, resolve_scenario)
    out = Path(args.out) if getattr(args, "out", None) else Path("logs") / "sweeps" / spec.name
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise ScenarioError(CLI_SOURCE, "--workers", workers, "an integer ≥ 1")
    run = run_sweep(spec, out, scheduler=getattr(args, "scheduler", None), workers=workers, rrd=bool(getattr(args, "rrd", False)),
                    retry_failed=bool(getattr(args, "retry_failed", False)), progress=not getattr(args, "quiet", False))
    from tetherlab.sweep_output import summary_text

    print(summary_text(run.rows, spec.grid_keys, spec.metrics))
    before = len(run.tasks) - len(run.computed) - len(run.lost) - sum(r["status"] == "missing" for r in run.rows)
    print(f"{len(run.tasks)} tasks: {len(run.computed)} computed, {before} from the store {out / 'store'}"
          + (f", {len(run.lost)} lost (not stored: rerun to compute them)" if run.lost else ""))
    for name, p in run.files.items():
        print(f"{name}: {p}")
    if run.interrupted:
        from tetherlab import cli

        done = getattr(cli, "_progress", None)  # the interrupt line of the command says what is kept
        if done is not None:
            done.done.append(f"{sum(r['status'] == 'ok' or r['status'] == 'failed' for r in run.rows)} of {len(run.rows)} "
                             f"tasks stored in {out / 'store'}, table {run.files.get('parquet')}")
        raise Interrupted(run.interrupted)
    return run.exit_status


def _spec_from_args(args: Any, source: str, resolve: Any) -> SweepSpec:
    """The sweep of the command line: a sweep file (its lists overridden by options), or a base with ``--grid``."""
    grid_args = list(getattr(args, "grid", None) or [])
    methods = getattr(args, "methods", None)
    variants = getattr(args, "variants", None)
    metrics = getattr(args, "metrics", None)
    path = Path(args.sweep)
    if path.is_file() and is_sweep_file(path):
        spec = load_sweep(path)
        if grid_args or methods or variants or metrics:
            extra = [parse_grid_arg(g, source) for g in grid_args]
            keep = [a for a in spec.grid if a.key not in {e.key for e in extra}]
            chosen = methods or list(dict.fromkeys(m for m, _ in spec.methods))
            names = _string_list(source, "--methods", chosen)
            own = {m: [v for mm, v in spec.methods if mm == m] for m in names if any(mm == m for mm, _ in spec.methods)}
            spec = build_sweep(source, spec.base, keep + extra, name=spec.name, description=spec.description, fixed=spec.fixed,
                               methods=names, variants=variants or own, options={k: v for k, v in spec.options.items() if k in names},
                               metrics=metrics or list(spec.metrics), reference=spec.reference)
        return spec
    if not grid_args:
        raise ScenarioError(source, "sweep", args.sweep, "a sweep file with a [grid] table, or a base scenario with --grid KEY=V1,V2")
    base = resolve(args.sweep)
    if not Path(base).is_file():
        raise ScenarioError(source, "sweep", args.sweep, "an existing sweep or scenario file, or a shipped scenario name")
    return build_sweep(source, Path(base), [parse_grid_arg(g, source) for g in grid_args], name=Path(base).stem,
                       methods=methods, variants=variants, metrics=metrics)
