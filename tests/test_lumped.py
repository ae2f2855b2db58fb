"""M2, the lumped-mass method: closed forms, invariants, convergence, failure discipline.

Every tolerance is a named constant; references come from :mod:`tetherlab.reference`.
The axial stiffness is softened (``EA_numerical``) where the closed form does not depend on it
noticeably, to keep the RK4 step (and the test time) reasonable.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tetherlab import reference as R
from tetherlab import vehicle as V
from tetherlab.loads import load_params
from tetherlab.solvers import SolverError, run
from tetherlab.solvers.lumped.model import LumpedModel
from tetherlab.solvers.lumped.relax import relax
from tetherlab.solvers.lumped.settings import fixed_boundary, resolve_settings

CATENARY_TOL = 5e-3  # relative, tension and H (physics.md §6.1, N ≥ 40)
CATENARY_POSITION_TOL = 5e-3  # position error / span
CANTILEVER_TOL = 1e-2  # relative, tip position (elastica, §6.2)
FREQUENCY_TOL = 1e-2  # relative, first string frequency (§6.4)
CURRENT_TOL = 1e-2  # relative, two-point cable in current (§6.5)
TERMINAL_ANGLE_TOL_DEG = 0.5  # §6.6
ENERGY_TOL = 1e-6  # |E(t) − E(0)| / kinetic energy at t = 0, over 10 s
FREE_FALL_TOL = 1e-5  # relative, nodal acceleration against g (EA = 1 N: internal forces ≪ weight)
ORDER_MIN = 1.5  # observed order in Δs where the scheme is second order
CROSS_CHECK_TOL = 0.05  # end tensions against M1 on paper_acceleration


def _relaxed(sc, variant="published", **opts):
    model = LumpedModel.from_scenario(sc, variant, opts)
    info = relax(model)
    assert info["relax_converged"], info
    return model


def _catenary_errors(model, ref, ell):
    """(max tension error off the waterline segment, end-tension error, H error, position error / span)."""
    ev = model.evaluate(np.zeros(3))
    s = np.minimum(model.arc_length(), ell)
    smid = 0.5 * (s[1:] + s[:-1])
    z = model.r[: model.n, 2]
    crossing = (z[:-1] < 0.0) != (z[1:] < 0.0)
    e_seg = np.abs(ev["seg_tension"] / ref.tension(smid) - 1.0)
    ends = model.loads(0.0)["tension"][[0, -1]]
    e_end = np.max(np.abs(ends / ref.tension(np.array([0.0, ell])) - 1.0))
    H = ev["seg_tension"] * np.linalg.norm(ev["seg_dir"][:, :2], axis=1)
    e_H = np.max(np.abs(H / ref.scalars["H"] - 1.0))
    span = np.linalg.norm(model.r[model.n - 1] - model.r[0])
    e_x = np.max(np.linalg.norm(model.r[: model.n] - ref.position(s), axis=1)) / span
    return float(np.max(e_seg[~crossing])), float(e_end), float(e_H), float(e_x)


@pytest.mark.parametrize("name", ["catenary_air", "catenary_two_media"])
def test_catenary_closed_form(load_named, name):
    """Relaxed flexible chain vs Irvine's elastic catenary, one and two media, N = 40.

    In two media the segment that crosses the waterline carries a first-order error (its weight
    is split half-and-half whatever the crossing point); it is excluded from the segment check
    but its neighbours, the end tensions, H and the shape are all checked.
    """
    sc = load_named(name)
    ref = R.reference_for(sc)
    assert ref is not None
    model = _relaxed(sc, segments=40)
    e_seg, e_end, e_H, e_x = _catenary_errors(model, ref, sc.cable.length)
    assert e_seg < CATENARY_TOL
    assert e_end < CATENARY_TOL
    assert e_H < CATENARY_TOL
    assert e_x < CATENARY_POSITION_TOL


def test_catenary_through_solve(load_named):
    """The same check through the public solve(): the Result's end tensions after a short run."""
    sc = load_named("catenary_two_media").override({"simulation": {"duration": 0.4, "output_interval": 0.2}})
    ref = R.reference_for(sc)
    res = run(sc, "lumped", variant="published", options={"segments": 40})
    lo, up = res.end_values("tension")
    assert np.all(np.abs(lo / ref.scalars["tension_lower"] - 1.0) < CATENARY_TOL)
    assert np.all(np.abs(up / ref.scalars["tension_upper"] - 1.0) < CATENARY_TOL)
    assert set(res.not_modelled) >= {"moment_binormal", "shear_normal", "moment_torsion"}
    assert res.meta["relax_method"] == "newton"


def _orders(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def test_convergence_order_catenaries(load_named):
    """Observed order in Δs: second order in one medium (asserted), reported across the waterline.

    Measured (N = 20, 40, 80, 160): one medium, tension and shape both ≈ 2.0. Two media: the
    shape converges at ≈ 1.9 (least-squares slope, asserted ≥ 1.5); the tension of the crossing
    segment is first order with an erratic constant (it depends on where z = 0 falls inside the
    segment) and is only reported.
    """
    Ns = [20, 40, 80, 160]
    for name in ("catenary_air", "catenary_two_media"):
        sc = load_named(name)
        ref = R.reference_for(sc)
        errs = np.array([_catenary_errors(_relaxed(sc, segments=N), ref, sc.cable.length) for N in Ns])
        slope_x = -np.polyfit(np.log(Ns), np.log(errs[:, 3]), 1)[0]
        if name == "catenary_air":
            assert np.all(_orders(errs[:, 0]) > ORDER_MIN), errs[:, 0]
            assert np.all(_orders(errs[:, 3]) > ORDER_MIN), errs[:, 3]
        else:
            assert slope_x > ORDER_MIN, errs[:, 3]
            # first order at the waterline: the end tensions still converge
            assert errs[-1, 1] < errs[0, 1]


def test_cantilever_elastica(load_named):
    """Clamped horizontally, free tip, EI = 5 N·m² in water: tip within 1 % of the elastica."""
    sc = load_named("tank_clamped").override(
        {"cable": {"bending_stiffness": 5.0}, "environment": {"current": [0.0, 0.0, 0.0]}}
    )
    N, L = 20, sc.cable.length
    root = sc.winch.position
    W = sc.cable.net_weight(sc.environment.water_density, sc.environment.gravity)
    el = R.elastica_cantilever(W, 5.0, L)
    model = LumpedModel.from_scenario(sc, "like-for-like", {"segments": N, "EA_numerical": 1e4, "relax_time": 200.0})
    # start straight and horizontal; the clamp direction points from the tip to the root (+y)
    s = np.linspace(0.0, L, N + 1)
    r = np.tile(root, (N + 1, 1))
    r[:, 1] = root[1] - (L - s)
    model.set_state(r, np.zeros((N + 1, 3)), np.full(N, L / N))
    model.t_top = np.array([0.0, 1.0, 0.0])
    info = relax(model)
    assert info["relax_converged"]
    tip = model.r[0] - root
    assert abs(-tip[1] / el.tip_x - 1.0) < CANTILEVER_TOL
    assert abs(tip[2] / el.tip_z - 1.0) < CANTILEVER_TOL
    # root moment from the clamp's virtual joint vs the elastica's EI ϑ'(0) = W ∫ (L−s) cos ϑ ds
    lds = model.loads(0.0)
    m_root = float(np.hypot(lds["moment_normal"][-1], lds["moment_binormal"][-1]))
    u = el.s
    m_ref = float(np.trapezoid(W * np.cos(el.angle) * (L - u), u))
    assert abs(m_root / m_ref - 1.0) < 5 * CANTILEVER_TOL  # the clamp joint samples κ half a segment in


def test_first_string_frequency(load_named):
    """Taut string, no gravity, no drag, in water: f1 = (1/2L)√(T/μ_n) within 1 %."""
    sc = load_named("current_two_point").override(
        {"environment": {"gravity": 0.0, "current": [0.0, 0.0, 0.0]},
         "cable": {"drag_normal": 0.0, "drag_binormal": 0.0, "drag_tangential": 0.0}}
    )
    N, T, EA = 40, 100.0, 1e7
    model = LumpedModel.from_scenario(sc, "published", {"segments": N, "EA_numerical": EA, "damping_ratio": 0.0}, static=False)
    a = np.asarray(sc.lower_end.position, dtype=float)
    b = np.asarray(sc.winch.position, dtype=float)
    D = float(np.linalg.norm(b - a))
    ell = D / (1.0 + T / EA)
    s = np.linspace(0.0, 1.0, N + 1)
    r = a + np.outer(s, b - a)
    r[:, 0] += 1e-3 * np.sin(np.pi * s)  # first mode, 1 mm
    model.set_state(r, np.zeros((N + 1, 3)), np.full(N, ell / N))
    model.boundary = fixed_boundary(a, ell)
    mu = sc.cable.normal_inertia(sc.environment.water_density)
    f_ref = float(R.string_frequencies(np.array([1]), D, T, mu)[0])
    period = 1.0 / f_ref
    dt_out = period / 200.0
    x = []
    for k in range(1, 501):
        model.advance(k * dt_out)
        x.append(model.r[N // 2, 0])
    x = np.asarray(x)
    tt = dt_out * np.arange(1, 501)
    sgn = np.signbit(x)
    idx = np.nonzero(sgn[1:] != sgn[:-1])[0]
    # linear interpolation of the zero crossings; half a period between crossings
    tz = tt[idx] - x[idx] * (tt[idx + 1] - tt[idx]) / (x[idx + 1] - x[idx])
    f = 0.5 / np.mean(np.diff(tz))
    assert abs(f / f_ref - 1.0) < FREQUENCY_TOL


def test_two_point_current(load_named):
    """Neutrally buoyant cable between two points in a 0.35 m/s current (§6.5) within 1 %."""
    sc = load_named("current_two_point")
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "two_point_current"
    uc = sc.environment.current.at(0.0)
    q0 = R.normal_drag_intensity(sc.environment.water_density, sc.cable.drag_normal, sc.cable.diameter, float(np.linalg.norm(uc)))
    a = np.asarray(sc.lower_end.position, dtype=float)
    b = np.asarray(sc.winch.position, dtype=float)
    tp = R.two_point_current(sc.cable.length, float(np.linalg.norm(b - a)), q0)
    model = _relaxed(sc, segments=48)
    ev = model.evaluate(uc)
    assert np.max(np.abs(ev["seg_tension"] / tp.tension - 1.0)) < CURRENT_TOL
    deflection = float(np.max(model.r[: model.n, 0]))
    assert abs(deflection / tp.max_deflection - 1.0) < CURRENT_TOL
    # the first segment's direction is the tangent at its midpoint: cot ψ(l/2) = c0 − k l/2
    q_end = ev["seg_dir"][0]
    psi = math.acos(abs(float(q_end @ uc) / float(np.linalg.norm(uc))))
    psi_ref = math.atan2(1.0, tp.c0 - tp.k * 0.5 * model.seg_len[0])
    assert abs(psi / psi_ref - 1.0) < CURRENT_TOL


def test_terminal_angle_tank(load_named):
    """Free lower end, pinned top, current ramped to 0.35 m/s: settles at β within 0.5°."""
    sc = load_named("tank_pinned").override({"simulation": {"duration": 40.0, "output_interval": 0.5}})
    ref = R.reference_for(sc)
    beta_ref = math.degrees(ref.scalars["beta"])
    res = run(sc, "lumped", variant="published", options={"segments": 20, "EA_numerical": 1e5})
    chord = res.position[-1, -1] - res.position[-1, 0]
    beta = math.degrees(math.atan2(float(np.hypot(chord[0], chord[1])), float(chord[2])))
    assert abs(beta - beta_ref) < TERMINAL_ANGLE_TOL_DEG
    # the free end carries no load; the top tension is the §6.6 value
    assert res.tension[-1, 0] == 0.0
    assert abs(res.tension[-1, -1] / ref.scalars["tension_upper"] - 1.0) < CURRENT_TOL


def test_clamped_stiff_rod_in_current(load_named):
    """Tank rig clamped vertically (paper EI): resultant |F|(s) = s√(W² + q0²) and the root moment
    q0 L²/2 within 1 %, averaged over the reference window (§6.6, stiff-rod closed form)."""
    sc = load_named("tank_clamped")
    ref = R.reference_for(sc)
    assert ref is not None and ref.case == "clamped_rod_current"
    res = run(sc, "lumped", variant="like-for-like", options={"segments": 10, "EA_numerical": 1e6})
    window = (res.time >= ref.window[0]) & (res.time <= ref.window[1])
    s = np.array([0.3, 0.85, 1.4, 1.95, 2.5])
    force = np.array([res.at_arc_length("force_magnitude", x)[window].mean() for x in s])
    assert np.max(np.abs(force / ref.fields["resultant_force"](s) - 1.0)) < CURRENT_TOL
    moment = float(np.hypot(res.moment_normal, res.moment_binormal)[window, -1].mean())
    assert abs(moment / ref.scalars["moment_upper"] - 1.0) < CURRENT_TOL


@pytest.mark.parametrize("variant", ["published", "like-for-like"])
def test_energy_conserved_without_drag_and_damping(load_named, variant):
    """Drag, damping and air density off (no added mass, constant weight): energy drifts < 1e-6.

    Measured relative to the kinetic energy given at t = 0 (0.93 J; the gravity energy is
    1660 J): 2.2e-7 at Δt = 5e-4 s (1/7 of the limit), 3e-3 at the default 0.8 × limit
    (RK4 damps the highest axial modes; drift ∝ Δt⁵).
    """
    sc = load_named("catenary_air").override(
        {"cable": {"drag_normal": 0.0, "drag_binormal": 0.0, "drag_tangential": 0.0, "bending_stiffness": 50.0},
         "environment": {"air_density": 0.0}, "winch": {"bending": "clamped"}}
    )
    model = _relaxed(sc, variant, segments=30, damping_ratio=0.0, dt=5e-4)
    s = model.arc_length()
    L = s[-1]
    model.v[: model.n, 0] = 0.3 * np.sin(np.pi * s / L)
    model.v[: model.n, 2] = 0.2 * np.sin(2 * np.pi * s / L)
    model.v[[0, model.n - 1]] = 0.0
    e0 = model.energy()
    assert (e0["bending"] > 0.0) == (variant == "like-for-like")
    drift = 0.0
    for k in range(1, 11):
        model.advance(float(k))
        drift = max(drift, abs(model.energy()["total"] - e0["total"]))
    assert drift / e0["kinetic"] < ENERGY_TOL


def test_payout_and_retrieval_node_count(load_named):
    """Pay out 10 m and take it back: ten insertions, ten merges, the node count back to its start."""
    sc = load_named("paper_acceleration").override(
        {"lower_end": {"motion": {"kind": "rest"}},
         "winch": {"payout": {"time": [0.0, 10.0, 20.0, 22.0], "length": [30.0, 40.0, 30.0, 30.0]}},
         "simulation": {"duration": 22.0, "output_interval": 0.5}}
    )
    model = LumpedModel.from_scenario(sc, "published", {"segments": 30, "EA_numerical": 1e6})
    relax(model)
    n0 = model.n
    counts = []
    for t in sc.output_times()[1:]:
        model.advance(float(t))
        counts.append(model.n)
    assert max(counts) == n0 + 10
    assert model.n == n0
    assert model.counters[0] == model.counters[1] == 10


def test_free_fall_momentum_with_payout_is_the_impulse_of_gravity(load_named):
    """The mass the dynamics carry through pay-out: free fall in vacuum (no water reached, no air,
    no drag, no added mass) of a 10 m line held at the winch and paid out at 2 m/s.

    From rest, the vertical momentum Σ M_i v_i of the nodes must equal the impulse of gravity on
    the deployed mass, −m g ∫ℓ(t) dt with ℓ(t) from the pay-out law (not from the model), while
    the line stays slack; and every free node, the inserted ones too, must fall at g (its inertia
    is its weight / g). The discrete model holds the winch node still: the top half-segment it
    carries (0.25–0.75 l0) is at rest while half of the paid-out material is lumped onto the
    falling node below; the difference is bounded by half a segment's weight impulse, ½ m g l0 t
    (measured: 0.61, 0.09, 0.20 of that bound at t = 0.1, 0.2, 0.3 s). A model that lost the
    paid-out mass would be off by m g ℓ̇ t²/2 (1.6 and 2.4 bounds at 0.2 and 0.3 s). Measured
    nodal acceleration: g within 8e-7.
    """
    L0, N, rate = 10.0, 40, 2.0
    sc = load_named("tank_pinned").override({
        "cable": {"length": L0, "drag_normal": 0.0, "drag_binormal": 0.0, "drag_tangential": 0.0, "added_mass": 0.0},
        "environment": {"air_density": 0.0, "current": {"speed": 0.0, "direction": [1.0, 0.0, 0.0], "ramp_time": 0.0}},
        "winch": {"position": [0.0, 0.0, 10.0], "payout": {"time": [0.0, 1.0], "length": [L0, L0 + rate]}},
        "simulation": {"duration": 0.3, "output_interval": 0.1}})
    # EA = 1 N: the internal forces stay far below the weight while the line falls
    model = LumpedModel.from_scenario(sc, "published", {"segments": N, "EA_numerical": 1.0, "damping_ratio": 0.0},
                                      static=False)
    s = np.linspace(0.0, L0, N + 1)
    r = np.zeros((N + 1, 3))
    r[:, 0] = -(L0 - s)  # horizontal, at rest, unstretched: no internal force
    r[:, 2] = 10.0
    model.set_state(r, np.zeros((N + 1, 3)), np.full(N, L0 / N))
    m, g, l0 = sc.cable.mass_per_length, model.lp.gravity, L0 / N
    t_grid = np.linspace(0.0, 0.3, 301)
    for t in (0.1, 0.2, 0.3):
        model.advance(t)
        ev = model.evaluate(np.zeros(3))
        n = model.n
        momentum = float(np.sum(ev["mass_axial"][:n] * model.v[:n, 2]))
        tt = t_grid[t_grid <= t + 1e-12]
        impulse = -m * g * float(np.trapezoid(sc.motion.length(tt), tt))
        assert abs(momentum - impulse) < 0.5 * m * g * l0 * t, (t, momentum, impulse)
        a_z = ev["force"][: n - 1, 2] / ev["mass_axial"][: n - 1]
        assert np.max(np.abs(a_z / -g - 1.0)) < FREE_FALL_TOL, (t, a_z)
    assert model.counters[0] == 2  # two nodes inserted during the fall


def test_dt_above_stability_limit_is_refused(load_named):
    """A step above ω_max Δt < 2.8 raises SolverError naming the limit; just below it runs."""
    sc = load_named("catenary_air").override({"simulation": {"duration": 1.0, "output_interval": 0.5}})
    limit = resolve_settings(sc, "published", {"segments": 40}).dt_limit
    with pytest.raises(SolverError, match="stability limit") as exc:
        run(sc, "lumped", variant="published", options={"segments": 40, "dt": 1.05 * limit})
    assert f"{limit:.6g}" in str(exc.value)
    res = run(sc, "lumped", variant="published", options={"segments": 40, "dt": 0.95 * limit})
    assert np.all(np.isfinite(res.tension))


def test_blow_up_raises_with_time_and_step(load_named):
    """Forcing an unstable step (bypassing the check) ends in SolverError with time and step, no NaN Result."""
    sc = load_named("catenary_air")
    model = _relaxed(sc, segments=40)
    model.settings = type(model.settings)(**{**model.settings.__dict__, "dt": 3.0 * model.settings.dt_limit})
    model.v[1 : model.n - 1, 2] = 0.1
    with pytest.raises(SolverError) as exc:
        model.advance(5.0)
    assert exc.value.time is not None and exc.value.step is not None


@pytest.fixture(scope="module")
def paper_pair(load_named):
    """(M1, M2 like-for-like) Results on paper_acceleration."""
    sc = load_named("paper_acceleration")
    m1 = run(sc, "shooting")
    m2 = run(sc, "lumped", variant="like-for-like", options={"segments": 30, "EA_numerical": 1e7})
    assert np.allclose(m1.time, m2.time)
    return m1, m2


def _relative_deviation(m1, m2, k):
    ref = m1.tension[:, k]
    return np.abs(m2.tension[:, k] - ref) / np.abs(ref)


def test_paper_acceleration_against_shooting_rms(paper_pair):
    """Like-for-like on paper_acceleration: RMS relative deviation of the end tensions from M1 < 5 %.

    Measured, vehicle / winch: N = 30 with EA_numerical = 1e7 N (this test) about 1 % / 0.8 %;
    the cable's EA: 1.4 % / 1.0 % at N = 30, 0.8 % / 0.8 % at N = 60.
    """
    m1, m2 = paper_pair
    for k in (0, -1):
        e = _relative_deviation(m1, m2, k)
        assert float(np.sqrt(np.mean(e**2))) < CROSS_CHECK_TOL


def test_paper_acceleration_against_shooting_max(paper_pair):
    """Like-for-like on paper_acceleration: end tensions within 5 % of M1 over the whole run.

    Measured, largest deviation vehicle / winch: N = 30 with EA_numerical = 1e7 N (this test)
    3.3 % / 2.0 %; the cable's EA: 3.9 % / 2.3 % at N = 30 (11 node insertions), 2.6 % / 2.6 % at
    N = 60 (23 insertions). Each insertion re-places the free nodes
    so the accelerations stay continuous; without that, the insertions rang the taut line by
    ±10–40 %.
    """
    m1, m2 = paper_pair
    for k in (0, -1):
        assert float(np.max(_relative_deviation(m1, m2, k))) < CROSS_CHECK_TOL


def test_run_statistics_and_declared_step(load_named):
    """result.stats: the step of the declared rule (callable before solving), 4 RK4 stages per step."""
    from tetherlab.solvers import method_spec

    sc = load_named("catenary_air").override({"simulation": {"duration": 0.4, "output_interval": 0.2}})
    opts = {"segments": 20, "EA_numerical": 1e4}
    dt, rule = method_spec("lumped").time_step(sc, "published", opts)
    assert "stability" in rule and "[simulation] dt not used" in rule
    res = run(sc, "lumped", variant="published", options=opts)
    st = res.stats
    assert st is not None and st.dt == pytest.approx(dt, rel=1e-12) and st.dt_rule == rule
    assert st.time_steps == round(0.4 / dt)
    assert st.function_evaluations == 4 * st.time_steps
    assert st.nonlinear_iterations == res.meta["relax_iterations"] > 0
    assert st.setup_wall_time > 0.0 and st.stepping_wall_time > 0.0
    assert st.warnings == []


def test_static_state_in_compression_is_refused(load_named):
    """A 1 m stiff rod (the paper's EI) arched between points 0.92 m apart carries about −150 kN:
    the no-compression chain cannot represent it, so it is refused before any stepping (#11)."""
    sc = load_named("paper_acceleration").override(
        {"cable": {"length": 1.0}, "winch": {"payout": "fixed", "position": [0.0, 0.0, -1.0]},
         "lower_end": {"position": [0.0, -0.9, -1.2], "motion": {"kind": "rest"}},
         "simulation": {"duration": 0.2, "segments": 20, "output_interval": 0.1}})
    with pytest.raises(SolverError, match="carries compression") as exc:
        run(sc, "lumped")
    assert "shooting or boxfd" in str(exc.value)


def test_relaxation_stopped_at_its_cap_is_a_warning(load_named, monkeypatch):
    """A static start that falls back to dynamic relaxation and stops at relax_time is reported in
    result.stats.warnings and meta, never only a log line (#11 item 6)."""
    from tetherlab.solvers.lumped import relax as relax_module

    monkeypatch.setattr(relax_module, "newton", lambda model, uc, max_iter=0: (False, 0))
    sc = load_named("catenary_air").override({"simulation": {"duration": 0.2, "output_interval": 0.2}})
    res = run(sc, "lumped", variant="published", options={"segments": 20, "EA_numerical": 1e4, "relax_time": 0.25})
    assert res.meta["relax_capped"] and not res.meta["relax_converged"]
    assert any("stopped at its cap" in w for w in res.stats.warnings), res.stats.warnings
    assert res.meta["warnings"] == res.stats.warnings


def test_published_static_start_converges_by_newton(load_named):
    """The flexible variant on the paper's stiff cable (true EA) starts from the flexible static state
    and its Newton solve converges (it used to stall and hit the 60-s relaxation cap, #10)."""
    sc = load_named("paper_acceleration")
    model = LumpedModel.from_scenario(sc, "published", {"segments": 30})
    info = relax(model)
    assert info["relax_method"] == "newton" and info["relax_converged"], info
    assert info["relax_iterations"] <= 15
    assert info["relax_residual"] <= 1e3 * model.settings.relax_tolerance


def test_slack_segments_are_flagged(load_named):
    """Segments that go slack during the run (no compression carried) are a warning in
    result.stats and meta["slack"]; a static catenary at rest has none."""
    base = load_named("catenary_air").override({"simulation": {"duration": 0.4, "output_interval": 0.1}})
    opts = {"segments": 20, "EA_numerical": 1e4}
    quiet = run(base, "lumped", variant="published", options=opts)
    assert quiet.stats.warnings == [] and quiet.meta["slack"]["output_times"] == 0
    # 1 m paid out in 0.4 s: the line cannot take it up, so segments go slack (measured: 9 of 20)
    fast = base.override({"winch": {"payout": {"time": [0.0, 0.4], "length": [30.0, 31.0]}}})
    res = run(fast, "lumped", variant="published", options=opts)
    slack = res.meta["slack"]
    assert slack["output_times"] > 0 and slack["min_strain"] < 0.0
    assert any("slack" in w and "no compression" in w for w in res.stats.warnings), res.stats.warnings


def test_band_solve_matches_dense_solve_and_refuses_a_singular_matrix():
    """The banded Gaussian elimination of the insertion smoothing against numpy's dense solve."""
    from tetherlab.solvers.lumped import kernels as K

    rng = np.random.default_rng(3)
    m, kl = 45, 8
    A = rng.standard_normal((m, m))
    A[np.abs(np.subtract.outer(np.arange(m), np.arange(m))) > kl] = 0.0  # band, no diagonal dominance: pivots
    b = rng.standard_normal(m)
    x = b.copy()
    assert K._band_solve(A.copy(), x, kl, kl)
    ref = np.linalg.solve(A, b)
    assert np.max(np.abs(x - ref)) < 1e-10 * np.max(np.abs(ref))
    A[:, 7] = 0.0
    assert not K._band_solve(A.copy(), b.copy(), kl, kl)


def test_an_acceleration_sees_only_the_nodes_within_reach(load_named):
    """The insertion smoothing differences nodes 2·REACH + 1 apart in one evaluation: that needs
    ∂a_k/∂r_j = 0 exactly for |k − j| > REACH (bending, clamped winch, partly wet line)."""
    from tetherlab.solvers.lumped import kernels as K

    sc = load_named("paper_acceleration")
    model = _relaxed(sc, "like-for-like", segments=14)
    assert model.ipar[K.I_BENDING] and model.ipar[K.I_CLAMP_TOP]
    n = model.n
    model.v[:n] = 0.01 * np.random.default_rng(1).standard_normal((n, 3))
    uc = np.array([0.1, 0.05, 0.0])
    args = (model.n, model.seg_len, 0.01, uc, model.lp, model.par, model.ipar, model.t_top, model.t_bot)
    a0 = np.zeros_like(model.r)
    K.accelerations(model.r, model.v, *args, a0, model._work)
    for j in range(1, n - 1):
        r = model.r.copy()
        r[j] += 1e-3
        a = np.zeros_like(model.r)
        K.accelerations(r, model.v, *args, a, model._work)
        changed = np.flatnonzero(np.any(a[:n] != a0[:n], axis=1))
        assert changed.size and changed.min() >= j - K.REACH and changed.max() <= j + K.REACH, (j, changed)


def test_insertion_smoothing_matches_dense_least_squares(load_named):
    """The colored Jacobian and banded solve give the Newton steps of the dense column-by-column
    Jacobian and least squares (the former method) to round-off."""
    from tetherlab.solvers.lumped import kernels as K

    sc = load_named("paper_acceleration")
    model = _relaxed(sc, "like-for-like", segments=14, EA_numerical=1e4)
    n, l0 = model.n, model.settings.l0
    uc = np.zeros(3)
    args = (model.n, model.seg_len, 0.0, uc, model.lp, model.par, model.ipar, model.t_top, model.t_bot)
    a_old = np.zeros_like(model.r)
    K.accelerations(model.r, model.v, *args, a_old, model._work)
    a_old[1 : n - 1] += 0.05 * np.random.default_rng(2).standard_normal((n - 2, 3))
    f = 0.7
    r_ref = model.r.copy()
    target = a_old[1 : n - 1].copy()
    target[-1] = (1.0 - f) * a_old[n - 3]
    h = 1e-7 * l0
    acc = np.zeros_like(model.r)
    for _ in range(4):
        K.accelerations(r_ref, model.v, *args, acc, model._work)
        res = (acc[1 : n - 1] - target).ravel()
        J = np.empty((res.size, res.size))
        for col in range(res.size):
            jn, cc = 1 + col // 3, col % 3
            x0 = r_ref[jn, cc]
            r_ref[jn, cc] = x0 + h
            K.accelerations(r_ref, model.v, *args, acc, model._work)
            J[:, col] = acc[1 : n - 1].ravel()
            r_ref[jn, cc] = x0 - h
            K.accelerations(r_ref, model.v, *args, acc, model._work)
            J[:, col] = (J[:, col] - acc[1 : n - 1].ravel()) / (2.0 * h)
            r_ref[jn, cc] = x0
        dx = np.linalg.lstsq(J, -res, rcond=None)[0]
        assert np.max(np.abs(dx)) < 0.05 * l0
        r_ref[1 : n - 1] += dx.reshape(-1, 3)
        if np.max(np.abs(dx)) < 1e-12 * l0:
            break
    r = model.r.copy()
    K._consistent_insertion(r, model.v, n, model.seg_len, f, a_old, 0.0, uc, model.lp, model.par, model.ipar,
                            model.t_top, model.t_bot, model._work)
    moved = np.max(np.abs(r_ref[:n] - model.r[:n]))
    assert moved > 1e-6 * l0  # a real correction
    assert np.max(np.abs(r[:n] - r_ref[:n])) < 1e-9 * moved


# ---------------------------------------------------------------------------------------
# the vehicle as a body at node 0 (issue #12, docs/vehicle.md §M2)
# ---------------------------------------------------------------------------------------

BODY_MOMENTUM_TOL = 1e-4  # relative, M Δv against the trapezoid of the recorded forces at 5-ms outputs
BODY_BALANCE_TOL = 1e-6  # |thrust + pull + F_ext| at t_start over |pull|: balanced against the discrete static pull
#: a short, soft paper case A: 10 segments, EA_numerical 1e7 N (RK4 step 1 ms), outputs every 50 ms
SHORT_PAPER = {"simulation": {"duration": 2.0, "dt": 0.05, "output_interval": 0.05}}
SHORT_PAPER_OPTIONS = {"segments": 10, "EA_numerical": 1.0e7}


def test_body_momentum_balance_is_exact_at_fine_outputs(tmp_path):
    """The recorded force on the body proper (F_node0 − m_half a) closes the body's momentum
    balance: the misfit is the trapezoid's alone (0.015 at 0.1-s outputs, 6e-5 at 5 ms: the
    held body rings at ~4 Hz after its release 0.42 m off equilibrium)."""
    import body_cases as bc
    from tetherlab.scenario import load_scenario

    sc = load_scenario(bc.held_body_scenario(tmp_path, dt=0.005, duration=1.0))  # EI = 0: one variant
    res = run(sc, "lumped")
    assert float(np.linalg.norm(res.vehicle_velocity[-1])) > 0.01  # the body moved
    assert bc.momentum_balance_error(res, sc, after=0.0) < BODY_MOMENTUM_TOL


def test_body_thrust_is_held_between_sample_instants(load_named):
    """The thrust changes only at the controller's sample instants (0.1 s), seen at 0.05-s outputs,
    and the depth-holding body starts balanced: thrust + pull ≈ 0 horizontally and vertically
    (both variants: published against the flexible static state's pull)."""
    sc = load_named("paper_acceleration_depth_hold").override(SHORT_PAPER)
    for variant in ("like-for-like", "published"):
        res = run(sc, "lumped", variant=variant, options=SHORT_PAPER_OPTIONS)
        thr = res.thrust
        odd = np.arange(1, res.time.size, 2)  # outputs half-way between two sample instants
        assert np.array_equal(thr[odd], thr[odd - 1])
        assert np.any(thr[2::2] != thr[:-2:2])  # it does change at the sample instants
        pull = res.tether_force_on_vehicle[0]
        body, p = V.body_params(sc), load_params(sc)
        R = np.empty((3, 3))
        f = np.empty(3)
        V.attitude(body, 0.0, R)
        V.external_load(body, p, 0.0, res.vehicle_position[0], res.vehicle_velocity[0], R, f)
        imbalance = np.linalg.norm(thr[0] + pull + f)
        assert imbalance < BODY_BALANCE_TOL * np.linalg.norm(pull), (variant, thr[0], pull, f)


def test_body_static_state_in_compression_runs_with_compression(load_named):
    """vehicle_drop's bent static state is a buckled rod (T < 0): like-for-like is not refused but
    carries compression (a warning says so); published starts on the flexible state (in tension)."""
    sc = load_named("vehicle_drop").override({"simulation": {"duration": 0.2}})
    res = run(sc, "lumped", variant="like-for-like", options={"segments": 20})
    assert res.meta["no_compression"] is False
    assert any("carries compression" in w for w in res.stats.warnings)
    assert float(res.tension[0, 0]) < 0.0  # the rod pushes the body at t_start, as in the shared state
    res = run(sc, "lumped", variant="published", options={"segments": 20})
    assert res.meta["no_compression"] is True
    assert not any("carries compression" in w for w in res.stats.warnings)


def test_immovable_body_is_a_pinned_lower_end(tmp_path):
    """A body of 1e12 kg does not move: node 0 stays at its start and the cable sees a pinned end."""
    import body_cases as bc
    from tetherlab.scenario import load_scenario

    path = bc.neutral_body_scenario(tmp_path, duration=1.0)
    text = path.read_text(encoding="utf-8").replace("mass = 100.0", "mass = 1.0e12")
    text = text.replace("net_buoyancy = 0.0", "net_buoyancy = 50.0")
    path.write_text(text, encoding="utf-8")
    sc = load_scenario(path)
    res = run(sc, "lumped", variant="published")
    assert float(np.max(np.abs(res.vehicle_position - res.vehicle_position[0]))) < 1e-9
    assert float(np.max(np.abs(res.vehicle_velocity))) < 1e-9


@pytest.mark.parametrize("name", ["paper_acceleration_free_depth", "paper_acceleration_depth_hold", "vehicle_drop"])
def test_shipped_body_scenarios_run_in_both_variants(load_named, name):
    """Both variants solve the three shipped body scenarios (shortened, coarse) and record the
    four vehicle series at every output, starting at rest at [lower_end] position."""
    sc = load_named(name).override({"simulation": {"duration": 0.5}})
    opts = {"segments": 10} if name == "vehicle_drop" else SHORT_PAPER_OPTIONS
    for variant in ("like-for-like", "published"):
        res = run(sc, "lumped", variant=variant, options=opts)
        for field in ("vehicle_position", "vehicle_velocity", "thrust", "tether_force_on_vehicle"):
            series = getattr(res, field)
            assert series.shape == (res.time.size, 3) and np.all(np.isfinite(series)), field
        np.testing.assert_array_equal(res.vehicle_position[0], sc.lower_end.position)
        np.testing.assert_array_equal(res.vehicle_velocity[0], 0.0)
        assert "thrust" not in res.not_modelled
