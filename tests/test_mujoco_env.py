"""M4: the dm_control environment of the tethered ROV."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tetherlab.mujoco_env import make_env
from tetherlab.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
N_STEPS = 100
SEED = 1234
PAYOUT_RATE = 4.0            # m/s: 2 m in 100 steps, so the winch adds vertices during the test
LENGTH_TOL = 1e-9            # deployed length vs the winch law, m

EXPECTED_SHAPES = {
    "rov_position": (3,),
    "rov_quaternion": (4,),
    "rov_velocity": (6,),
    "tether_tension": (1,),
    "tether_bending_moment": (1,),
    "deployed_length": (1,),
}


def test_env_steps_with_random_actions_and_matches_its_specs() -> None:
    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    env = make_env(sc, payout_rate=PAYOUT_RATE, options={"vertices": 21}, random=SEED)
    obs_spec = env.observation_spec()
    act_spec = env.action_spec()
    assert {k: v.shape for k, v in obs_spec.items()} == EXPECTED_SHAPES
    assert act_spec.shape == (6,)
    rng = np.random.default_rng(SEED)
    ts = env.reset()
    ell0 = float(ts.observation["deployed_length"][0])
    for _ in range(N_STEPS):
        a = rng.uniform(act_spec.minimum, act_spec.maximum)
        ts = env.step(a)
        for k, spec in obs_spec.items():
            spec.validate(ts.observation[k])
            assert np.all(np.isfinite(ts.observation[k])), k
    task = env.task
    dt = task.scene.dt
    assert abs(float(ts.observation["deployed_length"][0]) - (ell0 + PAYOUT_RATE * N_STEPS * dt)) < LENGTH_TOL
    assert abs(np.linalg.norm(ts.observation["rov_quaternion"]) - 1.0) < 1e-9
    assert task.scene.rebuilds >= 1                            # the winch added a vertex


def test_env_takes_a_body_scenarios_vehicle_and_keeps_it_through_rebuilds() -> None:
    """A ``[lower_end] kind = "body"`` scenario: the ROV gets the body's mass, volume and C·A, also
    in the models rebuilt by pay-out."""
    sc = load_scenario(SCENARIOS / "vehicle_drop.toml")
    body = sc.lower_end.body
    env = make_env(sc, payout_rate=PAYOUT_RATE, options={"vertices": 21}, random=SEED)
    ts = env.reset()
    for _ in range(N_STEPS):
        ts = env.step(np.zeros(6))
        assert all(np.all(np.isfinite(v)) for v in ts.observation.values())
    task = env.task
    assert task.scene.rebuilds >= 1
    assert task.scene.model.body_mass[task.scene.rov_id] == body.mass
    np.testing.assert_allclose(task._rov_numbers["drag_area"], np.asarray(body.drag_coefficients) * body.drag_areas)
    assert float(task._rov_numbers["volume"][0]) == body.displaced_volume
