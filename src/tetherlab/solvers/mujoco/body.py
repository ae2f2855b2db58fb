"""The ROV as a free body in the MuJoCo scene (``[lower_end] kind = "body"``; private to M4).

docs/vehicle.md §M4. The body has three world-axis slide joints (its attitude is prescribed:
heading ψ and roll γ(t) as :func:`tetherlab.vehicle.attitude`; a clamped end's stub turns with
the cable's end twist as for a prescribed vehicle, through a ball joint reset every step):

* MuJoCo mass: m plus the cable mass of the vertices the body holds (the half segment at
  s = 0, a cable load like M2's half segment), gravity-compensated; the slides' armature is
  the diagonal of (ρ(F)/ρ_w) R diag(m_a) Rᵀ (``model.dof_armature``, refreshed in the load
  callback: it applies from the next step); an off-diagonal part enters as −M_off a with the
  previous step's acceleration (zero for a heading that is a multiple of 90° without roll).
* Loads: :func:`body_loads`, the load callback's one compiled call: the cable's loads
  (:func:`~tetherlab.solvers.mujoco.loads.passive_loads`, i.e.
  :func:`tetherlab.loads.distributed_load`), those of the held vertices onto the slides, and
  :func:`tetherlab.vehicle.external_load` (weight, buoyancy, drag, wet fraction) + the held
  thrust on the slides.
* Controller: :func:`tetherlab.vehicle.controller_update` at the sample instants
  (:func:`tetherlab.vehicle.is_sample_instant` on the MuJoCo step times), from the state at
  that instant; :func:`tetherlab.vehicle.body_start` gives the first period's thrust and the
  integrators.
* The tether's force on the body (the Result's ``tether_force_on_vehicle``) is derived from
  the body's own equation, F_teth = M ā − F_ext − F_thr, with M = :func:`vehicle.mass_matrix`
  and ā the mean of MuJoCo's accelerations (qacc = (v⁺ − v)/h) of the step that ends and the
  step that starts at the output time (one-sided at t_start, where the body was held). Summed
  over the steps this is exactly the body's momentum change, and it is the rod's reaction on
  the body proper: edge 0's force plus the held half segment's loads minus its inertia.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab import vehicle
from tetherlab.loads import LoadParams, medium_density
from tetherlab.solvers.mujoco.build import BodyBuild
from tetherlab.solvers.mujoco.loads import passive_loads, vertex_added_mass
from tetherlab.vehicle import BodyParams

if TYPE_CHECKING:  # pragma: no cover
    from tetherlab.scenario import Scenario
    from tetherlab.statics import StaticState

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)
def body_loads(p: LoadParams, t: float, xpos: FloatArray, xmat: FloatArray, vertex_body: NDArray[np.int32],
               vertex_local: FloatArray, qvel: FloatArray, free: NDArray[np.int64], free_dof: NDArray[np.int64],
               held: NDArray[np.int64], held_velocity: FloatArray, rest: FloatArray, damping: float, X: FloatArray,
               V: FloatArray, vertex_force: FloatArray, out: FloatArray, b: BodyParams, rov_body: int,
               rov_dof: NDArray[np.int64], thrust: FloatArray, qacc: FloatArray, armature: FloatArray,
               work: FloatArray, body_damping: float) -> None:
    """The load callback of a body scenario: cable loads, the body's loads and thrust, into ``out``.

    Parameters
    ----------
    p, t, xpos … vertex_force
        As :func:`~tetherlab.solvers.mujoco.loads.passive_loads` (``held_velocity`` (6,) is
        written here: the body translates only).
    out : ndarray, shape (nv,)
        ``qfrc_passive``, added to.
    b : BodyParams
    rov_body : int
        The body's MuJoCo id (its origin is the body centre and the attachment point).
    rov_dof : ndarray, shape (3,)
        The x, y, z slide dofs.
    thrust : ndarray, shape (3,)
        The held thrust, N, world.
    qacc : ndarray, shape (nv,)
        ``data.qacc`` (the previous step's acceleration: the off-diagonal added-mass force).
    armature : ndarray, shape (nv,)
        ``model.dof_armature``: the slides' entries are set to the added-mass diagonal.
    work : ndarray, shape (5, 3)
        Output: rows 0–2 the attitude R (3, 3), row 3 F_ext (N), row 4 the body position (m).
    body_damping : float
        −c v on the body, N s/m (the last part of the settling phase only; 0 otherwise).
    """
    for k in range(3):
        held_velocity[k] = 0.0
        held_velocity[3 + k] = qvel[rov_dof[k]]
    origin = xpos[rov_body]
    passive_loads(p, t, xpos, xmat, vertex_body, vertex_local, qvel, free, free_dof, held, origin, held_velocity,
                  rest, damping, X, V, vertex_force, out)
    for j in range(held.shape[0]):
        for k in range(3):
            out[rov_dof[k]] += vertex_force[held[j], k]
    R = work[0:3]
    vehicle.attitude(b, t, R)
    pos = work[4]
    vel = np.empty(3)
    for k in range(3):
        pos[k] = origin[k]
        vel[k] = qvel[rov_dof[k]]
    f = work[3]
    vehicle.external_load(b, p, t, pos, vel, R, f)
    F = vehicle.wet_fraction(b, pos[2])
    scale = medium_density(p.water_density, p.air_density, F) / p.water_density
    ma = (b.added_mass_x, b.added_mass_y, b.added_mass_z)
    for i in range(3):
        s = 0.0
        for j in range(3):
            mij = 0.0
            for k in range(3):
                mij += R[i, k] * ma[k] * R[j, k]
            if i == j:
                armature[rov_dof[i]] = scale * mij
            else:
                s += scale * mij * qacc[rov_dof[j]]
        out[rov_dof[i]] += f[i] + thrust[i] - s - body_damping * vel[i]


def roll_quaternion(axis: FloatArray, angle: float) -> FloatArray:
    """(w, x, y, z) of a rotation by ``angle`` (rad) about the unit ``axis``."""
    return np.array([math.cos(0.5 * angle), *(math.sin(0.5 * angle) * axis)])


class BodyCoupling:
    """The body's records, controller state and the per-output measurement (one per run).

    Parameters
    ----------
    scenario : Scenario
        A ``[lower_end] kind = "body"`` scenario.
    static : StaticState
        The shared static state (its ``force[0]`` starts the controller, :func:`vehicle.body_start`).
    """

    def __init__(self, scenario: "Scenario", static: "StaticState") -> None:
        start = vehicle.body_start(scenario, static.force[0])
        self.b: BodyParams = start.params
        self.p: LoadParams = start.loads
        self.start = np.asarray(start.position, float).copy()
        #: the held thrust, N (world); the compiled callback reads this array
        self.thrust = np.ascontiguousarray(start.thrust, dtype=float).copy()
        #: the controller's integrator state for the next sample instant
        self.integrator = np.ascontiguousarray(start.integrator, dtype=float).copy()
        self.t_start = float(scenario.t_start)
        self.scenario = scenario
        self.work = np.zeros((5, 3))
        self.held_velocity = np.zeros(6)
        self.released = False
        #: damping on the body while it settles free (N s/m; set by the settling phase)
        self.settle_damping = 0.0
        self._R = np.empty((3, 3))
        self._M = np.empty((3, 3))
        self._f = np.empty(3)

    def build(self, held_share: FloatArray, held_z: FloatArray, diameter: float, with_added: bool,
              hold_solref: float, clamped: bool) -> BodyBuild:
        """The builder's numbers: m + the held vertices' cable (and added) mass, the armature.

        Parameters
        ----------
        held_share : ndarray, shape (n_held,)
            Cable length each held vertex represents, m.
        held_z : ndarray, shape (n_held,)
            Their heights, m (wet fraction of their added mass).
        """
        mass = self.b.mass + self.p.mass_per_length * float(np.sum(held_share))
        if with_added and held_share.size:
            mass += float(np.sum(vertex_added_mass(self.p, np.asarray(held_z, float), 0.5 * diameter,
                                                   np.asarray(held_share, float))))
        vehicle.attitude(self.b, self.t_start, self._R)
        vehicle.mass_matrix(self.b, self.p, float(self.start[2]), self._R, self._M)
        arm = np.diag(self._M).copy() - self.b.mass
        return BodyBuild(mass=mass, armature=arm, start=self.start.copy(), ball=clamped, hold_solref=hold_solref)

    def is_sample(self, t: float) -> bool:
        """:func:`vehicle.is_sample_instant` (the same arithmetic, in Python: no compiled call per
        step), False at t_start (done by body_start)."""
        k = (t - self.t_start) / self.b.sample_time
        return k > 0.5 and abs(k - round(k)) <= 1e-9 * max(1.0, abs(k))

    def update_controller(self, t: float, pos: FloatArray, vel: FloatArray, ref_pos: FloatArray,
                          ref_vel: FloatArray) -> None:
        """:func:`vehicle.controller_update` at a sample instant, in place (the callback sees the new thrust)."""
        vehicle.controller_update(self.b, t, pos, vel, ref_pos, ref_vel, self.integrator, self.thrust,
                                  self.integrator)

    def static_imbalance(self, t: float, tether_force: FloatArray) -> FloatArray:
        """F_ext + F_thr + F_teth of the body at rest at its start, N (world); shape (3,)."""
        vehicle.attitude(self.b, t, self._R)
        vehicle.external_load(self.b, self.p, t, self.start, np.zeros(3), self._R, self._f)
        return self._f + self.thrust + np.asarray(tether_force, float)

    def tether_force(self, t: float, pos: FloatArray, vel: FloatArray, acc: FloatArray) -> FloatArray:
        """F_teth = M a − F_ext(t, r, v) − F_thr, N (world); shape (3,)."""
        vehicle.attitude(self.b, t, self._R)
        vehicle.mass_matrix(self.b, self.p, float(pos[2]), self._R, self._M)
        vehicle.external_load(self.b, self.p, t, pos, vel, self._R, self._f)
        return self._M @ acc - self._f - self.thrust


class BodySceneMixin:
    """:class:`~tetherlab.solvers.mujoco.tether.TetherScene`'s body methods (its attributes are
    that class's; ``coupling`` is None without a body)."""

    coupling: BodyCoupling | None

    def _body_build(self) -> BodyBuild | None:
        """The builder's body numbers (None without a body): m + the held vertices' cable mass."""
        if self.coupling is None:
            return None
        lay = self.layout
        held = np.array([i for i, b in enumerate(lay.vertex_bodies()) if b == "rov_hull"], dtype=np.int64)
        share = lay.vertex_mass(1.0)[held]
        z = self.static.interpolate(self._vertex_s()[held])["position"][:, 2]
        return self.coupling.build(share, z, self.params.diameter, bool(self.opts["added_mass"]),
                                   float(self.opts["weld_solref"]), lay.rov_clamped)

    def _body_args(self) -> tuple[tuple, tuple, tuple]:
        """:func:`~tetherlab.solvers.mujoco.body.body_loads`' per-build arguments (cached)."""
        k = self._largs
        if k is not None and k[0] is self.model and k[1] is self.data and k[2] is self.layout.rest:
            return k[3]
        sd, cp = self.data, self.coupling
        assert cp is not None
        state = (sd.xpos, sd.xmat, self._vbody, self._vloc, sd.qvel, self.free, self.free_dof, self.rov_vertices,
                 cp.held_velocity, self.layout.rest)
        body = (cp.b, self.rov_id, self.rov_dof, cp.thrust, sd.qacc, self.model.dof_armature, cp.work)
        self._largs = (self.model, self.data, self.layout.rest, (state, (self._cb_X, self._cb_V, self._cb_F), body))
        return self._largs[3]

    def release(self) -> None:
        """Let the body go (end of settling): the hold equality off, in this and every rebuilt MjData."""
        if self.coupling is not None:
            self.coupling.released = True
            self.data.eq_active[self.hold_id] = 0

    def _body_before_step(self) -> None:
        """Let a still-held body go at rest (a caller that steps without settling: render, viewer)."""
        if not self.coupling.released:
            self.release()
            self.stop_body()

    def _body_after_step(self, t: float) -> None:
        """At a controller sample instant t: :func:`vehicle.controller_update` from the state at t."""
        cp = self.coupling
        if cp.is_sample(t):
            pos, vel = self.body_state()
            ref_pos, ref_vel = vehicle.reference_track(self.sc, np.array([t]))
            cp.update_controller(t, pos, vel, ref_pos[0], ref_vel[0])

    def stop_body(self) -> None:
        """Zero the body's velocity (it starts at rest at t_start)."""
        self.data.qvel[self.rov_dadr:self.rov_dadr + 3] = 0.0

    def body_state(self) -> tuple[FloatArray, FloatArray]:
        """The body's position (m) and velocity (m/s), world; from qpos/qvel (current after mj_step)."""
        d = self.data
        return (self._rov_origin0 + d.qpos[self.rov_qadr:self.rov_qadr + 3],
                d.qvel[self.rov_dadr:self.rov_dadr + 3].copy())

    def body_acceleration(self) -> FloatArray:
        """MuJoCo's acceleration of the body's slides in the last step or forward, m/s² ((v⁺ − v)/h)."""
        return self.data.qacc[self.rov_dof].copy()

    def orient_body(self, t: float, t_next: float) -> None:
        """A clamped body's attitude: the ball at the roll γ(t) about the static lower tangent, turning
        at (γ(t_next) − γ(t))/h (the cable's end twist, as for a prescribed vehicle)."""
        ax = self.static.lower_tangent / self._roll_axis_norm
        g0 = float(self.sc.motion.roll_angle(t))
        g1 = float(self.sc.motion.roll_angle(t_next))
        q = np.empty(4)
        conj = self._rov_quat0 * np.array([1.0, -1.0, -1.0, -1.0])
        mujoco.mju_mulQuat(q, conj, roll_quaternion(ax, g0))
        d = self.data
        d.qpos[self._ball_qadr:self._ball_qadr + 4] = q
        d.qvel[self._ball_dadr:self._ball_dadr + 3] = ax * ((g1 - g0) / self.dt if t_next != t else 0.0)

