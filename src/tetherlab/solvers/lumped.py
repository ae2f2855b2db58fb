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
interpolated onto the nodes and relaxed with the ends held before the run starts at
``scenario.t_start`` (a Newton solve of the discrete statics; kinetic-damping dynamic
relaxation where Newton does not converge); a pre-run is simulated as motion.

Torsion is not a degree of freedom: M_t = GJ (γ_v − γ_w)/ℓ is reported quasi-statically
(flagged in ``meta["torsion"]``). Shears come from the moments, F⊥ = t × M'/(1+ε) (§2.7),
except at the two ends, where the force is the discrete reaction of the end node.

Options (``[methods.lumped]`` or ``options=``)
----------------------------------------------
dt : float
    RK4 step, s (default: ``safety`` × the stability limit). A step above the limit raises
    :class:`~tetherlab.solvers.SolverError` naming the limit.
safety : float
    Fraction of the stability limit used by default (0.8).
EA_numerical : float
    Axial stiffness used instead of the cable's EA (axial softening), N; recorded in meta.
segments : int
    Number of segments at the start (default: ``[simulation] segments``).
damping_ratio : float
    ζ of the internal axial damping (default 0.5; above 0.5 the slack-segment damping rate
    2ζω sets the step limit).
no_compression : bool
    Segments carry no compression (default True).
bending : bool
    Override the variant's bending switch.
relax : bool
    Relax the interpolated static state before the run (default True).
relax_time : float
    Longest relaxation, s of pseudo-time (default 60).
relax_tolerance : float
    Largest nodal force residual relative to the nodal weight in air at which relaxation
    stops (default 1e-7; with a very stiff EA the Newton iteration also stops when its
    correction reaches the round-off floor).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import project_loads
from tetherlab.loads import LoadParams, load_params
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers import _lumped_kernels as K
from tetherlab.statics import static_state

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

METHOD = "lumped"
VARIANTS: tuple[str, ...] = ("like-for-like", "published")

#: RK4's stability bound on the imaginary axis is 2√2; physics.md §4 uses ω_max Δt < 2.8
RK4_LIMIT = 2.8
DEFAULT_SAFETY = 0.8
DEFAULT_DAMPING_RATIO = 0.5
RELAX_CHUNK = 0.25  # s of pseudo-time between residual checks
#: a Newton correction below this fraction of a segment counts as converged (round-off floor of EA·ε)
NEWTON_STEP_FLOOR = 1e-11
#: largest node move of one Newton step, as a fraction of the cable length
NEWTON_MAX_MOVE = 0.05

_OPTIONS = {
    "dt", "safety", "EA_numerical", "segments", "damping_ratio", "no_compression", "bending",
    "relax", "relax_time", "relax_tolerance",
}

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


def _bool(options: dict[str, Any], key: str, default: bool) -> bool:
    v = options.get(key, default)
    if not isinstance(v, bool):
        raise ScenarioError(None, f"[methods.lumped] {key}", v, "true or false")
    return v


def _positive(options: dict[str, Any], key: str, default: float | None) -> float | None:
    v = options.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ScenarioError(None, f"[methods.lumped] {key}", v, "a positive number")
    return float(v)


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
    """Check the options and fix every setting (the step from the stability limit).

    Raises
    ------
    ScenarioError
        For an unknown option or a bad value.
    SolverError
        For a requested ``dt`` above the stability limit (the message gives the limit).
    """
    variant = VARIANTS[0] if variant is None else variant
    if variant not in VARIANTS:
        raise ScenarioError(scenario.source, "variant", variant, f"one of {list(VARIANTS)}")
    opts = dict(options or {})
    unknown = set(opts) - _OPTIONS
    if unknown:
        k = min(unknown)
        raise ScenarioError(scenario.source, f"[methods.lumped] {k}", opts[k], f"no such option; known: {sorted(_OPTIONS)}")
    cable = scenario.cable
    bending = _bool(opts, "bending", variant == "like-for-like") and cable.EI > 0
    segments = opts.get("segments", scenario.simulation.segments)
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 2:
        raise ScenarioError(scenario.source, "[methods.lumped] segments", segments, "an integer ≥ 2")
    ea_num = _positive(opts, "EA_numerical", None)
    EA = ea_num if ea_num is not None else cable.EA
    ell0 = float(scenario.motion.length(scenario.t_start))
    l0 = ell0 / segments
    t = np.linspace(scenario.t_start, scenario.simulation.duration, 2001)
    variable = bool(np.ptp(scenario.motion.length(t)) > 1e-12 * ell0)
    EI = cable.EI if bending else 0.0
    zeta = opts.get("damping_ratio", DEFAULT_DAMPING_RATIO)
    if isinstance(zeta, bool) or not isinstance(zeta, (int, float)) or not math.isfinite(zeta) or zeta < 0:
        raise ScenarioError(scenario.source, "[methods.lumped] damping_ratio", zeta, "a non-negative number")
    zeta = float(zeta)
    omega, limit = stability_limit(EA, EI, cable.mass_per_length, l0, variable, zeta)
    safety = _positive(opts, "safety", DEFAULT_SAFETY)
    assert safety is not None
    if safety > 1.0:
        raise ScenarioError(scenario.source, "[methods.lumped] safety", safety, "a fraction of the stability limit in (0, 1]")
    dt = _positive(opts, "dt", None)
    if dt is None:
        dt = safety * limit
    elif dt > limit:
        raise SolverError(
            METHOD,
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
        no_compression=_bool(opts, "no_compression", True),
        dt=float(dt),
        dt_limit=limit,
        omega_max=omega,
        safety=float(safety),
        relax=_bool(opts, "relax", True),
        relax_time=float(_positive(opts, "relax_time", 60.0) or 60.0),
        relax_tolerance=float(_positive(opts, "relax_tolerance", 1e-7) or 1e-7),
    )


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
        self.par[K.P_DAMP] = settings.damping_ratio * math.sqrt(settings.EA * c.mass_per_length)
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
        self.counters = np.zeros(2, dtype=np.int64)
        self.boundary: Boundary = scenario_boundary(scenario)
        self.variable_length = True
        self._work = K.make_work(capacity)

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
        st = static_state(scenario)
        s = np.linspace(0.0, st.length, n)
        model.set_state(st.interpolate(s)["position"], np.zeros((n, 3)), np.full(n - 1, settings.l0))
        model.t_top = st.upper_tangent
        model.t_bot = st.lower_tangent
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
        if status != K.OK:
            step = self.steps + bad + 1
            t_fail = self.t + (bad + 1) * dt
            reason = {
                K.NOT_FINITE: "non-finite node position or velocity (NaN/inf)",
                K.BLOW_UP: f"blow-up: a segment strain beyond {K.MAX_STRAIN} or a node speed above {K.MAX_SPEED} m/s",
                K.CAPACITY: "more nodes needed than allocated for the longest ℓ(t)",
                K.TOO_SHORT: "the cable is down to two segments (retrieved too far)",
            }[int(status)]
            raise SolverError(METHOD, f"{reason} (dt = {dt:.4g} s, {n} nodes)", time=t_fail, step=step)
        self.n = int(n)
        self.steps += nsteps
        self.t = t_end

    def relax(self) -> dict[str, Any]:
        """Relax to the static equilibrium of the discrete model with the ends held.

        First a damped Newton iteration on the free-node positions (central-difference
        Jacobian, the no-compression switch off so the residual is smooth; exact for a cable
        whose segments all end in tension); if it fails, or leaves a segment in compression,
        dynamic relaxation (kinetic damping: velocities zeroed at every kinetic-energy peak)
        with the switch back on.

        Returns
        -------
        dict
            ``relax_method``, ``relax_iterations``, ``relax_time_s`` (pseudo-time of the
            dynamic relaxation), ``relax_residual`` (largest nodal force over nodal weight in
            air), ``relax_converged``.
        """
        sc = self.scenario
        s = self.settings
        uc = sc.environment.current.at(sc.t_start)
        info: dict[str, Any] = {"relax_method": "newton", "relax_time_s": 0.0}
        r_save = self.r[: self.n].copy()
        ok, iters = self._newton(uc)
        info["relax_iterations"] = iters
        converged = ok
        eps = self.evaluate(uc)["seg_stretch"] / self.seg_len[: self.n - 1] - 1.0
        if not ok or (s.no_compression and np.any(eps < 0.0)):
            if not ok:
                self.r[: self.n] = r_save
            info["relax_method"] = "newton + dynamic relaxation" if ok else "dynamic relaxation"
            info["relax_time_s"] = self._dynamic_relax(uc)
            converged = False
        residual = self.residual(uc)
        converged = converged or residual <= s.relax_tolerance
        self.v[: self.n] = 0.0
        if not np.isfinite(residual):
            raise SolverError(METHOD, "relaxation produced a non-finite state", time=self.t, step=0)
        if not converged:
            log.warning("lumped: relaxation stopped with residual %.3e (tolerance %.1e)", residual, s.relax_tolerance)
        info["relax_residual"] = residual
        info["relax_converged"] = bool(converged)
        return info

    def _free_slice(self) -> slice:
        return slice(0 if self.ipar[K.I_FREE_BOTTOM] else 1, self.n - 1)

    def _static_force(self, uc: FloatArray) -> FloatArray:
        w = self._work
        K.nodal_forces(self.r, self.v, self.n, self.seg_len, 0.0, uc, self.lp, self.par, self.ipar, self.t_top, self.t_bot, w)
        return w[0][self._free_slice()].ravel().copy()

    def _newton(self, uc: FloatArray, max_iter: int = 60) -> tuple[bool, int]:
        """Damped Newton on F(r_free) = 0 at rest; True when the residual meets the tolerance."""
        fs = self._free_slice()
        keep = int(self.ipar[K.I_NO_COMPRESSION])
        self.ipar[K.I_NO_COMPRESSION] = 0
        self.v[: self.n] = 0.0
        scale = np.repeat(np.maximum(self.evaluate(uc)["mass_axial"][fs] * max(self.lp.gravity, 1e-3), 1e-12), 3)
        h = 1e-6 * self.settings.l0
        try:
            for it in range(max_iter + 1):
                f = self._static_force(uc)
                res = float(np.max(np.abs(f) / scale)) if f.size else 0.0
                if not np.isfinite(res):
                    return False, it
                if res <= 0.1 * self.settings.relax_tolerance:
                    return True, it
                if it == max_iter:
                    return res <= self.settings.relax_tolerance, it
                x0 = self.r[fs].copy()
                m = f.size
                J = np.empty((m, m))
                for j in range(m):
                    # central differences: with a stiff EA the stretch of a transverse
                    # perturbation (∝ h²) would swamp a one-sided difference
                    i, c = divmod(j, 3)
                    self.r[fs.start + i, c] = x0[i, c] + h
                    fp = self._static_force(uc)
                    self.r[fs.start + i, c] = x0[i, c] - h
                    J[:, j] = (fp - self._static_force(uc)) / (2.0 * h)
                    self.r[fs.start + i, c] = x0[i, c]
                try:
                    dx = np.linalg.solve(J, -f).reshape(-1, 3)
                except np.linalg.LinAlgError:
                    return False, it
                # limit the step to a fraction of the cable length, then backtrack on the residual norm
                big = float(np.max(np.abs(dx)))
                if big < NEWTON_STEP_FLOOR * self.settings.l0 and res <= 1e3 * self.settings.relax_tolerance:
                    # converged in position: the force residual is at its round-off floor (stiff EA)
                    self.r[fs] = x0 + dx
                    return True, it + 1
                lam = min(1.0, NEWTON_MAX_MOVE * float(np.sum(self.seg_len[: self.n - 1])) / big) if big > 0 else 1.0
                norm0 = float(np.linalg.norm(f / scale))
                while lam > 1e-4:
                    self.r[fs] = x0 + lam * dx
                    fn = self._static_force(uc)
                    if np.all(np.isfinite(fn)) and float(np.linalg.norm(fn / scale)) < norm0:
                        break
                    lam *= 0.5
                else:
                    self.r[fs] = x0
                    return False, it
            return False, max_iter
        finally:
            self.ipar[K.I_NO_COMPRESSION] = keep

    def _dynamic_relax(self, uc: FloatArray) -> float:
        """Kinetic-damping relaxation with the ends held; returns the pseudo-time used, s."""
        s = self.settings
        t0, steps0 = self.t, self.steps
        hold = fixed_boundary(self.r[0].copy(), float(np.sum(self.seg_len[: self.n - 1])), uc)
        elapsed = 0.0
        residual = self.residual(uc)
        try:
            while residual > s.relax_tolerance and elapsed < s.relax_time:
                self.advance(self.t + RELAX_CHUNK, kinetic_damping=True, boundary=hold)
                elapsed += RELAX_CHUNK
                self.v[: self.n] = 0.0
                residual = self.residual(uc)
        finally:
            self.t, self.steps = t0, steps0
        return elapsed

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

    def total_mass(self) -> float:
        """Σ m Λ_i over the nodes (the inertia the model carries), kg."""
        ev = self.evaluate(np.zeros(3))
        return float(np.sum(ev["mass_axial"]))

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

    def loads(self, t: float) -> dict[str, Any]:
        """Internal loads at [0, segment midpoints, ℓ] in the material frame.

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
        if self.ipar[K.I_FREE_BOTTOM]:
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
        out: dict[str, Any] = {"s_load": s_load, "twist_nodes": twist_nodes}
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
        See the module docstring.
    progress : bool
        Show a tqdm bar over the output times.

    Returns
    -------
    Result
        Moments and shears NaN (not modelled) in the published variant; torsion is quasi-static.

    Raises
    ------
    SolverError
        For a step above the stability limit, a blow-up or NaN (with time and step).
    ScenarioError
        For unknown or bad options.
    """
    model = LumpedModel.from_scenario(scenario, variant, options)
    st = model.settings
    relax_info = model.relax() if st.relax else {"relax_time_s": 0.0, "relax_converged": False}
    times = scenario.output_times()
    interval = scenario.simulation.output_interval
    # pre-run as motion, in chunks of one output interval
    t = scenario.t_start
    while t < -1e-12:
        t = min(t + interval, 0.0)
        model.advance(t)
    rec = ResultRecorder(scenario.sigma())
    nodes_hist: list[int] = []
    iterator: Any = times
    if progress:
        from tqdm import tqdm

        iterator = tqdm(times, desc=f"lumped[{st.variant}]", unit="out", disable=None)
    for tk in iterator:
        model.advance(float(tk))
        ld = model.loads(float(tk))
        s_nodes = model.arc_length()
        loads = {k: ld[k] for k in ("tension", "shear_normal", "shear_binormal", "moment_normal", "moment_binormal") if k in ld}
        if st.bending:
            loads["moment_torsion"] = ld["moment_torsion"]
        rec.record(float(tk), float(s_nodes[-1]), s_nodes, model.r[: model.n].copy(), loads,
                   twist=ld["twist_nodes"], load_s=ld["s_load"])
        nodes_hist.append(model.n)
    meta: dict[str, Any] = {
        "method": METHOD,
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
        "rk4_steps": model.steps,
        "node_insertions": int(model.counters[0]),
        "node_merges": int(model.counters[1]),
        "nodes_initial": st.segments + 1,
        "nodes_final": model.n,
        "nodes_max": max(nodes_hist),
        **relax_info,
    }
    if not st.bending:
        meta["not_modelled"] = ["shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal"]
    return rec.build(meta)
