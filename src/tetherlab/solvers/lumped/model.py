"""The lumped-mass chain of one run: state, parameters and the compiled RK4 advance (private to M2)."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import project_loads
from tetherlab.loads import LoadParams, load_params
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers.lumped import kernels as K
from tetherlab.solvers.lumped.settings import NAME, Boundary, LumpedSettings, initial_static_state, resolve_settings, scenario_boundary

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


class LumpedModel:
    """State and parameters of one lumped-mass cable; advances with the compiled RK4 loop.

    Build with :meth:`from_scenario`. Tests may replace the state (:meth:`set_state`), the
    clamp tangents and the boundary (``model.boundary = fixed_boundary(...)``).

    Attributes
    ----------
    r, v : ndarray, shape (cap, 3)
        Node positions (m) and velocities (m/s); rows ``0..n-1`` in use.
    seg_len : ndarray, shape (cap − 1,)
        Unstretched segment lengths, m.
    n : int
        Nodes in use.
    t : float
        Time of the state, s.
    """

    def __init__(self, scenario: Scenario, settings: LumpedSettings, capacity: int) -> None:
        self.scenario = scenario
        self.settings = settings
        c = scenario.cable
        #: cable and media, the shared load record (loads.point_load reads it in the kernels)
        self.lp: LoadParams = load_params(scenario)
        #: the method's numerical parameters: the EA actually used, damping, segment lengths
        self.par = np.zeros(K.N_PAR)
        self.par[K.P_EA] = settings.EA
        self.par[K.P_DAMP] = settings.damping_ratio * math.sqrt(settings.EA * self.lp.mass_per_length)
        self.par[K.P_L0] = settings.l0
        self.par[K.P_LBAR_CLAMP] = 0.5 * settings.l0
        self.ipar = np.zeros(K.N_IPAR, dtype=np.int64)
        self.ipar[K.I_NO_COMPRESSION] = int(settings.no_compression)
        self.ipar[K.I_BENDING] = int(settings.bending)
        self.ipar[K.I_CLAMP_TOP] = int(settings.bending and scenario.winch.bending == "clamped")
        self.ipar[K.I_CLAMP_BOTTOM] = int(
            settings.bending and not scenario.lower_end_free and scenario.lower_end.bending == "clamped"
        )
        self.ipar[K.I_FREE_BOTTOM] = int(scenario.lower_end_free)
        if c.drag_binormal != c.drag_normal or c.drag_law != "crossflow":
            raise ScenarioError(
                scenario.source, "[cable] drag_binormal / drag_law", (c.drag_binormal, c.drag_law),
                "the cross-flow law with C_b = C_n for the lumped-mass method (it has no material frame)",
            )
        self.t_top = np.array([0.0, 0.0, 1.0])
        self.t_bot = np.array([0.0, 0.0, 1.0])
        self.r = np.zeros((capacity, 3))
        self.v = np.zeros((capacity, 3))
        self.seg_len = np.ones(capacity - 1)
        self.n = 0
        self.t = scenario.t_start
        self.steps = 0
        #: smallest RK4 step of the run (relaxation excluded), s
        self.dt_min = math.inf
        self.counters = np.zeros(2, dtype=np.int64)
        self.boundary: Boundary = scenario_boundary(scenario)
        self.variable_length = True
        self._work = K.make_work(capacity)
        #: the static state the nodes started on (set by from_scenario), and what was done to it
        self.static: Any = None
        self.static_notes: list[str] = []

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        variant: str | None = None,
        options: dict[str, Any] | None = None,
        *,
        static: bool = True,
    ) -> LumpedModel:
        """Nodes on the shared static state at ``t_start`` (not yet relaxed).

        With ``static=False`` the nodes start on the straight chord (for set-ups that have no
        static state, e.g. zero gravity; the caller then sets the state).
        """
        settings = resolve_settings(scenario, variant, options)
        t = np.linspace(scenario.t_start, scenario.simulation.duration, 4001)
        ell_max = float(np.max(scenario.motion.length(t)))
        capacity = math.ceil(ell_max / settings.l0) + 4
        model = cls(scenario, settings, capacity)
        n = settings.segments + 1
        if not static:
            a = np.asarray(scenario.motion.vehicle_position(scenario.t_start), dtype=float)
            b = np.asarray(scenario.winch.position, dtype=float)
            r = a + np.outer(np.linspace(0.0, 1.0, n), b - a)
            model.set_state(r, np.zeros((n, 3)), np.full(n - 1, settings.l0))
            model.t_top = model.t_bot = (b - a) / np.linalg.norm(b - a)
            return model
        st, used = initial_static_state(scenario, settings, model.static_notes)
        if used != settings:
            model.settings = used
            model.ipar[K.I_NO_COMPRESSION] = int(used.no_compression)
        s = np.linspace(0.0, st.length, n)
        model.set_state(st.interpolate(s)["position"], np.zeros((n, 3)), np.full(n - 1, settings.l0))
        model.t_top = st.upper_tangent
        model.t_bot = st.lower_tangent
        model.static = st
        return model

    def set_state(self, r: FloatArray, v: FloatArray, seg_len: FloatArray) -> None:
        """Replace the nodes: r, v of shape (n, 3), seg_len of shape (n − 1,)."""
        n = r.shape[0]
        if n > self.r.shape[0]:
            raise ValueError(f"{n} nodes exceed the capacity {self.r.shape[0]}")
        self.r[:n] = r
        self.v[:n] = v
        self.seg_len[: n - 1] = seg_len
        self.n = n

    # -- stepping ----------------------------------------------------------------------
    def advance(self, t_end: float, *, kinetic_damping: bool = False, boundary: Boundary | None = None) -> None:
        """Integrate from ``self.t`` to ``t_end`` with the largest step ≤ settings.dt that fits.

        Raises
        ------
        SolverError
            On a non-finite state, a blow-up, or running out of nodes (time and step named).
        """
        span = t_end - self.t
        if span <= 0:
            return
        nsteps = max(1, math.ceil(span / self.settings.dt - 1e-9))
        dt = span / nsteps
        ts = self.t + 0.5 * dt * np.arange(2 * nsteps + 1)
        rb, vb, ell, rate, uc = (boundary or self.boundary)(ts)
        n, status, bad = K.integrate(
            self.r, self.v, self.seg_len, self.n, nsteps, dt, rb, vb, ell, rate, uc,
            self.lp, self.par, self.ipar, self.t_top, self.t_bot, self.variable_length, kinetic_damping, self.counters,
        )
        self.finish_advance(int(n), int(status), int(bad), nsteps, dt, t_end)

    def finish_advance(self, n: int, status: int, bad: int, nsteps: int, dt: float, t_end: float) -> None:
        """Book a compiled call's outcome: raise on a failure status, else count the steps.

        Raises
        ------
        SolverError
            For a status other than OK (time and step of the failure named).
        """
        if status != K.OK:
            step = self.steps + bad + 1
            t_fail = self.t + (bad + 1) * dt
            reason = {
                K.NOT_FINITE: "non-finite node position or velocity (NaN/inf)",
                K.BLOW_UP: f"blow-up: a segment strain beyond {K.MAX_STRAIN} or a node speed above {K.MAX_SPEED} m/s",
                K.CAPACITY: "more nodes needed than allocated for the longest ℓ(t)",
                K.TOO_SHORT: "the cable is down to two segments (retrieved too far)",
            }[int(status)]
            raise SolverError(NAME, f"{reason} (dt = {dt:.4g} s, {n} nodes)", time=t_fail, step=step)
        self.n = int(n)
        self.steps += nsteps
        self.dt_min = min(self.dt_min, dt)
        self.t = t_end

    # -- diagnostics -------------------------------------------------------------------
    def evaluate(self, uc: FloatArray, top_rate: float = 0.0) -> dict[str, FloatArray]:
        """Forces and segment data of the current state (copies).

        Returns
        -------
        dict
            force (n, 3) total nodal force N; mass_axial, mass_added (n,) kg; node_tangent (n, 3);
            seg_dir (n−1, 3); seg_stretch (n−1,) m; seg_tension (n−1,) N.
        """
        w = self._work
        K.nodal_forces(self.r, self.v, self.n, self.seg_len, top_rate, np.asarray(uc, dtype=float),
                       self.lp, self.par, self.ipar, self.t_top, self.t_bot, w)
        n = self.n
        return {
            "force": w[0][:n].copy(),
            "mass_axial": w[1][:n].copy(),
            "mass_added": w[2][:n].copy(),
            "node_tangent": w[3][:n].copy(),
            "seg_dir": w[4][: n - 1].copy(),
            "seg_stretch": w[5][: n - 1].copy(),
            "seg_tension": w[6][: n - 1].copy(),
        }

    def residual(self, uc: FloatArray) -> float:
        """Largest force on a free node relative to its weight in air (static residual)."""
        ev = self.evaluate(uc)
        first = 0 if self.ipar[K.I_FREE_BOTTOM] else 1
        f = np.linalg.norm(ev["force"][first : self.n - 1], axis=1)
        g = max(self.lp.gravity, 1e-3)
        scale = np.maximum(ev["mass_axial"][first : self.n - 1] * g, 1e-12)
        if not np.all(np.isfinite(f)):
            return math.inf
        return float(np.max(f / scale)) if f.size else 0.0

    def arc_length(self) -> FloatArray:
        """Unstretched arc length of the nodes from the lower end, m; shape (n,)."""
        return np.concatenate([[0.0], np.cumsum(self.seg_len[: self.n - 1])])

    def energy(self) -> dict[str, float]:
        """Kinetic, axial, bending and gravity energy, J (gravity: Σ W_i Λ_i z_i).

        Exact invariant only with drag and damping off, constant wet fractions and zero added
        mass (a configuration-dependent mass matrix is not Hamiltonian in this model).
        """
        ev = self.evaluate(np.zeros(3))
        n = self.n
        v = self.v[:n]
        q = ev["node_tangent"]
        vq = np.sum(v * q, axis=1)
        kin = 0.5 * np.sum(ev["mass_axial"] * np.sum(v * v, axis=1) + ev["mass_added"] * (np.sum(v * v, axis=1) - vq**2))
        l = self.seg_len[: n - 1]
        eps = ev["seg_stretch"] / l - 1.0
        if self.settings.no_compression:
            eps = np.maximum(eps, 0.0)
        axial = 0.5 * self.settings.EA * float(np.sum(l * eps**2))
        bend = 0.0
        if self.settings.bending:
            qd = ev["seg_dir"]
            lbar = np.array([K.joint_length(self.seg_len, i, n - 1, self.settings.l0) for i in range(1, n - 1)])
            bend = float(np.sum(self.settings.EI / lbar * (1.0 - np.sum(qd[1:] * qd[:-1], axis=1))))
            if self.ipar[K.I_CLAMP_TOP]:
                bend += self.settings.EI / (0.5 * l[-1]) * (1.0 - float(qd[-1] @ self.t_top))
            if self.ipar[K.I_CLAMP_BOTTOM]:
                bend += self.settings.EI / self.par[K.P_LBAR_CLAMP] * (1.0 - float(qd[0] @ self.t_bot))
        # static nodal force without the axial/bending parts = weight + buoyancy (drag is zero at v = 0 only)
        fz_weight = self._nodal_weight()
        grav = -float(np.sum(fz_weight * self.r[:n, 2]))
        return {"kinetic": float(kin), "axial": axial, "bending": bend, "gravity": grav,
                "total": float(kin) + axial + bend + grav}

    def _nodal_weight(self) -> FloatArray:
        """Vertical weight+buoyancy force on each node, N (negative sinks); shape (n,)."""
        saved = (self.v[: self.n].copy(), self.par[K.P_EA], self.par[K.P_DAMP], int(self.ipar[K.I_BENDING]))
        try:
            # at rest in still water the drag vanishes; without EA, damping and bending only
            # weight and buoyancy are left
            self.v[: self.n] = 0.0
            self.par[K.P_EA] = 0.0
            self.par[K.P_DAMP] = 0.0
            self.ipar[K.I_BENDING] = 0
            fz = self.evaluate(np.zeros(3))["force"][:, 2]
        finally:
            self.v[: self.n] = saved[0]
            self.par[K.P_EA], self.par[K.P_DAMP] = saved[1], saved[2]
            self.ipar[K.I_BENDING] = saved[3]
        return fz

    # -- output ------------------------------------------------------------------------
    def node_moments(self, seg_dir: FloatArray) -> FloatArray:
        """Bending moment vectors at the nodes, N·m; shape (n, 3) (§4 moment output)."""
        n = self.n
        M = np.zeros((n, 3))
        if not self.settings.bending:
            return M
        EI = self.settings.EI
        l = self.seg_len[: n - 1]

        def joint(qa: FloatArray, qb: FloatArray, lbar: FloatArray) -> FloatArray:
            cr = np.cross(qa, qb)
            sn = np.linalg.norm(cr, axis=-1)
            kappa = np.arctan2(sn, np.sum(qa * qb, axis=-1)) / lbar
            with np.errstate(invalid="ignore", divide="ignore"):
                axis = np.where(sn[..., None] > 0, cr / np.where(sn > 0, sn, 1.0)[..., None], 0.0)
            return EI * kappa[..., None] * axis

        lbar = np.array([K.joint_length(self.seg_len, i, n - 1, self.settings.l0) for i in range(1, n - 1)])
        M[1 : n - 1] = joint(seg_dir[:-1], seg_dir[1:], lbar)
        lc = self.par[K.P_LBAR_CLAMP]
        if self.ipar[K.I_CLAMP_TOP]:
            M[n - 1] = joint(seg_dir[-1][None], self.t_top[None], np.array([0.5 * l[-1]]))[0]
        if self.ipar[K.I_CLAMP_BOTTOM]:
            M[0] = joint(self.t_bot[None], seg_dir[0][None], np.array([lc]))[0]
        return M

    def loads(self, t: float, end_force: FloatArray | None = None) -> dict[str, Any]:
        """Internal loads at [0, segment midpoints, ℓ] in the material frame; ``end_force`` (3,) N
        replaces the lower end's reaction (a body: the force on the body proper).

        Returns
        -------
        dict
            ``s_load`` (n+1,), ``twist_nodes`` (n,), the six load fields (n+1,) (moments and
            shears NaN without bending), ``force`` (n+1, 3) global.
        """
        sc = self.scenario
        n = self.n
        _, _, _, rate, uc = self.boundary(np.array([t]))
        ev = self.evaluate(uc[0], float(rate[0]))
        q = ev["seg_dir"]
        l = self.seg_len[: n - 1]
        eps = ev["seg_stretch"] / l - 1.0
        s_nodes = self.arc_length()
        ell = s_nodes[-1]
        s_load = np.concatenate([[0.0], 0.5 * (s_nodes[1:] + s_nodes[:-1]), [ell]])
        # end reactions of the discrete model
        if end_force is not None:
            f0 = np.asarray(end_force, dtype=float)
        elif self.ipar[K.I_FREE_BOTTOM]:
            f0 = np.zeros(3)
        else:
            a0 = np.atleast_2d(sc.motion.vehicle_acceleration(np.array([t])))[0] if not sc.lower_end_free else np.zeros(3)
            qh = ev["node_tangent"][0]
            a0q = float(a0 @ qh)
            inertia = ev["mass_axial"][0] * a0 + ev["mass_added"][0] * (a0 - a0q * qh)
            f0 = ev["force"][0] - inertia
        fN = -ev["force"][n - 1]
        force = np.concatenate([f0[None], ev["seg_tension"][:, None] * q, fN[None]])
        tangent = np.concatenate([q[:1], q, q[-1:]])
        # torsion, quasi-static (§4, §6.3)
        gamma_v = float(sc.motion.roll_angle(t)) if not sc.lower_end_free else 0.0
        swivel = sc.winch.torsion == "swivel"
        mt = 0.0 if swivel else self.settings.GJ * gamma_v / ell
        twist_nodes = np.full(n, gamma_v) if swivel else gamma_v * (1.0 - s_nodes / ell)
        twist_load = np.interp(s_load, s_nodes, twist_nodes)
        out: dict[str, Any] = {"s_load": s_load, "twist_nodes": twist_nodes, "min_strain": float(np.min(eps)),
                               "slack_segments": int(np.sum(eps < 0.0))}
        if self.settings.bending:
            Mn = self.node_moments(q)
            shear = np.cross(q, (Mn[1:] - Mn[:-1]) / l[:, None]) / (1.0 + eps)[:, None]
            force[1:-1] += shear
            moment = np.concatenate([Mn[:1], 0.5 * (Mn[1:] + Mn[:-1]), Mn[-1:]]) + mt * tangent
            proj = project_loads(force, moment, tangent, twist_load)
            out.update(proj)
        else:
            proj = project_loads(force, np.zeros_like(force), tangent, twist_load)
            out["tension"] = proj["tension"]
        out["force"] = force
        return out


