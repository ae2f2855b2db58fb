"""The reference solutions reproduce the [checked] numbers of physics.md §6 and apply to the right scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tetherlab import reference as R

# tolerances: relative, on numbers physics.md prints to 4–5 significant digits
REL_PRINTED = 5e-4  # a printed value with 4 significant digits
REL_TIGHT = 1e-6  # values printed with 6+ digits, or identities
ANGLE_TOL_DEG = 0.01
BVP_REL = 1e-6  # collocation against the closed form

# the paper's cable (physics.md §1.4)
D = 0.028
RHO_W = 1006.0
G = 9.81
W_WATER = 3.2427
W_AIR = 9.3122
EI_PAPER = 1.6595e4
GJ_PAPER = 1.0862e4
MU_N_WATER = 1.5694
U_TANK = 0.35


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------------------------------
# §6.1 catenary
# ---------------------------------------------------------------------------------------


def test_elastic_catenary_checked_values():
    cat = R.elastic_catenary(10.0, 8.0, 2.0, W_AIR, 1e5)
    assert rel(cat.H, 33.0559) < 2e-6
    assert rel(cat.V_A, -35.0679) < 2e-6
    x, z = cat.shape(np.array([10.0]))
    assert abs(x[0] - 8.0) < 1e-10 and abs(z[0] - 2.0) < 1e-10


def test_level_catenary_symmetric_and_sag_matches_shape():
    L0, span, EA = 30.0, 20.0, 1e5
    cat = R.elastic_catenary(L0, span, 0.0, W_AIR, EA)
    assert rel(cat.V_A, -W_AIR * L0 / 2) < REL_TIGHT
    # the level-support span equation of §6.1
    span_eq = cat.H * L0 / EA + 2 * cat.H / W_AIR * math.asinh(W_AIR * L0 / (2 * cat.H))
    assert rel(span_eq, span) < REL_TIGHT
    x, z = cat.shape(np.array([L0 / 2]))
    assert abs(x[0] - span / 2) < 1e-9
    assert rel(-z[0], R.level_catenary_sag(L0, cat.H, W_AIR, EA)) < REL_TIGHT
    TA, TB = cat.end_tensions
    assert rel(TA, TB) < REL_TIGHT


def test_two_media_catenary_continuity_and_ends():
    cat = R.two_media_catenary(26.0, 20.0, 10.0, -8.0, W_WATER, W_AIR, 1e5)
    x, z = cat.shape(np.array([cat.s_P, 26.0]))
    assert abs(z[0] - 8.0) < 1e-9  # P on the waterline (A is 8 m deep)
    assert abs(x[1] - 20.0) < 1e-9 and abs(z[1] - 10.0) < 1e-9
    # the tension is continuous through P and its slope jumps with W
    eps = 1e-7
    T = cat.tension(np.array([cat.s_P - eps, cat.s_P + eps]))
    assert abs(T[1] - T[0]) < 1e-4
    # equal weights reduce to the one-medium catenary
    same = R.two_media_catenary(26.0, 20.0, 10.0, -8.0, W_WATER, W_WATER, 1e5)
    one = R.elastic_catenary(26.0, 20.0, 10.0, W_WATER, 1e5)
    assert rel(same.H, one.H) < REL_TIGHT and rel(same.V_A, one.V_A) < REL_TIGHT


def test_inextensible_limit():
    stiff = R.elastic_catenary(30.0, 20.0, 0.0, W_AIR, 1e14)
    inext = R.elastic_catenary(30.0, 20.0, 0.0, W_AIR, math.inf)
    assert rel(stiff.H, inext.H) < 1e-7


# ---------------------------------------------------------------------------------------
# §6.2 cantilever
# ---------------------------------------------------------------------------------------


def test_cantilever_small_deflection_checked():
    c = R.Cantilever(W_WATER, EI_PAPER, 2.5)
    assert rel(c.tip_deflection, 9.541e-4) < REL_PRINTED
    assert rel(c.root_shear, 8.107) < REL_PRINTED
    assert rel(c.root_moment, 10.13) < REL_PRINTED
    assert rel(float(c.deflection(np.array([2.5]))[0]), c.tip_deflection) < REL_TIGHT
    # slope from the deflection curve
    h = 1e-5
    slope = float(np.diff(c.deflection(np.array([2.5 - h, 2.5])))[0] / h)
    assert rel(slope, c.tip_slope) < 1e-4


def test_elastica_checked_and_small_deflection_limit():
    e = R.elastica_cantilever(W_WATER, 5.0, 2.5)
    assert abs(e.tip_x - 1.6305) < 1e-4
    assert abs(e.tip_z - (-1.7587)) < 1e-4
    assert abs(math.degrees(e.tip_angle) - (-60.68)) < ANGLE_TOL_DEG
    stiff = R.elastica_cantilever(W_WATER, EI_PAPER, 2.5)
    small = R.Cantilever(W_WATER, EI_PAPER, 2.5)
    assert rel(-stiff.tip_z, small.tip_deflection) < 1e-3
    assert rel(-stiff.tip_angle, small.tip_slope) < 1e-3


# ---------------------------------------------------------------------------------------
# §6.3 torsion, §6.4 frequencies
# ---------------------------------------------------------------------------------------


def test_uniform_torsion_compound_case():
    mt = R.uniform_torsion(GJ_PAPER, math.pi / 2, np.array([30.0, 35.0, 40.0]))
    assert np.all(np.abs(mt - np.array([569.0, 487.0, 427.0])) < 0.6)
    assert rel(GJ_PAPER * math.pi / 2, 1.7062e4) < REL_PRINTED


def test_natural_frequencies_checked():
    assert rel(float(R.string_frequencies(1, 30.0, 100.0, MU_N_WATER)), 0.1330) < REL_PRINTED
    f = R.beam_string_frequencies(np.arange(1, 4), 30.0, 100.0, EI_PAPER, MU_N_WATER)
    for got, want in zip(f, (0.2234, 0.7656, 1.6638)):
        assert rel(float(got), want) < REL_PRINTED
    assert rel(float(R.axial_frequencies(1, 30.0, 3.387e8, 0.95)), 314.7) < REL_PRINTED
    # EI → 0: the beam-string becomes the string
    assert rel(float(R.beam_string_frequencies(2, 30.0, 100.0, 0.0, MU_N_WATER)),
               float(R.string_frequencies(2, 30.0, 100.0, MU_N_WATER))) < REL_TIGHT


# ---------------------------------------------------------------------------------------
# §6.5 two-point cable in a current
# ---------------------------------------------------------------------------------------


def test_two_point_current_checked():
    q0 = R.normal_drag_intensity(RHO_W, 1.44, D, U_TANK)
    tp = R.two_point_current(12.0, 10.0, q0)
    assert rel(tp.tension, 11.665) < REL_PRINTED
    assert abs(math.degrees(tp.end_angle) - 38.05) < ANGLE_TOL_DEG
    assert rel(tp.max_deflection, 2.923) < REL_PRINTED
    xi, eta = tp.shape(np.array([0.0, 6.0, 12.0]))
    assert np.allclose(eta, [0.0, 5.0, 10.0], atol=1e-10)
    assert abs(xi[1] - tp.max_deflection) < 1e-10


def test_two_point_bvp_matches_closed_form_at_zero_weight():
    q0 = R.normal_drag_intensity(RHO_W, 1.44, D, U_TANK)
    tp = R.two_point_current(12.0, 10.0, q0)
    bvp = R.steady_cable_bvp(np.array([0.0, 0.0, -15.0]), np.array([0.0, 0.0, -5.0]), 12.0, np.zeros(3),
                             np.array([U_TANK, 0.0, 0.0]), density=RHO_W, diameter=D, drag_normal=1.44)
    s = np.linspace(0.0, 12.0, 7)
    assert np.max(np.abs(bvp.tension(s) / tp.tension - 1.0)) < BVP_REL
    xi, _ = tp.shape(s)
    assert np.max(np.abs(bvp.positions(s)[:, 0] - xi)) < 1e-5


def test_steady_bvp_without_current_is_the_catenary():
    cat = R.elastic_catenary(30.0, 20.0, 0.0, W_AIR, 1e5)
    bvp = R.steady_cable_bvp(np.array([0.0, -20.0, 12.0]), np.array([0.0, 0.0, 12.0]), 30.0,
                             np.array([0.0, 0.0, -W_AIR]), np.zeros(3), density=RHO_W, diameter=D,
                             drag_normal=1.44, EA=1e5)
    s = np.linspace(0.0, 30.0, 7)
    assert np.max(np.abs(bvp.tension(s) / cat.tension(s) - 1.0)) < BVP_REL
    _, z = cat.shape(s)
    assert np.max(np.abs(bvp.positions(s)[:, 2] - (12.0 + z))) < 1e-5


def test_two_point_bvp_with_weight_sags_and_deflects_less():
    bvp = R.steady_cable_bvp(np.array([0.0, 0.0, -15.0]), np.array([0.0, 0.0, -5.0]), 12.0,
                             np.array([0.0, 0.0, -W_WATER]), np.array([U_TANK, 0.0, 0.0]),
                             density=RHO_W, diameter=D, drag_normal=1.44)
    mid = bvp.positions(np.array([6.0]))[0]
    assert mid[2] < -10.0  # the weight pulls the midpoint below mid-height
    assert mid[0] < 2.923  # and less of the slack is left for the downstream deflection
    # the upper end carries more than the lower end by about the weight of the cable
    T = bvp.tension(np.array([0.0, 12.0]))
    assert T[1] - T[0] > 0.5 * W_WATER * 12.0


# ---------------------------------------------------------------------------------------
# §6.6 free hanging in a current
# ---------------------------------------------------------------------------------------

S_TABLE = np.array([0.30, 0.85, 1.40, 1.95, 2.50])
T_PI_D = np.array([0.889, 2.520, 4.150, 5.781, 7.411])
T_D = np.array([0.841, 2.382, 3.923, 5.464, 7.005])
T_STILL = np.array([0.973, 2.756, 4.540, 6.323, 8.107])
F_CLAMPED = np.array([1.226, 3.472, 5.719, 7.966, 10.21])
TABLE_ABS = 1.5e-3  # the table prints 3 decimals


def test_terminal_angle_checked():
    q0 = R.normal_drag_intensity(RHO_W, 1.44, D, U_TANK)
    assert abs(q0 / W_WATER - 0.7662) < 1e-4
    beta = R.terminal_angle(W_WATER, q0)
    assert abs(math.degrees(beta) - 32.79) < ANGLE_TOL_DEG
    # the normal balance W sin β = q0 cos² β holds
    assert abs(W_WATER * math.sin(beta) - q0 * math.cos(beta) ** 2) < 1e-12


def test_free_hanging_tension_table():
    q0 = R.normal_drag_intensity(RHO_W, 1.44, D, U_TANK)
    beta = R.terminal_angle(W_WATER, q0)
    kw = dict(density=RHO_W, drag_tangential=0.15, speed=U_TANK)
    assert np.max(np.abs(R.free_hanging_tension(S_TABLE, W_WATER, beta, tangential_length=math.pi * D, **kw) - T_PI_D)) < TABLE_ABS
    assert np.max(np.abs(R.free_hanging_tension(S_TABLE, W_WATER, beta, tangential_length=D, **kw) - T_D)) < TABLE_ABS
    assert np.max(np.abs(R.free_hanging_tension(S_TABLE, W_WATER, 0.0, tangential_length=D, **dict(kw, speed=0.0)) - T_STILL)) < TABLE_ABS
    assert np.max(np.abs(R.clamped_rod_force(S_TABLE, W_WATER, q0) - F_CLAMPED)) < 6e-3
    assert abs(R.clamped_rod_tip_deflection(2.5, q0, EI_PAPER) - 7.3e-4) < 0.05e-4


# ---------------------------------------------------------------------------------------
# reference_for(scenario)
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, case",
    [
        ("catenary_air", "catenary"),
        ("catenary_two_media", "two_media_catenary"),
        ("current_two_point", "two_point_current"),
        ("tank_pinned", "free_hanging_current"),
        ("tank_clamped", "clamped_rod_current"),
    ],
)
def test_reference_for_recognises_the_cases(load_named, name, case):
    sc = load_named(name)
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == case
    s = np.linspace(0.0, ref.length, 11)
    assert ref.tension(s).shape == (11,)
    assert np.all(np.isfinite(ref.tension(s)))
    # the position ends where the scenario's ends are
    assert ref.has_position
    p = ref.position(np.array([0.0, ref.length]))
    assert np.allclose(p[1], sc.winch.position, atol=1e-8)
    if not sc.lower_end_free:
        assert np.allclose(p[0], sc.motion.vehicle_position(sc.t_start), atol=1e-8)


@pytest.mark.parametrize("name", ["paper_acceleration", "paper_compound", "flexible_tether"])
def test_reference_for_none_without_closed_form(load_named, name):
    assert R.reference_for(load_named(name)) is None


def test_reference_for_values(load_named):
    air = R.reference_for(load_named("catenary_air"))
    assert air is not None and rel(air.scalars["V_A"], -W_AIR * 30.0 / 2) < 1e-4  # W_a printed to 5 digits
    assert air.scalars["sag"] > 0 and np.min(air.position(np.linspace(0, 30, 301))[:, 2]) > 0.0
    cur = R.reference_for(load_named("current_two_point"))
    assert cur is not None and rel(cur.scalars["tension"], 11.665) < REL_PRINTED
    tank = R.reference_for(load_named("tank_pinned"))
    assert tank is not None and abs(math.degrees(tank.scalars["beta"]) - 32.79) < ANGLE_TOL_DEG
    assert np.max(np.abs(tank.tension(S_TABLE) - T_PI_D)) < TABLE_ABS
    assert tank.window == (20.0, 30.0)
    clamped = R.reference_for(load_named("tank_clamped"))
    assert clamped is not None and np.max(np.abs(clamped.fields["resultant_force"](S_TABLE) - F_CLAMPED)) < 6e-3


def test_reference_for_rejects_a_moving_catenary(load_named):
    sc = load_named("catenary_air").override({"lower_end": {"motion": {"kind": "uniform", "velocity": [0.0, 0.0, 0.01]}}})
    assert R.reference_for(sc) is None
    stiff = load_named("catenary_air").override({"cable": {"bending_stiffness": 100.0, "torsional_stiffness": 100.0}})
    assert R.reference_for(stiff) is None


# ---------------------------------------------------------------------------------------
# a body held by its thrust on an elastic catenary (#12, the statics test of the vehicle)
# ---------------------------------------------------------------------------------------

#: the flexible tether of flexible_tether.toml in water, N/m, and its EA, N
W_FLEX = 0.311
EA_FLEX = 1.0e6


@pytest.mark.parametrize("thrust, body_weight", [(20.0, 30.0), (60.0, 5.0), (10.0, -4.0)])
def test_held_body_matches_the_two_point_catenary(thrust, body_weight):
    """The same cable between the two end positions has H = F_h and V_A = W_b (an independent solve)."""
    held = R.held_body_catenary(25.0, W_FLEX, thrust, body_weight, [0.0, 0.0, -1.0], direction=[0.0, 1.0, 0.0], EA=EA_FLEX)
    a, b = held.lower_position, held.upper_position
    assert a[0] == 0.0 and a[1] < b[1]  # the vehicle is on the far side of the winch along −y
    two_point = R.elastic_catenary(25.0, float(b[1] - a[1]), float(b[2] - a[2]), W_FLEX, EA_FLEX)
    assert rel(two_point.H, thrust) < 1e-9
    assert abs(two_point.V_A - body_weight) < 1e-9 * max(1.0, abs(body_weight))
    ta, tb = held.end_tensions
    assert rel(ta, math.hypot(thrust, body_weight)) < 1e-12
    assert rel(tb, math.hypot(thrust, body_weight + W_FLEX * 25.0)) < 1e-12
    assert np.allclose(held.position([0.0, 25.0]), np.stack([a, b]), atol=1e-9)


def test_held_body_matches_the_integrated_cable_equations():
    """dx/ds = (H/T)(1 + T/EA), dz/ds = (V/T)(1 + T/EA), V = V_A + W s, integrated from the vehicle."""
    from scipy.integrate import solve_ivp

    H, Vb, L0, W, EA = 40.0, 15.0, 30.0, 3.2427, 2.0e4  # a soft EA so the stretch shows
    held = R.held_body_catenary(L0, W, H, Vb, [0.0, 0.0, 2.0], direction=[0.0, 1.0, 0.0], EA=EA)

    def rhs(s, y):
        V = Vb + W * s
        T = math.hypot(H, V)
        return [H / T * (1.0 + T / EA), V / T * (1.0 + T / EA)]

    sol = solve_ivp(rhs, (0.0, L0), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    dy, dz = sol.y[:, -1]
    assert abs(held.upper_position[1] - held.lower_position[1] - dy) < 1e-8 * L0
    assert abs(held.upper_position[2] - held.lower_position[2] - dz) < 1e-8 * L0
    s = np.linspace(0.0, L0, 7)
    pos = held.position(s)
    assert np.allclose(pos[:, 1] - pos[0, 1], sol.sol(s)[0], atol=1e-8 * L0)
    assert np.allclose(pos[:, 2] - pos[0, 2], sol.sol(s)[1], atol=1e-8 * L0)


def test_held_body_refuses_no_thrust():
    with pytest.raises(ValueError, match="thrust > 0"):
        R.held_body_catenary(10.0, 1.0, 0.0, 5.0, [0.0, 0.0, 0.0])


def test_reference_for_a_body_is_none(load_named):
    """A body at rest on a static catenary scenario may move off its start: no closed form is claimed."""
    sc = load_named("catenary_two_media")
    assert R.reference_for(sc) is not None
    body = sc.override({"lower_end": {"kind": "body", "mass": 100.0, "net_buoyancy": 0.0, "added_mass": [1.0, 1.0, 1.0],
                                      "drag_coefficients": [1.0, 1.0, 1.0], "drag_areas": [0.5, 0.5, 0.5],
                                      "max_thrust": [0.0, 0.0, 0.0]}})
    assert body.lower_end_body and R.reference_for(body) is None
