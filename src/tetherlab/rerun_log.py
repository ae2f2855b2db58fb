"""Result(s) → a headless rerun ``.rrd`` recording (rerun-sdk 0.41), methods side by side.

Layout of the recording (timeline ``sim_time``, a duration in seconds):

* ``/cable/<method>`` — the cable as a line strip per output time, one 2-point strip per
  segment so that each segment is coloured by its tension (colour scale shared by all
  methods; legend at ``/legend``: a colour bar in the 3D scene plus a text note);
* ``/rov`` (a transform following the prescribed lower-end path, box at ``/rov/body``) for a
  vehicle, ``/winch`` (box at the upper end);
* ``/environment/water_surface`` and ``/environment/pool_floor`` — static geometry;
* ``/loads/<quantity>/<location>/<method>`` — scalars: the six loads (and ``force_magnitude``)
  at ``lower_end``, ``winch`` and the observation points (``s0.30m`` = 0.30 m from the lower end).

``<method>`` is the Result's method label made path-safe (``lumped[published]`` →
``lumped_published``; :func:`entity_label`). Everything is logged column-wise
(``rr.send_columns``), one call per entity, so the cost does not grow with per-step Python
overhead. A default blueprint shows the 3D scene beside time-series views of T, S_n and M_b.
The file is written atomically (temporary file in the same folder, then rename).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_path
from tetherlab.result import LOAD_FIELDS, Result
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

APP_ID = "tetherlab"
#: quantities logged as scalars (the six loads and the resultant |F|)
SCALAR_QUANTITIES: tuple[str, ...] = LOAD_FIELDS + ("force_magnitude",)
#: colormap of the tension colouring
COLORMAP = "turbo"
_ROV_HALF_SIZE = (0.4, 0.3, 0.25)


def entity_label(label: str) -> str:
    """A method label as one entity-path part: letters, digits, ``_`` and ``-`` only."""
    return re.sub(r"_+$", "", re.sub(r"[^A-Za-z0-9_\-]+", "_", label))


def location_label(s: float) -> str:
    """Entity-path part for an observation point at distance s (m) from the lower end."""
    return f"s{s:.2f}m"


def _rgba(values: FloatArray, vmin: float, vmax: float) -> NDArray[np.uint8]:
    from matplotlib import colormaps

    span = vmax - vmin if vmax > vmin else 1.0
    x = np.clip((np.asarray(values, dtype=float) - vmin) / span, 0.0, 1.0)
    return (np.asarray(colormaps[COLORMAP](x)) * 255).round().astype(np.uint8)


def _method_color(k: int) -> list[int]:
    from matplotlib import colormaps

    c = colormaps["tab10"](k % 10)
    return [round(255 * v) for v in c[:3]]


def write_recording(
    results: Sequence[Result],
    scenario: Scenario,
    path: str | Path,
    *,
    observation_points: Sequence[float] | None = None,
    recording_id: str | None = None,
) -> Path:
    """Write one recording holding every Result of one scenario.

    Parameters
    ----------
    results : sequence of Result
        Results of the same scenario (any methods, any output times).
    scenario : Scenario
        Supplies the static geometry (winch, water surface, pool floor) and the vehicle path.
    path : path
        Target ``.rrd`` file (folder created if needed).
    observation_points : sequence of float, optional
        Distances from the lower end, m, logged as extra scalar locations (default: the tank
        test's points of :mod:`tetherlab.reference` for a free lower end, none otherwise).
    recording_id : str, optional
        Fixed recording id (default ``<scenario name>``), so that two runs give comparable stores.

    Returns
    -------
    Path
        The file written.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    if not results:
        raise ValueError("write_recording needs at least one Result")
    path = Path(path)
    if path.suffix != ".rrd":
        path = path.with_suffix(".rrd")
    path.parent.mkdir(parents=True, exist_ok=True)
    if observation_points is None:
        observation_points = default_observation_points(scenario)

    labels = _unique_labels(results)
    tmin, tmax = _tension_range(results)
    series_views = [
        rrb.TimeSeriesView(origin=f"/loads/{q}", name=q) for q in ("tension", "shear_normal", "moment_binormal")
    ]
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", name="cable", contents=["+ /**", "- /loads/**", "- /legend/note"]),
            rrb.Vertical(*series_views),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or scenario.name)
    with atomic_path(path, suffix=".rrd.tmp") as tmp:
        try:
            rec.save(str(tmp), default_blueprint=blueprint)
            _log_static(rec, scenario, results, tmin, tmax)
            for k, (res, label) in enumerate(zip(results, labels)):
                _log_result(rec, res, label, k, tmin, tmax, observation_points)
            _log_vehicle(rec, scenario, results[0].time)
            rec.flush()
        finally:
            rec.disconnect()
    return path


def default_observation_points(scenario: Scenario) -> list[float]:
    """The tank test's observation points for a free lower end (m from it), none otherwise."""
    if not scenario.lower_end_free:
        return []
    from tetherlab.reference import TANK_OBSERVATION_POINTS

    pts = [float(s) for s in TANK_OBSERVATION_POINTS]
    return [s for s in pts if s < scenario.cable.length]


def _unique_labels(results: Sequence[Result]) -> list[str]:
    out: list[str] = []
    for res in results:
        base = entity_label(res.method)
        name, n = base, 2
        while name in out:
            name, n = f"{base}_{n}", n + 1
        out.append(name)
    return out


def _tension_range(results: Sequence[Result]) -> tuple[float, float]:
    vals = [r.tension for r in results if "tension" not in r.not_modelled]
    if not vals:
        return 0.0, 1.0
    lo = min(float(np.min(v)) for v in vals)
    hi = max(float(np.max(v)) for v in vals)
    return min(lo, 0.0), hi if hi > min(lo, 0.0) else min(lo, 0.0) + 1.0


def _bounds(scenario: Scenario, results: Sequence[Result]) -> tuple[FloatArray, FloatArray]:
    pts = np.concatenate([r.position.reshape(-1, 3) for r in results] + [np.asarray(scenario.motion.winch_position)[None]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * max(float(np.max(hi - lo)), 1.0)
    return lo - pad, hi + pad


def _quad(lo: FloatArray, hi: FloatArray, z: float) -> FloatArray:
    return np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]])


def _log_static(rec, scenario: Scenario, results: Sequence[Result], tmin: float, tmax: float) -> None:  # type: ignore[no-untyped-def]
    import rerun as rr

    lo, hi = _bounds(scenario, results)
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    surface = _quad(lo, hi, 0.0)
    rec.log("/environment/water_surface", rr.Mesh3D(vertex_positions=surface, triangle_indices=tri,
                                                    vertex_colors=np.tile([40, 110, 220, 70], (4, 1)).astype(np.uint8)), static=True)
    floor = _quad(lo, hi, -scenario.environment.water_depth)
    rec.log("/environment/pool_floor", rr.Mesh3D(vertex_positions=floor, triangle_indices=tri,
                                                 vertex_colors=np.tile([140, 130, 110, 255], (4, 1)).astype(np.uint8)), static=True)
    w = np.asarray(scenario.motion.winch_position, dtype=float)
    rec.log("/winch", rr.Boxes3D(centers=[w], half_sizes=[[0.3, 0.3, 0.3]], colors=[[90, 90, 90]], labels=["winch"]), static=True)
    # colour bar: a vertical stack of coloured segments beside the scene, labelled at both ends
    n = 32
    height = max(float(hi[2] - lo[2]) * 0.5, 0.5)
    base = np.array([hi[0], hi[1], lo[2] + 0.25 * (hi[2] - lo[2])])
    zs = base[2] + np.linspace(0.0, height, n + 1)
    strips = [np.array([[base[0], base[1], zs[i]], [base[0], base[1], zs[i + 1]]]) for i in range(n)]
    colors = _rgba(np.linspace(tmin, tmax, n), tmin, tmax)
    rec.log("/legend/tension_scale", rr.LineStrips3D(strips, colors=colors, radii=0.02 * height), static=True)
    rec.log("/legend/tension_scale/labels", rr.Points3D([[base[0], base[1], zs[0]], [base[0], base[1], zs[-1]]],
                                                        labels=[f"T = {tmin:.4g} N", f"T = {tmax:.4g} N"], radii=0.0), static=True)
    note = (f"**Cable colour = tension** (colormap `{COLORMAP}`): {tmin:.4g} N (dark blue) … {tmax:.4g} N (dark red), "
            f"same scale for every method.\n\nScenario `{scenario.name}`: {scenario.description}")
    rec.log("/legend/note", rr.TextDocument(note, media_type=rr.MediaType.MARKDOWN), static=True)


def _log_result(rec, res: Result, label: str, k: int, tmin: float, tmax: float, points: Sequence[float]) -> None:  # type: ignore[no-untyped-def]
    import rerun as rr

    times = rr.TimeColumn("sim_time", duration=res.time)
    nt, ns = res.tension.shape
    seg = np.stack([res.position[:, :-1], res.position[:, 1:]], axis=2).reshape(nt * (ns - 1), 2, 3)
    if "tension" in res.not_modelled:
        colors = np.tile(np.array([*_method_color(k), 255], dtype=np.uint8), (nt * (ns - 1), 1))
    else:
        mid = 0.5 * (res.tension[:, :-1] + res.tension[:, 1:])
        colors = _rgba(mid.reshape(-1), tmin, tmax)
    rr.send_columns(
        f"/cable/{label}",
        indexes=[times],
        columns=rr.LineStrips3D.columns(strips=list(seg), colors=colors).partition([ns - 1] * nt),
        recording=rec,
    )
    color = _method_color(k)
    for q in SCALAR_QUANTITIES:
        if q in res.not_modelled:
            continue
        data = res.force_magnitude() if q == "force_magnitude" else getattr(res, q)
        locs: list[tuple[str, FloatArray]] = [("lower_end", data[:, 0]), ("winch", data[:, -1])]
        for s in points:
            locs.append((location_label(s), res.at_arc_length(q, s, "lower")))
        for loc, values in locs:
            entity = f"/loads/{q}/{loc}/{label}"
            rec.log(entity, rr.SeriesLines(colors=[color], names=[res.method]), static=True)
            rr.send_columns(entity, indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)), recording=rec)


def _log_vehicle(rec, scenario: Scenario, time: FloatArray) -> None:  # type: ignore[no-untyped-def]
    import rerun as rr

    if scenario.lower_end_free:
        return
    pos = np.atleast_2d(scenario.motion.vehicle_position(np.asarray(time, dtype=float)))
    rec.log("/rov/body", rr.Boxes3D(half_sizes=[_ROV_HALF_SIZE], colors=[[230, 160, 30]], labels=["ROV"]), static=True)
    rr.send_columns("/rov", indexes=[rr.TimeColumn("sim_time", duration=time)],
                    columns=rr.Transform3D.columns(translation=pos), recording=rec)
