"""Compiled s-integration kernels of the shooting method (M1); pure functions, no I/O.

State vectors (global components, s measured from the lower end):

* rod (EI > 0), 15 values: r (0:3), t (3:6), F (6:9), M (9:12), d (12:15) with d the material
  normal (the material frame is (t, d, t × d)); the twist γ is the angle of d from the
  geometric normal n0 (frames.py);
* flexible (EI = GJ = 0), 6 values: r (0:3), F (3:6), with t = F/|F|.

Equations (physics.md §2.3–2.4 in global-vector form, Form B):

    r' = (1+ε) t,  t' = (M⊥/EI) × t,  d' = Ω × d,  Ω = M⊥/EI + (M·t/GJ) t,
    M' = −(1+ε) t × F,  F' = μ_t (a·t) t + μ_n (a − (a·t) t) − f(r, t, V, ε),
    ε = F·t/EA,  V = c_v r + h_v(s),  a = c_a V + h_a(s),

where (c_v, c_a) are the BDF coefficients of the time step and h_v = w1 r^{i-1} + w2 r^{i-2},
h_a = w1 V^{i-1} + w2 V^{i-2} the history parts, each stored level piecewise cubic in s (split
at its waterline crossings, where the RK4 steps are split too). The load f (weight, buoyancy, drag)
comes from the shared kernels of :mod:`tetherlab.loads`. The medium switches sharply at
z = 0: the RK4 step that crosses the surface is split at the crossing, located by a
root-find on the step length.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tetherlab.loads import drag_kernel, drag_kernel_material

# indices into the parameter vector ``par``
P_EA, P_EI, P_GJ, P_M, P_MUN_W, P_MUN_A, P_W_W, P_W_A, P_RHO_W, P_RHO_A = range(10)
P_D, P_CN, P_CB, P_CTL, P_UX, P_UY, P_UZ, P_CV, P_CA, P_DYN = range(10, 20)
P_ANISO, P_COMPWISE, P_INERTIA, P_HW1, P_HW2 = range(20, 25)
N_PAR = 25
#: layout of one history record's ``ext`` row: ℓ^j, r(ℓ^j) (3), r'(ℓ^j) (3), V(ℓ^j) (3), knot count
N_EXT = 11


@numba.njit(cache=True)
def piece_eval(s: float, knots: np.ndarray, coef: np.ndarray, ext: np.ndarray, out: np.ndarray) -> None:
    """(r, V) of one stored time level at s: piecewise cubic on its knots, virtual extension beyond ℓ^j.

    Parameters
    ----------
    knots : ndarray, shape (nmax,)
        Break points (the first ``ext[10]`` are used), m.
    coef : ndarray, shape (nmax, 4, 6)
        Coefficients per interval (value = c0 u³ + c1 u² + c2 u + c3, u = s − knot).
    ext : ndarray, shape (N_EXT,)
        ℓ^j, r(ℓ^j), r'(ℓ^j), V(ℓ^j), knot count.
    out : ndarray, shape (6,)
        r (0:3) and V (3:6).
    """
    ell = ext[0]
    if s > ell:
        d = s - ell
        for j in range(3):
            out[j] = ext[1 + j] + d * ext[4 + j]
            out[3 + j] = ext[7 + j]
        return
    n = int(ext[10])
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if knots[mid] <= s:
            lo = mid
        else:
            hi = mid
    u = s - knots[lo]
    for j in range(6):
        out[j] = ((coef[lo, 0, j] * u + coef[lo, 1, j]) * u + coef[lo, 2, j]) * u + coef[lo, 3, j]


@numba.njit(cache=True)
def piece_eval_many(s: np.ndarray, knots: np.ndarray, coef: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """:func:`piece_eval` at many points; returns shape (m, 6)."""
    out = np.empty((s.shape[0], 6))
    for i in range(s.shape[0]):
        piece_eval(s[i], knots, coef, ext, out[i])
    return out


@numba.njit(cache=True)
def _history(s: float, hk: np.ndarray, hc: np.ndarray, he: np.ndarray, par: np.ndarray, work: np.ndarray,
             out: np.ndarray) -> None:
    """History parts h_v = w1 r^{i-1} + w2 r^{i-2} and h_a = w1 V^{i-1} + w2 V^{i-2} at s (out: 6)."""
    a = work[12:18]
    b = work[18:24]
    w1 = par[P_HW1]
    w2 = par[P_HW2]
    piece_eval(s, hk[0], hc[0], he[0], a)
    if w2 != 0.0:
        piece_eval(s, hk[1], hc[1], he[1], b)
        for j in range(6):
            out[j] = w1 * a[j] + w2 * b[j]
    else:
        for j in range(6):
            out[j] = w1 * a[j]


@numba.njit(cache=True)
def _load_and_inertia(
    s: float, r: np.ndarray, t: np.ndarray, eps: float, wet: int, par: np.ndarray, hk: np.ndarray,
    hc: np.ndarray, he: np.ndarray, dvec: np.ndarray, work: np.ndarray, out: np.ndarray,
) -> None:
    """out = μ a − f (3 values): inertia minus weight, buoyancy and drag at one point."""
    W = par[P_W_W] if wet == 1 else par[P_W_A]
    fx = 0.0
    fy = 0.0
    fz = -W
    ax = 0.0
    ay = 0.0
    az = 0.0
    if par[P_DYN] > 0.0:
        hist = work[0:6]
        _history(s, hk, hc, he, par, work, hist)
        cv = par[P_CV]
        ca = par[P_CA]
        vx = cv * r[0] + hist[0]
        vy = cv * r[1] + hist[1]
        vz = cv * r[2] + hist[2]
        ax = ca * vx + hist[3]
        ay = ca * vy + hist[4]
        az = ca * vz + hist[5]
    else:
        vx = 0.0
        vy = 0.0
        vz = 0.0
    # relative velocity: current in water, still air
    if wet == 1:
        rx = par[P_UX] - vx
        ry = par[P_UY] - vy
        rz = par[P_UZ] - vz
        rho = par[P_RHO_W]
    else:
        rx = -vx
        ry = -vy
        rz = -vz
        rho = par[P_RHO_A]
    if rho > 0.0 and (rx != 0.0 or ry != 0.0 or rz != 0.0):
        dens = np.empty(1)
        dens[0] = rho
        tt = np.empty((1, 3))
        vr = np.empty((1, 3))
        st = np.empty(1)
        st[0] = math.sqrt(1.0 + eps)
        for k in range(3):
            tt[0, k] = t[k]
        vr[0, 0] = rx
        vr[0, 1] = ry
        vr[0, 2] = rz
        if par[P_ANISO] > 0.0:
            nn = np.empty((1, 3))
            bb = np.empty((1, 3))
            nn[0, 0] = dvec[0]
            nn[0, 1] = dvec[1]
            nn[0, 2] = dvec[2]
            bb[0, 0] = t[1] * dvec[2] - t[2] * dvec[1]
            bb[0, 1] = t[2] * dvec[0] - t[0] * dvec[2]
            bb[0, 2] = t[0] * dvec[1] - t[1] * dvec[0]
            fd = drag_kernel_material(dens, par[P_D], par[P_CN], par[P_CB], par[P_CTL], tt, nn, bb, vr, st,
                                      par[P_COMPWISE] > 0.0)
        else:
            fd = drag_kernel(dens, par[P_D], par[P_CN], par[P_CTL], tt, vr, st)
        fx += fd[0, 0]
        fy += fd[0, 1]
        fz += fd[0, 2]
    mu_n = par[P_MUN_W] if wet == 1 else par[P_MUN_A]
    if par[P_INERTIA] > 0.0 and par[P_DYN] > 0.0:
        at = ax * t[0] + ay * t[1] + az * t[2]
        mt = par[P_M]
        out[0] = mt * at * t[0] + mu_n * (ax - at * t[0]) - fx
        out[1] = mt * at * t[1] + mu_n * (ay - at * t[1]) - fy
        out[2] = mt * at * t[2] + mu_n * (az - at * t[2]) - fz
    else:
        out[0] = -fx
        out[1] = -fy
        out[2] = -fz


@numba.njit(cache=True)
def rhs(s: float, y: np.ndarray, wet: int, flex: int, par: np.ndarray, hk: np.ndarray, hc: np.ndarray,
        he: np.ndarray, work: np.ndarray, dy: np.ndarray) -> None:
    """dy/ds of the rod (15) or flexible (6) state at s in medium ``wet`` (1 water, 0 air)."""
    tmp = work[6:9]
    if flex == 1:
        Fx, Fy, Fz = y[3], y[4], y[5]
        T = math.sqrt(Fx * Fx + Fy * Fy + Fz * Fz)
        t = work[9:12]
        t[0] = Fx / T
        t[1] = Fy / T
        t[2] = Fz / T
        eps = T / par[P_EA]
        dy[0] = (1.0 + eps) * t[0]
        dy[1] = (1.0 + eps) * t[1]
        dy[2] = (1.0 + eps) * t[2]
        _load_and_inertia(s, y[0:3], t, eps, wet, par, hk, hc, he, t, work, tmp)
        dy[3] = tmp[0]
        dy[4] = tmp[1]
        dy[5] = tmp[2]
        return
    tx, ty, tz = y[3], y[4], y[5]
    Fx, Fy, Fz = y[6], y[7], y[8]
    Mx, My, Mz = y[9], y[10], y[11]
    eps = (Fx * tx + Fy * ty + Fz * tz) / par[P_EA]
    EI = par[P_EI]
    GJ = par[P_GJ]
    mt = Mx * tx + My * ty + Mz * tz
    # bending curvature vector κ = M⊥/EI (the tangential part does not turn t)
    kx = (Mx - mt * tx) / EI
    ky = (My - mt * ty) / EI
    kz = (Mz - mt * tz) / EI
    dy[0] = (1.0 + eps) * tx
    dy[1] = (1.0 + eps) * ty
    dy[2] = (1.0 + eps) * tz
    dy[3] = ky * tz - kz * ty
    dy[4] = kz * tx - kx * tz
    dy[5] = kx * ty - ky * tx
    _load_and_inertia(s, y[0:3], y[3:6], eps, wet, par, hk, hc, he, y[12:15], work, tmp)
    dy[6] = tmp[0]
    dy[7] = tmp[1]
    dy[8] = tmp[2]
    dy[9] = -(1.0 + eps) * (ty * Fz - tz * Fy)
    dy[10] = -(1.0 + eps) * (tz * Fx - tx * Fz)
    dy[11] = -(1.0 + eps) * (tx * Fy - ty * Fx)
    om = mt / GJ if GJ > 0.0 else 0.0
    ox = kx + om * tx
    oy = ky + om * ty
    oz = kz + om * tz
    dx, dd, dz = y[12], y[13], y[14]
    dy[12] = oy * dz - oz * dd
    dy[13] = oz * dx - ox * dz
    dy[14] = ox * dd - oy * dx


@numba.njit(cache=True)
def rk4_step(s: float, y: np.ndarray, hs: float, wet: int, flex: int, par: np.ndarray, hk: np.ndarray,
             hc: np.ndarray, he: np.ndarray, work: np.ndarray, k: np.ndarray, out: np.ndarray) -> None:
    """One classical RK4 step of length hs from (s, y) into ``out``; k is (5, ny) scratch."""
    ny = y.shape[0]
    k1 = k[0]
    k2 = k[1]
    k3 = k[2]
    k4 = k[3]
    yt = k[4]
    rhs(s, y, wet, flex, par, hk, hc, he, work, k1)
    for j in range(ny):
        yt[j] = y[j] + 0.5 * hs * k1[j]
    rhs(s + 0.5 * hs, yt, wet, flex, par, hk, hc, he, work, k2)
    for j in range(ny):
        yt[j] = y[j] + 0.5 * hs * k2[j]
    rhs(s + 0.5 * hs, yt, wet, flex, par, hk, hc, he, work, k3)
    for j in range(ny):
        yt[j] = y[j] + hs * k3[j]
    rhs(s + hs, yt, wet, flex, par, hk, hc, he, work, k4)
    for j in range(ny):
        out[j] = y[j] + hs / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit(cache=True)
def integrate(y0: np.ndarray, i0: int, i1: int, h: float, flex: int, par: np.ndarray, hk: np.ndarray,
              hc: np.ndarray, he: np.ndarray, brk: np.ndarray, rec: np.ndarray, record: int,
              cross: np.ndarray, xrec: np.ndarray) -> np.ndarray:
    """Integrate from grid node i0 to node i1 (s = i h) with the sharp waterline switch.

    Parameters
    ----------
    y0 : ndarray, shape (ny,)
        State at s = i0 h.
    rec : ndarray, shape (n_nodes, ny)
        Filled at the nodes i0..i1 when ``record`` is 1.
    hk, hc, he : ndarray, shapes (2, nmax), (2, nmax, 4, 6), (2, N_EXT)
        The two stored time levels (see :func:`piece_eval`); used when par[P_DYN] > 0.
    brk : ndarray, shape (nb,)
        Arc lengths where the history has a kink (its waterline crossings): RK4 steps are split
        there so that the right-hand side is smooth inside every step.
    cross : ndarray, shape (4,)
        Output: [number of crossings, s of the first, t_z (rod) or F_z/|F| (flexible) there, 0].
    xrec : ndarray, shape (m, 1 + ny)
        Output: s and the state at each crossing (the first m), when ``record`` is 1.

    Returns
    -------
    ndarray, shape (ny,)
        State at s = i1 h (NaN-filled on a non-finite state).
    """
    ny = y0.shape[0]
    y = y0.copy()
    ynew = np.empty(ny)
    ytry = np.empty(ny)
    k = np.empty((5, ny))
    work = np.empty(24)
    cross[0] = 0.0
    cross[1] = np.nan
    cross[2] = np.nan
    cross[3] = 0.0
    z = y[2]
    if z < 0.0:
        wet = 1
    elif z > 0.0:
        wet = 0
    else:
        rhs(i0 * h, y, 1, flex, par, hk, hc, he, work, ynew)
        wet = 1 if ynew[2] < 0.0 else 0
    if record == 1:
        for j in range(ny):
            rec[i0, j] = y[j]
    for i in range(i0, i1):
        s = i * h
        s_end = (i + 1) * h
        while True:
            # split the step at the kinks of the stored history (earlier waterline crossings)
            target = s_end
            for bi in range(brk.shape[0]):
                bk = brk[bi]
                if s + 1e-9 * h < bk < target - 1e-9 * h:
                    target = bk
            rem = target - s
            for _guard in range(8):
                rk4_step(s, y, rem, wet, flex, par, hk, hc, he, work, k, ynew)
                zn = ynew[2]
                crossed = (wet == 1 and zn > 0.0) or (wet == 0 and zn < 0.0)
                if not crossed:
                    break
                # locate the crossing: z(step of length x) = 0, x in (0, rem); Illinois regula falsi
                a = 0.0
                fa = y[2]
                b = rem
                fb = zn
                side = 0
                x = rem
                for _it in range(60):
                    if fb == fa:
                        break
                    x = b - fb * (b - a) / (fb - fa)
                    rk4_step(s, y, x, wet, flex, par, hk, hc, he, work, k, ytry)
                    fx = ytry[2]
                    if abs(fx) < 1e-14 or abs(b - a) < 1e-15 * h:
                        break
                    if (fx > 0.0) == (fb > 0.0):
                        b = x
                        fb = fx
                        if side == -1:
                            fa *= 0.5
                        side = -1
                    else:
                        a = x
                        fa = fx
                        if side == 1:
                            fb *= 0.5
                        side = 1
                rk4_step(s, y, x, wet, flex, par, hk, hc, he, work, k, ytry)
                ytry[2] = 0.0
                nc = int(cross[0])
                if record == 1 and nc < xrec.shape[0]:
                    xrec[nc, 0] = s + x
                    for j in range(ny):
                        xrec[nc, 1 + j] = ytry[j]
                if cross[0] == 0.0:
                    cross[1] = s + x
                    if flex == 1:
                        T = math.sqrt(ytry[3] ** 2 + ytry[4] ** 2 + ytry[5] ** 2)
                        cross[2] = ytry[5] / T
                    else:
                        cross[2] = ytry[5]
                cross[0] += 1.0
                for j in range(ny):
                    y[j] = ytry[j]
                s += x
                rem -= x
                wet = 1 - wet
                if rem <= 1e-15 * h:
                    for j in range(ny):
                        ynew[j] = y[j]
                    break
            for j in range(ny):
                y[j] = ynew[j]
            if not np.isfinite(y[2]):
                y[:] = np.nan
                return y
            s = target
            if target >= s_end:
                break
        if record == 1:
            for j in range(ny):
                rec[i + 1, j] = y[j]
    return y
