"""The vehicle in the rerun recording (issue #12; :mod:`tetherlab.rerun_log` calls this).

Per method (``<method>`` = the path-safe label of :func:`tetherlab.rerun_log.entity_label`), for
every Result with the vehicle series (docs/results.md) and a lower end that is not free:

* ``/vehicle/<method>/body`` — a Boxes3D of the body's size (``[lower_end] size``, else
  :data:`DEFAULT_SIZE`) centred on ``vehicle_position``, turned by the body's attitude
  R = R_z(ψ) R_x(γ(t)) (heading ψ of a body, 0 for a prescribed vehicle; the roll law γ(t) of
  ``scenario.motion.roll``), in the method's colour; one row per output time;
* ``/vehicle/<method>/tether_pull`` — an Arrows3D from the body centre along
  ``tether_force_on_vehicle`` × :func:`force_scale` (m per N, one scale for every method and
  both arrows: the largest force of the recording is drawn :func:`arrow_length` long), in the
  method's colour;
* ``/vehicle/<method>/thrust`` — the same for ``thrust``, in the method's colour lightened
  halfway to white; only where the thrust is modelled (a body: not for a prescribed vehicle);
* ``/vehicle_series/<quantity>/<method>`` — Scalars against ``sim_time``: ``z`` (the vehicle's
  z, m, negative under water), ``pull`` (|F|, N), ``pull_z`` (F_z, N), ``thrust_h`` (horizontal
  |F_h| of the thrust, N) and ``thrust_z`` (vertical thrust, N; both only where modelled);
  ``dz`` — z − z_ref against the difference reference's Result (M1, when one is in the
  recording; linear interpolation in time), m;
* ``/vehicle_series/note`` — a Markdown note with the arrow scale;
* ``/rov`` (a transform along the scenario's motion law) with ``/rov/body``: the prescribed
  path, or for a body the controller's reference track (labelled so).

The blueprint tab :func:`vehicle_tab` shows the scalars, one view per quantity.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.result import Result
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]

TIMELINE = "sim_time"
#: body size (length, width, height) when the scenario gives none, m
DEFAULT_SIZE: tuple[float, float, float] = (0.8, 0.6, 0.5)
#: the scalar timelines: entity part -> (view name, series (n, 3) of a Result field -> (n,))
SCALARS: dict[str, tuple[str, str, Any]] = {
    "z": ("vehicle z [m]", "vehicle_position", lambda v: v[:, 2]),
    "pull": ("tether pull |F| [N]", "tether_force_on_vehicle", lambda v: np.linalg.norm(v, axis=1)),
    "pull_z": ("tether pull, vertical F_z [N]", "tether_force_on_vehicle", lambda v: v[:, 2]),
    "thrust_h": ("thrust, horizontal |F_h| [N]", "thrust", lambda v: np.hypot(v[:, 0], v[:, 1])),
    "thrust_z": ("thrust, vertical F_z [N]", "thrust", lambda v: v[:, 2]),
}
_TRACK_RGB = (230, 160, 30)


def _modelled(res: Result, name: str) -> bool:
    return name not in res.not_modelled and not bool(np.all(np.isnan(getattr(res, name))))


def with_vehicle(scenario: Scenario, results: Sequence[Result]) -> list[int]:
    """Indices of the Results whose vehicle is drawn (vehicle series present, lower end not free)."""
    if scenario.lower_end_free:
        return []
    return [k for k, r in enumerate(results) if r.has_vehicle_series()]


def body_size(scenario: Scenario) -> FloatArray:
    """Box length, width, height of the vehicle, m: ``[lower_end] size`` or :data:`DEFAULT_SIZE`."""
    body = getattr(scenario.lower_end, "body", None)
    size = getattr(body, "size", None) if body is not None else None
    return np.asarray(DEFAULT_SIZE if size is None else size, dtype=float)


def attitude_quaternions(scenario: Scenario, time: FloatArray) -> FloatArray:
    """The body → world rotation R_z(ψ) R_x(γ(t)) as quaternions (x, y, z, w); shape (nt, 4).

    ψ is the body's heading (0 for a prescribed vehicle), γ the roll law of ``scenario.motion.roll``
    (the same law as :func:`tetherlab.vehicle.attitude`).
    """
    body = getattr(scenario.lower_end, "body", None)
    psi = float(body.heading) if body is not None else 0.0
    gamma = np.atleast_1d(np.asarray(scenario.motion.roll.angle(np.asarray(time, dtype=float)), dtype=float))
    cz, sz = math.cos(psi / 2), math.sin(psi / 2)
    cx, sx = np.cos(gamma / 2), np.sin(gamma / 2)
    return np.stack([cz * sx, sz * sx, cx * sz, cz * cx], axis=1)


def arrow_length(scenario: Scenario, scene_size: float) -> float:
    """Length of the largest force's arrow, m: twice the body's largest side or 8 % of the
    cable's extent, whichever is larger."""
    return max(2.0 * float(np.max(body_size(scenario))), 0.08 * scene_size)


def force_scale(scenario: Scenario, results: Sequence[Result], scene_size: float) -> float:
    """Arrow scale, m per N: the largest |thrust| or |pull| of any Result drawn :func:`arrow_length` long."""
    big = 0.0
    for r in results:
        for name in ("tether_force_on_vehicle", "thrust"):
            if _modelled(r, name):
                big = max(big, float(np.nanmax(np.linalg.norm(getattr(r, name), axis=1))))
    return arrow_length(scenario, scene_size) / big if big > 0 else 0.0


def _light(color: Sequence[int]) -> tuple[int, int, int]:
    return tuple(int(round(0.5 * (c + 255))) for c in color)  # type: ignore[return-value]


def log_track(rec: Any, scenario: Scenario, time: FloatArray) -> None:
    """``/rov``: the scenario's motion law (a prescribed vehicle's path, a body's reference track)."""
    import rerun as rr

    if scenario.lower_end_free:
        return
    pos = np.atleast_2d(scenario.motion.vehicle_position(np.asarray(time, dtype=float)))
    label = "reference track" if getattr(scenario, "lower_end_body", False) else "ROV"
    rgba = [*_TRACK_RGB, 255 if label == "ROV" else 90]
    rec.log("/rov/body", rr.Boxes3D(half_sizes=[0.5 * body_size(scenario)], colors=[rgba], labels=[label]), static=True)
    rr.send_columns("/rov", indexes=[rr.TimeColumn(TIMELINE, duration=time)],
                    columns=rr.Transform3D.columns(translation=pos), recording=rec)


def _log_scalar(rec: Any, entity: str, time: FloatArray, values: FloatArray, color: Sequence[int], name: str) -> None:
    import rerun as rr

    rec.log(entity, rr.SeriesLines(colors=[color], names=[name], widths=[1.5]), static=True)
    rr.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=time)],
                    columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)), recording=rec)


def log_vehicles(rec: Any, scenario: Scenario, results: Sequence[Result], labels: Sequence[str],
                 titles: Sequence[str], colors: Sequence[Sequence[int]], scene_size: float,
                 reference: Result | None = None) -> None:
    """Log the body, the arrows and the scalars of every Result with a vehicle (module docstring);
    ``reference`` (a Result with the vehicle series) adds the ``dz`` series of the others."""
    import rerun as rr

    drawn = with_vehicle(scenario, results)
    if not drawn:
        return
    half = 0.5 * body_size(scenario)
    scale = force_scale(scenario, [results[k] for k in drawn], scene_size)
    for k in drawn:
        res, lab, title, color = results[k], labels[k], titles[k], list(colors[k])
        times = [rr.TimeColumn(TIMELINE, duration=res.time)]
        centre = res.vehicle_position
        body = f"/vehicle/{lab}/body"
        rec.log(body, rr.Boxes3D.from_fields(half_sizes=[half], colors=[color], labels=[title]), static=True)
        quats = attitude_quaternions(scenario, res.time)
        cols = rr.Boxes3D.columns(centers=centre, quaternions=quats)
        rr.send_columns(body, indexes=times, columns=cols, recording=rec)
        arrows = (("tether_force_on_vehicle", "tether_pull", color), ("thrust", "thrust", list(_light(color))))
        for name, part, rgb in arrows:
            if not _modelled(res, name):
                continue
            entity = f"/vehicle/{lab}/{part}"
            rec.log(entity, rr.Arrows3D.from_fields(colors=[rgb], radii=[rr.Radius.ui_points(2.0)]), static=True)
            cols = rr.Arrows3D.columns(origins=centre, vectors=scale * getattr(res, name))
            rr.send_columns(entity, indexes=times, columns=cols, recording=rec)
        for q, (_view, name, fn) in SCALARS.items():
            if _modelled(res, name):
                _log_scalar(rec, f"/vehicle_series/{q}/{lab}", res.time, fn(getattr(res, name)), color, title)
        if reference is not None and reference is not res and reference.has_vehicle_series():
            z_ref = np.interp(res.time, reference.time, reference.vehicle_position[:, 2], left=np.nan, right=np.nan)
            _log_scalar(rec, f"/vehicle_series/dz/{lab}", res.time, res.vehicle_position[:, 2] - z_ref, color, title)
    note = ("## The vehicle\n\nPer method: the body as a box (its size, at its position and attitude) in the "
            "method's colour; the tether's pull on it (`tether_force_on_vehicle`) as an arrow from its centre in "
            "that colour, the thrust as an arrow in the lightened colour. Arrow scale: "
            f"**1 m = {1.0 / scale:.4g} N** (the largest force is drawn {arrow_length(scenario, scene_size):.3g} m "
            "long).\n" if scale > 0 else
            "## The vehicle\n\nNo force to draw (every pull and thrust is zero or not modelled).\n")
    rec.log("/vehicle_series/note", rr.TextDocument(note, media_type=rr.MediaType.MARKDOWN), static=True)


def vehicle_tab(scenario: Scenario, results: Sequence[Result], reference: Result | None = None,
                reference_name: str = "") -> Any | None:
    """The blueprint tab of the vehicle scalars (one time-series view per quantity modelled by
    some Result, ``dz`` against ``reference`` when given, and the note), or None without a vehicle."""
    import rerun.blueprint as rrb

    drawn = [results[k] for k in with_vehicle(scenario, results)]
    if not drawn:
        return None
    views = [rrb.TimeSeriesView(origin=f"/vehicle_series/{q}", name=view)
             for q, (view, name, _fn) in SCALARS.items() if any(_modelled(r, name) for r in drawn)]
    if reference is not None and reference.has_vehicle_series() and any(r is not reference for r in drawn):
        name = f"vehicle z − z of {reference_name} [m]"
        views.insert(1, rrb.TimeSeriesView(origin="/vehicle_series/dz", name=name))
    views.append(rrb.TextDocumentView(origin="/vehicle_series/note", name="vehicle: arrows"))
    return rrb.Vertical(*views, name="vehicle")
