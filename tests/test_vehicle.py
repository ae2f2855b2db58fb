"""The vehicle as a body (#12): its loads against hand values, the body alone (terminal velocity,
momentum balance, the BDF form), and its controllers (PI speed step, PID depth hold)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tetherlab import vehicle as V
from tetherlab.loads import body_drag, body_load, load_params
from tetherlab.scenario import load_scenario

from conftest import scenario_path

FREE_DEPTH = scenario_path("paper_acceleration_free_depth")
DROP = scenario_path("vehicle_drop")


@pytest.fixture(scope="module")
def free_depth():
    sc = load_scenario(FREE_DEPTH)
    return sc, V.body_params(sc), load_params(sc)


@pytest.fixture(scope="module")
def drop():
    sc = load_scenario(DROP)
    return sc, V.body_params(sc), load_params(sc)


def _rk4(b, p, t0, t_end, dt, pos, vel, tether_force, ref=None, integ=None, record=None):
    """RK4 of the body alone, the thrust held between controller samples (ZOH); returns (pos, vel, integ)."""
    pos, vel = np.array(pos, dtype=float), np.array(vel, dtype=float)
    integ = np.zeros(3) if integ is None else np.array(integ, dtype=float)
    thrust = np.zeros(3)
    per_sample = max(1, round(b.sample_time / dt))
    steps = round((t_end - t0) / dt)
    a = np.empty(3)

    def f(t, x, v):
        V.acceleration(b, p, t, x, v, thrust, tether_force(t), a)
        return v.copy(), a.copy()

    for k in range(steps):
        t = t0 + k * dt
        if k % per_sample == 0:
            rp, rv = ref(t) if ref is not None else (pos, np.zeros(3))
            V.controller_update(b, t, pos, vel, rp, rv, integ, thrust, integ)
        if record is not None:
            record.append((t, pos.copy(), vel.copy(), thrust.copy()))
        k1x, k1v = f(t, pos, vel)
        k2x, k2v = f(t + dt / 2, pos + dt / 2 * k1x, vel + dt / 2 * k1v)
        k3x, k3v = f(t + dt / 2, pos + dt / 2 * k2x, vel + dt / 2 * k2v)
        k4x, k4v = f(t + dt, pos + dt * k3x, vel + dt * k3v)
        pos = pos + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        vel = vel + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return pos, vel, integ


def _no_pull(t):
    return np.zeros(3)


# ---------------------------------------------------------------------------------------
# loads against hand values
# ---------------------------------------------------------------------------------------


def test_body_params_from_the_scenario(free_depth):
    sc, b, p = free_depth
    body = sc.lower_end.body
    assert b.mass == 100.0 and abs((p.water_density * b.volume - b.mass) * p.gravity - 24.684) < 1e-9
    assert (b.cda_x, b.cda_y, b.cda_z) == pytest.approx((0.48, 0.66, 0.96), rel=1e-12)
    assert b.heading == pytest.approx(-math.pi / 2) and b.half_height == 0.3
    m_h, w = 100.0 + 0.5 * (50.0 + 80.0), 2.0  # bandwidth 2 rad/s
    assert b.speed_kp == pytest.approx(3 * w * m_h) and b.speed_ki == pytest.approx(3 * w**2 * m_h)
    assert b.position_ki == pytest.approx(w**3 * m_h)
    assert body.net_buoyancy(p.water_density, p.gravity) == pytest.approx(24.684)


def test_body_load_hand_values(free_depth):
    _, b, p = free_depth
    R = np.eye(3)
    rho, g = p.water_density, p.gravity
    v = (0.2, -0.1, -0.3)
    # fully wet, still water: weight/buoyancy plus ½ρ C_i A_i |u_i| u_i with u = −v per axis
    fx, fy, fz = body_load(p, 0.0, 1.0, 100.0, 0.1, 0.48, 0.66, 0.96, R, *v)
    assert fx == pytest.approx(-0.5 * rho * 0.48 * 0.2**2, rel=1e-12)
    assert fy == pytest.approx(+0.5 * rho * 0.66 * 0.1**2, rel=1e-12)
    assert fz == pytest.approx((rho * 0.1 - 100.0) * g + 0.5 * rho * 0.96 * 0.3**2, rel=1e-12)
    # in air: ρ_a for buoyancy and drag
    fx, _, fz = body_load(p, 0.0, 0.0, 100.0, 0.1, 0.48, 0.66, 0.96, R, *v)
    assert fx == pytest.approx(-0.5 * p.air_density * 0.48 * 0.04, rel=1e-12)
    assert fz == pytest.approx((p.air_density * 0.1 - 100.0) * g + 0.5 * p.air_density * 0.96 * 0.09, rel=1e-12)
    # half wet: the mean of the two media (linear in F)
    half = body_load(p, 0.0, 0.5, 100.0, 0.1, 0.48, 0.66, 0.96, R, *v)
    wet = body_load(p, 0.0, 1.0, 100.0, 0.1, 0.48, 0.66, 0.96, R, *v)
    dry = body_load(p, 0.0, 0.0, 100.0, 0.1, 0.48, 0.66, 0.96, R, *v)
    assert np.allclose(half, 0.5 * (np.array(wet) + np.array(dry)), rtol=1e-12)


def test_body_drag_in_rotated_axes_and_against_a_current():
    # heading 90°: body x = world +y, body y = world −x; relative velocity along world +x
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    fx, fy, fz = body_drag(1000.0, 1.0, 2.0, 3.0, R, 0.5, 0.0, 0.0)  # u_body = (0, −0.5, 0)
    assert (fx, fy, fz) == pytest.approx((0.5 * 1000.0 * 2.0 * 0.25, 0.0, 0.0), abs=1e-12)


def test_external_load_uses_the_wet_fraction_and_the_current(free_depth):
    sc, b, p = free_depth
    R = np.empty((3, 3))
    V.attitude(b, 0.0, R)
    out = np.empty(3)
    for z, F in ((-1.0, 1.0), (0.0, 0.5), (0.15, 0.25), (1.0, 0.0)):
        assert V.wet_fraction(b, z) == pytest.approx(F)
        V.external_load(b, p, 0.0, np.array([0.0, 0.0, z]), np.zeros(3), R, out)
        rho = p.air_density + F * (p.water_density - p.air_density)
        assert out == pytest.approx([0.0, 0.0, (rho * b.volume - b.mass) * p.gravity], abs=1e-9)
    # a current along +x on a body at rest: drag along +x with the body's sway C A (heading −90°: body y = +x)
    pc = p._replace(current_x=0.3)
    V.external_load(b, pc, 0.0, np.array([0.0, 0.0, -5.0]), np.zeros(3), R, out)
    assert out[0] == pytest.approx(0.5 * p.water_density * b.cda_y * 0.09, rel=1e-12)


def test_mass_matrix_rotates_the_added_mass(free_depth):
    _, b, p = free_depth
    R = np.empty((3, 3))
    V.attitude(b, 0.0, R)  # heading −90°: body x (surge, 50 kg) along world −y
    M = np.empty((3, 3))
    V.mass_matrix(b, p, -5.0, R, M)
    assert np.allclose(M, np.diag([100.0 + 80.0, 100.0 + 50.0, 100.0 + 100.0]), atol=1e-12)
    V.mass_matrix(b, p, 5.0, R, M)  # in air: scaled by ρ_a/ρ_w
    assert M[2, 2] == pytest.approx(100.0 + 100.0 * p.air_density / p.water_density)


def test_attitude_is_a_rotation_with_roll():
    b = V.BodyParams(*([1.0] * len(V.BodyParams._fields)))._replace(heading=0.3, roll_rate=0.2, roll_max=0.5, roll_start=1.0)
    R = np.empty((3, 3))
    for t, gamma in ((0.0, 0.0), (2.0, 0.2), (10.0, 0.5)):
        V.attitude(b, t, R)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1.0)
        assert R[:, 0] == pytest.approx([math.cos(0.3), math.sin(0.3), 0.0])  # roll is about body x
        assert math.asin(R[2, 1]) == pytest.approx(gamma)


def test_drag_jacobian_matches_finite_differences(free_depth):
    _, b, p = free_depth
    p = p._replace(current_x=0.2, current_y=-0.1)
    R = np.empty((3, 3))
    V.attitude(b, 0.0, R)
    pos, vel = np.array([0.0, 0.0, 0.1]), np.array([0.3, -0.2, 0.15])  # partly wet
    J = np.empty((3, 3))
    V.drag_jacobian(b, p, 0.0, pos, vel, R, J)
    fd = np.empty((3, 3))
    f1, f2 = np.empty(3), np.empty(3)
    h = 1e-6
    for j in range(3):
        dv = np.zeros(3)
        dv[j] = h
        V.external_load(b, p, 0.0, pos, vel + dv, R, f1)
        V.external_load(b, p, 0.0, pos, vel - dv, R, f2)
        fd[:, j] = (f1 - f2) / (2 * h)
    assert np.allclose(J, fd, rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------------
# the body alone
# ---------------------------------------------------------------------------------------


def test_terminal_velocity_of_the_body_alone(drop):
    sc, b, p = drop
    w_net = (b.mass - p.water_density * b.volume) * p.gravity
    assert w_net == pytest.approx(50.0)
    expected = math.sqrt(2.0 * w_net / (p.water_density * b.cda_z))
    assert V.terminal_speed(b, p) == pytest.approx(expected)
    pos, vel, _ = _rk4(b, p, 0.0, 10.0, 0.01, sc.lower_end.position, np.zeros(3), _no_pull)
    assert abs(-vel[2] / expected - 1.0) < 0.01, (vel, expected)
    assert abs(vel[0]) < 1e-12 and abs(vel[1]) < 1e-12
    assert pos[2] < sc.lower_end.position[2] - 2.0


def test_momentum_balance_of_the_body_alone(drop):
    """M Δv = ∫ (F_ext + F_thr + F_teth) dt with constant M (fully wet, no roll)."""
    _, b, p = drop
    b = b._replace(controller=1.0, depth_hold=1.0, sample_time=0.01)
    p = p._replace(current_x=0.2)
    pull = lambda t: np.array([5.0 * math.sin(0.7 * t), -8.0, 20.0 + 3.0 * t])  # noqa: E731
    ref = lambda t: (np.array([0.0, -4.0 - 0.2 * t, -6.0]), np.array([0.0, -0.2, 0.0]))  # noqa: E731
    rec: list = []
    pos, vel, _ = _rk4(b, p, 0.0, 8.0, 0.01, [0.0, -4.0, -6.0], np.zeros(3), pull, ref=ref, record=rec)
    R = np.empty((3, 3))
    V.attitude(b, 0.0, R)
    M = np.empty((3, 3))
    V.mass_matrix(b, p, -6.0, R, M)
    f = np.empty(3)
    passive = []  # weight, buoyancy, drag and the pull at every step start and at the end
    for t, x, v, _thr in rec:
        V.external_load(b, p, t, x, v, R, f)
        passive.append(f + pull(t))
    V.external_load(b, p, 8.0, pos, vel, R, f)
    passive.append(f + pull(8.0))
    held = sum(r[3] for r in rec) * 0.01  # the thrust is constant over each step
    impulse = np.trapezoid(np.array(passive), dx=0.01, axis=0) + held
    change = M @ vel
    assert np.linalg.norm(change - impulse) < 1e-3 * np.linalg.norm(change), (change, impulse)


def test_bdf_step_solves_the_implicit_form_and_follows_rk4(drop):
    sc, b, p = drop
    dt = 0.05
    alpha2 = np.array([1.5, -2.0, 0.5])
    r_hist = np.stack([sc.lower_end.position, sc.lower_end.position]).astype(float)
    v_hist = np.zeros((2, 3))
    r, v = np.empty(3), np.empty(3)
    zero = np.zeros(3)
    g = np.empty(3)
    for k in range(1, 201):
        alpha = np.array([1.0, -1.0, 0.0]) if k == 1 else alpha2
        it = V.bdf_step(b, p, k * dt, dt, alpha, r_hist, v_hist, zero, zero, r, v)
        assert 0 < it <= 10
        acc = (alpha[0] * v + alpha[1] * v_hist[0] + alpha[2] * v_hist[1]) / dt
        V.residual(b, p, k * dt, r, v, acc, zero, zero, g)
        assert np.max(np.abs(g)) < 1e-6
        r_hist = np.stack([r, r_hist[0]])
        v_hist = np.stack([v, v_hist[0]])
    _, v_rk4, _ = _rk4(b, p, 0.0, 10.0, 0.01, sc.lower_end.position, np.zeros(3), _no_pull)
    assert abs(v[2] / v_rk4[2] - 1.0) < 1e-4  # both at the terminal speed


def test_explicit_and_implicit_forms_agree(free_depth):
    _, b, p = free_depth
    pos, vel = np.array([1.0, -2.0, -3.0]), np.array([0.1, 0.2, -0.05])
    thrust, pull = np.array([10.0, -20.0, 5.0]), np.array([0.0, 60.0, -24.0])
    a, g = np.empty(3), np.empty(3)
    V.acceleration(b, p, 3.0, pos, vel, thrust, pull, a)
    V.residual(b, p, 3.0, pos, vel, a, thrust, pull, g)
    assert np.max(np.abs(g)) < 1e-10


def test_balanced_integrator_holds_the_static_body(free_depth):
    sc, b, p = free_depth
    pull = np.array([0.0, 60.858, -24.684])  # the DA-9 static tether's pull on the vehicle
    pos0 = np.asarray(sc.lower_end.position, dtype=float)
    for mode in (0.0, 1.0):
        bb = b._replace(depth_hold=mode)
        integ = V.balanced_integrator(bb, p, 0.0, pos0, pull)
        thrust, nxt, a = np.empty(3), np.empty(3), np.empty(3)
        rp, rv = V.reference_track(sc, np.array([0.0]))
        V.controller_update(bb, 0.0, pos0, np.zeros(3), rp[0], rv[0], integ, thrust, nxt)
        V.acceleration(bb, p, 0.0, pos0, np.zeros(3), thrust, pull, a)
        assert np.max(np.abs(a)) < 1e-5, (mode, thrust, a)  # the scenario balances it to 3e-4 N


# ---------------------------------------------------------------------------------------
# controllers
# ---------------------------------------------------------------------------------------


def _speed_step(v_step: float, direction: np.ndarray, t_step: float = 1.0):
    """The reference track: at rest at (0, 0, −5) until t_step, then at v_step along direction."""
    def ref(t):
        tau = max(t - t_step, 0.0)
        v = v_step if t >= t_step else 0.0
        return np.array([0.0, 0.0, -5.0]) + v_step * tau * direction, v * direction
    return ref


@pytest.mark.parametrize("max_thrust", [400.0, 30.0])
def test_pi_tracks_a_speed_step_within_max_thrust(free_depth, max_thrust):
    _, b, p = free_depth
    b = b._replace(depth_hold=1.0, max_thrust_x=max_thrust)
    forward = np.array([0.0, -1.0, 0.0])  # the body x axis (heading −90°)
    rec: list = []
    pos, vel, _ = _rk4(b, p, 0.0, 40.0, 0.02, [0.0, 0.0, -5.0], np.zeros(3), _no_pull,
                       ref=_speed_step(0.3, forward), record=rec)
    thrusts = np.array([r[3] for r in rec])
    assert np.max(np.abs(thrusts @ forward)) <= max_thrust * (1 + 1e-12)
    drag = 0.5 * p.water_density * b.cda_x * 0.09
    assert abs(vel @ forward / 0.3 - 1.0) < 0.01 and abs(vel[0]) < 1e-9
    assert abs(thrusts[-1] @ forward - drag) < 0.02 * drag  # the integrator carries the drag
    lag = float((_speed_step(0.3, forward)(40.0)[0] - pos) @ forward)
    assert abs(lag) < 0.01  # and the position integral leaves no lag behind the track
    if max_thrust < drag * 3:
        assert np.any(np.isclose(np.abs(thrusts @ forward), max_thrust))  # it did saturate


def test_pid_holds_depth_against_a_constant_disturbance(free_depth):
    sc, b, p = free_depth
    b = b._replace(depth_hold=1.0)
    push = lambda t: np.array([0.0, 0.0, -40.0])  # noqa: E731  (a steady downward pull)
    ref = lambda t: (np.array([0.0, 0.0, -9.0]), np.zeros(3))  # noqa: E731
    rec: list = []
    pos, vel, _ = _rk4(b, p, 0.0, 60.0, 0.02, [0.0, 0.0, -9.0], np.zeros(3), push, ref=ref, record=rec)
    depth_error = max(abs(r[1][2] + 9.0) for r in rec)
    assert depth_error < 1.0  # a transient dip
    assert abs(pos[2] + 9.0) < 0.01 and abs(vel[2]) < 1e-3
    w_b = (p.water_density * b.volume - b.mass) * p.gravity  # 24.684 N up
    assert rec[-1][3][2] == pytest.approx(40.0 - w_b, rel=0.01)
    # free depth: no vertical thrust, the body sinks under the same pull
    pos_free, _, _ = _rk4(b._replace(depth_hold=0.0), p, 0.0, 20.0, 0.02, [0.0, 0.0, -9.0], np.zeros(3), push, ref=ref)
    assert pos_free[2] < -10.0


def test_controller_none_gives_no_thrust(drop):
    _, b, p = drop
    thrust, nxt = np.full(3, 7.0), np.empty(3)
    V.controller_update(b, 0.0, np.zeros(3), np.ones(3), np.ones(3), np.zeros(3), np.array([1.0, 2.0, 3.0]), thrust, nxt)
    assert np.all(thrust == 0.0) and np.all(nxt == [1.0, 2.0, 3.0])


def test_body_params_needs_a_body():
    with pytest.raises(ValueError, match="not a body"):
        V.body_params(load_scenario(scenario_path("paper_acceleration")))


def test_body_start_is_an_equilibrium_of_the_static_state(free_depth):
    sc, b, p = free_depth
    pull = np.array([0.0, 60.858, -24.684])
    start = V.body_start(sc, pull)
    assert start.params == b and np.all(start.velocity == 0.0)
    np.testing.assert_array_equal(start.position, sc.lower_end.position)
    assert start.thrust == pytest.approx([0.0, -60.858, 0.0], abs=1e-9)  # free depth: no vertical thrust
    a = np.empty(3)
    V.acceleration(b, p, sc.t_start, start.position, start.velocity, start.thrust, pull, a)
    assert np.max(np.abs(a)) < 1e-5
    assert V.is_sample_instant(b, 0.0, 0.3) and not V.is_sample_instant(b, 0.0, 0.35)
    assert V.is_sample_instant(b._replace(sample_time=0.2), -1.0, 0.6) and not V.is_sample_instant(b._replace(sample_time=0.2), -1.0, 0.5)
