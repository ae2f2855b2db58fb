"""Analytic and semi-analytic reference solutions (physics.md §6) and the paper's numbers.

This is the one place tests and comparisons import references from. Every function is pure
(no I/O), takes SI inputs and returns SI outputs; angles are radians unless a name says
``_deg``. :func:`reference_for` picks the reference that applies to a scenario, so compare and
bench code can score any method against it without knowing the case.

Conventions follow physics.md §1: the arc length s is measured from the lower end A (s = 0) to
the upper end B (s = L0); z points up; H is the horizontal tension and V_A the vertical component
of the internal force at A (positive up along the cable, so a level catenary has V_A = −W L0/2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_bvp
from scipy.optimize import root

from tetherlab.reference_flow import (  # noqa: F401  (re-exported: the references with a current)
    SteadyCableBVP,
    TwoPointCurrent,
    clamped_rod_force,
    clamped_rod_moment,
    clamped_rod_tip_deflection,
    free_hanging_tension,
    normal_drag_intensity,
    steady_cable_bvp,
    terminal_angle,
    two_point_current,
)

if TYPE_CHECKING:  # pragma: no cover
    from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]

# ---------------------------------------------------------------------------------------
# the paper's reported numbers and the documented set-up (physics.md §7)
# ---------------------------------------------------------------------------------------

#: Paper case A (§7.2 A): reported changes over the manoeuvre (trends, not exact values).
PAPER_ACCELERATION_CHANGES: dict[str, float] = {
    "tension_upper_N": 55.0,
    "tension_lower_N": 45.0,
    "shear_normal_upper_N": -45.0,
    "shear_normal_lower_N": -15.0,
    "moment_binormal_upper_Nm": -115.0,
    "z_lower_m": 1.0,
}
#: Paper tank test (§7.2 C): observation points, m from the free end.
TANK_OBSERVATION_POINTS: tuple[float, ...] = (0.30, 0.85, 1.40, 1.95)
#: Paper tank test (§7.2 C, Fig. 9): relative tension errors of the paper's model at the points.
PAPER_TANK_ERRORS: tuple[float, ...] = (0.20, 0.10, 0.035, 0.015)
#: Paper tank test: the reported tension range, N.
PAPER_TANK_TENSION_RANGE_N: tuple[float, float] = (0.0, 15.0)
#: Tank test (§7.2 C, DA-12): the averaging window, s (the current and its ramp are in the
#: tank scenarios, not here).
TANK_AVERAGE_WINDOW = 10.0

#: The documented initial state of the paper cases (§7.1, DA-9; [checked] in physics.md, not
#: values printed in the paper). Index 0 = lower end (vehicle), 1 = upper end (winch).
DA9_INITIAL_STATE: dict[str, float] = {
    "h1_m": 2.0,
    "h0_m": 9.0,
    "length_m": 30.0,
    "entry_angle_deg": 30.0,
    "s0_m": 27.711,
    "tension_lower_N": 54.0,
    "tension_upper_N": 101.8,
    "shear_normal_lower_N": -37.29,
    "shear_normal_upper_N": 51.12,
    "elevation_lower_deg": 12.50,
    "elevation_upper_deg": 31.09,
    "wet_length_m": 26.083,
    "dry_length_m": 3.917,
}
#: Quasi-static end tensions over case A's 8 m of travel for two pay-out laws (§3, [checked]):
#: (T at vehicle start, end; T at winch start, end), N.
QUASISTATIC_PAYOUT_TENSIONS: dict[str, tuple[float, float, float, float]] = {
    "chord": (54.0, 228.0, 102.0, 275.0),
    "travel": (54.0, 69.0, 102.0, 117.0),
}


# ---------------------------------------------------------------------------------------
# §6.1 elastic catenary
# ---------------------------------------------------------------------------------------


def catenary_piece(
    s: FloatArray, H: float, V0: float, W: float, EA: float
) -> tuple[FloatArray, FloatArray]:
    """Elastic catenary offsets of one uniform piece from its start (Irvine 1981).

    Parameters
    ----------
    s : ndarray, shape (n,)
        Unstretched arc length from the start of the piece, m.
    H : float
        Horizontal tension, N (> 0).
    V0 : float
        Vertical internal force at the start, N (positive up along the cable).
    W : float
        Net weight per unit length, N/m (≠ 0; negative floats).
    EA : float
        Axial stiffness, N (``math.inf`` for inextensible).

    Returns
    -------
    x, z : ndarray, shape (n,)
        Horizontal and vertical offsets from the start of the piece, m.
    """
    s = np.asarray(s, dtype=float)
    inv_ea = 0.0 if math.isinf(EA) else 1.0 / EA
    x = H * s * inv_ea + (H / W) * (np.arcsinh((V0 + W * s) / H) - math.asinh(V0 / H))
    z = (np.hypot(H, V0 + W * s) - math.hypot(H, V0)) / W + (V0 * s + 0.5 * W * s**2) * inv_ea
    return x, z


@dataclass(frozen=True)
class Catenary:
    """An elastic catenary between A (s = 0) and B (s = L0) in one or two media.

    Attributes
    ----------
    H : float
        Horizontal tension, N.
    V_A : float
        Vertical internal force at A, N.
    length : float
        Unstretched length L0, m.
    weights : tuple of float
        Net weight per unit length of each piece, N/m (one or two pieces).
    EA : float
        Axial stiffness, N.
    s_P : float
        Arc length of the waterline point P (two media), m; NaN for one medium.
    z_A : float
        Height of A in the frame where the waterline is z = 0 (two media), m.
    """

    H: float
    V_A: float
    length: float
    weights: tuple[float, ...]
    EA: float
    s_P: float = math.nan
    z_A: float = 0.0

    def _pieces(self) -> list[tuple[float, float, float, float, float, float]]:
        """(s_start, s_end, x_start, z_start, V_start, W) of each piece."""
        if len(self.weights) == 1:
            return [(0.0, self.length, 0.0, 0.0, self.V_A, self.weights[0])]
        Ww, Wa = self.weights
        xP, zP = catenary_piece(np.array([self.s_P]), self.H, self.V_A, Ww, self.EA)
        return [
            (0.0, self.s_P, 0.0, 0.0, self.V_A, Ww),
            (self.s_P, self.length, float(xP[0]), float(zP[0]), self.V_A + Ww * self.s_P, Wa),
        ]

    def vertical_force(self, s: FloatArray) -> FloatArray:
        """Vertical internal force V(s), N; shape like s."""
        s = np.asarray(s, dtype=float)
        out = np.empty_like(s)
        for s0, s1, _x0, _z0, V0, W in self._pieces():
            m = (s >= s0) & (s <= s1)
            out[m] = V0 + W * (s[m] - s0)
        return out

    def tension(self, s: FloatArray) -> FloatArray:
        """T(s) = √(H² + V(s)²), N; shape like s."""
        return np.hypot(self.H, self.vertical_force(s))

    def shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Offsets (x(s), z(s)) from A, m; each shape like s."""
        s = np.asarray(s, dtype=float)
        x = np.empty_like(s)
        z = np.empty_like(s)
        for s0, s1, x0, z0, V0, W in self._pieces():
            m = (s >= s0) & (s <= s1)
            xx, zz = catenary_piece(s[m] - s0, self.H, V0, W, self.EA)
            x[m] = x0 + xx
            z[m] = z0 + zz
        return x, z

    @property
    def end_tensions(self) -> tuple[float, float]:
        """Tension at A and at B, N."""
        T = self.tension(np.array([0.0, self.length]))
        return float(T[0]), float(T[1])


def _catenary_guess(length: float, span: float, height: float, W: float) -> tuple[float, float]:
    """Inextensible catenary (H, V_A) as a start for Newton."""
    from tetherlab.statics import catenary_guess

    F = catenary_guess(np.array([span, 0.0, height]), length, np.array([0.0, 0.0, -W]))
    return float(math.hypot(F[0], F[1])), float(F[2])


def elastic_catenary(length: float, span: float, height: float, weight: float, EA: float = math.inf) -> Catenary:
    """Elastic catenary in one medium: solve x(L0) = span, z(L0) = height for (H, V_A).

    Parameters
    ----------
    length : float
        Unstretched length L0, m.
    span : float
        Horizontal distance from A to B, m (> 0).
    height : float
        Height of B above A, m.
    weight : float
        Net weight per unit length W, N/m (> 0).
    EA : float
        Axial stiffness, N.

    Returns
    -------
    Catenary
    """
    if span <= 0.0 or weight <= 0.0:
        raise ValueError("elastic_catenary needs span > 0 and weight > 0")
    H0, V0 = _catenary_guess(length, span, height, weight)
    scale = max(H0, abs(V0), 1e-9)

    # H = scale·exp(p0) keeps the root on the physical branch H > 0 (x(s) is nearly even in H)
    def res(p: FloatArray) -> FloatArray:
        H, V = scale * math.exp(p[0]), p[1] * scale
        x, z = catenary_piece(np.array([length]), H, V, weight, EA)
        return np.array([x[0] - span, z[0] - height]) / length

    sol = root(res, np.array([math.log(H0 / scale), V0 / scale]), method="hybr", tol=1e-15)
    H, V = scale * math.exp(sol.x[0]), sol.x[1] * scale
    if float(np.max(np.abs(res(sol.x)))) > 1e-11:
        raise RuntimeError(f"elastic catenary did not converge: {sol.message}")
    return Catenary(H=float(H), V_A=float(V), length=length, weights=(weight,), EA=EA)


def level_catenary_sag(length: float, H: float, weight: float, EA: float = math.inf) -> float:
    """Mid-span sag of a level elastic catenary, m.

    f = [√(H² + (W L0/2)²) − H]/W + W L0²/(8 EA).
    """
    inv_ea = 0.0 if math.isinf(EA) else 1.0 / EA
    return (math.hypot(H, 0.5 * weight * length) - H) / weight + weight * length**2 * inv_ea / 8.0


def two_media_catenary(
    length: float,
    span: float,
    height: float,
    z_lower: float,
    weight_lower: float,
    weight_upper: float,
    EA: float = math.inf,
) -> Catenary:
    """Elastic catenary crossing the waterline once (physics.md §6.1, two media).

    The piece below the crossing P (from A) has net weight ``weight_lower``, the piece above it
    ``weight_upper``; H is continuous through P. Unknowns (H, V_A, s_P) satisfy z(s_P) = 0,
    x(L0) = span, z(L0) = height.

    Parameters
    ----------
    length, span, height : float
        L0, horizontal distance A→B and height of B above A, m.
    z_lower : float
        Height of A relative to the waterline, m (A and B on opposite sides of z = 0).
    weight_lower, weight_upper : float
        Net weights per unit length of the two media, N/m.
    EA : float
        Axial stiffness, N.

    Returns
    -------
    Catenary
        With ``s_P`` and ``z_A = z_lower``.
    """
    z_B = z_lower + height
    if z_lower * z_B >= 0.0:
        raise ValueError("two_media_catenary needs the two ends on opposite sides of the waterline")
    w_mean = 0.5 * (weight_lower + weight_upper)
    one = elastic_catenary(length, span, height, w_mean, EA)
    # first crossing of the one-medium guess
    sg = np.linspace(0.0, length, 2001)
    _, zg = one.shape(sg)
    k = int(np.argmax(np.sign(zg + z_lower) != np.sign(z_lower)))
    sP0 = float(sg[max(k, 1)])
    scale = max(one.H, abs(one.V_A), 1e-9)

    def res(p: FloatArray) -> FloatArray:
        H, V = scale * math.exp(p[0]), p[1] * scale
        sP = p[2] * length
        cat = Catenary(H=H, V_A=V, length=length, weights=(weight_lower, weight_upper), EA=EA, s_P=sP)
        x, z = cat.shape(np.array([sP, length]))
        return np.array([(z[0] + z_lower) / length, (x[1] - span) / length, (z[1] - height) / length])

    sol = root(res, np.array([math.log(one.H / scale), one.V_A / scale, sP0 / length]), method="hybr", tol=1e-15)
    if float(np.max(np.abs(res(sol.x)))) > 1e-11 or not 0.0 < sol.x[2] < 1.0:
        raise RuntimeError(f"two-media catenary did not converge: {sol.message}")
    H, V, sP = scale * math.exp(sol.x[0]), sol.x[1] * scale, sol.x[2] * length
    return Catenary(H=float(H), V_A=float(V), length=length, weights=(weight_lower, weight_upper), EA=EA,
                    s_P=float(sP), z_A=z_lower)


@dataclass(frozen=True)
class HeldBody:
    """A vehicle of net weight W_b held by a horizontal thrust F_h on an elastic catenary (#12).

    In still water the body's equilibrium F(0) + F_thr − W_b ẑ = 0 gives the tether's pull at
    the vehicle end A: H = F_h toward the winch and V_A = W_b upward, so the cable is the
    elastic catenary with that end force and the winch end B sits at the offsets
    (x(L0), z(L0)) of :func:`catenary_piece` from A (physics.md §6.1).

    Attributes
    ----------
    catenary : Catenary
        H = F_h, V_A = W_b, one medium.
    lower_position, upper_position : ndarray, shape (3,)
        The vehicle (A) and the winch (B), m.
    direction : ndarray, shape (3,)
        Horizontal unit vector from A toward B.
    """

    catenary: Catenary
    lower_position: FloatArray
    upper_position: FloatArray
    direction: FloatArray

    @property
    def end_tensions(self) -> tuple[float, float]:
        """T_A = √(F_h² + W_b²) at the vehicle, T_B = √(F_h² + (W_b + W L0)²) at the winch, N."""
        return self.catenary.end_tensions

    def position(self, s: FloatArray) -> FloatArray:
        """Cable positions at unstretched arc lengths s from the vehicle, m; shape (n, 3)."""
        x, z = self.catenary.shape(np.atleast_1d(np.asarray(s, dtype=float)))
        return self.lower_position + np.outer(x, self.direction) + np.outer(z, [0.0, 0.0, 1.0])


def held_body_catenary(
    length: float, weight: float, thrust: float, body_weight: float, upper_position: FloatArray,
    direction: FloatArray = (0.0, 1.0, 0.0), EA: float = math.inf,
) -> HeldBody:
    """Elastic catenary with a given end force at the vehicle: end positions and tensions.

    Parameters
    ----------
    length : float
        Unstretched length L0, m.
    weight : float
        Net weight of the cable per unit length W, N/m (≠ 0).
    thrust : float
        F_h = H, the horizontal thrust that holds the vehicle off, N (> 0).
    body_weight : float
        W_b = V_A, the vehicle's net weight, N (negative for a buoyant vehicle).
    upper_position : array_like, shape (3,)
        The winch (B), m.
    direction : array_like, shape (3,)
        Horizontal direction from the vehicle toward the winch (normalised here).
    EA : float
        Axial stiffness, N.

    Returns
    -------
    HeldBody
    """
    if thrust <= 0.0 or weight == 0.0:
        raise ValueError("held_body_catenary needs thrust > 0 and weight != 0")
    d = np.asarray(direction, dtype=float) * np.array([1.0, 1.0, 0.0])
    d = d / np.linalg.norm(d)
    cat = Catenary(H=float(thrust), V_A=float(body_weight), length=float(length), weights=(float(weight),), EA=EA)
    x, z = catenary_piece(np.array([length]), cat.H, cat.V_A, cat.weights[0], EA)
    upper = np.asarray(upper_position, dtype=float).reshape(3)
    lower = upper - float(x[0]) * d - np.array([0.0, 0.0, float(z[0])])
    return HeldBody(catenary=cat, lower_position=lower, upper_position=upper, direction=d)


# ---------------------------------------------------------------------------------------
# §6.2 cantilever under self-weight
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cantilever:
    """Small-deflection cantilever clamped horizontally at s = 0, free at s = L, load W.

    Attributes
    ----------
    weight, EI, length : float
        W (N/m), EI (N·m²), L (m).
    """

    weight: float
    EI: float
    length: float

    def deflection(self, s: FloatArray) -> FloatArray:
        """Downward deflection δ(s) = W s²(6L² − 4Ls + s²)/(24 EI), m; shape like s."""
        s = np.asarray(s, dtype=float)
        L = self.length
        return self.weight * s**2 * (6 * L**2 - 4 * L * s + s**2) / (24.0 * self.EI)

    @property
    def tip_deflection(self) -> float:
        """W L⁴/(8 EI), m."""
        return self.weight * self.length**4 / (8.0 * self.EI)

    @property
    def tip_slope(self) -> float:
        """W L³/(6 EI), rad (downward)."""
        return self.weight * self.length**3 / (6.0 * self.EI)

    @property
    def root_moment(self) -> float:
        """Magnitude of the root bending moment W L²/2, N·m."""
        return 0.5 * self.weight * self.length**2

    @property
    def root_shear(self) -> float:
        """Magnitude of the root shear W L, N."""
        return self.weight * self.length


@dataclass(frozen=True)
class Elastica:
    """Large-deflection cantilever (solve_bvp): tip position and angle.

    Attributes
    ----------
    tip_x, tip_z : float
        Tip position relative to the root, m (z up; the tip hangs below: tip_z < 0).
    tip_angle : float
        Slope angle at the tip, rad (negative: pointing down).
    s : ndarray, shape (n,)
    x, z, angle : ndarray, shape (n,)
        The shape and slope along s.
    """

    tip_x: float
    tip_z: float
    tip_angle: float
    s: FloatArray
    x: FloatArray
    z: FloatArray
    angle: FloatArray


def elastica_cantilever(weight: float, EI: float, length: float, *, tol: float = 1e-10) -> Elastica:
    """Elastica of a horizontally clamped cantilever under its own weight (physics.md §6.2).

    EI ϑ'' = W (L − s) cos ϑ, ϑ(0) = 0, ϑ'(L) = 0; x' = cos ϑ, z' = sin ϑ.

    Parameters
    ----------
    weight : float
        W, N/m.
    EI : float
        N·m².
    length : float
        L, m.
    tol : float
        solve_bvp tolerance.

    Raises
    ------
    RuntimeError
        If solve_bvp does not converge.
    """
    L = length
    s = np.linspace(0.0, L, 101)
    small = Cantilever(weight, EI, L)
    th0 = -np.arctan(weight * s * (3 * L**2 - 3 * L * s + s**2) / (6.0 * EI))
    y0 = np.vstack([th0, np.gradient(th0, s), s * np.cos(th0), -small.deflection(s)])

    def fun(ss: FloatArray, y: FloatArray) -> FloatArray:
        return np.vstack([y[1], weight * (L - ss) * np.cos(y[0]) / EI, np.cos(y[0]), np.sin(y[0])])

    def bc(ya: FloatArray, yb: FloatArray) -> FloatArray:
        return np.array([ya[0], ya[2], ya[3], yb[1]])

    sol = solve_bvp(fun, bc, s, y0, tol=tol, max_nodes=100000)
    if sol.status != 0:
        raise RuntimeError(f"elastica did not converge: {sol.message}")
    ss = np.linspace(0.0, L, 201)
    y = sol.sol(ss)
    return Elastica(tip_x=float(y[2, -1]), tip_z=float(y[3, -1]), tip_angle=float(y[0, -1]),
                    s=ss, x=y[2], z=y[3], angle=y[0])


# ---------------------------------------------------------------------------------------
# §6.3 uniform torsion, §6.4 natural frequencies
# ---------------------------------------------------------------------------------------


def uniform_torsion(GJ: float, twist: FloatArray, length: FloatArray) -> FloatArray:
    """Torsion moment of a straight rod twisted by Δγ over its length, M_t = GJ Δγ / L, N·m.

    Parameters
    ----------
    GJ : float
        N·m².
    twist : float or ndarray
        Δγ, rad.
    length : float or ndarray
        L, m (broadcast with ``twist``).
    """
    return GJ * np.asarray(twist, dtype=float) / np.asarray(length, dtype=float)


def string_frequencies(n: FloatArray, length: float, tension: float, mu: float) -> FloatArray:
    """Taut string, f_n = n/(2L) √(T/μ), Hz."""
    return np.asarray(n, dtype=float) / (2.0 * length) * math.sqrt(tension / mu)


def beam_string_frequencies(n: FloatArray, length: float, tension: float, EI: float, mu: float) -> FloatArray:
    """Pinned–pinned beam-string, ω_n² = [EI (nπ/L)⁴ + T (nπ/L)²]/μ; returns f_n = ω_n/2π, Hz."""
    k = np.asarray(n, dtype=float) * math.pi / length
    return np.sqrt((EI * k**4 + tension * k**2) / mu) / (2.0 * math.pi)


def axial_frequencies(n: FloatArray, length: float, EA: float, mass_per_length: float) -> FloatArray:
    """Axial, fixed–fixed, f_n = n/(2L) √(EA/m), Hz."""
    return np.asarray(n, dtype=float) / (2.0 * length) * math.sqrt(EA / mass_per_length)


# ---------------------------------------------------------------------------------------
# the reference that applies to a scenario
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """A closed-form (or collocation) reference for one scenario.

    Attributes
    ----------
    case : str
        "catenary", "two_media_catenary", "two_point_current", "steady_current_bvp",
        "free_hanging_current" or "clamped_rod_current".
    description : str
    length : float
        Unstretched length the reference is for, m.
    window : (float, float)
        Time window (s, scenario clock) over which a method's result should be averaged before
        it is compared (the whole run for static cases, the final 10 s for the tank).
    scalars : dict
        Named scalars (SI): e.g. H, V_A, sag, s_P, end tensions, beta.
    fields : dict
        Callables of s (ndarray (n,), m from the lower end) keyed by Result names:
        ``tension`` → (n,) N always; ``position`` → (n, 3) m where defined; others as documented
        per case (``resultant_force``, ``moment_magnitude``).
    """

    case: str
    description: str
    length: float
    window: tuple[float, float]
    scalars: dict[str, float] = field(default_factory=dict)
    fields: dict[str, Callable[[FloatArray], FloatArray]] = field(default_factory=dict)

    def tension(self, s: FloatArray) -> FloatArray:
        """Reference tension along s, N; shape (n,)."""
        return self.fields["tension"](np.asarray(s, dtype=float))

    @property
    def has_position(self) -> bool:
        """True when the reference defines the shape."""
        return "position" in self.fields

    def position(self, s: FloatArray) -> FloatArray:
        """Reference position along s, m; shape (n, 3). Raises KeyError if not defined."""
        return self.fields["position"](np.asarray(s, dtype=float))


def _static_case(sc: "Scenario") -> bool:
    m = sc.motion
    return (
        sc.lower_end.kind == "vehicle"  # a body may move off its start (held_body_catenary is its statics)
        and m.trajectory.kind == "rest"
        and sc.winch.payout == "fixed"
        and m.roll.rate == 0.0
        and sc.simulation.prerun == 0.0
    )


def reference_for(scenario: "Scenario") -> Reference | None:
    """The closed-form reference that applies to a scenario, or None.

    Recognised by the set-up, not the name:

    * flexible cable (EI = GJ = 0), ends at rest, fixed pay-out, still water: the elastic
      catenary in one medium (both ends and the whole cable on one side of z = 0) or two media
      (ends on opposite sides, one crossing);
    * flexible, fully submerged, at rest, a uniform current present from the start with zero wet
      weight and C_t = 0: the two-point closed form (§6.5); with weight or C_t ≠ 0 the steady
      flexible BVP solved by collocation (``case = "steady_current_bvp"``), if it stays submerged;
    * a free lower end under water in a horizontal current: the straight line at the terminal
      angle for a pinned top (any EI, §6.6), the stiff-rod resultant for a clamped top when the
      rod's tip deflection is below 1 % of its length.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    Reference or None
    """
    sc = scenario
    cab = sc.cable
    env = sc.environment
    T_end = sc.simulation.duration
    t0 = sc.t_start
    rw = np.asarray(sc.winch.position, dtype=float)
    wet_W = cab.net_weight(env.water_density, env.gravity)
    dry_W = cab.net_weight(env.air_density, env.gravity)
    uc_full = np.asarray(env.current.velocity, dtype=float)
    still = env.current.is_still

    if sc.lower_end_free:
        return _free_end_reference(sc, rw, wet_W, uc_full)
    if not _static_case(sc) or not cab.is_flexible:
        return None
    ell = float(sc.motion.length(t0))
    ra = np.asarray(sc.motion.vehicle_position(t0), dtype=float)
    window = (0.0, T_end)

    if still:
        d = rw - ra
        span = float(math.hypot(d[0], d[1]))
        if span < 1e-9 * ell:
            return None
        e_h = np.array([d[0], d[1], 0.0]) / span
        e_z = np.array([0.0, 0.0, 1.0])
        if (ra[2] < 0.0) == (rw[2] < 0.0) or ra[2] == 0.0 or rw[2] == 0.0:
            W = wet_W if ra[2] < 0.0 else dry_W
            if W <= 0.0:
                return None
            cat = elastic_catenary(ell, span, float(d[2]), W, cab.EA)
            _, zz = cat.shape(np.linspace(0.0, ell, 801))
            zz = zz + ra[2]
            if (ra[2] < 0.0 and np.max(zz) > 0.0) or (ra[2] > 0.0 and np.min(zz) < 0.0):
                return None  # crosses the waterline twice: not a closed form here
            case, desc = "catenary", "elastic catenary in one medium (Irvine; physics.md §6.1)"
        else:
            if ra[2] < 0.0:
                wl, wu = wet_W, dry_W
            else:
                wl, wu = dry_W, wet_W
            cat = two_media_catenary(ell, span, float(d[2]), float(ra[2]), wl, wu, cab.EA)
            case, desc = "two_media_catenary", "elastic catenary in two media (physics.md §6.1)"

        def pos(s: FloatArray, cat: Catenary = cat) -> FloatArray:
            x, z = cat.shape(s)
            return ra[None, :] + x[:, None] * e_h[None, :] + z[:, None] * e_z[None, :]

        TA, TB = cat.end_tensions
        scalars = {"H": cat.H, "V_A": cat.V_A, "tension_lower": TA, "tension_upper": TB}
        if not math.isnan(cat.s_P):
            scalars["s_P"] = cat.s_P
        if abs(d[2]) < 1e-12 * ell and len(cat.weights) == 1:
            scalars["sag"] = level_catenary_sag(ell, cat.H, cat.weights[0], cab.EA)
        return Reference(case=case, description=desc, length=ell, window=window, scalars=scalars,
                         fields={"tension": cat.tension, "position": pos})

    # a current from the start, fully submerged, neutrally buoyant, normal drag only
    if env.current.ramp_time > 0.0 or ra[2] >= 0.0 or rw[2] >= 0.0:
        return None
    if abs(wet_W) > 1e-9 or cab.drag_tangential != 0.0:
        return _steady_current_bvp_reference(sc, ra, rw, ell, wet_W, uc_full, window)
    chord = rw - ra
    Hs = float(np.linalg.norm(chord))
    e_l = chord / Hs
    U_perp = uc_full - (uc_full @ e_l) * e_l
    if abs(uc_full @ e_l) > 1e-12 * np.linalg.norm(uc_full):
        return None
    speed = float(np.linalg.norm(U_perp))
    e_u = U_perp / speed
    q0 = normal_drag_intensity(env.water_density, cab.drag_normal, cab.diameter, speed)
    tp = two_point_current(ell, Hs, q0)

    def pos_tp(s: FloatArray) -> FloatArray:
        xi, eta = tp.shape(s)
        return ra[None, :] + xi[:, None] * e_u[None, :] + eta[:, None] * e_l[None, :]

    return Reference(
        case="two_point_current",
        description="two-point cable in a uniform current, W = 0, normal drag only (physics.md §6.5)",
        length=ell,
        window=window,
        scalars={"tension": tp.tension, "end_angle": tp.end_angle, "max_deflection": tp.max_deflection, "q0": q0},
        fields={"tension": lambda s: np.full(np.shape(s), tp.tension), "position": pos_tp},
    )


def _steady_current_bvp_reference(
    sc: "Scenario", ra: FloatArray, rw: FloatArray, ell: float, W: float, uc: FloatArray, window: tuple[float, float]
) -> Reference | None:
    """§6.5 "with weight": the steady flexible two-point cable by collocation, if it stays submerged."""
    cab = sc.cable
    env = sc.environment
    try:
        bvp = steady_cable_bvp(ra, rw, ell, np.array([0.0, 0.0, -W]), uc, density=env.water_density,
                               diameter=cab.diameter, drag_normal=cab.drag_normal,
                               drag_tangential_length=cab.drag_tangential * cab.tangential_drag_length, EA=cab.EA,
                               tol=1e-9)
    except RuntimeError:
        return None
    if np.max(bvp.position[:, 2]) >= 0.0 or np.min(bvp.position[:, 2]) < -env.water_depth:
        return None
    T = bvp.tension(np.array([0.0, ell]))
    return Reference(
        case="steady_current_bvp",
        description="steady two-point cable in a uniform current with weight, solve_bvp (physics.md §6.5)",
        length=ell,
        window=window,
        scalars={"tension_lower": float(T[0]), "tension_upper": float(T[1]),
                 "max_deflection": float(np.max(np.abs((bvp.position - ra) @ (uc / np.linalg.norm(uc)))))},
        fields={"tension": bvp.tension, "position": bvp.positions},
    )


def _free_end_reference(sc: "Scenario", rw: FloatArray, W: float, uc: FloatArray) -> Reference | None:
    cab = sc.cable
    env = sc.environment
    ell = float(sc.motion.length(sc.t_start))
    speed = float(np.linalg.norm(uc))
    if sc.winch.payout != "fixed" or rw[2] > 0.0 or W <= 0.0 or speed == 0.0 or abs(uc[2]) > 1e-12 * speed:
        return None
    if rw[2] - ell < -env.water_depth:
        return None
    e_u = uc / speed
    T_end = sc.simulation.duration
    window = (max(0.0, T_end - TANK_AVERAGE_WINDOW), T_end)
    q0 = normal_drag_intensity(env.water_density, cab.drag_normal, cab.diameter, speed)
    e_z = np.array([0.0, 0.0, 1.0])
    if sc.winch.bending == "pinned":
        beta = terminal_angle(W, q0)
        kw = dict(density=env.water_density, drag_tangential=cab.drag_tangential, speed=speed)

        def tension(s: FloatArray) -> FloatArray:
            return free_hanging_tension(s, W, beta, tangential_length=cab.tangential_drag_length, **kw)

        other = math.pi * cab.diameter if cab.tangential_drag_reference == "d" else cab.diameter

        def tension_other(s: FloatArray) -> FloatArray:
            return free_hanging_tension(s, W, beta, tangential_length=other, **kw)

        def pos(s: FloatArray) -> FloatArray:
            below = ell - np.asarray(s, dtype=float)
            direction = math.sin(beta) * e_u - math.cos(beta) * e_z
            return rw[None, :] + below[:, None] * direction[None, :]

        return Reference(
            case="free_hanging_current",
            description="free-hanging cable in a current: straight line at the terminal angle (physics.md §6.6)",
            length=ell,
            window=window,
            scalars={"beta": beta, "elevation": 0.5 * math.pi - beta, "q0": q0, "tension_upper": float(tension(np.array([ell]))[0])},
            fields={"tension": tension, "tension_other_ct_reference": tension_other, "position": pos},
        )
    tip = clamped_rod_tip_deflection(ell, q0, cab.EI) if cab.EI > 0 else math.inf
    if tip > 0.01 * ell:
        return None

    def pos_c(s: FloatArray) -> FloatArray:
        below = ell - np.asarray(s, dtype=float)
        return rw[None, :] - below[:, None] * e_z[None, :]

    return Reference(
        case="clamped_rod_current",
        description="stiff rod clamped vertically in a cross-flow: T = W s, |F| = s √(W² + q0²) (physics.md §6.6)",
        length=ell,
        window=window,
        scalars={"q0": q0, "tip_deflection": tip, "resultant_upper": float(clamped_rod_force(np.array([ell]), W, q0)[0]),
                 "moment_upper": float(clamped_rod_moment(np.array([ell]), q0)[0])},
        fields={
            "tension": lambda s: W * np.asarray(s, dtype=float),
            "resultant_force": lambda s: clamped_rod_force(s, W, q0),
            "moment_magnitude": lambda s: clamped_rod_moment(s, q0),
            "position": pos_c,
        },
    )
