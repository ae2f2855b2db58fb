"""The vehicle in the comparison tables (issue #12): per method, what the tether does to the vehicle.

Read from the four vehicle series of a Result (docs/results.md: ``vehicle_position``,
``vehicle_velocity``, ``thrust``, ``tether_force_on_vehicle``, (nt, 3), world frame, z up), so it
works for a prescribed vehicle (thrust not modelled) and for a body alike:

* :func:`vehicle_summary` — one Result's numbers: z(0), z(end) and the rise z(end) − z(0) (m),
  the largest |tether pull| and its vertical part at the end (N), and, where the thrust is
  modelled, the final and the largest vertical thrust F_z (signed, the sample of largest |F_z|)
  and horizontal thrust |F_h| = √(F_x² + F_y²) (N);
* :func:`vehicle_rows` — the rows of a :class:`~tetherlab.compare.Comparison` (each successful
  run, its errors against the reference from :func:`tetherlab.evaluate.vehicle_scores`, and a
  ``reference`` row when the reference has vehicle series): ``vehicle.csv``;
* :func:`vehicle_markdown` — the same as the Markdown table in ``comparison.md``;
* :func:`paper_case_rows` / :func:`paper_case_markdown` — paper case A's reported changes
  (physics.md §7.2 A: +1 m rise, +45 N / +55 N tension at the vehicle / the winch, −15 N /
  −45 N normal shear) beside each Result's change from t = 0 to its last output time.

Every cell is formatted by :mod:`tetherlab.evaluate` (``—`` = not modelled or no reference).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.evaluate import fmt, markdown_table, percent
from tetherlab.result import Result

FloatArray = NDArray[np.float64]

#: the per-Result columns of the vehicle table: (key, header, format digits)
SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("z_start_m", "z(0) (m)"),
    ("z_end_m", "z(end) (m)"),
    ("rise_m", "rise z(end) − z(0) (m)"),
    ("pull_max_N", "max pull (N)"),
    ("pull_vertical_end_N", "pull F_z(end) (N)"),
    ("thrust_vertical_end_N", "thrust F_z(end) (N)"),
    ("thrust_vertical_max_N", "thrust F_z, largest (N)"),
    ("thrust_horizontal_end_N", "thrust F_h(end) (N)"),
    ("thrust_horizontal_max_N", "thrust F_h, max (N)"),
)
#: the error columns (score attribute, header; relative ones as percentages)
ERROR_COLUMNS: tuple[tuple[str, str, bool], ...] = (
    ("vehicle_position_error", "max Δr_v (m)", False),
    ("vehicle_depth_error", "max Δz_v (m)", False),
    ("tether_force_error", "pull rel. error", True),
    ("thrust_error", "thrust rel. error", True),
)
#: paper case A's reported changes over the manoeuvre (physics.md §7.2 A): key -> (label, value, unit)
PAPER_CASE_A: dict[str, tuple[str, float, str]] = {
    "rise_m": ("vehicle rise z(end) − z(0)", 1.0, "m"),
    "dT_lower_N": ("ΔT(0), vehicle", 45.0, "N"),
    "dT_upper_N": ("ΔT(ℓ), winch", 55.0, "N"),
    "dSn_lower_N": ("ΔS_n(0), vehicle", -15.0, "N"),
    "dSn_upper_N": ("ΔS_n(ℓ), winch", -45.0, "N"),
}


SUMMARY_KEYS: tuple[str, ...] = tuple(k for k, _ in SUMMARY_COLUMNS)


def summary_of(position: FloatArray, pull: FloatArray, thrust: FloatArray | None) -> dict[str, float | None]:
    """The vehicle numbers (keys of :data:`SUMMARY_COLUMNS`) from the series.

    Parameters
    ----------
    position : ndarray, shape (nt, 3)
        The vehicle's position, m.
    pull : ndarray, shape (nt, 3)
        The tether's pull on it, N.
    thrust : ndarray, shape (nt, 3), or None
        Its thrust, N (None or all NaN: not modelled, the thrust entries are None).
    """
    z = position[:, 2]
    out: dict[str, float | None] = {
        "z_start_m": float(z[0]), "z_end_m": float(z[-1]), "rise_m": float(z[-1] - z[0]),
        "pull_max_N": float(np.max(np.linalg.norm(pull, axis=1))), "pull_vertical_end_N": float(pull[-1, 2]),
    }
    keys = ("thrust_vertical_end_N", "thrust_vertical_max_N", "thrust_horizontal_end_N", "thrust_horizontal_max_N")
    if thrust is None or bool(np.all(np.isnan(thrust))):
        return out | {k: None for k in keys}
    fz = thrust[:, 2]
    fh = np.hypot(thrust[:, 0], thrust[:, 1])
    values = (float(fz[-1]), float(fz[int(np.argmax(np.abs(fz)))]), float(fh[-1]), float(np.max(fh)))
    return out | dict(zip(keys, values))


def vehicle_summary(res: Result) -> dict[str, float | None]:
    """:func:`summary_of` a Result's vehicle series (its thrust only where modelled)."""
    thrust = None if "thrust" in res.not_modelled else res.thrust
    return summary_of(res.vehicle_position, res.tether_force_on_vehicle, thrust)


def vehicle_rows(cmp: Any) -> list[dict[str, Any]]:
    """One row per successful run with vehicle series (and ``reference`` when the reference has
    them and is not one of the runs): :func:`vehicle_summary` and the errors against the
    reference (:data:`ERROR_COLUMNS` and ``tether_force_max``, ``thrust_max`` in N; None without).

    Parameters
    ----------
    cmp : tetherlab.compare.Comparison
    """
    rows: list[dict[str, Any]] = []
    errors = tuple(k for k, _, _ in ERROR_COLUMNS) + ("tether_force_max", "thrust_max")
    for r in cmp.runs:
        res = r.result
        if res is None or not r.ok or not res.has_vehicle_series():
            continue
        row: dict[str, Any] = {"method": r.label, **vehicle_summary(res)}
        sc = cmp.scores.get(r.label)
        for key in errors:
            val = getattr(sc, key, None) if sc is not None else None
            row[key] = None if val is None or not np.isfinite(val) else float(val)
        rows.append(row)
    ref = cmp.reference
    wanted = {"vehicle_position", "tether_force_on_vehicle"}
    if rows and ref is not None and ref.kind != "method" and wanted <= set(ref.vehicle):
        v = ref.vehicle
        summary = summary_of(v["vehicle_position"], v["tether_force_on_vehicle"], v.get("thrust"))
        rows.append({"method": "reference", **summary} | {k: None for k in errors})
    return rows


def vehicle_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The vehicle table (rows of :func:`vehicle_rows`) as Markdown; empty without rows."""
    if not rows:
        return ""
    head = ["method"] + [h for _, h in SUMMARY_COLUMNS] + [h for _, h, _ in ERROR_COLUMNS]
    body = [[row["method"]] + [fmt(row.get(k)) for k in SUMMARY_KEYS]
            + [percent(row.get(k)) if rel else fmt(row.get(k)) for k, _, rel in ERROR_COLUMNS] for row in rows]
    note = ("\nVehicle (lower end, world frame, z up: z < 0 under water; pull = the magnitude of "
            "tether_force_on_vehicle, F_z its vertical part; thrust F_h = √(F_x² + F_y²); Δr_v, Δz_v = distance "
            "and depth difference to the reference; — = not modelled or no reference)\n\n")
    return note + markdown_table(head, body)


def paper_case_rows(results: Sequence[Result], labels: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Per Result, the changes from t = 0 to its last output time that paper case A reports
    (:data:`PAPER_CASE_A`; S_n changes None when not modelled), plus the end time ``t_end_s``."""
    rows = []
    for k, res in enumerate(results):
        row: dict[str, Any] = {"method": labels[k] if labels else res.method, "t_end_s": float(res.time[-1]),
                               "rise_m": float(res.vehicle_position[-1, 2] - res.vehicle_position[0, 2])}
        for q, short in (("tension", "dT"), ("shear_normal", "dSn")):
            for end, idx in (("lower", 0), ("upper", -1)):
                vals = getattr(res, q)[:, idx]
                row[f"{short}_{end}_N"] = None if q in res.not_modelled else float(vals[-1] - vals[0])
        rows.append(row)
    return rows


def paper_case_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The paper's case-A numbers beside each row of :func:`paper_case_rows` (one column each)."""
    head = ["quantity", "paper (§7.2 A)"] + [f"{r['method']} (t = {fmt(r['t_end_s'])} s)" for r in rows]
    body = [[f"{label} ({unit})", fmt(val)] + [fmt(r.get(key)) for r in rows]
            for key, (label, val, unit) in PAPER_CASE_A.items()]
    return markdown_table(head, body)
