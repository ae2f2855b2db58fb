"""Tests of M3, the Ablow–Schechter box scheme (``tetherlab.solvers.boxfd.method``).

Closed forms come from :mod:`tetherlab.reference`; the scenarios are the committed ones in
``comparisons/scenarios``. Every tolerance is a named constant below.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest

from tetherlab.reference import reference_for, string_frequencies, uniform_torsion
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.scenario import load_scenario as load_scenario_file
from tetherlab.solvers import SolverError, method_spec, run, validate_options
from tetherlab.solvers.boxfd import geometry as G
from tetherlab.solvers.boxfd import method as boxfd
from tetherlab.statics import StaticState, static_state

#: relative error of the tension, point by point, and of the shape / ℓ against the elastic
#: catenary (N ≥ 40); the method's declared tolerance
TOL_CATENARY = boxfd.METHOD.tolerance
#: relative error against the two-point cable in a uniform current (tension, deflection)
TOL_CURRENT = 0.01
#: terminal angle of the free-hanging cable in a current, degrees
TOL_TERMINAL_DEG = 0.5
#: relative error of the free-hanging tension (pinned top) and of the clamped rod's resultant
#: force and moment against the closed forms of §6.6
TOL_FREE_HANGING_TENSION = 0.01
#: the tank run is extended to this time (s) and averaged over the final window (s) once settled
TANK_SETTLED_END = 45.0
TANK_SETTLED_WINDOW = 5.0
#: smallest accepted observed order in Δs where the scheme is second order
MIN_ORDER = 1.5
#: end tensions within this fraction of M1's over the whole paper_acceleration run
TOL_M1_END_TENSION = 0.05
#: the static initial state must stay put when nothing moves: relative tension change
TOL_AT_REST = 1e-8
#: relative error of the torsion moment against GJ Δγ / ℓ (the cable is curved, so M_t differs
#: from the straight-rod value by the geometric torsion θ' sin φ, measured ≈ 3e-4)
TOL_TORSION = 0.005
#: relative tension change after a pay-in / pay-out cycle once the cable has settled
TOL_SETTLED = 0.005
#: two Newton variants converged to the 1e-10 scaled step agree to this relative difference
TOL_SAME_SOLUTION = 1e-7
#: segments used for the closed-form comparisons (the task asks for N ≥ 40)
N_CLOSED_FORM = 40
#: relative error of the first string frequency (physics.md §6.4), as M2's test
TOL_FREQUENCY = 0.01
#: taut-string test: tension, N; transverse amplitude, m (small: with the paper's EA the
#: stretching of a 1 mm swing would already raise T by 8 %); time steps per period
STRING_TENSION = 100.0
STRING_AMPLITUDE = 1e-5
STRING_STEPS_PER_PERIOD = 40
#: a static start without twist: largest |M_t|, N·m (the twisted start of issue #11 had 17.65 N·m),
#: and the largest out-of-plane position and motion at rest, m (it moved 1.6 m out of plane)
TOL_NO_TORSION = 1e-6
TOL_AT_REST_POSITION = 1e-9
#: the compiled banded LU solve against scipy's on a random banded system (relative, ∞-norm)
TOL_BAND_SOLVE = 1e-12


def _static(sc: Scenario, segments: int, duration: float = 0.0) -> Scenario:
    return sc.override({"simulation": {"duration": duration, "segments": segments, "output_points": segments + 1}})


def _rel_profile_error(res: Result, ref, k: int) -> tuple[float, float]:
    """(max over the points of |T − T_ref| / T_ref, max |r − r_ref| / ℓ) at output time index k."""
    s = res.sigma * res.length[k]
    t_ref = ref.tension(s)
    e_t = float(np.max(np.abs(res.tension[k] - t_ref) / t_ref))
    e_r = float(np.max(np.linalg.norm(res.position[k] - ref.position(s), axis=1)) / res.length[k])
    return e_t, e_r


def _order(ns: list[int], errors: list[float]) -> float:
    """Least-squares slope of log(error) against log(1/N)."""
    return float(-np.polyfit(np.log(ns), np.log(errors), 1)[0])


# ---------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["catenary_air", "catenary_two_media"])
def test_catenary_static_and_at_rest(load_named: Callable[[str], Scenario], name: str) -> None:
    """Published (flexible) variant: the elastic catenary (one and two media), static and over 1 s at rest."""
    sc = _static(load_named(name), N_CLOSED_FORM, duration=1.0)
    ref = reference_for(sc)
    assert ref is not None and ref.case in ("catenary", "two_media_catenary")
    res = run(sc, "boxfd", variant="published")
    for k in range(res.time.size):
        e_t, e_r = _rel_profile_error(res, ref, k)
        assert e_t < TOL_CATENARY, f"t = {res.time[k]}: tension error {e_t:.2e}"
        assert e_r < TOL_CATENARY, f"t = {res.time[k]}: shape error {e_r:.2e}"
    # nothing moves: the refined static state is an exact discrete equilibrium
    drift = np.max(np.abs(res.tension[-1] - res.tension[0])) / np.max(res.tension[0])
    assert drift < TOL_AT_REST
    if ref.case == "two_media_catenary":
        assert abs(res.wet_length[0] - ref.scalars["s_P"]) / ref.scalars["s_P"] < TOL_CATENARY
    assert set(res.not_modelled) >= {"shear_normal", "moment_binormal", "twist"}


@pytest.mark.parametrize("name", ["catenary_two_media", "current_two_point"])
def test_default_variant_runs_a_flexible_cable(load_named: Callable[[str], Scenario], name: str) -> None:
    """#11: like-for-like (the default) on EI = GJ = 0 runs the flexible equations, as M2 does.

    Checked against the closed form point by point (two-media catenary §6.1, two-point cable
    in a current §6.5); the flexible equations are the exact EI = GJ = 0 limit of E1–E12, so
    the result is the published variant's, and the shears, moments and twist are NaN.
    """
    sc = _static(load_named(name), N_CLOSED_FORM, duration=0.5)
    assert sc.cable.is_flexible
    ref = reference_for(sc)
    assert ref is not None
    res = run(sc, "boxfd")
    assert res.meta["variant"] == "like-for-like" and res.meta["equations"] == "flexible"
    s = res.sigma * res.length[0]
    if ref.case == "two_point_current":
        t_ref = np.full(s.shape, ref.scalars["tension"])
        tol = TOL_CURRENT
    else:
        t_ref = ref.tension(s)
        tol = TOL_CATENARY
        assert np.max(np.linalg.norm(res.position[0] - ref.position(s), axis=1)) / res.length[0] < tol
    for k in range(res.time.size):
        assert float(np.max(np.abs(res.tension[k] - t_ref) / t_ref)) < tol
    published = run(sc, "boxfd", variant="published")
    assert np.array_equal(res.tension, published.tension)
    assert np.array_equal(res.position, published.position)
    nan_fields = set(PROFILE_FIELDS) - set(boxfd.METHOD.models(sc, "like-for-like"))
    assert nan_fields == set(boxfd.FLEXIBLE_NOT_MODELLED)
    assert set(res.not_modelled) >= nan_fields
    assert all(np.all(np.isnan(getattr(res, f))) for f in nan_fields)


def _taut_string(sc: Scenario, tension: float) -> StaticState:
    """A straight string between the scenario's two ends at the given tension (no scenario can
    ask for it: a cable shorter than its chord is refused, and without loads a longer one is slack)."""
    a = np.asarray(sc.lower_end.position, dtype=float)
    b = np.asarray(sc.winch.position, dtype=float)
    D = float(np.linalg.norm(b - a))
    s = np.linspace(0.0, D, 201)
    t = (b - a) / D
    return StaticState(s=s, position=a + np.outer(s / D, b - a), tangent=np.tile(t, (s.size, 1)),
                       force=np.tile(tension * t, (s.size, 1)), moment=np.zeros((s.size, 3)),
                       wet_length=D, entry_angle=math.nan, length=D)


def test_first_string_frequency(load_named: Callable[[str], Scenario]) -> None:
    """Taut string, no gravity, no drag, in water: f1 = (1/2L)√(T/μ_n) within 1 % (§6.4, as M2's test).

    The box equations impose the end velocities, not positions, so the string is started from
    a straight state at T = 100 N between the scenario's ends (cable length = chord) with the
    first mode's velocity sin(πs/L); the frequency is read from the zero crossings of the
    mid-node's transverse position. A wrong normal inertia (e.g. no added mass) is ~40 % off.
    """
    base = load_named("current_two_point")
    st = _taut_string(base, STRING_TENSION)
    D = st.length
    mu = base.cable.normal_inertia(base.environment.water_density)
    f_ref = float(string_frequencies(np.array([1]), D, STRING_TENSION, mu)[0])
    dt = 1.0 / (f_ref * STRING_STEPS_PER_PERIOD)
    N = N_CLOSED_FORM
    sc = base.override({
        "environment": {"gravity": 0.0, "current": [0.0, 0.0, 0.0]},
        "cable": {"length": D, "drag_normal": 0.0, "drag_binormal": 0.0, "drag_tangential": 0.0},
        "simulation": {"dt": dt, "duration": 2.5 / f_ref, "output_interval": dt, "segments": N, "output_points": N + 1},
    })
    pb, _ = boxfd._setup(sc, "like-for-like", validate_options(boxfd.METHOD, {}, None), st)
    X, r = boxfd._dynamic_layout(pb, boxfd._nodal_state(pb, st)[0])
    ds = np.full(N, D / N)
    s = np.linspace(0.0, D, N + 1)
    t, n, b = G.frames(X[:, 4], X[:, 5], np.zeros(N + 1))
    across = pb.P.T @ np.array([1.0, 0.0, 0.0])  # the string runs along z; swing it along x
    speed = STRING_AMPLITUDE * 2.0 * math.pi * f_ref * np.sin(math.pi * s / D)
    X[:, 1], X[:, 2], X[:, 3] = speed * (t @ across), speed * (n @ across), speed * (b @ across)
    march = boxfd._March(X1=X, r=r, ds=ds, rec=ResultRecorder(sc.sigma()))
    boxfd._march(pb, march, boxfd._time_grid(sc), progress=False, label="string")
    res = march.rec.build({})
    x = res.position[1:, N // 2, 0]
    tt = res.time[1:]
    idx = np.nonzero(np.signbit(x[1:]) != np.signbit(x[:-1]))[0]
    assert idx.size >= 4
    tz = tt[idx] - x[idx] * (tt[idx + 1] - tt[idx]) / (x[idx + 1] - x[idx])
    f = 0.5 / float(np.mean(np.diff(tz)))  # half a period between crossings
    assert abs(f / f_ref - 1.0) < TOL_FREQUENCY, f"f = {f:.5f} Hz, closed form {f_ref:.5f} Hz"


def test_run_statistics(load_named: Callable[[str], Scenario]) -> None:
    """result.stats: the step announced before solving, the steps and Newton counts of the run."""
    sc = load_named("paper_acceleration").override({"simulation": {"duration": 20.0, "segments": 20}})
    spec = method_spec("boxfd")
    dt, rule = spec.time_step(sc, "like-for-like", spec.defaults())
    assert dt == sc.simulation.dt and "[simulation] dt" in rule
    res = run(sc, "boxfd")
    st = res.stats
    assert st is not None and st.dt == dt and st.dt_rule == rule
    assert st.time_steps == round(20.0 / dt)
    assert st.nonlinear_iterations >= st.time_steps + res.meta["static_newton_iterations"]
    # each iteration evaluates the residual at least once in its line search, each Jacobian 2·nc times
    assert st.function_evaluations >= st.nonlinear_iterations + 2 * 12 * res.meta["jacobian_evaluations"]
    ell = sc.motion.length(np.array([0.0, 20.0]))
    assert st.nodes_inserted == math.floor((ell[1] - ell[0]) / (ell[0] / 20) + 0.5) >= 1
    assert st.nodes_removed == 0
    assert st.setup_wall_time > 0.0 and st.stepping_wall_time > 0.0
    assert st.warnings == []  # the ends stay on their supports (boxfd._boundary_check)


def test_rod_without_a_body_compiles_neither_the_body_nor_the_flexible_equations(
        load_named: Callable[[str], Scenario]) -> None:
    """Cold start (issue 10): a prescribed rod's run passes bp = fmark = None, so numba prunes the
    body's rows and the flexible cell equations before typing (one specialisation per case)."""
    import inspect

    from numba.core import types

    from tetherlab.solvers.boxfd.newton import newton_kernel

    sc = load_named("paper_acceleration").override({"simulation": {"duration": 0.5, "segments": 10}})
    run(sc, "boxfd")
    names = list(inspect.signature(newton_kernel.py_func).parameters)
    ib, iflex = names.index("bp"), names.index("fmark")
    assert any(isinstance(sig[ib], types.NoneType) and isinstance(sig[iflex], types.NoneType)
               for sig in newton_kernel.signatures)


def test_two_point_cable_in_current(load_named: Callable[[str], Scenario]) -> None:
    """Flexible cable between two points across a uniform current (closed form §6.5).

    The chord is vertical, so the cable passes through φ = 90°: this also exercises the
    parametrization frame (the Euler angles are measured in a frame with z_P across the flow).
    """
    sc = _static(load_named("current_two_point"), N_CLOSED_FORM, duration=0.5)
    ref = reference_for(sc)
    assert ref is not None and ref.case == "two_point_current"
    res = run(sc, "boxfd", variant="published")
    assert not np.allclose(res.meta["parametrization_frame"], np.eye(3))
    T_ref = ref.scalars["tension"]
    for k in range(res.time.size):
        assert np.max(np.abs(res.tension[k] - T_ref)) / T_ref < TOL_CURRENT
        deflection = float(np.max(res.position[k, :, 0]))  # along the flow (+x)
        assert abs(deflection - ref.scalars["max_deflection"]) / ref.scalars["max_deflection"] < TOL_CURRENT


@pytest.mark.parametrize("variant", boxfd.METHOD.variants)
def test_terminal_angle_free_hanging(load_named: Callable[[str], Scenario], variant: str) -> None:
    """Tank case, pinned top, free lower end: the straight line at the terminal angle (§6.6).

    The cable starts vertical (gimbal lock of the global Euler angles) and swings out as the
    current ramps up; averaged over the reference window its angle from the vertical and its
    tension match §6.6. The straight line is exact for any EI, so both variants must find it
    (the flexible one through its T = 0 free-end condition).
    """
    sc = load_named("tank_pinned").override(
        {"simulation": {"segments": 10, "output_points": 11, "duration": TANK_SETTLED_END}}
    )
    ref = reference_for(sc)
    assert ref is not None and ref.case == "free_hanging_current"
    res = run(sc, "boxfd", variant=variant)
    # the pinned cable is an over-damped pendulum (drag against the restoring weight and
    # current): it approaches β with a time constant of about 4 s after the 10 s ramp, still
    # 0.35° short on average over 20–30 s; compare once it has settled
    w = res.time >= TANK_SETTLED_END - TANK_SETTLED_WINDOW
    assert np.count_nonzero(w) > 10
    chord = res.position[w, -1, :] - res.position[w, 0, :]
    beta = np.degrees(np.arctan2(np.hypot(chord[:, 0], chord[:, 1]), chord[:, 2]))
    assert abs(float(np.mean(beta)) - math.degrees(ref.scalars["beta"])) < TOL_TERMINAL_DEG
    s = res.sigma * res.length[0]
    t_mean = res.tension[w].mean(axis=0)
    t_ref = ref.tension(s)
    assert np.max(np.abs(t_mean - t_ref)) / np.max(t_ref) < TOL_FREE_HANGING_TENSION
    # the free end carries no load
    assert np.max(np.abs(res.tension[:, 0])) < 1e-9 * np.max(t_ref)


def test_clamped_stiff_rod_in_current(load_named: Callable[[str], Scenario]) -> None:
    """Tank case, clamped vertical top, paper EI: resultant force s√(W² + q0²) and moment q0 s²/2 (§6.6)."""
    sc = load_named("tank_clamped").override({"simulation": {"segments": 10, "output_points": 11}})
    ref = reference_for(sc)
    assert ref is not None and ref.case == "clamped_rod_current"
    res = run(sc, "boxfd", variant="like-for-like")
    lo, hi = ref.window
    w = (res.time >= lo) & (res.time <= hi)
    s = res.sigma * res.length[0]
    f_ref = ref.fields["resultant_force"](s)
    m_ref = ref.fields["moment_magnitude"](s)
    f_sim = res.force_magnitude()[w].mean(axis=0)
    m_sim = np.hypot(res.moment_normal, res.moment_binormal)[w].mean(axis=0)
    assert np.max(np.abs(f_sim - f_ref)) / np.max(f_ref) < TOL_FREE_HANGING_TENSION
    assert np.max(np.abs(m_sim - m_ref)) / np.max(m_ref) < TOL_FREE_HANGING_TENSION


# ---------------------------------------------------------------------------------------
# observed order in Δs
# ---------------------------------------------------------------------------------------


def test_order_of_convergence_two_media(load_named: Callable[[str], Scenario]) -> None:
    """Observed order in Δs on the two-media catenary.

    physics.md §6.1 expects first order near the waterline point P. Measured here it is
    second order: the cell containing P uses its exact submerged fraction F_j, so the load
    integral over that cell is exact and only an O(Δs²) local error remains; the order
    fluctuates (1.8–2.2 between successive N) as P moves relative to the grid, so it is
    asserted on the least-squares slope over N = 20…160, for the end tensions, the nodal
    tension profile, the shape and the wet length s_P. (Linear interpolation of the nodal
    tension across the kink at P onto the Result's σ grid is first order; that is the output
    grid, not the scheme, and is avoided here by putting the output grid on the nodes.)
    """
    base = load_named("catenary_two_media")
    ref = reference_for(_static(base, 20))
    assert ref is not None and ref.case == "two_media_catenary"
    ns = [20, 40, 80, 160]
    e_end, e_field, e_shape, e_wet = [], [], [], []
    for n in ns:
        res = boxfd.solve(_static(base, n), variant="published")
        s = res.sigma * res.length[0]
        t_ref = ref.tension(s)
        e_end.append(max(abs(res.tension[0, 0] - t_ref[0]), abs(res.tension[0, -1] - t_ref[-1])))
        e_field.append(float(np.max(np.abs(res.tension[0] - t_ref))))
        e_shape.append(float(np.max(np.linalg.norm(res.position[0] - ref.position(s), axis=1))))
        e_wet.append(abs(res.wet_length[0] - ref.scalars["s_P"]))
    for what, e in (("end tension", e_end), ("tension profile", e_field), ("shape", e_shape), ("wet length", e_wet)):
        assert _order(ns, e) >= MIN_ORDER, f"{what}: errors {e}"


def test_order_of_convergence_air(load_named: Callable[[str], Scenario]) -> None:
    """One medium: the centred box scheme is second order everywhere (measured 2.00)."""
    base = load_named("catenary_air")
    ref = reference_for(_static(base, 20))
    ns = [20, 40, 80]
    e = []
    for n in ns:
        res = boxfd.solve(_static(base, n), variant="published")
        s = res.sigma * res.length[0]
        e.append(float(np.max(np.abs(res.tension[0] - ref.tension(s)))))
    assert _order(ns, e) >= MIN_ORDER


# ---------------------------------------------------------------------------------------
# failure discipline and options
# ---------------------------------------------------------------------------------------


def test_newton_failure_raises_solver_error(load_named: Callable[[str], Scenario]) -> None:
    """One Newton iteration per step cannot reach the 1e-10 scaled step once the cable moves."""
    sc = load_named("paper_acceleration").override({"simulation": {"duration": 2.0, "segments": 20}})
    with pytest.raises(SolverError) as info:
        boxfd.solve(sc, options={"max_newton": 1})
    err = info.value
    assert err.method == "boxfd"
    assert err.step is not None and err.step >= 1
    assert err.time is not None and sc.t_start < err.time <= 2.0
    assert err.residual is not None and np.isfinite(err.residual)
    assert "did not converge" in err.reason


def test_bad_options_are_refused(load_named: Callable[[str], Scenario]) -> None:
    """The shared validator refuses bad options before solving, through run and in a direct call."""
    sc = load_named("catenary_air")
    for bad, key in (({"theta_t": 0.3}, "theta_t"), ({"no_such_option": 1}, "no_such_option"),
                     ({"newton_tol": 1.0}, "newton_tol"), ({"parametrization": "polar"}, "parametrization"),
                     ({"max_newton": 2.5}, "max_newton")):
        with pytest.raises(ScenarioError, match=key) as info:
            run(sc, "boxfd", options=bad)
        assert "[methods.boxfd]" in info.value.key
        with pytest.raises(ScenarioError, match=key):
            boxfd.solve(sc, options=bad)


def test_one_stiffness_zero_is_refused_up_front(load_named: Callable[[str], Scenario]) -> None:
    """EI > 0 with GJ = 0 cannot go into the bending equations (Ω_t = M_t/GJ): refused, naming both."""
    sc = load_named("paper_compound").override({"cable": {"torsional_stiffness": 0.0}})
    with pytest.raises(SolverError, match="EI > 0 and GJ > 0") as info:
        boxfd.solve(sc, variant="like-for-like")
    assert info.value.step is None  # before any solving
    # the published variant takes it (flexible equations); no pre-run needed for that (30 s in the file)
    res = boxfd.solve(sc.override({"simulation": {"duration": 1.0, "output_interval": 0.5, "prerun": 0.0}}),
                      variant="published")
    assert res.meta["equations"] == "flexible"


def test_an_end_off_its_support_is_flagged(load_named: Callable[[str], Scenario]) -> None:
    """#11: a drift of the integrated positions beyond 1e-3 ℓ is a warning, beyond the tolerance an error."""
    sc = load_named("catenary_two_media")
    pb, st = boxfd._setup(sc, "like-for-like", validate_options(boxfd.METHOD, {}, None))
    X, r, ds, _ = boxfd._initial_state(pb, st)
    march = boxfd._March(X1=X, r=r, ds=ds, rec=ResultRecorder(sc.sigma()))
    assert boxfd._boundary_check(pb, march) == []
    march.vehicle_drift = 2e-3 * sc.cable.length
    assert any("vehicle end" in w for w in boxfd._boundary_check(pb, march))
    march.drift = 2.0 * boxfd.TOLERANCE * sc.cable.length
    with pytest.raises(SolverError, match="winch end misses its support"):
        boxfd._boundary_check(pb, march)


def test_payout_inserts_nodes_and_keeps_winch_closed(load_named: Callable[[str], Scenario]) -> None:
    """Paper acceleration, 20 s: the top-cell rule inserts nodes; the shape still closes on the winch."""
    sc = load_named("paper_acceleration").override({"simulation": {"duration": 20.0, "segments": 30}})
    res = run(sc, "boxfd", variant="like-for-like")
    ell = sc.motion.length(np.array([0.0, 20.0]))
    l0 = ell[0] / 30
    # each insertion takes l0 out of the top cell, which stays within [0.5, 1.5) l0
    expected = math.floor((ell[1] - ell[0]) / l0 + 0.5)
    assert res.meta["nodes_inserted"] == expected
    assert res.meta["shape_closure_m"] < 1e-3 * ell[1]
    assert res.meta["winch_drift_m"] < 1e-3 * ell[1]
    assert np.allclose(res.position[:, 0, :], sc.motion.vehicle_position(res.time), atol=1e-6)


# ---------------------------------------------------------------------------------------
# cross-check with M1 (shooting)
# ---------------------------------------------------------------------------------------


def test_end_tensions_agree_with_shooting(load_named: Callable[[str], Scenario]) -> None:
    """Like-for-like on paper_acceleration: end tensions within 5 % of M1 over the whole run."""
    sc = load_named("paper_acceleration")
    box = run(sc, "boxfd", variant="like-for-like")
    m1 = run(sc, "shooting")
    assert np.allclose(box.time, m1.time)
    for idx, end in ((0, "vehicle"), (-1, "winch")):
        tb, ts = box.tension[:, idx], m1.tension[:, idx]
        rel = np.max(np.abs(tb - ts) / np.abs(ts))
        assert rel < TOL_M1_END_TENSION, f"{end} end: largest relative difference {rel:.3f}"


def test_roll_gives_uniform_torsion(load_named: Callable[[str], Scenario]) -> None:
    """Paper case B (roll imposed as twist at the vehicle): M_t = GJ Δγ / ℓ along the whole cable (§6.3).

    Δγ = γ(ℓ) − γ(0) = −γ_v with the winch fixed in torsion; the twist at the vehicle follows
    the roll exactly.
    """
    sc = load_named("paper_compound").override({"simulation": {"duration": 6.0, "segments": 30}})
    res = run(sc, "boxfd", variant="like-for-like")
    gamma_v = sc.motion.roll_angle(res.time)
    assert np.allclose(res.twist[:, 0], gamma_v, atol=1e-9)
    mt_ref = uniform_torsion(sc.cable.GJ, -gamma_v, res.length)
    moving = gamma_v > 0
    assert np.count_nonzero(moving) > 5
    rel = np.abs(res.moment_torsion[moving] - mt_ref[moving, None]) / np.abs(mt_ref[moving, None])
    assert float(np.max(rel)) < TOL_TORSION


def test_pay_in_and_out_returns_to_the_static_state(load_named: Callable[[str], Scenario]) -> None:
    """Submerged catenary: haul in 3 m, hold, pay out 3 m, hold; θ_t = 0.55 damps the ringing.

    The top-cell rule removes and re-inserts the same number of nodes, and the cable settles
    back to its initial static tension profile.
    """
    table = {"time": [0.0, 2.0, 12.0, 14.0, 24.0, 40.0], "length": [30.0, 30.0, 27.0, 27.0, 30.0, 30.0]}
    sc = load_named("catenary_submerged").override({
        "winch": {"payout": table},
        "simulation": {"duration": 40.0, "dt": 0.1, "segments": 30, "output_interval": 1.0, "output_points": 31},
    })
    res = run(sc, "boxfd", variant="published", options={"theta_t": 0.55})
    # l0 = 1 m: removals at ℓ = 29.5, 28.5, 27.5 and insertions at the same lengths on the way out
    assert res.meta["nodes_removed"] == 3
    assert res.meta["nodes_inserted"] == 3
    assert res.meta["segments_final"] == 30
    rel = np.max(np.abs(res.tension[-1] - res.tension[0])) / np.max(res.tension[0])
    assert rel < TOL_SETTLED
    assert np.min(res.length) == pytest.approx(27.0, abs=1e-9)


def test_reused_jacobian_gives_the_same_solution(load_named: Callable[[str], Scenario]) -> None:
    """Modified Newton (factorisation reused across steps) converges to the same grid solution."""
    sc = load_named("paper_acceleration").override({"simulation": {"duration": 15.0, "segments": 20}})
    fresh = boxfd.solve(sc, options={"reuse_jacobian": False})
    reused = boxfd.solve(sc, options={"reuse_jacobian": True})
    assert reused.meta["jacobian_evaluations"] < fresh.meta["jacobian_evaluations"]
    assert reused.stats.function_evaluations < fresh.stats.function_evaluations
    assert reused.meta["nodes_inserted"] == fresh.meta["nodes_inserted"] >= 1
    scale = np.max(np.abs(fresh.tension))
    assert np.max(np.abs(reused.tension - fresh.tension)) / scale < TOL_SAME_SOLUTION
    assert np.max(np.abs(reused.moment_binormal - fresh.moment_binormal)) / np.max(np.abs(fresh.moment_binormal)) < TOL_SAME_SOLUTION


def test_slack_tether_under_water_starts_untwisted(load_named: Callable[[str], Scenario]) -> None:
    """Issue #11's light, slack, bending-dominated tether fully under water: the shared static state
    (from dynamic relaxation, with a warning) is an equilibrium of the rod without twist, and M3
    starts from it without twist, in the plane of the supports, and stays there at rest."""
    sc = load_named("flexible_tether").override({
        "winch": {"position": [0.0, 0.0, -1.0]},
        "lower_end": {"position": [0.0, -15.0, -9.0], "motion": {"kind": "rest"}},
        "simulation": {"duration": 2.0},
    })
    st = static_state(sc)
    res = boxfd.solve(sc)
    s = res.sigma * res.length[0]
    gap = float(np.max(np.linalg.norm(res.position[0] - st.interpolate(s)["position"], axis=1)))
    assert gap < TOL_CATENARY * sc.cable.length
    assert float(np.max(np.abs(res.moment_torsion))) < TOL_NO_TORSION
    assert float(np.max(np.abs(res.position[:, :, 0]))) < TOL_AT_REST_POSITION  # the supports' plane x = 0
    assert float(np.max(np.linalg.norm(res.position[-1] - res.position[0], axis=1))) < TOL_AT_REST_POSITION
    assert st.info["warnings"] and all(w in res.stats.warnings for w in st.info["warnings"])


def test_compiled_banded_lu_solves_like_lapack() -> None:
    """M3's compiled banded LU (LAPACK dgbtf2 with partial pivoting, transposed band) solves a
    random banded system with small diagonal entries (so that rows are swapped) as scipy does."""
    from scipy.linalg import solve_banded

    from tetherlab.solvers.boxfd import newton as NW

    rng = np.random.default_rng(7)
    n, kl, ku = 60, 5, 4
    ab = rng.standard_normal((kl + ku + 1, n))
    ab[ku] *= 1e-3  # weak diagonal: pivoting needed
    b = rng.standard_normal(n)
    lu = np.zeros((n, 2 * kl + ku + 1))
    lu[:, kl:] = ab.T  # A(i, j) at lu[j, kl + ku + i − j]
    piv = np.zeros(n, dtype=np.int64)
    assert NW.band_lu(lu, kl, ku, piv) == 0
    assert np.any(piv != np.arange(n))
    x = b.copy()
    NW.band_solve(lu, kl, ku, piv, x)
    ref = solve_banded((kl, ku), ab, b)
    assert np.max(np.abs(x - ref)) < TOL_BAND_SOLVE * np.max(np.abs(ref))


# ---------------------------------------------------------------------------------------
# the vehicle as a body (issue #12; docs/vehicle.md §M3)
# ---------------------------------------------------------------------------------------

#: the body's momentum balance is the trapezoidal rule of the recorded forces (θ_t = ½; after
#: the backward-Euler release step), so it closes to round-off, not to the issue's 1e-3
TOL_BODY_MOMENTUM = 1e-9
#: |F_teth| against √(T² + S_n² + S_b²) of the recorded profile at s = 0 (the same node values)
TOL_BODY_PULL = 1e-12


@pytest.mark.parametrize("variant", boxfd.VARIANTS)
def test_body_records_the_pull_that_moved_it(load_named: Callable[[str], Scenario], variant: str) -> None:
    """Case A with a free-depth body, 3 s, both variants: the four vehicle series at every output;
    the body is node 0 (same position), its pull is node 0's internal force, and the thrust the
    held controller output (the first sample period's is body_start's)."""
    from tetherlab import vehicle
    from tetherlab.statics import static_state

    sc = load_named("paper_acceleration_free_depth").override({"simulation": {"duration": 3.0}})
    res = run(sc, "boxfd", variant=variant)
    for name in ("vehicle_position", "vehicle_velocity", "thrust", "tether_force_on_vehicle"):
        series = getattr(res, name)
        assert series.shape == (res.time.size, 3) and np.all(np.isfinite(series)), name
    assert np.allclose(res.vehicle_position, res.position[:, 0], rtol=0.0, atol=1e-12)
    shear = np.zeros(res.time.size) if variant == "published" else np.hypot(res.shear_normal[:, 0],
                                                                            res.shear_binormal[:, 0])
    pull = np.linalg.norm(res.tether_force_on_vehicle, axis=1)
    assert np.allclose(pull, np.hypot(res.tension[:, 0], shear), rtol=TOL_BODY_PULL, atol=0.0)
    st = static_state(sc if variant == "like-for-like" else
                      sc.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0}}))
    assert np.array_equal(res.thrust[0], vehicle.body_start(sc, st.force[0]).thrust)
    assert res.vehicle_position[-1, 1] < res.vehicle_position[0, 1] - 0.02  # it follows the track (−y)


def test_body_momentum_balance_is_the_trapezoidal_rule(tmp_path) -> None:
    """vehicle_drop with dt = 0.01 s and an output at every step (pay-out, so nodes are inserted and
    the cable takes its backward-Euler restart steps): M Δv = trapezoid ∫ (F_ext + F_thr + F_teth) dt
    from the recorded series to round-off after the release step."""
    import body_cases as bc

    sc = load_scenario_file(bc.drop_scenario(tmp_path, duration=1.0))
    res = run(sc, "boxfd")
    assert res.stats.nodes_inserted > 0
    assert bc.momentum_balance_error(res, sc, after=0.01) < TOL_BODY_MOMENTUM


def test_published_variant_refuses_a_slack_flexible_tether(load_named: Callable[[str], Scenario]) -> None:
    """vehicle_drop pays out 0.5 m/s from rest: the flexible equations would need compression (the
    same with a prescribed vehicle); the error says so instead of returning a wrong state."""
    sc = load_named("vehicle_drop").override({"simulation": {"duration": 0.2}})
    with pytest.raises(SolverError, match="carry no compression"):
        run(sc, "boxfd", variant="published")


def test_body_thrust_is_the_held_controller_output(load_named: Callable[[str], Scenario]) -> None:
    """Free-depth case A, 3 s, sample_time = 2 dt, output at every step: replaying
    vehicle.controller_update on the recorded states at the sample instants gives the recorded
    thrust exactly, held over each sample period (the first one is body_start's)."""
    from tetherlab import vehicle
    from tetherlab.statics import static_state

    sc = load_named("paper_acceleration_free_depth").override({
        "lower_end": {"controller": {"kind": "track", "depth": "free", "bandwidth": 2.0, "sample_time": 0.2}},
        "simulation": {"duration": 3.0, "output_interval": 0.1},
    })
    res = run(sc, "boxfd")
    start = vehicle.body_start(sc, static_state(sc).force[0])
    b, thrust, integ = start.params, start.thrust.copy(), start.integrator.copy()
    for k, t in enumerate(res.time):
        if k > 0 and vehicle.is_sample_instant(b, sc.t_start, float(t)):
            ref_pos, ref_vel = vehicle.reference_track(sc, np.array([t]))
            vehicle.controller_update(b, float(t), res.vehicle_position[k], res.vehicle_velocity[k], ref_pos[0],
                                      ref_vel[0], integ, thrust, integ)
        assert np.array_equal(res.thrust[k], thrust), f"t = {t}"
    assert np.ptp(res.thrust[:, 1]) > 0.1  # the controller acted
