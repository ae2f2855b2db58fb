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
and the added mass come from :func:`tetherlab.loads.point_load`, with the cable and medium
passed in as the :class:`~tetherlab.loads.LoadParams` record ``lp``; ``par`` holds only the
numerical parameters of the step (the ``P_*`` slots). The medium switches sharply at
z = 0: the RK4 step that crosses the surface is split at the crossing, located by a
root-find on the step length.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tetherlab.loads import LoadParams, current_at, point_load
from tetherlab.vehicle import BodyParams, bdf_step

# indices into the numerical parameter vector ``par`` (cable and medium travel in LoadParams)
#: P_CV, P_BDF_A: BDF coefficients c_v, c_a of V = c_v r + h_v and a = c_a V + h_a, 1/s
#: P_DYN: 1 in a time step, 0 in the static solve; P_INERTIA: 0 drops μ a (quasi-steady)
#: P_HW1, P_HW2: history weights w1, w2 of the two stored levels, 1/s; P_TIME: t, s (current)
P_CV, P_BDF_A, P_DYN, P_INERTIA, P_HW1, P_HW2, P_TIME = range(7)
N_PAR = 7
#: layout of one history record's ``ext`` row: ℓ^j, r(ℓ^j) (3), r'(ℓ^j) (3), V(ℓ^j) (3), knot count
N_EXT = 11
#: the RK4 stage rows of a history-table step (start, middle, end), read as array items so
#: that numba sees integers, not literals
STAGES = np.array([0, 1, 2], dtype=np.int64)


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


@numba.njit(cache=True, inline="always")
def _load_and_inertia(
    r: tuple[float, float, float], t: tuple[float, float, float], eps: float, wet: int, lp: LoadParams,
    q: tuple[float, float, float, float, float], h: tuple[float, float, float, float, float, float],
    n: tuple[float, float, float],
) -> tuple[float, float, float]:
    """μ a − f (3 values): inertia minus the external load at one point (r, unit t, normal n).

    Tuples of floats only (no arrays, so the call costs no reference counting, and few
    arguments, which keeps numba's compile time down): ``q`` = the ``par`` slots (P_DYN,
    P_INERTIA, P_CV, P_BDF_A, P_TIME), ``h`` the history (h_v, h_a) at the point
    (:func:`_history_at`).

    f and the normal added mass come from :func:`tetherlab.loads.point_load` with the wet
    fraction 1.0 (water, ``wet`` = 1) or 0.0 (air): M1 switches the medium sharply at z = 0.
    μ a = m (a·t) t + (m + C_a ρ A)(a − (a·t) t) with V = c_v r + h_v, a = c_a V + h_a.
    """
    rx, ry, rz = r
    tx, ty, tz = t
    dyn, inertia, cv, ca, time = q
    if dyn > 0.0:
        vx = cv * rx + h[0]
        vy = cv * ry + h[1]
        vz = cv * rz + h[2]
        ax = ca * vx + h[3]
        ay = ca * vy + h[4]
        az = ca * vz + h[5]
    else:
        vx = 0.0
        vy = 0.0
        vz = 0.0
        ax = 0.0
        ay = 0.0
        az = 0.0
    ux, uy, uz = current_at(lp, time)
    fx, fy, fz, added = point_load(lp, ux, uy, uz, 1.0 if wet == 1 else 0.0, tx, ty, tz, vx, vy, vz,
                                   math.sqrt(1.0 + eps), n[0], n[1], n[2])
    if inertia > 0.0 and dyn > 0.0:
        at = ax * tx + ay * ty + az * tz
        mt = lp.mass_per_length
        mu_n = mt + added
        return (mt * at * tx + mu_n * (ax - at * tx) - fx, mt * at * ty + mu_n * (ay - at * ty) - fy,
                mt * at * tz + mu_n * (az - at * tz) - fz)
    return -fx, -fy, -fz


@numba.njit(cache=True, inline="always")
def _par_slots(par: np.ndarray) -> tuple[float, float, float, float, float]:
    """(P_DYN, P_INERTIA, P_CV, P_BDF_A, P_TIME) of ``par``."""
    return par[P_DYN], par[P_INERTIA], par[P_CV], par[P_BDF_A], par[P_TIME]


@numba.njit(cache=True, inline="always")
def _history_at(s: float, par: np.ndarray, hk: np.ndarray, hc: np.ndarray, he: np.ndarray, work: np.ndarray,
                htab: np.ndarray, it: int, st: int) -> tuple[float, float, float, float, float, float]:
    """(h_v, h_a) at s: ``htab[it, st]`` when tabulated (shape (n_steps, 3, 6)), else evaluated
    (``htab`` of shape (1, 3, 0)); zeros in the static solve."""
    if par[P_DYN] <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if htab.shape[2] == 6:
        return htab[it, st, 0], htab[it, st, 1], htab[it, st, 2], htab[it, st, 3], htab[it, st, 4], htab[it, st, 5]
    _history(s, hk, hc, he, par, work, work[0:6])
    return work[0], work[1], work[2], work[3], work[4], work[5]


@numba.njit(cache=True)
def rhs(s: float, y: np.ndarray, wet: int, flex: int | None, lp: LoadParams, par: np.ndarray, hk: np.ndarray,
        hc: np.ndarray, he: np.ndarray, work: np.ndarray, dy: np.ndarray, htab: np.ndarray, it: int,
        st: int) -> None:
    """dy/ds of the rod (15) or flexible (6) state at s in medium ``wet`` (1 water, 0 air).

    ``htab, it, st``: the tabulated history at s (see :func:`_load_and_inertia`). ``flex``: 1 in
    the flexible limit, None for a rod (numba then prunes the flexible branch before typing).
    """
    if flex is not None:
        Fx, Fy, Fz = y[3], y[4], y[5]
        T = math.sqrt(Fx * Fx + Fy * Fy + Fz * Fz)
        tx = Fx / T
        ty = Fy / T
        tz = Fz / T
        eps = T / lp.axial_stiffness
        dy[0] = (1.0 + eps) * tx
        dy[1] = (1.0 + eps) * ty
        dy[2] = (1.0 + eps) * tz
        o0, o1, o2 = _load_and_inertia((y[0], y[1], y[2]), (tx, ty, tz), eps, wet, lp, _par_slots(par),
                                       _history_at(s, par, hk, hc, he, work, htab, it, st), (tx, ty, tz))
        dy[3] = o0
        dy[4] = o1
        dy[5] = o2
        return
    tx, ty, tz = y[3], y[4], y[5]
    Fx, Fy, Fz = y[6], y[7], y[8]
    Mx, My, Mz = y[9], y[10], y[11]
    eps = (Fx * tx + Fy * ty + Fz * tz) / lp.axial_stiffness
    EI = lp.bending_stiffness
    GJ = lp.torsional_stiffness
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
    o0, o1, o2 = _load_and_inertia((y[0], y[1], y[2]), (tx, ty, tz), eps, wet, lp, _par_slots(par),
                                   _history_at(s, par, hk, hc, he, work, htab, it, st), (y[12], y[13], y[14]))
    dy[6] = o0
    dy[7] = o1
    dy[8] = o2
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
def rk4_step(s: float, y: np.ndarray, hs: float, wet: int, flex: int | None, lp: LoadParams, par: np.ndarray,
             hk: np.ndarray, hc: np.ndarray, he: np.ndarray, work: np.ndarray, k: np.ndarray,
             out: np.ndarray, htab: np.ndarray, it: int) -> None:
    """One classical RK4 step of length hs from (s, y) into ``out``; k is (5, ny) scratch.

    ``htab[it]`` holds the history at s, s + hs/2 and s + hs (shape (m, 3, 6), from
    :func:`history_table`), or ``htab`` is an empty (1, 3, 0) array and the history is
    evaluated at each stage.
    """
    ny = y.shape[0]
    k1 = k[0]
    k2 = k[1]
    k3 = k[2]
    k4 = k[3]
    yt = k[4]
    # stage indices as variables, not literals: a literal argument makes numba compile one
    # specialisation of rhs per value (three times the compile time)
    st0, st1, st2 = STAGES[0], STAGES[1], STAGES[2]
    rhs(s, y, wet, flex, lp, par, hk, hc, he, work, k1, htab, it, st0)
    for j in range(ny):
        yt[j] = y[j] + 0.5 * hs * k1[j]
    rhs(s + 0.5 * hs, yt, wet, flex, lp, par, hk, hc, he, work, k2, htab, it, st1)
    for j in range(ny):
        yt[j] = y[j] + 0.5 * hs * k2[j]
    rhs(s + 0.5 * hs, yt, wet, flex, lp, par, hk, hc, he, work, k3, htab, it, st1)
    for j in range(ny):
        yt[j] = y[j] + hs * k3[j]
    rhs(s + hs, yt, wet, flex, lp, par, hk, hc, he, work, k4, htab, it, st2)
    for j in range(ny):
        out[j] = y[j] + hs / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit(cache=True)
def free_tip_tangent(s: float, y: np.ndarray, lp: LoadParams, par: np.ndarray, hk: np.ndarray, hc: np.ndarray,
                     he: np.ndarray, work: np.ndarray) -> bool:
    """Flexible limit at a free end (F = 0): set F to a vanishing force along the tip tangent.

    With F(0) = 0 the tangent t = F/|F| is undefined at the tip itself; the series
    F(s) = s g(t₀) + O(s²), g = μ a − f, fixes it by t₀ = g(t₀)/|g(t₀)| (the tension grows
    along the tangent). Solved by fixed-point iteration from t₀ = e_z; y[3:6] is set to
    1e-30 t₀ N, so that the right-hand side reads t₀ and the solution is unchanged.

    Returns
    -------
    bool
        False when the iteration did not converge (y is then NaN-filled).
    """
    wet = 1 if y[2] < 0.0 else 0
    t = np.zeros(3)
    t[2] = 1.0
    g = np.empty(3)
    notab = np.empty((1, 3, 0))
    for _it in range(500):
        g[0], g[1], g[2] = _load_and_inertia((y[0], y[1], y[2]), (t[0], t[1], t[2]), 0.0, wet, lp, _par_slots(par),
                                             _history_at(s, par, hk, hc, he, work, notab, STAGES[0], STAGES[0]), (t[0], t[1], t[2]))
        n = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        if not n > 0.0:
            break
        d = 0.0
        for j in range(3):
            d = max(d, abs(g[j] / n - t[j]))
            t[j] = g[j] / n
        if d < 1e-15:
            for j in range(3):
                y[3 + j] = 1e-30 * t[j]
            return True
    y[:] = np.nan
    return False


@numba.njit(cache=True, inline="always")
def _start_medium(s: float, y: np.ndarray, flex: int | None, lp: LoadParams, par: np.ndarray, hk: np.ndarray,
                  hc: np.ndarray, he: np.ndarray, work: np.ndarray, scratch: np.ndarray) -> int:
    """Medium at the start of an integration (1 water, 0 air); on z = 0 the side the cable heads to."""
    z = y[2]
    if z < 0.0:
        return 1
    if z > 0.0:
        return 0
    rhs(s, y, STAGES[1], flex, lp, par, hk, hc, he, work, scratch, np.empty((1, 3, 0)), STAGES[0], STAGES[0])
    return 1 if scratch[2] < 0.0 else 0


@numba.njit(cache=True, inline="always")
def _surface_step(s: float, y: np.ndarray, rem: float, h: float, wet: int, flex: int | None, lp: LoadParams,
                  par: np.ndarray, hk: np.ndarray, hc: np.ndarray, he: np.ndarray, work: np.ndarray,
                  k: np.ndarray, zn: float, ytry: np.ndarray, notab: np.ndarray) -> float:
    """Length x ∈ (0, rem) of the RK4 step from (s, y) that ends on z = 0; ytry holds its end state.

    Illinois regula falsi on z(x), started from z(0) = y[2] and z(rem) = zn (opposite signs).
    """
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
        rk4_step(s, y, x, wet, flex, lp, par, hk, hc, he, work, k, ytry, notab, STAGES[0])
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
    rk4_step(s, y, x, wet, flex, lp, par, hk, hc, he, work, k, ytry, notab, STAGES[0])
    ytry[2] = 0.0
    return x


@numba.njit(cache=True, inline="always")
def _record_crossing(sc: float, y: np.ndarray, flex: int | None, record: int, cross: np.ndarray, xrec: np.ndarray) -> None:
    """Count a waterline crossing at s = sc with state y (and store it when ``record`` is 1)."""
    ny = y.shape[0]
    nc = int(cross[0])
    if record == 1 and nc < xrec.shape[0]:
        xrec[nc, 0] = sc
        for j in range(ny):
            xrec[nc, 1 + j] = y[j]
    if cross[0] == 0.0:
        cross[1] = sc
        if flex is not None:
            T = math.sqrt(y[3] ** 2 + y[4] ** 2 + y[5] ** 2)
            cross[2] = y[5] / T
        else:
            cross[2] = y[5]
    cross[0] += 1.0


@numba.njit(cache=True)
def integrate(y0: np.ndarray, i0: int, i1: int, h: float, flex: int | None, lp: LoadParams, par: np.ndarray,
              hk: np.ndarray, hc: np.ndarray, he: np.ndarray, brk: np.ndarray, rec: np.ndarray, record: int,
              cross: np.ndarray, xrec: np.ndarray, htab: np.ndarray) -> np.ndarray:
    """Integrate from grid node i0 to node i1 (s = i h) with the sharp waterline switch.

    Parameters
    ----------
    y0 : ndarray, shape (ny,)
        State at s = i0 h. In the flexible limit a free end (F = 0) must first be given its
        tip tangent by :func:`free_tip_tangent` (the caller does it, so that the rarely used
        series start is not compiled into this kernel).
    flex : 1 or None
        1 in the flexible limit (state r, F), None for a rod: the rod's run then compiles no
        flexible branch (numba prunes ``flex is not None`` before typing).
    lp : LoadParams
        Cable and medium (:mod:`tetherlab.loads`).
    par : ndarray, shape (N_PAR,)
        Numerical parameters (BDF coefficients, time; the ``P_*`` slots).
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
    htab : ndarray, shape (n_steps, 3, 6) or (1, 3, 0)
        The history at the stages of every whole grid step (:func:`history_table`), or an
        empty table (evaluated at each stage). Split steps always evaluate it.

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
    notab = np.empty((1, 3, 0))
    tabbed = htab.shape[2] == 6
    cross[0] = 0.0
    cross[1] = np.nan
    cross[2] = np.nan
    cross[3] = 0.0
    wet = _start_medium(i0 * h, y, flex, lp, par, hk, hc, he, work, ynew)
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
            whole = tabbed and target >= s_end and s == i * h
            for _guard in range(8):
                if whole:
                    rk4_step(s, y, rem, wet, flex, lp, par, hk, hc, he, work, k, ynew, htab, i)
                    whole = False
                else:
                    rk4_step(s, y, rem, wet, flex, lp, par, hk, hc, he, work, k, ynew, notab, STAGES[0])
                zn = ynew[2]
                crossed = (wet == 1 and zn > 0.0) or (wet == 0 and zn < 0.0)
                if not crossed:
                    break
                x = _surface_step(s, y, rem, h, wet, flex, lp, par, hk, hc, he, work, k, zn, ytry, notab)
                _record_crossing(s + x, ytry, flex, record, cross, xrec)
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


@numba.njit(cache=True, inline="always")
def _piece_add(s: float, knots: np.ndarray, coef: np.ndarray, ext: np.ndarray, w: float, out: np.ndarray,
               i: int, st: int) -> None:
    """out[i, st] += w · (r, V) of one stored level at s (as :func:`piece_eval`, without array views)."""
    ell = ext[0]
    if s > ell:
        d = s - ell
        for j in range(3):
            out[i, st, j] += w * (ext[1 + j] + d * ext[4 + j])
            out[i, st, 3 + j] += w * ext[7 + j]
        return
    lo = 0
    hi = int(ext[10]) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if knots[mid] <= s:
            lo = mid
        else:
            hi = mid
    u = s - knots[lo]
    for j in range(6):
        out[i, st, j] += w * (((coef[lo, 0, j] * u + coef[lo, 1, j]) * u + coef[lo, 2, j]) * u + coef[lo, 3, j])


@numba.njit(cache=True)
def history_table(n_steps: int, h: float, par: np.ndarray, hk: np.ndarray, hc: np.ndarray, he: np.ndarray,
                  brk: np.ndarray) -> np.ndarray:
    """The history (h_v, h_a) at the three RK4 stage points of every whole grid step.

    The stage points are computed as :func:`integrate` computes them (s = i h, s + rem/2,
    s + rem with rem = (i + 1) h − i h) and the weighting as in :func:`_history`
    (w1 a + w2 b, or w1 a alone), so the tabulated values are the ones the stages would
    evaluate, bit for bit; one table serves every shot of a time step.

    Returns
    -------
    ndarray, shape (n_steps, 3, 6)
        Rows of steps split by a history kink (``brk``) are never read.
    """
    out = np.zeros((n_steps, 3, 6))
    w1 = par[P_HW1]
    w2 = par[P_HW2]
    k0, c0, e0 = hk[0], hc[0], he[0]
    k1, c1, e1 = hk[1], hc[1], he[1]
    for i in range(n_steps):
        s = i * h
        rem = (i + 1) * h - s
        for st in range(3):
            sv = s if st == 0 else (s + 0.5 * rem if st == 1 else s + rem)
            _piece_add(sv, k0, c0, e0, w1, out, i, st)
            if w2 != 0.0:
                _piece_add(sv, k1, c1, e1, w2, out, i, st)
    return out


# ---------------------------------------------------------------------------------------
# boundary conditions (compiled: they run once per shot)
# ---------------------------------------------------------------------------------------

#: layout of the boundary record ``bc`` (float64): lower end kind (0 pinned, 1 clamped, 2 free),
#: winch bending (0 clamped, 1 pinned), winch torsion (0 fixed, 1 swivel), flexible (0/1),
#: r_lower (3), r_upper (3), t_lower_ref (3), the lower basis e1, e2 (3 + 3), the winch basis
#: e1, e2 (3 + 3), γ_v, EI, GJ, ℓ, tol_position, tol_angle, number of unknowns at s = 0, and
#: 1.0 when the lower material normal is the reference frame's turned onto t (a near-vertical
#: reference tangent, see :func:`lower_state`)
(BC_LOWER, BC_UPPER_BEND, BC_UPPER_TORS, BC_FLEX, BC_R_LOWER, BC_R_UPPER, BC_T_REF, BC_EL1, BC_EL2, BC_EU1,
 BC_EU2) = (0, 1, 2, 3, 4, 7, 10, 13, 16, 19, 22)
BC_TWIST, BC_EI, BC_GJ, BC_LENGTH, BC_TOL_POS, BC_TOL_ANG, BC_NPAR = range(25, 32)
BC_D_PROJECT = 32
N_BC = 33
#: |t_ref × ẑ| below this: the lower material normal is projected from the reference frame
#: (the geometric frame of a near-vertical tangent turns by up to π for a tiny tilt)
VERTICAL_REF = 1e-6
LOWER_CODES = {"pinned": 0, "clamped": 1, "free": 2}


@numba.njit(cache=True, inline="always")
def _norm3(x: float, y: float, z: float) -> float:
    """|v| summed as numpy sums three squares ((x² + y²) + z²)."""
    return math.sqrt(x * x + y * y + z * z)


@numba.njit(cache=True)
def geometric_frame_1(tx: float, ty: float, tz: float) -> tuple[float, float, float, float, float, float]:
    """Zero-twist (n0, b0) of one tangent, as :func:`tetherlab.frames.geometric_frame` computes it.

    b0 = t × ẑ/|t × ẑ| (the x axis made orthogonal to t for a vertical tangent), n0 = b0 × t,
    with t normalised first.

    Returns
    -------
    n0x, n0y, n0z, b0x, b0y, b0z : float
    """
    nt = _norm3(tx, ty, tz)
    tx, ty, tz = tx / nt, ty / nt, tz / nt
    bx, by, bz = ty * 1.0 - tz * 0.0, tz * 0.0 - tx * 1.0, tx * 0.0 - ty * 0.0
    if _norm3(bx, by, bz) < 1e-12:
        dt = 1.0 * tx + 0.0 * ty + 0.0 * tz
        bx, by, bz = 1.0 - dt * tx, 0.0 - dt * ty, 0.0 - dt * tz
    nb = _norm3(bx, by, bz)
    bx, by, bz = bx / nb, by / nb, bz / nb
    return by * tz - bz * ty, bz * tx - bx * tz, bx * ty - by * tx, bx, by, bz


@numba.njit(cache=True)
def _tangent_lower(bc: np.ndarray, a: float, b: float) -> tuple[float, float, float]:
    """unit(t_ref + a e1 + b e2) at the lower end."""
    x = bc[BC_T_REF] + a * bc[BC_EL1] + b * bc[BC_EL2]
    y = bc[BC_T_REF + 1] + a * bc[BC_EL1 + 1] + b * bc[BC_EL2 + 1]
    z = bc[BC_T_REF + 2] + a * bc[BC_EL1 + 2] + b * bc[BC_EL2 + 2]
    n = _norm3(x, y, z)
    return x / n, y / n, z / n


@numba.njit(cache=True)
def lower_state(bc: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """The state at s = 0 (``out``, shape (ny,)) from the unknowns p (see :class:`.NodeProblem`).

    Pinned: p = (F, M_t, a, b), t = unit(t_ref + a e1 + b e2), M = M_t t; clamped: p = (F, M),
    t = t_ref; both with d = cos γ_v n0 + sin γ_v b0 of t, or, when t_ref is within
    :data:`VERTICAL_REF` of vertical (``bc[BC_D_PROJECT]``), of t_ref made orthogonal to t.
    Free rod: p = (r, a, b), F = M = 0 and d the first perpendicular of t. Flexible: p = F (r = r_lower), or p = r with F = 0 (free).
    """
    lower = int(bc[BC_LOWER])
    if bc[BC_FLEX] > 0.0:
        for j in range(3):
            if lower == 2:
                out[j] = p[j]
                out[3 + j] = 0.0
            else:
                out[j] = bc[BC_R_LOWER + j]
                out[3 + j] = p[j]
        return
    for j in range(15):
        out[j] = 0.0
    if lower == 2:
        tx, ty, tz = _tangent_lower(bc, p[3], p[4])
        ax, ay = (1.0, 0.0) if abs(tx) < 0.9 else (0.0, 1.0)
        at = ax * tx + ay * ty
        ex, ey, ez = ax - at * tx, ay - at * ty, 0.0 - at * tz
        ne = _norm3(ex, ey, ez)
        for j in range(3):
            out[j] = p[j]
        out[3], out[4], out[5] = tx, ty, tz
        out[12], out[13], out[14] = ex / ne, ey / ne, ez / ne
        return
    if lower == 0:
        tx, ty, tz = _tangent_lower(bc, p[4], p[5])
        out[9], out[10], out[11] = p[3] * tx, p[3] * ty, p[3] * tz
    else:
        tx, ty, tz = bc[BC_T_REF], bc[BC_T_REF + 1], bc[BC_T_REF + 2]
        out[9], out[10], out[11] = p[3], p[4], p[5]
    c = math.cos(bc[BC_TWIST])
    sn = math.sin(bc[BC_TWIST])
    for j in range(3):
        out[j] = bc[BC_R_LOWER + j]
        out[6 + j] = p[j]
    out[3], out[4], out[5] = tx, ty, tz
    if bc[BC_D_PROJECT] > 0.0:
        # near-vertical reference: d = the reference frame's normal at γ_v made orthogonal to t
        # (continuous in t; the geometric frame flips with the sign of a 1e-12 tilt)
        n0x, n0y, n0z, b0x, b0y, b0z = geometric_frame_1(bc[BC_T_REF], bc[BC_T_REF + 1], bc[BC_T_REF + 2])
        dx, dy, dz = c * n0x + sn * b0x, c * n0y + sn * b0y, c * n0z + sn * b0z
        dt = dx * tx + dy * ty + dz * tz
        dx, dy, dz = dx - dt * tx, dy - dt * ty, dz - dt * tz
        nd = _norm3(dx, dy, dz)
        out[12], out[13], out[14] = dx / nd, dy / nd, dz / nd
        return
    n0x, n0y, n0z, b0x, b0y, b0z = geometric_frame_1(tx, ty, tz)
    out[12], out[13], out[14] = c * n0x + sn * b0x, c * n0y + sn * b0y, c * n0z + sn * b0z


@numba.njit(cache=True)
def end_residual(bc: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """Winch-end residuals divided by their tolerances into ``out`` (shape (n_unknowns,)).

    Position r(ℓ) − r_w; then (rod) the tangent's components on the winch basis (clamped)
    or M⊥·ℓ/EI on it (pinned); then (6 unknowns) the twist γ(ℓ) (fixed) or M_t ℓ/GJ (swivel).
    """
    tp = bc[BC_TOL_POS]
    for j in range(3):
        out[j] = (y[j] - bc[BC_R_UPPER + j]) / tp
    if bc[BC_FLEX] > 0.0:
        return
    nt = math.sqrt(y[3] * y[3] + y[4] * y[4] + y[5] * y[5])
    tx, ty, tz = y[3] / nt, y[4] / nt, y[5] / nt
    ta = bc[BC_TOL_ANG]
    ell = bc[BC_LENGTH]
    e1 = bc[BC_EU1:BC_EU1 + 3]
    e2 = bc[BC_EU2:BC_EU2 + 3]
    mt = y[9] * tx + y[10] * ty + y[11] * tz
    if int(bc[BC_UPPER_BEND]) == 0:
        out[3] = (tx * e1[0] + ty * e1[1] + tz * e1[2]) / ta
        out[4] = (tx * e2[0] + ty * e2[1] + tz * e2[2]) / ta
    else:
        mx, my, mz = y[9] - mt * tx, y[10] - mt * ty, y[11] - mt * tz
        out[3] = (mx * e1[0] + my * e1[1] + mz * e1[2]) * ell / bc[BC_EI] / ta
        out[4] = (mx * e2[0] + my * e2[1] + mz * e2[2]) * ell / bc[BC_EI] / ta
    if int(bc[BC_NPAR]) == 6:
        if int(bc[BC_UPPER_TORS]) == 0:
            n0x, n0y, n0z, b0x, b0y, b0z = geometric_frame_1(tx, ty, tz)
            tors = math.atan2(y[12] * b0x + y[13] * b0y + y[14] * b0z, y[12] * n0x + y[13] * n0y + y[14] * n0z)
        else:
            tors = mt * ell / max(bc[BC_GJ], 1e-300)
        out[5] = tors / ta


# ---------------------------------------------------------------------------------------
# a rigid-body lower end (docs/vehicle.md §M1; here, not in body, so that its numba
# cache follows lower_state's source)
# ---------------------------------------------------------------------------------------

#: Newton tolerance of the body's BDF solve, relative to 1 + |r| (m): far below the FD
#: Jacobian's perturbation of r(0) (fd_step·|F| · Δt²/(α₀² M) ≈ 1e-11 m on case A), and the
#: solve converges quadratically, so the last iterate is exact to round-off
BODY_TOL = 1e-13
BODY_MAX_ITER = 40


@numba.njit(cache=True)
def lower_state_body(bc: np.ndarray, p: np.ndarray, b: BodyParams, lp: LoadParams, t: float, dt: float,
                     alpha: np.ndarray, r_hist: np.ndarray, v_hist: np.ndarray, thrust: np.ndarray,
                     out: np.ndarray, rv: np.ndarray) -> int:
    """The state at s = 0 of a body lower end from the unknowns p (``out``, shape (ny,)).

    As :func:`lower_state` for a pinned or clamped vehicle, with r(0) the
    body's new position given the tether force F(0) from p.

    Parameters
    ----------
    bc : ndarray, shape (N_BC,)
        Boundary record (:attr:`.NodeProblem.bc`; its r_lower is overwritten here in ``out``).
    p : ndarray, shape (n_unknowns,)
        Unknowns at s = 0; F(0) = p[0:3] (N, global) for the rod and the flexible state.
    b : BodyParams
    lp : LoadParams
    t, dt : float
        New time and step, s.
    alpha : ndarray, shape (3,)
        BDF weights (1, −1, 0) or (3/2, −2, 1/2).
    r_hist, v_hist : ndarray, shape (2, 3)
        Body position (m) and velocity (m/s) at t_n (row 0) and t_{n−1} (row 1).
    thrust : ndarray, shape (3,)
        Held thrust, N, world.
    out : ndarray, shape (ny,)
        The state at s = 0 (NaN-filled when the body solve fails).
    rv : ndarray, shape (6,)
        Output: the body's r (0:3), m, and v (3:6), m/s.

    Returns
    -------
    int
        Newton iterations of the body solve, or −1.
    """
    lower_state(bc, p, out)
    j0 = 3 if bc[BC_FLEX] > 0.0 else 6
    F = np.empty(3)
    for j in range(3):
        F[j] = out[j0 + j]
    r = np.empty(3)
    v = np.empty(3)
    it = bdf_step(b, lp, t, dt, alpha, r_hist, v_hist, thrust, F, r, v, BODY_TOL, BODY_MAX_ITER)
    if it < 0:
        out[:] = np.nan
        rv[:] = np.nan
        return it
    for j in range(3):
        out[j] = r[j]
        rv[j] = r[j]
        rv[3 + j] = v[j]
    return it
