"""M4: the MuJoCo scene against closed forms, the shared loads and M1.

Every tolerance is a named constant; references come from :mod:`tetherlab.reference`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tetherlab import reference as ref
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers import SolverError, run, validate_options
from tetherlab.solvers.mujoco import method as ms
from tetherlab.statics import StaticState

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"

CATENARY_TOL = 5e-3          # sag and H vs Irvine at 41 vertices
CANTILEVER_TOL = 0.01        # tip deflection at 81 vertices vs w L⁴ / (8 EI) (measured 0.23 %)
CANTILEVER_MIN_ORDER = 0.7   # observed order of the tip error from 41 to 81 vertices (measured 0.90)
TORSION_TOL = 0.01           # M_t vs GJ φ / ℓ
WET_WEIGHT_TOL = 0.01        # tension slopes vs dry and wet weights
TERMINAL_ANGLE_TOL_DEG = 1.0
COMPILED_MASS_TOL = 1e-4     # Σ body_mass of the compiled cable bodies vs m (ℓ(t) − held length), relative
LENGTH_TOL_SEGMENTS = 0.01   # deployed length vs ℓ(t), in segment lengths
STIFFNESS_TOL = 1e-9         # compiled flex_bending EI, GJ vs the scenario's
M1_TENSION_TOL = 0.05        # end tensions vs M1 on paper_acceleration
M1_CLAMP_MOMENT_TOL = 0.05   # winch-end (clamped) bending moment vs M1 once it exceeds 100 N·m
M1_CLAMP_SHEAR_TOL = 15.0    # winch-end normal shear vs M1, N (shear from moment differences on the edges)
PATH_TOL = 1e-3              # ROV distance from its prescribed path on paper_acceleration, m
STRAIN_TOL = 1e-3            # numerical edge strain on paper_acceleration (issue: below 1e-3)


def _cable(**over: float) -> dict:
    c = {
        "length": 10.0, "diameter": 0.028, "mass_per_length": 0.95, "young_modulus": 550e9,
        "shear_modulus": 180e9, "drag_normal": 1.44, "drag_tangential": 0.15, "added_mass": 1.0,
    }
    c.update(over)
    return c


def _scenario(cable: dict, winch: dict, lower: dict, *, duration: float = 2.0, env: dict | None = None,
              segments: int = 20) -> Scenario:
    e = {"water_depth": 20.0, "water_density": 1006.0, "air_density": 1.205, "gravity": 9.81}
    e.update(env or {})
    return Scenario.from_dict({
        "name": "m4_test", "cable": cable, "environment": e, "winch": winch, "lower_end": lower,
        "simulation": {"duration": duration, "dt": 0.1, "segments": segments, "output_interval": 0.1,
                       "output_points": 41},
    })


def _compiled_mass_error(scene: ms.TetherScene, ell: float, mass_per_length: float) -> float:
    """|Σ body_mass of the compiled cable bodies / (m (ℓ − ℓ_held)) − 1|, from the model alone.

    The cable's bodies are every body named ``tether_*`` (vertex and twist bodies). A vertex
    held by the winch or the ROV carries no mass of its own: ℓ_held is half the geometric
    length of every edge next to a held vertex, read from ``flexedge_length`` (so a stale or
    missing vertex mass after a rebuild shows as a mismatch against the pay-out law ℓ(t)).
    """
    m, d = scene.model, scene.data
    mujoco.mj_kinematics(m, d)
    mujoco.mj_flex(m, d)
    names = [m.body(i).name for i in range(m.nbody)]
    total = float(np.sum(m.body_mass[[i for i, n in enumerate(names) if n.startswith("tether_")]]))
    f = scene.flex_id
    vb = m.flex_vertbodyid[m.flex_vertadr[f]:m.flex_vertadr[f] + m.flex_vertnum[f]]
    held = np.array([not names[b].startswith("tether_") for b in vb])
    le = d.flexedge_length[m.flex_edgeadr[f]:m.flex_edgeadr[f] + m.flex_edgenum[f]]
    ell_held = 0.5 * float(np.sum(le * held[:-1]) + np.sum(le * held[1:]))
    return abs(total / (mass_per_length * (ell - ell_held)) - 1.0)


# ---------------------------------------------------------------------------------------
# the rod itself
# ---------------------------------------------------------------------------------------


def test_compiled_stiffness_and_mass_match_the_scenario() -> None:
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    scene = ms.TetherScene(sc, {"vertices": 41})
    rest = scene.layout.rest
    v = scene.bend_vertex
    lsum = rest[v - 1] + rest[v]
    EI = scene.bend_rec[:, 4] * lsum
    GJ = scene.bend_rec[:, 8] * lsum
    assert np.max(np.abs(EI / sc.cable.EI - 1.0)) < STIFFNESS_TOL
    assert np.max(np.abs(GJ / sc.cable.GJ - 1.0)) < STIFFNESS_TOL
    # the mass the dynamics carry: the compiled model's cable bodies (added mass off)
    bare = ms.TetherScene(sc, {"vertices": 41, "added_mass": False}, static=scene.static)
    err = _compiled_mass_error(bare, float(sc.motion.length(sc.t_start)), sc.cable.mass_per_length)
    assert err < COMPILED_MASS_TOL, err
    # clamped winch: two vertices in the winch body, no twist joint on that stub
    assert scene.layout.vertex_bodies()[-2:] == ["winch_frame", "winch_frame"]
    assert mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_JOINT, "tether_twist") == -1


def test_catenary_air_sag_and_horizontal_tension_match_irvine() -> None:
    sc = load_scenario(SCENARIOS / "catenary_air.toml").override({"simulation": {"duration": 6.0}})
    c, env = sc.cable, sc.environment
    w = c.net_weight(env.air_density, env.gravity)
    span = float(np.linalg.norm((sc.winch.position - sc.lower_end.position)[:2]))
    cat = ref.elastic_catenary(c.length, span, 0.0, w, c.EA)
    sag_ref = ref.level_catenary_sag(c.length, cat.H, w, c.EA)
    r = run(sc, "mujoco", options={"vertices": 41, "vertex_damping": 1.0})
    z_support = float(sc.winch.position[2])
    sag = z_support - float(np.min(r.position[-1, :, 2]))
    mid = r.sigma.size // 2                      # the lowest point: tangent horizontal, T = H
    H = float(r.tension[-1, mid])
    assert abs(sag / sag_ref - 1.0) < CATENARY_TOL, (sag, sag_ref)
    assert abs(H / cat.H - 1.0) < CATENARY_TOL, (H, cat.H)


def _cantilever_tip(n_vertices: int, length: float, cable: dict, env: dict) -> float:
    """Tip deflection of a rod clamped horizontally at the 'winch', free tip, in air."""
    sc = _scenario(cable, {"position": [0.0, 0.0, 5.0], "bending": "clamped", "payout": "fixed"},
                   {"kind": "free"}, env=env, segments=n_vertices - 1)
    s = np.linspace(0.0, length, 201)
    t = np.tile([0.0, 1.0, 0.0], (s.size, 1))          # from the free tip (s = 0) to the clamp
    pos = np.asarray(sc.winch.position) + (s - length)[:, None] * t
    zero = np.zeros_like(pos)
    static = StaticState(s=s, position=pos, tangent=t, force=zero, moment=zero, wet_length=0.0,
                         entry_angle=float("nan"), length=length)
    scene = ms.TetherScene(sc, {"vertex_damping": 2.0, "dt": 0.002}, static=static)
    with ms.passive_callback(scene.callback):
        for _ in range(2500):
            scene.step(sc.t_start, hold=True)
        scene.forward()
    return float(sc.winch.position[2] - scene.vertex_positions()[0, 2])


def test_cantilever_tip_deflection_converges_to_small_deflection_formula(record_property: Callable[[str, object], None]) -> None:
    """Tip error against w L⁴/(8 EI) at 21/41/81 vertices falls at every halving with an observed
    order ≥ 0.7 (measured: errors 0.76 %, 0.44 %, 0.23 %; orders 0.79 and 0.90; 11 vertices is
    pre-asymptotic at 1.05 %). The order is recorded as the test property ``cantilever_order``."""
    length = 3.0
    cable = _cable(length=length)
    env = {"water_depth": 20.0}
    sc = _scenario(cable, {"position": [0.0, 0.0, 5.0], "bending": "clamped", "payout": "fixed"}, {"kind": "free"}, env=env)
    w = sc.cable.net_weight(sc.environment.air_density, sc.environment.gravity)
    exact = ref.Cantilever(w, sc.cable.EI, length).tip_deflection
    ns = (21, 41, 81)
    tips = np.array([_cantilever_tip(n, length, cable, env) for n in ns])
    err = np.abs(tips / exact - 1.0)
    order = math.log(err[1] / err[2]) / math.log((ns[2] - 1) / (ns[1] - 1))
    record_property("cantilever_order", order)
    record_property("cantilever_errors", [float(e) for e in err])
    assert err[0] > err[1] > err[2], (tips, exact)
    assert order >= CANTILEVER_MIN_ORDER, (err, order)
    assert err[2] < CANTILEVER_TOL, (tips, exact)


def test_torsion_rolled_rov_with_both_ends_clamped() -> None:
    ell = 10.0
    sc = _scenario(
        _cable(length=ell),
        {"position": [0.0, 0.0, 12.0], "bending": "clamped", "torsion": "fixed", "payout": "fixed"},
        {"kind": "vehicle", "position": [0.0, -0.05, 12.0 - ell + 0.0005], "bending": "clamped",
         "roll_rate": 30.0, "roll_max": 90.0, "motion": {"kind": "rest"}},
        duration=6.0,
    )
    r = run(sc, "mujoco", options={"vertices": 21, "vertex_damping": 2.0})
    phi = math.pi / 2
    expected = float(ref.uniform_torsion(sc.cable.GJ, phi, ell))
    mt = np.abs(r.moment_torsion[-1, 5:-5])
    assert np.max(np.abs(mt / expected - 1.0)) < TORSION_TOL, (mt.min(), mt.max(), expected)


def test_wet_weight_tension_slopes_in_air_and_water() -> None:
    ell = 10.0
    sc = _scenario(_cable(length=ell), {"position": [0.0, 0.0, 5.0], "bending": "pinned", "payout": "fixed"},
                   {"kind": "free"}, duration=3.0)
    r = run(sc, "mujoco", options={"vertices": 41, "vertex_damping": 2.0})
    c, env = sc.cable, sc.environment
    s = r.sigma * r.length[-1]
    z = r.position[-1, :, 2]
    T = r.tension[-1]
    water = (z < -0.5) & (s > 0.5)
    air = (z > 0.5) & (s < ell - 0.5)
    slope_w = np.polyfit(s[water], T[water], 1)[0]
    slope_a = np.polyfit(s[air], T[air], 1)[0]
    w_wet = c.net_weight(env.water_density, env.gravity)
    w_dry = c.net_weight(env.air_density, env.gravity)
    assert abs(slope_w / w_wet - 1.0) < WET_WEIGHT_TOL, (slope_w, w_wet)
    assert abs(slope_a / w_dry - 1.0) < WET_WEIGHT_TOL, (slope_a, w_dry)


def test_free_hanging_cable_settles_at_terminal_angle_in_current() -> None:
    sc = load_scenario(SCENARIOS / "tank_pinned.toml").override(
        {"environment": {"current": {"speed": 0.35, "direction": [1.0, 0.0, 0.0], "ramp_time": 2.0}},
         "simulation": {"duration": 30.0, "output_interval": 1.0}})
    r = run(sc, "mujoco", options={"vertices": 26})
    c, env = sc.cable, sc.environment
    W = c.net_weight(env.water_density, env.gravity)
    q0 = 0.5 * env.water_density * c.drag_normal * c.diameter * 0.35**2
    beta = ref.terminal_angle(W, q0)
    p = r.position[-1]
    d = p[-1] - p[0]                                   # vehicle end (free) → top
    angle = math.atan2(abs(d[0]), abs(d[2]))
    assert abs(math.degrees(angle - beta)) < TERMINAL_ANGLE_TOL_DEG, (math.degrees(angle), math.degrees(beta))


def test_payout_out_and_back_in_keeps_length_and_the_compiled_mass() -> None:
    """10 → 20 → 10 m at 1 m/s with splits and merges: the deployed length follows ℓ(t) and the
    compiled model's cable bodies carry m (ℓ(t) − ℓ_held) after every rebuild."""
    sc = _scenario(
        _cable(length=10.0),
        {"position": [0.0, 0.0, 12.0], "bending": "pinned",
         "payout": {"time": [0.0, 10.0, 20.0], "length": [10.0, 20.0, 10.0]}},
        {"kind": "free"}, duration=20.0, segments=20,
    )
    scene = ms.TetherScene(sc, {"max_strain": 1.0, "added_mass": False})
    nominal = scene.layout.nominal
    m = sc.cable.mass_per_length
    dt = scene.dt
    worst_len = worst_mass = 0.0
    checked_models = set()
    with ms.passive_callback(scene.callback):
        for k in range(1, round(20.0 / dt) + 1):
            t = k * dt
            scene.step(t)
            if k % 100 == 0:
                ell = float(sc.motion.length(t))
                worst_len = max(worst_len, abs(scene.deployed_length - ell) / nominal)
                worst_mass = max(worst_mass, _compiled_mass_error(scene, ell, m))
                checked_models.add(id(scene.model))
    assert scene.nodes_inserted >= int(10.0 / nominal) - 1     # split on the way out ...
    assert scene.nodes_removed >= int(10.0 / nominal) - 1      # ... and merged back in
    assert len(checked_models) > 10                           # the mass was checked on rebuilt models
    assert worst_len < LENGTH_TOL_SEGMENTS
    assert worst_mass < COMPILED_MASS_TOL, worst_mass
    assert abs(scene.layout.n_vertices - 21) <= 1


def _step_both(sc: Scenario, options: dict, n_steps: int) -> tuple[ms.TetherScene, ms.TetherScene]:
    """The same scenario stepped by the general Python path and by the compiled step."""
    general = ms.TetherScene(sc, options)
    compiled = ms.TetherScene(sc, options)
    dt = general.dt
    for k in range(1, n_steps + 1):
        t = k * dt
        with ms.passive_callback(general.callback):
            general.step(t)                                   # no length given: prepare/finish in Python
            general_strain = general.step_strain()
        with ms.passive_callback(compiled.callback):
            compiled.step(t, length=float(sc.motion.length(t)), length_rate=float(sc.motion.length_rate(t)))
            compiled_strain = compiled.step_strain()
        assert compiled_strain == general_strain, k
    return general, compiled


@pytest.mark.parametrize("case", ["payout_out_and_in", "paper_acceleration"])
def test_compiled_step_is_bit_identical_to_the_python_path(case: str) -> None:
    """before_step/after_step do what prepare_step/finish_step do, in the same order: the same
    bits in the state, the runtime model parameters and the readings, across splits and merges
    (free end) and with the ROV weld and a clamped winch stub (paper_acceleration)."""
    if case == "payout_out_and_in":
        sc = _scenario(
            _cable(length=10.0),
            {"position": [0.0, 0.0, 12.0], "bending": "pinned",
             "payout": {"time": [0.0, 2.0, 4.0], "length": [10.0, 12.0, 10.0]}},
            {"kind": "free"}, duration=4.0, segments=20,
        )
        options, n_steps = {"max_strain": 1.0}, 800
    else:
        sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
        options, n_steps = {"vertices": 11, "settle": 0.1}, 300
    general, compiled = _step_both(sc, options, n_steps)
    if case == "payout_out_and_in":
        assert compiled.nodes_inserted >= 3 and compiled.nodes_removed >= 3
    for name in ("qpos", "qvel", "mocap_pos", "mocap_quat"):
        assert np.array_equal(getattr(compiled.data, name), getattr(general.data, name)), name
    for name in ("flexedge_length0", "body_mass", "body_inertia", "flex_bending"):
        assert np.array_equal(getattr(compiled.model, name), getattr(general.model, name)), name
    assert np.array_equal(compiled.tension_edges, general.tension_edges)
    assert np.array_equal(compiled._T_filtered, general._T_filtered)
    assert (compiled._damping_shift, compiled._weld_lead) == (general._damping_shift, general._weld_lead)
    assert (compiled.mj_steps, compiled.newton_iterations, compiled.rebuilds) == \
        (general.mj_steps, general.newton_iterations, general.rebuilds)


def test_compiled_target_has_the_bits_of_target_pose() -> None:
    """The compiled weld target (one call per step) equals TetherScene.target_pose, i.e.
    motion.vehicle_position and the roll quaternion, bit for bit: every compiled trajectory kind,
    with and without roll, before the start, through the end of the acceleration and beyond."""
    import dataclasses
    from types import SimpleNamespace

    from tetherlab.motion import Motion, Roll, Trajectory
    from tetherlab.solvers.mujoco.target import target_law, write_target

    base = load_scenario(SCENARIOS / "paper_acceleration.toml").motion
    axis = np.array([0.3, -0.2, 0.9])
    start = np.array([1.5, -27.711, -9.0])
    trajectories = [
        base.trajectory,
        Trajectory("accelerate", start, -3.0, np.array([0.2, -1.0, 0.1]), 0.013, 0.37),
        Trajectory("uniform", start, 0.5, velocity=np.array([0.1, -0.2, 0.05])),
        Trajectory("rest", start, 0.0),
    ]
    rolls = [Roll(), Roll(math.radians(6.0), math.radians(90.0), 0.0), Roll(-0.07, math.inf, 2.0)]
    times = np.concatenate([np.linspace(-5.0, 60.0, 1301), [28.4615384615, 37.0, 40.0 + 1e-12]])
    for traj in trajectories:
        for roll in rolls:
            motion = dataclasses.replace(base, trajectory=traj, roll=roll)
            no_roll = None
            if roll.rate == 0.0:
                no_roll = np.array([math.cos(0.0 / 2), *(math.sin(0.0 / 2) * axis / np.linalg.norm(axis))])
            law = target_law(motion, no_roll, axis)
            assert law is not None
            scene = SimpleNamespace(sc=SimpleNamespace(motion=motion), _no_roll_quat=no_roll,
                                    static=SimpleNamespace(lower_tangent=axis), _roll_axis_norm=np.linalg.norm(axis))
            pos, quat = np.empty(3), np.empty(4)
            for t in times:
                want_pos, want_quat = ms.TetherScene.target_pose(scene, float(t))  # type: ignore[arg-type]
                write_target(law[0], law[1], float(t), law[2], pos, quat)
                assert np.array_equal(pos, want_pos) and np.array_equal(quat, want_quat), (traj.kind, roll, t)
    table = Trajectory("table", start, 0.0, table_time=np.array([0.0, 1.0]), table_position=np.zeros((2, 3)))
    assert target_law(dataclasses.replace(base, trajectory=table), None, axis) is None   # Python path


def test_compiled_load_callback_has_the_bits_of_the_python_one() -> None:
    """The compiled mjcb_passive (no Python per mj_step) steps paper_acceleration to the same bits
    as the Python callback, counts its calls, leaves any other MjData alone and restores the
    previous callback."""
    from tetherlab.solvers.mujoco.ccallback import _BLOCK, _ENABLED, compiled_loads

    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    options, n_steps = {"vertices": 11, "settle": 0.1}, 300
    scenes = [ms.TetherScene(sc, options), ms.TetherScene(sc, options)]
    dt = scenes[0].dt
    before = mujoco.get_mjcb_passive()
    for compiled, scene in zip((False, True), scenes):
        with ms.passive_callback(scene.callback), (compiled_loads(scene) if compiled else ms.passive_callback(
                scene.callback)) as used:
            assert used is (True if compiled else None)
            for k in range(1, n_steps + 1):
                t = k * dt
                scene.step(t, length=float(sc.motion.length(t)), length_rate=float(sc.motion.length_rate(t)))
            if compiled:   # another MjData of the same model: the installed callback leaves it alone
                other = [mujoco.MjData(scene.model) for _ in range(2)]
                mujoco.mj_forward(scene.model, other[0])
                with ms.passive_callback(None):
                    mujoco.mj_forward(scene.model, other[1])
                assert np.array_equal(other[0].qfrc_passive, other[1].qfrc_passive)
        assert mujoco.get_mjcb_passive() is before
    python, compiled_scene = scenes
    assert _BLOCK[_ENABLED] == 0
    assert compiled_scene.cb_calls == n_steps and compiled_scene.compiled_registration is None
    for name in ("qpos", "qvel", "qfrc_passive", "mocap_pos"):
        assert np.array_equal(getattr(compiled_scene.data, name), getattr(python.data, name)), name
    assert np.array_equal(compiled_scene.tension_edges, python.tension_edges)


def test_numpy_order_sum_has_numpy_bits() -> None:
    """The compiled pay-out sum reproduces np.sum (pairwise, 8-way unrolled) bit for bit."""
    from tetherlab.solvers.mujoco.rod import numpy_sum

    rng = np.random.default_rng(7)
    for n in (*range(0, 140), 255, 256, 257, 1000, 2001, 40000):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3)
        assert numpy_sum(a) == np.sum(a), n


# ---------------------------------------------------------------------------------------
# hygiene and errors (rendering and the viewer: tests/test_render.py)
# ---------------------------------------------------------------------------------------


def _sentinel(m: mujoco.MjModel, d: mujoco.MjData) -> None:  # pragma: no cover - never stepped
    return None


def test_passive_callback_is_restored_after_success_and_failure() -> None:
    sc = load_scenario(SCENARIOS / "catenary_air.toml").override({"simulation": {"duration": 0.2}})
    before = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(_sentinel)
    try:
        run(sc, "mujoco", options={"vertices": 11})
        assert mujoco.get_mjcb_passive() is _sentinel
        with pytest.raises(SolverError) as exc:
            run(sc, "mujoco", options={"vertices": 11, "max_strain": 1e-12})
        assert exc.value.time is not None and exc.value.step is not None
        assert "strain" in exc.value.reason
        assert mujoco.get_mjcb_passive() is _sentinel
    finally:
        mujoco.set_mjcb_passive(before)
    assert mujoco.get_mjcb_passive() is before


def test_scenario_dt_is_substepped_or_honoured_and_stated_in_the_stats() -> None:
    """dt 0.1 s runs as 20 substeps of 0.005 s; dt 0.001 s is honoured; 0.007 s becomes 2 × 0.0035 s.
    The rule is known before solving and the Result's stats carry the step actually used."""
    sc = load_scenario(SCENARIOS / "catenary_air.toml").override({"simulation": {"duration": 0.2}})
    given = {"vertices": 11, "settle": 0.05}
    opts = validate_options(ms.METHOD, given, "test")
    for dt_scenario, dt_used, n_sub in ((0.1, 0.005, 20), (0.001, 0.001, 1), (0.007, 0.0035, 2)):
        grid = {"dt": dt_scenario, "output_interval": dt_scenario}   # outputs on the scenario's grid
        dt, rule = ms.METHOD.time_step(sc.override({"simulation": grid}), "default", opts)
        assert abs(dt - dt_used) < 1e-15, (dt_scenario, dt)
        assert (f"{n_sub} substeps" in rule) == (n_sub > 1), rule
    fine = sc.override({"simulation": {"dt": 0.001}})
    r = run(fine, "mujoco", options=given)
    st = r.stats
    assert st.dt == 0.001 and st.dt_rule == ms.METHOD.time_step(fine, "default", opts)[1]
    assert st.time_steps == 200                               # 0.2 s at the honoured 0.001 s
    assert st.nonlinear_iterations >= st.time_steps           # MuJoCo's Newton: at least one per step
    assert st.function_evaluations >= st.time_steps           # one load evaluation per mj_step at least
    assert st.setup_wall_time > 0.0 and st.stepping_wall_time > 0.0
    assert st.rebuilds == st.nodes_inserted == st.nodes_removed == 0   # fixed pay-out
    assert any("EI" in w for w in st.warnings) == (sc.cable.EI < 0.05)


def test_rov_path_error_raises_with_time_and_value() -> None:
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml").override({"simulation": {"duration": 1.0}})
    with pytest.raises(SolverError) as exc:
        run(sc, "mujoco", options={"vertices": 21, "max_path_error": 1e-9})
    assert "prescribed path" in exc.value.reason and exc.value.time is not None


# ---------------------------------------------------------------------------------------
# cross-check with M1
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_runs() -> tuple:
    """M1 and M4 on paper_acceleration (M4 with its default options and guards)."""
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    return run(sc, "shooting"), run(sc, "mujoco")


def test_end_tensions_agree_with_m1_on_paper_acceleration(paper_runs: tuple) -> None:
    """Vehicle accelerating to 0.4 m/s with chord pay-out: both end tensions within 5 % of M1 at every
    M1 output time (measured at dt = 0.005: 1.2 % at the vehicle, 1.6 % at the winch)."""
    m1, m4 = paper_runs
    assert m4.stats.rebuilds > 10                   # the pay-out really moved the end along the cable
    assert m4.stats.rebuilds == m4.stats.nodes_inserted + m4.stats.nodes_removed
    for k in (0, -1):
        a = np.interp(m1.time, m4.time, m4.tension[:, k])
        err = np.max(np.abs(a / m1.tension[:, k] - 1.0))
        assert err < M1_TENSION_TOL, (k, err)


def test_clamped_winch_moment_and_shear_agree_with_m1(paper_runs: tuple) -> None:
    """At the clamped winch the moment is the clamp's: M_b within 5 % of M1 where |M_b| > 100 N·m
    (measured 0.2 % at 50 s) and S_n within 15 N (measured ≤ 11 N); a zero end moment gave
    M_b = 288 against 661 N·m and S_n = 1.5e4 N."""
    m1, m4 = paper_runs
    mb = np.interp(m1.time, m4.time, m4.moment_binormal[:, -1])
    big = np.abs(m1.moment_binormal[:, -1]) > 100.0
    assert big.sum() > 10
    assert np.max(np.abs(mb[big] / m1.moment_binormal[big, -1] - 1.0)) < M1_CLAMP_MOMENT_TOL
    sn = np.interp(m1.time, m4.time, m4.shear_normal[:, -1])
    assert np.max(np.abs(sn - m1.shear_normal[:, -1])) < M1_CLAMP_SHEAR_TOL


def test_rov_follows_its_path_and_strain_stays_small_on_paper_acceleration(paper_runs: tuple) -> None:
    """The weld target lead keeps the ROV on its path; the edge strain guard is not relaxed."""
    _, m4 = paper_runs
    assert m4.meta["max_path_error_m"] < PATH_TOL
    assert m4.meta["max_edge_strain"] < STRAIN_TOL


# ---------------------------------------------------------------------------------------
# the ROV as a rigid body (#12, docs/vehicle.md §M4)
# ---------------------------------------------------------------------------------------

BODY_MOMENTUM_TOL = 1e-4     # M Δv vs the trapezoid of the recorded forces, outputs at every MuJoCo step
BODY_END_FORCE_TOL = 0.02    # tether_force_on_vehicle vs the end segment's extrapolated force, × |F|
BODY_START_TOL = 1e-3        # body position at t_start vs [lower_end] position, m
ROLL_TOL = 0.05              # material twist at s = 0 (extrapolated from the edges) vs the roll, × roll_max


def _derived(tmp_path: Path, base: str, name: str, extra: str) -> Scenario:
    """A scenario file with ``base`` = a shipped one and the TOML text ``extra`` over it."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f'base = "{SCENARIOS / base}"\nname = "{name}"\n{extra}', encoding="utf-8")
    return load_scenario(path)


def test_body_momentum_balance_and_the_end_segment_force(tmp_path: Path) -> None:
    """vehicle_drop over 1 s with an output at every MuJoCo step: M Δv = ∫ ΣF dt (trapezoid) to
    1e-4 (by construction: the recorded tether force closes the body's own equation with MuJoCo's
    qacc), and that force is the end segment's force (the other methods' F(0)) within 2 %."""
    from tetherlab import vehicle
    from tetherlab.loads import load_params
    from tetherlab.result import lower_end_force

    sc = _derived(tmp_path, "vehicle_drop.toml", "drop_fine",
                  "[simulation]\nduration = 1.0\ndt = 0.005\noutput_interval = 0.005\n")
    r = run(sc, "mujoco")
    b, p = vehicle.body_params(sc), load_params(sc)
    R, M, f = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    total = np.empty_like(r.vehicle_position)
    for k, t in enumerate(r.time):
        vehicle.attitude(b, float(t), R)
        vehicle.external_load(b, p, float(t), r.vehicle_position[k], r.vehicle_velocity[k], R, f)
        total[k] = f + r.thrust[k] + r.tether_force_on_vehicle[k]
    vehicle.mass_matrix(b, p, float(r.vehicle_position[0, 2]), R, M)
    change = M @ (r.vehicle_velocity[-1] - r.vehicle_velocity[0])
    impulse = np.trapezoid(total, r.time, axis=0)
    assert np.linalg.norm(change - impulse) < BODY_MOMENTUM_TOL * np.linalg.norm(change)
    assert np.linalg.norm(r.vehicle_position[0] - np.asarray(sc.lower_end.position)) < BODY_START_TOL
    assert np.all(r.vehicle_velocity[0] == 0.0) and np.all(r.thrust == 0.0)
    late = r.time > 0.2   # after the pay-out's start (a step response of the stiff rod)
    gap = np.linalg.norm(r.tether_force_on_vehicle[late] - lower_end_force(r)[late], axis=1)
    assert np.max(gap / np.linalg.norm(r.tether_force_on_vehicle[late], axis=1)) < BODY_END_FORCE_TOL


def test_body_thrust_is_held_between_the_controller_samples(tmp_path: Path) -> None:
    """paper_acceleration_depth_hold, 21 vertices, 1 s, outputs every 0.005 s: the thrust starts at
    body_start's, changes only at t_start + k·sample_time, and the body stays on its track."""
    from tetherlab import vehicle
    from tetherlab.statics import static_state

    sc = _derived(tmp_path, "paper_acceleration_depth_hold.toml", "hold_short",
                  "[simulation]\nduration = 1.0\ndt = 0.005\noutput_interval = 0.005\n")
    r = run(sc, "mujoco", options={"vertices": 21})
    start = vehicle.body_start(sc, static_state(sc).force[0])
    np.testing.assert_array_equal(r.thrust[0], start.thrust)
    changed = np.flatnonzero(np.any(np.diff(r.thrust, axis=0) != 0.0, axis=1)) + 1
    period = start.params.sample_time
    assert changed.size > 0
    np.testing.assert_allclose(r.time[changed] / period, np.round(r.time[changed] / period), atol=1e-6)
    ref_pos, _ = vehicle.reference_track(sc, r.time)
    assert np.max(np.linalg.norm(r.vehicle_position - ref_pos, axis=1)) < 0.01


def test_clamped_body_turns_with_its_prescribed_roll(tmp_path: Path) -> None:
    """A clamped body end (vehicle_drop, clamped, rolled at 20°/s): the cable's end twist is the roll."""
    sc = _derived(tmp_path, "vehicle_drop.toml", "drop_clamped",
                  '[lower_end]\nbending = "clamped"\nroll_rate = 20.0\nroll_max = 30.0\n'
                  "[simulation]\nduration = 2.0\n")
    r = run(sc, "mujoco")
    roll = np.array([float(sc.motion.roll_angle(t)) for t in r.time])
    assert np.max(np.abs(r.twist[:, 0] - roll)) < ROLL_TOL * math.radians(30.0)
    assert np.linalg.norm(r.vehicle_position[0] - np.asarray(sc.lower_end.position)) < BODY_START_TOL
    assert r.vehicle_position[-1, 2] < r.vehicle_position[0, 2] - 0.1   # it sinks


def test_a_body_scene_stepped_without_settling_lets_go_and_runs_its_controller() -> None:
    """What the renderer and the viewer do (``TetherScene.step`` alone): the body is released at its
    first step, and the controller's clock is vehicle.is_sample_instant's on the MuJoCo step times."""
    from tetherlab import vehicle

    sc = load_scenario(SCENARIOS / "paper_acceleration_depth_hold.toml")
    scene = ms.TetherScene(sc, {"vertices": 11})
    cp = scene.coupling
    assert cp is not None and not cp.released
    grid = sc.t_start + scene.dt * np.arange(1, 400)
    assert [cp.is_sample(float(t)) for t in grid] == [bool(vehicle.is_sample_instant(cp.b, sc.t_start, float(t)))
                                                     for t in grid]
    thrust0 = cp.thrust.copy()
    with ms.passive_callback(scene.callback):
        for t in grid[:40]:
            scene.step(float(t))
    assert cp.released and scene.data.eq_active[scene.hold_id] == 0
    assert not np.array_equal(cp.thrust, thrust0)   # updated at t_start + 0.1 s and 0.2 s
