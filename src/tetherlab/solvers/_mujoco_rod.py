"""Internal loads of the MuJoCo rod from its state (pure functions, private to the M4 scene).

The discrete elastic rod gives (mujoco.md §2): the tension per edge from the edge-equality
rows; the bending moment at an interior vertex i, M_i = EI κb_i / l̄_i + M_t t̄_i with the
discrete curvature binormal κb_i = 2 e_{i−1} × e_i / (|e_{i−1}||e_i| + e_{i−1}·e_i) and
l̄_i = ½(l_{i−1} + l_i); the torsion M_t = GJ Δθ_i / l̄_i from the twist state; the shear
F⊥ = t × dM/ds on each edge.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import unit

FloatArray = NDArray[np.float64]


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



def extrapolated(s_edge: FloatArray, values: FloatArray, length: float) -> tuple[FloatArray, FloatArray]:
    """Edge-midpoint samples plus linear extrapolation to s = 0 and s = ℓ."""
    if s_edge.size < 2:
        return np.array([0.0, length]), np.array([values[0], values[0]])
    v0 = values[0] + (values[1] - values[0]) * (0.0 - s_edge[0]) / (s_edge[1] - s_edge[0])
    v1 = values[-1] + (values[-1] - values[-2]) * (length - s_edge[-1]) / (s_edge[-1] - s_edge[-2])
    return np.concatenate([[0.0], s_edge, [length]]), np.concatenate([[v0], values, [v1]])

