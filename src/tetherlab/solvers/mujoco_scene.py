"""M4: the tether as a MuJoCo 4 discrete elastic rod, with the ROV, the winch and the pool.

The scene (``models/*.xml`` plus a cable generated with :class:`mujoco.MjSpec`, see
:mod:`tetherlab.solvers._mujoco_build`) is integrated with ``integrator="discrete"`` and the
Newton solver. Everything else follows the common ground:

* **Initial state**: :func:`tetherlab.statics.static_state` sampled at the vertices, put into
  the slide ``qpos`` of a rod built straight in qpos0; a settling phase with the ends held.
* **Loads**: weight, buoyancy and Morison drag from :class:`tetherlab.loads.CableLoads`, per
  edge, with the MoorDyn wet fraction of each edge (continuous across z = 0), half to each
  vertex, through ``mjcb_passive`` (:func:`passive_callback` restores the previous callback
  always). MuJoCo's own gravity on the vertex bodies is cancelled by ``gravcomp`` so the net
  weight comes from ``loads.py`` alone. Added mass is lumped into the vertex masses
  (isotropic approximation of C_a ρ A, normal-only in the continuum model).
* **Axial elasticity**: the edge equality is (nearly) inextensible; each step the edge rest
  lengths are set to l0·(1 + T/EA) from the last tension, which gives the cable's EA.
* **Pay-out**: the edge next to the winch (below the winch stub when clamped) has a variable
  rest length ℓ(t) − Σ others; at 1.5 l it is split (new vertex inserted, model rebuilt with
  the state carried over), below 0.5 l merged (physics.md §3 rule, mujoco.md §4 approach 3).
* **Motion**: the ROV is a free body welded to a mocap target that follows
  ``scenario.motion`` (path and roll about the static lower tangent).
* **Internal loads**: tension = −efc_force of the edge-equality rows; bending moment, shear
  and torsion from the rod state (mujoco.md §2); projected with :func:`frames.project_loads`.

Failures (strain above ``max_strain``, ROV path error above ``max_path_error``, NaN) raise
:class:`~tetherlab.solvers.SolverError` with the time, the step and the value.

Moving ends (measured, fixed). Under ``integrator="discrete"`` MuJoCo's reference acceleration of
a soft equality row is aref = −(B v + K I (r + h v)) / (1 + h B + h² K I) (fitted to ``efc_aref``
to 4 digits): it uses the residual predicted at the end of the step. A straight cable whose
rest length is ramped, or whose anchor moves, carries exactly its tension (zero spurious
force at 0.05–0.4 m/s for solref dampratio 0.2–5): the step itself is consistent. The old
"+130 N at the winch" came from four defects of this module, each measured on
paper_acceleration:

1. the loads were read by an ``mj_forward`` with the rest lengths and weld target of time t
   while the state moves at ℓ̇ (predicted residual h·ℓ̇): the edge forces of that solve are
   not those of the step (+50 N at the winch at 0.03 m/s, +200 % at 0.4 m/s). They are now
   measured with the next step's parameters (:meth:`TetherScene.forward` with ``t_next``),
   which is that step's own constraint solve;
2. a mocap body has no velocity, so the weld damping resisted the vehicle speed: the ROV lagged
   B v/(K I) = 8 mm at 0.4 m/s, shortening the chord of an almost taut cable (−4 % tension);
   the target now leads by B/(K I);
3. the compliance of the edge rows (solref 5e-4) added ≈ 4 mm of length at 600 N (−3 %):
   the default is now 1e-4;
4. a rebuild read the vertex positions before refreshing the kinematics (one step stale) and
   split the growing edge at a fraction of its (lead-shortened) length: kicks of ±1 kN for
   ~50 ms after each split. Both fixed.

A 1 s settling phase also left −27 % at t = 0 (the settle is 5 s now). With these fixes the
end tensions agree with M1 within 1.2 % (vehicle) and 1.6 % (winch) over the whole run at
dt = 0.005 (60 edges, 23 rebuilds).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time as _time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import project_loads, unit
from tetherlab.loads import LoadParams, load_params
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers._mujoco_build import (
    CABLE,
    SceneSpec,
    build_model,
    initial_layout,
)
from tetherlab.solvers._mujoco_loads import rod_vertex_loads, vertex_added_mass
from tetherlab.statics import StaticState, static_state

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

METHOD = "mujoco"
VARIANTS: tuple[str, ...] = ("default",)

#: default method options (``[methods.mujoco]`` or ``--options``)
DEFAULT_OPTIONS: dict[str, Any] = {
    "vertices": None,          # N; default: simulation.segments + 1
    "dt": 0.005,               # MuJoCo time step, s (the scenario dt is far too coarse for the rod)
    "edge_solref": 1e-4,       # time constant of the edge equality, s (its compliance adds length: 5e-4 -> -3 % tension on paper_acceleration)
    "edge_dampratio": 1.0,     # damping ratio of the edge equality
    "weld_solref": 0.01,       # time constant of the ROV–target weld, s
    "rod_damping": 0.0,        # Rayleigh damping of the rod elasticity
    "vertex_damping": 0.0,     # numerical damping −c·v on every vertex, N s/m (0: physical damping only)
    "settle_damping": 2.0,     # mass-proportional damping rate on the vertices while settling only, 1/s
    "settle": 5.0,             # settling time with the ends held before t_start, s (1 s leaves -27 % at t = 0 on paper_acceleration)
    "max_strain": 2e-3,        # numerical edge strain that aborts the run
    "max_path_error": 0.05,    # ROV distance from its prescribed path that aborts the run, m
    "stub_fraction": 0.1,      # clamped end stub length / nominal edge length
    "axial_elasticity": True,  # rest lengths l0 (1 + T/EA)
    "added_mass": True,        # lump C_a ρ A into the vertex masses
    "elastic_tau": 5.0,        # low-pass time constant of the tension used for l0 (1 + T/EA), s (1 s with edge_solref 1e-4 makes the rest-length feedback unstable on a soft cable: catenary_two_media, EA = 1e5 N, went to −2.4 kN)
}


# ---------------------------------------------------------------------------------------
# callback hygiene
# ---------------------------------------------------------------------------------------


@contextlib.contextmanager
def passive_callback(callback: Callable[[mujoco.MjModel, mujoco.MjData], None] | None) -> Iterator[None]:
    """Install ``callback`` as the process-global ``mjcb_passive`` and always restore the previous one.

    Parameters
    ----------
    callback : callable or None
        ``callback(model, data)``; it adds its forces to ``data.qfrc_passive``.
    """
    previous = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(callback)
    try:
        yield
    finally:
        mujoco.set_mjcb_passive(previous)


# ---------------------------------------------------------------------------------------
# internal loads from the rod state (pure functions)
# ---------------------------------------------------------------------------------------


def rod_internal_loads(
    X: FloatArray,
    rest: FloatArray,
    tension: FloatArray,
    torsion_angle: FloatArray,
    EI: float,
    GJ: float,
    clamped: tuple[bool, bool] = (False, False),
) -> dict[str, FloatArray]:
    """Internal force and moment of a discrete elastic rod, at the edge midpoints.

    The DER gives moments at interior vertices only. At a pinned end the end-vertex moment is
    zero; at a clamped end (a short rigid stub inside the end body) it is the clamp moment,
    taken by linear extrapolation from the two nearest interior vertices — a zero there would
    put a spurious shear of M/l_stub (≈ 10⁴ N on the paper case) into the end edge.

    Parameters
    ----------
    X : ndarray, shape (N, 3)
        Vertex positions, m, ordered from s = 0.
    rest : ndarray, shape (N−1,)
        Unstretched edge lengths, m.
    tension : ndarray, shape (N−1,)
        Edge tensions, N.
    torsion_angle : ndarray, shape (N−2,)
        Twist increment between consecutive edges at each interior vertex
        (θ_e − θ_{e−1} + reference twist), rad.
    EI, GJ : float
        Bending and torsional stiffness, N m².
    clamped : (bool, bool)
        Whether the lower (s = 0) and upper ends are clamped.

    Returns
    -------
    dict
        ``force``, ``moment``, ``tangent`` (N−1, 3) at the edge midpoints, ``twist`` (N−1,)
        the material twist γ (0 at the winch end), ``moment_vertex`` (N, 3).
    """
    e = np.diff(X, axis=0)
    le = np.linalg.norm(e, axis=1)
    t = e / le[:, None]
    N = X.shape[0]
    Mv = np.zeros((N, 3))
    if N > 2:
        e0, e1 = e[:-1], e[1:]
        kb = 2.0 * np.cross(e0, e1) / (le[:-1] * le[1:] + np.sum(e0 * e1, axis=1))[:, None]
        lbar = 0.5 * (rest[:-1] + rest[1:])
        tv = unit(t[:-1] + t[1:])
        Mt = GJ * torsion_angle / lbar
        Mv[1:-1] = EI * kb / lbar[:, None] + Mt[:, None] * tv
        if N > 3:
            sv = np.concatenate([[0.0], np.cumsum(rest)])
            if clamped[0]:
                Mv[0] = Mv[1] + (Mv[1] - Mv[2]) * (sv[1] - sv[0]) / (sv[2] - sv[1])
            if clamped[1]:
                Mv[-1] = Mv[-2] + (Mv[-2] - Mv[-3]) * (sv[-1] - sv[-2]) / (sv[-2] - sv[-3])
        # twist γ at edge midpoints: γ' = Mt/GJ integrated from the winch end (γ = 0 there)
        dgam = torsion_angle  # = γ' · lbar
        gam_edges = np.zeros(N - 1)
        gam_edges[:-1] = -np.cumsum(dgam[::-1])[::-1]
    else:
        gam_edges = np.zeros(N - 1)
    Me = 0.5 * (Mv[:-1] + Mv[1:])
    # shear: F⊥ = t × dM/ds; dM/ds on an edge from its two vertices
    dM = (Mv[1:] - Mv[:-1]) / rest[:, None]
    F = tension[:, None] * t + np.cross(t, dM)
    return {"force": F, "moment": Me, "tangent": t, "twist": gam_edges, "moment_vertex": Mv}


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


class TetherScene:
    """The MuJoCo model of one scenario with its state, loads and pay-out bookkeeping.

    Parameters
    ----------
    scenario : Scenario
    options : dict, optional
        Overrides of :data:`DEFAULT_OPTIONS`.
    with_target : bool
        Weld the ROV to the prescribed-motion target (False: a free ROV, for the dm_control
        environment).
    static : StaticState, optional
        Initial shape (default: the shared :func:`tetherlab.statics.static_state`); tests use
        it for set-ups the pinned–pinned statics does not cover (a horizontal cantilever).
    """

    def __init__(self, scenario: Scenario, options: dict[str, Any] | None = None, *, with_target: bool = True,
                 static: StaticState | None = None) -> None:
        opts = dict(DEFAULT_OPTIONS)
        for k, v in (options or {}).items():
            if k not in DEFAULT_OPTIONS:
                raise ScenarioError(scenario.source, f"[methods.mujoco] {k}", v, f"one of {sorted(DEFAULT_OPTIONS)}")
            opts[k] = v
        self.opts = opts
        self.sc = scenario
        #: the scenario's cable and medium record (the only source of cable numbers here)
        self.params: LoadParams = load_params(scenario)
        if self.params.anisotropic:
            raise SolverError(METHOD, "drag_binormal != drag_normal or drag_law = 'componentwise' needs the material "
                                      "frame, which M4 does not track; use shooting or boxfd for anisotropic drag")
        self.env = scenario.environment
        self.static = static if static is not None else static_state(scenario)
        seg = int(opts["vertices"]) - 1 if opts["vertices"] else scenario.simulation.segments
        if seg < 2:
            raise ScenarioError(scenario.source, "[methods.mujoco] vertices", opts["vertices"], "at least 3 vertices")
        has_rov = not scenario.lower_end_free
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
            dt=float(opts["dt"]),
            edge_solref=float(opts["edge_solref"]),
            edge_dampratio=float(opts["edge_dampratio"]),
            weld_solref=float(opts["weld_solref"]),
            rod_damping=float(opts["rod_damping"]),
            vertex_damping=float(opts["vertex_damping"]),
            extent=extent,
            with_target=with_target and has_rov,
        )
        self.with_target = with_target and has_rov
        self.tension_edges = np.zeros(self.layout.rest.size)
        self._T_filtered: FloatArray | None = None
        self.payout_rate = 0.0      # dℓ/dt of the variable edge, m/s
        self._damping_shift = 0.0   # B / (K imp) of the edge rows, s
        self._weld_lead = 0.0       # B / (K imp) of the weld rows, s (time lead of the ROV target)
        self.rebuilds = 0
        self.settling = False       # True inside a settling step (extra damping in the load callback)
        self.cb_time = 0.0
        self.cb_calls = 0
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
        self.plastic_adr = int(m.flex_plasticadr[self.flex_id]) if hasattr(m, "flex_plasticadr") else -1
        self.rov_id = m.body("rov_hull").id if lay.has_rov else -1
        if lay.has_rov:
            fj = m.joint("rov_free").id
            self.rov_qadr = int(m.jnt_qposadr[fj])
            self.rov_dadr = int(m.jnt_dofadr[fj])
        self.rov_vertices = np.array([i for i, b in enumerate(vb) if b == "rov_hull"], dtype=np.int64)
        self.mocap_id = int(m.body_mocapid[m.body("rov_target").id]) if self.with_target else -1
        self._rows: NDArray[np.int64] | None = None   # efc rows of the edge equality (cached per nefc)
        self._rows_nefc = -1
        self.weld_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "rov_weld") if self.with_target else -1
        self._weld_rows: NDArray[np.int64] | None = None
        self._weld_rows_nefc = -1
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
            if c.rov_qpos is None:
                d.qpos[self.rov_qadr:self.rov_qadr + 3] = self.static.position[0]
                d.qpos[self.rov_qadr + 3:self.rov_qadr + 7] = [1.0, 0.0, 0.0, 0.0]
            else:
                d.qpos[self.rov_qadr:self.rov_qadr + 7] = c.rov_qpos
                d.qvel[self.rov_dadr:self.rov_dadr + 6] = c.rov_qvel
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
        X = self.vertex_positions()
        V = self.vertex_velocities()
        ne = self.layout.rest.size
        theta = np.zeros(ne)
        omega = np.zeros(ne)
        theta[self.tw_edges] = d.qpos[self.tw_qadr]
        omega[self.tw_edges] = d.qvel[self.tw_dof]
        rq = rv = None
        if self.layout.has_rov:
            rq = d.qpos[self.rov_qadr:self.rov_qadr + 7].copy()
            rv = d.qvel[self.rov_dadr:self.rov_dadr + 6].copy()
        return _Carry(X, V, theta, omega, rq, rv)

    # -- state access --------------------------------------------------------------------
    def vertex_positions(self) -> FloatArray:
        """Vertex positions (world), m; shape (N, 3). Call after mj_forward/kinematics for the current state."""
        m, d = self.model, self.data
        n = self.layout.n_vertices
        X = np.empty((n, 3))
        vb = m.flex_vertbodyid[self.vadr:self.vadr + n]
        vloc = m.flex_vert[self.vadr:self.vadr + n] if hasattr(m, "flex_vert") else np.zeros((n, 3))
        X[:] = d.xpos[vb] + np.einsum("nij,nj->ni", d.xmat[vb].reshape(-1, 3, 3), vloc)
        return X

    def vertex_velocities(self) -> FloatArray:
        """Vertex velocities (world), m/s; shape (N, 3)."""
        d = self.data
        n = self.layout.n_vertices
        V = np.zeros((n, 3))
        V[self.free] = d.qvel[self.free_dof]
        if self.rov_vertices.size:
            res = np.zeros(6)
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_BODY, self.rov_id, res, 0)
            X = self.vertex_positions()[self.rov_vertices]
            V[self.rov_vertices] = res[3:] + np.cross(res[:3], X - d.xpos[self.rov_id])
        return V

    # -- loads (the passive callback) --------------------------------------------------
    def add_loads(self, m: mujoco.MjModel, d: mujoco.MjData, out: NDArray[np.float64]) -> None:
        """Add the shared external loads (and the optional ROV wrench) to a generalised-force array.

        Parameters
        ----------
        out : ndarray, shape (nv,)
            ``d.qfrc_passive`` (callback) or ``d.qfrc_applied`` (step1/step2 or dm_control).
        """
        t0 = _time.perf_counter()
        X = self.vertex_positions()
        V = self.vertex_velocities()
        c = self.spec_numbers.vertex_damping
        if self.settling:
            # settling towards the shared static state only: the hanging cable's slow swing is
            # nearly undamped in still fluid, and a residual swing at t = 0 shows in every output
            c += float(self.opts["settle_damping"]) * self.params.mass_per_length * float(np.mean(self.layout.rest))
        Fv = np.empty_like(X)
        rod_vertex_loads(self.params, self.time, X, V, self.layout.rest, c, Fv)  # one compiled call
        out[self.free_dof] += Fv[self.free]
        if self.rov_vertices.size:
            zero = np.zeros(3)
            for i in self.rov_vertices:
                mujoco.mj_applyFT(m, d, Fv[i], zero, X[i], self.rov_id, out)
        if self.external_rov_wrench is not None and self.rov_id >= 0:
            w = self.external_rov_wrench
            mujoco.mj_applyFT(m, d, w[:3], w[3:], d.xipos[self.rov_id], self.rov_id, out)
        self.cb_time += _time.perf_counter() - t0
        self.cb_calls += 1

    def callback(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """``mjcb_passive``: add the shared external loads to ``qfrc_passive``."""
        if m.nv != self.model.nv or m.nbody != self.model.nbody:
            return  # another model in the process: leave it alone
        self.add_loads(m, d, d.qfrc_passive)

    # -- runtime parameter updates ------------------------------------------------------
    def _update_masses(self) -> None:
        """Vertex masses m·l plus (optionally) lumped added mass C_a ρ(wet) A l."""
        m, d = self.model, self.data
        rest = self.layout.rest
        share = np.zeros(self.layout.n_vertices)
        share[:-1] += 0.5 * rest
        share[1:] += 0.5 * rest
        mass = self.params.mass_per_length * share
        self._added = np.zeros(share.size)
        if self.opts["added_mass"]:
            z = np.ascontiguousarray(self.vertex_positions()[:, 2]) if d.xpos.any() else np.zeros(share.size)
            self._added = vertex_added_mass(self.params, z, 0.5 * self.params.diameter, share)
        m.body_mass[self.free_body] = (mass + self._added)[self.free]

    def physical_mass(self) -> float:
        """Physical cable mass the model holds in its free vertex bodies (body masses minus the
        lumped added mass they were given), kg."""
        return float(np.sum(self.model.body_mass[self.free_body]) - np.sum(self._added[self.free]))

    def _initial_filtered_tension(self) -> FloatArray:
        """Start of the rest-length feedback: the settling tension where the layout is unchanged."""
        hold = getattr(self, "_T_hold", None)
        if hold is not None and hold.shape == self.tension_edges.shape:
            return hold.copy()
        return self.tension_edges.copy()

    def _apply_rest_lengths(self) -> None:
        """flexedge_length0 = l0 (1 + T/EA); bending/torsion records and twist inertia of the variable edge."""
        m = self.model
        rest = self.layout.rest
        if self.opts["axial_elasticity"]:
            # relaxed towards l0 (1 + T/EA): the constraint answers a rest-length change
            # impulsively, so the explicit update is low-pass filtered (time constant elastic_tau)
            if self._T_filtered is None or self._T_filtered.shape != self.tension_edges.shape:
                self._T_filtered = self._initial_filtered_tension()
            a = min(1.0, float(self.opts["dt"]) / float(self.opts["elastic_tau"]))
            self._T_filtered += a * (np.clip(self.tension_edges, 0.0, None) - self._T_filtered)
            L0 = rest * (1.0 + np.maximum(self._T_filtered, 0.0) / self.params.axial_stiffness)
        else:
            L0 = rest
        ev = self.layout.variable_edge
        # MuJoCo's equality damping acts on the rate of the *geometric* edge length, so an edge
        # whose rest length grows at ℓ̇ would feel a spurious tension B·m·ℓ̇ (≈ 2.9 kN per m/s at
        # solref 5e-4 1). Shifting its reference by Δ = B ℓ̇ / (K imp) cancels it exactly:
        # aref = −B v − K imp (r − Δ) = −B (v − ℓ̇) − K imp r.
        L0 = L0.copy()
        L0[ev] += self._damping_shift * self.payout_rate
        m.flexedge_length0[self.eadr:self.eadr + self.ne] = L0
        if self.bend_rec.shape[0]:
            r = np.nonzero((self.bend_vertex == ev) | (self.bend_vertex == ev + 1))[0]
            v = self.bend_vertex[r]
            lsum = rest[v - 1] + rest[v]
            m.flex_bending[1 + 10 * r + 4] = self.EI_model / lsum
            m.flex_bending[1 + 10 * r + 8] = self.GJ_model / lsum
        k = np.nonzero(self.tw_edges == ev)[0]
        if k.size:
            jr = 0.5 * self.params.mass_per_length * rest[ev] * (0.5 * self.params.diameter) ** 2
            m.body_inertia[self.tw_body[k[0]]] = jr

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
            self._build(c)
            if self.rebuild_hook is not None:
                self.rebuild_hook(self)
        else:
            lay.rest[ev] = lv
        if lay.rest[lay.variable_edge] <= 0.0:
            raise SolverError(METHOD, f"deployed length {ell:.6g} m is shorter than the fixed edges", time=self.time)
        self._apply_rest_lengths()

    # -- motion ----------------------------------------------------------------------------
    def target_pose(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Prescribed ROV position (m) and orientation quaternion at time t (roll about the static lower tangent)."""
        pos = np.asarray(self.sc.motion.vehicle_position(t), float)
        ang = float(self.sc.motion.roll_angle(t))
        ax = self.static.lower_tangent
        q = np.array([math.cos(ang / 2), *(math.sin(ang / 2) * ax / np.linalg.norm(ax))])
        return pos, q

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
                pos, q = self.target_pose(t_next + self._weld_lead)
                self.data.mocap_pos[self.mocap_id] = pos
                self.data.mocap_quat[self.mocap_id] = q
        self._update_masses()

    def finish_step(self, t_next: float, *, hold: bool = False) -> None:
        """Everything after ``mj_step``: the clock, the tension, the elastic rest lengths."""
        if hold:
            # settling: keep the rest lengths of the shared static tension (no feedback yet)
            self._read_tension()
            return
        self.time = t_next
        if self._T_filtered is None:
            self._read_tension()
            self._T_filtered = self._initial_filtered_tension()
        self._read_tension()
        if self.opts["axial_elasticity"]:
            self._apply_rest_lengths()

    def step(self, t_next: float, *, hold: bool = False) -> None:
        """Advance one MuJoCo step to ``t_next`` (the scenario clock).

        Parameters
        ----------
        hold : bool
            Keep the ends and ℓ where they are (settling).
        """
        self.prepare_step(t_next, hold=hold)
        self.settling = hold
        try:
            mujoco.mj_step(self.model, self.data)
        finally:
            self.settling = False
        self.finish_step(t_next, hold=hold)

    def _read_tension(self) -> None:
        d = self.data
        rows = self._rows
        if rows is None or self._rows_nefc != d.nefc or (rows.size and rows[-1] >= d.nefc):
            rows = np.nonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == self.eq_id))[0]
            self._rows, self._rows_nefc = rows, int(d.nefc)
        if rows.size:
            K, B, imp = d.efc_KBIP[rows[-1], 0], d.efc_KBIP[rows[-1], 1], d.efc_KBIP[rows[-1], 2]
            if K > 0 and imp > 0:
                self._damping_shift = float(B / (K * imp))
        if self.with_target and self.layout.has_rov:
            if self._weld_rows is None or self._weld_rows_nefc != d.nefc:
                self._weld_rows = np.nonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                                             & (d.efc_id == self.weld_id))[0]
                self._weld_rows_nefc = int(d.nefc)
            if self._weld_rows.size:
                K, B, imp = d.efc_KBIP[self._weld_rows[0], :3]
                if K > 0 and imp > 0:
                    self._weld_lead = float(B / (K * imp))
        if rows.size == self.ne:
            self.tension_edges = -d.efc_force[rows]
        elif rows.size:
            # rigid stubs produce no row: fill the non-rigid edges in order
            T = np.interp(np.arange(self.ne), self._nonrigid_edges(), -d.efc_force[rows]) if rows.size == self._nonrigid_edges().size else self.tension_edges
            self.tension_edges = T

    def _nonrigid_edges(self) -> NDArray[np.int64]:
        skip = set()
        if self.layout.has_rov and self.layout.rov_clamped:
            skip.add(0)
        if self.layout.winch_clamped:
            skip.add(self.ne - 1)
        return np.array([e for e in range(self.ne) if e not in skip], dtype=np.int64)

    # -- measurements -------------------------------------------------------------------
    def forward(self, t_next: float | None = None) -> None:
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
        """
        if t_next is not None:
            self.prepare_step(t_next)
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
        offset, not a stretch, and is added back before comparing.
        """
        L = self.data.flexedge_length[self.eadr:self.eadr + self.ne].copy()
        L0 = self.model.flexedge_length0[self.eadr:self.eadr + self.ne]
        L[self.layout.variable_edge] += (float(self.opts["dt"]) + self._damping_shift) * self.payout_rate
        return float(np.max(np.abs(L / L0 - 1.0)))

    def path_error(self) -> float:
        """Distance of the ROV attachment point from the prescribed position, m (0 without ROV)."""
        if not self.layout.has_rov:
            return 0.0
        pos, _ = self.target_pose(self.time)
        return float(np.linalg.norm(self.data.xpos[self.rov_id] - pos))


# ---------------------------------------------------------------------------------------
# the solver contract
# ---------------------------------------------------------------------------------------


def _extrapolated(s_edge: FloatArray, values: FloatArray, length: float) -> tuple[FloatArray, FloatArray]:
    """Edge-midpoint samples plus linear extrapolation to s = 0 and s = ℓ."""
    if s_edge.size < 2:
        return np.array([0.0, length]), np.array([values[0], values[0]])
    v0 = values[0] + (values[1] - values[0]) * (0.0 - s_edge[0]) / (s_edge[1] - s_edge[0])
    v1 = values[-1] + (values[-1] - values[-2]) * (length - s_edge[-1]) / (s_edge[-1] - s_edge[-2])
    return np.concatenate([[0.0], s_edge, [length]]), np.concatenate([[v0], values, [v1]])


def record_scene(rec: ResultRecorder, scene: TetherScene, t: float) -> dict[str, FloatArray]:
    """Measure the scene (after :meth:`TetherScene.forward`) and add one row to ``rec``."""
    L = scene.internal_loads()
    ell = scene.deployed_length
    loads = project_loads(L["force"], L["moment"], L["tangent"], L["twist"])
    s_load = None
    ext = {}
    for k, v in loads.items():
        s_load, ext[k] = _extrapolated(L["s_edge"], v, ell)
    _, gam = _extrapolated(L["s_edge"], L["twist"], ell)
    twist_v = np.interp(L["s_vertex"], s_load, gam)
    rec.record(t, ell, L["s_vertex"], L["position"], ext, twist=twist_v, load_s=s_load)
    return ext


def solve(scenario: Scenario, *, variant: str | None = None, options: dict[str, Any] | None = None,
          progress: bool = False) -> Result:
    """Run the MuJoCo scene on a scenario.

    Parameters
    ----------
    scenario : Scenario
    variant : str, optional
        Only ``"default"``.
    options : dict, optional
        See :data:`DEFAULT_OPTIONS`.
    progress : bool
        Show a tqdm bar.

    Raises
    ------
    SolverError
        Edge strain above ``max_strain``, ROV path error above ``max_path_error``, non-finite state.
    """
    if variant not in (None, "default"):
        raise KeyError(f"mujoco has no variant {variant!r}; it offers {list(VARIANTS)}")
    wall0 = _time.perf_counter()
    scene = TetherScene(scenario, options)
    opts = scene.opts
    dt = float(opts["dt"])
    rec = ResultRecorder(scenario.sigma())
    out_times = scenario.output_times()
    t0 = scenario.t_start
    n_steps = math.ceil((scenario.simulation.duration - t0) / dt - 1e-9)
    max_strain = 0.0
    max_path = 0.0
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=n_steps, desc="mujoco", unit="step", leave=False)
        except ImportError:  # pragma: no cover
            bar = None
    with passive_callback(scene.callback):
        n_settle = round(float(opts["settle"]) / dt)
        for k in range(n_settle):
            scene.step(t0, hold=True)
            if not np.all(np.isfinite(scene.data.qpos)):
                raise SolverError(METHOD, "non-finite state while settling", time=t0, step=-n_settle + k)
        scene.cb_time = 0.0
        scene.cb_calls = 0
        step_wall0 = _time.perf_counter()
        k_out = 0
        scene.forward(t0 + dt)
        if out_times.size and abs(out_times[0] - t0) < 0.5 * dt:
            record_scene(rec, scene, float(out_times[0]))
            k_out = 1
        for k in range(1, n_steps + 1):
            t = t0 + k * dt
            scene.step(t)
            if bar is not None:
                bar.update(1)
            strain = scene.step_strain()
            if not math.isfinite(strain) or not np.all(np.isfinite(scene.data.qpos)):
                raise SolverError(METHOD, "non-finite state", time=t, step=k)
            max_strain = max(max_strain, strain)
            if strain > float(opts["max_strain"]):
                raise SolverError(METHOD, f"edge strain {strain:.3e} exceeds max_strain = {opts['max_strain']:.1e} "
                                          f"(reduce dt or edge_solref)", time=t, step=k)
            while k_out < out_times.size and out_times[k_out] <= t + 0.5 * dt:
                scene.forward(t + dt)
                perr = scene.path_error()
                max_path = max(max_path, perr)
                if perr > float(opts["max_path_error"]):
                    raise SolverError(METHOD, f"ROV is {perr:.4g} m from its prescribed path "
                                              f"(max_path_error = {opts['max_path_error']} m)", time=t, step=k)
                record_scene(rec, scene, float(out_times[k_out]))
                k_out += 1
        step_wall = _time.perf_counter() - step_wall0
    if bar is not None:
        bar.close()
    if not rec.rows:
        raise SolverError(METHOD, "no output time inside the simulated interval")
    steps = max(n_steps, 1)
    meta = {
        "method": METHOD,
        "vertices": scene.layout.n_vertices,
        "dt_mujoco": dt,
        "options": {k: v for k, v in opts.items()},
        "steps": n_steps,
        "rebuilds": scene.rebuilds,
        "max_edge_strain": max_strain,
        "max_path_error_m": max_path,
        "steps_per_second": steps / max(step_wall, 1e-12),
        "real_time_factor": (scenario.simulation.duration - t0) / max(step_wall, 1e-12),
        "callback_share": scene.cb_time / max(step_wall, 1e-12),
        "callback_us_per_call": 1e6 * scene.cb_time / max(scene.cb_calls, 1),
        "EI_model": scene.EI_model,
        "GJ_model": scene.GJ_model,
        "notes": "added mass lumped isotropically into vertex masses; twist reference frames re-initialised at rebuilds",
        "wall_time_total_s": _time.perf_counter() - wall0,
    }
    return rec.build(meta)
