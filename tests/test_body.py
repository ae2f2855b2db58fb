"""The vehicle as a body in all four methods (issue #12, item 5): closed forms first, then cross-method.

Every method solves the same scenario files (``body_cases``): a body held off by a constant
thrust on a flexible elastic catenary (the closed form ``reference.held_body_catenary``), a
neutrally buoyant body at the end of a straight hanging line (no drift), the shipped
``vehicle_drop`` (terminal velocity from the tether's measured pull; the body's momentum
balance), and the paper's case A with a free-depth and a depth-holding body (cross-method,
against M1, on a shortened run).
"""

from __future__ import annotations

import numpy as np
import pytest

import body_cases as bc
from conftest import scenario_path
from tetherlab.scenario import load_scenario
from tetherlab.solvers import METHODS, method_spec, run

ALL_METHODS = tuple(METHODS)


def test_every_method_supports_a_body():
    """The issue asks for all four: a method without body support fails here, not silently later."""
    assert [m for m in ALL_METHODS if not method_spec(m).supports_body] == []


# ---------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("body_cases")


@pytest.mark.parametrize("method", ALL_METHODS)
def test_held_body_reaches_the_elastic_catenary(method, case_dir):
    """Released 0.42 m from its equilibrium, the held body settles on the closed form.

    A body of net weight W_b = 20 N held off by a constant horizontal thrust F_h = 100 N on
    30 m of flexible cable (EA = 1e6 N): end position within 0.5 % of ℓ and both end tensions
    within 0.5 % of √(F_h² + W_b²) and √(F_h² + (W_b + W ℓ)²).
    """
    sc = load_scenario(bc.held_body_scenario(case_dir / method))
    result = run(sc, method)
    errors = bc.held_body_errors(result)
    moved = float(np.linalg.norm(result.vehicle_position[-1] - result.vehicle_position[0]))
    assert moved > 0.3, f"{method}: the body moved {moved:.3f} m from its release point (a pinned end?)"
    assert errors["position"] < bc.LIMITS["held_position"], errors
    assert errors["tension_vehicle"] < bc.LIMITS["held_tension"], errors
    assert errors["tension_winch"] < bc.LIMITS["held_tension"], errors


@pytest.mark.parametrize("method", ALL_METHODS)
def test_neutral_body_does_not_drift(method, case_dir):
    """A neutrally buoyant body without thrust at the natural end of a hanging line stays (1 mm in 10 s)."""
    sc = load_scenario(bc.neutral_body_scenario(case_dir / method))
    result = run(sc, method)
    assert float(np.max(np.abs(result.tether_force_on_vehicle[0]))) < 1e-3  # the static pull is zero
    assert bc.neutral_drift(result) < bc.LIMITS["neutral_drift"]


@pytest.mark.parametrize("method", ALL_METHODS)
def test_drop_terminal_velocity(method):
    """vehicle_drop, once steady (the last 2 s of 15): W_net − F_up = ½ ρ C_z A_z v² within 1 %."""
    sc = load_scenario(scenario_path("vehicle_drop"))
    result = run(sc, method)
    assert bc.terminal_velocity_error(result, sc) < bc.LIMITS["terminal"]
    accel = np.diff(result.vehicle_velocity[-21:, 2]) / np.diff(result.time[-21:])
    assert float(np.max(np.abs(accel))) < 0.02  # steady: |dv/dt| < 0.02 m/s² over the window


@pytest.mark.parametrize("method", ALL_METHODS)
def test_drop_momentum_balance(method, case_dir):
    """M Δv = ∫ (thrust + net weight + drag + tether force) dt within 1e-3 (vehicle_drop, dt = 0.01 s, 0.2–3 s)."""
    sc = load_scenario(bc.drop_scenario(case_dir / method))
    result = run(sc, method)
    assert bc.momentum_balance_error(result, sc) < bc.LIMITS["momentum"]


# ---------------------------------------------------------------------------------------
# cross-method: paper case A with a body (shortened to CROSS_DURATION)
# ---------------------------------------------------------------------------------------

#: the cross-method runs stop here (s): the body is at 0.2 m/s and has risen ≈ 0.2 m (M1);
#: the full 50-s cases are compared in comparisons/ (vehicle_cases.py, vehicle_sensitivity.py)
CROSS_DURATION = 20.0
CROSS_LIMITS = {"depth": 0.02, "tension": 0.05, "thrust": 0.05}  # m, relative, relative (issue #12)


def _shortened(name: str, directory):
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}_{int(CROSS_DURATION)}s.toml"
    path.write_text(f'base = "{scenario_path(name)}"\nname = "{name}_short"\n\n[simulation]\n'
                    f"duration = {CROSS_DURATION}\n", encoding="utf-8")
    return load_scenario(path)


@pytest.fixture(scope="module")
def case_a(case_dir):
    """Per scenario name, the shortened scenario and M1's Result (the reference)."""
    cache: dict[str, tuple] = {}

    def get(name: str):
        if name not in cache:
            sc = _shortened(name, case_dir / "cross")
            cache[name] = (sc, run(sc, "shooting"))
        return cache[name]

    return get


def _at_common_times(result, reference):
    """Indices of the reference's output times in result (both on the scenario's output grid)."""
    idx = np.searchsorted(result.time, reference.time - 1e-9)
    assert np.allclose(result.time[idx], reference.time, atol=1e-9)
    return idx


@pytest.mark.parametrize("method", [m for m in ALL_METHODS if m != "shooting"])
def test_free_depth_against_m1(method, case_a):
    """Free-depth case A: vehicle depth within 2 cm and both end tensions within 5 % of M1 at every output."""
    sc, ref = case_a("paper_acceleration_free_depth")
    res = run(sc, method)
    k = _at_common_times(res, ref)
    depth_error = float(np.max(np.abs(res.vehicle_position[k, 2] - ref.vehicle_position[:, 2])))
    assert ref.vehicle_position[-1, 2] - ref.vehicle_position[0, 2] > 0.1  # M1's body rises
    assert depth_error < CROSS_LIMITS["depth"], depth_error
    for end in (0, -1):
        rel = np.abs(res.tension[k, end] - ref.tension[:, end]) / np.abs(ref.tension[:, end])
        assert float(np.max(rel)) < CROSS_LIMITS["tension"], (end, float(np.max(rel)))


@pytest.mark.parametrize("method", [m for m in ALL_METHODS if m != "shooting"])
def test_depth_hold_thrust_against_m1(method, case_a):
    """Depth-holding case A: the vertical thrust at the end within 5 % of M1's (and the depth held)."""
    sc, ref = case_a("paper_acceleration_depth_hold")
    res = run(sc, method)
    k = _at_common_times(res, ref)
    window = ref.time >= ref.time[-1] - 2.0  # the last 2 s: the thrust is sampled every 0.1 s
    want = float(np.mean(ref.thrust[window, 2]))
    got = float(np.mean(res.thrust[k][window, 2]))
    assert abs(want) > 1.0  # M1 needs a vertical thrust to hold the depth
    assert abs(got - want) < CROSS_LIMITS["thrust"] * abs(want), (got, want)
    assert float(np.max(np.abs(res.vehicle_position[:, 2] - res.vehicle_position[0, 2]))) < 0.05
