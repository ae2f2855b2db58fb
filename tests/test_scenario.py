"""Scenario loading: every validation rule names the file, the key and the value; base inheritance."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tetherlab.scenario import ScenarioError, load_scenario

from conftest import SCENARIO_DIR, scenario_path

PAPER = scenario_path("paper_acceleration")


def write(tmp_path: Path, text: str, name: str = "case.toml", base: Path | None = PAPER) -> Path:
    """A scenario file that starts from ``base`` (absolute path) and adds ``text``."""
    head = f'base = "{base.as_posix()}"\n' if base is not None else ""
    path = tmp_path / name
    path.write_text(head + text)
    return path


def expect_error(path: Path, key: str, value_repr: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    assert key in msg, msg
    assert value_repr in msg, msg
    assert "expected" in msg
    return info.value


# ---------------------------------------------------------------------------------------
# every committed file loads
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_every_committed_scenario_loads(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.description
    assert sc.cable.length > 0 and sc.simulation.dt > 0
    t = sc.output_times()
    assert t[0] == 0.0 and abs(t[-1] - sc.simulation.duration) < 1e-9


def test_expected_scenarios_exist():
    names = {p.stem for p in SCENARIO_DIR.glob("*.toml")}
    assert {
        "paper_acceleration", "paper_compound", "tank_pinned", "tank_clamped", "catenary_air",
        "catenary_two_media", "current_two_point", "flexible_tether",
    } <= names


def test_paper_compound_motion_law(load_named):
    sc = load_named("paper_compound")
    assert sc.t_start == -30.0
    # 0.01 m/s² for 20 s to 0.2 m/s, then held: 2 m + 2 m travelled by t = 0
    assert abs(float(sc.motion.trajectory.travel(0.0)) - 4.0) < 1e-12
    assert np.allclose(sc.motion.vehicle_velocity(0.0), [0.0, -0.2, 0.0])
    assert abs(math.degrees(float(sc.motion.roll_angle(15.0))) - 90.0) < 1e-9
    assert abs(math.degrees(float(sc.motion.roll_angle(7.5))) - 45.0) < 1e-9
    assert float(sc.motion.roll_angle(-1.0)) == 0.0


def test_current_two_point_is_neutrally_buoyant(load_named):
    sc = load_named("current_two_point")
    W = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    assert abs(W) < 1e-12


# ---------------------------------------------------------------------------------------
# base inheritance
# ---------------------------------------------------------------------------------------


def test_base_overrides_and_inherits(tmp_path):
    path = write(tmp_path, "[cable]\nlength = 31.0\n[simulation]\ndt = 0.05\n", name="variant.toml")
    sc = load_scenario(path)
    paper = load_scenario(PAPER)
    assert sc.cable.length == 31.0 and sc.simulation.dt == 0.05
    assert sc.cable.diameter == paper.cable.diameter  # inherited
    assert sc.simulation.duration == paper.simulation.duration
    assert sc.name == "variant"  # the name is not inherited


def test_base_replaces_motion_as_a_whole(tmp_path):
    path = write(tmp_path, '[lower_end]\nmotion = { kind = "uniform", velocity = [0.0, -0.1, 0.0] }\n[winch]\npayout = "travel"\n')
    sc = load_scenario(path)
    assert sc.motion.trajectory.kind == "uniform"
    assert np.allclose(sc.motion.vehicle_velocity(1.0), [0.0, -0.1, 0.0])


def test_base_chain_of_two(tmp_path):
    mid = write(tmp_path, "[cable]\nlength = 31.0\n", name="mid.toml")
    leaf = write(tmp_path, "[simulation]\nduration = 5.0\n", name="leaf.toml", base=mid)
    sc = load_scenario(leaf)
    assert sc.cable.length == 31.0 and sc.simulation.duration == 5.0


def test_base_cycle(tmp_path):
    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text('base = "b.toml"\n')
    b.write_text('base = "a.toml"\n')
    err = expect_error(a, "base", "a.toml")
    assert "cycle" in str(err)


def test_base_self_cycle(tmp_path):
    a = tmp_path / "self.toml"
    a.write_text('base = "self.toml"\n')
    err = expect_error(a, "base", "self.toml")
    assert "cycle" in str(err)


def test_base_missing_file(tmp_path):
    path = write(tmp_path, "", base=tmp_path / "nowhere.toml")
    expect_error(path, "base", "nowhere.toml")


def test_base_not_a_string(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text("base = 3\n")
    expect_error(path, "base", "3")


# ---------------------------------------------------------------------------------------
# one test per validation rule
# ---------------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "absent.toml"
    expect_error(path, "file", "absent.toml")


def test_bad_toml(tmp_path):
    path = write(tmp_path, "[cable\nlength = 3\n", base=None)
    expect_error(path, "file", "case.toml")


def test_missing_section(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text((PAPER.read_text()).replace("[simulation]", "[simulation_x]"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("colour = 'red'\n", "colour", "'red'"),
        ("[cable]\nlenght = 30.0\n", "[cable] lenght", "30.0"),
        ("[environment]\ndepth = 20.0\n", "[environment] depth", "20.0"),
        ("[winch]\nspeed = 1.0\n", "[winch] speed", "1.0"),
        ("[lower_end]\nballast = 100.0\n", "[lower_end] ballast", "100.0"),
        ("[simulation]\nsteps = 10\n", "[simulation] steps", "10"),
        ("[lower_end]\nmotion = { kind = 'uniform', velocity = [0.0, -0.1, 0.0], accel = 1.0 }\n[winch]\npayout = 'travel'\n",
         "[lower_end.motion] accel", "1.0"),
        ("[environment]\ncurrent = { speed = 0.1, heading = 90.0 }\n", "[environment.current] heading", "90.0"),
    ],
)
def test_unknown_key(tmp_path, text, key, value):
    err = expect_error(write(tmp_path, text), key, value)
    assert "no such key" in str(err)


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("[cable]\nlength = '30'\n", "[cable] length", "'30'"),
        ("[cable]\ndiameter = true\n", "[cable] diameter", "True"),
        ("[winch]\nposition = [0.0, 2.0]\n", "[winch] position", "[0.0, 2.0]"),
        ("[lower_end]\nposition = [0.0, 'a', -9.0]\n", "[lower_end] position", "'a'"),
        ("[simulation]\nsegments = 40.5\n", "[simulation] segments", "40.5"),
        ("[environment]\ncurrent = 0.35\n", "[environment] current", "0.35"),
        ("[winch]\npayout = 3\n", "[winch] payout", "3"),
        ("[lower_end]\nmotion = 'fast'\n", "[lower_end] motion", "'fast'"),
        ("name = 5\n", "name", "5"),
        ("[methods]\nshooting = 1\n", "methods", "1"),
        ("[lower_end]\nroll_rate = 'x'\n", "[lower_end] roll_rate", "'x'"),
        ("[cable]\nlength = nan\n", "[cable] length", "nan"),
    ],
)
def test_wrong_type(tmp_path, text, key, value):
    expect_error(write(tmp_path, text), key, value)


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("[cable]\nlength = 0.0\n", "[cable] length", "0.0"),
        ("[cable]\nlength = -30.0\n", "[cable] length", "-30.0"),
        ("[cable]\ndiameter = 0.0\n", "[cable] diameter", "0.0"),
        ("[cable]\nmass_per_length = -0.95\n", "[cable] mass_per_length", "-0.95"),
        ("[cable]\nyoung_modulus = 0.0\n", "[cable] young_modulus", "0.0"),
        ("[cable]\naxial_stiffness = 0.0\n", "[cable] axial_stiffness", "0.0"),
        ("[cable]\nbending_stiffness = -1.0\n", "[cable] bending_stiffness", "-1.0"),
        ("[cable]\ndrag_normal = -1.44\n", "[cable] drag_normal", "-1.44"),
        ("[cable]\npoisson_ratio = 0.7\n", "[cable] poisson_ratio", "0.7"),
        ("[environment]\nwater_depth = 0.0\n", "[environment] water_depth", "0.0"),
        ("[environment]\nwater_density = -1.0\n", "[environment] water_density", "-1.0"),
        ("[simulation]\ndt = 0.0\n", "[simulation] dt", "0.0"),
        ("[simulation]\ndt = 100.0\n", "[simulation] dt", "100.0"),
        ("[simulation]\nduration = -1.0\n", "[simulation] duration", "-1.0"),
        ("[simulation]\nsegments = 1\n", "[simulation] segments", "1"),
        ("[simulation]\noutput_interval = 0.01\n", "[simulation] output_interval", "0.01"),
        ("[simulation]\nprerun = -5.0\n", "[simulation] prerun", "-5.0"),
        ("[lower_end]\nroll_max = 0.0\n", "[lower_end] roll_max", "0.0"),
        ("[environment]\ncurrent = { speed = 0.1, direction = [0.0, 0.0, 0.0] }\n",
         "[environment.current] direction", "[0.0, 0.0, 0.0]"),
    ],
)
def test_non_positive_or_out_of_range(tmp_path, text, key, value):
    expect_error(write(tmp_path, text), key, value)


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("[winch]\npayout = 'reel'\n", "[winch] payout", "'reel'"),
        ("[winch]\nbending = 'hinged'\n", "[winch] bending", "'hinged'"),
        ("[winch]\ntorsion = 'free'\n", "[winch] torsion", "'free'"),
        ("[lower_end]\nkind = 'boat'\n", "[lower_end] kind", "'boat'"),
        ("[lower_end]\nbending = 'welded'\n", "[lower_end] bending", "'welded'"),
        ("[lower_end]\nmotion = { kind = 'spin' }\n", "[lower_end.motion] kind", "'spin'"),
        ("[cable]\ntangential_drag_reference = 'area'\n", "[cable] tangential_drag_reference", "'area'"),
    ],
)
def test_bad_choice(tmp_path, text, key, value):
    expect_error(write(tmp_path, text), key, value)


def test_vehicle_below_pool_floor(tmp_path):
    expect_error(write(tmp_path, "[lower_end]\nposition = [0.0, -5.0, -25.0]\n[cable]\nlength = 40.0\n"),
                 "[lower_end] position", "[0.0, -5.0, -25.0]")


def test_winch_below_pool_floor(tmp_path):
    expect_error(write(tmp_path, "[winch]\nposition = [0.0, 0.0, -21.0]\n"), "[winch] position", "[0.0, 0.0, -21.0]")


def test_vehicle_path_through_the_floor(tmp_path):
    text = "[lower_end]\nmotion = { kind = 'uniform', velocity = [0.0, 0.0, -1.0] }\n[winch]\npayout = 'travel'\n"
    err = expect_error(write(tmp_path, text), "[lower_end.motion]", "z = ")
    assert "floor" in str(err)


def test_tabulated_path_below_floor(tmp_path):
    text = ("[winch]\npayout = 'travel'\n[lower_end]\nmotion = { kind = 'table', time = [0.0, 50.0], "
            "x = [0.0, 0.0], y = [-27.711, -40.0], z = [-9.0, -30.0] }\n")
    expect_error(write(tmp_path, text), "[lower_end.motion] z", "[-9.0, -30.0]")


def test_cable_too_short(tmp_path):
    err = expect_error(write(tmp_path, "[cable]\nlength = 25.0\n"), "[cable] length", "25.0")
    assert "cannot reach" in str(err)


def test_cable_out_of_reach_during_motion(tmp_path):
    # fixed pay-out while the vehicle drives away: the chord outgrows the cable
    err = expect_error(write(tmp_path, "[winch]\npayout = 'fixed'\n"), "[winch] payout", "ℓ = 30")
    assert "cannot reach" in str(err)


def test_free_cable_below_floor(tmp_path):
    text = "[cable]\nlength = 6.0\n"
    expect_error(write(tmp_path, text, base=scenario_path("tank_pinned")), "[cable] length", "6.0")


def test_free_end_has_no_motion(tmp_path):
    text = "[lower_end]\nroll_rate = 6.0\n"
    expect_error(write(tmp_path, text, base=scenario_path("tank_pinned")), "[lower_end] roll_rate", "6.0")


def test_payout_table_rules(tmp_path):
    t1 = "[winch]\npayout = { time = [0.0, 50.0], length = [30.0] }\n"
    expect_error(write(tmp_path, t1, name="t1.toml"), "[winch.payout] length", "[30.0]")
    t2 = "[winch]\npayout = { time = [0.0, 50.0], length = [29.0, 40.0] }\n"
    expect_error(write(tmp_path, t2, name="t2.toml"), "[winch.payout] length", "[29.0, 40.0]")
    t3 = "[winch]\npayout = { time = [50.0, 0.0], length = [30.0, 40.0] }\n"
    expect_error(write(tmp_path, t3, name="t3.toml"), "[winch.payout] time", "[50.0, 0.0]")


# ---------------------------------------------------------------------------------------
# valid but unusual set-ups (design.md): not rejected
# ---------------------------------------------------------------------------------------


def test_winch_under_water_is_valid(tmp_path):
    # a subsea garage: the upper end 5 m deep, the vehicle below and beside it
    text = "[winch]\nposition = [0.0, 0.0, -5.0]\npayout = 'fixed'\n[lower_end]\nposition = [0.0, -10.0, -12.0]\nmotion = { kind = 'rest' }\n[cable]\nlength = 14.0\n"
    sc = load_scenario(write(tmp_path, text))
    assert sc.winch.position[2] == -5.0


def test_lower_end_higher_than_winch_is_valid(tmp_path):
    text = "[winch]\nposition = [0.0, 0.0, -8.0]\npayout = 'fixed'\n[lower_end]\nposition = [0.0, -10.0, -2.0]\nmotion = { kind = 'rest' }\n[cable]\nlength = 14.0\n"
    sc = load_scenario(write(tmp_path, text))
    assert sc.motion.vehicle_position(0.0)[2] == -2.0


def test_override_validates_again(load_named):
    sc = load_named("paper_acceleration")
    with pytest.raises(ScenarioError) as info:
        sc.override({"cable": {"diameter": -0.01}})
    assert "[cable] diameter" in str(info.value) and "-0.01" in str(info.value)
    ok = sc.override({"simulation": {"dt": 0.05}})
    assert ok.simulation.dt == 0.05 and ok.cable == sc.cable


# ---------------------------------------------------------------------------------------
# issue #11: one time grid for every method, safe names, known method tables, text files
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("[simulation]\ndt = 0.1\noutput_interval = 0.15\n", "[simulation] output_interval", "0.15"),
        ("[simulation]\ndt = 0.1\noutput_interval = 0.25\n", "[simulation] output_interval", "0.25"),
        ("[simulation]\nduration = 1.0\noutput_interval = 5.0\n", "[simulation] output_interval", "5.0"),
        ("[simulation]\ndt = 0.1\nprerun = 0.05\n", "[simulation] prerun", "0.05"),
        ("[simulation]\ndt = 0.1\nprerun = 30.01\n", "[simulation] prerun", "30.01"),
    ],
)
def test_time_grid_shared_by_every_method(tmp_path, text, key, value):
    expect_error(write(tmp_path, text), key, value)


@pytest.mark.parametrize("dt, interval, prerun", [(0.1, 0.3, 0.0), (0.05, 0.5, 30.0), (0.1, 50.0, 0.0), (0.2, 0.4, 30.0)])
def test_time_grid_accepts_whole_multiples(tmp_path, dt, interval, prerun):
    sc = load_scenario(write(tmp_path, f"[simulation]\ndt = {dt}\noutput_interval = {interval}\nprerun = {prerun}\n"))
    times = sc.output_times()
    assert times[-1] <= sc.simulation.duration + 1e-9
    steps = (times - sc.t_start) / dt
    assert np.allclose(steps, np.round(steps), atol=1e-6)


@pytest.mark.parametrize("name", ["../../evil", "/abs/path", "..", ".hidden", "a/b", "a b", "", "x" * 101, "é"])
def test_unsafe_name_refused(tmp_path, name):
    expect_error(write(tmp_path, f"name = {name!r}\n".replace("'", '"')), "name", repr(name))


def test_safe_names_accepted(tmp_path):
    for name in ("case_1", "Case-2.v3", "x" * 100):
        assert load_scenario(write(tmp_path, f'name = "{name}"\n')).name == name


def test_default_name_is_made_safe():
    from tetherlab.scenario import safe_name

    assert safe_name("my case (v2)") == "my_case__v2_"
    assert safe_name("..") == "scenario" and safe_name("") == "scenario"
    assert safe_name(".hidden") == "hidden"


@pytest.mark.parametrize("table", ["shootng", "nosuch", "MuJoCo"])
def test_unknown_method_table_refused(tmp_path, table):
    err = expect_error(write(tmp_path, f"[methods.{table}]\nmax_newton = -3\n"), f"[methods.{table}]", "max_newton")
    assert "shooting" in err.expected


def test_known_method_tables_kept(tmp_path):
    sc = load_scenario(write(tmp_path, "[methods.shooting]\nmax_newton = 5\n[methods.lumped]\n"))
    assert sc.method_options("shooting") == {"max_newton": 5} and sc.method_options("lumped") == {}


@pytest.mark.parametrize(
    "content, value",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00", "byte 0"),
        ('name = "caf\xe9"\n'.encode("latin-1"), "byte"),
        ("name = 'x'\n".encode("utf-16"), "byte 0"),
        (b"name = 'x'\n\x00", "NUL"),
    ],
)
def test_not_a_text_file(tmp_path, content, value):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    err = expect_error(path, "file", value)
    assert "UTF-8" in err.expected or "binary" in err.expected


# ---------------------------------------------------------------------------------------
# [lower_end] kind = "body" (#12)
# ---------------------------------------------------------------------------------------

FREE_DEPTH = scenario_path("paper_acceleration_free_depth")
DROP = scenario_path("vehicle_drop")


def test_body_scenarios_load_with_their_data():
    sc = load_scenario(FREE_DEPTH)
    body = sc.lower_end.body
    assert sc.lower_end_body and not sc.lower_end_free and sc.lower_end.kind == "body"
    assert body.mass == 100.0 and body.controller.kind == "track" and body.controller.depth == "free"
    assert body.net_buoyancy(1006.0, 9.81) == pytest.approx(24.684)
    assert body.heading == pytest.approx(-math.pi / 2)  # along the track direction −y
    assert body.controller.sample_time == sc.simulation.dt
    hold = load_scenario(scenario_path("paper_acceleration_depth_hold"))
    assert hold.lower_end.body.controller.depth == "hold"
    drop = load_scenario(scenario_path("vehicle_drop"))
    assert drop.lower_end.body.controller.kind == "none" and drop.motion.trajectory.kind == "rest"
    assert drop.lower_end.body.net_buoyancy(1006.0, 9.81) == pytest.approx(-50.0)
    # the reference track is the prescribed vehicle's path: same motion and pay-out as case A
    base = load_scenario(PAPER)
    t = np.linspace(0.0, 50.0, 11)
    assert np.allclose(sc.motion.vehicle_position(t), base.motion.vehicle_position(t))
    assert np.allclose(sc.motion.length(t), base.motion.length(t))


def test_prescribed_vehicle_has_no_body():
    sc = load_scenario(PAPER)
    assert sc.lower_end.body is None and not sc.lower_end_body


@pytest.mark.parametrize(
    "text, key, value, expected",
    [
        ("mass = -1.0\n", "[lower_end] mass", "-1.0", "positive"),
        ("mass = 'heavy'\n", "[lower_end] mass", "heavy", "finite number"),
        ("added_mass = [1.0, 2.0]\n", "[lower_end] added_mass", "[1.0, 2.0]", "3-vector"),
        ("added_mass = [1.0, -2.0, 3.0]\n", "[lower_end] added_mass", "-2.0", "non-negative"),
        ("drag_coefficients = [1.0, 1.0, nan]\n", "[lower_end] drag_coefficients", "nan", "3-vector"),
        ("drag_areas = [0.5, 0.5, -0.1]\n", "[lower_end] drag_areas", "-0.1", "non-negative"),
        ("max_thrust = 300.0\n", "[lower_end] max_thrust", "300.0", "3-vector"),
        ("size = [1.0, 0.0, 0.6]\n", "[lower_end] size", "0.0", "positive"),
        ("displaced_volume = 0.1\n", "[lower_end] displaced_volume", "net_buoyancy", "exactly one of"),
        ("net_buoyancy = -2000.0\n", "[lower_end] net_buoyancy", "-2000.0", "above −m g"),
        ("heading = 'north'\n", "[lower_end] heading", "north", "deg"),
        ("kind = 'boat'\n", "[lower_end] kind", "boat", "one of ['vehicle', 'free', 'body']"),
        ("ballast = 3.0\n", "[lower_end] ballast", "3.0", "no such key"),
        ("[lower_end.controller]\nkind = 'pid'\n", "[lower_end.controller] kind", "pid", "one of ['track', 'constant', 'none']"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'up'\n", "[lower_end.controller] depth", "up", "one of ['hold', 'free']"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'hold'\nbandwidth = 0.0\n", "[lower_end.controller] bandwidth",
         "0.0", "positive"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'hold'\nspeed_kp = -1.0\n", "[lower_end.controller] speed_kp",
         "-1.0", "non-negative"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'hold'\nsample_time = 0.15\n",
         "[lower_end.controller] sample_time", "0.15", "whole multiple of dt"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'hold'\ngain = 1.0\n", "[lower_end.controller] gain", "1.0",
         "no such key"),
        ("[lower_end.controller]\nkind = 'none'\ndepth = 'hold'\n", "[lower_end.controller] depth", "hold", "no settings"),
        ("controller = 3\n", "lower_end.controller", "3", "a table"),
        ("[lower_end.controller]\nkind = 'track'\ndepth = 'free'\nthrust = [1.0, 0.0, 0.0]\n",
         "[lower_end.controller] thrust", "[1.0, 0.0, 0.0]", "constant"),
    ],
)
def test_body_keys_validated(tmp_path, text, key, value, expected):
    head = "" if text.startswith("[") else "[lower_end]\n"
    err = expect_error(write(tmp_path, head + text, base=FREE_DEPTH), key, value)
    assert expected in err.expected, err.expected


def test_body_without_a_controller_follows_no_track(tmp_path):
    text = "[lower_end.controller]\nkind = 'none'\n"
    err = expect_error(write(tmp_path, text, base=FREE_DEPTH), "[lower_end] motion", "accelerate")
    assert "follows no track" in err.expected


def test_body_needs_its_data(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text(PAPER.read_text().replace('kind = "vehicle"', 'kind = "body"'))
    expect_error(path, "[lower_end] mass", "<missing>")
    path.write_text(PAPER.read_text().replace('kind = "vehicle"', 'kind = "body"\nmass = 100.0'))
    err = expect_error(path, "[lower_end] displaced_volume", "<missing>")
    assert "exactly one of displaced_volume" in err.expected


@pytest.mark.parametrize("key, value", [("mass", "100.0"), ("max_thrust", "[1.0, 1.0, 1.0]"), ("controller", "{ kind = 'none' }")])
def test_body_keys_refused_on_a_prescribed_vehicle(tmp_path, key, value):
    err = expect_error(write(tmp_path, f"[lower_end]\n{key} = {value}\n"), f"[lower_end] {key}", "")
    assert 'kind = "body"' in err.expected


def test_body_displaced_volume_instead_of_net_buoyancy(tmp_path):
    text = PAPER.read_text().replace('kind = "vehicle"', 'kind = "body"\nmass = 100.0\ndisplaced_volume = 0.1\n'
                                     'added_mass = [1.0, 1.0, 1.0]\ndrag_coefficients = [1.0, 1.0, 1.0]\n'
                                     'drag_areas = [0.5, 0.5, 0.5]\nmax_thrust = [100.0, 100.0, 100.0]')
    path = tmp_path / "case.toml"
    path.write_text(text)
    err = expect_error(path, "[lower_end] motion", "accelerate")  # no controller table: kind = "none"
    assert "follows no track" in err.expected
    path.write_text(text + "\n[lower_end.controller]\nkind = 'track'\ndepth = 'hold'\nspeed_kp = 10.0\n")
    sc = load_scenario(path)
    body = sc.lower_end.body
    assert body.displaced_volume == 0.1 and body.size is None
    assert body.controller.speed_kp == 10.0 and body.controller.speed_ki is None and body.controller.bandwidth == 0.5


def _constant_thrust_case(tmp_path, controller: str):
    """vehicle_drop (a body at rest, pay-out table) with another controller table."""
    path = tmp_path / "constant.toml"
    path.write_text(f'base = "{DROP}"\n[lower_end.controller]\n{controller}')
    return path


def test_constant_thrust_controller(tmp_path):
    from tetherlab import vehicle as V

    sc = load_scenario(_constant_thrust_case(tmp_path, "kind = 'constant'\nthrust = [0.0, -100.0, 5.0]\n"))
    assert sc.lower_end.body.controller.thrust == (0.0, -100.0, 5.0)
    b = V.body_params(sc)
    thrust, integ = np.empty(3), np.array([1.0, 2.0, 3.0])
    V.controller_update(b, 0.0, np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3), integ, thrust, integ)
    assert thrust.tolist() == [0.0, -100.0, 5.0] and integ.tolist() == [1.0, 2.0, 3.0]
    err = expect_error(_constant_thrust_case(tmp_path, "kind = 'constant'\n"), "[lower_end.controller] thrust", "<missing>")
    assert "world frame" in err.expected
    err = expect_error(_constant_thrust_case(tmp_path, "kind = 'constant'\nthrust = [1.0, 2.0]\n"),
                       "[lower_end.controller] thrust", "[1.0, 2.0]")
    assert "3-vector" in err.expected
    err = expect_error(_constant_thrust_case(tmp_path, "kind = 'constant'\nthrust = [1.0, 2.0, 3.0]\ndepth = 'free'\n"),
                       "[lower_end.controller] depth", "free")
    assert "only thrust" in err.expected


def test_a_taut_elastic_start_may_stretch_the_cable(tmp_path):
    """The winch–vehicle distance may exceed ℓ by MAX_START_STRAIN (a line hanging taut), not more."""
    from tetherlab.scenario import MAX_START_STRAIN

    def case(stretch: float):
        path = tmp_path / "taut.toml"
        z = 2.0 - 6.0 * (1.0 + stretch)  # vehicle_drop: the winch at z = +2 m, ℓ = 6 m
        path.write_text(f'base = "{DROP}"\n[lower_end]\nposition = [0.0, 0.0, {z!r}]\n')
        return path

    assert load_scenario(case(0.5 * MAX_START_STRAIN)).lower_end.kind == "body"
    err = expect_error(case(2.0 * MAX_START_STRAIN), "[cable] length", "6.0")
    assert "cannot reach" in err.expected
