"""M2's settings, time step, boundary laws and initial static state (private to M2).

Everything here is fixed before the chain is built; :mod:`.model` builds the chain on it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import load_params
from tetherlab.result import PROFILE_FIELDS
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import Option, OptionSet, SolverError, validate_options
from tetherlab.statics import StaticsError, static_state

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
    opts = validate_options(OptionSet(NAME, OPTIONS), options, scenario.source)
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



#: a static state whose smallest tension is below −COMPRESSION_TOL × (largest |T| or weight × ℓ)
#: carries compression, which the no-compression chain cannot represent
COMPRESSION_TOL = 1e-6


def initial_static_state(
    scenario: Scenario, settings: LumpedSettings, notes: list[str] | None = None,
) -> tuple[Any, LumpedSettings]:
    """The shared static state the nodes start on, checked for what the chain can represent.

    The flexible variant starts on the flexible static state (EI = GJ = 0): the bent one of a
    stiff cable is metres away from the flexible equilibrium, too far for the Newton solve.

    A body lower end whose bent static state carries compression (a buckled rod, e.g.
    like-for-like vehicle_drop) is not refused: the body is released at t_start, so the run
    must start, and a chain whose segments cannot push collapses (the Du chain with bending has
    no equilibrium there: its segments shorten to −70 % strain). The run then carries
    compression (``no_compression`` off), so the chain represents the rod the other methods
    solve and starts on the shared static state; this is appended to ``notes`` (the run's
    warnings). The published variant starts on the flexible static state, in tension.

    Returns
    -------
    state : StaticState
    settings : LumpedSettings
        ``settings``, with ``no_compression`` off in the first body case above.

    Raises
    ------
    SolverError
        No static state, or one that carries compression while ``no_compression`` is on (the
        message says what to use instead), for a prescribed lower end.
    """
    sc = scenario
    if not settings.bending and scenario.cable.EI > 0:
        sc = scenario.override({"cable": {"bending_stiffness": 0.0, "torsional_stiffness": 0.0}})
    try:
        st = static_state(sc)
    except StaticsError as exc:
        raise SolverError(NAME, f"no initial static state: {exc}", time=scenario.t_start + 0.0, step=0) from None
    tension = np.asarray(st.tension, dtype=float)
    lp = load_params(scenario)
    weight = lp.mass_per_length * max(lp.gravity, 1e-3) * st.length
    floor = COMPRESSION_TOL * max(float(np.max(np.abs(tension))), weight)
    if settings.no_compression and float(np.min(tension)) < -floor:
        k = int(np.argmin(tension))
        found = f"the static state carries compression (T_min = {tension[k]:.6g} N at s = {st.s[k]:.4g} m)"
        if scenario.lower_end_body and sc is scenario and scenario.cable.EI > 0:
            msg = (f"{found}: the body's segments carry compression in this run (no_compression off), so that the "
                   "chain represents the rod of the shared static state (the published variant starts on the "
                   "flexible static state instead)")
            log.warning(msg)
            if notes is not None:
                notes.append(msg)
            return st, replace(settings, no_compression=False)
        raise SolverError(
            NAME,
            f"{found}: the "
            "lumped chain's segments carry no compression ([methods.lumped] no_compression = true), so it cannot "
            "represent this state; use shooting or boxfd (rod models), or no_compression = false",
            time=scenario.t_start + 0.0,  # no "-0"
            step=0,
        )
    return st, settings


