"""M1 (shooting) against closed forms, its own static start-up, symmetry, options and failure.

Every closed form comes from :mod:`tetherlab.reference`; every M1 value is computed by M1's
own shooting (``shooting.static_solve`` or ``shooting.solve``), never by statics.py, which
is only the initial guess (perturbed here, so that M1 has to converge on its own).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tetherlab import reference as ref
from tetherlab.cli import main as cli_main
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError, resolve, run
from tetherlab.solvers.shooting import method as shooting
from tetherlab.statics import static_state

CATENARY_AIR_TOL = 1e-3  # level catenary in air: H, end tension, sag (issue 2)
TWO_MEDIA_TOL = 5e-3  # two-media catenary: H, end tensions, wet length
CANTILEVER_TOL = 5e-3  # small-deflection cantilever: tip deflection, root shear and moment
ELASTICA_TOL = 5e-3  # elastica EI = 5 N·m²: tip position
TORSION_TOL = 1e-3  # uniform torsion M_t = GJ Δγ / L
CURRENT_TOL = 5e-3  # two-point cable in a current, W = 0: tension, deflection, end angle
TERMINAL_ANGLE_TOL_DEG = 0.2  # free-hanging cable in a current
FREE_HANGING_TENSION_TOL = 1e-2  # tension at the observation points (straight-line closed form)
STATIC_AGREEMENT_TOL = 1e-6  # M1's static solve vs statics.static_state (relative)
SYMMETRY_TOL = 1e-6  # swapped supports (relative)
REST_DRIFT_TOL = 1e-5  # a static case stays static to the Newton tolerances (relative; 1e-8 m ≈ 3e-6 T here)
FLEX_FREE_STATIC_TOL = 1e-8  # flexible free-hanging cable in a steady current: straight line at β (§6.6, exact)
FLEX_FREE_TANK_TOL = 1e-2  # flexible tank case: tension at the observation points at the end vs §6.6 (issue 11)
STRONG_CURRENT_START_TOL = 1e-2  # M1's static start in a 2 m/s current vs the shared static state


def _wet_weight(sc: Scenario) -> float:
    return float(sc.loads.net_weight(np.array([1.0]))[0])


def _perturbed_guess(sc: Scenario, factor: float = 1.15, dangle: float = 0.02) -> dict[str, np.ndarray]:
    """Unknowns at s = 0 from the shared statics, deliberately perturbed."""
    st = static_state(sc)
    if sc.cable.EI == 0.0:
        return {"p": st.force[0] * factor, "lower_tangent": st.tangent[0]}
    return {"p": np.concatenate([st.force[0] * factor, [0.0, dangle, -dangle]]), "lower_tangent": st.tangent[0]}


# ---------------------------------------------------------------------------------------
# catenaries (flexible limit)
# ---------------------------------------------------------------------------------------


def test_level_catenary_in_air_matches_irvine(load_named):
    sc = load_named("catenary_air")
    sol = shooting.static_solve(sc, guess=_perturbed_guess(sc))
    assert sol.iterations >= 2  # it really solved from the perturbed guess
    W = float(sc.loads.net_weight(np.array([0.0]))[0])
    ell = float(sc.motion.length(sc.t_start))
    span = float(np.linalg.norm(np.asarray(sc.winch.position) - sc.lower_end.position))
    cat = ref.elastic_catenary(ell, span, 0.0, W, sc.cable.EA)
    F = sol.force
    H = np.hypot(F[:, 0], F[:, 1])
    T = np.linalg.norm(F, axis=1)
    assert np.max(np.abs(H / cat.H - 1.0)) < CATENARY_AIR_TOL
    TA, TB = cat.end_tensions
    assert abs(T[0] / TA - 1.0) < CATENARY_AIR_TOL
    assert abs(T[-1] / TB - 1.0) < CATENARY_AIR_TOL
    sag = sc.winch.position[2] - float(np.min(sol.position[:, 2]))
    assert abs(sag / ref.level_catenary_sag(ell, cat.H, W, sc.cable.EA) - 1.0) < CATENARY_AIR_TOL


def test_two_media_catenary(load_named):
    sc = load_named("catenary_two_media")
    sol = shooting.static_solve(sc, guess=_perturbed_guess(sc))
    Ww, Wa = sc.loads.net_weight(np.array([1.0, 0.0]))
    ra, rw = sc.lower_end.position, np.asarray(sc.winch.position)
    span = float(np.hypot(*(rw - ra)[:2]))
    ell = float(sc.motion.length(sc.t_start))
    cat = ref.two_media_catenary(ell, span, float(rw[2] - ra[2]), float(ra[2]), float(Ww), float(Wa), sc.cable.EA)
    T = np.linalg.norm(sol.force, axis=1)
    H = np.hypot(sol.force[:, 0], sol.force[:, 1])
    TA, TB = cat.end_tensions
    assert np.max(np.abs(H / cat.H - 1.0)) < TWO_MEDIA_TOL
    assert abs(T[0] / TA - 1.0) < TWO_MEDIA_TOL
    assert abs(T[-1] / TB - 1.0) < TWO_MEDIA_TOL
    assert abs(sol.wet_length / cat.s_P - 1.0) < TWO_MEDIA_TOL
    # the sharp switch: the wet weight acts below the waterline only (dT_z/ds jumps there)
    assert 0.0 < sol.wet_length < ell


def test_two_media_catenary_stays_put_under_time_stepping(load_named):
    # the flexible ODE of an implicit step is stiff (κℓ ≈ 80 here): multiple shooting and κ·ds ≤ 0.15
    sc = load_named("catenary_two_media")
    res = run(sc, "shooting")
    Ww, Wa = sc.loads.net_weight(np.array([1.0, 0.0]))
    ra, rw = sc.lower_end.position, np.asarray(sc.winch.position)
    cat = ref.two_media_catenary(float(sc.motion.length(0.0)), float(np.hypot(*(rw - ra)[:2])), float(rw[2] - ra[2]),
                                 float(ra[2]), float(Ww), float(Wa), sc.cable.EA)
    TA, TB = cat.end_tensions
    # the documented tolerance of the method declaration (end tensions against the closed form)
    assert np.max(np.abs(res.tension[:, 0] / TA - 1.0)) < shooting.METHOD.tolerance
    assert np.max(np.abs(res.tension[:, -1] / TB - 1.0)) < shooting.METHOD.tolerance
    assert np.max(np.abs(res.wet_length / cat.s_P - 1.0)) < TWO_MEDIA_TOL
    assert all(u.startswith("multiple") for u in res.meta["step_stats"]["shooting"])
    # run statistics: the scenario's step, every step counted, and the flexible limit's NaN policy
    st = res.stats
    n_steps = round(sc.simulation.duration / sc.simulation.dt)
    assert st.dt == sc.simulation.dt and st.dt_rule == "scenario [simulation] dt"
    assert st.time_steps == n_steps == len(res.meta["step_stats"]["iterations"])
    assert st.nonlinear_iterations >= sum(res.meta["step_stats"]["iterations"]) > 0
    assert st.function_evaluations > st.nonlinear_iterations
    assert st.setup_wall_time > 0.0 and st.stepping_wall_time > 0.0
    for name in ("shear_normal", "moment_binormal", "twist"):
        assert name in res.not_modelled and np.all(np.isnan(getattr(res, name)))


def test_two_point_current_run_within_declared_tolerance(load_named):
    sc = load_named("current_two_point")
    res = run(sc, "shooting")
    env = sc.environment
    U = float(np.linalg.norm(env.current.velocity))
    q0 = ref.normal_drag_intensity(env.water_density, sc.cable.drag_normal, sc.cable.diameter, U)
    sep = float(np.linalg.norm(np.asarray(sc.winch.position) - sc.lower_end.position))
    cf = ref.two_point_current(sc.cable.length, sep, q0)
    assert np.max(np.abs(res.tension[:, [0, -1]] / cf.tension - 1.0)) < shooting.METHOD.tolerance


def test_catenary_supports_swapped_gives_mirrored_tensions(load_named):
    sc = load_named("catenary_two_media")
    a = shooting.static_solve(sc)
    ra, rw = list(sc.lower_end.position), list(sc.winch.position)
    sw = sc.override({"lower_end": {"position": rw}, "winch": {"position": ra}})
    b = shooting.static_solve(sw)
    Ta = np.linalg.norm(a.force, axis=1)
    Tb = np.linalg.norm(b.force, axis=1)
    assert np.max(np.abs(Tb[::-1] - Ta)) < SYMMETRY_TOL * np.max(Ta)
    # mirrored shape: r_b(s) = r_a(ℓ − s)
    assert np.max(np.abs(b.position[::-1] - a.position)) < SYMMETRY_TOL * a.s[-1]
    assert abs((a.s[-1] - b.wet_length) - a.wet_length) < SYMMETRY_TOL * a.s[-1] or abs(b.wet_length - (a.s[-1] - a.wet_length)) < 1e-6


# ---------------------------------------------------------------------------------------
# bending: cantilever and elastica (per-time-node solver with custom boundary data)
# ---------------------------------------------------------------------------------------


def _cantilever_scenario(load_named, EI: float | None = None) -> Scenario:
    """2.5 m of the paper's cable, free at s = 0, root at s = ℓ under water (clamped horizontally)."""
    base = load_named("tank_pinned")
    changes: dict = {
        "environment": {"current": [0.0, 0.0, 0.0]},
        "winch": {"position": [0.0, 0.0, -1.0], "bending": "clamped"},
    }
    if EI is not None:
        changes["cable"] = {"bending_stiffness": EI, "torsional_stiffness": EI}
    return base.override(changes)


def _cantilever_guess(sc: Scenario, tip_drop: float = 0.0, tip_angle: float = 0.0) -> dict[str, np.ndarray]:
    L = sc.cable.length
    rw = np.asarray(sc.winch.position)
    return {"p": np.array([rw[0], rw[1] - L, rw[2] - tip_drop, 0.0, math.tan(tip_angle)]),
            "lower_tangent": np.array([0.0, 1.0, 0.0])}


def test_cantilever_small_deflection(load_named):
    sc = _cantilever_scenario(load_named)
    sol = shooting.static_solve(sc, upper_tangent=np.array([0.0, 1.0, 0.0]), guess=_cantilever_guess(sc))
    W = _wet_weight(sc)
    cant = ref.Cantilever(weight=W, EI=sc.cable.EI, length=sc.cable.length)
    tip_drop = sc.winch.position[2] - sol.position[0, 2]
    assert abs(tip_drop / cant.tip_deflection - 1.0) < CANTILEVER_TOL
    root = sol.loads()
    assert abs(abs(root["moment_binormal"][-1]) / cant.root_moment - 1.0) < CANTILEVER_TOL
    assert abs(abs(root["shear_normal"][-1]) / cant.root_shear - 1.0) < CANTILEVER_TOL
    # the free tip carries nothing
    assert np.linalg.norm(sol.force[0]) == 0.0 and np.linalg.norm(sol.moment[0]) == 0.0


def test_elastica_tip(load_named):
    EI_target = 5.0
    sc = None
    guess = None
    for EI in (200.0, 50.0, 20.0, 10.0, EI_target):  # continuation in EI
        sc = _cantilever_scenario(load_named, EI)
        if guess is None:
            guess = _cantilever_guess(sc)
        sol = shooting.static_solve(sc, upper_tangent=np.array([0.0, 1.0, 0.0]), guess=guess)
        guess = {"p": sol.p, "lower_tangent": np.array([0.0, 1.0, 0.0])}
    assert sc is not None
    el = ref.elastica_cantilever(_wet_weight(sc), EI_target, sc.cable.length)
    rw = np.asarray(sc.winch.position)
    tip_x = rw[1] - sol.position[0, 1]  # distance along the clamp direction (the beam points to −y)
    tip_z = sol.position[0, 2] - rw[2]
    assert abs(tip_x / el.tip_x - 1.0) < ELASTICA_TOL
    assert abs(tip_z / el.tip_z - 1.0) < ELASTICA_TOL


# ---------------------------------------------------------------------------------------
# torsion
# ---------------------------------------------------------------------------------------


def test_uniform_torsion(load_named):
    base = load_named("paper_acceleration")
    A = math.pi * 0.028**2 / 4.0
    sc = base.override({
        "cable": {"length": 10.0, "mass_per_length": 1006.0 * A},  # neutrally buoyant: straight rod
        "winch": {"position": [0.0, 0.0, -5.0], "payout": "fixed", "bending": "pinned"},
        "lower_end": {"position": [0.0, -10.0, -5.0], "motion": {"kind": "rest"}},
    })
    gamma = 0.7
    sol = shooting.static_solve(sc, lower_twist=gamma,
                                guess={"p": np.zeros(6), "lower_tangent": np.array([0.0, 1.0, 0.0])})
    Mt = sol.loads()["moment_torsion"]
    # Δγ = γ(ℓ) − γ(0) = −γ_v: M_t = GJ Ω_t = GJ Δγ/L (negative for a positive vehicle roll)
    expected = ref.uniform_torsion(sc.cable.GJ, 0.0 - gamma, 10.0)
    assert np.max(np.abs(Mt / expected - 1.0)) < TORSION_TOL
    tw = sol.twist()
    assert abs(tw[0] - gamma) < 1e-12 and abs(tw[-1]) < 1e-8
    assert np.max(np.abs(tw - gamma * (1.0 - sol.s / sol.s[-1]))) < TORSION_TOL * gamma  # linear in s


# ---------------------------------------------------------------------------------------
# current
# ---------------------------------------------------------------------------------------


def test_two_point_cable_in_current(load_named):
    sc = load_named("current_two_point")
    sol = shooting.static_solve(sc, guess=_perturbed_guess(sc, factor=1.3))
    env = sc.environment
    U = float(np.linalg.norm(env.current.velocity))
    q0 = ref.normal_drag_intensity(env.water_density, sc.cable.drag_normal, sc.cable.diameter, U)
    sep = float(np.linalg.norm(np.asarray(sc.winch.position) - sc.lower_end.position))
    cf = ref.two_point_current(sc.cable.length, sep, q0)
    T = np.linalg.norm(sol.force, axis=1)
    assert np.max(np.abs(T / cf.tension - 1.0)) < CURRENT_TOL
    assert abs(np.max(sol.position[:, 0]) / cf.max_deflection - 1.0) < CURRENT_TOL
    t0 = sol.tangent[0]
    psi0 = math.acos(abs(t0[0]))  # angle between the tangent and the flow (+x)
    assert abs(psi0 / cf.end_angle - 1.0) < CURRENT_TOL


def test_rod_run_compiles_no_flexible_branch(load_named):
    # cold start (issue 10): a rod integrates with flex = None, so numba prunes rhs's flexible
    # branch before typing; the rarely used free-tip series start is not part of integrate
    from numba.core import types

    from tetherlab.solvers.shooting import kernel as K

    sc = load_named("tank_pinned")
    assert sc.cable.EI > 0.0
    shooting.static_solve(sc)
    assert any(isinstance(sig[4], types.NoneType) for sig in K.integrate.signatures)


def test_free_hanging_terminal_angle_in_current(load_named):
    sc = load_named("tank_pinned")
    res = run(sc, "shooting")
    env = sc.environment
    U = float(np.linalg.norm(env.current.velocity))
    W = _wet_weight(sc)
    beta = ref.terminal_angle(W, ref.normal_drag_intensity(env.water_density, sc.cable.drag_normal, sc.cable.diameter, U))
    # the pinned stiff section swings toward β as a drag-damped pendulum (time constant ≈ 4 s):
    # judged at the end of the run, 20 s after the ramp
    chord = res.position[-1, -1, :] - res.position[-1, 0, :]
    beta_m1 = math.atan2(math.hypot(chord[0], chord[1]), chord[2])
    assert abs(math.degrees(beta_m1 - beta)) < TERMINAL_ANGLE_TOL_DEG
    late = res.time >= res.time[-1] - 2.0
    s_obs = np.asarray(ref.TANK_OBSERVATION_POINTS, dtype=float)
    T_ref = ref.free_hanging_tension(s_obs, W, beta, density=env.water_density,
                                     drag_tangential=sc.cable.drag_tangential,
                                     tangential_length=sc.cable.tangential_drag_length, speed=U)
    s_grid = res.sigma * sc.cable.length
    T_m1 = np.array([np.interp(s_obs, s_grid, row) for row in res.tension[late]]).mean(axis=0)
    assert np.max(np.abs(T_m1 / T_ref - 1.0)) < FREE_HANGING_TENSION_TOL
    assert res.meta["step_stats"]["shooting"]  # per-step variant recorded


# ---------------------------------------------------------------------------------------
# static start-up, rest, options, failure
# ---------------------------------------------------------------------------------------


def test_m1_static_solve_agrees_with_shared_statics(load_named):
    sc = load_named("paper_acceleration")
    sol = shooting.static_solve(sc, guess=_perturbed_guess(sc))
    assert sol.iterations >= 2
    st = static_state(sc)
    Ls, Lm = st.loads(), sol.loads()
    for name in ("tension", "shear_normal"):
        for k in (0, -1):
            assert abs(Lm[name][k] - Ls[name][k]) < STATIC_AGREEMENT_TOL * abs(Ls["tension"][k])
    assert abs(sol.wet_length - st.wet_length) < STATIC_AGREEMENT_TOL * st.length
    assert abs(sol.entry_angle - st.entry_angle) < 1e-6


def test_static_case_stays_at_rest(load_named):
    sc = load_named("paper_acceleration").override({
        "lower_end": {"motion": {"kind": "rest"}}, "winch": {"payout": "fixed"},
        "simulation": {"duration": 1.0, "output_interval": 0.1},
    })
    res = shooting.solve(sc)
    T0 = res.tension[0]
    assert np.max(np.abs(res.tension - T0[None, :])) < REST_DRIFT_TOL * np.max(T0)
    assert np.max(np.abs(res.position - res.position[0][None])) < REST_DRIFT_TOL * sc.cable.length


def test_unknown_option_is_rejected(load_named):
    sc = load_named("catenary_air")
    with pytest.raises(ScenarioError, match="no_such_option"):
        shooting.solve(sc, options={"no_such_option": 1})
    with pytest.raises(ScenarioError, match="shooting"):
        shooting.solve(sc, options={"shooting": "sideways"})


def test_failure_raises_solver_error_and_leaves_no_result(load_named, tmp_path: Path, scenario_dir: Path):
    # a single Newton iteration per step cannot follow the accelerating vehicle
    sc = load_named("paper_acceleration").override({"simulation": {"duration": 2.0}})
    opts = {"max_newton": 1, "shooting": "single"}
    with pytest.raises(SolverError) as exc:
        shooting.solve(sc, options=opts)
    err = exc.value
    msg = str(err)
    assert err.step is not None and err.step >= 1
    assert err.time == pytest.approx(err.step * sc.simulation.dt)
    assert f"step {err.step}" in msg and f"t = {err.time:.6g} s" in msg
    assert "no convergence in 1 Newton iterations" in msg and "residual norm" in msg
    assert err.residual is not None and err.residual > 1.0
    # the CLI reports it and writes nothing
    toml = tmp_path / "fail.toml"
    toml.write_text(f'base = "{(scenario_dir / "paper_acceleration.toml").as_posix()}"\n'
                    '[simulation]\nduration = 2.0\n'
                    '[methods.shooting]\nmax_newton = 1\nshooting = "single"\n')
    out = tmp_path / "x.npz"
    rc = cli_main(["run", str(toml), "--method", "shooting", "--out", str(out), "-q"])
    assert rc != 0
    assert not out.exists()
    assert not any(tmp_path.glob("x*"))


def test_options_out_of_physical_range_are_refused_before_solving(load_named):
    # issue 11: tolerances that would let the winch end miss its support by 0.5 m
    sc = load_named("paper_acceleration")
    with pytest.raises(ScenarioError, match="tol_position"):
        resolve(sc, "shooting", None, {"tol_position": 1e6, "tol_angle": 1e6})
    with pytest.raises(ScenarioError, match="tol_angle"):
        resolve(sc, "shooting", None, {"tol_angle": 0.1})
    with pytest.raises(ScenarioError, match="max_newton"):
        resolve(sc, "shooting", None, {"max_newton": -3})
    spec, _, opts = resolve(sc, "shooting", None, {"ds": 0.1})
    assert spec.time_step(sc, "default", opts) == (sc.simulation.dt, "scenario [simulation] dt")


# ---------------------------------------------------------------------------------------
# issue 11 item 5: the static start in a strong current, the flexible free-hanging cable
# ---------------------------------------------------------------------------------------


def test_static_start_in_strong_current_does_not_fail(load_named):
    # 2 m/s across the paper's geometry: the default segmentation of M1's own static solve
    # does not converge; the start retries with more segments from the shared static state
    sc = load_named("paper_acceleration").override({
        "environment": {"current": [2.0, 0.0, 0.0]},
        "simulation": {"duration": 0.2, "output_interval": 0.1},
    })
    with pytest.raises(SolverError, match="static start-up"):
        shooting.static_solve(sc)
    res = run(sc, "shooting")
    assert any(w.startswith("static start") for w in res.stats.warnings)
    st = static_state(sc)
    # the same equilibrium up to the torsion that M1's fixed winch adds to this 3D shape
    assert np.max(np.abs(res.tension[0, [0, -1]] / st.tension[[0, -1]] - 1.0)) < STRONG_CURRENT_START_TOL
    assert np.allclose(res.position[0, -1], sc.winch.position, atol=1e-6)
    assert np.allclose(res.position[0, 0], sc.lower_end.position, atol=1e-6)


def _flexible_tank(load_named, **changes) -> Scenario:
    return load_named("tank_pinned").override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0},
                                               **changes})


def test_flexible_free_hanging_static_in_current_is_the_straight_line(load_named):
    # §6.6: the straight line at β with T = s (W cos β + ½ρ C_t πd U² sin² β) is exact; M1 starts
    # the flexible ODE at the free end (F = 0) from the series F = s g(t0), t0 = g(t0)/|g(t0)|
    sc = _flexible_tank(load_named, environment={"current": {"speed": 0.35, "direction": [1.0, 0.0, 0.0],
                                                             "ramp_time": 0.0}})
    rw = np.asarray(sc.winch.position)
    sol = shooting.static_solve(sc, guess={"p": rw - np.array([0.3, 0.0, 2.4])})
    assert sol.iterations >= 2
    U = 0.35
    env = sc.environment
    W = _wet_weight(sc)
    beta = ref.terminal_angle(W, ref.normal_drag_intensity(env.water_density, sc.cable.drag_normal, sc.cable.diameter, U))
    T_ref = ref.free_hanging_tension(sol.s[1:], W, beta, density=env.water_density,
                                     drag_tangential=sc.cable.drag_tangential,
                                     tangential_length=sc.cable.tangential_drag_length, speed=U)
    T = sol.loads(np.zeros(sol.s.size))["tension"]
    assert np.max(np.abs(T[1:] / T_ref - 1.0)) < FLEX_FREE_STATIC_TOL
    angle = np.arccos(sol.tangent[:, 2])
    assert np.max(np.abs(angle - beta)) < FLEX_FREE_STATIC_TOL
    assert np.allclose(sol.position[-1], rw, atol=1e-8)


def test_flexible_free_hanging_tank_case_reaches_terminal_state(load_named):
    # issue 11: EI = 0 with a free lower end runs (no longer refused) and ends within 1 % of §6.6.
    # A quicker copy of the tank case (ramp 4 s, 24 s, Δt = 0.2 s); the full case is in the slow test
    sc = _flexible_tank(load_named, environment={"current": {"speed": 0.35, "direction": [1.0, 0.0, 0.0],
                                                             "ramp_time": 4.0}},
                        simulation={"duration": 24.0, "dt": 0.2, "output_interval": 0.2})
    res = run(sc, "shooting")
    _assert_tank_terminal(sc, res, window=2.0)
    assert set(res.not_modelled) >= {"shear_normal", "moment_normal", "twist"}


@pytest.mark.slow
def test_flexible_free_hanging_full_tank_case(load_named):
    sc = _flexible_tank(load_named)
    res = run(sc, "shooting")
    _assert_tank_terminal(sc, res, window=2.0)


def _assert_tank_terminal(sc: Scenario, res, window: float) -> None:
    env = sc.environment
    U = float(np.linalg.norm(env.current.velocity))
    W = _wet_weight(sc)
    beta = ref.terminal_angle(W, ref.normal_drag_intensity(env.water_density, sc.cable.drag_normal, sc.cable.diameter, U))
    late = res.time >= res.time[-1] - window
    s_obs = np.asarray(ref.TANK_OBSERVATION_POINTS + (sc.cable.length,), dtype=float)
    T_ref = ref.free_hanging_tension(s_obs, W, beta, density=env.water_density,
                                     drag_tangential=sc.cable.drag_tangential,
                                     tangential_length=sc.cable.tangential_drag_length, speed=U)
    s_grid = res.sigma * sc.cable.length
    T = np.array([np.interp(s_obs, s_grid, row) for row in res.tension[late]])
    assert np.max(np.abs(T / T_ref[None, :] - 1.0)) < FLEX_FREE_TANK_TOL
    chord = res.position[-1, -1] - res.position[-1, 0]
    assert abs(math.atan2(math.hypot(chord[0], chord[1]), chord[2]) - beta) < math.radians(TERMINAL_ANGLE_TOL_DEG)


def test_free_hanging_rod_with_tiny_bending_stiffness_is_refused_up_front(load_named):
    # EI = 1e-3 N·m² on the 2.5 m tank section: κℓ ≈ 220, no result in 10 minutes before; now a
    # clear refusal before any solving, naming the flexible limit as what to use instead
    sc = load_named("tank_pinned").override({"cable": {"bending_stiffness": 1e-3, "torsional_stiffness": 1e-3}})
    with pytest.raises(ScenarioError, match="bending_stiffness = 0") as exc:
        run(sc, "shooting")
    assert "[cable] bending_stiffness" in str(exc.value) and "lumped" in str(exc.value)


# ---------------------------------------------------------------------------------------
# issue 10: the compiled boundary conditions and the tabulated history
# ---------------------------------------------------------------------------------------

BOUNDARY_KERNEL_TOL = 1e-12  # compiled lower_state / end_residual vs their numpy specification (relative)


@pytest.mark.parametrize("lower", ["pinned", "clamped", "free"])
@pytest.mark.parametrize("upper", [("clamped", "fixed"), ("pinned", "swivel"), ("clamped", "swivel")])
@pytest.mark.parametrize("flexible", [False, True])
def test_compiled_boundary_conditions_match_the_numpy_specification(lower, upper, flexible):
    from tetherlab.loads import load_params
    from tetherlab.solvers.shooting.history import _NO_HISTORY
    from tetherlab.solvers.shooting.node import NodeProblem
    from tetherlab.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "paper_acceleration.toml")
    rng = np.random.default_rng(7)
    t_ref = np.array([0.1, 0.8, 0.55]) / np.linalg.norm([0.1, 0.8, 0.55])
    t_up = np.array([0.0, 0.3, 0.95]) / np.linalg.norm([0.0, 0.3, 0.95])
    pb = NodeProblem(length=30.0, n_steps=40, lower=lower, upper_bending=upper[0], upper_torsion=upper[1],
                     flexible=flexible, r_lower=np.array([0.0, -27.0, -9.0]), r_upper=np.array([0.0, 0.0, 2.0]),
                     t_lower_ref=t_ref, t_upper=t_up, twist_lower=0.3, lp=load_params(sc), par=np.zeros(7),
                     hist=_NO_HISTORY, breaks=np.zeros(0), EI=0.0 if flexible else 1.6e4, GJ=0.0 if flexible else 1.2e4,
                     force_scale=100.0, tol_position=1e-8, tol_angle=1e-9, tol_continuity=1e-10)
    for _ in range(5):
        p = rng.normal(size=pb.n_unknowns) * np.where(np.arange(pb.n_unknowns) < 3, 50.0, 0.2)
        y0 = pb.lower_state(p)
        assert np.allclose(y0, pb.lower_state_reference(p), rtol=BOUNDARY_KERNEL_TOL, atol=1e-14)
        y = y0 + rng.normal(size=y0.size)
        ref_res = pb.end_residual_reference(y)
        assert np.allclose(pb.end_residual(y), ref_res, rtol=BOUNDARY_KERNEL_TOL, atol=1e-12 * np.max(np.abs(ref_res)))
    # the compiled record follows a field changed after construction (static_solve does so)
    before = pb.end_residual(y)
    pb.tol_position = 1e-6
    assert np.allclose(pb.end_residual(y)[:3], before[:3] / 100.0, rtol=1e-12)


def _issue10_flexible_line(load_named, duration: float) -> Scenario:
    """Issue 10's flexible line: EI = GJ = 0, 30 m, winch under water, vehicle accelerating away."""
    return load_named("paper_acceleration").override({
        "cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0},
        "winch": {"position": [0.0, 0.0, -1.0]},
        "simulation": {"duration": duration, "segments": 40, "output_points": 41, "output_interval": 0.5}})


def test_flexible_line_is_segmented_for_its_inertial_kappa_without_retries(load_named):
    # κ = √(c μ_n/T)/Δt (κℓ ≈ 60 here) is the implicit step's, not bending's: the segments are
    # sized so that every step converges first time (8 segments failed at every step before)
    res = run(_issue10_flexible_line(load_named, 1.0), "shooting")
    st = res.meta["step_stats"]
    assert res.meta["kappa_l_max"] > 30.0
    assert not any("retried" in w for w in res.stats.warnings), res.stats.warnings
    assert all(u.startswith("multiple") for u in st["shooting"])
    assert max(st["iterations"]) <= 10
    assert np.all(np.isfinite(res.tension)) and np.all(res.tension > 0.0)


def test_shared_static_state_warnings_reach_the_run_statistics(load_named, monkeypatch):
    import dataclasses

    real = shooting.static_state

    def with_warning(sc, *args, **kwargs):
        st = real(sc, *args, **kwargs)
        return dataclasses.replace(st, info={**st.info, "warnings": ["statics: a test warning"]})

    monkeypatch.setattr(shooting, "static_state", with_warning)
    sc = load_named("catenary_two_media").override({"simulation": {"duration": 0.2, "output_interval": 0.1}})
    res = run(sc, "shooting")
    assert "statics: a test warning" in res.stats.warnings


# ---------------------------------------------------------------------------------------
# issue 12: a rigid-body lower end (M1's own coupling; the cross-method checks are test_body.py)
# ---------------------------------------------------------------------------------------

BODY_EQUATION_TOL = 1e-9  # the body's equation at every step, relative to the largest force in it


def _body_problem(flexible: bool):
    from tetherlab import vehicle as V
    from tetherlab.loads import load_params
    from tetherlab.scenario import load_scenario
    from tetherlab.solvers.shooting.history import _NO_HISTORY
    from tetherlab.solvers.shooting.node import NodeProblem

    sc = load_scenario(Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
                       / "paper_acceleration_free_depth.toml")
    t_ref = np.array([0.0, 0.9, -0.3]) / np.linalg.norm([0.0, 0.9, -0.3])
    pb = NodeProblem(length=30.0, n_steps=40, lower="pinned", upper_bending="clamped", upper_torsion="fixed",
                     flexible=flexible, r_lower=np.array([0.0, -27.0, -9.0]), r_upper=np.array([0.0, 0.0, 2.0]),
                     t_lower_ref=t_ref, t_upper=np.array([0.0, 0.3, 0.95]) / np.linalg.norm([0.0, 0.3, 0.95]),
                     twist_lower=0.2, lp=load_params(sc), par=np.zeros(7), hist=_NO_HISTORY, breaks=np.zeros(0),
                     EI=0.0 if flexible else 1.6e4, GJ=0.0 if flexible else 1.2e4, force_scale=100.0,
                     tol_position=1e-8, tol_angle=1e-9, tol_continuity=1e-10)
    return sc, pb, V.body_params(sc), load_params(sc)


@pytest.mark.parametrize("flexible", [False, True])
@pytest.mark.parametrize("bdf2", [False, True])
def test_body_lower_state_puts_r0_where_the_body_equation_holds(flexible, bdf2):
    """Per shot: the state at s = 0 is the vehicle's, except r(0), which solves the body's BDF step for F(0)."""
    from tetherlab import vehicle as V

    _, pb, b, lp = _body_problem(flexible)
    dt = 0.1
    alpha = np.array([1.5, -2.0, 0.5]) if bdf2 else np.array([1.0, -1.0, 0.0])
    r_hist = np.array([[0.0, -27.0, -9.0], [0.0, -26.97, -9.01]])
    v_hist = np.array([[0.0, -0.3, 0.05], [0.0, -0.28, 0.04]])
    thrust = np.array([0.0, -120.0, 0.0])
    rng = np.random.default_rng(12)
    p = rng.normal(size=pb.n_unknowns) * np.where(np.arange(pb.n_unknowns) < 3, 60.0, 0.1)
    pinned = pb.lower_state(p)
    pb.body = (b, lp, 5.0, dt, alpha, r_hist, v_hist, thrust)
    y0 = pb.lower_state(p)
    assert np.array_equal(y0[3:], pinned[3:])  # tangent, force, moment, frame: as a pinned vehicle
    F = y0[3:6] if flexible else y0[6:9]
    assert np.array_equal(F, p[0:3])
    r = y0[0:3]
    v = (alpha[0] * r + alpha[1] * r_hist[0] + alpha[2] * r_hist[1]) / dt
    a = (alpha[0] * v + alpha[1] * v_hist[0] + alpha[2] * v_hist[1]) / dt
    g = np.empty(3)
    V.residual(b, lp, 5.0, r, v, a, thrust, F, g)
    assert np.max(np.abs(g)) < BODY_EQUATION_TOL * max(np.max(np.abs(F)), np.max(np.abs(thrust)))
    assert np.allclose(pb._body_rv, np.concatenate([r, v]), rtol=0, atol=1e-12)


def test_body_run_records_the_forces_of_the_body_equation_and_the_held_thrust(load_named):
    """The recorded tether force is the one in the body's BDF equation at each step, with the
    thrust that acted over that step (the previous output's), and the recorded thrust is the
    controller's held output (ZOH), the sample taken at t_n included (docs/results.md).

    sample_time = 2 dt, so the thrust changes every second step; outputs at every step.
    """
    from tetherlab import vehicle as V
    from tetherlab.loads import load_params

    sc = load_named("paper_acceleration_free_depth").override({
        "simulation": {"duration": 3.0, "dt": 0.05, "output_interval": 0.05}})
    res = run(sc, "shooting")
    b, lp = V.body_params(sc), load_params(sc)
    t, r, v = res.time, res.vehicle_position, res.vehicle_velocity
    thrust, F = res.thrust, res.tether_force_on_vehicle
    assert float(np.max(np.abs(r[-1] - r[0]))) > 1e-3  # it moved
    dt = 0.05
    g = np.empty(3)
    for n in range(1, t.size):
        al = (1.5, -2.0, 0.5) if n >= 2 else (1.0, -1.0, 0.0)
        vn = (al[0] * r[n] + al[1] * r[n - 1] + (al[2] * r[n - 2] if n >= 2 else 0.0)) / dt
        assert np.allclose(vn, v[n], rtol=0, atol=1e-9)
        a = (al[0] * v[n] + al[1] * v[n - 1] + (al[2] * v[n - 2] if n >= 2 else 0.0)) / dt
        V.residual(b, lp, float(t[n]), r[n], v[n], a, thrust[n - 1], F[n], g)
        assert np.max(np.abs(g)) < 1e-7 * np.max(np.abs(F[n])), (t[n], g)
    # replay the controller along the recorded states: the thrust at t_n comes from the last
    # sample instant at or before t_n
    st = V.body_start(sc, static_state(sc).force[0])
    integ, held = st.integrator.copy(), st.thrust.copy()
    ref_pos, ref_vel = V.reference_track(sc, t)
    assert np.array_equal(thrust[0], held)
    for n in range(1, t.size):
        if V.is_sample_instant(b, sc.t_start, float(t[n])):
            V.controller_update(b, float(t[n]), r[n], v[n], ref_pos[n], ref_vel[n], integ, held, integ)
        assert np.allclose(thrust[n], held, rtol=1e-12, atol=1e-9), t[n]
    assert len({tuple(np.round(x, 9)) for x in thrust[1:]}) > 3  # the controller did act


def test_vertical_lower_reference_has_a_continuous_material_normal():
    """A tangent within 1e-12 of vertical: the geometric frame flips with the tilt's sign; M1's
    lower normal (projected from the reference frame) does not (the neutral body of #12 failed so)."""
    from tetherlab.loads import load_params
    from tetherlab.scenario import load_scenario
    from tetherlab.solvers.shooting.history import _NO_HISTORY
    from tetherlab.solvers.shooting.node import NodeProblem

    sc = load_scenario(Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "paper_acceleration.toml")
    pb = NodeProblem(length=10.0, n_steps=40, lower="pinned", upper_bending="pinned", upper_torsion="swivel",
                     flexible=False, r_lower=np.array([0.0, 0.0, -11.0]), r_upper=np.array([0.0, 0.0, -1.0]),
                     t_lower_ref=np.array([0.0, 0.0, 1.0]), t_upper=np.array([0.0, 0.0, 1.0]), twist_lower=0.4,
                     lp=load_params(sc), par=np.zeros(7), hist=_NO_HISTORY, breaks=np.zeros(0), EI=1.0, GJ=1.0,
                     force_scale=1.0, tol_position=1e-8, tol_angle=1e-9, tol_continuity=1e-10)
    from tetherlab.solvers.shooting.kernel import geometric_frame_1

    assert pb.vertical_reference
    e2 = pb.e_lower[1]
    y = {sgn: pb.lower_state(np.array([0.0, 0.0, 1e-6, 0.0, 0.0, sgn * 5e-12])) for sgn in (-1.0, 1.0)}
    assert np.linalg.norm(y[1.0][12:15] - y[-1.0][12:15]) < 1e-10
    n0 = {sgn: np.array(geometric_frame_1(*y[sgn][3:6])[0:3]) for sgn in (-1.0, 1.0)}
    assert np.linalg.norm(n0[1.0] - n0[-1.0]) > 1.0  # the geometric frame would have flipped
    for sgn in (-1.0, 1.0):
        p = np.array([0.0, 0.0, 1e-6, 0.0, 0.01 * sgn, 0.02])
        assert np.allclose(pb.lower_state(p), pb.lower_state_reference(p), rtol=1e-12, atol=1e-14)
    assert abs(e2 @ np.array([0.0, 1.0, 0.0])) > 0.5  # the tilt above is really about the y direction


def test_auto_mode_keeps_the_segments_of_a_retried_step_for_a_while(load_named):
    """Near kappa_l_max single shooting can fail at every step (case A after 40 s with κℓ ≈ 15):
    after a retry the next _STICKY_STEPS steps start with the retried segments, not single again."""
    from tetherlab.solvers.shooting.method import _STICKY_STEPS

    sc = load_named("paper_acceleration").override({"simulation": {"duration": 42.0, "output_interval": 1.0}})
    res = run(sc, "shooting", options={"kappa_l_max": 17.0})
    st = res.meta["step_stats"]
    retried = [float(w.split(" s:")[0].removeprefix("t = ")) for w in res.stats.warnings if "with 1 segment(s)" in w]
    assert retried, "the case no longer needs a retry: pick another"
    dt = sc.simulation.dt
    assert all(b - a > (_STICKY_STEPS - 0.5) * dt for a, b in zip(retried, retried[1:])), retried
    first = int(round(retried[0] / dt))  # step index of the first retried step (t_start = 0)
    after = st["shooting"][first: first + _STICKY_STEPS]
    assert all(u.startswith("multiple") for u in after), after
