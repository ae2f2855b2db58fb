"""Cross-method agreement on the shipped scenarios, at tolerances near what the methods reach.

Every method runs the shipped scenario files (``comparisons/scenarios``, shortened), and its
end tensions over the run are compared with the converged reference: the closed form where
``reference.reference_for`` has one, else M1 (shooting). The score of one end is

    e = RMS over the outputs of (T_method − T_ref) / max |T_ref|,

and the larger of the two ends is held to a named tolerance per scenario and method, about
2–3× the measured value given beside it (issue #18 item 7: the methods agree to 0.01–2.6 %).
Three cases are built to be sensitive to one physical input each, and assert that they are:

* a taut submerged line (``catenary_submerged`` shortened by 5e-4 of its chord): its tension is
  set by the stretch, so a 3 % error in EA moves it by 1.7 %;
* ``catenary_air`` written without ``gravity``: the loader's documented default g = 9.81 m/s²
  enters, and the closed form is evaluated with g = 9.81 written here (tension ∝ g: 9.80 moves
  it by 0.1 %, more than twice every method's tolerance);
* the taut line plucked at its lower end with drag off: it rings in its first mode, whose
  frequency depends on the added mass and whose amplitude on the numerical damping (M3's
  centred box scheme, θ_t = 0.5, has none; θ_t = 0.51 loses 2 % in three periods).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import scenario_path
from test_added_mass import mode_one, pluck_table, ring_frequency_and_decay
from tetherlab.reference import elastic_catenary, reference_for
from tetherlab.scenario import MAX_START_STRAIN, Scenario, load_scenario
from tetherlab.solvers import METHODS, run

ALL_METHODS = tuple(METHODS)
OTHERS = tuple(m for m in ALL_METHODS if m != "shooting")

#: g in m/s², as docs/scenarios.md documents the default; the closed forms here use this literal
G_DOCUMENTED = 9.81

#: closed-form static cases (0.5 s at rest): e against the closed form, per method. Measured
#: (the larger end): catenary_two_media M1 3.8e-6, M2 1.1e-4, M3 2.8e-4, M4 3.7e-4;
#: catenary_submerged M1 1.9e-6, M2 9.6e-5, M3 6.3e-4, M4 2.6e-4; current_two_point M1 1.2e-5,
#: M2 2.1e-4, M3 2.9e-4, M4 5.1e-4
TOL_STATIC = {
    "catenary_two_media": {"shooting": 1e-5, "lumped": 3e-4, "boxfd": 7e-4, "mujoco": 1e-3},
    "catenary_submerged": {"shooting": 5e-6, "lumped": 2.5e-4, "boxfd": 1.5e-3, "mujoco": 7e-4},
    "current_two_point": {"shooting": 3e-5, "lumped": 5e-4, "boxfd": 7e-4, "mujoco": 1.2e-3},
}

#: the taut line: pre-strain of the chord (below the loader's 1e-3 limit), and e against the
#: elastic catenary. Measured: M1 1.9e-6, M2 1.3e-4, M3 1.3e-4; M4 2.8e-2 (the compliance of
#: MuJoCo's edge equality adds length, and on a taut line the stretch is the tension: M4 starts
#: 2.9 % low and recovers to 1.6 % low within 2 s through its filtered rest lengths)
TAUT_STRAIN = 5e-4
TOL_TAUT = {"shooting": 5e-6, "lumped": 4e-4, "boxfd": 4e-4, "mujoco": 6e-2}
#: the relative error in EA the taut case must resolve (issue #18 item 7 (c)): the closed form
#: moves by more than BITE tolerances of M1, M2 and M3 when EA is 3 % off. BITE = 2: a shift of
#: two tolerances takes a method whose own error is within its tolerance (of either sign) out of it
EA_ERROR = 0.03
BITE = 2.0

#: catenary_air with the default gravity: e against the closed form with G_DOCUMENTED. Measured:
#: M1 5.8e-7, M2 2.5e-5, M3 2.4e-4, M4 6.7e-5 (all low; g = 9.80 instead moves the closed form
#: by −1.02e-3, so M3's tolerance is capped at half of that)
TOL_GRAVITY = {"shooting": 2e-6, "lumped": 7e-5, "boxfd": 4.5e-4, "mujoco": 1.5e-4}
G_ERROR = 0.01  # m/s²: the default must be right to better than this

#: flexible_tether (case A's manoeuvre with the flexible tether), 20 s, against M1. Measured:
#: M2 2.8e-3, M3 1.1e-3, M4 1.2e-2 (the winch end; 3.0e-3 at the vehicle)
FLEXIBLE_DURATION = 20.0
TOL_FLEXIBLE = {"lumped": 7e-3, "boxfd": 3e-3, "mujoco": 2.5e-2}
#: tank_pinned (current ramp on a free-hanging section), 15 s, against M1 at the upper end (the
#: free end carries no tension). Measured: M3 1.3e-5, M4 4.4e-4. M2 is left out: the paper's EA
#: on 0.1 m segments needs 10 s of RK4 here (tests/test_lumped.py checks it against §6.6)
TANK_DURATION = 15.0
TOL_TANK = {"boxfd": 5e-5, "mujoco": 1.2e-3}

#: the plucked taut line: excursion (m, small enough that it changes T by < 1e-4), its duration
#: in first-mode periods, periods rung after it, output steps per period; M1, the reference,
#: runs at half the output step (its BDF2 phase error −0.2 % and damping 0.08 % per period)
PLUCK_AMPLITUDE = 5e-3
PLUCK_PERIODS = 2.0 / 3.0
RING_PERIODS = 4.0
RING_STEPS_PER_PERIOD = 40
RING_M1_REFINEMENT = 2
#: against M1: relative difference of the first mode's frequency, difference of its amplitude ratio
#: (last over first period), and e of the end tensions. Measured: M2 +1.7e-3, +4.5e-4, 1.3e-4;
#: M3 +4.3e-4, +9.3e-4, 1.3e-4 (with θ_t = 0.51: +4.3e-4, −1.9e-2, 1.3e-4); M4 −4.5e-3, −5.6e-4,
#: 1.45e-2 (M4's taut-line deficit, above). M1 itself at the output step: −5.9e-3, −1.2e-2.
TOL_RING_FREQUENCY = {"lumped": 4e-3, "boxfd": 1.2e-3, "mujoco": 1e-2}
TOL_RING_AMPLITUDE = {"lumped": 1.2e-3, "boxfd": 2.5e-3, "mujoco": 1.5e-3}
TOL_RING_TENSION = {"lumped": 4e-4, "boxfd": 4e-4, "mujoco": 3.5e-2}


def end_tension_score(tension: np.ndarray, reference: np.ndarray) -> float:
    """max over the two ends of RMS_t (T − T_ref) / max_t |T_ref|; both (nt, 2) or (nt, ns)."""
    out = []
    for k in (0, -1):
        d = tension[:, k] - reference[:, k]
        out.append(float(np.sqrt(np.mean(d**2)) / np.max(np.abs(reference[:, k]))))
    return max(out)


def _closed_form_ends(sc: Scenario, nt: int) -> np.ndarray:
    ref = reference_for(sc)
    assert ref is not None
    T = ref.tension(np.array([0.0, ref.length]))
    return np.tile(T, (nt, 1))


def _load(name: str, overrides: dict) -> Scenario:
    return load_scenario(scenario_path(name)).override(overrides)


# ---------------------------------------------------------------------------------------
# static closed forms
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ALL_METHODS)
@pytest.mark.parametrize("name", sorted(TOL_STATIC))
def test_static_case_against_closed_form(name, method):
    """Shipped static cases over 0.5 s at rest: end tensions within the method's tolerance of the closed form."""
    sc = _load(name, {"simulation": {"duration": 0.5, "output_interval": 0.1}})
    res = run(sc, method)
    e = end_tension_score(res.tension[:, [0, -1]], _closed_form_ends(sc, res.time.size))
    assert e < TOL_STATIC[name][method], f"{name}, {method}: e = {e:.3e}"


def _taut(ea_factor: float = 1.0) -> Scenario:
    base = load_scenario(scenario_path("catenary_submerged"))
    chord = float(np.linalg.norm(base.winch.position - base.lower_end.position))
    over = {"cable": {"length": chord / (1.0 + TAUT_STRAIN), "axial_stiffness": ea_factor * base.cable.EA},
            "simulation": {"duration": 0.5}}
    return base.override(over)


def test_taut_case_resolves_a_three_percent_ea_error():
    """The taut line's closed form moves by more than BITE tolerances of M1–M3 when EA is 3 % off."""
    assert TAUT_STRAIN < MAX_START_STRAIN
    T = _closed_form_ends(_taut(), 1)[0]
    T3 = _closed_form_ends(_taut(1.0 + EA_ERROR), 1)[0]
    shift = float(np.min(np.abs(T3 / T - 1.0)))
    assert shift > BITE * max(TOL_TAUT[m] for m in ("shooting", "lumped", "boxfd")), shift
    assert 0.5 * EA_ERROR < shift < EA_ERROR  # set mostly by the stretch (sag relieves the rest)


@pytest.mark.parametrize("method", ALL_METHODS)
def test_taut_line_against_closed_form(method):
    """catenary_submerged pulled taut (ℓ = chord/(1 + 5e-4), T ≈ 780 N): the elastic catenary, at rest."""
    sc = _taut()
    res = run(sc, method)
    e = end_tension_score(res.tension[:, [0, -1]], _closed_form_ends(sc, res.time.size))
    assert e < TOL_TAUT[method], f"{method}: e = {e:.3e}"


# ---------------------------------------------------------------------------------------
# the documented default gravity in a heavy hanging line
# ---------------------------------------------------------------------------------------


def _without_gravity(directory: Path) -> Scenario:
    """catenary_air, the same file without its ``gravity`` line (the loader's default applies)."""
    text = scenario_path("catenary_air").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if not ln.strip().startswith("gravity")]
    assert len(lines) == len(text.splitlines()) - 1, "catenary_air.toml should state gravity once"
    path = Path(directory) / "catenary_air_default_gravity.toml"
    path.write_text("\n".join(lines).replace('name = "catenary_air"', 'name = "catenary_air_default_gravity"') + "\n",
                    encoding="utf-8")
    return load_scenario(path).override({"simulation": {"duration": 0.5, "output_interval": 0.1}})


def _air_catenary(sc: Scenario, g: float):
    """The elastic catenary of catenary_air with W = (m − ρ_a π d²/4) g, g given here."""
    cab = sc.cable
    W = (cab.mass_per_length - sc.environment.air_density * math.pi * cab.diameter**2 / 4.0) * g
    a = np.asarray(sc.lower_end.position, dtype=float)
    b = np.asarray(sc.winch.position, dtype=float)
    span = float(np.hypot(*(b - a)[:2]))
    return elastic_catenary(cab.length, span, float(b[2] - a[2]), W, cab.EA)


@pytest.fixture(scope="module")
def default_gravity_case(tmp_path_factory):
    return _without_gravity(tmp_path_factory.mktemp("default_gravity"))


def test_gravity_case_resolves_a_centimetre_per_second_squared(default_gravity_case):
    """The heavy hanging line's tension ∝ g: 0.01 m/s² moves it by more than BITE tolerances of every method."""
    sc = default_gravity_case
    T = np.array(_air_catenary(sc, G_DOCUMENTED).end_tensions)
    T1 = np.array(_air_catenary(sc, G_DOCUMENTED - G_ERROR).end_tensions)
    shift = float(np.min(np.abs(T1 / T - 1.0)))
    assert shift > BITE * max(TOL_GRAVITY.values()), shift
    assert abs(shift / (G_ERROR / G_DOCUMENTED) - 1.0) < 0.05  # nearly proportional (EA = 1e5 N)


@pytest.mark.parametrize("method", ALL_METHODS)
def test_default_gravity_catenary(method, default_gravity_case):
    """catenary_air without a gravity key: end tensions match the closed form with g = 9.81 written here."""
    sc = default_gravity_case
    res = run(sc, method)
    T = np.tile(_air_catenary(sc, G_DOCUMENTED).end_tensions, (res.time.size, 1))
    e = end_tension_score(res.tension[:, [0, -1]], T)
    assert e < TOL_GRAVITY[method], f"{method}: e = {e:.3e}"


# ---------------------------------------------------------------------------------------
# dynamic shipped cases against M1
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def m1_runs():
    """M1's Result per (scenario name, duration), run once."""
    cache: dict[tuple[str, float], tuple[Scenario, object]] = {}

    def get(name: str, duration: float):
        if (name, duration) not in cache:
            sc = _load(name, {"simulation": {"duration": duration}})
            cache[(name, duration)] = (sc, run(sc, "shooting"))
        return cache[(name, duration)]

    return get


@pytest.mark.parametrize("method", sorted(TOL_FLEXIBLE))
def test_flexible_tether_against_m1(method, m1_runs):
    """flexible_tether (case A's manoeuvre, EI = 240 N·m²), the first 20 s: end tensions against M1."""
    sc, ref = m1_runs("flexible_tether", FLEXIBLE_DURATION)
    res = run(sc, method)
    assert np.allclose(res.time, ref.time)
    assert float(np.max(ref.tension[:, -1]) / ref.tension[0, -1]) > 1.1  # the manoeuvre loads the line
    e = end_tension_score(res.tension, ref.tension)
    assert e < TOL_FLEXIBLE[method], f"{method}: e = {e:.3e}"


@pytest.mark.parametrize("method", sorted(TOL_TANK))
def test_tank_against_m1(method, m1_runs):
    """tank_pinned, the first 15 s of the current ramp: the upper-end tension against M1."""
    sc, ref = m1_runs("tank_pinned", TANK_DURATION)
    res = run(sc, method)
    assert np.allclose(res.time, ref.time)
    d = res.tension[:, -1] - ref.tension[:, -1]
    e = float(np.sqrt(np.mean(d**2)) / np.max(np.abs(ref.tension[:, -1])))
    assert ref.tension[-1, -1] < 0.97 * ref.tension[0, -1]  # the current has changed the tension (§6.6)
    assert e < TOL_TANK[method], f"{method}: e = {e:.3e}"


# ---------------------------------------------------------------------------------------
# the plucked taut line: frequency (added mass), amplitude (numerical damping), tension (EA)
# ---------------------------------------------------------------------------------------

ACROSS = np.array([1.0, 0.0, 0.0])  # the line lies in the y–z plane: the pluck is horizontal, out of plane


def _ring_scenario(refinement: int = 1) -> tuple[Scenario, float]:
    """The taut line with drag off, plucked across at its lower end; returns (scenario, pluck duration)."""
    sc = _taut()
    T = float(np.mean(_closed_form_ends(sc, 1)))
    chord = float(np.linalg.norm(sc.winch.position - sc.lower_end.position))
    f1 = math.sqrt(T / sc.cable.normal_inertia(sc.environment.water_density)) / (2.0 * chord)  # sets the time grid only
    dt_out = 1.0 / (f1 * RING_STEPS_PER_PERIOD)
    pluck = PLUCK_PERIODS / f1
    duration = math.ceil((pluck + RING_PERIODS / f1) / dt_out) * dt_out
    start = tuple(float(v) for v in sc.lower_end.position)
    motion = pluck_table(PLUCK_AMPLITUDE, pluck, duration, start, tuple(ACROSS))
    over = {"cable": {"drag_normal": 0.0, "drag_binormal": 0.0, "drag_tangential": 0.0},
            "lower_end": {"motion": motion},
            "simulation": {"duration": duration, "dt": dt_out / refinement, "output_interval": dt_out}}
    return sc.override(over), pluck


@pytest.fixture(scope="module")
def ring_reference():
    """M1 on the plucked line at half the output step: (pluck duration, Result, frequency, amplitude ratio)."""
    sc, pluck = _ring_scenario(RING_M1_REFINEMENT)
    res = run(sc, "shooting")
    f, decay, periods = ring_frequency_and_decay(res.time, mode_one(res, ACROSS), pluck)
    assert periods >= 3
    return pluck, res, f, decay


@pytest.mark.parametrize("method", OTHERS)
def test_ringing_taut_line_against_m1(method, ring_reference):
    """The plucked taut line rings at M1's frequency, keeps M1's amplitude and carries M1's tension."""
    pluck, ref, f_ref, decay_ref = ring_reference
    sc, _ = _ring_scenario()
    res = run(sc, method)
    assert np.allclose(res.time, ref.time)
    f, decay, _ = ring_frequency_and_decay(res.time, mode_one(res, ACROSS), pluck)
    assert abs(f / f_ref - 1.0) < TOL_RING_FREQUENCY[method], f"{method}: f1 {f:.6f} Hz, M1 {f_ref:.6f} Hz"
    assert abs(decay - decay_ref) < TOL_RING_AMPLITUDE[method], f"{method}: amplitude ratio {decay:.5f}, M1 {decay_ref:.5f}"
    e = end_tension_score(res.tension, ref.tension)
    assert e < TOL_RING_TENSION[method], f"{method}: e = {e:.3e}"
