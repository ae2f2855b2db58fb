"""tetherlab.figures: the paper's Fig. 4/5 panels and the comparison figures are written,
non-empty and not blank, atomically (no temporary files left)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from tetherlab import figures
from tetherlab.reference import TANK_OBSERVATION_POINTS, reference_for
from tetherlab.result import LOAD_FIELDS, ResultRecorder
from tetherlab.scenario import load_scenario
from tetherlab.statics import static_state

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
#: a written PNG must be at least this large, bytes
MIN_PNG_BYTES = 10_000


def _assert_png(path: Path) -> None:
    assert path.is_file() and path.suffix == ".png"
    assert path.stat().st_size > MIN_PNG_BYTES, path
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.std(img[..., :3])) > 0.01, f"{path} is blank"
    assert not list(path.parent.glob("*.tmp"))


def _static_result(scenario, label="static"):
    """The shared static state of a scenario held over its output times, all six loads."""
    st = static_state(scenario)
    rec = ResultRecorder(scenario.sigma())
    loads = st.loads()
    for t in scenario.output_times():
        rec.record(float(t), st.length, st.s, st.position, {k: loads[k] * (1 + 0.002 * t) for k in LOAD_FIELDS})
    return rec.build({"method": label, "scenario": scenario.name})


def test_paper_figures_written(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    res = _static_result(sc)
    paths = figures.paper_figures(res, tmp_path)
    assert [p.name for p in paths] == ["paper_acceleration_static_end_loads.png", "paper_acceleration_static_shapes.png"]
    for p in paths:
        _assert_png(p)


def test_comparison_figures_written(tmp_path):
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    a = _static_result(sc, "a")
    b = _static_result(sc, "b")
    b.tension *= 1.01
    ref = reference_for(sc)
    s = a.sigma * a.length[0]
    _assert_png(figures.end_loads_comparison([a, b], tmp_path / "ends.png", title="t"))
    _assert_png(figures.shape_snapshots([a, b], tmp_path / "shapes.png"))
    _assert_png(figures.reference_difference({"a": (s, a.tension[-1] - ref.tension(s)), "b": (s, b.tension[-1] - ref.tension(s))},
                                             tmp_path / "diff.png"))


def test_observation_figure_written(tmp_path):
    sc = load_scenario(SCENARIOS / "tank_pinned.toml")
    ref = reference_for(sc)
    t = sc.output_times()
    pts = np.array(TANK_OBSERVATION_POINTS)
    vals = np.outer(np.minimum(t / 10.0, 1.0), ref.tension(pts))
    path = figures.observation_series({"m": (t, vals)}, pts, list(ref.tension(pts)), tmp_path / "fig9.png", window=(20.0, 30.0))
    _assert_png(path)


def test_horizontal_axis_vertical_cable_falls_back():
    sc = load_scenario(SCENARIOS / "tank_pinned.toml")
    res = _static_result(sc)  # hangs straight down: no chord direction
    ax = figures.horizontal_axis(res)
    assert np.linalg.norm(ax) == pytest.approx(1.0) and ax[2] == 0.0


def test_bench_plots_written(tmp_path):
    """The bench plots from a synthetic report: errors falling as h and h², a scaling row per N."""
    from tetherlab.bench import Point

    pts = []
    for m, order in (("a", 1.0), ("b", 2.0)):
        for n in (10, 20, 40):
            for sweep, h in (("space", 1.0 / n), ("time", 0.1 / n)):
                pts.append(Point(m, None, "s1", sweep, n, 0.1, h, tension_error=h**order, shape_error=0.1 * h**order,
                                 wall_time_s=1e-3 * n * (3 - order)).__dict__)
    rows = [{"method": m, "variant": None, "segments": n, "status": "ok", "cost_per_sim_s": 1e-3 * n**p}
            for m, p in (("a", 1.0), ("b", 1.2)) for n in (20, 40, 80)]
    report = {"points": pts, "scaling": {"rows": rows, "exponents": {"a": 1.0, "b": 1.2}}}
    paths = figures.bench_plots(report, tmp_path)
    assert [p.name for p in paths] == ["pareto_s1.png", "convergence_s1.png", "scaling.png"]
    for p in paths:
        _assert_png(p)


def _vehicle_results(scenario):
    """Two Results with vehicle series: ``prescribed`` (no thrust) and ``body`` (thrust, rising)."""
    from tetherlab.result import lower_end_force

    out = []
    for label, k in (("prescribed", 0.0), ("body", 1.0)):
        res = _static_result(scenario, label)
        t = res.time
        res.vehicle_position = np.atleast_2d(scenario.motion.vehicle_position(t)).reshape(-1, 3) + np.outer(k * 0.02 * t, [0, 0, 1])
        res.vehicle_velocity = np.zeros((t.size, 3))
        res.tether_force_on_vehicle = lower_end_force(res) * (1 + 0.01 * k)
        if k:
            res.thrust = np.stack([20 + t, 0 * t, 5 - 0.5 * t], axis=1)
        else:
            res.meta["not_modelled"] = sorted(set(res.not_modelled) | {"thrust"})
        out.append(res)
    return out


@pytest.fixture(scope="module")
def vehicle_results():
    """:func:`_vehicle_results` on paper_acceleration, built once (the figures do not change them)."""
    return _vehicle_results(load_scenario(SCENARIOS / "paper_acceleration.toml"))


def _pixels_of(img, k: int) -> int:
    """Pixels of the k-th method colour (tab10, as the figures draw it)."""
    from matplotlib import colormaps

    c = np.array(colormaps["tab10"](k)[:3])
    return int(np.sum(np.all(np.abs(img[..., :3] - c) < 0.02, axis=-1)))


def test_vehicle_figures_written_with_one_curve_per_method(tmp_path, vehicle_results):
    results = vehicle_results
    paths = figures.vehicle_figures(results, tmp_path, title="t")
    assert list(paths) == ["vehicle_depth", "vehicle_pull", "vehicle_thrust"]
    for name, path in paths.items():
        assert path == tmp_path / f"{name}.png"
        _assert_png(path)
    for name in ("vehicle_depth", "vehicle_pull"):  # both methods drawn
        img = imread(paths[name])
        assert _pixels_of(img, 0) > 200 and _pixels_of(img, 1) > 200, name
    img = imread(paths["vehicle_thrust"])  # the prescribed vehicle has no thrust: only the body's curves
    assert _pixels_of(img, 0) == 0 and _pixels_of(img, 1) > 200
    # nobody models thrust: the panels say so instead of drawing zeros
    ax_text = figures.vehicle_figure(results[:1], "vehicle_thrust", tmp_path / "none.png")
    _assert_png(ax_text)
    assert _pixels_of(imread(ax_text), 0) == 0


def test_vehicle_depth_figure_shows_the_difference_to_the_reference(tmp_path, vehicle_results):
    results = vehicle_results
    ref = (results[0].time, {"vehicle_position": results[0].vehicle_position})
    plain = imread(figures.vehicle_figure(results, "vehicle_depth", tmp_path / "plain.png"))
    with_ref = imread(figures.vehicle_figure(results, "vehicle_depth", tmp_path / "ref.png", reference=ref))
    assert with_ref.shape[0] > 1.3 * plain.shape[0]  # a second panel: z − z_ref
    _assert_png(tmp_path / "ref.png")


def test_paper_figures_of_a_body_add_the_vehicle(tmp_path, vehicle_results):
    """A body (thrust modelled) adds its three vehicle figures; a prescribed vehicle keeps two
    figures (test_paper_figures_written)."""
    paths = figures.paper_figures(vehicle_results[1], tmp_path / "b")
    assert [p.name for p in paths[2:]] == [f"paper_acceleration_body_{k}.png" for k in figures.VEHICLE_FIGURES]
    for p in paths[2:]:
        _assert_png(p)
