"""Geometry of M3's Euler angles: the parametrization frame and the twist offsets (physics.md §1.3).

The box scheme (:mod:`tetherlab.solvers.boxfd.method`) measures the tangent's azimuth θ and
elevation φ and the twist γ in a constant frame P; these helpers choose P, turn angles into
material frames and relate the twist in P to the global one (:mod:`tetherlab.frames`), and
turn a time level's unknowns into the Result's profiles (:func:`snapshot`, :func:`closure`).
Plain numpy, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import geometric_frame, project_loads, unit

FloatArray = NDArray[np.float64]

#: a tangent within this angle of the vertical (rad) counts as vertical for the twist offset
VERTICAL_TILT = 1e-3


def parametrization_frame(tangents: FloatArray, current: FloatArray, steep_limit: float, mode: str) -> FloatArray:
    """The constant frame P in which the Euler angles are measured (physics.md §1.3).

    Parameters
    ----------
    tangents : ndarray, shape (n, 3)
        Unit tangents of the initial static state (global).
    current : ndarray, shape (3,)
        Direction of the current (zeros for still water).
    steep_limit : float
        "auto": the identity is kept while every |elevation| is below this, rad.
    mode : {"auto", "global", "plane"}

    Returns
    -------
    ndarray, shape (3, 3)
        Columns x_P, y_P, z_P (global components), right-handed; a vector's P components
        are Pᵀ v.
    """
    if mode == "global":
        return np.eye(3)
    elev = np.arcsin(np.clip(np.abs(tangents[:, 2]), 0.0, 1.0))
    if mode == "auto" and float(np.max(elev)) < steep_limit:
        return np.eye(3)
    scatter = tangents.T @ tangents / tangents.shape[0]
    w, v = np.linalg.eigh(scatter)
    mean = unit(np.sum(tangents, axis=0))
    if w[1] > 1e-6 * w[2]:  # a curved cable: normal of its best-fit plane
        zP = v[:, 0]
    else:  # straight: horizontal and across the current, or across the cable
        ch = np.cross(np.array([0.0, 0.0, 1.0]), current)
        if np.linalg.norm(ch) < 1e-12:
            ch = np.cross(mean, np.array([0.0, 0.0, 1.0]))
        if np.linalg.norm(ch) < 1e-12:
            ch = np.array([1.0, 0.0, 0.0])
        zP = unit(ch - (ch @ mean) * mean)
    yP = unit(mean - (mean @ zP) * zP)
    xP = np.cross(yP, zP)
    return np.column_stack([xP, yP, zP])


def angles(tP: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Azimuth θ and elevation φ of unit tangents given in P components, rad."""
    return np.arctan2(-tP[..., 0], tP[..., 1]), np.arcsin(np.clip(tP[..., 2], -1.0, 1.0))


def frames(th: FloatArray, ph: FloatArray, ga: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, n, b) of arrays of angles, each (n, 3), P components (physics.md §1.3)."""
    ct, st, cp, sp, cg, sg = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph), np.cos(ga), np.sin(ga)
    t = np.stack([-cp * st, cp * ct, sp], axis=-1)
    n = np.stack([sg * ct + cg * sp * st, sg * st - cg * sp * ct, cg * cp], axis=-1)
    b = np.stack([cg * ct - sg * sp * st, cg * st + sg * sp * ct, -sg * cp], axis=-1)
    return t, n, b


def global_twist(P: FloatArray, tP: FloatArray, nP: FloatArray) -> FloatArray:
    """Twist of the material frame relative to the global geometric frame, rad; shape (n,)."""
    tg = tP @ P.T
    ng = nP @ P.T
    n0, b0 = geometric_frame(tg)
    return np.arctan2(np.sum(ng * b0, axis=-1), np.sum(ng * n0, axis=-1))


def twist_offset(P: FloatArray, tP: FloatArray, tilt: FloatArray) -> float:
    """Global twist of the P-geometric frame (γ_P = 0) at one end, rad.

    The global geometric frame is itself undefined for a vertical tangent (frames.py falls
    back to the x-axis, 90° away from its limit), so at a (near-)vertical end the offset is
    taken at the tangent tilted slightly toward ``tilt`` (upstream, the way the tangent of a
    cable swept by the current turns; x without a current). Then the material frame ends up with
    n in the vertical plane of the swing (S_n, M_b in-plane), as for every other end.
    """
    tg = P @ tP
    if abs(tg[2]) > math.cos(VERTICAL_TILT):
        d = tilt if np.linalg.norm(tilt) > 0.0 else np.array([1.0, 0.0, 0.0])
        tg = unit(tg + VERTICAL_TILT * unit(d))
        tP = P.T @ tg
    th, ph = angles(tP)
    _, nP, _ = frames(np.atleast_1d(th), np.atleast_1d(ph), np.zeros(1))
    return float(global_twist(P, np.atleast_2d(tP), nP)[0])


def snapshot(P: FloatArray, flex: bool, X: FloatArray, r: FloatArray) -> tuple[FloatArray, dict[str, FloatArray], FloatArray | None]:
    """Global positions (nn, 3), material-frame loads and twist (nn,) of the nodes of one time level.

    ``P`` (3, 3) the parametrization frame; ``X`` (nn, nc) the dynamic-layout unknowns; ``r``
    (nn, 3) the node positions, P components, m. The flexible equations give the tension only
    and no twist (None).
    """
    pos = r @ P.T
    if flex:
        return pos, {"tension": X[:, 0].copy()}, None
    t, n, b = frames(X[:, 6], X[:, 7], X[:, 8])
    F = X[:, 0:1] * t + X[:, 1:2] * n + X[:, 2:3] * b
    M = X[:, 3:4] * t + X[:, 4:5] * n + X[:, 5:6] * b
    tg = t @ P.T
    twist_raw = global_twist(P, t, n)
    # continuous twist: γ_P plus the (wrapped) frame offset
    gam = X[:, 8] + np.angle(np.exp(1j * (twist_raw - X[:, 8])))
    loads = project_loads(F @ P.T, M @ P.T, tg, gam)
    return pos, loads, gam


def closure(flex: bool, EA: float, X: FloatArray, r: FloatArray, ds: FloatArray) -> tuple[float, float]:
    """Shape closure |r_0 + Σ Δs (1+ε̄) t̄ − r_N| (m) and the largest per-cell |Δr/Δs − (1+ε̄) t̄|.

    ``EA`` axial stiffness, N; ``X`` (nn, nc), ``r`` (nn, 3) P components, ``ds`` (nn − 1,) m.
    """
    ith = 4 if flex else 6
    Yb = 0.5 * (X[1:] + X[:-1])
    t, _, _ = frames(Yb[:, ith], Yb[:, ith + 1], np.zeros(Yb.shape[0]) if flex else Yb[:, 8])
    chord = (1.0 + Yb[:, 0:1] / EA) * t * ds[:, None]
    compat = float(np.max(np.linalg.norm((r[1:] - r[:-1]) - chord, axis=1) / ds))
    return float(np.linalg.norm(r[0] + chord.sum(axis=0) - r[-1])), compat
