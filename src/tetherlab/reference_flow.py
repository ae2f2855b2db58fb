"""Closed-form references with a current (physics.md §6.5, §6.6); part of :mod:`tetherlab.reference`.

Import them from :mod:`tetherlab.reference` (which re-exports every name here). Pure functions,
SI inputs and outputs; the arc length s is measured from the lower end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_bvp
from scipy.optimize import brentq

from tetherlab.loads import LoadParams, distributed_load

FloatArray = NDArray[np.float64]

# ---------------------------------------------------------------------------------------
# §6.5 two-point cable in a uniform current
# ---------------------------------------------------------------------------------------


def normal_drag_intensity(density: float, drag_normal: float, diameter: float, speed: float) -> float:
    """q0 = ½ ρ C_n d U², the cross-flow drag per unit length on a cable normal to the flow, N/m."""
    return 0.5 * density * drag_normal * diameter * speed**2


@dataclass(frozen=True)
class TwoPointCurrent:
    """Closed form of the neutrally buoyant two-point cable with normal-only drag (§6.5).

    Coordinates: η along the line from A (s = 0) to B, ξ downstream (along the flow).

    Attributes
    ----------
    tension : float
        Constant tension T, N.
    k : float
        q0/T, 1/m.
    c0 : float
        cot ψ at A.
    length, separation : float
        L0 and H_s, m.
    """

    tension: float
    k: float
    c0: float
    length: float
    separation: float

    @property
    def end_angle(self) -> float:
        """Angle between the tangent and the flow at the ends, ψ0, rad."""
        return math.atan2(1.0, self.c0)

    @property
    def max_deflection(self) -> float:
        """Maximum downstream deflection (√(1 + c0²) − 1)/k, m."""
        return (math.sqrt(1.0 + self.c0**2) - 1.0) / self.k

    def shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(ξ(s), η(s)): downstream and along-line coordinates from A, m; each shape like s."""
        c = self.c0 - self.k * np.asarray(s, dtype=float)
        xi = (math.sqrt(1.0 + self.c0**2) - np.sqrt(1.0 + c**2)) / self.k
        eta = (math.asinh(self.c0) - np.arcsinh(c)) / self.k
        return xi, eta


def two_point_current(length: float, separation: float, q0: float) -> TwoPointCurrent:
    """Solve (2/k) sinh⁻¹(k L0/2) = H_s for k and T = q0/k (W = 0, C_t = 0, inextensible).

    Parameters
    ----------
    length : float
        L0, m (> separation).
    separation : float
        H_s, distance between the ends across the flow, m.
    q0 : float
        ½ ρ C_n d U², N/m.
    """
    if length <= separation:
        raise ValueError("two_point_current needs slack: length > separation")

    def f(k: float) -> float:
        return 2.0 / k * math.asinh(0.5 * k * length) - separation

    hi = 1.0 / length
    while f(hi) > 0.0:
        hi *= 2.0
    k = brentq(f, 1e-12 / length, hi, xtol=1e-15, rtol=1e-15, maxiter=500)
    return TwoPointCurrent(tension=q0 / k, k=k, c0=0.5 * k * length, length=length, separation=separation)


@dataclass(frozen=True)
class SteadyCableBVP:
    """A steady flexible cable between two fixed points, solved by collocation.

    Attributes
    ----------
    s : ndarray, shape (n,)
    position, force : ndarray, shape (n, 3)
    solution : callable
        ``solution(s) -> (6, m)`` dense output of (r, F).
    """

    s: FloatArray
    position: FloatArray
    force: FloatArray
    solution: Callable[[FloatArray], FloatArray]

    def tension(self, s: FloatArray) -> FloatArray:
        """|F(s)|, N; shape like s."""
        y = self.solution(np.asarray(s, dtype=float))
        return np.linalg.norm(y[3:6], axis=0)

    def positions(self, s: FloatArray) -> FloatArray:
        """r(s), m; shape (m, 3)."""
        return self.solution(np.asarray(s, dtype=float))[0:3].T


def steady_cable_bvp(
    r_a: FloatArray,
    r_b: FloatArray,
    length: float,
    weight: FloatArray,
    current: FloatArray,
    *,
    density: float,
    diameter: float,
    drag_normal: float,
    drag_tangential_length: float = 0.0,
    EA: float = math.inf,
    guess: Callable[[FloatArray], tuple[FloatArray, FloatArray]] | None = None,
    tol: float = 1e-8,
) -> SteadyCableBVP:
    """Steady flexible cable in a uniform current with weight, by ``solve_bvp`` (§6.5 "with weight").

    r' = (1 + ε) F/|F|, F' = −(w + f_drag(t, U)), r(0) = r_a, r(L0) = r_b, with the cross-flow drag
    of :func:`tetherlab.loads.distributed_load` (the shared load formula) on a cable at rest.

    Parameters
    ----------
    r_a, r_b : ndarray, shape (3,)
        End positions, m.
    length : float
        L0, m.
    weight : ndarray, shape (3,)
        Distributed weight plus buoyancy as a global vector, N/m (e.g. (0, 0, −W)).
    current : ndarray, shape (3,)
        Uniform current, m/s.
    density, diameter, drag_normal, drag_tangential_length : float
        ρ (kg/m³), d (m), C_n, C_t·(reference length) (m).
    EA : float
        Axial stiffness, N.
    guess : callable, optional
        ``guess(s) -> (r (m,3), F (m,3))``; default: the W = 0 closed form when the current is
        across the chord, else a straight line under a small tension.
    tol : float
        solve_bvp tolerance.
    """
    r_a = np.asarray(r_a, float)
    r_b = np.asarray(r_b, float)
    w = np.asarray(weight, float)
    U = np.asarray(current, float)
    inv_ea = 0.0 if math.isinf(EA) else 1.0 / EA
    s = np.linspace(0.0, length, 201)
    if guess is None:
        guess = _two_point_guess(r_a, r_b, length, U, density, diameter, drag_normal, w)
    r0, F0 = guess(s)
    y0 = np.vstack([r0.T, F0.T])
    # drag only (no mass, no displaced area): the weight is the given vector w
    p = LoadParams(0.0, 0.0, float(diameter), 0.0, float(density), 0.0, float(drag_normal), float(drag_normal),
                   float(drag_tangential_length), 0.0, 0.0, 0.0, float(U[0]), float(U[1]), float(U[2]), 0.0,
                   float(EA), 0.0, 0.0)

    def fun(ss: FloatArray, y: FloatArray) -> FloatArray:
        F = y[3:6].T
        T = np.linalg.norm(F, axis=1)
        t = F / T[:, None]
        m = t.shape[0]
        dk = np.empty((m, 3))
        distributed_load(p, 0.0, np.ones(m), np.ascontiguousarray(t), np.zeros((m, 3)), np.sqrt(1.0 + T * inv_ea),
                         np.zeros((0, 3)), dk, np.empty(m))
        return np.vstack([((1.0 + T * inv_ea)[:, None] * t).T, -(w[None, :] + dk).T])

    def bc(ya: FloatArray, yb: FloatArray) -> FloatArray:
        return np.concatenate([ya[0:3] - r_a, yb[0:3] - r_b])

    sol = solve_bvp(fun, bc, s, y0, tol=tol, max_nodes=200000)
    if sol.status != 0:
        raise RuntimeError(f"steady cable BVP did not converge: {sol.message}")
    ss = np.linspace(0.0, length, 401)
    y = sol.sol(ss)
    return SteadyCableBVP(s=ss, position=y[0:3].T, force=y[3:6].T, solution=sol.sol)


def _two_point_guess(
    r_a: FloatArray, r_b: FloatArray, length: float, U: FloatArray, density: float,
    diameter: float, drag_normal: float, w: FloatArray,
) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    chord = r_b - r_a
    Hs = float(np.linalg.norm(chord))
    e_l = chord / Hs
    U_perp = U - (U @ e_l) * e_l
    speed = float(np.linalg.norm(U_perp))
    if speed < 1e-12:
        w_perp = w - (w @ e_l) * e_l
        e_u = w_perp / np.linalg.norm(w_perp) if np.linalg.norm(w_perp) > 0 else np.cross(e_l, [0.0, 0.0, 1.0])
        q0 = max(float(np.linalg.norm(w_perp)), 1e-3)
    else:
        e_u = U_perp / speed
        q0 = normal_drag_intensity(density, drag_normal, diameter, speed)
    tp = two_point_current(length, Hs, q0)

    def g(s: FloatArray) -> tuple[FloatArray, FloatArray]:
        xi, eta = tp.shape(s)
        r = r_a[None, :] + xi[:, None] * e_u + eta[:, None] * e_l
        c = tp.c0 - tp.k * s
        # tangent: dξ/ds = cos ψ ... with cot ψ = c: along-line and downstream components
        t = (e_l[None, :] + c[:, None] * e_u[None, :]) / np.sqrt(1.0 + c**2)[:, None]
        # orientation: ξ grows while c > 0, so the downstream component of t is +c/√(1+c²)
        return r, tp.tension * t

    return g


# ---------------------------------------------------------------------------------------
# §6.6 free-hanging cable in a current
# ---------------------------------------------------------------------------------------


def terminal_angle(weight: float, q0: float) -> float:
    """Angle from vertical β of a free-hanging cable in a current: sin β = (−1 + √(1+4q²))/(2q), rad.

    Parameters
    ----------
    weight : float
        Net weight per unit length W, N/m (> 0).
    q0 : float
        ½ ρ C_n d U², N/m.
    """
    if q0 == 0.0:
        return 0.0
    q = q0 / weight
    return math.asin((-1.0 + math.sqrt(1.0 + 4.0 * q * q)) / (2.0 * q))


def free_hanging_tension(
    s: FloatArray,
    weight: float,
    beta: float,
    *,
    density: float,
    drag_tangential: float,
    tangential_length: float,
    speed: float,
) -> FloatArray:
    """Tension of the straight free-hanging cable at distance s from the free end, N.

    T(s) = s (W cos β + ½ ρ C_t ℓ_t U² sin² β) with ℓ_t = πd or d (DA-5).

    Parameters
    ----------
    s : ndarray, shape (n,)
        Distance from the free end, m.
    weight, beta : float
        W (N/m) and the terminal angle β (rad).
    density, drag_tangential, tangential_length, speed : float
        ρ (kg/m³), C_t, its reference length (m) and U (m/s).
    """
    s = np.asarray(s, dtype=float)
    per_length = weight * math.cos(beta) + 0.5 * density * drag_tangential * tangential_length * speed**2 * math.sin(beta) ** 2
    return s * per_length


def clamped_rod_force(s: FloatArray, weight: float, q0: float) -> FloatArray:
    """Resultant internal force |F| = s √(W² + q0²) of the clamped-vertical stiff rod, N."""
    return np.asarray(s, dtype=float) * math.hypot(weight, q0)


def clamped_rod_moment(s: FloatArray, q0: float) -> FloatArray:
    """Bending moment magnitude q0 s²/2 of the clamped-vertical stiff rod, N·m."""
    return 0.5 * q0 * np.asarray(s, dtype=float) ** 2


def clamped_rod_tip_deflection(length: float, q0: float, EI: float) -> float:
    """Tip deflection q0 L⁴/(8 EI) of the clamped-vertical rod in a uniform cross-flow, m."""
    return q0 * length**4 / (8.0 * EI)
