"""Paper-style figures (matplotlib, Agg, off-screen) — presentation only, never called by solvers.

* :func:`paper_figures` — the paper's Fig. 4 / Fig. 5 panels for one Result: the six internal
  loads at the upper and lower endpoints over time, and shape snapshots.
* :func:`end_loads_comparison`, :func:`shape_snapshots`, :func:`reference_difference`,
  :func:`observation_series` — the side-by-side figures written by :mod:`tetherlab.compare`
  and ``comparisons/fig9.py``.
* :func:`vehicle_figures` — the vehicle against time, one curve per method (issue #12):
  ``vehicle_depth.png`` (z of the vehicle), ``vehicle_pull.png`` (the tether's pull
  ``tether_force_on_vehicle``: |F|, horizontal |F_h| and vertical F_z) and ``vehicle_thrust.png``
  (horizontal |F_h| and vertical F_z of the thrust; "not modelled" for a prescribed vehicle),
  written by :mod:`tetherlab.compare` and ``comparisons/vehicle_cases.py``.
* :func:`bench_plots` (:func:`pareto_plot`, :func:`convergence_plot`, :func:`scaling_plot`) —
  the plots of a ``tetherlab bench`` report.

Every figure is built on a :class:`matplotlib.figure.Figure` (no pyplot, no global backend
state) and written atomically (temporary file in the same folder, then rename).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from tetherlab.atomic import atomic_savefig
from tetherlab.evaluate import file_label  # noqa: F401  (re-exported)
from tetherlab.result import Result

FloatArray = NDArray[np.float64]

#: the six loads in the paper's panel order: (field, symbol, unit)
PANELS: tuple[tuple[str, str, str], ...] = (
    ("tension", "T", "N"),
    ("shear_binormal", "S_b", "N"),
    ("shear_normal", "S_n", "N"),
    ("moment_torsion", "M_t", "N·m"),
    ("moment_binormal", "M_b", "N·m"),
    ("moment_normal", "M_n", "N·m"),
)
#: endpoints as (label, column index in σ)
ENDS: tuple[tuple[str, int], ...] = (("upper endpoint (winch, s = ℓ)", -1), ("lower endpoint (s = 0)", 0))
_DPI = 120


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write a figure atomically; the format follows the suffix (default ``.png``).

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    return atomic_savefig(fig, path, dpi=_DPI)


def _colors(n: int) -> list[tuple[float, float, float, float]]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(k % 10) for k in range(n)]


def _not_modelled(ax, name: str) -> None:  # type: ignore[no-untyped-def]
    ax.text(0.5, 0.5, f"{name}\nnot modelled", ha="center", va="center", transform=ax.transAxes, color="0.4")


def horizontal_axis(result: Result) -> FloatArray:
    """Unit horizontal direction for side views: winch → lower end at the first output time.

    Falls back to the principal horizontal direction of all positions, then to x, when the
    chord is vertical (tank test).

    Returns
    -------
    ndarray, shape (3,)
    """
    p = result.position
    d = p[0, 0] - p[0, -1]
    d[2] = 0.0
    scale = max(float(np.ptp(p[..., 2])), 1e-9)
    if np.linalg.norm(d) > 1e-3 * scale:
        return d / np.linalg.norm(d)
    h = (p[..., :2] - p[0, -1, :2]).reshape(-1, 2)
    if np.max(np.abs(h)) > 1e-9:
        _, _, vt = np.linalg.svd(h - h.mean(axis=0), full_matrices=False)
        v = vt[0]
        if v[0] < 0 or (v[0] == 0 and v[1] < 0):
            v = -v
        return np.array([v[0], v[1], 0.0])
    return np.array([1.0, 0.0, 0.0])


def paper_figures(result: Result, out_dir: str | Path, *, snapshots: int = 6) -> list[Path]:
    """The paper's Fig. 4 / Fig. 5 panels for one Result, as PNG.

    Writes ``<label>_end_loads.png`` (a 2 × 6 grid: the six loads T, S_b, S_n, M_t, M_b, M_n at
    the upper and at the lower endpoint over time) and ``<label>_shapes.png`` (shape snapshots
    in the vertical plane of the chord and in plan view); for a body (the thrust modelled) also
    ``<label>_vehicle_depth.png``, ``<label>_vehicle_pull.png`` and ``<label>_vehicle_thrust.png``
    (:func:`vehicle_figure`).

    Parameters
    ----------
    result : Result
    out_dir : path
        Folder (created if needed).
    snapshots : int
        Number of shape snapshots, evenly spread over the output times.

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    stem = f"{result.meta.get('scenario', 'scenario')}_{file_label(result.method)}"
    fig = Figure(figsize=(18, 6.5), layout="constrained")
    axes = fig.subplots(2, len(PANELS), sharex=True)
    for row, (end_label, idx) in enumerate(ENDS):
        for col, (name, sym, unit) in enumerate(PANELS):
            ax = axes[row, col]
            if name in result.not_modelled:
                _not_modelled(ax, name)
            else:
                ax.plot(result.time, getattr(result, name)[:, idx], color="C0")
            ax.set_title(f"${sym}$ ({unit}), {end_label.split(' (')[0]}", fontsize=9)
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("t (s)")
    fig.suptitle(f"{result.meta.get('scenario', '')}: end loads, {result.method}")
    paths = [save_figure(fig, out_dir / f"{stem}_end_loads.png")]
    fig = shape_figure([result], snapshots=snapshots)
    fig.suptitle(f"{result.meta.get('scenario', '')}: shape snapshots, {result.method}")
    paths.append(save_figure(fig, out_dir / f"{stem}_shapes.png"))
    if result.has_vehicle_series() and _modelled(result, "thrust"):  # a body: its depth, pull and thrust too
        title = f"{result.meta.get('scenario', '')}, {result.method}"
        paths += [vehicle_figure([result], kind, out_dir / f"{stem}_{kind}.png", title=title)
                  for kind in VEHICLE_FIGURES]
    return paths


def shape_figure(results: Sequence[Result], *, snapshots: int = 6, times: Sequence[float] | None = None) -> Figure:
    """Shape snapshots of one or more Results: side view (horizontal along the chord vs z) and plan view.

    Parameters
    ----------
    results : sequence of Result
        Line style = snapshot time, colour = method (one method: colour = time).
    snapshots : int
        Number of snapshot times when ``times`` is not given.
    times : sequence of float, optional
        Snapshot times, s (nearest output time of each Result is drawn).
    """
    base = results[0]
    if times is None:
        idx = np.unique(np.linspace(0, base.time.size - 1, snapshots).round().astype(int))
        times = [float(base.time[k]) for k in idx]
    axis = horizontal_axis(base)
    across = np.array([-axis[1], axis[0], 0.0])
    origin = base.position[0, -1]
    fig = Figure(figsize=(12, 5), layout="constrained")
    side, plan = fig.subplots(1, 2)
    colors = _colors(len(results))
    from matplotlib import colormaps

    tmap = colormaps["viridis"]
    for j, res in enumerate(results):
        for i, t in enumerate(times):
            k = int(np.argmin(np.abs(res.time - t)))
            rel = res.position[k] - origin
            u, v, z = rel @ axis, rel @ across, res.position[k, :, 2]
            c = tmap(i / max(len(times) - 1, 1)) if len(results) == 1 else colors[j]
            lab = (f"t = {res.time[k]:.3g} s" if len(results) == 1 else (res.method if i == 0 else None))
            ls = "-" if len(results) == 1 else ("-", "--", ":", "-.")[i % 4]
            side.plot(u, z, ls, color=c, label=lab, lw=1.2)
            plan.plot(u, v, ls, color=c, lw=1.2)
    side.axhline(0.0, color="tab:blue", lw=0.8, alpha=0.6)
    side.set_xlabel("horizontal distance from the upper end along the chord (m)")
    side.set_ylabel("z (m)")
    side.set_aspect("equal", adjustable="datalim")
    side.grid(alpha=0.3)
    side.legend(fontsize=8)
    plan.set_xlabel("along the chord (m)")
    plan.set_ylabel("across the chord (m)")
    plan.set_aspect("equal", adjustable="datalim")
    plan.grid(alpha=0.3)
    if len(results) > 1:
        plan.set_title("line style: " + ", ".join(f"{('solid', 'dashed', 'dotted', 'dash-dot')[i % 4]} t = {t:.3g} s" for i, t in enumerate(times)), fontsize=8)
    return fig


def end_loads_comparison(
    results: Sequence[Result],
    path: str | Path,
    *,
    reference: Mapping[str, tuple[FloatArray, FloatArray, FloatArray]] | None = None,
    title: str = "",
) -> Path:
    """The six end loads over time for all methods on shared axes (6 rows × 2 ends).

    Parameters
    ----------
    results : sequence of Result
    path : path
        Output PNG.
    reference : dict, optional
        ``field -> (time (nt,), lower (nt,), upper (nt,))`` drawn as a black dashed line.
    title : str
    """
    fig = Figure(figsize=(12, 15), layout="constrained")
    axes = fig.subplots(len(PANELS), 2, sharex=True)
    colors = _colors(len(results))
    for row, (name, sym, unit) in enumerate(PANELS):
        for col, (end_label, idx) in enumerate(ENDS):
            ax = axes[row, col]
            for res, c in zip(results, colors):
                if name in res.not_modelled:
                    continue
                ax.plot(res.time, getattr(res, name)[:, idx], color=c, label=res.method, lw=1.2)
            if reference is not None and name in reference:
                t, lo, up = reference[name]
                ax.plot(t, lo if idx == 0 else up, "k--", lw=1.0, label="reference")
            if not ax.lines:
                _not_modelled(ax, name)
            ax.set_ylabel(f"${sym}$ ({unit})")
            if row == 0:
                ax.set_title(end_label)
            ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5), fontsize=9)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def shape_snapshots(results: Sequence[Result], path: str | Path, *, times: Sequence[float] | None = None, title: str = "") -> Path:
    """Shape snapshots of all methods side by side (see :func:`shape_figure`)."""
    fig = shape_figure(results, snapshots=4, times=times)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def reference_difference(
    curves: Mapping[str, tuple[FloatArray, FloatArray]],
    path: str | Path,
    *,
    quantity: str = "tension",
    unit: str = "N",
    title: str = "",
) -> Path:
    """Difference to the reference along s, one curve per method.

    Parameters
    ----------
    curves : dict
        ``label -> (s (ns,), difference (ns,))``, e.g. the largest |ΔT| over time at each s.
    path : path
    quantity, unit : str
        Axis label.
    """
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    for (label, (s, d)), c in zip(curves.items(), _colors(len(curves))):
        ax.plot(s, d, color=c, label=label)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("s from the lower end (m)")
    ax.set_ylabel(f"{quantity} − reference ({unit})")
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)


def observation_series(
    series: Mapping[str, tuple[FloatArray, FloatArray]],
    points: Sequence[float],
    reference: Sequence[float] | None,
    path: str | Path,
    *,
    quantity: str = "tension",
    title: str = "",
    window: tuple[float, float] | None = None,
) -> Path:
    """Fig. 9 layout: a quantity over time at observation points, every method, closed form beside.

    Parameters
    ----------
    series : dict
        ``label -> (time (nt,), values (nt, npoints))``, N.
    points : sequence of float
        Distances from the lower (free) end, m; one panel each.
    reference : sequence of float, optional
        Closed-form value at each point, N (drawn as a dashed line).
    path : path
    quantity : str
        Axis label.
    window : (float, float), optional
        Averaging window shaded on every panel, s.
    """
    n = len(points)
    fig = Figure(figsize=(4.2 * n, 4.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, sharex=True))
    colors = _colors(len(series))
    for j, (ax, s) in enumerate(zip(axes, points)):
        for (label, (t, v)), c in zip(series.items(), colors):
            ax.plot(t, v[:, j], color=c, label=label, lw=1.2)
        if reference is not None:
            ax.axhline(reference[j], color="k", ls="--", lw=1.0, label="closed form (§6.6)")
        if window is not None:
            ax.axvspan(window[0], window[1], color="0.85", zorder=0)
        ax.set_title(f"point {j + 1}: s = {s:.2f} m from the free end", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"{quantity} (N)")
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


# ---------------------------------------------------------------------------------------
# the vehicle (issue #12)
# ---------------------------------------------------------------------------------------

#: the vehicle figures: file stem -> (series, panels as (label, function of the (n, 3) series))
VEHICLE_FIGURES: dict[str, tuple[str, tuple[tuple[str, Any], ...]]] = {
    "vehicle_depth": ("vehicle_position", (("vehicle z (m)", lambda v: v[:, 2]),)),
    "vehicle_pull": ("tether_force_on_vehicle", (
        ("tether pull |F| (N)", lambda v: np.linalg.norm(v, axis=1)),
        ("horizontal |F_h| (N)", lambda v: np.hypot(v[:, 0], v[:, 1])),
        ("vertical F_z (N)", lambda v: v[:, 2]))),
    "vehicle_thrust": ("thrust", (
        ("thrust, horizontal |F_h| (N)", lambda v: np.hypot(v[:, 0], v[:, 1])),
        ("thrust, vertical F_z (N)", lambda v: v[:, 2]))),
}
#: figure titles of :data:`VEHICLE_FIGURES`
_VEHICLE_TITLES = {"vehicle_depth": "vehicle depth", "vehicle_pull": "the tether's pull on the vehicle (world frame)",
                   "vehicle_thrust": "vehicle thrust (world frame)"}


def _modelled(res: Result, name: str) -> bool:
    return name not in res.not_modelled and not bool(np.all(np.isnan(getattr(res, name))))


def vehicle_figure(
    results: Sequence[Result],
    kind: str,
    path: str | Path,
    *,
    reference: tuple[FloatArray, Mapping[str, FloatArray]] | None = None,
    title: str = "",
) -> Path:
    """One vehicle figure (:data:`VEHICLE_FIGURES` ``kind``) against time, one curve per method.

    The depth figure gets a second panel with z − z_ref of every method when a reference with a
    vehicle position is given (the curves of z alone lie within millimetres of each other); its
    axis is symmetric-log (linear within the smallest method's largest |Δz|) when the methods'
    largest |Δz| differ by more than 100×.

    Parameters
    ----------
    results : sequence of Result
        With the vehicle series (``Result.has_vehicle_series()``).
    kind : {"vehicle_depth", "vehicle_pull", "vehicle_thrust"}
    path : path
        Output PNG.
    reference : (ndarray (nt,), dict of ndarray (nt, 3)), optional
        Times (s) and the reference's vehicle series by Result name, drawn black dashed.
    title : str
        Prefix of the figure title (e.g. the scenario name).
    """
    name, panels = VEHICLE_FIGURES[kind]
    ref_t, ref_v = (reference[0], reference[1].get(name)) if reference is not None else (None, None)
    if ref_v is not None and np.all(np.isnan(ref_v)):
        ref_v = None
    diff = kind == "vehicle_depth" and ref_v is not None
    fig = Figure(figsize=(9, 2.2 + 2.3 * (len(panels) + diff)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(panels) + diff, 1, sharex=True))
    colors = _colors(len(results))
    for ax, (label, fn) in zip(axes, panels):
        for res, c in zip(results, colors):
            if _modelled(res, name):
                ax.plot(res.time, fn(getattr(res, name)), color=c, label=res.method, lw=1.2)
        if ref_v is not None:
            ax.plot(ref_t, fn(np.asarray(ref_v)), "k--", lw=1.0, label="reference")
        if not ax.lines:
            _not_modelled(ax, name)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if diff:
        ax = axes[-1]
        spans = []
        for res, c in zip(results, colors):
            dz = res.vehicle_position[:, 2] - np.interp(res.time, ref_t, np.asarray(ref_v)[:, 2])
            ax.plot(res.time, dz, color=c, lw=1.2)
            spans.append(float(np.max(np.abs(dz))))
        small = [x for x in spans if x > 1e-9]
        if small and max(small) > 100.0 * min(small):  # millimetres beside metres: both visible
            ax.set_yscale("symlog", linthresh=min(small))
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel("z − z of the reference (m)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    if axes[0].lines:
        axes[0].legend(fontsize=8)
    fig.suptitle(f"{title}: {_VEHICLE_TITLES[kind]}" if title else _VEHICLE_TITLES[kind])
    return save_figure(fig, path)


def vehicle_figures(
    results: Sequence[Result],
    out_dir: str | Path,
    *,
    reference: tuple[FloatArray, Mapping[str, FloatArray]] | None = None,
    title: str = "",
) -> dict[str, Path]:
    """The three vehicle figures (:func:`vehicle_figure`) into ``out_dir``.

    Returns
    -------
    dict
        ``vehicle_depth``, ``vehicle_pull``, ``vehicle_thrust`` -> the PNG written.
    """
    out = Path(out_dir)
    return {kind: vehicle_figure(results, kind, out / f"{kind}.png", reference=reference, title=title)
            for kind in VEHICLE_FIGURES}


# ---------------------------------------------------------------------------------------
# bench plots (tetherlab.bench)
# ---------------------------------------------------------------------------------------


def _metric_label(metric: str) -> str:
    return "max rel. end-tension error" if metric == "tension_error" else "RMS shape error (m)"


def pareto_plot(points: Sequence[Any], title: str, path: str | Path) -> Path:
    """Error against wall time per method (both metrics), with the Pareto front dashed.

    Parameters
    ----------
    points : sequence of tetherlab.bench.Point
        Successful points of one scenario.
    """
    from tetherlab.bench import pareto_front
    from tetherlab.evaluate import METRICS

    labels = list(dict.fromkeys(p.label for p in points))
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    for k, metric in enumerate(METRICS):
        ax = fig.add_subplot(1, 2, k + 1)
        for lab in labels:
            q = [p for p in points if p.label == lab and np.isfinite(getattr(p, metric)) and getattr(p, metric) > 0]
            if q:
                ax.loglog([p.wall_time_s for p in q], [getattr(p, metric) for p in q], "o", label=lab)
        front = [p for p in pareto_front(points, metric) if getattr(p, metric) > 0]
        if front:
            ax.loglog([p.wall_time_s for p in front], [getattr(p, metric) for p in front], "k--", lw=0.8, label="Pareto front")
        ax.set_xlabel("wall time (s, median of repeats)")
        ax.set_ylabel(_metric_label(metric))
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path)


def convergence_plot(points: Sequence[Any], title: str, path: str | Path) -> Path | None:
    """Error against h for the space and time sweeps, with slope-1 and slope-2 guides and the
    observed orders in the legend; None when there is no sweep."""
    from tetherlab.bench import observed_order
    from tetherlab.evaluate import METRICS, fmt

    kinds = [k for k in ("space", "time") if any(p.sweep == k for p in points)]
    if not kinds:
        return None
    labels = list(dict.fromkeys(p.label for p in points))
    fig = Figure(figsize=(11, 4.5 * len(kinds)), layout="constrained")
    for r, kind in enumerate(kinds):
        for k, metric in enumerate(METRICS):
            ax = fig.add_subplot(len(kinds), 2, 2 * r + k + 1)
            hs: list[float] = []
            e_ref = h_ref = 1.0
            for lab in labels:
                q = [p for p in points if p.label == lab and p.sweep == kind and np.isfinite(getattr(p, metric)) and getattr(p, metric) > 0]
                if not q:
                    continue
                order = observed_order(q, metric, kind)
                ax.loglog([p.h for p in q], [getattr(p, metric) for p in q], "o-", label=f"{lab} (order {fmt(order, 3)})")
                hs += [p.h for p in q]
                e_ref, h_ref = getattr(q[-1], metric), q[-1].h
            if hs:
                hh = np.array([min(hs), max(hs)])
                for slope, style in ((1, ":"), (2, "-.")):
                    ax.loglog(hh, e_ref * (hh / h_ref) ** slope, "k" + style, lw=0.8, label=f"slope {slope}")
                ax.legend(fontsize=7)
            ax.set_xlabel("Δs = ℓ/N (m)" if kind == "space" else "Δt used (s)")
            ax.set_ylabel(_metric_label(metric))
            ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def scaling_plot(rows: Sequence[Mapping[str, Any]], exponents: Mapping[str, float], path: str | Path) -> Path:
    """Stepping cost per simulated second against N, one line per method, exponent in the legend."""
    from tetherlab.evaluate import fmt

    fig = Figure(figsize=(6, 4.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for method, variant in dict.fromkeys((r["method"], r["variant"]) for r in rows):
        lab = f"{method}[{variant}]" if variant else method
        q = [r for r in rows if r["method"] == method and r["variant"] == variant and r["status"] == "ok" and r["cost_per_sim_s"]]
        if q:
            ax.loglog([r["segments"] for r in q], [r["cost_per_sim_s"] for r in q], "o-", label=f"{lab} (p = {fmt(exponents.get(lab), 3)})")
    ax.set_xlabel("segments N")
    ax.set_ylabel("stepping wall time per simulated second (s/s)")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title("cost against resolution")
    return save_figure(fig, path)


def bench_plots(report: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Every plot of a bench report: ``pareto_<scenario>.png``, ``convergence_<scenario>.png``
    and ``scaling.png``, written atomically into ``out_dir``."""
    from tetherlab.bench_report import report_points

    out = Path(out_dir)
    paths: list[Path] = []
    pts = report_points(dict(report))
    for name in dict.fromkeys(p.scenario for p in pts):
        mine = [p for p in pts if p.scenario == name and p.status == "ok"]
        paths.append(pareto_plot(mine, f"{name}: error against cost", out / f"pareto_{name}.png"))
        conv = convergence_plot(mine, f"{name}: convergence", out / f"convergence_{name}.png")
        if conv is not None:
            paths.append(conv)
    if report["scaling"]["rows"]:
        paths.append(scaling_plot(report["scaling"]["rows"], report["scaling"]["exponents"], out / "scaling.png"))
    return paths
