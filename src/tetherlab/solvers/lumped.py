"""M2: Du-style lumped-mass model with classical RK4 (physics.md §4, §3, §2.2, §2.7).

Nodes i = 0..N (0 at the lower end, N at the winch) joined by axial springs with the
no-compression switch and internal damping B_A = ζ l √(EA m); bending through the discrete
energy Σ EI/l̄ (1 − q_{i−1}·q_i) with a virtual segment at clamped ends (l̄ = half the
adjacent segment; at the winch that is half the variable top segment) (variant
``like-for-like``; ``published`` is flexible, as Du). Weight, buoyancy, drag and added mass
come from the compiled kernels of :mod:`tetherlab.loads`, with MoorDyn's partial
submergence of the segments that cross the waterline.

Time integration is classical RK4 with a fixed step below the axial (and bending) stability
limit; the whole step loop between two output times is one compiled call
(:mod:`._lumped_kernels`). The deployed length ℓ(t) is followed by the top segment, with
node insertion and merging (physics.md §3). An inserted node starts on the chord with the
velocity interpolated between the node below and the material leaving the winch
(−ℓ̇ q_top); then a few Gauss–Newton steps nudge it and the nodes below (sub-millimetre) so
that the accelerations are continuous — released on the chord its weight would be carried by
no kink and, with a stiff EA, ring the whole line. The initial state is the shared static state
(the flexible one, EI = GJ = 0, for the flexible variant) interpolated onto the nodes and
relaxed with the ends held before the run starts at ``scenario.t_start`` (a Newton solve of
the discrete statics, :mod:`._lumped_relax`; kinetic-damping dynamic relaxation where Newton
does not converge); a pre-run is simulated as motion.

A ``[lower_end] kind = "body"`` vehicle (issue #12) rides on node 0: the node moves with the
body's equation (:mod:`tetherlab.vehicle`) with the half segment lumped onto it, in a compiled
step loop of its own; see :mod:`._lumped_body` (static start, thrust, the recorded force).

Torsion is not a degree of freedom: M_t = GJ (γ_v − γ_w)/ℓ is reported quasi-statically
(flagged in ``meta["torsion"]``). Shears come from the moments, F⊥ = t × M'/(1+ε) (§2.7),
except at the two ends, where the force is the discrete reaction of the end node.

Options (``[methods.lumped]`` or ``options=``) are declared in :data:`OPTIONS` (name, unit,
range, meaning) and checked by :func:`tetherlab.solvers.validate_options`. The time step is the
method's own stability rule (:func:`time_step`); ``[simulation] dt`` only fixes the output grid.
A static state that carries compression is refused with ``no_compression`` on (the chain cannot
carry it); a relaxation that stops at its cap, and segments that go slack during the run, are
warnings in ``result.stats.warnings`` and ``meta``.
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import project_loads
from tetherlab.loads import LoadParams, load_params
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import MethodSpec, Option, SolverError, validate_options
from tetherlab.solvers import _lumped_kernels as K
from tetherlab.solvers import _lumped_relax as relaxation
from tetherlab.solvers._lumped_relax import initial_static_state
from tetherlab.solvers._lumped_body import LumpedBody

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

NAME = "lumped"
VARIANTS: tuple[str, ...] = ("like-for-like", "published")

#: RK4's stability bound on the imaginary axis is 2√2; physics.md §4 uses ω_max Δt < 2.8
RK4_LIMIT = 2.8
DEFAULT_SAFETY = 0.8
DEFAULT_DAMPING_RATIO = 0.5
#: documented relative tolerance against the closed forms (see METHOD.tolerance_note)
TOLERANCE = 1e-2

OPTIONS: tuple[Option, ...] = (
    Option("dt", float, None, "s", "RK4 step (default: safety × the stability limit); above the limit is refused",
           low=1e-9, high=10.0),
    Option("safety", float, DEFAULT_SAFETY, "-", "fraction of the RK4 stability limit used by default", low=0.01, high=1.0),
    Option("EA_numerical", float, None, "N", "axial stiffness used instead of the cable's EA (axial softening)",
           low=1.0, high=1e13),
    Option("segments", int, None, "-", "segments at the start (default: [simulation] segments)", low=2, high=5000),
    Option("damping_ratio", float, DEFAULT_DAMPING_RATIO, "-",
           "ζ of the internal axial damping B_A = ζ l √(EA m) (above 0.5 the slack-segment rate 2ζω sets the step)",
           low=0.0, high=5.0),
    Option("no_compression", bool, True, "-", "segments carry no compression (a static state in compression is refused)"),
    Option("relax", bool, True, "-", "relax the interpolated static state to the discrete equilibrium before the run"),
    Option("relax_time", float, 60.0, "s", "longest dynamic relaxation (fallback of the Newton solve), pseudo-time",
           low=0.01, high=1e4),
    Option("relax_tolerance", float, 1e-7, "-",
           "largest static nodal force over the nodal weight in air at which the relaxation has converged",
           low=1e-14, high=1e-3),
)

#: tables at stage times: lower-end position (k, 3), velocity (k, 3), ℓ (k,), dℓ/dt (k,), current (k, 3)
Tables = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
Boundary = Callable[[FloatArray], Tables]


@dataclass(frozen=True)
class LumpedSettings:
    """Resolved settings of one lumped-mass run (all SI)."""

    variant: str
    bending: bool
    EA: float
    EA_cable: float
    EI: float
    GJ: float
    segments: int
    l0: float
    damping_ratio: float
    no_compression: bool
    dt: float
    dt_limit: float
    omega_max: float
    safety: float
    relax: bool
    relax_time: float
    relax_tolerance: float
    variable_length: bool


def stability_limit(
    EA: float, EI: float, mass_per_length: float, l0: float, variable_length: bool, damping_ratio: float = 0.0
) -> tuple[float, float]:
    """Highest rate of the chain and the RK4 step limit, (ω_max rad/s, Δt_limit s).

    ω_max = max((2/l)√(EA/m), 2ζ(2/l)√(EA/m), (4/l²)√(EI/m)) (physics.md §4) with l = l0, or
    l0/√2 when the top segment varies in [0.5, 1.5) l0 (Gershgorin bound of the short top
    segment). The middle term is the damping rate of a slack segment (no stiffness left,
    the internal damping B_A ε̇ still acts): a real eigenvalue −2ζω that RK4 must also resolve.
    Δt_limit = 2.8/ω_max.
    """
    le = l0 / math.sqrt(2.0) if variable_length else l0
    w_ax = 2.0 / le * math.sqrt(EA / mass_per_length)
    w_b = 4.0 / le**2 * math.sqrt(EI / mass_per_length) if EI > 0 else 0.0
    w = max(w_ax, 2.0 * damping_ratio * w_ax, w_b)
    return w, RK4_LIMIT / w


def resolve_settings(scenario: Scenario, variant: str | None, options: dict[str, Any] | None) -> LumpedSettings:
    """Check the options (the shared validator) and fix every setting (the step from the stability limit).

    Raises
    ------
    ScenarioError
        For an unknown variant or option, or a bad value.
    SolverError
        For a requested ``dt`` above the stability limit (the message gives the limit).
    """
    variant = VARIANTS[0] if variant is None else variant
    if variant not in VARIANTS:
        raise ScenarioError(scenario.source, f"{NAME} variant", variant, f"one of {list(VARIANTS)}")
    opts = validate_options(METHOD, options, scenario.source)
    cable = scenario.cable
    bending = variant == "like-for-like" and cable.EI > 0
    segments = int(opts["segments"] if opts["segments"] is not None else scenario.simulation.segments)
    if segments < 2:
        raise ScenarioError(scenario.source, f"[methods.{NAME}] segments", segments, "an integer ≥ 2")
    EA = float(opts["EA_numerical"]) if opts["EA_numerical"] is not None else cable.EA
    ell0 = float(scenario.motion.length(scenario.t_start))
    l0 = ell0 / segments
    t = np.linspace(scenario.t_start, scenario.simulation.duration, 2001)
    variable = bool(np.ptp(scenario.motion.length(t)) > 1e-12 * ell0)
    EI = cable.EI if bending else 0.0
    zeta = float(opts["damping_ratio"])
    omega, limit = stability_limit(EA, EI, load_params(scenario).mass_per_length, l0, variable, zeta)
    safety = float(opts["safety"])
    dt = opts["dt"]
    if dt is None:
        dt = safety * limit
    elif dt > limit:
        raise SolverError(
            NAME,
            f"requested dt = {dt:.6g} s is above the RK4 stability limit {limit:.6g} s "
            f"(ω_max = {omega:.6g} rad/s, ω_max Δt < {RK4_LIMIT}; EA = {EA:.6g} N, l0 = {l0:.6g} m); "
            f"use dt ≤ {limit:.6g} s or a smaller EA_numerical",
            step=0,
            time=scenario.t_start + 0.0,  # no "-0"
        )
    return LumpedSettings(
        variant=variant,
        bending=bending,
        EA=EA,
        EA_cable=cable.EA,
        EI=EI,
        GJ=cable.GJ,
        segments=segments,
        l0=l0,
        damping_ratio=zeta,
        no_compression=bool(opts["no_compression"]),
        dt=float(dt),
        dt_limit=limit,
        omega_max=omega,
        safety=float(dt) / limit,
        relax=bool(opts["relax"]),
        relax_time=float(opts["relax_time"]),
        relax_tolerance=float(opts["relax_tolerance"]),
        variable_length=variable,
    )


def output_step(scenario: Scenario, dt: float) -> float:
    """The RK4 step actually used, s: the largest ≤ ``dt`` that fits a whole number of times
    into the output interval (each interval is one compiled call of equal steps); for a body,
    into ``[simulation] dt`` (so that every controller sample instant is a step boundary)."""
    interval = float(scenario.simulation.dt if scenario.lower_end_body else scenario.simulation.output_interval)
    return interval / max(1, math.ceil(interval / dt - 1e-9))


def time_step(scenario: Scenario, variant: str = "like-for-like", options: dict[str, Any] | None = None) -> tuple[float, str]:
    """The RK4 step the run will use, s, and the rule that chose it (callable before solving).

    The method's own stability rule (physics.md §4): Δt = safety × 2.8/ω_max with
    ω_max = max((2/l)√(EA/m), 2ζ(2/l)√(EA/m), (4/l²)√(EI/m)) and l = l0 (l0/√2 with pay-out),
    or the requested ``dt`` when it is below that limit; then shortened to fit the output
    interval a whole number of times. ``[simulation] dt`` is not used, except for a body lower
    end: the step then fits ``[simulation] dt`` (the controller's clock).

    Raises
    ------
    SolverError
        For a requested ``dt`` above the stability limit.
    """
    st = resolve_settings(scenario, variant, options)
    used = output_step(scenario, st.dt)
    le = "l0/√2" if st.variable_length else "l0"
    src = "requested dt" if options is not None and options.get("dt") is not None else f"{st.safety:g} × stability limit"
    rule = (f"own RK4 stability rule: {src} {st.dt:.4g} s (limit 2.8/ω_max = {st.dt_limit:.4g} s, "
            f"ω_max = {st.omega_max:.4g} rad/s from EA = {st.EA:.4g} N, ζ = {st.damping_ratio:g}, "
            f"EI = {st.EI:.4g} N·m², l = {le}, l0 = {st.l0:.4g} m), fitted to the "
            + ("[simulation] dt (the body's controller clock)" if scenario.lower_end_body else "output interval")
            + f": {used:.6g} s" + ("" if scenario.lower_end_body else "; [simulation] dt not used"))
    return used, rule


def models(scenario: Scenario, variant: str) -> frozenset[str]:
    """The profile fields this variant models: all of them with bending (like-for-like on a
    cable with EI > 0; torsion quasi-static), else tension and twist only."""
    every = frozenset(PROFILE_FIELDS)
    if variant == "like-for-like" and scenario.cable.EI > 0:
        return every
    return frozenset({"tension", "twist"})


def scenario_boundary(scenario: Scenario) -> Boundary:
    """Stage-time tables from the scenario's motion, ℓ(t) and current."""
    motion = scenario.motion
    current = scenario.environment.current

    def tables(ts: FloatArray) -> Tables:
        return (
            np.ascontiguousarray(np.atleast_2d(motion.vehicle_position(ts)), dtype=float),
            np.ascontiguousarray(np.atleast_2d(motion.vehicle_velocity(ts)), dtype=float),
            np.ascontiguousarray(motion.length(ts), dtype=float),
            np.ascontiguousarray(motion.length_rate(ts), dtype=float),
            np.ascontiguousarray(np.atleast_2d(current.at(ts)), dtype=float),
        )

    return tables


def fixed_boundary(lower: FloatArray, length: float, current: FloatArray | None = None) -> Boundary:
    """Tables for ends held still: lower end at ``lower``, constant ℓ and current."""
    lower = np.asarray(lower, dtype=float)
    uc = np.zeros(3) if current is None else np.asarray(current, dtype=float)

    def tables(ts: FloatArray) -> Tables:
        k = ts.shape[0]
        return (
            np.tile(lower, (k, 1)),
            np.zeros((k, 3)),
            np.full(k, float(length)),
            np.zeros(k),
            np.tile(uc, (k, 1)),
        )

    return tables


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

    def relax(self) -> dict[str, Any]:
        """Relax to the static equilibrium of the discrete model with the ends held
        (Newton, dynamic relaxation as the fallback: :func:`._lumped_relax.relax`)."""
        return relaxation.relax(self)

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


def solve(
    scenario: Scenario,
    *,
    variant: str | None = None,
    options: dict[str, Any] | None = None,
    progress: bool = False,
) -> Result:
    """Run the lumped-mass method on a scenario (contract of :mod:`tetherlab.solvers`).

    Parameters
    ----------
    scenario : Scenario
    variant : {"like-for-like", "published"}, optional
        With bending (the cable's EI) or flexible as Du (default: like-for-like).
    options : dict, optional
        See :data:`OPTIONS` (validated here too, for direct calls).
    progress : bool
        Show a tqdm bar over the output times.

    Returns
    -------
    Result
        Moments and shears NaN (not modelled) in the published variant; torsion is quasi-static.
        ``result.stats``: the RK4 step used and its rule, RK4 steps (4 evaluations each), Newton
        iterations of the static start, nodes inserted and removed, set-up (static state and
        relaxation) and stepping wall times, and the warnings (relaxation stopped at its cap,
        slack segments), also in ``meta["warnings"]``.

    Raises
    ------
    SolverError
        For a step above the stability limit, a static state in compression (with
        ``no_compression``), a blow-up or NaN (with time and step).
    ScenarioError
        For unknown or bad options.
    """
    t0 = _time.perf_counter()
    model = LumpedModel.from_scenario(scenario, variant, options)
    st = model.settings
    relax_info = model.relax() if st.relax else {"relax_time_s": 0.0, "relax_converged": False}
    body = LumpedBody(model) if scenario.lower_end_body else None
    advance = body.advance if body is not None else model.advance
    t1 = _time.perf_counter()
    times = scenario.output_times()
    interval = scenario.simulation.output_interval
    # pre-run as motion, in chunks of one output interval
    t = scenario.t_start
    while t < -1e-12:
        t = min(t + interval, 0.0)
        advance(t)
    rec = ResultRecorder(scenario.sigma())
    nodes_hist: list[int] = []
    slack = {"output_times": 0, "segments_max": 0, "min_strain": 0.0, "first_time_s": None}
    iterator: Any = times
    if progress:
        from tqdm import tqdm

        iterator = tqdm(times, desc=f"lumped[{st.variant}]", unit="out", disable=None)
    for tk in iterator:
        advance(float(tk))
        vehicle = body.series(float(tk)) if body is not None else None
        ld = model.loads(float(tk), None if vehicle is None else vehicle["tether_force_on_vehicle"])
        s_nodes = model.arc_length()
        loads = {k: ld[k] for k in ("tension", "shear_normal", "shear_binormal", "moment_normal", "moment_binormal") if k in ld}
        if st.bending:
            loads["moment_torsion"] = ld["moment_torsion"]
        rec.record(float(tk), float(s_nodes[-1]), s_nodes, model.r[: model.n].copy(), loads,
                   twist=ld["twist_nodes"], load_s=ld["s_load"], vehicle=vehicle)
        nodes_hist.append(model.n)
        if st.no_compression and ld["slack_segments"]:
            slack["output_times"] += 1
            slack["segments_max"] = max(slack["segments_max"], ld["slack_segments"])
            slack["min_strain"] = min(slack["min_strain"], ld["min_strain"])
            if slack["first_time_s"] is None:
                slack["first_time_s"] = float(tk)
    t2 = _time.perf_counter()
    warnings = model.static_notes + _run_warnings(st, relax_info, slack, len(times))
    dt_used, rule = time_step(scenario, st.variant, options)
    stats = RunStats(
        dt=model.dt_min if math.isfinite(model.dt_min) else dt_used,
        dt_rule=rule,
        time_steps=model.steps,
        nonlinear_iterations=int(relax_info.get("relax_iterations", 0)),
        function_evaluations=4 * model.steps,
        nodes_inserted=int(model.counters[0]),
        nodes_removed=int(model.counters[1]),
        setup_wall_time=t1 - t0,
        stepping_wall_time=t2 - t1,
        warnings=warnings,
    )
    if model.static is not None:
        stats.note_static(model.static.info)
    meta: dict[str, Any] = {
        "method": NAME,
        "variant": st.variant,
        "bending": st.bending,
        "torsion": "quasi-static GJ·(γ_v − γ_w)/ℓ (no torsional degree of freedom)" if st.bending else "not modelled",
        "EA_numerical": st.EA if st.EA != st.EA_cable else None,
        "EA_used_N": st.EA,
        "EA_cable_N": st.EA_cable,
        "EI_used_Nm2": st.EI,
        "dt_s": st.dt,
        "dt_limit_s": st.dt_limit,
        "omega_max_rad_s": st.omega_max,
        "safety": st.dt / st.dt_limit,
        "segments_initial": st.segments,
        "segment_length_m": st.l0,
        "damping_ratio": st.damping_ratio,
        "no_compression": st.no_compression,
        "slack": slack,
        "warnings": list(warnings),
        "nodes_initial": st.segments + 1,
        "nodes_final": model.n,
        "nodes_max": max(nodes_hist),
        **relax_info,
        **(body.meta() if body is not None else {}),
    }
    if not st.bending:
        meta["not_modelled"] = ["shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal"]
    return rec.build(meta, stats)


def _run_warnings(st: LumpedSettings, relax_info: dict[str, Any], slack: dict[str, Any], n_out: int) -> list[str]:
    """The run's warnings: an unconverged static start, slack segments (no compression carried)."""
    out: list[str] = []
    if st.relax and not relax_info.get("relax_converged", False):
        capped = " at its cap" if relax_info.get("relax_capped") else ""
        out.append(
            f"static relaxation ({relax_info.get('relax_method')}) stopped{capped} after "
            f"{relax_info.get('relax_time_s', 0.0):g} s of pseudo-time with residual "
            f"{relax_info.get('relax_residual', math.nan):.3g} > relax_tolerance {st.relax_tolerance:g}: "
            "the run starts from an unconverged static state"
        )
    if slack["output_times"]:
        out.append(
            f"segments slack (strain < 0, no compression carried) at {slack['output_times']} of {n_out} output "
            f"times from t = {slack['first_time_s']:g} s (up to {slack['segments_max']} segments, strain down to "
            f"{slack['min_strain']:.3g}); where the true state needs compression (a stiff or short rod) "
            "the lumped chain does not represent it"
        )
    return out


METHOD = MethodSpec(
    name=NAME,
    title="M2: Du-style lumped mass (axial springs, discrete bending, RK4 at its own stability limit)",
    variants=VARIANTS,
    options=OPTIONS,
    time_step=time_step,
    tolerance=TOLERANCE,
    tolerance_note="end tensions, H and shape against the closed forms of physics.md §6: 0.5 % for the "
                   "catenaries in one and two media (N = 40, static); 1 % for the two-point cable in a current, "
                   "the tank cases (terminal angle within 0.5°), the cantilever elastica and the first string frequency",
    models=models,
    solve=solve,
    supports_body=True,
)
