"""The shared static state against closed forms (physics.md §6.1, §6.5) and the paper's initial state (§7.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tetherlab import reference as R
from tetherlab.statics import static_state

CATENARY_REL = 1e-3  # issue #2: catenary in air within 0.1 %
TWO_MEDIA_REL = 5e-3  # two-media catenary within 0.5 %
CURRENT_REL = 5e-3  # two-point cable in a current within 0.5 %
PAPER_REL = 5e-3  # §7.1 initial state within 0.5 %
PINNED_MOMENT_TOL = 1e-6  # N·m at a pinned end
SYMMETRY_REL = 1e-6  # swapped supports: same tensions to solver tolerance
END_POSITION_TOL = 1e-7  # m


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def horizontal_tension(st) -> np.ndarray:
    return np.hypot(st.force[:, 0], st.force[:, 1])


def test_catenary_air_against_irvine(load_named):
    sc = load_named("catenary_air")
    st = static_state(sc)
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "catenary"
    H = horizontal_tension(st)
    assert np.max(np.abs(H / ref.scalars["H"] - 1.0)) < CATENARY_REL
    T = st.tension
    assert rel(T[0], ref.scalars["tension_lower"]) < CATENARY_REL
    assert rel(T[-1], ref.scalars["tension_upper"]) < CATENARY_REL
    z_mid = np.interp(0.5 * st.length, st.s, st.position[:, 2])
    sag = sc.winch.position[2] - z_mid
    assert rel(sag, ref.scalars["sag"]) < CATENARY_REL
    # the whole shape, not just the mid-point
    assert np.max(np.linalg.norm(st.position - ref.position(st.s), axis=1)) < CATENARY_REL * st.length
    assert st.wet_length == 0.0 and math.isnan(st.entry_angle)


def test_catenary_two_media_against_closed_form(load_named):
    sc = load_named("catenary_two_media")
    st = static_state(sc)
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "two_media_catenary"
    assert rel(st.wet_length, ref.scalars["s_P"]) < TWO_MEDIA_REL
    assert np.max(np.abs(horizontal_tension(st) / ref.scalars["H"] - 1.0)) < TWO_MEDIA_REL
    assert rel(st.force[0, 2], ref.scalars["V_A"]) < TWO_MEDIA_REL
    assert np.max(np.abs(st.tension / ref.tension(st.s) - 1.0)) < TWO_MEDIA_REL
    assert np.max(np.linalg.norm(st.position - ref.position(st.s), axis=1)) < TWO_MEDIA_REL * st.length
    # the tension gradient jumps at the waterline from W_w to W_a (tension grows upward)
    kP = int(np.searchsorted(st.s, st.wet_length))
    dT = np.diff(st.tension) / np.diff(st.s)
    assert np.mean(dT[kP + 2:]) > np.mean(dT[: kP - 2])


def test_two_point_current_static(load_named):
    sc = load_named("current_two_point")
    st = static_state(sc)
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "two_point_current"
    assert np.max(np.abs(st.tension / ref.scalars["tension"] - 1.0)) < CURRENT_REL
    assert rel(float(np.max(st.position[:, 0])), ref.scalars["max_deflection"]) < CURRENT_REL
    psi0 = math.acos(abs(st.tangent[0, 0]))  # angle between the end tangent and the flow (+x)
    assert abs(math.degrees(psi0) - math.degrees(ref.scalars["end_angle"])) < 0.2


def test_paper_initial_state(load_named):
    sc = load_named("paper_acceleration")
    st = static_state(sc)
    L = st.loads()
    ref = R.DA9_INITIAL_STATE
    assert rel(L["tension"][0], ref["tension_lower_N"]) < PAPER_REL
    assert rel(L["tension"][-1], ref["tension_upper_N"]) < PAPER_REL
    assert rel(L["shear_normal"][0], ref["shear_normal_lower_N"]) < PAPER_REL
    assert rel(L["shear_normal"][-1], ref["shear_normal_upper_N"]) < PAPER_REL
    phi = np.degrees(np.arcsin(st.tangent[[0, -1], 2]))
    assert rel(phi[0], ref["elevation_lower_deg"]) < PAPER_REL
    assert rel(phi[1], ref["elevation_upper_deg"]) < PAPER_REL
    assert rel(st.wet_length, ref["wet_length_m"]) < PAPER_REL
    assert rel(st.length - st.wet_length, ref["dry_length_m"]) < PAPER_REL
    assert abs(math.degrees(st.entry_angle) - ref["entry_angle_deg"]) < 0.05
    # pinned–pinned: no bending moment at either end
    assert abs(L["moment_binormal"][0]) < PINNED_MOMENT_TOL and abs(L["moment_binormal"][-1]) < PINNED_MOMENT_TOL
    # the paper case B starts from the same state (its pre-run starts at rest)
    stb = static_state(load_named("paper_compound"))
    assert rel(stb.tension[0], st.tension[0]) < 1e-9 and rel(stb.tension[-1], st.tension[-1]) < 1e-9


@pytest.mark.parametrize("raise_winch", [0.0, 4.0])
def test_swapped_supports_mirror(load_named, raise_winch):
    sc = load_named("catenary_air")
    a = np.array(sc.motion.vehicle_position(sc.t_start), dtype=float)
    b = np.array(sc.winch.position, dtype=float) + np.array([0.0, 0.0, raise_winch])
    one = sc.override({"winch": {"position": b.tolist()}, "lower_end": {"position": a.tolist()}})
    two = sc.override({"winch": {"position": a.tolist()}, "lower_end": {"position": b.tolist()}})
    s1, s2 = static_state(one), static_state(two)
    s = np.linspace(0.0, one.cable.length, 31)
    T1 = np.interp(s, s1.s, s1.tension)
    T2 = np.interp(one.cable.length - s, s2.s, s2.tension)
    assert np.max(np.abs(T1 / T2 - 1.0)) < SYMMETRY_REL * 100  # linear interpolation on 401 samples
    assert rel(s1.tension[0], s2.tension[-1]) < SYMMETRY_REL
    assert rel(s1.tension[-1], s2.tension[0]) < SYMMETRY_REL
    # mirrored shape: the same curve run backwards
    p1 = np.stack([np.interp(s, s1.s, s1.position[:, k]) for k in range(3)], axis=1)
    p2 = np.stack([np.interp(one.cable.length - s, s2.s, s2.position[:, k]) for k in range(3)], axis=1)
    assert np.max(np.linalg.norm(p1 - p2, axis=1)) < 1e-4


def test_flexible_tether_statics(load_named):
    sc = load_named("flexible_tether")
    st = static_state(sc)
    L = st.loads()
    assert np.linalg.norm(st.position[0] - sc.motion.vehicle_position(sc.t_start)) < END_POSITION_TOL
    assert np.linalg.norm(st.position[-1] - sc.winch.position) < END_POSITION_TOL
    assert np.all(L["tension"] > 0.0)
    assert abs(L["moment_binormal"][0]) < PINNED_MOMENT_TOL and abs(L["moment_binormal"][-1]) < PINNED_MOMENT_TOL
    assert 0.0 < st.wet_length < st.length and np.isfinite(st.entry_angle)
    # tension grows upward by the net weight carried: T(ℓ) − T(0) ≈ W_w Δz_wet + W_a Δz_dry
    # (exact for a flexible cable; with EI the shear makes a small difference)
    W_w = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    W_a = sc.cable.net_weight(sc.environment.air_density, sc.environment.gravity)
    dT = W_w * (0.0 - st.position[0, 2]) + W_a * st.position[-1, 2]
    assert rel(L["tension"][-1] - L["tension"][0], dT) < 1e-3
    # the flexible limit of the same cable is a two-media catenary close by (EI is small)
    flex = sc.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0},
                        "lower_end": {"motion": {"kind": "rest"}}, "winch": {"payout": "fixed"}})
    ref = R.reference_for(flex)
    assert ref is not None and ref.case == "two_media_catenary" and ref.scalars["H"] > 0.0
    st_flex = static_state(flex)
    assert np.max(np.abs(st_flex.tension / ref.tension(st_flex.s) - 1.0)) < TWO_MEDIA_REL
    # EI = 240 N·m² over a 17 m bending length: the flexible limit differs by ~10 %, not more
    assert rel(L["tension"][-1], ref.scalars["tension_upper"]) < 0.2


def test_free_hanging_still_water(load_named):
    sc = load_named("tank_pinned")
    st = static_state(sc)
    W = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    assert np.max(np.abs(st.tension - W * st.s)) < 1e-9
    assert rel(st.tension[-1], 8.107) < 1e-3  # §6.6 still-water row


def test_two_media_with_the_lower_end_in_air(load_named):
    # the supports of catenary_two_media swapped: the lower end in air, the winch under water
    sc = load_named("catenary_two_media")
    a = np.array(sc.motion.vehicle_position(sc.t_start), dtype=float)
    b = np.array(sc.winch.position, dtype=float)
    sw = sc.override({"winch": {"position": a.tolist()}, "lower_end": {"position": b.tolist()}})
    ref = R.reference_for(sw)
    assert ref is not None and ref.case == "two_media_catenary"
    st = static_state(sw)
    assert np.max(np.abs(st.tension / ref.tension(st.s) - 1.0)) < TWO_MEDIA_REL
    assert np.max(np.linalg.norm(st.position - ref.position(st.s), axis=1)) < TWO_MEDIA_REL * st.length
    # the crossing is the same material point seen from the other end
    orig = R.reference_for(sc)
    assert orig is not None and rel(ref.scalars["s_P"], sc.cable.length - orig.scalars["s_P"]) < 1e-9


def test_two_point_current_with_weight_against_collocation(load_named):
    # §6.5 "with weight": no closed form; the reference is the steady flexible BVP (solve_bvp)
    sc = load_named("current_two_point").override({"cable": {"mass_per_length": 0.95, "drag_tangential": 0.15}})
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "steady_current_bvp"
    st = static_state(sc)
    assert np.max(np.abs(st.tension / ref.tension(st.s) - 1.0)) < CURRENT_REL
    assert np.max(np.linalg.norm(st.position - ref.position(st.s), axis=1)) < CURRENT_REL * st.length
    # weight makes the two end tensions differ by about the cable's wet weight
    W = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    assert ref.scalars["tension_upper"] - ref.scalars["tension_lower"] > 0.5 * W * sc.cable.length


# ---------------------------------------------------------------------------------------
# issue #11: a light, slack, bending-dominated tether fully under water (several equilibria)
# ---------------------------------------------------------------------------------------


def _slack_under_water(load_named):
    """flexible_tether (EI = 240 N·m², W_w = 0.31 N/m), 30 m between 1 m and 9 m depth, 15 m apart."""
    sc = load_named("flexible_tether")
    return sc.override({"winch": {"position": [0.0, 0.0, -1.0]},
                        "lower_end": {"position": [0.0, -15.0, -9.0], "motion": {"kind": "rest"}}})


def test_slack_tether_under_water_settles_by_relaxation(load_named):
    sc = _slack_under_water(load_named)
    st = static_state(sc)
    # EI continuation from the flexible catenary folds here: the fallback is used, and says so
    assert st.info["method"].startswith("dynamic relaxation")
    assert any("dynamic relaxation" in w for w in st.info["warnings"])
    # the polished state is the one the damped dynamics settled to (a few cm of discretisation)
    assert st.info["relaxation_gap_m"] < 0.05
    assert np.linalg.norm(st.position[0] - sc.motion.vehicle_position(sc.t_start)) < END_POSITION_TOL
    assert np.linalg.norm(st.position[-1] - sc.winch.position) < END_POSITION_TOL
    L = st.loads()
    assert abs(L["moment_binormal"][0]) < PINNED_MOMENT_TOL and abs(L["moment_binormal"][-1]) < PINNED_MOMENT_TOL
    # global balance, exact for any EI: F(ℓ) − F(0) = W_w ℓ ẑ (fully wet, no current)
    W_w = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    dF = st.force[-1] - st.force[0]
    assert abs(dF[0]) < 1e-6 and abs(dF[1]) < 1e-6 and rel(dF[2], W_w * st.length) < 1e-6
    assert np.all(st.position[:, 2] < 0.0) and st.wet_length == pytest.approx(st.length)
    # bending carries this shape: part of the cable is in compression
    assert np.min(L["tension"]) < 0.0 < np.max(L["tension"])


@pytest.mark.slow
def test_slack_tether_relaxation_equals_fine_continuation(load_named):
    from tetherlab import statics

    sc = _slack_under_water(load_named)
    st = static_state(sc)
    flex = static_state(sc.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0}}))
    stages = statics._continuation_stages(float(np.max(np.linalg.norm(flex.force, axis=1))), st.length,
                                          sc.cable.EI, per_decade=12)
    guess = statics._flexible_guess(flex.s, np.hstack([flex.position, flex.force]))
    s, y, _, _ = statics._collocation(statics._StaticProblem(sc), guess, [], (flex.position[0], flex.position[-1],
                                      st.length), sc.name, stages, 401, max_nodes=50000)
    T = np.sum(y[:, 3:6] * y[:, 6:9], axis=1)
    assert np.max(np.abs(np.interp(st.s, s, T) - st.tension)) < 1e-6 * np.max(np.abs(st.tension))


def test_no_static_state_is_a_clear_error(load_named, monkeypatch):
    from tetherlab import _statics_relax, statics

    sc = _slack_under_water(load_named).override({"cable": {"bending_stiffness": 241.0}})  # not cached

    def stuck(x0, ell, *a, **k):
        return _statics_relax.Relaxed(np.linspace(0, ell, x0.shape[0]), x0, 7, 0.5, False)

    monkeypatch.setattr(_statics_relax, "relax", stuck)
    with pytest.raises(statics.StaticsError, match=r"flexible_tether: no static state: .*collocation failed.*"
                                                   r"dynamic relaxation fallback stopped at its cap of 7 iterations"):
        static_state(sc)


def test_relaxation_of_a_flexible_cable_is_the_catenary(load_named):
    # an independent path to the same equilibrium: damped dynamics of 60 segments vs shooting
    from tetherlab._statics_relax import relax
    from tetherlab.loads import load_params

    sc = load_named("catenary_air")
    st = static_state(sc)
    s = np.linspace(0.0, st.length, 61)
    a, b = st.position[0], st.position[-1]
    x0 = a + np.outer(s / st.length, b - a)
    x0[:, 2] -= 0.3 * st.length * (s / st.length) * (1 - s / st.length)  # a sagging start
    r = relax(x0, st.length, load_params(sc), sc.t_start, include_drag=False, axial_stiffness=sc.cable.EA)
    assert r.converged
    exact = np.stack([np.interp(s, st.s, st.position[:, k]) for k in range(3)], axis=1)
    assert np.max(np.linalg.norm(r.position - exact, axis=1)) < 2e-3 * st.length
