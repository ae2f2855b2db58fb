"""Fig. 9 of the paper, rerun: the tank test's error per observation point (physics.md §7.2 C).

:func:`observation_tables` puts each method's tension (and, for the clamped rig, the resultant
|F| its gauges read) at the four observation points beside the closed form, with the paper's
metric (:func:`tetherlab.evaluate.observation_errors`: the mean over the final 10 s);
:func:`fig9` runs every method on a tank scenario and writes the tables and figures.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_write_text
from tetherlab.evaluate import _interp_time, common_grid, csv_text, fmt, observation_errors, observation_values
from tetherlab.reference import TANK_OBSERVATION_POINTS, reference_for
from tetherlab.runner import Run, run_methods
from tetherlab.scenario import Scenario, load_scenario

FloatArray = NDArray[np.float64]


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
            cells = [(fmt(100 * self.errors[lab][j], 3) + " %") if math.isfinite(self.errors[lab][j]) else "—" for lab in labels]
            out.write(f"| {j + 1} | {s:.2f} | {fmt(self.reference_values[j])} | " + " | ".join(cells) + " |\n")
        for lab, err in self.failures.items():
            out.write(f"\n{lab}: FAILED: {err}\n")
        if len(labels) > 1:
            out.write("\nRMS difference between the methods' time series (N), per point 1–4\n\n")
            out.write("| methods | " + " | ".join(f"point {j + 1}" for j in range(len(self.points))) + " |\n")
            out.write("|---|" + "---:|" * len(self.points) + "\n")
            for (a, b), v in self.rms_between.items():
                out.write(f"| {a} vs {b} | " + " | ".join(fmt(x) for x in v) + " |\n")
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

    from tetherlab.compare import plan_runs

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
    files["csv"] = atomic_write_text(out / f"fig9_{scenario.name}.csv", csv_text([row for t in tables for row in t.rows()]))
    return tables, files
