"""The bench report: machine and versions, the Markdown tables, the files (plots: :mod:`tetherlab.figures`).

Every number is formatted by :mod:`tetherlab.evaluate`; the verdict of a point is its method's
declared tolerance against a closed form (:func:`verdict`), so a method that is wrong is
flagged in the table (``EXCEEDS`` or ``FAILED``, and listed under "Flagged").
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path
from typing import Any, Sequence

from tetherlab import evaluate
from tetherlab.atomic import atomic_write_text, jsonable
from tetherlab.bench import SCALING_SCENARIO, Point, pareto_front
from tetherlab.evaluate import fmt, markdown_table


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




def _nan_safe(p: Point) -> Point:
    """JSON turns NaN into None; turn it back for arithmetic."""
    for name in ("tension_error", "shape_error", "wall_time_s", "h", "dt"):
        if getattr(p, name) is None:
            setattr(p, name, float("nan"))
    return p


def report_points(report: dict[str, Any]) -> list[Point]:
    """The report's points as :class:`Point` (NaN restored)."""
    return [_nan_safe(Point(**p) if not isinstance(p, Point) else p) for p in report["points"]]


def _opts(p: Point) -> str:
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in (p.options or {}).items())


def verdict(p: Point) -> str:
    """The point's verdict against its method's declared tolerance (closed forms only):
    ``ok``, ``EXCEEDS`` or ``—``; ``FAILED`` for a run that failed."""
    if p.status != "ok":
        return "FAILED"
    return "—" if p.within is None else ("ok" if p.within else "EXCEEDS")


def _scenario_table(name: str, pts: Sequence[Point], target: dict[str, Any]) -> list[str]:
    out = [f"## {name}", "", f"Reference: {target.get('label')} ({target.get('kind')})", ""]
    front = {id(p) for p in pareto_front(pts)}
    body = []
    for p in pts:
        if p.status != "ok":
            body.append([p.label, p.sweep, p.segments, f"{p.dt:g}", "—", f"FAILED: {p.error}", "", "", "", "", "", "", "FAILED", "", _opts(p), ""])
            continue
        body.append([p.label, p.sweep, p.segments, f"{p.dt:g}", fmt(p.dt_used), fmt(p.tension_error, 4), fmt(p.shape_error, 4),
                     evaluate.percent(p.tolerance), fmt(p.wall_time_s, 4), fmt(p.steps), fmt(p.iterations),
                     "★" if id(p) in front else "", verdict(p), p.dt_rule or "", _opts(p), "; ".join(p.warnings or [])])
    head = ["method", "sweep", "N", "Δt asked (s)", "Δt used (s)", "max rel. end-tension error", "RMS shape error (m)",
            "tolerance", "wall time (s)", "steps", "iterations", "Pareto", "verdict", "Δt rule", "options", "warnings"]
    out.append(markdown_table(head, body, "llrrrrrrrrrclll" + "l"))
    flagged = sorted({p.label for p in pts if verdict(p) in ("EXCEEDS", "FAILED")})
    if flagged:
        out.append(f"**Flagged on {name}:** " + ", ".join(flagged) + " (failed, or outside the declared tolerance).\n")
    return out


def markdown_report(report: dict[str, Any]) -> str:
    """The Markdown tables of a bench report: per scenario, orders, scaling, MoorDyn."""
    out = [f"# tetherlab bench — {report['created']}", ""]
    if report.get("incomplete"):
        out += [f"**INCOMPLETE: {report['incomplete']}**", ""]
    m = report["machine"]
    out.append(f"Machine: {m['processor']} ({m['cpu_count']} cores), Python {m['python']}; "
               + ", ".join(f"{k} {v}" for k, v in report["versions"].items() if v))
    out.append("")
    pts = report_points(report)
    for name in dict.fromkeys(p.scenario for p in pts):
        out += _scenario_table(name, [p for p in pts if p.scenario == name], report["targets"].get(name, {}))
    if report["orders"]:
        out += ["## Observed orders (slope of log error against log h)", ""]
        body = [[o["scenario"], f"{o['method']}[{o['variant']}]" if o["variant"] else o["method"], o["sweep"],
                 fmt(o["order_tension_error"], 3), fmt(o["order_shape_error"], 3)] for o in report["orders"]]
        out.append(markdown_table(["scenario", "method", "sweep", "order (end tension)", "order (shape)"], body, "lllrr"))
    out += _scaling_lines(report["scaling"])
    out += _moordyn_lines(report["moordyn"])
    return "\n".join(out) + "\n"


def _scaling_lines(sc: dict[str, Any]) -> list[str]:
    if not sc["rows"]:
        return []
    out = ["## Scaling: stepping cost against N", "",
           f"Scenario {SCALING_SCENARIO}, each method as declared; RunStats' stepping wall time (set-up excluded). "
           "Per N: wall time per simulated second (s/s) / real-time factor (×) / cost per time step (ms).", ""]
    ns = sorted({r["segments"] for r in sc["rows"]})
    body = []
    for method, variant in dict.fromkeys((r["method"], r["variant"]) for r in sc["rows"]):
        lab = f"{method}[{variant}]" if variant else method
        cells = []
        for n in ns:
            r = next((r for r in sc["rows"] if r["method"] == method and r["variant"] == variant and r["segments"] == n), None)
            if r is None or r["status"] != "ok":
                cells.append("failed")
                continue
            ms = r.get("per_step_s")
            cells.append(f"{fmt(r['cost_per_sim_s'], 3)} / {fmt(r.get('real_time_factor'), 3)} / {fmt(None if ms is None else 1e3 * ms, 3)}")
        from tetherlab.bench import exponent

        mine = [r for r in sc["rows"] if r["method"] == method and r["variant"] == variant and r["status"] == "ok"]
        per_sim = exponent((r["segments"], r["cost_per_sim_s"]) for r in mine)
        body.append([lab] + cells + [fmt(sc["exponents"].get(lab), 3), fmt(per_sim, 3)])
    out.append(markdown_table(["method"] + [f"N = {n}" for n in ns]
                              + ["exponent p, cost per step ∝ N^p", "p, cost per simulated second"], body))
    return out


def _moordyn_lines(md: dict[str, Any]) -> list[str]:
    out = ["## MoorDyn beside M2 (lumped), same N and Δt", ""]
    if md["status"] != "ok":
        return out + [f"{md['status']}: {md.get('reason')}", ""]
    d_ = md["rows"][0].get("duration") if md["rows"] else None
    out += [f"Scenario {md['scenario']}, Δt = {md['dt']:g} s, d = {fmt(d_)} s; closed-form end tensions "
            f"{fmt(md.get('closed_form_tension_lower'), 6)} / {fmt(md.get('closed_form_tension_upper'), 6)} N.", "",
            "Speed: cost of the time stepping per simulated second, each code's initial equilibrium excluded "
            "(M2: (wall(2d) − wall(d))/d; MoorDyn: time in its Step calls / d); totals over d include it.", ""]
    body = [[r["segments"], fmt(r["marginal_lumped_s_per_s"]), fmt(r["marginal_moordyn_s_per_s"]), fmt(r["speed_ratio"], 3),
             fmt(r["wall_lumped_s"]), fmt(r["wall_moordyn_s"]),
             f"{fmt(r['tension_lower_lumped'], 6)} / {fmt(r['tension_lower_moordyn'], 6)}",
             f"{fmt(r['tension_upper_lumped'], 6)} / {fmt(r['tension_upper_moordyn'], 6)}", fmt(r["tension_rel_diff"], 3),
             fmt(r.get("lumped_vs_closed_form"), 3), fmt(r.get("moordyn_vs_closed_form"), 3)] for r in md["rows"]]
    head = ["N", "M2 (s/s)", "MoorDyn (s/s)", "M2 / MoorDyn", "M2 total (s)", "MoorDyn total (s)", "T lower M2 / MD (N)",
            "T upper M2 / MD (N)", "rel. diff", "M2 vs closed form", "MD vs closed form"]
    return out + [markdown_table(head, body, "r" * len(head))]


def write_report(report: dict[str, Any], out_dir: str | Path) -> dict[str, Any]:
    """Write ``results.json``, ``table.md`` and the plots (:func:`tetherlab.figures.bench_plots`)
    into ``out_dir``.

    Returns
    -------
    dict
        ``json``, ``table`` (Paths) and ``plots`` (list of Paths).
    """
    from tetherlab.figures import bench_plots

    out = Path(out_dir)
    j = atomic_write_text(out / "results.json", json.dumps(jsonable(report), indent=1, allow_nan=False) + "\n")
    t = atomic_write_text(out / "table.md", markdown_report(report))
    plots = bench_plots(report, out) if not report.get("incomplete") else []
    return {"json": j, "table": t, "plots": plots}
