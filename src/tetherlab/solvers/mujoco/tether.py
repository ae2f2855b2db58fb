"""The MuJoCo scene of one scenario: model, state, loads and pay-out (private to M4).

:class:`TetherScene` owns the compiled model (:mod:`tetherlab.solvers.mujoco.build`), its
``MjData``, the load callback (:mod:`tetherlab.solvers.mujoco.loads`, one compiled call
per step) and the bookkeeping of a variable deployed length (split/merge of the pay-out
edge with a model rebuild, mujoco.md §4 approach 3). :mod:`tetherlab.solvers.mujoco.method`
drives it through a scenario; :mod:`tetherlab.mujoco_env` through dm_control.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import unit
from tetherlab.loads import LoadParams, load_params
from tetherlab.scenario import Scenario
from tetherlab.solvers import OptionSet, SolverError, validate_options
from tetherlab.solvers.mujoco.body import BodyCoupling, BodySceneMixin, body_loads
from tetherlab.solvers.mujoco.ccallback import Registration, passive_callback
from tetherlab.solvers.mujoco.build import CABLE, SceneSpec, build_model, initial_layout
from tetherlab.solvers.mujoco.loads import load_vector, passive_loads, vertex_state
from tetherlab.solvers.mujoco.options import NAME, OPTIONS, substeps
from tetherlab.solvers.mujoco.rod import after_step, before_step, rod_internal_loads, step_strain
from tetherlab.solvers.mujoco.target import target_law, write_target
from tetherlab.statics import StaticState, static_state

FloatArray = NDArray[np.float64]

# ---------------------------------------------------------------------------------------
# the scene
# ---------------------------------------------------------------------------------------


@dataclass
class _Carry:
    """Rod state carried across a rebuild (world frame)."""

    X: FloatArray        # (N, 3)
    V: FloatArray        # (N, 3)
    theta: FloatArray    # (ne,) twist hinge angles (0 for stubs)
    omega: FloatArray    # (ne,)
    rov_qpos: FloatArray | None
    rov_qvel: FloatArray | None


class TetherScene(BodySceneMixin):
    """The MuJoCo model of one scenario with its state, loads and pay-out bookkeeping.

    Parameters
    ----------
    scenario : Scenario
    options : dict, optional
        Method options (``mujoco.method.METHOD.options``), checked by the shared
        :func:`tetherlab.solvers.validate_options`; missing ones take their defaults.
    with_target : bool
        Weld the ROV to the prescribed-motion target (False: a free ROV, for the dm_control
        environment). A ``[lower_end] kind = "body"`` scenario with ``with_target`` makes the
        ROV the scenario's rigid body instead (:mod:`tetherlab.solvers.mujoco.body`;
        :attr:`coupling`).
    static : StaticState, optional
        Initial shape (default: the shared :func:`tetherlab.statics.static_state`); tests use
        it for set-ups the pinned–pinned statics does not cover (a horizontal cantilever).
    """

    def __init__(self, scenario: Scenario, options: dict[str, Any] | None = None, *, with_target: bool = True,
                 static: StaticState | None = None) -> None:
        opts = validate_options(OptionSet(NAME, OPTIONS), options, scenario.source)
        self.opts = opts
        self.sc = scenario
        #: the MuJoCo time step used, s: the scenario dt split into substeps no longer than the option dt
        self.dt, self.substeps = substeps(float(scenario.simulation.dt), float(opts["dt"]))
        #: the scenario's cable and medium record (the only source of cable numbers here)
        self.params: LoadParams = load_params(scenario)
        if self.params.anisotropic:
            raise SolverError(NAME, "drag_binormal != drag_normal or drag_law = 'componentwise' needs the "
                                           "material frame, which M4 does not track; use shooting or boxfd")
        self.env = scenario.environment
        self.static = static if static is not None else static_state(scenario)
        self._roll_axis_norm = np.linalg.norm(self.static.lower_tangent)
        # a roll rate of 0 gives γ = 0 at every t (motion.Roll.angle): the target's quaternion,
        # computed once with the formula of target_pose
        self._no_roll_quat: FloatArray | None = None
        if float(getattr(scenario.motion.roll, "rate", math.nan)) == 0.0:
            ax = self.static.lower_tangent
            self._no_roll_quat = np.array([math.cos(0.0 / 2), *(math.sin(0.0 / 2) * ax / self._roll_axis_norm)])
        # ≥ 2 edges: the option's range starts at 3 vertices, the scenario's segments at 2
        seg = int(opts["vertices"]) - 1 if opts["vertices"] else scenario.simulation.segments
        has_rov = not scenario.lower_end_free
        #: the rigid-body vehicle's records and controller (None: a prescribed or free ROV)
        self.coupling: BodyCoupling | None = (BodyCoupling(scenario, self.static)
                                              if scenario.lower_end_body and with_target else None)
        if self.coupling is not None:
            with_target = False
        self.layout = initial_layout(
            float(scenario.motion.length(scenario.t_start)),
            seg,
            rov_clamped=has_rov and scenario.lower_end.bending == "clamped",
            winch_clamped=scenario.winch.bending == "clamped",
            has_rov=has_rov,
            stub_fraction=float(opts["stub_fraction"]),
        )
        pts = [np.asarray(scenario.winch.position, float)]
        if has_rov:
            pts.append(np.asarray(scenario.motion.vehicle_position(np.linspace(scenario.t_start, scenario.simulation.duration, 101))))
        pts.append(self.static.position)
        allp = np.vstack([np.atleast_2d(p) for p in pts])
        extent = np.maximum(np.max(np.abs(allp[:, :2]), axis=0) + 5.0, 10.0)
        self.spec_numbers = SceneSpec(
            winch=np.asarray(scenario.winch.position, float),
            upper_tangent=self.static.upper_tangent,
            lower_tangent=self.static.lower_tangent,
            loads=self.params,
            water_depth=self.env.water_depth,
            dt=self.dt,
            edge_solref=float(opts["edge_solref"]),
            edge_dampratio=float(opts["edge_dampratio"]),
            weld_solref=float(opts["weld_solref"]),
            rod_damping=float(opts["rod_damping"]),
            vertex_damping=float(opts["vertex_damping"]),
            extent=extent,
            with_target=with_target and has_rov,
            body=self._body_build(),
        )
        self.with_target = with_target and has_rov
        self._pvec = load_vector(self.params)   # the load record as the kernels' cheap argument
        #: the compiled target law (None: target_pose in Python) and its mocap views (per MjData)
        self._target = target_law(scenario.motion, self._no_roll_quat, self.static.lower_tangent) \
            if self.with_target else None
        self._mocap: tuple | None = None
        self.tension_edges = np.zeros(self.layout.rest.size)
        self._T_filtered: FloatArray | None = None
        self.payout_rate = 0.0      # dℓ/dt of the variable edge, m/s
        self._damping_shift = 0.0   # B / (K imp) of the edge rows, s
        self._weld_lead = 0.0       # B / (K imp) of the weld rows, s (time lead of the ROV target)
        self._impedance = np.zeros(2)  # the two above, as the compiled row reader's in/out buffer
        #: gain of the tension low-pass per update, min(1, dt / elastic_tau)
        self._filter_gain = min(1.0, self.dt / float(opts["elastic_tau"]))
        self._zero3 = np.zeros(3)
        self._kargs: tuple | None = None   # cached kernel arguments (see _kernel_args)
        self._no_filter = np.zeros(0)      # the kernels' filter argument before the filter exists (not read)
        self._largs: tuple | None = None   # cached load-callback arguments (see _load_args)
        self._strain = math.nan            # the compiled step's edge strain ...
        self._strain_step = -1             # ... and the mj_step count it belongs to
        self._radius_squared = (0.5 * self.params.diameter) ** 2   # m², twist-body inertia ½ m l r²
        self._rov_velocity = np.zeros(6)
        self.rebuilds = 0           # model rebuilds (= nodes_inserted + nodes_removed)
        self.nodes_inserted = 0     # vertices added by pay-out (edge splits)
        self.nodes_removed = 0      # vertices removed by haul-in (edge merges)
        self.mj_steps = 0           # mj_step calls
        self.newton_iterations = 0  # MuJoCo solver iterations summed over the mj_step calls
        self.settling = False       # True inside a settling step (extra damping in the load callback)
        self.cb_time = 0.0
        self.cb_calls = 0
        #: set while the compiled load callback is installed (ccallback.compiled_loads)
        self.compiled_registration: Registration | None = None
        self.time = float(scenario.t_start)
        self.external_rov_wrench: FloatArray | None = None  # (6,) world force and torque on the ROV, N, N m
        self.rebuild_hook: Callable[[TetherScene], None] | None = None  # called after every rebuild
        X0 = self.static.interpolate(self._vertex_s())["position"]
        self._build(_Carry(X0, np.zeros_like(X0), np.zeros(self.layout.rest.size), np.zeros(self.layout.rest.size),
                           None, None))
        self.tension_edges = np.interp(self._edge_mid_s(), self.static.s, self.static.tension)
        self._T_filtered = self.tension_edges.copy()
        self._apply_rest_lengths()
        # the static tension that sets the rest lengths while settling; the feedback starts from
        # it after settling, so the first step sees no rest-length jump (a jump there put a
        # one-step transient of up to 50 % into the t = 0 output)
        self._T_hold = self._T_filtered.copy()
        self._T_filtered = None

    # -- geometry bookkeeping --------------------------------------------------------
    def _vertex_s(self) -> FloatArray:
        return np.concatenate([[0.0], np.cumsum(self.layout.rest)])

    def _edge_mid_s(self) -> FloatArray:
        S = self._vertex_s()
        return 0.5 * (S[:-1] + S[1:])

    @property
    def deployed_length(self) -> float:
        """Σ unstretched edge lengths, m."""
        return float(np.sum(self.layout.rest))

    # -- build / rebuild -----------------------------------------------------------------
    def _build(self, carry: _Carry) -> None:
        with passive_callback(None):  # compiling runs MuJoCo's setConst: keep our loads out of it
            self.spec, self.model, geo = build_model(self.spec_numbers, self.layout)
            self.data = mujoco.MjData(self.model)
        self.data.time = self.time
        m = self.model
        lay = self.layout
        self.line = geo["line"]
        self.free = lay.free_vertices()
        vb = lay.vertex_bodies()
        self.free_body = np.array([m.body(vb[i]).id for i in self.free], dtype=np.int64)
        qadr, dadr = [], []
        for i in self.free:
            j = [m.joint(f"{vb[i]}_{c}").id for c in "xyz"]
            qadr.append(m.jnt_qposadr[j])
            dadr.append(m.jnt_dofadr[j])
        self.free_qadr = np.array(qadr, dtype=np.int64).reshape(-1, 3)
        self.free_dof = np.array(dadr, dtype=np.int64).reshape(-1, 3)
        self.tw_edges = lay.twist_edges()
        tj = [m.joint(lay.twist_name(int(e))).id for e in self.tw_edges]
        self.tw_qadr = np.array(m.jnt_qposadr[tj], dtype=np.int64) if tj else np.zeros(0, np.int64)
        self.tw_dof = np.array(m.jnt_dofadr[tj], dtype=np.int64) if tj else np.zeros(0, np.int64)
        self.tw_body = np.array([m.body(lay.twist_name(int(e))).id for e in self.tw_edges], dtype=np.int64)
        self.flex_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, CABLE)
        self.eq_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "tether_edges")
        self.vadr = int(m.flex_vertadr[self.flex_id])
        self.eadr = int(m.flex_edgeadr[self.flex_id])
        self.ne = int(m.flex_edgenum[self.flex_id])
        self._nonrigid = self._nonrigid_edges()   # edges with an equality row
        ev = lay.variable_edge
        #: the pay-out edge may merge into its neighbour (set_length's rule)
        self._can_merge = bool(ev >= 1 and (ev - 1) not in ((0,) if (lay.has_rov and lay.rov_clamped) else ())
                               and lay.rest.size > 2)
        self.plastic_adr = int(m.flex_plasticadr[self.flex_id]) if hasattr(m, "flex_plasticadr") else -1
        self.rov_id = m.body("rov_hull").id if lay.has_rov else -1
        #: the ROV's qpos/qvel block: a free joint (7, 6), or the body's slides (3, 3) [+ ball (4, 3)]
        self._rov_nq, self._rov_nv = 7, 6
        self._ball_qadr = self._ball_dadr = -1
        if lay.has_rov and self.coupling is None:
            fj = m.joint("rov_free").id
            self.rov_qadr = int(m.jnt_qposadr[fj])
            self.rov_dadr = int(m.jnt_dofadr[fj])
        elif lay.has_rov:
            sj = [m.joint(f"rov_{c}").id for c in "xyz"]
            self.rov_qadr = int(m.jnt_qposadr[sj[0]])
            self.rov_dadr = int(m.jnt_dofadr[sj[0]])
            self.rov_dof = np.array(m.jnt_dofadr[sj], dtype=np.int64)
            self._rov_nq = self._rov_nv = 3
            self._rov_origin0 = geo["line"][0].copy()   # the body's qpos0 position (its slides' zero)
            self._rov_quat0 = geo["rov_quat0"]
            if lay.rov_clamped:
                bj = m.joint("rov_ball").id
                self._ball_qadr, self._ball_dadr = int(m.jnt_qposadr[bj]), int(m.jnt_dofadr[bj])
                self._rov_nq, self._rov_nv = 7, 6
            self.hold_id = m.equality("rov_hold").id
        self.rov_vertices = np.array([i for i, b in enumerate(vb) if b == "rov_hull"], dtype=np.int64)
        n = lay.n_vertices
        # vertex bodies and body-frame coordinates for the compiled state gather (loads.vertex_state)
        self._vbody = np.ascontiguousarray(m.flex_vertbodyid[self.vadr:self.vadr + n], dtype=np.int32)
        self._vloc = np.ascontiguousarray(m.flex_vert[self.vadr:self.vadr + n], dtype=np.float64)
        self._cb_X = np.empty((n, 3))
        self._cb_V = np.empty((n, 3))
        self._cb_F = np.empty((n, 3))
        self.mocap_id = int(m.body_mocapid[m.body("rov_target").id]) if self.with_target else -1
        self.weld_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "rov_weld") if self.with_target else -1
        # bending records: stride 10 after a leading count; k1 at 4, kt at 8 (mujoco.md §1)
        fb = m.flex_bending
        nrec = round(fb[0]) if fb.size else 0
        self.bend_rec = fb[1:1 + 10 * nrec].reshape(nrec, 10) if nrec else np.zeros((0, 10))
        self.bend_vertex = self.bend_rec[:, 1].astype(np.int64) if nrec else np.zeros(0, np.int64)
        self.EI_rec = self.bend_rec[:, 4].copy()
        self.k1_scale = None
        rest = lay.rest
        if nrec:
            lsum = rest[self.bend_vertex - 1] + rest[self.bend_vertex]
            self.EI_model = float(np.median(self.bend_rec[:, 4] * lsum))
            self.GJ_model = float(np.median(self.bend_rec[:, 8] * lsum))
        else:
            self.EI_model = self.GJ_model = 0.0
        self._set_state(carry)

    def _set_state(self, c: _Carry) -> None:
        d = self.data
        m = self.model
        d.qpos[:] = m.qpos0
        d.qvel[:] = 0.0
        d.qpos[self.free_qadr] = c.X[self.free] - self.line[self.free]
        d.qvel[self.free_dof] = c.V[self.free]
        if self.tw_qadr.size:
            d.qpos[self.tw_qadr] = c.theta[self.tw_edges]
            d.qvel[self.tw_dof] = c.omega[self.tw_edges]
        if self.layout.has_rov:
            nq, nv = self._rov_nq, self._rov_nv
            if c.rov_qpos is None and self.coupling is not None:
                d.qpos[self.rov_qadr:self.rov_qadr + 3] = self.static.position[0] - self._rov_origin0
                if self._ball_qadr >= 0:
                    self.orient_body(self.time, self.time)
            elif c.rov_qpos is None:
                d.qpos[self.rov_qadr:self.rov_qadr + 3] = self.static.position[0]
                d.qpos[self.rov_qadr + 3:self.rov_qadr + 7] = [1.0, 0.0, 0.0, 0.0]
            else:
                d.qpos[self.rov_qadr:self.rov_qadr + nq] = c.rov_qpos
                d.qvel[self.rov_dadr:self.rov_dadr + nv] = c.rov_qvel
                if self.coupling is not None:
                    d.qpos[self.rov_qadr:self.rov_qadr + 3] -= self._rov_origin0
            if self.coupling is not None and self.coupling.released:
                d.eq_active[self.hold_id] = 0
            if self.with_target:
                d.mocap_pos[self.mocap_id] = d.qpos[self.rov_qadr:self.rov_qadr + 3]
                d.mocap_quat[self.mocap_id] = d.qpos[self.rov_qadr + 3:self.rov_qadr + 7]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_flex(m, d) if hasattr(mujoco, "mj_flex") else None
        self._update_masses()

    def adopt_data(self, data: mujoco.MjData) -> None:
        """Continue in another MjData of the same model (e.g. the one a dm_control Physics owns)."""
        c = self._carry()
        self.data = data
        self.data.time = self.time
        self._set_state(c)

    def _carry(self) -> _Carry:
        d = self.data
        # after mj_step the position-dependent data belong to the previous state (mujoco.md
        # pitfall 7): refresh them, or a rebuild moves the cable back by h·v
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_comVel(self.model, d)
        X, V = self.vertex_state()
        ne = self.layout.rest.size
        theta = np.zeros(ne)
        omega = np.zeros(ne)
        theta[self.tw_edges] = d.qpos[self.tw_qadr]
        omega[self.tw_edges] = d.qvel[self.tw_dof]
        rq = rv = None
        if self.layout.has_rov:
            rq = d.qpos[self.rov_qadr:self.rov_qadr + self._rov_nq].copy()
            rv = d.qvel[self.rov_dadr:self.rov_dadr + self._rov_nv].copy()
            if self.coupling is not None:
                rq[:3] += self._rov_origin0   # world position: the slides' zero moves with a rebuild
        return _Carry(X, V, theta, omega, rq, rv)

    # -- state access --------------------------------------------------------------------
    def _rov_motion(self) -> tuple[FloatArray, FloatArray]:
        """ROV body origin (m) and its angular-then-linear velocity (6,) in the world frame (zeros without ROV)."""
        vel = np.zeros(6)
        if self.rov_vertices.size:
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.rov_id, vel, 0)
            return self.data.xpos[self.rov_id], vel
        return np.zeros(3), vel

    def vertex_state(self) -> tuple[FloatArray, FloatArray]:
        """Vertex positions (m) and velocities (m/s), world frame; shapes (N, 3).

        Call after mj_forward/kinematics (and mj_comVel for an ROV-held vertex) for the
        current state; the same compiled gather as the load callback.
        """
        n = self.layout.n_vertices
        X = np.empty((n, 3))
        V = np.empty((n, 3))
        origin, vel = self._rov_motion()
        d = self.data
        vertex_state(d.xpos, d.xmat, self._vbody, self._vloc, d.qvel, self.free, self.free_dof, self.rov_vertices,
                     origin, vel, X, V)
        return X, V

    def vertex_positions(self) -> FloatArray:
        """Vertex positions (world), m; shape (N, 3). Call after mj_forward/kinematics for the current state."""
        n = self.layout.n_vertices
        X = np.empty((n, 3))
        d = self.data
        vertex_state(d.xpos, d.xmat, self._vbody, self._vloc, d.qvel, self.free, self.free_dof, self.rov_vertices,
                     np.zeros(3), np.zeros(6), X, np.empty((n, 3)))
        return X

    def vertex_velocities(self) -> FloatArray:
        """Vertex velocities (world), m/s; shape (N, 3)."""
        return self.vertex_state()[1]

    # -- loads (the passive callback) --------------------------------------------------
    def add_loads(self, m: mujoco.MjModel, d: mujoco.MjData, out: NDArray[np.float64]) -> None:
        """Add the shared external loads (and the optional ROV wrench) to a generalised-force array.

        Parameters
        ----------
        out : ndarray, shape (nv,)
            ``d.qfrc_passive`` (callback) or ``d.qfrc_applied`` (step1/step2 or dm_control).
        """
        t0 = _time.perf_counter()
        c = self.load_damping()
        if self.coupling is not None:
            # the body scenario's one compiled call: cable loads, the body's loads and thrust
            args = self._body_args()
            body_loads(self.params, self.time, *args[0], c, *args[1], out, *args[2],
                       self.coupling.settle_damping if self.settling else 0.0)
            self.cb_time += _time.perf_counter() - t0
            self.cb_calls += 1
            return
        state, outputs, held = self._load_args()
        if held:
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.rov_id,
                                     self._rov_velocity, 0)
        # the one compiled call: vertex state, loads (tetherlab.loads.distributed_load), out[free dofs] += F
        passive_loads(self._pvec, self.time, *state, c, *outputs, out)
        for F_i, X_i in held:
            mujoco.mj_applyFT(m, d, F_i, self._zero3, X_i, self.rov_id, out)
        if self.external_rov_wrench is not None and self.rov_id >= 0:
            w = self.external_rov_wrench
            mujoco.mj_applyFT(m, d, w[:3], w[3:], d.xipos[self.rov_id], self.rov_id, out)
        self.cb_time += _time.perf_counter() - t0
        self.cb_calls += 1

    def load_damping(self) -> float:
        """The numerical vertex damping of the load callback, N s/m."""
        c = self.spec_numbers.vertex_damping
        if self.settling:
            # settling towards the shared static state only: the hanging cable's slow swing is
            # nearly undamped in still fluid, and a residual swing at t = 0 shows in every output
            c += float(self.opts["settle_damping"]) * self.params.mass_per_length * float(np.mean(self.layout.rest))
        return c

    def _load_args(self) -> tuple[tuple, tuple, list[tuple[FloatArray, FloatArray]]]:
        """:func:`passive_loads`' per-build arguments and the (force, position) views of the
        ROV-held vertices (cached like :meth:`_kernel_args`)."""
        k = self._largs
        if k is not None and k[0] is self.model and k[1] is self.data and k[2] is self.layout.rest:
            return k[3]
        sd = self.data
        held = self.rov_vertices
        origin = sd.xpos[self.rov_id] if held.size else self._zero3
        state = (sd.xpos, sd.xmat, self._vbody, self._vloc, sd.qvel, self.free, self.free_dof, held, origin,
                 self._rov_velocity, self.layout.rest)
        outputs = (self._cb_X, self._cb_V, self._cb_F)
        views = [(self._cb_F[i], self._cb_X[i]) for i in held]
        self._largs = (self.model, self.data, self.layout.rest, (state, outputs, views))
        return self._largs[3]

    def callback(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """``mjcb_passive``: add the shared external loads to ``qfrc_passive``."""
        if m.nv != self.model.nv or m.nbody != self.model.nbody:
            return  # another model in the process: leave it alone
        self.add_loads(m, d, d.qfrc_passive)

    # -- runtime parameter updates ------------------------------------------------------
    def _update_masses(self) -> None:
        """Vertex masses m·l plus (optionally) lumped added mass C_a ρ(wet) A l (compiled)."""
        before, _ = self._kernel_args()
        before_step(*before, 0.0, self.tension_edges, 0.0, False, False, True)

    def _initial_filtered_tension(self) -> FloatArray:
        """Start of the rest-length feedback: the settling tension where the layout is unchanged."""
        hold = getattr(self, "_T_hold", None)
        if hold is not None and hold.shape == self.tension_edges.shape:
            return hold.copy()
        return self.tension_edges.copy()

    def _apply_rest_lengths(self) -> None:
        """flexedge_length0 = l0 (1 + T/EA); bending/torsion records and twist inertia of the variable edge."""
        self._strain_step = -1   # the rest lengths change: a cached step strain no longer applies
        if self.opts["axial_elasticity"]:
            # relaxed towards l0 (1 + T/EA): the constraint answers a rest-length change
            # impulsively, so the explicit update is low-pass filtered (time constant elastic_tau)
            if self._T_filtered is None or self._T_filtered.shape != self.tension_edges.shape:
                self._T_filtered = self._initial_filtered_tension()
        # MuJoCo's equality damping acts on the rate of the *geometric* edge length, so an edge
        # whose rest length grows at ℓ̇ would feel a spurious tension B·m·ℓ̇ (≈ 2.9 kN per m/s at
        # solref 5e-4 1). Shifting its reference by Δ = B ℓ̇ / (K imp) cancels it exactly:
        # aref = −B v − K imp (r − Δ) = −B (v − ℓ̇) − K imp r.
        before, _ = self._kernel_args()
        before_step(*before, 0.0, self.tension_edges, self._damping_shift * self.payout_rate, False, True, False)

    def set_length(self, ell: float) -> None:
        """Pay out / haul in to deployed length ℓ (split/merge the variable edge when needed)."""
        lay = self.layout
        ev = lay.variable_edge
        others = float(np.sum(lay.rest) - lay.rest[ev])
        lv = ell - others
        l = lay.nominal
        if lv >= 1.5 * l:
            c = self._carry()
            frac = l / lv
            # at the new edge's rest length from vertex ev (not at the fraction l/lv of the
            # current edge: under the discrete integrator the growing edge is short of its rest
            # length by the lead (h + B/(K imp)) ℓ̇, and a fraction of it would start the new
            # fixed edge compressed by ≈ 5e-4 m, which its stiff row answers with a kick of
            # hundreds of newtons)
            grow = 1.0
            if self.opts["axial_elasticity"] and self._T_filtered is not None:
                grow += max(float(self._T_filtered[ev]), 0.0) / self.params.axial_stiffness
            Xn = c.X[ev] + l * grow * unit(c.X[ev + 1] - c.X[ev])
            # the new vertex is a material point at distance l from vertex ev on the growing edge:
            # it turns with the edge but does not share its growth (a linearly interpolated
            # velocity would make the new fixed-length edge extend at frac·ℓ̇, which its
            # equality row resists with a tension kick)
            dV = c.V[ev + 1] - c.V[ev]
            te = unit(c.X[ev + 1] - c.X[ev])
            Vn = c.V[ev] + frac * (dV - float(dV @ te) * te)
            lay.rest = np.insert(lay.rest, ev, l)
            lay.rest[ev + 1] = lv - l
            c.X = np.insert(c.X, ev + 1, Xn, axis=0)
            c.V = np.insert(c.V, ev + 1, Vn, axis=0)
            c.theta = np.insert(c.theta, ev, c.theta[ev])
            c.omega = np.insert(c.omega, ev, c.omega[ev])
            self.tension_edges = np.insert(self.tension_edges, ev, self.tension_edges[ev])
            if self._T_filtered is not None:
                self._T_filtered = np.insert(self._T_filtered, ev, self._T_filtered[ev])
            self.rebuilds += 1
            self.nodes_inserted += 1
            self._build(c)
            if self.rebuild_hook is not None:
                self.rebuild_hook(self)
        elif lv < 0.5 * l and ev >= 1 and (ev - 1) not in ((0,) if (lay.has_rov and lay.rov_clamped) else ()) \
                and lay.rest.size > 2:
            c = self._carry()
            lay.rest = np.delete(lay.rest, ev)
            lay.rest[ev - 1] = lay.rest[ev - 1] + lv
            c.X = np.delete(c.X, ev, axis=0)
            c.V = np.delete(c.V, ev, axis=0)
            c.theta = np.delete(c.theta, ev)
            c.omega = np.delete(c.omega, ev)
            self.tension_edges = np.delete(self.tension_edges, ev)
            if self._T_filtered is not None:
                self._T_filtered = np.delete(self._T_filtered, ev)
            self.rebuilds += 1
            self.nodes_removed += 1
            self._build(c)
            if self.rebuild_hook is not None:
                self.rebuild_hook(self)
        else:
            lay.rest[ev] = lv
        if lay.rest[lay.variable_edge] <= 0.0:
            raise SolverError(NAME, f"deployed length {ell:.6g} m is shorter than the fixed edges", time=self.time)
        self._apply_rest_lengths()

    # -- motion ----------------------------------------------------------------------------
    def target_pose(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Prescribed ROV position (m) and orientation quaternion at time t (roll about the static lower tangent)."""
        pos = np.asarray(self.sc.motion.vehicle_position(t), float)
        if self._no_roll_quat is not None:
            return pos, self._no_roll_quat.copy()
        ang = float(self.sc.motion.roll_angle(t))
        ax = self.static.lower_tangent
        q = np.array([math.cos(ang / 2), *(math.sin(ang / 2) * ax / self._roll_axis_norm)])
        return pos, q

    def _write_target(self, t: float) -> None:
        """The weld target (``mocap_pos``/``mocap_quat``) at the prescribed pose of time t."""
        law, d = self._target, self.data
        if law is None:
            d.mocap_pos[self.mocap_id], d.mocap_quat[self.mocap_id] = self.target_pose(t)
            return
        if self._mocap is None or self._mocap[0] is not d:
            self._mocap = (d, d.mocap_pos[self.mocap_id], d.mocap_quat[self.mocap_id])
        write_target(law[0], law[1], t, law[2], self._mocap[1], self._mocap[2])

    def prepare_step(self, t_next: float, *, hold: bool = False, length: float | None = None,
                     length_rate: float | None = None) -> None:
        """Everything before ``mj_step``: pay-out to ℓ(t_next), the ROV target, the vertex masses.

        Parameters
        ----------
        length, length_rate : float, optional
            ℓ and dℓ/dt to use instead of the scenario's law (the dm_control winch).
        """
        if not hold:
            ell = float(self.sc.motion.length(t_next)) if length is None else float(length)
            rate = float(self.sc.motion.length_rate(t_next)) if length_rate is None else float(length_rate)
            self.payout_rate = rate
            self.set_length(ell)
            if self.with_target:
                # a mocap body has no velocity, so the weld's damping resists the vehicle speed
                # (steady lag B v / (K imp), 8 mm at 0.4 m/s with solref 0.01): lead the target
                # by that time so that aref = −B (v − v_target) − … and the ROV is on its path
                self._write_target(t_next + self._weld_lead)
        if self._ball_qadr >= 0:
            self.orient_body(self.time, t_next)
        self._update_masses()

    def finish_step(self, t_next: float, *, hold: bool = False) -> None:
        """Everything after ``mj_step``: the clock, the tension, the elastic rest lengths (and the counts)."""
        self.mj_steps += 1
        self.newton_iterations += self._read_tension()
        if hold:
            # settling: keep the rest lengths of the shared static tension (no feedback yet)
            return
        self.time = t_next
        if self._T_filtered is None:
            self._T_filtered = self._initial_filtered_tension()
        if self.opts["axial_elasticity"]:
            self._apply_rest_lengths()

    def step(self, t_next: float, *, hold: bool = False, length: float | None = None,
             length_rate: float | None = None) -> None:
        """Advance one MuJoCo step to ``t_next`` (the scenario clock).

        Parameters
        ----------
        hold : bool
            Keep the ends and ℓ where they are (settling).
        length, length_rate : float, optional
            ℓ(t_next) and dℓ/dt there, when the caller has them (the scenario's law otherwise).

        A body scenario's controller runs here, after the step to a sample instant (and a body
        still held, by a caller that did not settle it, is let go at its first step).
        """
        body = self.coupling is not None and not hold
        if body:
            self._body_before_step()
        if hold or length is None or length_rate is None or not self._fast_path_ready():
            self.prepare_step(t_next, hold=hold, length=length, length_rate=length_rate)
            self.settling = hold
            try:
                if self.compiled_registration is not None:
                    self.compiled_registration.sync()
                mujoco.mj_step(self.model, self.data)
            finally:
                self.settling = False
            self.finish_step(t_next, hold=hold)
        else:
            self._step_compiled(t_next, float(length), float(length_rate))
        if body:
            self._body_after_step(t_next)

    def _fast_path_ready(self) -> bool:
        """The compiled step applies: the tension filter runs and matches the edges."""
        f = self._T_filtered
        return f is not None and f.shape == self.tension_edges.shape

    def _kernel_args(self) -> tuple[tuple, tuple]:
        """The per-build arguments of :func:`before_step` and :func:`after_step` (cached).

        Views of the model's and data's arrays stay valid while that model and data live; the
        cache is dropped by a rebuild, a new MjData or a new filter array (only the ``efc_*``
        rows, whose number changes, are fetched every step).
        """
        filtered = self._T_filtered if self._T_filtered is not None else self._no_filter
        k = self._kargs
        if k is not None and k[0] is self.model and k[1] is self.data and k[2] is self.layout.rest \
                and k[3] is filtered:
            return k[4], k[5]
        m, d, lay = self.model, self.data, self.layout
        axial = bool(self.opts["axial_elasticity"])
        ev = lay.variable_edge
        length0 = m.flexedge_length0[self.eadr:self.eadr + self.ne]
        rod = (self._pvec, lay.rest, ev, filtered, axial, self._filter_gain, length0, m.flex_bending,
               self.bend_vertex, self.EI_model, self.GJ_model, self.tw_edges, self.tw_body, m.body_inertia,
               self._radius_squared)
        before = (*rod[:3], self._can_merge, *rod[3:], bool(self.opts["added_mass"]), d.xpos, d.xmat, self._vbody,
                  self._vloc, self.free, self.free_body, m.body_mass, lay.nominal, np.empty((64, 3), np.int64),
                  np.empty(64), np.empty((3, lay.n_vertices)))
        after = (*rod, d.solver_niter, self.eq_id, self.weld_id if (self.with_target and lay.has_rov) else -1,
                 self._nonrigid, self._impedance, d.flexedge_length[self.eadr:self.eadr + self.ne], d.qpos, self.dt)
        self._kargs = (self.model, self.data, self.layout.rest, filtered, before, after)
        return before, after

    def _step_compiled(self, t_next: float, ell: float, rate: float) -> None:
        """:meth:`prepare_step`, ``mj_step``, :meth:`finish_step` and :meth:`step_strain` with two
        compiled calls (:func:`before_step`, :func:`after_step`).

        The same operations in the same order as the general path (bit-identical); a split or
        merge of the pay-out edge goes through :meth:`set_length` (a rebuild).
        """
        self.payout_rate = rate
        before, after = self._kernel_args()
        code = before_step(*before, ell, self.tension_edges, self._damping_shift * rate, True, True, True)
        if code != 0:
            self.set_length(ell)             # split/merge (rebuild) or the error
        d = self.data
        if self.with_target:
            self._write_target(t_next + self._weld_lead)
        if code != 0:
            self._update_masses()
            _, after = self._kernel_args()   # the rebuilt model's
        if self._ball_qadr >= 0:
            self.orient_body(self.time, t_next)
        if self.compiled_registration is not None:
            self.compiled_registration.sync()
        mujoco.mj_step(self.model, d)
        self.mj_steps += 1
        self.time = t_next
        T = self.tension_edges.copy()   # a new array: earlier readings may be held by callers
        imp = self._impedance
        imp[0], imp[1] = self._damping_shift, self._weld_lead
        n, self._strain = after_step(*after, int(d.nisland), d.efc_type, d.efc_id, d.efc_KBIP, d.efc_force, T, rate,
                                     True)
        self.newton_iterations += n
        self._strain_step = self.mj_steps
        self._damping_shift = float(imp[0])
        self._weld_lead = float(imp[1])
        self.tension_edges = T

    def _read_tension(self) -> int:
        """Edge tensions and the rows' B/(K imp) from the last constraint solve (compiled); the
        solver iterations of the last step."""
        d = self.data
        T = self.tension_edges.copy()   # a new array: earlier readings may be held by callers
        imp = self._impedance
        imp[0], imp[1] = self._damping_shift, self._weld_lead
        _, after = self._kernel_args()
        n, _ = after_step(*after, int(d.nisland), d.efc_type, d.efc_id, d.efc_KBIP, d.efc_force, T,
                          self.payout_rate, False)
        self._damping_shift = float(imp[0])
        self._weld_lead = float(imp[1])
        self.tension_edges = T
        return int(n)

    def _nonrigid_edges(self) -> NDArray[np.int64]:
        skip = set()
        if self.layout.has_rov and self.layout.rov_clamped:
            skip.add(0)
        if self.layout.winch_clamped:
            skip.add(self.ne - 1)
        return np.array([e for e in range(self.ne) if e not in skip], dtype=np.int64)

    # -- measurements -------------------------------------------------------------------
    def forward(self, t_next: float | None = None, *, length: float | None = None,
                length_rate: float | None = None) -> None:
        """mj_forward at the current state (positions, constraint forces); refreshes the tension.

        Parameters
        ----------
        t_next : float, optional
            The time of the next step. Under ``integrator="discrete"`` MuJoCo's reference
            acceleration of a soft equality row is −(B v + K I (r + h v)) / (1 + h B + h² K I):
            it uses the residual *predicted* at the end of the step, r + h v. A moving end (the
            pay-out edge growing at ℓ̇, the ROV weld target moving at the vehicle speed) then
            needs the rest length / target of t + h to read a consistent force; with those of
            t the predicted residual h·ℓ̇ is resisted by the stiffness K I and the edge forces
            are inflated (the "moving-end tension", ≈ +50 N at the winch per 0.03 m/s). So the
            loads are measured with the parameters of the next step (``prepare_step(t_next)``,
            idempotent: the following :meth:`step` to ``t_next`` applies the same values), which
            is exactly the constraint solve of that step.
        length, length_rate : float, optional
            ℓ(t_next) and dℓ/dt there, as in :meth:`step`.
        """
        if t_next is not None:
            self.prepare_step(t_next, length=length, length_rate=length_rate)
        if self.compiled_registration is not None:
            self.compiled_registration.sync()
        mujoco.mj_forward(self.model, self.data)
        self._read_tension()

    def torsion_angles(self) -> FloatArray:
        """θ_e − θ_{e−1} + reference twist at each interior vertex, rad; shape (N−2,)."""
        d = self.data
        ne = self.ne
        theta = np.zeros(ne)
        theta[self.tw_edges] = d.qpos[self.tw_qadr]
        dth = theta[1:] - theta[:-1]
        if self.plastic_adr >= 0:
            ref = d.plastic[self.plastic_adr + 6 * ne: self.plastic_adr + 6 * ne + (ne - 1)]
            if ref.size == ne - 1:
                dth = dth + ref
        return dth

    def internal_loads(self) -> dict[str, FloatArray]:
        """Internal loads at the edge midpoints (call :meth:`forward` first); see :func:`rod_internal_loads`."""
        X = self.vertex_positions()
        out = rod_internal_loads(X, self.layout.rest, self.tension_edges, self.torsion_angles(),
                                 self.EI_model if self.params.bending_stiffness > 0 else 0.0,
                                 self.GJ_model if self.params.torsional_stiffness > 0 else 0.0,
                                 clamped=(self.layout.has_rov and self.layout.rov_clamped, self.layout.winch_clamped))
        out["position"] = X
        out["s_vertex"] = self._vertex_s()
        out["s_edge"] = self._edge_mid_s()
        return out

    def step_strain(self) -> float:
        """Largest numerical edge strain right after ``mj_step``, without the pay-out lead.

        After ``mj_step`` the edge lengths belong to the state before the step, while the
        rest length of the growing edge is already that of the new time plus the damping shift
        B/(K imp)·ℓ̇ (see :meth:`forward`); that lead, (h + B/(K imp))·ℓ̇, is a prescribed
        offset, not a stretch, and is added back before comparing. NaN when the strain or
        ``qpos`` is not finite. (The compiled step computes it with the step; it is reused.)
        """
        if self._strain_step == self.mj_steps:
            return self._strain
        return float(step_strain(self.data.flexedge_length[self.eadr:self.eadr + self.ne],
                                 self.model.flexedge_length0[self.eadr:self.eadr + self.ne], self.layout.variable_edge,
                                 (self.dt + self._damping_shift) * self.payout_rate, self.data.qpos))

    def path_error(self) -> float:
        """Distance of the ROV attachment point from the prescribed position, m (0 without ROV)."""
        if not self.layout.has_rov or self.coupling is not None:
            return 0.0
        law = self._target
        if law is None:
            pos = self.target_pose(self.time)[0]
        else:
            pos, q = np.empty(3), np.empty(4)
            write_target(law[0], law[1], self.time, law[2], pos, q)
        return float(np.linalg.norm(self.data.xpos[self.rov_id] - pos))


