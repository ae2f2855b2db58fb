"""Dynamic relaxation of a pinned–pinned rod: the fallback start of the static solver.

When EI continuation from the flexible catenary fails (a slack, light, bending-dominated
cable has several equilibria and the continued branch can fold), the static state is the one
the dynamics settle to: the discretised rod is released from the flexible catenary shape
with its full bending stiffness and damped to rest (FIRE, Bitzek et al. 2006, a damped
inertial descent). The relaxed shape then starts a collocation solve at the target EI.

Discrete model: nodes x_0 … x_N (ends fixed), segments d_i = x_{i+1} − x_i of unstretched
length Δ = ℓ/N, axial energy ½ EA_r (|d_i|/Δ − 1)² Δ, bending energy (EI/Δ)(1 − t_{i−1}·t_i)
at interior nodes (→ ½ EI κ² ds for small angles), and the shared distributed load
(:func:`tetherlab.loads.distributed_load`, cable at rest) on each segment, half to each end.
EA_r ≤ EA softens the axial spring for the relaxation only; the collocation restores EA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import geometric_frame
from tetherlab.loads import LoadParams, distributed_load, segment_wet_fraction

FloatArray = NDArray[np.float64]


@dataclass
class Relaxed:
    """A relaxed discrete rod.

    Attributes
    ----------
    s : ndarray, shape (N+1,)
        Unstretched arc length of the nodes, m.
    position : ndarray, shape (N+1, 3)
        m.
    iterations : int
    residual : float
        Largest free-node force over the load scale (dimensionless).
    converged : bool
    """

    s: FloatArray
    position: FloatArray
    iterations: int
    residual: float
    converged: bool


def _forces(
    x: FloatArray, p: LoadParams, t0: float, seg: float, EA: float, EI: float, drag: bool
) -> FloatArray:
    """Net nodal forces, N; shape (N+1, 3) (end rows are reactions, not used)."""
    d = x[1:] - x[:-1]
    ln = np.linalg.norm(d, axis=1)
    t = d / ln[:, None]
    f = np.zeros_like(x)
    # axial springs
    T = EA * (ln / seg - 1.0)
    f[:-1] += T[:, None] * t
    f[1:] -= T[:, None] * t
    # bending: E_j = (EI/Δ)(1 − t_{j−1}·t_j); ∂(t_a·t_b)/∂d_a = (t_b − (t_a·t_b) t_a)/|d_a|
    if EI > 0.0 and t.shape[0] > 1:
        ta, tb = t[:-1], t[1:]
        c = np.sum(ta * tb, axis=1)[:, None]
        k = EI / seg
        g_a = -k * (tb - c * ta) / ln[:-1, None]  # ∂E/∂d_{j−1}
        g_b = -k * (ta - c * tb) / ln[1:, None]  # ∂E/∂d_j
        grad_d = np.zeros_like(d)
        grad_d[:-1] += g_a
        grad_d[1:] += g_b
        # d_i = x_{i+1} − x_i: force = −∂E/∂x
        f[1:] -= grad_d
        f[:-1] += grad_d
    # distributed load, per segment, half to each node
    n = d.shape[0]
    wet = segment_wet_fraction(np.ascontiguousarray(x[:-1, 2]), np.ascontiguousarray(x[1:, 2]))
    tc = np.ascontiguousarray(t)
    normal = np.ascontiguousarray(geometric_frame(tc)[0]) if p.anisotropic != 0.0 else np.zeros((0, 3))
    q = np.empty((n, 3))
    distributed_load(p, t0, wet, tc, np.zeros((n, 3)), np.sqrt(np.maximum(ln / seg, 1e-12)), normal, q, np.empty(n), drag)
    q *= 0.5 * seg
    f[:-1] += q
    f[1:] += q
    return f


def relax(
    x0: FloatArray,
    ell: float,
    p: LoadParams,
    t0: float,
    *,
    include_drag: bool,
    axial_stiffness: float,
    max_iterations: int = 400_000,
    tol: float = 1e-7,
) -> Relaxed:
    """Damp a discretised pinned–pinned rod to rest from the node positions ``x0``.

    Parameters
    ----------
    x0 : ndarray, shape (N+1, 3)
        Start positions, m; rows 0 and N are the fixed ends.
    ell : float
        Unstretched length, m.
    p : LoadParams
        The scenario's load record (EI from ``p.bending_stiffness``).
    t0 : float
        Time of the static state, s (the current ramp).
    include_drag : bool
        Evaluate the current's drag on the cable at rest.
    axial_stiffness : float
        EA used in the relaxation, N (≤ the cable's EA).
    max_iterations : int
    tol : float
        Stop when the largest free-node force is below ``tol`` × the load per node.

    Returns
    -------
    Relaxed
    """
    x = np.array(x0, dtype=float)
    n_seg = x.shape[0] - 1
    seg = ell / n_seg
    EI = p.bending_stiffness
    EA = axial_stiffness
    w_scale = max(abs(p.mass_per_length - p.water_density * p.area), abs(p.mass_per_length - p.air_density * p.area))
    f_scale = max(w_scale * p.gravity * seg, 1e-9)
    k_max = 4.0 * EA / seg + 16.0 * EI / seg**3  # largest nodal stiffness (unit masses)
    dt_max = 0.5 / math.sqrt(k_max)
    dt = 0.1 * dt_max
    alpha, n_pos = 0.1, 0
    v = np.zeros_like(x)
    res = math.inf
    for it in range(1, max_iterations + 1):
        f = _forces(x, p, t0, seg, EA, EI, include_drag)
        f[0] = 0.0
        f[-1] = 0.0
        res = float(np.max(np.abs(f))) / f_scale
        if res < tol:
            return Relaxed(np.linspace(0.0, ell, n_seg + 1), x, it, res, True)
        power = float(np.sum(f * v))
        if power > 0.0:
            fn = math.sqrt(float(np.sum(f * f)))
            vn = math.sqrt(float(np.sum(v * v)))
            v = (1.0 - alpha) * v + alpha * vn * f / max(fn, 1e-300)
            n_pos += 1
            if n_pos > 5:
                dt = min(1.1 * dt, dt_max)
                alpha *= 0.99
        else:
            n_pos = 0
            dt *= 0.5
            alpha = 0.1
            v[:] = 0.0
        v += dt * f
        x += dt * v
    return Relaxed(np.linspace(0.0, ell, n_seg + 1), x, max_iterations, res, False)


def rod_fields(r: Relaxed, EI: float, EA: float) -> tuple[FloatArray, FloatArray]:
    """(s (N+1,), y (N+1, 12)) = r, t, F, M of a relaxed rod, to start a collocation solve.

    t is the mean of the adjacent segment tangents, M = EI t × t', the internal force
    F = T t + t × M' with T from the relaxation's axial springs (stiffness ``EA``).
    """
    x = r.position
    s = r.s
    seg = s[1] - s[0]
    d = x[1:] - x[:-1]
    ln = np.linalg.norm(d, axis=1)
    ts = d / ln[:, None]
    t = np.empty_like(x)
    t[0], t[-1] = ts[0], ts[-1]
    t[1:-1] = ts[:-1] + ts[1:]
    t /= np.linalg.norm(t, axis=1)[:, None]
    T_seg = EA * (ln / seg - 1.0)
    s_mid = 0.5 * (s[1:] + s[:-1])
    T = np.interp(s, s_mid, T_seg)
    M = EI * np.cross(t, np.gradient(t, s, axis=0))
    F = T[:, None] * t + np.cross(t, np.gradient(M, s, axis=0))
    return s, np.hstack([x, t, F, M])
