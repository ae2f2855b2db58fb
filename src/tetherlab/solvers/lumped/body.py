"""The vehicle as a body in the lumped-mass method (M2, issue #12; docs/vehicle.md §M2).

Private to :mod:`.lumped`. Node 0 carries the body: in every RK4 stage its acceleration is
:func:`tetherlab.vehicle.acceleration` with

* ``tether_force`` = the total force the cable model puts on node 0 (the axial force of
  segment 0, the bending forces of the joints next to it when bending is on, and the half
  segment's lumped weight, buoyancy and drag), and
* ``extra_mass`` = m_half, the half segment's mass plus its normal added mass (the node's
  mass taken isotropic; ≈ 0.4 kg against the body's 200–280 kg).

Node 0 is then integrated like the interior nodes. The force on the body proper, recorded as
``tether_force_on_vehicle``, is F_node0 − m_half a, so that the body's own equation
M a = F_ext + F_thr + F_teth holds at every recorded state (the momentum balance of the
body alone). The thrust is held over each RK4 step and updated by
:func:`tetherlab.vehicle.controller_update` at the end of a step that ends on a sample instant
(:func:`tetherlab.vehicle.is_sample_instant`), from the state at that instant; the step is
fitted to ``[simulation] dt`` (sample times and outputs are whole multiples of it), so every
sample instant is a step boundary. The whole step loop between two output times is one
compiled call (:func:`integrate_body`), as for a prescribed lower end.

The static start: the nodes start on the static state the variant starts from (the shared one
for like-for-like, the flexible one for published), relaxed with node 0 held at
``[lower_end] position`` (the body is at rest there at t_start, as in the shared static
state). The controller starts from :func:`tetherlab.vehicle.body_start` with the relaxed
discrete cable's pull on node 0 rather than the continuum F(0), so that the body starts at
rest *in equilibrium with this cable* (thrust + F_ext + pull = 0 where the controller acts):
at 10 segments the two pulls differ by 10 % on paper case A (7 N), at 60 by 0.3 %, and
balancing the continuum value would start the body with that imbalance. With free depth the
vertical imbalance (net buoyancy against the pull) is the scenario's and the variant's: the
published (flexible) chain pulls the case-A body up by 43.7 N where the bent rod pulls it down
by 24.7 N, so that body starts to rise at t_start (docs/vehicle.md: use a pre-run to settle).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab import vehicle as V
from tetherlab.loads import LoadParams
from tetherlab.solvers.lumped import kernels as K
from tetherlab.solvers.lumped.model import LumpedModel
from tetherlab.solvers.lumped.settings import output_step
from tetherlab.vehicle import BodyParams


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@numba.njit(cache=True, error_model="numpy", fastmath=K._FASTMATH)
def integrate_body(
    r: FloatArray, v: FloatArray, seg_len: FloatArray, n: int, nsteps: int, dt: float, t0: float, t_start: float,
    tab_len: FloatArray, tab_rate: FloatArray, tab_uc: FloatArray, ref_pos: FloatArray, ref_vel: FloatArray,
    lp: LoadParams, par: FloatArray, ipar: IntArray, t_top: FloatArray, t_bot: FloatArray, variable_length: bool,
    counters: IntArray, b: BodyParams, thrust: FloatArray, integ: FloatArray, smooth_insertion: bool = True,
) -> tuple:
    """Classical RK4 over ``nsteps`` fixed steps with the body at node 0 (see the module docstring).

    Parameters
    ----------
    r, v, seg_len, n, nsteps, dt, tab_len, tab_rate, tab_uc, lp, par, ipar, t_top, t_bot,
    variable_length, counters, smooth_insertion : see :func:`.kernels.integrate`
        (``ipar[I_FREE_BOTTOM]`` is 0: the cable kernels leave node 0 to this function).
    t0 : float
        Time of the state at the call, s.
    t_start : float
        The scenario's start, s (the controller's clock).
    ref_pos, ref_vel : ndarray, shape (nsteps, 3)
        The controller's reference track at the step ends t0 + (k + 1) dt, m and m/s.
    b : BodyParams
    thrust, integ : ndarray, shape (3,)
        The held thrust (N, world) and the controller's integrator state; updated in place at
        the sample instants.

    Returns
    -------
    n : int
        Nodes in use at the end.
    status : int
        OK or a failure code of :mod:`.kernels`.
    bad_step : int
        Step (0-based, within this call) of the failure, −1 if none.
    """
    cap = r.shape[0]
    work = K.make_work(cap)  # (the kernels' 11 work arrays; the force code is compiled once, in K._acc_a)
    l0 = par[K.P_L0]
    fixed = 0.0
    for k in range(n - 2):
        fixed += seg_len[k]
    scratch = (np.empty_like(r), np.empty_like(v), np.empty_like(r), np.empty_like(v), np.empty_like(r),
               np.empty_like(v), np.empty_like(r), np.empty_like(v), np.empty_like(v))
    a_old = np.zeros_like(v)
    body = (np.empty(3), np.empty(3))
    for step in range(nsteps):
        j0 = 2 * step
        _rk4_body_step(r, v, n, seg_len, fixed, dt, t0 + step * dt, j0, tab_len, tab_rate, tab_uc, lp, par, ipar,
                       t_top, t_bot, b, thrust, scratch, work, body)
        status = K._check_state(r, v, n, seg_len)
        if status != K.OK:
            return n, status, step
        t1 = t0 + (step + 1) * dt
        if V.is_sample_instant(b, t_start, t1):
            V.controller_update(b, t1, r[0], v[0], ref_pos[step], ref_vel[step], integ, thrust, integ)
        if variable_length:
            top = tab_len[j0 + 2] - fixed
            seg_len[n - 2] = top
            if top >= 1.5 * l0:
                if n + 1 > cap:
                    return n, K.CAPACITY, step
                if smooth_insertion:
                    K.accelerations(r, v, n, seg_len, tab_rate[j0 + 2], tab_uc[j0 + 2], lp, par, ipar, t_top, t_bot,
                                    a_old, work)
                f = K._insert_node(r, v, n, seg_len, top, l0, tab_rate[j0 + 2])
                fixed += l0
                n += 1
                counters[0] += 1
                if smooth_insertion:
                    K._consistent_insertion(r, v, n, seg_len, f, a_old, tab_rate[j0 + 2], tab_uc[j0 + 2],
                                            lp, par, ipar, t_top, t_bot, work)
            elif top < 0.5 * l0:
                if n <= 3:
                    return n, K.TOO_SHORT, step
                fixed = K._merge_node(r, v, n, seg_len, top, fixed)
                n -= 1
                counters[1] += 1
    seg_len[n - 2] = tab_len[2 * nsteps] - fixed
    return n, K.OK, -1



@numba.njit(cache=True, inline="always", error_model="numpy")
def _rk4_body_step(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, fixed: float, dt: float, t: float, j0: int,
    tab_len: FloatArray, tab_rate: FloatArray, tab_uc: FloatArray, lp: LoadParams, par: FloatArray, ipar: IntArray,
    t_top: FloatArray, t_bot: FloatArray, b: BodyParams, thrust: FloatArray, scratch: tuple, work: tuple, body: tuple,
) -> None:
    """One RK4 step as :func:`.kernels._rk4_step`, node 0 moving with the body's equation."""
    r1, v1 = scratch[0], scratch[1]
    f0, a0 = body
    for stage in range(4):
        j = j0 + (stage + 1) // 2  # stage times t, t + Δt/2, t + Δt/2, t + Δt
        rs = r if stage == 0 else r1
        vs = v if stage == 0 else v1
        seg_len[n - 2] = tab_len[j] - fixed
        kv = scratch[3 + 2 * stage] if stage < 3 else scratch[8]
        K._accelerations(rs, vs, n, seg_len, tab_rate[j], tab_uc[j, 0], tab_uc[j, 1], tab_uc[j, 2], lp, par, ipar,
                         t_top, t_bot, kv, work)
        force = work[0]
        for c in range(3):
            f0[c] = force[0, c]
        V.acceleration(b, lp, t + 0.5 * dt * (j - j0), rs[0], vs[0], thrust, f0, a0, work[1][0] + work[2][0])
        for c in range(3):
            kv[0, c] = a0[c]
        if stage < 3:
            kr = scratch[2 + 2 * stage]
            h = 0.5 * dt if stage < 2 else dt
            for i in range(n):
                for c in range(3):
                    kr[i, c] = vs[i, c]
                    r1[i, c] = r[i, c] + h * vs[i, c]
                    v1[i, c] = v[i, c] + h * kv[i, c]
    k1r, k1v, k2r, k2v, k3r, k3v, k4v = scratch[2], scratch[3], scratch[4], scratch[5], scratch[6], scratch[7], scratch[8]
    h6 = dt / 6.0
    for i in range(n):
        for c in range(3):
            r[i, c] += h6 * (k1r[i, c] + 2.0 * k2r[i, c] + 2.0 * k3r[i, c] + v1[i, c])
            v[i, c] += h6 * (k1v[i, c] + 2.0 * k2v[i, c] + 2.0 * k3v[i, c] + k4v[i, c])


class LumpedBody:
    """The body at node 0 of a :class:`.lumped.LumpedModel`: its controller state and stepping.

    Parameters
    ----------
    model : LumpedModel
        Built (and relaxed) on the static state, node 0 at ``[lower_end] position``; the
        controller starts balanced against the relaxed cable's pull on node 0
        (:func:`tetherlab.vehicle.body_start`).

    Attributes
    ----------
    thrust, integrator : ndarray, shape (3,)
        The held thrust (N, world) and the controller's integrator state.
    """

    def __init__(self, model: LumpedModel) -> None:
        _, _, _, rate, uc = model.boundary(np.array([model.t]))
        #: the discrete static pull on the body at rest, N: the relaxed cable's force on node 0
        self.static_pull = model.evaluate(uc[0], float(rate[0]))["force"][0].copy()
        #: F(0) of the (continuum) static state the nodes started on, N
        self.static_force = np.asarray(model.static.force[0], dtype=float).copy()
        start = V.body_start(model.scenario, self.static_pull)
        self.model = model
        self.params: BodyParams = start.params
        self.thrust = np.ascontiguousarray(start.thrust, dtype=float).copy()
        self.integrator = np.ascontiguousarray(start.integrator, dtype=float).copy()
        self.t_start = float(model.scenario.t_start)
        model.r[0] = start.position
        model.v[0] = start.velocity

        #: the RK4 step, s: the largest ≤ the method's step that fits [simulation] dt a whole number of times
        self.dt = output_step(model.scenario, model.settings.dt)

    def meta(self) -> dict[str, Any]:
        """What the Result's ``meta`` says about the body's start (N, world)."""
        return {"body_static_pull_N": self.static_pull.tolist(), "body_static_force_N": self.static_force.tolist(),
                "body_start": "at rest at [lower_end] position, the cable relaxed with node 0 held there; the "
                              "controller balanced against the relaxed cable's pull (body_static_pull_N; "
                              "body_static_force_N is the continuum static state's F(0))"}

    def advance(self, t_end: float) -> None:
        """Integrate the cable and the body from ``model.t`` to ``t_end`` (one compiled call).

        Raises
        ------
        SolverError
            On a non-finite state, a blow-up, or running out of nodes (time and step named).
        """
        m = self.model
        span = t_end - m.t
        if span <= 0:
            return
        nsteps = max(1, int(round(span / self.dt)))
        dt = span / nsteps
        ts = m.t + 0.5 * dt * np.arange(2 * nsteps + 1)
        _, _, ell, rate, uc = m.boundary(ts)
        ref_pos, ref_vel = V.reference_track(m.scenario, ts[2::2])
        n, status, bad = integrate_body(
            m.r, m.v, m.seg_len, m.n, nsteps, dt, float(m.t), self.t_start, ell, rate, uc, ref_pos, ref_vel,
            m.lp, m.par, m.ipar, m.t_top, m.t_bot, m.variable_length, m.counters, self.params, self.thrust,
            self.integrator,
        )
        m.finish_advance(int(n), int(status), int(bad), nsteps, dt, t_end)

    def series(self, t: float) -> dict[str, Any]:
        """The four vehicle series at the model's state (time t): position, velocity, the held
        thrust and the force on the body proper F_node0 − m_half a (docs/vehicle.md §M2), (3,) each."""
        m = self.model
        _, _, _, rate, uc = m.boundary(np.array([t]))
        ev = m.evaluate(uc[0], float(rate[0]))
        f0 = np.ascontiguousarray(ev["force"][0])
        m_half = float(ev["mass_axial"][0] + ev["mass_added"][0])
        a = np.empty(3)
        r0 = m.r[0].copy()
        v0 = m.v[0].copy()
        V.acceleration(self.params, m.lp, float(t), r0, v0, self.thrust, f0, a, m_half)
        return {
            "vehicle_position": r0,
            "vehicle_velocity": v0,
            "thrust": self.thrust.copy(),
            "tether_force_on_vehicle": f0 - m_half * a,
        }
