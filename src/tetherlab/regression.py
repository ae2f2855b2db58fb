"""Accuracy-regression baselines: ``comparisons/baselines.json``, rerun by ``tests/test_regression.py``.

Each **case** is a scenario at a fixed quick resolution (``segments``, optionally a shorter
``duration``), run by every method and variant, scored by :func:`tetherlab.evaluate.score`
against the scenario's reference: the closed form where there is one, else the cached
converged reference (``paper_acceleration``: pay-out and motion, the dynamic case). Each
**entry** holds the two metrics of one method × variant × case and the method options it ran
with (a study setting of the case, e.g. M2's axial softening on a 30-s tank run).

Rules:

* An entry only ever holds a successful run: a run that fails when the baselines are written
  is an error of ``--update-baselines`` (nothing is written), and a rerun that fails is a
  regression.
* The check is relative to each baseline: a metric regresses when
  ``now > baseline · (1 + relative) + absolute`` (:data:`REGRESSION_REL_TOL`,
  :data:`REGRESSION_ABS_TOL`; the absolute part only keeps an exact zero checkable).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from tetherlab import evaluate
from tetherlab.atomic import atomic_write_text
from tetherlab.bench import Point, method_variants, run_point, scenario_by_name, with_resolution
from tetherlab.evaluate import METRICS, Runner, fmt, markdown_table

#: the baselines file (under the current directory: the repository's ``comparisons/``)
BASELINES_PATH: Path = Path("comparisons") / "baselines.json"
#: a metric may grow by this fraction of its own baseline …
REGRESSION_REL_TOL: float = 0.10
#: … plus this (1 for the tension error, m for the shape error): only so that a zero stays checkable
REGRESSION_ABS_TOL: float = 1.0e-9
#: the cases of a new baselines file (an existing file's own list wins)
DEFAULT_CASES: tuple[dict[str, Any], ...] = (
    {"scenario": "catenary_two_media", "segments": 20},
    {"scenario": "current_two_point", "segments": 20},
    {"scenario": "tank_pinned", "segments": 20},
    {"scenario": "paper_acceleration", "segments": 20, "duration": 10.0},
)
_ABOUT = ("Accuracy-regression baselines (tetherlab bench --update-baselines; tetherlab.regression). Per method, "
          "variant and case: tension_error (max relative end-tension error) and shape_error (RMS position error, m) "
          "against the scenario's closed form, or its cached converged reference where it has none "
          "(tetherlab.evaluate). Checked by tests/test_regression.py: now <= baseline * (1 + relative) + absolute.")


def case_key(case: dict[str, Any]) -> tuple[str, int, float | None]:
    """(scenario, segments, duration) of a case or an entry."""
    return (str(case["scenario"]), int(case["segments"]), case.get("duration"))


def entry_key(e: dict[str, Any]) -> tuple[str, str | None, str, int, float | None]:
    """(method, variant) + :func:`case_key`."""
    return (e["method"], e["variant"], *case_key(e))


def entry_label(e: dict[str, Any]) -> str:
    """``method[variant]-scenario-N20[-10s]``."""
    lab = f"{e['method']}[{e['variant']}]" if e["variant"] else e["method"]
    tail = f"-{e['duration']:g}s" if e.get("duration") is not None else ""
    return f"{lab}-{e['scenario']}-N{e['segments']}{tail}"


def load_baselines(path: str | Path = BASELINES_PATH) -> dict[str, Any]:
    """The baselines file: ``{"tolerance", "cases", "entries", …}`` (empty entries if absent)."""
    p = Path(path)
    if not p.exists():
        return {"tolerance": tolerance(), "cases": [dict(c) for c in DEFAULT_CASES], "entries": []}
    data = json.loads(p.read_text())
    # the first format listed cases as [scenario, segments]
    data["cases"] = [c if isinstance(c, dict) else {"scenario": c[0], "segments": int(c[1])} for c in data.get("cases", [])]
    return data  # type: ignore[no-any-return]


def tolerance() -> dict[str, float]:
    """The regression tolerance as stored in the file."""
    return {"relative": REGRESSION_REL_TOL, "absolute": REGRESSION_ABS_TOL}


def study_options(path: str | Path = BASELINES_PATH) -> dict[tuple[str, str], dict[str, Any]]:
    """(scenario, method) -> the options its baselines ran with (non-empty only)."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    try:
        entries = load_baselines(path).get("entries", [])
    except (OSError, ValueError):
        return out
    for e in entries:
        if e.get("options"):
            out[(e["scenario"], e["method"])] = dict(e["options"])
    return out


def regression_point(method: str, variant: str | None, case: dict[str, Any], options: dict[str, Any] | None = None,
                     runner: Runner | None = None) -> Point:
    """One case for one method × variant: run at the case's resolution and scored against the
    scenario's reference (closed form, else the cached converged reference)."""
    sc = with_resolution(scenario_by_name(case["scenario"]), segments=int(case["segments"]), duration=case.get("duration"))
    ref = evaluate.reference_for_scenario(sc)
    assert ref is not None
    ell = float(sc.motion.length(sc.t_start))
    return run_point(sc, method, variant, ref, sweep="regression", h=ell / int(case["segments"]), repeats=1, runner=runner,
                     options=options or None)


def rerun_entry(entry: dict[str, Any], runner: Runner | None = None) -> Point:
    """Rerun a baseline entry with its own options."""
    return regression_point(entry["method"], entry["variant"], entry, entry.get("options") or None, runner)


def compute_baselines(methods: Sequence[str] | None = None, runner: Runner | None = None, path: str | Path = BASELINES_PATH
                      ) -> tuple[list[dict[str, Any]], list[Point]]:
    """Entries for the given (default: available) methods, every variant and case.

    Returns
    -------
    entries : list of dict
        The successful runs, metrics at full precision.
    failed : list of Point
        Runs that failed (never an entry).
    """
    old = load_baselines(path)
    opts = {entry_key(e): e.get("options") or {} for e in old.get("entries", [])}
    entries, failed = [], []
    for method, variant in method_variants(methods):
        for case in old.get("cases") or DEFAULT_CASES:
            options = opts.get((method, variant, *case_key(case)), {})
            p = regression_point(method, variant, case, options, runner)
            if p.status != "ok":
                failed.append(p)
                continue
            entries.append({"method": method, "variant": variant, "scenario": case["scenario"], "segments": int(case["segments"]),
                            "duration": case.get("duration"), "dt": p.dt, "options": options, "reference": p.target,
                            "tension_error": _exact(p.tension_error), "shape_error": _exact(p.shape_error)})
    return entries, failed


def _exact(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def update_baselines(methods: Sequence[str] | None = None, path: str | Path = BASELINES_PATH, runner: Runner | None = None
                     ) -> tuple[dict[str, Any], list[Point]]:
    """Recompute the entries of the given (default: available) methods and rewrite the file,
    unless a run failed (then nothing is written). Entries of other methods are kept; entries are
    sorted, so the diff shows exactly what changed.

    Returns
    -------
    data : dict
        The file's content (written or not).
    failed : list of Point
    """
    from tetherlab.bench_report import package_versions

    old = load_baselines(path)
    new_entries, failed = compute_baselines(methods, runner, path)
    redone = {(m, v) for m, v in method_variants(methods)}
    kept = [e for e in old.get("entries", []) if (e["method"], e["variant"]) not in redone]
    entries = sorted(kept + new_entries, key=lambda e: (e["method"], e["variant"] or "", e["scenario"], e["segments"]))
    data = {"about": _ABOUT, "tolerance": tolerance(), "cases": old.get("cases") or [dict(c) for c in DEFAULT_CASES],
            "versions": package_versions(), "entries": entries}
    if not failed:
        atomic_write_text(Path(path), json.dumps(data, indent=1, allow_nan=False) + "\n")
    return data, failed


def update_baselines_cli(methods: Sequence[str] | None, path: str | Path = BASELINES_PATH) -> int:
    """``tetherlab bench --update-baselines``: rewrite the file, print the entries; 1 (and no file
    written) when a run failed."""
    data, failed = update_baselines(methods, path)
    for e in data["entries"]:
        print(f"  {entry_label(e):<60}tension {fmt(e['tension_error'])}  shape {fmt(e['shape_error'])}")
    if failed:
        for p in failed:
            print(f"FAILED {p.label} on {p.scenario} (N = {p.segments}): {p.error}")
        print(f"baselines NOT written: {len(failed)} runs failed (a failure is never a baseline)")
        return 1
    print(f"baselines written to {path} ({len(data['entries'])} entries)")
    return 0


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


def check_entry(entry: dict[str, Any], point: Point, rel_tol: float = REGRESSION_REL_TOL, abs_tol: float = REGRESSION_ABS_TOL
                ) -> list[RegressionRow]:
    """A rerun point against its entry: regressed when ``now > baseline·(1 + rel_tol) + abs_tol``,
    when the run failed, or when a metric the baseline had is missing now."""
    rows = []
    for metric in METRICS:
        base = entry.get(metric)
        now = getattr(point, metric)
        now = None if now is None or not math.isfinite(now) else float(now)
        args = (entry["method"], entry["variant"], entry["scenario"], metric)
        if point.status != "ok":
            rows.append(RegressionRow(*args, base, None, None, True, f"run failed: {point.error}"))
            continue
        if base is None:
            rows.append(RegressionRow(*args, None, now, None, now is not None, "no baseline value" if now is None else
                                      "metric now defined: rewrite the baseline"))
            continue
        limit = float(base) * (1.0 + rel_tol) + abs_tol
        if now is None:
            rows.append(RegressionRow(*args, base, None, limit, True, "metric missing"))
            continue
        note = "improved: consider --update-baselines" if now < 0.5 * float(base) else ""
        rows.append(RegressionRow(*args, float(base), now, limit, now > limit, note))
    return rows


def regression_table(rows: Sequence[RegressionRow]) -> str:
    """Markdown table of regression rows (regressed ones marked)."""
    body = [[f"{r.method}[{r.variant}]" if r.variant else r.method, r.scenario, r.metric, fmt(r.baseline, 6), fmt(r.now, 6),
             fmt(r.limit, 6), "REGRESSED" if r.regressed else "ok", r.note] for r in rows]
    return markdown_table(["method", "scenario", "metric", "baseline", "now", "limit", "verdict", "note"], body, "lllrrrll")


def check_regression_entries(entries: Sequence[dict[str, Any]], runner: Runner | None = None) -> list[RegressionRow]:
    """Rerun baseline entries; rows for all metrics (:func:`check_entry`). An entry whose method
    does not import gives regressed rows ("method not importable")."""
    from tetherlab.solvers import available_methods

    avail = set(available_methods())
    rows: list[RegressionRow] = []
    for e in entries:
        if e["method"] not in avail:
            rows += [RegressionRow(e["method"], e["variant"], e["scenario"], m, e.get(m), None, None, True, "method not importable")
                     for m in METRICS]
            continue
        rows += check_entry(e, rerun_entry(e, runner))
    return rows


def check_regression(path: str | Path = BASELINES_PATH, runner: Runner | None = None) -> list[RegressionRow]:
    """Rerun every entry of the baselines file."""
    return check_regression_entries(load_baselines(path)["entries"], runner)
