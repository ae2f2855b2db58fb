"""The outputs of a sweep: the tidy table (Parquet and CSV), the figures, the recordings.

* ``table.parquet`` / ``table.csv``: one row per case × method, columns ``case``, one column
  per grid key (named by the dotted key), ``method``, ``variant``, ``status`` (``ok``,
  ``failed``, ``lost``, ``missing``), ``message``, the chosen metrics, ``key`` (the store key).
* ``figures/<metric>__<grid key>.png``: each metric against each grid key, one line per method
  (per method and value of the other keys when the grid has several); ``figures/pareto.png``:
  the error–cost Pareto over the sweep (every row faint; per method its mean wall time
  against its worst tension error over the cases, the non-dominated methods joined).
* ``rrd/case_<n>.rrd`` on request: one rerun recording per case with every method's Result.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tetherlab.atomic import atomic_path, atomic_savefig, atomic_write_text

log = logging.getLogger(__name__)

#: the columns before the grid keys and after them
LEAD_COLUMNS: tuple[str, ...] = ("case",)
TASK_COLUMNS: tuple[str, ...] = ("method", "variant", "status", "message")


def columns(grid_keys: Sequence[str], metrics: Sequence[str]) -> list[str]:
    """The table's columns in order."""
    return [*LEAD_COLUMNS, *grid_keys, *TASK_COLUMNS, *metrics, "key"]


def write_table(rows: Sequence[dict[str, Any]], grid_keys: Sequence[str], metrics: Sequence[str], out: Path) -> dict[str, Path]:
    """Write ``table.parquet`` and ``table.csv`` (atomically).

    Parameters
    ----------
    rows : sequence of dict
        Flat rows with every column of :func:`columns`.

    Returns
    -------
    dict
        ``{"parquet": path, "csv": path}``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(grid_keys, metrics)
    data = {c: [r.get(c) for r in rows] for c in cols}
    arrays = {}
    for c in cols:
        if c in metrics:
            arrays[c] = pa.array([float("nan") if v is None else float(v) for v in data[c]], type=pa.float64())
        elif c == "case":
            arrays[c] = pa.array(data[c], type=pa.int64())
        else:
            arrays[c] = pa.array(data[c])
    table = pa.table(arrays)
    parquet = out / "table.parquet"
    with atomic_path(parquet) as tmp:
        pq.write_table(table, tmp)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _csv_cell(r.get(c)) for c in cols})
    return {"parquet": parquet, "csv": atomic_write_text(out / "table.csv", buf.getvalue())}


def _csv_cell(v: Any) -> Any:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)  # repr: the exact double
    return "" if v is None else v


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """The rows of ``table.parquet`` as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()  # type: ignore[no-any-return]


def _label(row: dict[str, Any]) -> str:
    return row["method"] if row.get("variant") in (None, "default") else f"{row['method']}[{row['variant']}]"


def write_figures(rows: Sequence[dict[str, Any]], grid_keys: Sequence[str], metrics: Sequence[str], out: Path) -> list[Path]:
    """Each numeric metric against each numeric grid key, one line per method; the Pareto figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from tetherlab.sweep_task import METRICS

    ok = [r for r in rows if r.get("status") == "ok"]
    paths: list[Path] = []
    folder = out / "figures"
    for key in grid_keys:
        if not all(isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool) for r in ok) or not ok:
            continue
        others = [k for k in grid_keys if k != key]
        for metric in metrics:
            lines: dict[str, list[tuple[float, float]]] = {}
            for r in ok:
                name = _label(r) + "".join(f", {k} = {r[k]:g}" if isinstance(r[k], float) else f", {k} = {r[k]}" for k in others)
                v = r.get(metric)
                if isinstance(v, (int, float)) and math.isfinite(v):
                    lines.setdefault(name, []).append((float(r[key]), float(v)))
            if not lines:
                continue
            fig, ax = plt.subplots(figsize=(6.4, 4.0))
            for name, pts in sorted(lines.items()):
                pts.sort()
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=name, ms=4)
            unit = METRICS.get(metric, ("", ""))[0]
            ax.set_xlabel(key)
            ax.set_ylabel(f"{metric} ({unit})" if unit and unit != "1" else metric)
            if metric in ("tension_error", "wall_time") and all(p[1] > 0 for pts in lines.values() for p in pts):
                ax.set_yscale("log")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
            paths.append(atomic_savefig(fig, folder / f"{metric}__{key}.png"))
            plt.close(fig)
    pareto = _pareto_figure(ok, folder / "pareto.png", plt)
    if pareto is not None:
        paths.append(pareto)
    return paths


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (cost, error), lowest cost first.

    A point is dominated when another has no higher cost and no higher error, one of them lower.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front: list[int] = []
    best = math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _pareto_figure(ok: Sequence[dict[str, Any]], path: Path, plt: Any) -> Path | None:
    """Every row faint; per method: mean wall time against the worst error over the sweep's
    cases (large markers), the non-dominated methods joined."""
    from matplotlib.ticker import NullFormatter

    pts = [(float(r["wall_time"]), float(r["tension_error"]), _label(r)) for r in ok
           if all(isinstance(r.get(m), float) and math.isfinite(r[m]) and r[m] > 0 for m in ("wall_time", "tension_error"))]
    if not pts:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    labels = sorted({p[2] for p in pts})
    agg = []
    for k, label in enumerate(labels):
        sel = [p for p in pts if p[2] == label]
        colour = f"C{k % 10}"
        ax.scatter([p[0] for p in sel], [p[1] for p in sel], s=12, alpha=0.35, color=colour)
        agg.append((float(np.mean([p[0] for p in sel])), float(max(p[1] for p in sel))))
        ax.scatter([agg[-1][0]], [agg[-1][1]], s=70, color=colour, edgecolor="k", label=f"{label} (mean cost, worst error)")
    front = pareto_front(agg)
    ax.plot([agg[i][0] for i in front], [agg[i][1] for i in front], "k--", lw=1, label="Pareto front of the methods")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("wall time per case (s)")
    ax.set_ylabel("end-tension error against the closed form (1)")
    ax.set_title(f"error-cost over the sweep ({len(pts)} rows; small: each case)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    out = atomic_savefig(fig, path)
    plt.close(fig)
    return out


def write_recordings(cases: Sequence[Any], tasks: Sequence[Any], store: Any, out: Path) -> list[Path]:
    """One rerun recording per case (``rrd/case_<n>.rrd``) with every stored Result of it."""
    from tetherlab.result import load_result
    from tetherlab.rerun_log import write_recording

    paths = []
    for case in cases:
        results = []
        for t in tasks:
            if t.case.index == case.index and store.result_path(t.key).is_file() and store.has(t.key):
                results.append(load_result(store.result_path(t.key)))
        if results:
            paths.append(write_recording(results, case.scenario, out / "rrd" / f"case_{case.index}.rrd",
                                         recording_id=f"sweep-case-{case.index}"))
    return paths


def summary_text(rows: Sequence[dict[str, Any]], grid_keys: Sequence[str], metrics: Sequence[str]) -> str:
    """A short markdown table of the rows (printed by ``tetherlab sweep``)."""
    from tetherlab.evaluate import fmt, markdown_table

    shown = [m for m in metrics if m in ("tension_upper_final", "tension_error", "excursion", "wall_time", "steps")] or list(metrics)[:4]
    header = ["case", *grid_keys, "method", "status", *shown]
    body = [[r["case"], *[r.get(k) for k in grid_keys], _label(r), r["status"], *[fmt(r.get(m)) for m in shown]] for r in rows]
    return markdown_table(header, [[fmt(c) if isinstance(c, float) else c for c in row] for row in body])


def finite(values: Sequence[Any]) -> np.ndarray:
    """The finite floats of ``values`` (None and NaN left out)."""
    arr = np.array([float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)], dtype=float)
    return arr[np.isfinite(arr)]
