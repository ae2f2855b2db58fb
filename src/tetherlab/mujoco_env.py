"""A dm_control environment of the tethered ROV, for people who develop ROV controllers.

The scene is the M4 MuJoCo scene (:class:`tetherlab.solvers.mujoco.method.TetherScene`) with a
**free** ROV (no prescribed path): the agent commands body-frame thrust and torque, the
tether (rod, water/air loads from :mod:`tetherlab.loads`) pulls on the vehicle, and the winch
pays out on its own law ℓ(t) = clip(ℓ0 + rate·t, ℓ_min, ℓ_max).

* actions (6,): body-frame thrust (N) and torque (N m), bounded by ``max_thrust``/``max_torque``;
* observations: ``rov_position`` (3,), ``rov_quaternion`` (4,), ``rov_velocity`` (6,)
  (world linear, body angular), ``tether_tension`` (1,) and ``tether_bending_moment`` (1,)
  at the vehicle end, ``deployed_length`` (1,).

The ROV's own buoyancy and drag come from :func:`tetherlab.loads.rigid_body_hydro` with the
numbers in ``models/rov.xml`` (documented assumptions there), or, for a ``[lower_end] kind =
"body"`` scenario, with the body's mass, displaced volume, C_i A_i and height (its added mass,
heading and controller are not used here: the agent is the controller, and the free 6-DOF ROV
keeps the model's inertia). Loads are applied through
``qfrc_applied`` in ``before_step`` (dm_control keeps the state current between steps), so no
process-global callback is involved.

Rendering back-end: this module sets no environment variable. dm_control picks its OpenGL
back-end from ``MUJOCO_GL`` when it is first imported; on a machine without a display set
``MUJOCO_GL=egl`` (or ``osmesa``) in the environment before importing this module, or
dm_control falls back to GLFW with a warning (stepping works either way; only rendering
needs the back-end).

Example
-------
>>> env = make_env("comparisons/scenarios/paper_acceleration.toml")   # doctest: +SKIP
>>> ts = env.reset(); ts = env.step(np.zeros(6))                       # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper as dm_wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs
from numpy.typing import NDArray

from tetherlab.loads import current_at, point_wet_fraction, rigid_body_hydro
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers.mujoco.method import TetherScene

FloatArray = NDArray[np.float64]

#: ROV half height used for its wet fraction (models/rov.xml frame: 0.40 m high), m
ROV_HALF_HEIGHT = 0.2


class TetherPhysics(dm_mujoco.Physics):
    """dm_control Physics of the tether scene (the model is rebuilt when the winch adds a vertex)."""


class TetheredROVTask(base.Task):
    """Thrust/torque control of the ROV on a tether with a winch law.

    Parameters
    ----------
    scenario : Scenario
        Cable, media, winch and the ROV's initial position (its prescribed motion is ignored).
    payout_rate : float
        Winch speed, m/s (positive pays out).
    length_limits : (float, float)
        ℓ_min, ℓ_max, m.
    max_thrust, max_torque : float
        Action bounds, N and N m.
    options : dict, optional
        TetherScene options.
    random : int or numpy.random.RandomState, optional
        Seed for the task (no randomisation is used beyond it).
    """

    def __init__(self, scenario: Scenario, *, payout_rate: float = 0.0, length_limits: tuple[float, float] | None = None,
                 max_thrust: float = 200.0, max_torque: float = 50.0, options: dict[str, Any] | None = None,
                 random: Any = None) -> None:
        super().__init__(random=random)
        self.scenario = scenario
        self.payout_rate = float(payout_rate)
        ell0 = float(scenario.motion.length(scenario.t_start))
        self.length_limits = length_limits or (0.5 * ell0, 2.0 * ell0)
        self.max_thrust = float(max_thrust)
        self.max_torque = float(max_torque)
        self.options = dict(options or {})
        self.scene: TetherScene | None = None
        self._physics: TetherPhysics | None = None
        self._t0 = float(scenario.t_start)
        self._rov_numbers: dict[str, FloatArray] = {}
        self._rov_half_height = ROV_HALF_HEIGHT

    # -- scene <-> physics -----------------------------------------------------------------
    def new_scene(self) -> TetherScene:
        """A fresh scene in its initial state (static shape, free ROV)."""
        scene = TetherScene(self.scenario, self.options, with_target=False)
        m = scene.model
        self._rov_numbers = {
            name: np.array(m.numeric_data[m.numeric_adr[i]: m.numeric_adr[i] + m.numeric_size[i]])
            for i, name in ((mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, f"rov_{n}"), n)
                            for n in ("volume", "drag_area", "drag_coefficient", "buoyancy_offset"))
        }
        body = self.scenario.lower_end.body if self.scenario.lower_end_body else None
        if body is not None:
            self._rov_numbers.update(
                volume=np.array([body.displaced_volume]), drag_coefficient=np.array([1.0]),
                drag_area=np.asarray(body.drag_coefficients, float) * np.asarray(body.drag_areas, float))
            if body.size is not None:
                self._rov_half_height = 0.5 * float(body.size[2])
        self._apply_body(scene)
        return scene

    def _apply_body(self, scene: TetherScene) -> None:
        """A body scenario's mass on the ROV (again after every rebuild: a rebuild compiles rov.xml's)."""
        if self.scenario.lower_end_body:
            scene.model.body_mass[scene.rov_id] = float(self.scenario.lower_end.body.mass)

    def bind(self, physics: TetherPhysics, scene: TetherScene) -> None:
        """Make the Physics run the scene's model and the scene use the Physics' data."""
        self._apply_body(scene)
        physics._reload_from_model(dm_wrapper.MjModel(scene.model))
        scene.adopt_data(physics.data.ptr)
        self.scene = scene
        self._physics = physics

        def hook(sc: TetherScene) -> None:
            self.bind(physics, sc)

        scene.rebuild_hook = hook

    def length_at(self, t: float) -> float:
        """Winch law ℓ(t), m."""
        lo, hi = self.length_limits
        ell0 = float(self.scenario.motion.length(self.scenario.t_start))
        return float(np.clip(ell0 + self.payout_rate * (t - self._t0), lo, hi))

    # -- control.Task ------------------------------------------------------------------------
    def initialize_episode(self, physics: TetherPhysics) -> None:
        self.bind(physics, self.new_scene())

    def action_spec(self, physics: TetherPhysics) -> specs.BoundedArray:
        hi = np.array([self.max_thrust] * 3 + [self.max_torque] * 3)
        return specs.BoundedArray((6,), np.float64, -hi, hi, name="thrust_torque_body")

    def before_step(self, action: FloatArray, physics: TetherPhysics) -> None:
        scene = self.scene
        assert scene is not None
        t_next = scene.time + scene.dt
        ell = self.length_at(t_next)
        rate = self.payout_rate if self.length_limits[0] < ell < self.length_limits[1] else 0.0
        scene.prepare_step(t_next, length=ell, length_rate=rate)   # may rebuild and rebind
        d = scene.data
        m = scene.model
        a = np.clip(np.asarray(action, float), -self.action_spec(physics).maximum, self.action_spec(physics).maximum)
        R = d.xmat[scene.rov_id].reshape(3, 3)
        # ROV buoyancy and drag (body frame), relative to the current
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, scene.rov_id, vel, 1)  # local frame
        centre = d.xipos[scene.rov_id]
        wet = float(point_wet_fraction(np.array([centre[2]]), self._rov_half_height)[0])
        u_c = np.array(current_at(scene.params, scene.time)) * wet   # the one current rule (loads.py)
        rel_body = vel[3:] - R.T @ u_c
        n = self._rov_numbers
        buoy, drag_b = rigid_body_hydro(rel_body, wet, float(n["volume"][0]), n["drag_area"],
                                        float(n["drag_coefficient"][0]), scene.env)
        force = R @ (a[:3] + drag_b) + buoy
        torque = R @ a[3:]
        d.qfrc_applied[:] = 0.0
        buoy_point = d.xpos[scene.rov_id] + R @ (n["buoyancy_offset"] + np.array([0.30, 0.0, -0.25]))
        mujoco.mj_applyFT(m, d, buoy, np.zeros(3), buoy_point, scene.rov_id, d.qfrc_applied)
        mujoco.mj_applyFT(m, d, force - buoy, torque, centre, scene.rov_id, d.qfrc_applied)
        scene.add_loads(m, d, d.qfrc_applied)
        self._t_next = t_next

    def after_step(self, physics: TetherPhysics) -> None:
        assert self.scene is not None
        self.scene.finish_step(self._t_next)

    def get_observation(self, physics: TetherPhysics) -> dict[str, FloatArray]:
        scene = self.scene
        assert scene is not None
        d = scene.data
        q = d.qpos[scene.rov_qadr:scene.rov_qadr + 7]
        v = d.qvel[scene.rov_dadr:scene.rov_dadr + 6]
        loads = scene.internal_loads()
        Mv = loads["moment_vertex"]
        k = 1 if Mv.shape[0] > 2 else 0
        return {
            "rov_position": np.array(q[:3], float),
            "rov_quaternion": np.array(q[3:7], float),
            "rov_velocity": np.array(v, float),
            "tether_tension": np.array([scene.tension_edges[0]], float),
            "tether_bending_moment": np.array([float(np.linalg.norm(Mv[k]))], float),
            "deployed_length": np.array([scene.deployed_length], float),
        }

    def get_reward(self, physics: TetherPhysics) -> float:
        """No task objective here: 0 (controller developers wrap the env with their own reward)."""
        return 0.0


def make_env(scenario: Scenario | str | Path, *, time_limit: float = 60.0, payout_rate: float = 0.0,
             options: dict[str, Any] | None = None, random: Any = None, **task_kw: Any) -> control.Environment:
    """Build the dm_control environment.

    Parameters
    ----------
    scenario : Scenario or path
    time_limit : float
        Episode length, s.
    payout_rate : float
        Winch speed, m/s.
    options : dict, optional
        TetherScene options (``vertices``, ``dt`` (the largest MuJoCo step), …; ``mujoco.method.METHOD.options``).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    task = TetheredROVTask(sc, payout_rate=payout_rate, options=options, random=random, **task_kw)
    scene = task.new_scene()
    physics = TetherPhysics.from_model(dm_wrapper.MjModel(scene.model))
    task.scene = scene
    return control.Environment(physics, task, time_limit=time_limit, n_sub_steps=1)
