"""tetherlab.rerun_log: the .rrd round trip (read back with rerun.chunk.RrdReader), the
`rerun rrd verify` check and `tetherlab run --rrd`."""

from __future__ import annotations

import shutil
import re
import subprocess
import sys
import types
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tetherlab import cli, solvers
from tetherlab.reference import TANK_OBSERVATION_POINTS
from tetherlab.rerun_log import (
    QUANTITIES,
    SCALAR_QUANTITIES,
    ProfileAxes,
    entity_label,
    location_label,
    method_color,
    method_title,
    read_blueprint,
    write_recording,
)
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
#: logged values are float64 and must come back bit-exact up to arithmetic in at_arc_length
VALUE_TOL = 1e-12
#: node distances of the stand-ins to the closed form: linear resampling error of the Result, m
DISTANCE_TOL = 5e-4
#: linear-in-time interpolation of a straight cable between 0.5 s output times on paper case A, m
TIME_INTERP_TOL = 3e-3


def _standin_result(scenario, label: str, factor: float, shift: float = 0.0, variant: str | None = None,
                    n: int = 201) -> Result:
    """A Result with the scenario's static closed form, tension × factor × (1 + 0.01 t), the
    shape moved along x by shift × (1 + 0.02 t) × sin(π s / L) (m; largest at mid-length)."""
    from tetherlab.reference import reference_for

    ref = reference_for(scenario)
    rec = ResultRecorder(scenario.sigma())
    s = np.linspace(0.0, ref.length, n)
    bump = np.sin(np.pi * s / ref.length)[:, None] * np.array([1.0, 0.0, 0.0])
    for t in scenario.output_times():
        rec.record(float(t), ref.length, s, ref.position(s) + shift * (1 + 0.02 * t) * bump,
                   {"tension": ref.tension(s) * factor * (1 + 0.01 * t)})
    meta = {"method": label, "scenario": scenario.name}
    if variant:
        meta["variant"] = variant
    return rec.build(meta)


def standin_comparison(scenario) -> list[Result]:
    """Six stand-in Results named like a compare run, cables apart by 0.3 m at mid-length."""
    spec = [("shooting", None, 1.0, 0.0), ("lumped", "like-for-like", 1.02, 0.3), ("lumped", "published", 1.05, 0.6),
            ("boxfd", "like-for-like", 0.98, -0.3), ("boxfd", "published", 0.95, -0.6), ("mujoco", None, 1.01, 0.9)]
    return [_standin_result(scenario, m, f, d, v) for m, v, f, d in spec]


def _read(path: Path) -> dict[str, list]:
    chunks = defaultdict(list)
    for ch in RrdReader(str(path)).store().stream().to_chunks():
        chunks[ch.entity_path].append(ch)
    return chunks


def _rows(chunks) -> int:
    return sum(ch.num_rows for ch in chunks if not ch.is_static)


def test_rrd_round_trip_tank(tmp_path):
    sc = load_scenario(SCENARIOS / "tank_pinned.toml")
    a = _standin_result(sc, "alpha", 1.0)
    b = _standin_result(sc, "beta", 1.1)
    b.meta["variant"] = "published"  # label beta[published] -> entity beta_published
    path = write_recording([a, b], sc, tmp_path / "tank.rrd")
    assert path.is_file() and not list(tmp_path.glob("*.tmp"))
    chunks = _read(path)
    nt = a.time.size
    labels = ["alpha", "beta_published"]
    assert entity_label(b.method) == "beta_published"
    for lab in labels:
        assert _rows(chunks[f"/cable/{lab}"]) == nt
        for loc in ["lower_end", "winch"] + [location_label(s) for s in TANK_OBSERVATION_POINTS]:
            assert _rows(chunks[f"/loads/tension/{loc}/{lab}"]) == nt, loc
            assert _rows(chunks[f"/loads/force_magnitude/{loc}/{lab}"]) == nt, loc
        # quantities the Result does not model are not logged (never zeros)
        assert f"/loads/shear_normal/winch/{lab}" not in chunks
    for static in ("/environment/water_surface", "/environment/pool_floor", "/winch", "/legend/tension_scale", "/legend/note"):
        assert static in chunks and all(ch.is_static for ch in chunks[static]), static
    assert "/rov" not in chunks  # free lower end: no vehicle
    # one logged value against the Result: tension at 1.40 m from the free end, middle output time
    k = nt // 2
    (ch,) = [c for c in chunks[f"/loads/tension/{location_label(1.40)}/beta_published"] if not c.is_static]
    batch = ch.to_record_batch()
    times = np.array(batch.column("sim_time").cast("int64").to_numpy()) * 1e-9
    vals = np.array([v[0] for v in batch.column("Scalars:scalars").to_pylist()])
    j = int(np.argmin(np.abs(times - b.time[k])))
    assert times[j] == pytest.approx(b.time[k], abs=1e-9)
    assert vals[j] == pytest.approx(b.at_arc_length("tension", 1.40)[k], abs=VALUE_TOL)
    # the cable strip: ns − 1 coloured segments per frame, end points = Result nodes
    (cc,) = [c for c in chunks["/cable/alpha"] if not c.is_static]
    strips = cc.to_record_batch().column("LineStrips3D:strips").to_pylist()
    assert len(strips[k]) == a.sigma.size - 1
    assert np.allclose(np.array(strips[k][0][0]), a.position[k, 0]) and np.allclose(np.array(strips[k][-1][-1]), a.position[k, -1])


def test_rrd_vehicle_scenario_and_verify(tmp_path):
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    res = _standin_result(sc, "alpha", 1.0)
    path = write_recording([res], sc, tmp_path / "cat")
    assert path.suffix == ".rrd"
    chunks = _read(path)
    assert _rows(chunks["/rov"]) == res.time.size and "/rov/body" in chunks
    assert not any(p.startswith("/loads/tension/s") for p in chunks)  # no observation points for a vehicle
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    assert Path(exe).exists(), "the rerun CLI (installed with rerun-sdk) is missing"
    # nominal 0.11-0.14 s at load ~3; the timeout catches a verifier that hangs
    proc = subprocess.run([exe, "rrd", "verify", str(path)], check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_cli_run_writes_rrd_and_figures(tmp_path, monkeypatch, capsys):
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    from tetherlab.result import RunStats

    def solve(scenario, *, variant=None, options=None, progress=False):  # type: ignore[no-untyped-def]
        res = _standin_result(scenario, "standin", 1.0)
        res.stats = RunStats(dt=scenario.simulation.dt, dt_rule="stand-in")
        return res

    mod = types.ModuleType("tetherlab_test_rrd_standin")
    mod.METHOD = solvers.MethodSpec(name="standin", title="stand-in: the closed form", variants=("default",), options=(),
                                    time_step=lambda sc, v, o: (sc.simulation.dt, "stand-in"), tolerance=1e-12,
                                    tolerance_note="the closed form itself", models=lambda sc, v: frozenset({"tension", "twist"}),
                                    solve=solve)
    monkeypatch.setitem(sys.modules, "tetherlab_test_rrd_standin", mod)
    monkeypatch.setitem(solvers.METHODS, "standin", "tetherlab_test_rrd_standin")
    rrd = tmp_path / "run.rrd"
    status = cli.main(["run", str(SCENARIOS / "catenary_two_media.toml"), "--method", "standin", "--out",
                       str(tmp_path / "r.npz"), "--rrd", str(rrd), "--figures", "-q"])
    assert status == 0
    out = capsys.readouterr().out
    assert f"rerun recording written to {rrd}" in out and out.count("figure written to") == 2
    chunks = _read(rrd)
    assert _rows(chunks["/cable/standin"]) == sc.output_times().size
    assert set(SCALAR_QUANTITIES) >= {"tension", "force_magnitude"}


def _values(chunks, entity: str, column: str = "Scalars:scalars") -> tuple[np.ndarray, list]:
    (ch,) = [c for c in chunks[entity] if not c.is_static]
    batch = ch.to_record_batch()
    return np.array(batch.column("sim_time").cast("int64").to_numpy()) * 1e-9, batch.column(column).to_pylist()


def test_rrd_comparison_entities_views_and_differences(tmp_path):
    """Per-method and overlay views, a tab per quantity with units, the note, and the difference
    series against the closed form: known shifts and tension factors come back exactly."""
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    results = standin_comparison(sc)
    path = write_recording(results, sc, tmp_path / "cmp.rrd")
    chunks = _read(path)
    labels = [entity_label(r.method) for r in results]
    nt = results[0].time.size
    for lab in labels:
        for e in (f"/cable/{lab}", f"/cable/{lab}/lower_end", f"/cable/{lab}/label", f"/profile/tension/{lab}"):
            assert _rows(chunks[e]) == nt, e
        for loc in ("winch", "lower_end"):
            assert _rows(chunks[f"/loads/tension/{loc}/{lab}"]) == nt
    # the reference is the closed form: every method has a difference series, M1 included
    for r, lab in zip(results, labels):
        # (the Result resamples the 201 input nodes linearly onto its grid: ≤ 0.3 mm chord error)
        t, d = _values(chunks, f"/difference/position/{lab}")
        assert np.allclose([v[0] for v in d], abs(_shift_of(r)) * (1 + 0.02 * t), atol=DISTANCE_TOL), lab
        t, dT = _values(chunks, f"/difference/tension/winch/{lab}")
        T = r.tension[:, -1]
        assert np.allclose([v[0] for v in dT], T - T / (_factor_of(r) * (1 + 0.01 * t)), rtol=1e-9, atol=1e-9), lab
    # the water surface is a line grid, not a sheet
    water = chunks["/environment/water_surface"]
    assert any("LineStrips3D:strips" in c.to_record_batch().schema.names for c in water)
    assert not any(any(n.startswith("Mesh3D") for n in c.to_record_batch().schema.names) for c in water)
    # the colour bar is above the water surface (in the air)
    (bar,) = [c for c in chunks["/legend/tension_scale"] if "LineStrips3D:strips" in c.to_record_batch().schema.names]
    zs = np.array([p[2] for strip in bar.to_record_batch().column("LineStrips3D:strips").to_pylist()[0] for p in strip])
    assert zs.min() > 0.0
    # the tension profile: x = s, y = -k (T - T_lo)
    ax = ProfileAxes.for_results(results, _scene_of(sc, results))
    t, strips = _values(chunks, f"/profile/tension/{labels[2]}", "LineStrips2D:strips")
    k = nt // 2
    xy = np.array(strips[k][0])
    assert np.allclose(xy, ax.xy(results[2].length[k] * results[2].sigma, results[2].tension[k]))

    views = {v["name"]: v for v in read_blueprint(path).values() if v["kind"] == "view"}
    containers = {v["name"]: v for v in read_blueprint(path).values() if v["kind"] == "container"}
    overlay = views["all methods: colour = method"]
    assert overlay["class"] == "3D" and overlay["overrides"] == sorted(f"/cable/{lab}" for lab in labels)
    for r, lab in zip(results, labels):
        v = views[f"{method_title(r)}: colour = T [N]"]
        assert v["class"] == "3D" and f"+ /cable/{lab}/**" in v["query"]
        assert not any(q.startswith("+ /cable/") and q != f"+ /cable/{lab}/**" for q in v["query"])
    assert method_title(results[2]) == "M2 lumped [published]"
    assert len({method_color(k) for k in range(len(results))}) == len(results)
    for q, (sym, unit, _) in QUANTITIES.items():
        name = f"{sym} [{unit}]"
        assert name in containers or f"{name}: not modelled" in views, q
    assert containers["T [N]"]["class"] == "Vertical"
    assert views["T at the winch [N]"]["origin"] == "/loads/tension/winch"
    assert views["T at the lower end [N]"]["origin"] == "/loads/tension/lower_end"
    for v in views.values():
        if v["class"] == "TimeSeries":
            assert re.search(r"\[(N|N·m|m)\]$", v["name"]), v["name"]
    assert views["note"]["class"] == "TextDocument" and views["note"]["origin"] == "/legend/note"
    assert views["T [N] along s [m] from the lower end, now"]["class"] == "2D"
    assert "largest node distance to closed form (two_media_catenary) [m]" in views


def _shift_of(r: Result) -> float:
    return {"shooting": 0.0, "lumped[like-for-like]": 0.3, "lumped[published]": 0.6, "boxfd[like-for-like]": -0.3,
            "boxfd[published]": -0.6, "mujoco": 0.9}[r.method]


def _factor_of(r: Result) -> float:
    return {"shooting": 1.0, "lumped[like-for-like]": 1.02, "lumped[published]": 1.05, "boxfd[like-for-like]": 0.98,
            "boxfd[published]": 0.95, "mujoco": 1.01}[r.method]


def _scene_of(sc, results):
    from tetherlab.rerun_log import _scene

    return _scene(sc, results)


def _line_result(sc, method: str, times: np.ndarray, offset: np.ndarray, tension: float) -> Result:
    """A straight cable from the vehicle to the winch of sc, moved by offset (m), constant tension."""
    rec = ResultRecorder(sc.sigma())
    for t in times:
        ell = float(sc.motion.length(t))
        s = np.linspace(0.0, ell, 11)
        a = np.asarray(sc.motion.vehicle_position(t), dtype=float)
        b = np.asarray(sc.motion.winch_position, dtype=float)
        p = a + (b - a) * (s / ell)[:, None] + offset
        rec.record(float(t), ell, s, p, {"tension": np.full(s.size, tension)})
    return rec.build({"method": method, "scenario": sc.name})


def test_rrd_differences_against_m1_without_a_closed_form(tmp_path):
    """No closed form (paper case A): differences are taken against M1, at M1's times
    interpolated linearly; M1 itself has no difference series."""
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml").override({"simulation": {"duration": 2.0}})
    m1 = _line_result(sc, "shooting", np.linspace(0.0, 2.0, 5), np.zeros(3), 100.0)
    other = _line_result(sc, "lumped", np.linspace(0.0, 2.0, 9), np.array([0.0, 0.03, 0.04]), 104.0)
    path = write_recording([other, m1], sc, tmp_path / "m1.rrd")
    chunks = _read(path)
    assert "/difference/position/shooting" not in chunks
    t, d = _values(chunks, "/difference/position/lumped")
    d = np.array([v[0] for v in d])
    assert t.size == 9 and np.allclose(d[::2], 0.05, atol=1e-9)          # at M1's own times: exact
    # between them M1 is interpolated linearly in time (the vehicle accelerates, the chord pays out)
    assert np.all(np.abs(d[1::2] - 0.05) < TIME_INTERP_TOL)
    t, dT = _values(chunks, "/difference/tension/lower_end/lumped")
    assert np.allclose([v[0] for v in dT], 4.0, atol=1e-9)
    views = {v["name"] for v in read_blueprint(path).values() if v["kind"] == "view"}
    assert "largest node distance to M1 shooting [m]" in views


def test_legend_goes_to_the_corner_without_data():
    import rerun.blueprint as rrb

    from tetherlab.rerun_log import _legend_corner

    t = np.linspace(0.0, 50.0, 101)
    rising = [(t, 100 + 0.2 * t**2 + k) for k in range(6)]            # paper case A's tension
    assert _legend_corner(rising) == rrb.Corner2D.LeftTop
    falling = [(t, 600 - 0.2 * t**2 + k) for k in range(6)]            # high until late: the lower left is free
    assert _legend_corner(falling) == rrb.Corner2D.LeftBottom
    # three curves along the top, one along the bottom: every box holds data, the fewest points win
    split = [(t, np.ones_like(t) - 0.001 * k) for k in range(3)] + [(t, np.zeros_like(t))]
    assert _legend_corner(split) == rrb.Corner2D.LeftBottom


# ---------------------------------------------------------------------------------------
# the vehicle (issue #12)
# ---------------------------------------------------------------------------------------


def _with_vehicle(scenario, res: Result, thrust: bool, rise: float = 0.0) -> Result:
    """Fill a stand-in's vehicle series as a run does: the motion law (+ a rise, m/s), the end
    load as the pull, and a thrust balancing it (body-like) or none (prescribed)."""
    from tetherlab.result import lower_end_force

    t = res.time
    res.vehicle_position = np.atleast_2d(scenario.motion.vehicle_position(t)).reshape(-1, 3) + np.outer(rise * t, [0, 0, 1])
    res.vehicle_velocity = np.atleast_2d(scenario.motion.vehicle_velocity(t)).reshape(-1, 3)
    res.tether_force_on_vehicle = lower_end_force(res)
    if thrust:
        res.thrust = -res.tether_force_on_vehicle + np.outer(t, [0.0, 0.0, 2.0])
    else:
        res.meta["not_modelled"] = sorted(set(res.not_modelled) | {"thrust"})
    return res


def test_rrd_vehicle_bodies_arrows_and_scalars(tmp_path):
    """/vehicle/<method>/{body,tether_pull,thrust} with one row per output time at the Result's
    values, the /vehicle_series scalars, the vehicle tab; `rerun rrd verify` accepts the file."""
    from tetherlab import _rerun_vehicle as rv
    from tetherlab.rerun_log import _scene

    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    a = _with_vehicle(sc, _standin_result(sc, "shooting", 1.0), thrust=False)
    b = _with_vehicle(sc, _standin_result(sc, "lumped", 1.02, 0.3, variant="published"), thrust=True, rise=0.05)
    path = write_recording([a, b], sc, tmp_path / "veh.rrd")
    chunks = _read(path)
    nt = a.time.size
    for lab, res in (("shooting", a), ("lumped_published", b)):
        t, centres = _values(chunks, f"/vehicle/{lab}/body", "Boxes3D:centers")
        assert t.size == nt and np.allclose(np.array(centres)[:, 0], res.vehicle_position, rtol=0, atol=1e-5)  # float32 stored
        (st,) = [c for c in chunks[f"/vehicle/{lab}/body"] if c.is_static]
        half = np.array(st.to_record_batch().column("Boxes3D:half_sizes").to_pylist()[0][0])
        assert np.allclose(half, 0.5 * np.array(rv.DEFAULT_SIZE))  # no [lower_end] size in a prescribed scenario
        _, z = _values(chunks, f"/vehicle_series/z/{lab}")
        assert np.allclose([v[0] for v in z], res.vehicle_position[:, 2], rtol=0, atol=VALUE_TOL)
        _, pull = _values(chunks, f"/vehicle_series/pull/{lab}")
        assert np.allclose([v[0] for v in pull], np.linalg.norm(res.tether_force_on_vehicle, axis=1), rtol=1e-12)
    assert "/vehicle/shooting/thrust" not in chunks and "/vehicle_series/thrust_z/shooting" not in chunks  # not modelled
    _, thr = _values(chunks, "/vehicle_series/thrust_z/lumped_published")
    assert np.allclose([v[0] for v in thr], b.thrust[:, 2], rtol=0, atol=VALUE_TOL)
    # arrows from the body centre, one scale (m/N) for both arrows of every method: the largest force is arrow_length long
    scene = _scene(sc, [a, b])
    scale = rv.force_scale(sc, [a, b], scene.size)
    big = max(np.max(np.linalg.norm(b.thrust, axis=1)), np.max(np.linalg.norm(b.tether_force_on_vehicle, axis=1)))
    assert scale * big == pytest.approx(rv.arrow_length(sc, scene.size))
    for part, series in (("thrust", b.thrust), ("tether_pull", b.tether_force_on_vehicle)):
        _, vec = _values(chunks, f"/vehicle/lumped_published/{part}", "Arrows3D:vectors")
        _, org = _values(chunks, f"/vehicle/lumped_published/{part}", "Arrows3D:origins")
        assert len(vec) == nt and np.allclose(np.array(vec)[:, 0], scale * series, rtol=1e-6, atol=1e-6)
        assert np.allclose(np.array(org)[:, 0], b.vehicle_position, atol=1e-5)
    views = read_blueprint(path).values()
    series_views = {v["origin"] for v in views if v.get("class") == "TimeSeries"}
    assert {"/vehicle_series/z", "/vehicle_series/pull", "/vehicle_series/thrust_z"} <= series_views
    assert any("/vehicle/lumped_published/**" in " ".join(v.get("query", [])) for v in views if v.get("class") == "3D")
    assert "/vehicle_series/dz" not in series_views  # the difference reference is a closed form here: no Result to subtract
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    # nominal 0.11-0.14 s at load ~3; the timeout catches a verifier that hangs
    proc = subprocess.run([exe, "rrd", "verify", str(path)], check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    # against a Result (M1): z − z_ref of the others, none for the reference itself
    path = write_recording([a, b], sc, tmp_path / "veh_ref.rrd", reference=a)
    chunks = _read(path)
    _, dz = _values(chunks, "/vehicle_series/dz/lumped_published")
    assert np.allclose([v[0] for v in dz], 0.05 * b.time, rtol=0, atol=1e-12)
    assert "/vehicle_series/dz/shooting" not in chunks
    assert any(v.get("origin") == "/vehicle_series/dz" for v in read_blueprint(path).values())


def test_vehicle_attitude_and_size_follow_the_body():
    """The box's quaternion is R_z(ψ) R_x(γ(t)) of tetherlab.vehicle.attitude; the size is [lower_end] size."""
    from scipy.spatial.transform import Rotation

    from tetherlab import _rerun_vehicle as rv
    from tetherlab.motion import Roll
    from tetherlab.vehicle import attitude, body_params

    sc = load_scenario(SCENARIOS / "vehicle_drop.toml")
    assert np.allclose(rv.body_size(sc), sc.lower_end.body.size)
    b = body_params(sc)._replace(heading=0.7, roll_rate=0.2, roll_max=0.5, roll_start=1.0)
    fake = types.SimpleNamespace(lower_end=types.SimpleNamespace(body=types.SimpleNamespace(heading=0.7, size=None)),
                                 motion=types.SimpleNamespace(roll=Roll(rate=0.2, max_angle=0.5, start=1.0)))
    t = np.array([0.0, 1.5, 2.0, 5.0])
    q = rv.attitude_quaternions(fake, t)  # type: ignore[arg-type]
    R = np.zeros((3, 3))
    for k, tk in enumerate(t):
        attitude(b, float(tk), R)
        assert np.allclose(Rotation.from_quat(q[k]).as_matrix(), R, atol=1e-12), tk
