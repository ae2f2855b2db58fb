"""The stored time levels of M1: (r, V) piecewise cubic in s, split at the waterline crossings."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import unit
from tetherlab.solvers.shooting import kernel as K
from tetherlab.solvers.shooting.node import NodeSolution

FloatArray = NDArray[np.float64]


@dataclass
class _History:
    """One stored time level: (r, V) piecewise cubic in s, split at the waterline crossings.

    The curvature jumps where the weight does, so one spline across the waterline would carry
    an O(h²) interpolation error into 𝒟r and 𝒟²r (amplified by 1/Δt and 1/Δt²); splitting at
    the crossings keeps the history O(h⁴) on each smooth piece.
    """

    knots: FloatArray  # (n,)
    coef: FloatArray  # (n, 4, 6), the last row unused
    ext: FloatArray  # (N_EXT,)
    cuts: FloatArray  # (m,) the waterline crossings (kinks)

    def at(self, s: FloatArray) -> FloatArray:
        """(r, V) at arc lengths s with the virtual extension beyond ℓ^j; shape (m, 6)."""
        return K.piece_eval_many(np.ascontiguousarray(s, dtype=float), self.knots, self.coef, self.ext)


@numba.njit(cache=True)
def not_a_knot_coefficients(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Not-a-knot cubic spline through (x, y), as :class:`scipy.interpolate.CubicSpline` builds it.

    The slopes s_i solve the tridiagonal system of C² continuity with the not-a-knot end rows
    (the third derivative continuous at x_1 and x_{n-2}); eliminated without pivoting (the
    pivots are dx_0 + dx_1 and 2(dx_{i-1} + dx_i) − …, all positive on increasing knots).

    Parameters
    ----------
    x : ndarray, shape (n,), n ≥ 4
        Increasing knots, m.
    y : ndarray, shape (n, m)
        Values.

    Returns
    -------
    ndarray, shape (n − 1, 4, m)
        Per interval c0 u³ + c1 u² + c2 u + c3, u = s − x_i.
    """
    n, m = y.shape
    dx = np.empty(n - 1)
    for i in range(n - 1):
        dx[i] = x[i + 1] - x[i]
    slope = np.empty((n - 1, m))
    for i in range(n - 1):
        for j in range(m):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / dx[i]
    lo = np.zeros(n)  # sub-diagonal (row i, column i − 1)
    di = np.zeros(n)
    up = np.zeros(n)  # super-diagonal (row i, column i + 1)
    b = np.empty((n, m))
    d0 = x[2] - x[0]
    di[0] = dx[1]
    up[0] = d0
    for j in range(m):
        b[0, j] = ((dx[0] + 2.0 * d0) * dx[1] * slope[0, j] + dx[0] ** 2 * slope[1, j]) / d0
    for i in range(1, n - 1):
        lo[i] = dx[i]
        di[i] = 2.0 * (dx[i - 1] + dx[i])
        up[i] = dx[i - 1]
        for j in range(m):
            b[i, j] = 3.0 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
    d1 = x[n - 1] - x[n - 3]
    lo[n - 1] = d1
    di[n - 1] = dx[n - 3]
    for j in range(m):
        b[n - 1, j] = (dx[n - 2] ** 2 * slope[n - 3, j] + (2.0 * d1 + dx[n - 2]) * dx[n - 3] * slope[n - 2, j]) / d1
    # forward elimination, then back substitution (Thomas)
    for i in range(1, n):
        w = lo[i] / di[i - 1]
        di[i] -= w * up[i - 1]
        for j in range(m):
            b[i, j] -= w * b[i - 1, j]
    sl = np.empty((n, m))
    for j in range(m):
        sl[n - 1, j] = b[n - 1, j] / di[n - 1]
    for i in range(n - 2, -1, -1):
        for j in range(m):
            sl[i, j] = (b[i, j] - up[i] * sl[i + 1, j]) / di[i]
    c = np.empty((n - 1, 4, m))
    for i in range(n - 1):
        for j in range(m):
            t = (sl[i, j] + sl[i + 1, j] - 2.0 * slope[i, j]) / dx[i]
            c[i, 0, j] = t / dx[i]
            c[i, 1, j] = (slope[i, j] - sl[i, j]) / dx[i] - t
            c[i, 2, j] = sl[i, j]
            c[i, 3, j] = y[i, j]
    return c


def _history_of(sol: NodeSolution, V_nodes: FloatArray, V_cross: FloatArray) -> _History:
    """Piecewise-cubic history from a converged node solution and its material velocities."""
    y = sol.y
    pts_s = [sol.s]
    pts_r = [y[:, 0:3]]
    pts_v = [V_nodes]
    cut = [float(c[0]) for c in sol.crossings]
    if cut:
        pts_s.append(sol.crossings[:, 0])
        pts_r.append(sol.crossings[:, 1:4])
        pts_v.append(V_cross)
    s_all = np.concatenate(pts_s)
    vals = np.hstack([np.concatenate(pts_r), np.concatenate(pts_v)])
    order = np.argsort(s_all, kind="stable")
    s_all, vals = s_all[order], vals[order]
    # drop nodes that nearly coincide with a crossing (keep the crossing)
    h = sol.s[1] - sol.s[0]
    keep = np.ones(s_all.size, dtype=bool)
    for c in cut:
        near = (np.abs(s_all - c) < 1e-6 * h) & (np.abs(s_all - c) > 0.0)
        keep &= ~near
    s_all, vals = s_all[keep], vals[keep]
    breaks = [0.0] + cut + [float(sol.s[-1])]
    knots_l: list[FloatArray] = []
    coef_l: list[FloatArray] = []
    for a, b in itertools.pairwise(breaks):
        m = (s_all >= a - 1e-12) & (s_all <= b + 1e-12)
        sp, vp = s_all[m], vals[m]
        if sp.size < 2:
            continue
        if sp.size >= 4:
            coef_l.append(not_a_knot_coefficients(np.ascontiguousarray(sp), np.ascontiguousarray(vp)))
        else:  # two or three points: piecewise linear
            c = np.zeros((4, sp.size - 1, 6))
            c[2] = np.diff(vp, axis=0) / np.diff(sp)[:, None]
            c[3] = vp[:-1]
            coef_l.append(np.transpose(c, (1, 0, 2)))
        knots_l.append(sp[:-1])
    knots = np.concatenate(knots_l + [np.array([float(sol.s[-1])])])
    coef = np.concatenate(coef_l + [np.zeros((1, 4, 6))])
    if sol.flexible:
        F = y[-1, 3:6]
        T = float(np.linalg.norm(F))
        dr = F / T  # the stretch (< 1e-5 for the cables in use) is left out of the extension
    else:
        dr = unit(y[-1, 3:6])
    ext = np.zeros(K.N_EXT)
    ext[0] = float(sol.s[-1])
    ext[1:4] = y[-1, 0:3]
    ext[4:7] = dr
    ext[7:10] = V_nodes[-1]
    ext[10] = knots.size
    return _History(knots=np.ascontiguousarray(knots), coef=np.ascontiguousarray(coef), ext=ext,
                    cuts=np.array(cut, dtype=float))


def _hv_at(levels: list[_History], w1: float, w2: float, s: FloatArray) -> FloatArray:
    """History part of the velocity, w1 r^{i-1}(s) + w2 r^{i-2}(s); shape (m, 3)."""
    out = w1 * levels[0].at(s)[:, 0:3]
    if w2 != 0.0:
        out += w2 * levels[1].at(s)[:, 0:3]
    return out


def _pack(levels: list[_History]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The kernel's history arrays (hk, hc, he) from up to two stored levels (newest first)."""
    n = max(h.knots.size for h in levels)
    hk = np.full((2, n), np.inf)
    hc = np.zeros((2, n, 4, 6))
    he = np.zeros((2, K.N_EXT))
    for j, h in enumerate(levels[:2]):
        hk[j, : h.knots.size] = h.knots
        hc[j, : h.coef.shape[0]] = h.coef
        he[j] = h.ext
    if len(levels) == 1:
        hk[1], hc[1], he[1] = hk[0], hc[0], he[0]
    return hk, hc, he


_NO_HISTORY = (np.full((2, 2), np.inf), np.zeros((2, 2, 4, 6)), np.zeros((2, K.N_EXT)))
