"""Result(s) → a headless rerun ``.rrd`` recording (rerun-sdk 0.41): a comparison instrument.

Layout of the recording (timeline ``sim_time``, a duration in seconds; z up, metres):

* ``/cable/<method>`` — the cable at each output time, one 2-point strip per segment coloured
  by its tension (one colour scale for every method), line width :data:`LINE_WIDTH` points;
  ``/cable/<method>/lower_end`` — a marker at the lower end, ``/cable/<method>/label`` — the
  method's title below it (one row per method, :data:`LABEL_ROW`, so that the labels of cables
  within millimetres of each other do not overlap) with a ``leader`` line, in the method's colour;
* ``/winch`` (box), ``/rov`` (transform on the prescribed lower-end path, box at ``/rov/body``)
  for a vehicle; ``/vehicle/<method>/{body,tether_pull,thrust}`` and the scalars
  ``/vehicle_series/<quantity>/<method>`` (:mod:`tetherlab._rerun_vehicle`);
* ``/environment/water_surface`` — a line grid at z = 0 and ``/environment/pool_floor`` — an
  outline with a coarse grid at z = −depth, both trimmed to the cable's horizontal extent;
* ``/legend/tension_scale`` — the colour bar, in the air above the water beside the cable, with
  its labels; ``/legend/note`` — a Markdown note (scenario, colours, the difference reference);
* ``/loads/<quantity>/<location>/<method>`` — scalars: the six loads and ``force_magnitude`` at
  ``winch``, ``lower_end`` and the observation points (``s0.30m`` = 0.30 m from the lower end);
* ``/difference/position/<method>`` — the largest node distance to the difference reference, m;
  ``/difference/tension/<location>/<method>`` — T − T_ref at ``winch`` and ``lower_end``, N;
  the reference is the scenario's closed form where it defines the shape, else M1
  (``shooting``), else none (see :func:`difference_reference`);
* ``/profile/tension/<method>`` — tension against arc length at each output time, as a 2D line
  (x = s in m from the lower end, y = −T scaled, see :class:`ProfileAxes`), with axes, ticks
  and a legend under ``/profile/axes``.

``<method>`` is the Result's method label made path-safe (``lumped[published]`` →
``lumped_published``; :func:`entity_label`). Method colours are matplotlib's ``tab10`` in the
order of the Results, as in :mod:`tetherlab.figures`.

The default blueprint (:func:`blueprint`): on the left an overlay 3D view (every method in its
plain colour: a per-view override of the colour of ``/cable/<method>``; remove the override in
the viewer to see tension colours there too) above a grid of one 3D view per method (tension
colours and the colour bar), both with a camera framing the cable; on the right, tabs with one
tab per quantity of the Result (T, S_n, S_b, M_t, M_n, M_b, |F|; one view per location, units
in the names), and below them tabs with the differences, the tension profile and the note.

Everything time-dependent is logged column-wise (``rr.send_columns``), one call per entity. The
file is written atomically (temporary file in the same folder, then rename).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab import _rerun_vehicle as _vehicle
from tetherlab.atomic import atomic_path
from tetherlab.result import LOAD_FIELDS, Result
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

APP_ID = "tetherlab"
TIMELINE = "sim_time"
#: quantities logged as scalars (the six loads and the resultant |F|)
SCALAR_QUANTITIES: tuple[str, ...] = LOAD_FIELDS + ("force_magnitude",)
#: symbol, unit and name of every scalar quantity (view and tab names)
QUANTITIES: dict[str, tuple[str, str, str]] = {
    "tension": ("T", "N", "tension"),
    "shear_normal": ("S_n", "N", "shear force, normal"),
    "shear_binormal": ("S_b", "N", "shear force, binormal"),
    "moment_torsion": ("M_t", "N·m", "torsional moment"),
    "moment_normal": ("M_n", "N·m", "bending moment, normal"),
    "moment_binormal": ("M_b", "N·m", "bending moment, binormal"),
    "force_magnitude": ("|F|", "N", "resultant internal force"),
}
#: colormap of the tension colouring
COLORMAP = "turbo"
#: cable line width in the 3D views, UI points (screen size, independent of the zoom)
LINE_WIDTH = 2.5
#: colours of the context geometry (RGBA): low saturation, so that cable colours stand out
WATER_RGBA = (120, 165, 215, 255)
FLOOR_RGBA = (150, 140, 120, 255)
#: prefix of the method codes of the four methods (title of a 3D view: "M2 lumped [published]")
METHOD_CODES = {"shooting": "M1", "lumped": "M2", "boxfd": "M3", "mujoco": "M4"}
#: vertical spacing of the method labels below the lower end, share of the cable's extent
LABEL_ROW = 0.035
#: camera: elevation above the horizontal, degrees, and the rerun viewer's vertical field of view
_ELEVATION = 18.0
_FOV_Y = 55.0
#: aspect ratio assumed for a 3D view (the grid cells and the overlay are wider than tall)
_ASPECT = 1.5
#: margin around the cable in the camera's frame
_MARGIN = 1.3


def entity_label(label: str) -> str:
    """A method label as one entity-path part: letters, digits, ``_`` and ``-`` only."""
    return re.sub(r"_+$", "", re.sub(r"[^A-Za-z0-9_\-]+", "_", label))


def location_label(s: float) -> str:
    """Entity-path part for an observation point at distance s (m) from the lower end."""
    return f"s{s:.2f}m"


def method_title(res: Result) -> str:
    """``M2 lumped [published]``: method code, name and variant of a Result."""
    name = str(res.meta.get("method", "?"))
    variant = res.meta.get("variant")
    code = METHOD_CODES.get(name, "")
    return " ".join(p for p in (code, name, f"[{variant}]" if variant else "") if p)


def method_color(k: int) -> tuple[int, int, int]:
    """RGB colour of the k-th method (matplotlib ``tab10``, as the figures)."""
    from matplotlib import colormaps

    c = colormaps["tab10"](k % 10)
    return (round(255 * c[0]), round(255 * c[1]), round(255 * c[2]))


def _rgba(values: FloatArray, vmin: float, vmax: float) -> NDArray[np.uint8]:
    from matplotlib import colormaps

    span = vmax - vmin if vmax > vmin else 1.0
    x = np.clip((np.asarray(values, dtype=float) - vmin) / span, 0.0, 1.0)
    return (np.asarray(colormaps[COLORMAP](x)) * 255).round().astype(np.uint8)


def _nice_step(span: float, target: int = 6) -> float:
    """A 1-2-5 step that splits ``span`` into about ``target`` intervals."""
    raw = max(span, 1e-12) / target
    e = 10.0 ** math.floor(math.log10(raw))
    return next(m * e for m in (1.0, 2.0, 5.0, 10.0) if m * e >= raw)


def _ticks(lo: float, hi: float, target: int = 6) -> FloatArray:
    step = _nice_step(hi - lo, target)
    return np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step


@dataclass(frozen=True)
class Scene:
    """Static geometry of the recording, derived once from the scenario and the Results.

    Attributes
    ----------
    lo, hi : ndarray (3,)
        Bounding box of every cable node of every Result and the winch, m.
    tension_range : (float, float)
        Colour scale of the tension, N.
    """

    lo: FloatArray
    hi: FloatArray
    tension_range: tuple[float, float]

    @property
    def size(self) -> float:
        """Largest extent of the cable's bounding box, m (at least 1 m)."""
        return max(float(np.max(self.hi - self.lo)), 1.0)

    @property
    def bar_z(self) -> tuple[float, float]:
        """Bottom and top of the tension colour bar, m: in the air, above the water surface."""
        z0 = max(0.03 * self.size, 0.1)
        return z0, z0 + max(0.2 * self.size, 0.5)

    @property
    def frame_hi(self) -> FloatArray:
        """Upper corner of the box the camera frames (the cable and the colour bar), m."""
        return np.array([self.hi[0], self.hi[1], max(float(self.hi[2]), 1.1 * self.bar_z[1])])


def _scene(scenario: Scenario, results: Sequence[Result]) -> Scene:
    pts = np.concatenate([r.position.reshape(-1, 3) for r in results] + [np.asarray(scenario.motion.winch_position)[None]])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    vals = [r.tension[np.isfinite(r.tension)] for r in results if "tension" not in r.not_modelled]
    vals = [v for v in vals if v.size]
    lo_t = min(0.0, min((float(v.min()) for v in vals), default=0.0))
    hi_t = max((float(v.max()) for v in vals), default=1.0)
    return Scene(pts.min(axis=0), pts.max(axis=0), (lo_t, hi_t if hi_t > lo_t else lo_t + 1.0))


def camera(scene: Scene) -> dict[str, list[float]]:
    """Eye position, look target and up vector (m) of a camera that frames the cable from the side.

    The eye looks at the centre of the cable's bounding box, along the horizontal normal of the
    box's longer horizontal side, from :data:`_ELEVATION` degrees above, at the distance at
    which the box fills the viewer's field of view.
    """
    centre = 0.5 * (scene.lo + scene.frame_hi)
    ext = scene.frame_hi - scene.lo
    side = np.array([1.0, 0.0, 0.0]) if ext[1] >= ext[0] else np.array([0.0, -1.0, 0.0])
    el = math.radians(_ELEVATION)
    half_v = math.radians(_FOV_Y) / 2.0
    half_h = math.atan(math.tan(half_v) * _ASPECT)
    along = 0.5 * max(float(ext[0]), float(ext[1]))
    across = 0.5 * min(float(ext[0]), float(ext[1]))
    # seen from the elevated side: width = the extent along the cable, height = vertical extent
    # foreshortened plus the depth across the view tilted into it
    height = 0.5 * (float(ext[2]) * math.cos(el)) + across * math.sin(el)
    dist = _MARGIN * max(along / math.tan(half_h), height / math.tan(half_v), 1.0) + across
    eye = centre - dist * (math.cos(el) * side - math.sin(el) * np.array([0.0, 0.0, 1.0]))
    return {"position": eye.tolist(), "look_target": centre.tolist(), "eye_up": [0.0, 0.0, 1.0]}


def write_recording(
    results: Sequence[Result],
    scenario: Scenario,
    path: str | Path,
    *,
    observation_points: Sequence[float] | None = None,
    recording_id: str | None = None,
    reference: Result | None = None,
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
    reference : Result, optional
        The Result the difference series are taken against (e.g. a converged M1); default
        :func:`difference_reference`.

    Returns
    -------
    Path
        The file written.
    """
    import rerun as rr

    if not results:
        raise ValueError("write_recording needs at least one Result")
    path = Path(path)
    if path.suffix != ".rrd":
        path = path.with_suffix(".rrd")
    path.parent.mkdir(parents=True, exist_ok=True)
    if observation_points is None:
        observation_points = default_observation_points(scenario)
    labels = _unique_labels(results)
    scene = _scene(scenario, results)
    ref = DifferenceReference.from_result(reference) if reference is not None else difference_reference(scenario, results)
    axes = ProfileAxes.for_results(results, scene)
    bp = blueprint(results, labels, scenario, scene, observation_points, ref, axes)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or scenario.name)
    with atomic_path(path, suffix=".rrd.tmp") as tmp:
        try:
            rec.save(str(tmp), default_blueprint=bp)
            _log_static(rec, scenario, scene, results, labels, ref)
            axes.log(rec, [method_title(r) for r in results])
            for k, (res, label) in enumerate(zip(results, labels)):
                _log_cable(rec, res, label, k, scene)
                _log_loads(rec, res, label, k, observation_points)
                _log_difference(rec, res, label, k, ref)
                axes.log_profile(rec, res, label, method_color(k))
            _vehicle.log_track(rec, scenario, results[0].time)
            _vehicle.log_vehicles(rec, scenario, results, labels, [method_title(r) for r in results],
                                  [method_color(k) for k in range(len(results))], scene.size,
                                  ref.result if ref else None)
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


# ---------------------------------------------------------------------------------------
# the blueprint
# ---------------------------------------------------------------------------------------


def _view_3d(name: str, contents: list[str], scene: Scene, overrides: dict[str, Any] | None = None) -> Any:
    import rerun.blueprint as rrb

    return rrb.Spatial3DView(origin="/", name=name, contents=contents, overrides=overrides,
                             eye_controls=rrb.EyeControls3D(**camera(scene)), line_grid=rrb.LineGrid3D(visible=False))


def _legend_corner(series: Sequence[tuple[FloatArray, FloatArray]]) -> Any:
    """The plot corner whose legend-sized box holds the fewest data points.

    The box is 35 % of the plot's width and 10 % of its height per legend entry (normalised
    plot area); ties go to the top left, then the top right.
    """
    import rerun.blueprint as rrb

    pts = [(np.asarray(t, float), np.asarray(v, float)) for t, v in series]
    t = np.concatenate([p[0] for p in pts]) if pts else np.zeros(0)
    v = np.concatenate([p[1] for p in pts]) if pts else np.zeros(0)
    ok = np.isfinite(t) & np.isfinite(v)
    t, v = t[ok], v[ok]
    if t.size == 0:
        return rrb.Corner2D.LeftTop
    x = (t - t.min()) / max(float(np.ptp(t)), 1e-12)
    y = (v - v.min()) / max(float(np.ptp(v)), 1e-12)
    w, h = 0.35, min(0.9, 0.05 + 0.1 * len(pts))
    counts = {
        rrb.Corner2D.LeftTop: int(np.sum((x < w) & (y > 1 - h))),
        rrb.Corner2D.RightTop: int(np.sum((x > 1 - w) & (y > 1 - h))),
        rrb.Corner2D.LeftBottom: int(np.sum((x < w) & (y < h))),
        rrb.Corner2D.RightBottom: int(np.sum((x > 1 - w) & (y < h))),
    }
    return min(counts, key=lambda c: counts[c])


def _series_view(origin: str, name: str, series: Sequence[tuple[FloatArray, FloatArray]]) -> Any:
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(origin=origin, name=name, plot_legend=rrb.PlotLegend(_legend_corner(series)))


def _location_name(loc: str) -> str:
    if loc == "winch":
        return "at the winch"
    if loc == "lower_end":
        return "at the lower end"
    return f"at s = {loc[1:-1]} m from the lower end"


def _quantity_tabs(results: Sequence[Result], points: Sequence[float]) -> list[Any]:
    import rerun.blueprint as rrb

    tabs = []
    for q in SCALAR_QUANTITIES:
        sym, unit, long = QUANTITIES[q]
        modelled = [r for r in results if q not in r.not_modelled]
        if not modelled:
            tabs.append(rrb.TextDocumentView(origin=f"/legend/not_modelled/{q}", name=f"{sym} [{unit}]: not modelled"))
            continue
        views = []
        for loc, data in _locations(points):
            series = [(r.time, data(r, q)) for r in modelled]
            views.append(_series_view(f"/loads/{q}/{loc}", f"{sym} {_location_name(loc)} [{unit}]", series))
        tabs.append(rrb.Vertical(*views, name=f"{sym} [{unit}]"))
    return tabs


def blueprint(results: Sequence[Result], labels: Sequence[str], scenario: Scenario, scene: Scene,
              points: Sequence[float], ref: DifferenceReference | None, axes: ProfileAxes) -> Any:
    """The default blueprint (see the module docstring); returns a ``rerun.blueprint.Blueprint``."""
    import rerun as rr
    import rerun.blueprint as rrb

    context = ["+ /environment/**", "+ /winch/**", "+ /rov/**"]
    overrides = {f"/cable/{lab}": rr.LineStrips3D.from_fields(colors=[method_color(k)])
                 for k, lab in enumerate(labels)}
    overlay = _view_3d("all methods: colour = method", ["+ /cable/**", "+ /vehicle/**"] + context, scene, overrides)
    per_method = [_view_3d(f"{method_title(r)}: colour = T [N]", [f"+ /cable/{lab}/**", f"+ /vehicle/{lab}/**",
                                                                  "+ /legend/tension_scale/**"] + context, scene)
                  for r, lab in zip(results, labels)]
    grid = rrb.Grid(*per_method, grid_columns=min(3, len(per_method)), name="one view per method")
    left = rrb.Vertical(overlay, grid, row_shares=[1, 1])
    lower = []
    if ref is not None:
        others = [r for r in results if not ref.is_self(r)]
        lower.append(_series_view("/difference/position", f"largest node distance to {ref.name} [m]",
                                  [(r.time, ref.node_distance(r)) for r in others]))
        for loc, short in (("winch", "winch"), ("lower_end", "lower end")):
            lower.append(_series_view(f"/difference/tension/{loc}", f"T − T_ref {_location_name(loc)}, ref = {ref.name} [N]",
                                      [(r.time, ref.end_tension_difference(r, loc)) for r in others
                                       if "tension" not in r.not_modelled]))
    lower.append(rrb.Spatial2DView(origin="/profile", name="T [N] along s [m] from the lower end, now",
                                   visual_bounds=rrb.VisualBounds2D(x_range=axes.x_bounds, y_range=axes.y_bounds)))
    lower.append(rrb.TextDocumentView(origin="/legend/note", name="note"))
    vtab = _vehicle.vehicle_tab(scenario, results, ref.result if ref else None, ref.name if ref else "")
    tabs = _quantity_tabs(results, points) + ([vtab] if vtab is not None else [])
    right = rrb.Vertical(rrb.Tabs(*tabs, name="loads"),
                         rrb.Tabs(*lower, name="comparison"), row_shares=[1, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline=TIMELINE, play_state="paused", state="collapsed"), collapse_panels=True)


# ---------------------------------------------------------------------------------------
# static context
# ---------------------------------------------------------------------------------------


def _grid_lines(lo: FloatArray, hi: FloatArray, z: float, step: float) -> list[FloatArray]:
    xs = np.append(np.arange(lo[0], hi[0], step), hi[0])
    ys = np.append(np.arange(lo[1], hi[1], step), hi[1])
    lines = [np.array([[x, lo[1], z], [x, hi[1], z]]) for x in xs]
    lines += [np.array([[lo[0], y, z], [hi[0], y, z]]) for y in ys]
    return lines


def _log_static(rec, scenario: Scenario, scene: Scene, results: Sequence[Result], labels: Sequence[str],  # type: ignore[no-untyped-def]
                ref: DifferenceReference | None) -> None:
    import rerun as rr

    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    # trimmed to the cable's horizontal extent plus a margin, at least a quarter of it across
    centre = 0.5 * (scene.lo + scene.hi)
    half = np.maximum(0.5 * (scene.hi - scene.lo) + max(0.1 * scene.size, 1.0), 0.25 * scene.size)
    lo = np.array([centre[0] - half[0], centre[1] - half[1], 0.0])
    hi = np.array([centre[0] + half[0], centre[1] + half[1], 0.0])
    step = _nice_step(float(np.max(hi[:2] - lo[:2])), 10)
    rec.log("/environment/water_surface", rr.LineStrips3D(_grid_lines(lo, hi, 0.0, step), colors=[WATER_RGBA],
                                                          radii=rr.Radius.ui_points(0.6)), static=True)
    depth = -float(scenario.environment.water_depth)
    floor = _grid_lines(lo, hi, depth, 2.0 * step)
    rec.log("/environment/pool_floor", rr.LineStrips3D(floor, colors=[FLOOR_RGBA], radii=rr.Radius.ui_points(0.6)), static=True)
    w = np.asarray(scenario.motion.winch_position, dtype=float)
    half = 0.01 * scene.size
    rec.log("/winch", rr.Boxes3D(centers=[w], half_sizes=[[half, half, half]], colors=[[90, 90, 90]], labels=["winch"]), static=True)
    _log_colour_bar(rec, scene)
    tmin, tmax = scene.tension_range
    rows = "\n".join(f"| {method_title(r)} | `/cable/{lab}` | rgb{method_color(k)} |" for k, (r, lab) in enumerate(zip(results, labels)))
    diff = (f"Differences are taken against **{ref.name}**: the largest distance between nodes at equal arc length "
            "s from the lower end, and the end tensions." if ref is not None else
            "No difference series: no closed form defines this scenario's shape and no M1 Result is present.")
    note = (f"## Scenario `{scenario.name}`\n\n{scenario.description}\n\n"
            f"**Colours.** In the per-method views the cable colour is the tension (colormap `{COLORMAP}`, "
            f"{tmin:.4g} N dark blue … {tmax:.4g} N dark red, one scale for every method; colour bar above the water). "
            "In the overlay view each method has one plain colour, the same as in the plots:\n\n"
            f"| method | entity | colour |\n|---|---|---|\n{rows}\n\n{diff}\n\n"
            "The water surface (z = 0) is drawn as a blue line grid, the pool floor as a brown one, both trimmed to "
            "the cable's extent.")
    rec.log("/legend/note", rr.TextDocument(note, media_type=rr.MediaType.MARKDOWN), static=True)
    for q in SCALAR_QUANTITIES:
        if all(q in r.not_modelled for r in results):
            rec.log(f"/legend/not_modelled/{q}", rr.TextDocument(f"{QUANTITIES[q][2]} is not modelled by any method here"), static=True)


def _log_colour_bar(rec, scene: Scene) -> None:  # type: ignore[no-untyped-def]
    """The tension colour bar: vertical, in the air (z > 0) beside the cable's horizontal extent."""
    import rerun as rr

    tmin, tmax = scene.tension_range
    n = 32
    ext = scene.hi - scene.lo
    z0, z1 = scene.bar_z
    height = z1 - z0
    if ext[1] >= ext[0]:   # cable along y: the bar beyond its y extent
        base = np.array([0.5 * (scene.lo[0] + scene.hi[0]), scene.lo[1] - 0.06 * scene.size, z0])
    else:
        base = np.array([scene.hi[0] + 0.06 * scene.size, 0.5 * (scene.lo[1] + scene.hi[1]), z0])
    zs = base[2] + np.linspace(0.0, height, n + 1)
    strips = [np.array([[base[0], base[1], zs[i]], [base[0], base[1], zs[i + 1]]]) for i in range(n)]
    rec.log("/legend/tension_scale", rr.LineStrips3D(strips, colors=_rgba(np.linspace(tmin, tmax, n), tmin, tmax),
                                                     radii=rr.Radius.ui_points(6.0)), static=True)
    ticks = np.array([tmin, tmax])
    zt = base[2] + (ticks - tmin) / (tmax - tmin) * height
    pos = [[base[0], base[1], z] for z in zt] + [[base[0], base[1], zs[-1] + 0.3 * height]]
    labels = [f"{v:.4g} N" for v in ticks] + ["T [N]"]
    rec.log("/legend/tension_scale/labels", rr.Points3D(pos, labels=labels, radii=rr.Radius.ui_points(2.0),
                                                        colors=[[220, 220, 220]]), static=True)


# ---------------------------------------------------------------------------------------
# per-method data
# ---------------------------------------------------------------------------------------


def _log_cable(rec, res: Result, label: str, k: int, scene: Scene) -> None:  # type: ignore[no-untyped-def]
    import rerun as rr

    times = rr.TimeColumn(TIMELINE, duration=res.time)
    nt, ns = res.tension.shape
    seg = np.stack([res.position[:, :-1], res.position[:, 1:]], axis=2).reshape(nt * (ns - 1), 2, 3)
    if "tension" in res.not_modelled:
        colors = np.tile(np.array([*method_color(k), 255], dtype=np.uint8), (nt * (ns - 1), 1))
    else:
        mid = 0.5 * (res.tension[:, :-1] + res.tension[:, 1:])
        colors = _rgba(mid.reshape(-1), *scene.tension_range)
    rec.log(f"/cable/{label}", rr.LineStrips3D.from_fields(radii=[rr.Radius.ui_points(LINE_WIDTH)]), static=True)
    rr.send_columns(f"/cable/{label}", indexes=[times],
                    columns=rr.LineStrips3D.columns(strips=list(seg), colors=colors).partition([ns - 1] * nt),
                    recording=rec)
    # lower end: a marker, and the method's title offset below it (one row per method, so that the
    # labels of cables within millimetres of each other do not overlap) with a leader line
    title, color = method_title(res), method_color(k)
    p0 = res.position[:, 0]
    p1 = p0 - np.array([0.0, 0.0, (k + 1) * LABEL_ROW * scene.size])
    rec.log(f"/cable/{label}/lower_end", rr.Points3D.from_fields(colors=[color], radii=[rr.Radius.ui_points(4.0)]), static=True)
    rr.send_columns(f"/cable/{label}/lower_end", indexes=[times], columns=rr.Points3D.columns(positions=p0), recording=rec)
    rec.log(f"/cable/{label}/label", rr.Points3D.from_fields(colors=[color], labels=[title], radii=[rr.Radius.ui_points(1.0)],
                                                            show_labels=True), static=True)
    rr.send_columns(f"/cable/{label}/label", indexes=[times], columns=rr.Points3D.columns(positions=p1), recording=rec)
    rec.log(f"/cable/{label}/leader", rr.LineStrips3D.from_fields(colors=[color], radii=[rr.Radius.ui_points(0.5)]), static=True)
    rr.send_columns(f"/cable/{label}/leader", indexes=[times],
                    columns=rr.LineStrips3D.columns(strips=list(np.stack([p0, p1], axis=1))), recording=rec)


def _locations(points: Sequence[float]) -> list[tuple[str, Any]]:
    """(entity part, function (Result, quantity) -> (nt,) series) for every scalar location."""
    def field(r: Result, q: str) -> FloatArray:
        return r.force_magnitude() if q == "force_magnitude" else getattr(r, q)

    out: list[tuple[str, Any]] = [("winch", lambda r, q: field(r, q)[:, -1]), ("lower_end", lambda r, q: field(r, q)[:, 0])]
    for s in points:
        out.append((location_label(s), lambda r, q, s=s: r.at_arc_length(q, s, "lower")))
    return out


def _log_series(rec, entity: str, time: FloatArray, values: FloatArray, color: Sequence[int], name: str,  # type: ignore[no-untyped-def]
                width: float = 1.5) -> None:
    import rerun as rr

    rec.log(entity, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)
    rr.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=time)],
                    columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)), recording=rec)


def _log_loads(rec, res: Result, label: str, k: int, points: Sequence[float]) -> None:  # type: ignore[no-untyped-def]
    title, color = method_title(res), method_color(k)
    for q in SCALAR_QUANTITIES:
        if q in res.not_modelled:
            continue
        for loc, data in _locations(points):
            _log_series(rec, f"/loads/{q}/{loc}/{label}", res.time, data(res, q), color, title)


def _log_difference(rec, res: Result, label: str, k: int, ref: DifferenceReference | None) -> None:  # type: ignore[no-untyped-def]
    if ref is None or ref.is_self(res):
        return
    title, color = method_title(res), method_color(k)
    _log_series(rec, f"/difference/position/{label}", res.time, ref.node_distance(res), color, title)
    if "tension" in res.not_modelled:
        return
    for loc in ("winch", "lower_end"):
        _log_series(rec, f"/difference/tension/{loc}/{label}", res.time, ref.end_tension_difference(res, loc), color, title)


# ---------------------------------------------------------------------------------------
# differences between methods
# ---------------------------------------------------------------------------------------


@dataclass
class DifferenceReference:
    """What the difference series are taken against: a closed form's shape or a Result (M1).

    Attributes
    ----------
    name : str
        Shown in view names and the note (``closed form (catenary)``, ``M1 shooting``).
    result : Result or None
        The reference Result (differences at equal time and equal arc length s from the lower end,
        linear interpolation in t and s), or None for a closed form.
    position, tension : callable or None
        Closed form: s (n,) m from the lower end → position (n, 3) m, tension (n,) N.
    """

    name: str
    result: Result | None = None
    position: Any = None
    tension: Any = None

    @classmethod
    def from_result(cls, res: Result) -> DifferenceReference:
        return cls(name=method_title(res), result=res)

    def is_self(self, res: Result) -> bool:
        """True for the reference Result itself (its differences are zero by definition)."""
        return self.result is res

    def _ref_positions(self, res: Result) -> FloatArray:
        """Reference positions at res's times and nodes, m; shape (nt, ns, 3) (NaN outside its time span)."""
        s = np.outer(res.length, res.sigma)
        if self.result is None:
            return np.stack([self.position(si) for si in s])
        ref = self.result
        s_ref = np.outer(ref.length, ref.sigma)
        out = np.full(res.position.shape, np.nan)
        for i, t in enumerate(res.time):
            j = int(np.searchsorted(ref.time, t))
            if t < ref.time[0] - 1e-9 or t > ref.time[-1] + 1e-9:
                continue
            j0, j1 = max(min(j - 1, ref.time.size - 1), 0), min(j, ref.time.size - 1)
            w = 0.0 if j0 == j1 else (t - ref.time[j0]) / (ref.time[j1] - ref.time[j0])
            p0 = np.stack([np.interp(s[i], s_ref[j0], ref.position[j0, :, c]) for c in range(3)], axis=1)
            p1 = np.stack([np.interp(s[i], s_ref[j1], ref.position[j1, :, c]) for c in range(3)], axis=1)
            out[i] = (1.0 - w) * p0 + w * p1
        return out

    def node_distance(self, res: Result) -> FloatArray:
        """Largest distance between res's nodes and the reference at equal s, m; shape (nt,)."""
        d = np.linalg.norm(res.position - self._ref_positions(res), axis=2)
        with np.errstate(invalid="ignore"):
            return np.where(np.all(np.isnan(d), axis=1), np.nan, np.nanmax(np.where(np.isnan(d), -np.inf, d), axis=1))

    def end_tension_difference(self, res: Result, loc: str) -> FloatArray:
        """T − T_ref at ``winch`` or ``lower_end``, N; shape (nt,)."""
        idx = -1 if loc == "winch" else 0
        if self.result is None:
            s_end = res.length if loc == "winch" else np.zeros_like(res.length)
            t_ref = np.array([float(self.tension(np.array([s]))[0]) for s in s_end])
        else:
            t_ref = np.interp(res.time, self.result.time, self.result.tension[:, idx], left=np.nan, right=np.nan)
        return res.tension[:, idx] - t_ref


def difference_reference(scenario: Scenario, results: Sequence[Result]) -> DifferenceReference | None:
    """The reference of the difference series: the scenario's closed form where it defines the
    shape (:func:`tetherlab.reference.reference_for`), else the first M1 (``shooting``) Result,
    else None."""
    from tetherlab.reference import reference_for

    try:
        ref = reference_for(scenario)
    except Exception as exc:  # noqa: BLE001 - a failing closed form only loses the difference views
        log.warning("no closed-form reference for the differences (%s)", exc)
        ref = None
    if ref is not None and ref.has_position:
        return DifferenceReference(name=f"closed form ({ref.case})", position=ref.position, tension=ref.tension)
    for r in results:
        if r.meta.get("method") == "shooting" and "tension" not in r.not_modelled:
            return DifferenceReference.from_result(r)
    return None


# ---------------------------------------------------------------------------------------
# tension against arc length at the current time (a 2D view with drawn axes)
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProfileAxes:
    """Axes of the tension profile plot in the 2D view's coordinates.

    A point (s, T) is drawn at (s, −k (T − T_0)): x = arc length from the lower end in metres,
    y scaled by k (1/N·m) so that the tension range takes 60 % of the length range (2D views
    keep an equal aspect ratio); y is negated because a 2D view's y axis points down.
    """

    s_max: float
    t_lo: float
    t_hi: float

    @classmethod
    def for_results(cls, results: Sequence[Result], scene: Scene) -> ProfileAxes:
        s_max = max(float(np.nanmax(r.length)) for r in results)
        return cls(s_max, *scene.tension_range)

    @property
    def k(self) -> float:
        return 0.6 * self.s_max / (self.t_hi - self.t_lo)

    def xy(self, s: FloatArray, t: FloatArray) -> FloatArray:
        """2D view coordinates of (s in m, T in N); shape (n, 2)."""
        return np.stack([np.asarray(s, float), -self.k * (np.asarray(t, float) - self.t_lo)], axis=-1)

    @property
    def x_bounds(self) -> tuple[float, float]:
        return (-0.12 * self.s_max, 1.5 * self.s_max)

    @property
    def y_bounds(self) -> tuple[float, float]:
        return (-0.7 * self.s_max, 0.1 * self.s_max)

    def log(self, rec, titles: Sequence[str]) -> None:  # type: ignore[no-untyped-def]
        """Frame, ticks with labels and a legend (static, under ``/profile/axes``)."""
        import rerun as rr

        grey = [170, 170, 170]
        corner = self.xy([0.0, self.s_max], [self.t_lo, self.t_hi])
        frame = np.array([corner[0], [corner[1, 0], corner[0, 1]], corner[1], [corner[0, 0], corner[1, 1]], corner[0]])
        xt = _ticks(0.0, self.s_max)
        yt = _ticks(self.t_lo, self.t_hi)
        tick = 0.015 * self.s_max
        strips = [frame] + [self.xy([x, x], [self.t_lo, self.t_lo]) + [[0, 0], [0, tick]] for x in xt]
        strips += [self.xy([0.0, 0.0], [y, y]) + [[0, 0], [-tick, 0]] for y in yt]
        rec.log("/profile/axes/frame", rr.LineStrips2D(strips, colors=[grey], radii=rr.Radius.ui_points(0.7)), static=True)
        pos = np.concatenate([self.xy(xt, np.full(xt.size, self.t_lo)) + [0, 3 * tick],
                              self.xy(np.zeros(yt.size), yt) + [-4 * tick, 0],
                              self.xy([0.5 * self.s_max], [self.t_lo]) + [0, 7 * tick],
                              self.xy([0.0], [self.t_hi]) + [0, -3 * tick]])
        labels = [f"{x:g}" for x in xt] + [f"{y:.4g}" for y in yt] + ["s [m] from the lower end", "T [N]"]
        rec.log("/profile/axes/labels", rr.Points2D(pos, labels=labels, radii=0.0, colors=[grey]), static=True)
        x0 = 1.1 * self.s_max
        legend = [self.xy([x0, x0 + 0.06 * self.s_max], [self.t_hi, self.t_hi]) + [0, 2.5 * tick * i] for i in range(len(titles))]
        rec.log("/profile/axes/legend", rr.LineStrips2D(legend, colors=[method_color(k) for k in range(len(titles))],
                                                        labels=list(titles), radii=rr.Radius.ui_points(2.0)), static=True)

    def log_profile(self, rec, res: Result, label: str, color: Sequence[int]) -> None:  # type: ignore[no-untyped-def]
        """T(s) of one Result at every output time (``/profile/tension/<label>``)."""
        import rerun as rr

        if "tension" in res.not_modelled:
            return
        s = np.outer(res.length, res.sigma)
        strips = [self.xy(s[i], res.tension[i]) for i in range(res.time.size)]
        entity = f"/profile/tension/{label}"
        rec.log(entity, rr.LineStrips2D.from_fields(colors=[color], radii=[rr.Radius.ui_points(1.5)]), static=True)
        rr.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=res.time)],
                        columns=rr.LineStrips2D.columns(strips=strips), recording=rec)


# ---------------------------------------------------------------------------------------
# reading a recording's default blueprint back (tests, tools)
# ---------------------------------------------------------------------------------------


_CONTAINER_KINDS = {1: "Tabs", 2: "Horizontal", 3: "Vertical", 4: "Grid"}


def read_blueprint(path: str | Path) -> dict[str, dict[str, Any]]:
    """The default blueprint stored in an ``.rrd``: views and containers by blueprint entity path.

    Parameters
    ----------
    path : path
        A recording written by :func:`write_recording`.

    Returns
    -------
    dict
        ``/view/<id>`` → ``{"kind": "view", "class": "3D" | "TimeSeries" | …, "name": str,
        "origin": str, "query": list of str, "overrides": sorted list of overridden entity paths}``
        and ``/container/<id>`` → ``{"kind": "container", "class": "Tabs" | …, "name": str}``.
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    stores = reader.blueprints()
    if not stores:
        return {}
    out: dict[str, dict[str, Any]] = {}
    extra: dict[str, dict[str, Any]] = {}

    def last(batch: Any, col: str) -> Any:
        vals = [v for v in batch.column(col).to_pylist() if v is not None] if col in batch.schema.names else []
        v = vals[-1] if vals else None
        return v[0] if isinstance(v, list) and len(v) == 1 and col.endswith(("display_name", "class_identifier", "space_origin", "container_kind")) else v

    for ch in reader.store(store=stores[0]).stream().to_chunks():
        p = ch.entity_path
        parts = p.strip("/").split("/")
        if len(parts) < 2 or parts[0] not in ("view", "container"):
            continue
        key = f"/{parts[0]}/{parts[1]}"
        b = ch.to_record_batch()
        if len(parts) == 2 and parts[0] == "view":
            out.setdefault(key, {"kind": "view", "query": [], "overrides": []}).update(
                {"class": last(b, "ViewBlueprint:class_identifier"), "name": last(b, "ViewBlueprint:display_name"),
                 "origin": last(b, "ViewBlueprint:space_origin")})
        elif len(parts) == 2:
            kind = last(b, "ContainerBlueprint:container_kind")
            out.setdefault(key, {"kind": "container"}).update(
                {"class": _CONTAINER_KINDS.get(kind, kind), "name": last(b, "ContainerBlueprint:display_name")})
        elif len(parts) == 3 and parts[2] == "ViewContents":
            extra.setdefault(key, {})["query"] = list(last(b, "ViewContents:query") or [])
        elif "overrides" in parts and parts[-1] == "visualizers":
            i = parts.index("overrides")
            extra.setdefault(key, {}).setdefault("overrides", set()).add("/" + "/".join(parts[i + 1:-1]))
    for key, more in extra.items():
        if key in out:
            out[key]["query"] = more.get("query", [])
            out[key]["overrides"] = sorted(more.get("overrides", set()))
    return out
