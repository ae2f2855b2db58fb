"""Every documented default of docs/scenarios.md is the loader's default.

The tables of docs/scenarios.md are parsed (section, key → the "default" column as written) and
held to ``DOC_DEFAULTS`` below, so an edit of the doc shows up here. Minimal scenarios that omit
every optional key are then loaded, and their records (and the shared load record
``loads.load_params`` that every method's kernels read) must carry exactly the values the doc
states: numbers are taken from the parsed doc text, derived defaults (G = E/(2(1+ν)), EA = E·A, …)
are computed here from the documented formulas. Finally g = 9.81 m/s², the documented default,
must be what sets the static tension of a flexible catenary in air: the shared static state of
a file without ``gravity`` against the elastic catenary (physics.md §6.1) with W computed here
from the documented values.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from tetherlab import vehicle as V
from tetherlab.loads import load_params
from tetherlab.reference import elastic_catenary
from tetherlab.scenario import ScenarioError, load_scenario
from tetherlab.statics import static_state

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"

#: the "default" column of every table in docs/scenarios.md, as written: (section, key) → text
DOC_DEFAULTS: dict[tuple[str, str], str] = {
    ("top", "base"): "—",
    ("top", "name"): "the file's stem (characters outside `A–Z a–z 0–9 . _ -` become `_`)",
    ("top", "description"): '`""`',
    ("top", "[cable]"): "required",
    ("top", "[environment]"): "required",
    ("top", "[winch]"): "required",
    ("top", "[lower_end]"): "required",
    ("top", "[simulation]"): "required",
    ("top", "[methods.<name>]"): "none",
    ("cable", "length"): "required",
    ("cable", "diameter"): "required",
    ("cable", "mass_per_length"): "required",
    ("cable", "young_modulus"): "required",
    ("cable", "poisson_ratio"): "0.5",
    ("cable", "shear_modulus"): "E/(2(1+ν))",
    ("cable", "drag_normal"): "1.44",
    ("cable", "drag_binormal"): "`drag_normal`",
    ("cable", "drag_tangential"): "0.15",
    ("cable", "tangential_drag_reference"): '`"pi_d"`',
    ("cable", "drag_law"): '`"crossflow"`',
    ("cable", "added_mass"): "1.0",
    ("cable", "axial_stiffness"): "E·A",
    ("cable", "bending_stiffness"): "E·I",
    ("cable", "torsional_stiffness"): "G·J",
    ("environment", "water_depth"): "20.0",
    ("environment", "water_density"): "1006.0",
    ("environment", "air_density"): "1.205",
    ("environment", "gravity"): "9.81",
    ("environment", "current"): "none (still water)",
    ("winch", "position"): "required",
    ("winch", "payout"): '`"chord"`',
    ("winch", "bending"): '`"clamped"`',
    ("winch", "torsion"): '`"fixed"`',
    ("lower_end", "kind"): '`"vehicle"`',
    ("lower_end", "position"): "required for a vehicle or body",
    ("lower_end", "motion"): '`{ kind = "rest" }`',
    ("lower_end", "roll_rate"): "0",
    ("lower_end", "roll_max"): "unlimited",
    ("lower_end", "roll_start"): "0",
    ("lower_end", "bending"): '`"pinned"`',
    ("lower_end.body", "mass"): "required",
    ("lower_end.body", "added_mass"): "required",
    ("lower_end.body", "displaced_volume"): "one of the two",
    ("lower_end.body", "net_buoyancy"): "one of the two",
    ("lower_end.body", "drag_coefficients"): "required",
    ("lower_end.body", "drag_areas"): "required",
    ("lower_end.body", "max_thrust"): "required",
    ("lower_end.body", "size"): "none",
    ("lower_end.body", "heading"): "from the track",
    ("lower_end.body", "controller"): '`{ kind = "none" }`',
    ("lower_end.controller", "kind"): "required",
    ("lower_end.controller", "depth"): "required for `track`",
    ("lower_end.controller", "bandwidth"): "0.5",
    ("lower_end.controller", "speed_kp"): "from `bandwidth`",
    ("lower_end.controller", "speed_ki"): "from `bandwidth`",
    ("lower_end.controller", "position_ki"): "from `bandwidth`",
    ("lower_end.controller", "depth_kp"): "from `bandwidth`",
    ("lower_end.controller", "depth_ki"): "from `bandwidth`",
    ("lower_end.controller", "depth_kd"): "from `bandwidth`",
    ("lower_end.controller", "sample_time"): "`[simulation] dt`",
    ("lower_end.controller", "thrust"): 'required for `"constant"`',
    ("simulation", "duration"): "required",
    ("simulation", "dt"): "required",
    ("simulation", "segments"): "40",
    ("simulation", "output_interval"): "`dt`",
    ("simulation", "output_points"): "41",
    ("simulation", "prerun"): "0",
}

#: the documented default gravity, m/s² (docs/scenarios.md, physics.md §1.4), written out
G_DOCUMENTED = 9.81
#: relative agreement of the static tension with the closed form (the shared statics solve the
#: flexible catenary by shooting to 1e-8 m; measured 2e-11); g = 9.80 would move it by 1e-3
TOL_STATIC_TENSION = 1e-6


def parse_doc_defaults(text: str) -> dict[tuple[str, str], str]:
    """(section, key) → the "default" cell of every table row of docs/scenarios.md.

    The section is the table name in the heading above the table (``cable`` for
    "## `[cable]`", ``lower_end.body`` for the body keys, ``top`` for "Top level"); a row that
    names several keys in backticks gives each of them the same default.
    """
    out: dict[tuple[str, str], str] = {}
    section: str | None = None
    header: list[str] | None = None
    for line in text.splitlines():
        if line.startswith("#"):
            m = re.search(r"`\[([a-z_.]+)\]", line)
            if "Top level" in line:
                section = "top"
            elif m:
                section = m.group(1) + (".body" if 'kind = "body"' in line else "")
            else:
                section = None
            header = None
            continue
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            continue
        if section is None or "default" not in header or set(cells[0]) <= set("-: "):
            continue
        for key in re.findall(r"`([^`]+)`", cells[0]):
            out[(section, key)] = cells[header.index("default")]
    return out


@pytest.fixture(scope="module")
def doc_defaults() -> dict[tuple[str, str], str]:
    return parse_doc_defaults(DOC.read_text(encoding="utf-8"))


def number(doc_defaults, section: str, key: str) -> float:
    """A numeric default as the doc writes it."""
    return float(doc_defaults[(section, key)])


def choice(doc_defaults, section: str, key: str) -> str:
    """A string default as the doc writes it (`"..."`)."""
    m = re.fullmatch(r'`"([^"]+)"`', doc_defaults[(section, key)])
    assert m, doc_defaults[(section, key)]
    return m.group(1)


# the required keys only; every other key takes its default
MINIMAL = """
[cable]
length = 30.0
diameter = 0.028
mass_per_length = 0.95
young_modulus = 550e9

[environment]

[winch]
position = [0.0, 0.0, 2.0]

[lower_end]
position = [0.0, -27.711, -9.0]

[simulation]
duration = 2.0
dt = 0.1
"""

# a rigid-body lower end with only its required keys (added mass equal on the horizontal axes,
# so the documented "M = m + m_a of the axis" of the default gains is one number)
BODY = """
[cable]
length = 30.0
diameter = 0.028
mass_per_length = 0.95
young_modulus = 550e9

[environment]

[winch]
position = [0.0, 0.0, 2.0]

[lower_end]
kind = "body"
position = [0.0, -27.711, -9.0]
mass = 100.0
added_mass = [60.0, 60.0, 100.0]
net_buoyancy = 24.684
drag_coefficients = [1.0, 1.1, 1.2]
drag_areas = [0.48, 0.60, 0.80]
max_thrust = [800.0, 400.0, 300.0]
{controller}

[simulation]
duration = 2.0
dt = 0.1
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_doc_states_the_pinned_defaults(doc_defaults):
    """docs/scenarios.md still states every default of DOC_DEFAULTS, and no other key has one."""
    assert doc_defaults == DOC_DEFAULTS
    assert float(DOC_DEFAULTS[("environment", "gravity")]) == G_DOCUMENTED
    # the current's table keys are documented in prose in the same row
    current = DOC.read_text(encoding="utf-8")
    assert "default `[1, 0, 0]`" in current and "`ramp_time` (s, ≥ 0, default 0" in current


def test_minimal_scenario_carries_the_documented_defaults(tmp_path, doc_defaults):
    """A file with only the required keys loads with exactly the documented values."""
    sc = load_scenario(_write(tmp_path, "minimal case", MINIMAL))
    cab, env = sc.cable, sc.environment
    c, e = "cable", "environment"
    E, d = 550e9, 0.028
    nu = number(doc_defaults, c, "poisson_ratio")
    assert cab.poisson_ratio == nu
    assert doc_defaults[(c, "shear_modulus")] == "E/(2(1+ν))"
    assert cab.shear_modulus == pytest.approx(E / (2.0 * (1.0 + nu)), rel=1e-15)
    assert cab.drag_normal == number(doc_defaults, c, "drag_normal")
    assert cab.drag_binormal == cab.drag_normal  # `drag_normal`
    assert cab.drag_tangential == number(doc_defaults, c, "drag_tangential")
    assert cab.tangential_drag_reference == choice(doc_defaults, c, "tangential_drag_reference")
    assert cab.drag_law == choice(doc_defaults, c, "drag_law")
    assert cab.added_mass == number(doc_defaults, c, "added_mass")
    assert cab.EA == pytest.approx(E * math.pi * d**2 / 4.0, rel=1e-15)  # E·A
    assert cab.EI == pytest.approx(E * math.pi * d**4 / 64.0, rel=1e-15)  # E·I
    assert cab.GJ == pytest.approx(E / (2.0 * (1.0 + nu)) * math.pi * d**4 / 32.0, rel=1e-15)  # G·J
    assert env.water_depth == number(doc_defaults, e, "water_depth")
    assert env.water_density == number(doc_defaults, e, "water_density")
    assert env.air_density == number(doc_defaults, e, "air_density")
    assert env.gravity == number(doc_defaults, e, "gravity") == G_DOCUMENTED
    assert env.current.is_still and env.current.ramp_time == 0.0  # none (still water)
    assert sc.winch.payout == choice(doc_defaults, "winch", "payout")
    assert sc.winch.bending == choice(doc_defaults, "winch", "bending")
    assert sc.winch.torsion == choice(doc_defaults, "winch", "torsion")
    low = "lower_end"
    assert sc.lower_end.kind == choice(doc_defaults, low, "kind")
    assert sc.lower_end.bending == choice(doc_defaults, low, "bending")
    assert sc.motion.trajectory.kind == "rest"  # { kind = "rest" }
    assert sc.motion.roll.rate == number(doc_defaults, low, "roll_rate")
    assert sc.motion.roll.start == number(doc_defaults, low, "roll_start")
    assert math.isinf(sc.motion.roll.max_angle)  # unlimited
    sim = sc.simulation
    assert sim.segments == int(doc_defaults[("simulation", "segments")])
    assert sim.output_points == int(doc_defaults[("simulation", "output_points")])
    assert sim.output_interval == sim.dt  # `dt`
    assert sim.prerun == number(doc_defaults, "simulation", "prerun")
    assert sc.name == "minimal_case"  # the file's stem, unsafe characters → _
    assert sc.description == ""
    assert sc.methods == {}
    # the one load record every method's kernels read carries the same values
    lp = load_params(sc)
    assert lp.gravity == G_DOCUMENTED
    assert lp.water_density == env.water_density and lp.air_density == env.air_density
    assert lp.added_mass_coefficient == cab.added_mass
    assert lp.drag_normal == cab.drag_normal and lp.drag_binormal == cab.drag_normal
    assert lp.drag_tangential_length == pytest.approx(cab.drag_tangential * math.pi * d, rel=1e-15)  # "pi_d"
    assert lp.axial_stiffness == cab.EA and lp.bending_stiffness == cab.EI and lp.torsional_stiffness == cab.GJ


def test_current_table_defaults(tmp_path):
    """`current = { speed = … }`: direction [1, 0, 0] and ramp_time 0, as the [environment] row says."""
    text = MINIMAL.replace("[environment]\n", "[environment]\ncurrent = { speed = 0.2 }\n")
    env = load_scenario(_write(tmp_path, "current", text)).environment
    assert np.array_equal(env.current.velocity, [0.2, 0.0, 0.0])
    assert env.current.ramp_time == 0.0


def test_body_defaults(tmp_path, doc_defaults):
    """A body with only its required keys: no controller, no size, heading away from the winch; a
    track controller with only kind and depth: bandwidth 0.5, the gains of the documented formulas,
    sample_time = [simulation] dt."""
    sc = load_scenario(_write(tmp_path, "body", BODY.format(controller="")))
    body = sc.lower_end.body
    assert body is not None
    assert body.controller.kind == "none"  # { kind = "none" }
    assert body.size is None and V.body_params(sc).half_height == 0.0  # none: a sharp waterline
    away = np.asarray(sc.lower_end.position) - np.asarray(sc.winch.position)
    assert body.heading == pytest.approx(math.atan2(away[1], away[0]), abs=1e-15)  # rest track: away from the winch

    text = BODY.format(controller='[lower_end.controller]\nkind = "track"\ndepth = "hold"\n')
    sc = load_scenario(_write(tmp_path, "track", text))
    b = V.body_params(sc)
    w = number(doc_defaults, "lower_end.controller", "bandwidth")
    assert sc.lower_end.body.controller.bandwidth == w
    assert sc.lower_end.body.controller.sample_time == sc.simulation.dt  # `[simulation] dt`
    M, Mz = 100.0 + 60.0, 100.0 + 100.0  # m + m_a of the axis
    assert b.speed_kp == pytest.approx(3 * w * M, rel=1e-14)
    assert b.speed_ki == pytest.approx(3 * w**2 * M, rel=1e-14)
    assert b.position_ki == pytest.approx(w**3 * M, rel=1e-14)
    assert b.depth_kp == pytest.approx(3 * w**2 * Mz, rel=1e-14)
    assert b.depth_ki == pytest.approx(w**3 * Mz, rel=1e-14)
    assert b.depth_kd == pytest.approx(3 * w * Mz, rel=1e-14)


@pytest.mark.parametrize("key", ["length", "diameter", "mass_per_length", "young_modulus"])
def test_documented_required_keys_are_required(tmp_path, doc_defaults, key):
    """A key documented as required has no default: the loader names it when it is missing."""
    assert doc_defaults[("cable", key)] == "required"
    text = "\n".join(ln for ln in MINIMAL.splitlines() if not ln.startswith(f"{key} ="))
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, f"no_{key}", text))
    assert f"[cable] {key}" in str(info.value) and "required" in str(info.value)


# a flexible catenary in air (catenary_air's geometry) with every [environment] key omitted
CATENARY_DEFAULT_ENVIRONMENT = """
[cable]
length = 30.0
diameter = 0.028
mass_per_length = 0.95
young_modulus = 550e9
axial_stiffness = 1.0e5
bending_stiffness = 0.0
torsional_stiffness = 0.0

[environment]

[winch]
position = [0.0, 0.0, 12.0]
payout = "fixed"
bending = "pinned"
torsion = "swivel"

[lower_end]
position = [0.0, -20.0, 12.0]

[simulation]
duration = 0.0
dt = 0.1
"""


def test_default_gravity_sets_the_static_tension(tmp_path, doc_defaults):
    """A file without gravity hangs with g = 9.81: its static end tensions are the elastic catenary's
    with W = (m − ρ_a π d²/4) g, ρ_a = 1.205 and g = 9.81 from the doc (not from the loader)."""
    sc = load_scenario(_write(tmp_path, "catenary_default_environment", CATENARY_DEFAULT_ENVIRONMENT))
    g = G_DOCUMENTED
    rho_a = number(doc_defaults, "environment", "air_density")
    W = (0.95 - rho_a * math.pi * 0.028**2 / 4.0) * g
    cat = elastic_catenary(30.0, 20.0, 0.0, W, 1.0e5)
    st = static_state(sc)
    T = np.linalg.norm(st.force[[0, -1]], axis=1)
    assert np.all(np.abs(T / np.array(cat.end_tensions) - 1.0) < TOL_STATIC_TENSION), (T, cat.end_tensions)
    # the check resolves the default: 0.01 m/s² less gravity would move the tension by ~1e-3
    lower = elastic_catenary(30.0, 20.0, 0.0, W * (g - 0.01) / g, 1.0e5)
    assert np.all(np.abs(np.array(lower.end_tensions) / np.array(cat.end_tensions) - 1.0) > 100 * TOL_STATIC_TENSION)
