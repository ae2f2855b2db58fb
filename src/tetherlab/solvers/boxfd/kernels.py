"""Compiled kernels of the box scheme (M3): residual of the whole grid and its banded Jacobian.

Pure functions free of I/O (numba). The physics is physics.md §2.3 (the PDE set E1–E12 and
its flexible limit) discretised as in §5 (Ablow & Schechter 1983): every equation is written
as R(Y, ∂sY, ∂tY) = 0 and evaluated at the centre of each space–time cell. External loads
come from :func:`tetherlab.loads.point_load` with the scenario's
:class:`~tetherlab.loads.LoadParams` record ``lp`` (cable, medium and current), passed into
every kernel; no load formula and no cable or medium parameter is written in this module.
The stiffnesses EA, EI, GJ and the mass per length are read from the same record.

Layout of the unknowns per node (``nc`` components):

* bending (12): T, Sn, Sb, Mt, Mn, Mb, θ, φ, γ, u, v, w (static: x, y, z instead of u, v, w)
* flexible (6): T, u, v, w, θ, φ (static: x, y, z instead of u, v, w)

All vectors are components in the parametrization frame P (physics.md §1.3): the angles
are measured in P and positions are P components. The loads are evaluated in the global
frame (``point_load`` knows the global gravity and current): the cell's tangent, normal and
velocity are turned to global components with the 3×3 matrix ``Pm`` (columns x_P, y_P, z_P),
and the returned force is projected on the global (t, n, b) — the same material components.

Rows of the residual: ``nb0`` lower-end conditions, then ``nc`` rows per cell j = 1..N,
then the ``nc − nb0`` upper-end conditions. Cell j couples nodes j−1 and j only, so the
Jacobian is banded with ``kl = nb0 + nc − 1`` sub- and ``ku = 2 nc − 1 − nb0`` super-diagonals,
and two-colour grouping (even / odd nodes) gives it in 2·nc residual evaluations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tetherlab.loads import LoadParams, current_at, point_load, segment_wet_fraction
from tetherlab.vehicle import BodyParams
from tetherlab.vehicle import residual as body_residual

# indices of the float vector ``prm`` of the method's own numerical and boundary data (the
# cable and the medium are in the LoadParams record):
#: P_DT Δt, s; P_THETA θ_t (box weight in time, ½ = Ablow–Schechter, 1 = backward Euler);
#: P_T_LOAD the time at which the loads (the current ramp) are evaluated, s;
#: P_LDOT_N, P_LDOT_O pay-out rate ℓ̇ at the new and the old level, m/s;
#: P_GAM_V, P_GAM_W imposed twist γ at the vehicle and the winch (in P), rad;
#: P_TH_V, P_PH_V, P_TH_W, P_PH_W clamp angles θ, φ at the vehicle and the winch, rad;
#: P_T_NEW, P_T_OLD the times of the new and the old level, s, and P_THETA_BODY the time weight of
#: the body's equation (θ_t, or 1 on the backward-Euler steps of its release; not 1 on those after a
#: remesh, so that the body's momentum balance stays the trapezoidal rule of its forces)
P_DT, P_THETA, P_T_LOAD, P_LDOT_N, P_LDOT_O, P_GAM_V, P_GAM_W, P_TH_V, P_PH_V, P_TH_W, P_PH_W = range(11)
P_T_NEW, P_T_OLD, P_THETA_BODY = 11, 12, 13
N_PRM = 14
# indices of the integer flag vector ``flg`` (F_BODY: the lower end is a rigid body, docs/vehicle.md)
F_FLEX, F_STATIC, F_FREE, F_LCLAMP, F_UCLAMP, F_SWIVEL, F_BODY = 0, 1, 2, 3, 4, 5, 6
N_FLG = 7
# rows of the vector table ``vec`` (each a 3-vector in P components unless said): e_z = Pᵀẑ (for
# the heights), the vehicle velocity, the vehicle and the winch positions (static), the body's
# thrust (global components, N)
V_EZ, V_VV, V_RV, V_RW, V_THR = 0, 1, 2, 3, 4
N_VEC = 5


@numba.njit(cache=True)
def frame(th: float, ph: float, ga: float) -> tuple:
    """Material frame (t, n, b) of the Euler angles (physics.md §1.3), 9 floats in P components."""
    ct = math.cos(th)
    st = math.sin(th)
    cp = math.cos(ph)
    sp = math.sin(ph)
    cg = math.cos(ga)
    sg = math.sin(ga)
    return (
        -cp * st, cp * ct, sp,
        sg * ct + cg * sp * st, sg * st - cg * sp * ct, cg * cp,
        cg * ct - sg * sp * st, cg * st + sg * sp * ct, -sg * cp,
    )


@numba.njit(cache=True)
def node_frames(X: np.ndarray, flex: bool) -> np.ndarray:
    """Frames of all nodes; X shape (nn, nc) → (nn, 9) rows (t, n, b)."""
    nn = X.shape[0]
    out = np.empty((nn, 9))
    for j in range(nn):
        if flex:
            f = frame(X[j, 4], X[j, 5], 0.0)
        else:
            f = frame(X[j, 6], X[j, 7], X[j, 8])
        for k in range(9):
            out[j, k] = f[k]
    return out


@numba.njit(cache=True)
def frame_velocities(X: np.ndarray, fr: np.ndarray, flex: bool) -> np.ndarray:
    """Material velocities V = u t + v n + w b of all nodes from their frames ``fr`` (:func:`node_frames`), (nn, 3)."""
    nn = X.shape[0]
    out = np.empty((nn, 3))
    iu = 1 if flex else 9
    for j in range(nn):
        u = X[j, iu]
        v = X[j, iu + 1]
        w = X[j, iu + 2]
        for k in range(3):
            out[j, k] = u * fr[j, k] + v * fr[j, 3 + k] + w * fr[j, 6 + k]
    return out


@numba.njit(cache=True)
def node_velocities(X: np.ndarray, flex: bool) -> np.ndarray:
    """Material velocities V = u t + v n + w b of all nodes (dynamic layout), (nn, 3)."""
    return frame_velocities(X, node_frames(X, flex), flex)


@numba.njit(cache=True)
def _advance(
    X: np.ndarray, fn: np.ndarray, Vn: np.ndarray, Xo: np.ndarray, fo: np.ndarray, Vo: np.ndarray,
    r_old: np.ndarray, dt: float, ldot_n: float, ldot_o: float, EA: float,
) -> np.ndarray:
    """:func:`advance_positions` from the frames and velocities of both levels (computed once)."""
    nn = X.shape[0]
    out = np.empty((nn, 3))
    for j in range(nn):
        for k in range(3):
            out[j, k] = r_old[j, k] + 0.5 * dt * (Vn[j, k] + Vo[j, k])
    j = nn - 1
    en = X[j, 0] / EA
    eo = Xo[j, 0] / EA
    for k in range(3):
        out[j, k] += 0.5 * dt * (ldot_n * (1.0 + en) * fn[j, k] + ldot_o * (1.0 + eo) * fo[j, k])
    return out


@numba.njit(cache=True)
def advance_positions(
    X: np.ndarray, Xo: np.ndarray, r_old: np.ndarray, dt: float, ldot_n: float, ldot_o: float, EA: float, flex: bool
) -> np.ndarray:
    """Trapezoidal position update r^i = r^{i−1} + Δt/2 (V^i + V^{i−1}), (nn, 3).

    The top node is the winch point (s = ℓ(t), not a material point): it moves with
    V + ℓ̇ (1+ε) t, which vanishes when the pay-out condition holds (up to the strain).
    """
    fn = node_frames(X, flex)
    fo = node_frames(Xo, flex)
    return _advance(X, fn, frame_velocities(X, fn, flex), Xo, fo, frame_velocities(Xo, fo, flex),
                    r_old, dt, ldot_n, ldot_o, EA)


@numba.njit(cache=True)
def _to_global(Pm: np.ndarray, x: float, y: float, z: float) -> tuple:
    """Global components of the vector with P components (x, y, z): Pm (x, y, z)ᵀ."""
    return (
        Pm[0, 0] * x + Pm[0, 1] * y + Pm[0, 2] * z,
        Pm[1, 0] * x + Pm[1, 1] * y + Pm[1, 2] * z,
        Pm[2, 0] * x + Pm[2, 1] * y + Pm[2, 2] * z,
    )


@numba.njit(cache=True)
def material_load(
    lp: LoadParams, Pm: np.ndarray, uc: tuple, wet: float, f: tuple, u: float, v: float, w: float, stretch: float
) -> tuple:
    """External load of one point in material components, from :func:`tetherlab.loads.point_load`.

    Parameters
    ----------
    lp : LoadParams
    Pm : ndarray, shape (3, 3)
        The parametrization frame (columns x_P, y_P, z_P in global components).
    uc : tuple of 3 floats
        Current velocity at the load time, global frame, m/s.
    wet : float
        Wet fraction F of the point (its cell).
    f : tuple of 9 floats
        Material frame (t, n, b) in P components (:func:`frame`).
    u, v, w : float
        Material velocity components V = u t + v n + w b, m/s (zeros for the static equations).
    stretch : float
        √(1+ε).

    Returns
    -------
    tuple (f_t, f_n, f_b, added_mass)
        Load per unit unstretched length projected on (t, n, b), N/m, and the normal added
        mass C_a ρ(F) A, kg/m.
    """
    tx, ty, tz = _to_global(Pm, f[0], f[1], f[2])
    nx, ny, nz = _to_global(Pm, f[3], f[4], f[5])
    bx, by, bz = _to_global(Pm, f[6], f[7], f[8])
    vx = u * tx + v * nx + w * bx
    vy = u * ty + v * ny + w * by
    vz = u * tz + v * nz + w * bz
    fx, fy, fz, added = point_load(lp, uc[0], uc[1], uc[2], wet, tx, ty, tz, vx, vy, vz, stretch, nx, ny, nz)
    return (
        fx * tx + fy * ty + fz * tz,
        fx * nx + fy * ny + fz * nz,
        fx * bx + fy * by + fz * bz,
        added,
    )


@numba.njit(cache=True, inline="always")
def _level_positions(
    X: np.ndarray, fn: np.ndarray, Vn: np.ndarray, Xo: np.ndarray, fo: np.ndarray, Vo: np.ndarray,
    r_old: np.ndarray, prm: np.ndarray, EA: float, flex: bool, static: bool,
) -> np.ndarray:
    """Node positions at the time centre of the box, P components, m; shape (nn, 3).

    Static: the position unknowns. Dynamic: θ_t r^i + (1−θ_t) r^{i−1}, with r^i from the
    trapezoidal update (:func:`advance_positions`).
    """
    if static:
        ip = 1 if flex else 9
        out = np.empty((X.shape[0], 3))
        for j in range(X.shape[0]):
            for k in range(3):
                out[j, k] = X[j, ip + k]
        return out
    th = prm[P_THETA]
    r_new = _advance(X, fn, Vn, Xo, fo, Vo, r_old, prm[P_DT], prm[P_LDOT_N], prm[P_LDOT_O], EA)
    for j in range(r_new.shape[0]):
        for k in range(3):
            r_new[j, k] = th * r_new[j, k] + (1.0 - th) * r_old[j, k]
    return r_new


@numba.njit(cache=True, inline="always")
def _cell_averages(
    X: np.ndarray, Xo: np.ndarray, ds_n: np.ndarray, ds_o: np.ndarray, cmove: np.ndarray,
    th: float, dt: float, static: bool,
) -> tuple:
    """Box averages (Ȳ, ∂sY, ∂tY) at the cell centres, each (ncell, nc) (module docstring of boxfd)."""
    nn = X.shape[0]
    nc = X.shape[1]
    ncell = nn - 1
    Yb = np.empty((ncell, nc))
    Ys = np.empty((ncell, nc))
    Yt = np.zeros((ncell, nc))
    for j in range(ncell):
        a = j
        b = j + 1
        for c in range(nc):
            if static:
                Yb[j, c] = 0.5 * (X[a, c] + X[b, c])
                Ys[j, c] = (X[b, c] - X[a, c]) / ds_n[j]
            else:
                Yb[j, c] = 0.5 * th * (X[a, c] + X[b, c]) + 0.5 * (1.0 - th) * (Xo[a, c] + Xo[b, c])
                Ys[j, c] = th * (X[b, c] - X[a, c]) / ds_n[j] + (1.0 - th) * (Xo[b, c] - Xo[a, c]) / ds_o[j]
        if not static:
            for c in range(nc):
                Yt[j, c] = (X[a, c] + X[b, c] - Xo[a, c] - Xo[b, c]) / (2.0 * dt) - cmove[j] * Ys[j, c]
    return Yb, Ys, Yt


@numba.njit(cache=True, inline="always")
def _cell_loads(
    Yb: np.ndarray, wet: np.ndarray, lp: LoadParams, Pm: np.ndarray, uc: tuple, flex: bool, static: bool
) -> tuple:
    """Loads at the cell centres: (f_t, f_n, f_b) per cell (ncell, 3), N/m, and the added mass (ncell,), kg/m."""
    ncell = Yb.shape[0]
    ip = 1 if flex else 9
    EA = lp.axial_stiffness
    out = np.empty((ncell, 3))
    added = np.empty(ncell)
    for j in range(ncell):
        if flex:
            f = frame(Yb[j, 4], Yb[j, 5], 0.0)
        else:
            f = frame(Yb[j, 6], Yb[j, 7], Yb[j, 8])
        if static:
            u = 0.0
            v = 0.0
            w = 0.0
        else:
            u = Yb[j, ip]
            v = Yb[j, ip + 1]
            w = Yb[j, ip + 2]
        stretch = math.sqrt(max(1.0 + Yb[j, 0] / EA, 0.0))
        ft, fn, fb, ma = material_load(lp, Pm, uc, wet[j], f, u, v, w, stretch)
        out[j, 0] = ft
        out[j, 1] = fn
        out[j, 2] = fb
        added[j] = ma
    return out, added


@numba.njit(cache=True, inline="always")
def _flexible_cells(
    R: np.ndarray, Yb: np.ndarray, Ys: np.ndarray, Yt: np.ndarray, load: np.ndarray, added: np.ndarray,
    lp: LoadParams, static: bool,
) -> None:
    """Rows of the flexible cell equations (6 per cell, after the 3 lower-end rows), in place.

    Balance T' − μ a_t + f_t = 0, T Ω_b − μ_n a_n + f_n = 0, −T Ω_n − μ_n a_b + f_b = 0 with
    Ω = (θ' sin φ, θ' cos φ, φ') and a the material acceleration; compatibility of the
    velocities (dynamic) or of the positions r' = (1+ε) t (static). physics.md §2.3.
    """
    EA = lp.axial_stiffness
    mut = lp.mass_per_length  # no tangential added mass (physics.md §2.2)
    nc = Yb.shape[1]
    for j in range(Yb.shape[0]):
        ft = load[j, 0]
        fn = load[j, 1]
        fb = load[j, 2]
        mun = lp.mass_per_length + added[j]  # μ_n = m + C_a ρ A (physics.md §1.1)
        T = Yb[j, 0]
        eps = T / EA
        r0 = 3 + j * nc
        phb = Yb[j, 5]
        cp = math.cos(phb)
        sp = math.sin(phb)
        Ot = Ys[j, 4] * sp
        On = Ys[j, 4] * cp
        Ob = Ys[j, 5]
        if static:
            fr = frame(Yb[j, 4], Yb[j, 5], 0.0)
            R[r0 + 0] = Ys[j, 0] + ft
            R[r0 + 1] = T * Ob + fn
            R[r0 + 2] = -T * On + fb
            for k in range(3):
                R[r0 + 3 + k] = Ys[j, 1 + k] - (1.0 + eps) * fr[k]
        else:
            u = Yb[j, 1]
            v = Yb[j, 2]
            w = Yb[j, 3]
            wt = Yt[j, 4] * sp
            wn = Yt[j, 4] * cp
            wb = Yt[j, 5]
            R[r0 + 0] = Ys[j, 0] - mut * (Yt[j, 1] + wn * w - wb * v) + ft
            R[r0 + 1] = T * Ob - mun * (Yt[j, 2] + wb * u - wt * w) + fn
            R[r0 + 2] = -T * On - mun * (Yt[j, 3] + wt * v - wn * u) + fb
            R[r0 + 3] = Ys[j, 1] - Yt[j, 0] / EA + On * w - Ob * v
            R[r0 + 4] = Ys[j, 2] - (1.0 + eps) * wb + Ob * u - Ot * w
            R[r0 + 5] = Ys[j, 3] + (1.0 + eps) * wn + Ot * v - On * u


@numba.njit(cache=True, inline="always")
def _bending_cells(
    R: np.ndarray, Yb: np.ndarray, Ys: np.ndarray, Yt: np.ndarray, load: np.ndarray, added: np.ndarray,
    lp: LoadParams, static: bool,
) -> None:
    """Rows of the bending cell equations E1–E12 (12 per cell, after the 6 lower-end rows), in place.

    Force balance (E1–E3), moment balance (E4–E6), velocity or position compatibility
    (E7–E9) and the curvature–angle relations (E10–E12) with Ω = (M_t/GJ, M_n/EI, M_b/EI);
    physics.md §2.3.
    """
    EA = lp.axial_stiffness
    EI = lp.bending_stiffness
    GJ = lp.torsional_stiffness
    mut = lp.mass_per_length  # no tangential added mass (physics.md §2.2)
    cbt = 1.0 / EI - 1.0 / GJ
    nc = Yb.shape[1]
    for j in range(Yb.shape[0]):
        ft = load[j, 0]
        fn = load[j, 1]
        fb = load[j, 2]
        mun = lp.mass_per_length + added[j]  # μ_n = m + C_a ρ A (physics.md §1.1)
        T = Yb[j, 0]
        eps = T / EA
        r0 = 6 + j * nc
        Sn = Yb[j, 1]
        Sb = Yb[j, 2]
        Mt = Yb[j, 3]
        Mn = Yb[j, 4]
        Mb = Yb[j, 5]
        Ot = Mt / GJ
        On = Mn / EI
        Ob = Mb / EI
        phb = Yb[j, 7]
        gab = Yb[j, 8]
        cp = math.cos(phb)
        sp = math.sin(phb)
        cg = math.cos(gab)
        sg = math.sin(gab)
        if static:
            at = 0.0
            an = 0.0
            ab = 0.0
        else:
            u = Yb[j, 9]
            v = Yb[j, 10]
            w = Yb[j, 11]
            tht = Yt[j, 6]
            pht = Yt[j, 7]
            gat = Yt[j, 8]
            wt = gat + tht * sp
            wn = tht * cp * cg + pht * sg
            wb = -tht * cp * sg + pht * cg
            at = mut * (Yt[j, 9] + wn * w - wb * v)
            an = mun * (Yt[j, 10] + wb * u - wt * w)
            ab = mun * (Yt[j, 11] + wt * v - wn * u)
        R[r0 + 0] = Ys[j, 0] - at + ft + On * Sb - Ob * Sn
        R[r0 + 1] = Ys[j, 1] - an + fn + Ob * T - Ot * Sb
        R[r0 + 2] = Ys[j, 2] - ab + fb + Ot * Sn - On * T
        R[r0 + 3] = Ys[j, 3]
        R[r0 + 4] = Ys[j, 4] - (1.0 + eps) * Sb + cbt * Mt * Mb
        R[r0 + 5] = Ys[j, 5] + (1.0 + eps) * Sn - cbt * Mt * Mn
        if static:
            fr = frame(Yb[j, 6], Yb[j, 7], Yb[j, 8])
            for k in range(3):
                R[r0 + 6 + k] = Ys[j, 9 + k] - (1.0 + eps) * fr[k]
        else:
            R[r0 + 6] = Ys[j, 9] - Yt[j, 0] / EA + On * w - Ob * v
            R[r0 + 7] = Ys[j, 10] - (1.0 + eps) * wb + Ob * u - Ot * w
            R[r0 + 8] = Ys[j, 11] + (1.0 + eps) * wn + Ot * v - On * u
        R[r0 + 9] = cp * Ys[j, 6] - (On * cg - Ob * sg)
        R[r0 + 10] = Ys[j, 7] - (On * sg + Ob * cg)
        R[r0 + 11] = Ys[j, 8] + Ys[j, 6] * sp - Ot


@numba.njit(cache=True, inline="always")
def _boundary_rows(
    R: np.ndarray, X: np.ndarray, Xo: np.ndarray, fn: np.ndarray, Vnode: np.ndarray, wet0: float, lp: LoadParams,
    Pm: np.ndarray, uc: tuple, prm: np.ndarray, vec: np.ndarray, flg: np.ndarray, fmark: bool | None,
) -> None:
    """The end conditions (physics.md §5 table): ``nb0`` rows at the lower end, ``nc − nb0`` at the winch.

    ``fn``, ``Vnode``: the node frames and velocities of X (dynamic only); ``fmark`` as in :func:`residual`."""
    flex = flg[F_FLEX] == 1
    static = flg[F_STATIC] == 1
    free = flg[F_FREE] == 1
    nn = X.shape[0]
    nc = X.shape[1]
    nb0 = 3 if flex else 6
    ip = 1 if flex else 9  # first velocity / position component
    N = nn - 1
    ru = nb0 + N * nc  # first upper-end row
    Vl = np.empty(3)
    Vu = np.empty(3)
    for k in range(3):  # explicit loops: no array expressions (they compile slowly)
        if static:
            Vl[k] = X[0, ip + k] - vec[V_RV, k]
            Vu[k] = X[N, ip + k] - vec[V_RW, k]
        else:
            Vl[k] = Vnode[0, k] - vec[V_VV, k]
            Vu[k] = Vnode[N, k] + prm[P_LDOT_N] * fn[N, k]
    if fmark is not None and free and flex:  # (fmark None: pruned for a fmark)
        R[0] = X[0, 0]  # T = 0; the end's normal balance μ_n a_n = f_n, μ_n a_b = f_b (the T → 0 limit)
        th = 1.0 if static else prm[P_THETA]
        an, ab_, fn0, fb0 = _free_end_balance(X, Xo, wet0, static, th, prm[P_DT], lp, Pm, uc)
        R[1] = an - fn0
        R[2] = ab_ - fb0
    elif free:
        for k in range(6):
            R[k] = X[0, k]  # T = Sn = Sb = Mt = Mn = Mb = 0
    else:
        for k in range(3):
            R[k] = Vl[k]
        if not flex:
            R[3] = X[0, 8] - prm[P_GAM_V]
            if flg[F_LCLAMP] == 1:
                R[4] = X[0, 6] - prm[P_TH_V]
                R[5] = X[0, 7] - prm[P_PH_V]
            else:
                R[4] = X[0, 4]
                R[5] = X[0, 5]
    for k in range(3):
        R[ru + k] = Vu[k]
    if not flex:
        if flg[F_SWIVEL] == 1:
            R[ru + 3] = X[N, 3]
        else:
            R[ru + 3] = X[N, 8] - prm[P_GAM_W]
        if flg[F_UCLAMP] == 1:
            R[ru + 4] = X[N, 6] - prm[P_TH_W]
            R[ru + 5] = X[N, 7] - prm[P_PH_W]
        else:
            R[ru + 4] = X[N, 4]
            R[ru + 5] = X[N, 5]


@numba.njit(cache=True)
def body_state(x0: np.ndarray, f0: np.ndarray, v0: np.ndarray, r0: np.ndarray, Pm: np.ndarray, flex: bool,
               out: np.ndarray) -> None:
    """The body's state from node 0 (docs/vehicle.md, M3), global components, into ``out`` (3, 3).

    Rows: r_v = r(0) (m), v_v = V(0) (m/s) and F_teth = T t + S_n n + S_b b at s = 0 (N; T t
    for the flexible equations), the force of the tether on the body.

    Parameters
    ----------
    x0 : ndarray, shape (nc,)
        Node 0's unknowns (dynamic layout).
    f0 : ndarray, shape (9,)
        Its frame (t, n, b), P components (:func:`node_frames`).
    v0, r0 : ndarray, shape (3,)
        Its velocity (:func:`frame_velocities`) and position, P components.
    Pm : ndarray, shape (3, 3)
        The parametrization frame.
    """
    T = x0[0]
    Sn = 0.0 if flex else x0[1]
    Sb = 0.0 if flex else x0[2]
    F = (T * f0[0] + Sn * f0[3] + Sb * f0[6], T * f0[1] + Sn * f0[4] + Sb * f0[7],
         T * f0[2] + Sn * f0[5] + Sb * f0[8])
    rows = (_to_global(Pm, r0[0], r0[1], r0[2]), _to_global(Pm, v0[0], v0[1], v0[2]), _to_global(Pm, F[0], F[1], F[2]))
    for i in range(3):
        for k in range(3):
            out[i, k] = rows[i][k]


@numba.njit(cache=True, inline="always")
def _body_rows(
    R: np.ndarray, X: np.ndarray, fn: np.ndarray, Vn: np.ndarray, Xo: np.ndarray, fo: np.ndarray,
    Vo: np.ndarray, r_old: np.ndarray, lp: LoadParams, Pm: np.ndarray, prm: np.ndarray, vec: np.ndarray,
    bp: BodyParams, flex: bool,
) -> None:
    """The body's equation of motion as the three lower-end rows (F_BODY; docs/vehicle.md, M3), in place.

    The body block (r_v, v_v with its kinematic rows and the coupling r(0) = r_v, V(0) = v_v) is
    condensed onto node 0: v_v is node 0's velocity V(0) = u t + v n + w b and r_v its position,
    advanced by the scheme's trapezoidal rule r^i = r^{i−1} + Δt/2 (V^i + V^{i−1}) (the same
    arithmetic as :func:`advance_positions`). The dynamic rows are the θ-weighted body residual
    (:func:`tetherlab.vehicle.residual`) with a = (v^i − v^{i−1})/Δt, θ = ``prm[P_THETA_BODY]``:

        θ G(t^i, r^i, v^i, a, F_thr, F_teth^i) + (1 − θ) G(t^{i−1}, r^{i−1}, v^{i−1}, a, F_thr, F_teth^{i−1}) = 0

    (the trapezoidal rule for θ = ½: M Δv = Δt (F^i + F^{i−1})/2 with constant M), the thrust
    F_thr (``vec[V_THR]``, global) constant within the step; F_teth from node 0 (:func:`body_state`).
    Rows in global components, N.
    """
    dt = prm[P_DT]
    th = prm[P_THETA_BODY]
    r_new = np.empty(3)
    for k in range(3):
        r_new[k] = r_old[0, k] + 0.5 * dt * (Vn[0, k] + Vo[0, k])
    sn = np.empty((3, 3))
    so = np.empty((3, 3))
    body_state(X[0], fn[0], Vn[0], r_new, Pm, flex, sn)
    body_state(Xo[0], fo[0], Vo[0], r_old[0], Pm, flex, so)
    acc = np.empty(3)
    for k in range(3):
        acc[k] = (sn[1, k] - so[1, k]) / dt
    gn = np.empty(3)
    go = np.empty(3)
    body_residual(bp, lp, prm[P_T_NEW], sn[0], sn[1], acc, vec[V_THR], sn[2], gn)
    body_residual(bp, lp, prm[P_T_OLD], so[0], so[1], acc, vec[V_THR], so[2], go)
    for k in range(3):
        R[k] = th * gn[k] + (1.0 - th) * go[k]


@numba.njit(cache=True)
def residual(
    X: np.ndarray,
    Xo: np.ndarray,
    ds_n: np.ndarray,
    ds_o: np.ndarray,
    cmove: np.ndarray,
    r_old: np.ndarray,
    lp: LoadParams,
    Pm: np.ndarray,
    prm: np.ndarray,
    vec: np.ndarray,
    flg: np.ndarray,
    rsc: np.ndarray,
    bp: BodyParams | None,
    fmark: bool | None,
) -> np.ndarray:
    """Scaled residual of the box equations on the whole grid.

    Stages: positions and wet fractions of the cells (:func:`_level_positions`,
    ``segment_wet_fraction``), box averages (:func:`_cell_averages`), loads
    (:func:`_cell_loads`), cell equations (:func:`_flexible_cells` / :func:`_bending_cells`)
    and end conditions (:func:`_boundary_rows`; a body's equation, :func:`_body_rows`).

    Parameters
    ----------
    X, Xo : ndarray, shape (nn, nc)
        Unknowns at the new and the previous time level (static: Xo unused).
    ds_n, ds_o : ndarray, shape (nn−1,)
        Unstretched cell lengths at the two levels, m (only the top cell changes).
    cmove : ndarray, shape (nn−1,)
        Speed of each cell centre in s, m/s ((Δs^i − Δs^{i−1}) / 2Δt for the top cell, else 0).
    r_old : ndarray, shape (nn, 3)
        Node positions at the previous level, P components, m (dynamic only).
    lp : LoadParams
        Cable, medium and current (:func:`tetherlab.loads.load_params`).
    Pm : ndarray, shape (3, 3)
        The parametrization frame P (columns x_P, y_P, z_P, global components).
    prm, vec, flg : the method's numerical and boundary data (indices ``P_*``, ``V_*``, ``F_*``).
    rsc : ndarray, shape (nn·nc,)
        Row scales (the residual is returned multiplied by them).
    bp : BodyParams or None
        The body of a ``[lower_end] kind = "body"`` run (``flg[F_BODY]``); None otherwise (a
        separate compiled specialisation without the body's rows).
    fmark : True or None
        True in the flexible limit (``flg[F_FLEX]`` = 1), None for a rod: numba then prunes the
        flexible cell equations and free-end balance before typing (a rod's run never compiles them).

    Returns
    -------
    ndarray, shape (nn·nc,)
    """
    flex = flg[F_FLEX] == 1
    if flg[F_STATIC] == 1:
        return residual_core(X, Xo, Xo, Xo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
    fo = node_frames(Xo, flex)
    return residual_core(X, Xo, fo, frame_velocities(Xo, fo, flex), ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec,
                         flg, rsc, bp, fmark)


@numba.njit(cache=True)
def residual_core(
    X: np.ndarray, Xo: np.ndarray, fo: np.ndarray, Vo: np.ndarray, ds_n: np.ndarray, ds_o: np.ndarray,
    cmove: np.ndarray, r_old: np.ndarray, lp: LoadParams, Pm: np.ndarray, prm: np.ndarray, vec: np.ndarray,
    flg: np.ndarray, rsc: np.ndarray, bp: BodyParams | None, fmark: bool | None,
) -> np.ndarray:
    """:func:`residual` with the old level's node frames ``fo`` (nn, 9) and velocities ``Vo`` (nn, 3)
    given (they are fixed through a time step's Newton iteration; unused, any array, when static)."""
    flex = flg[F_FLEX] == 1
    static = flg[F_STATIC] == 1
    nn = X.shape[0]
    nc = X.shape[1]
    ncell = nn - 1
    th = 1.0 if static else prm[P_THETA]
    ez = vec[V_EZ]
    if static:
        fn = fo
        Vn = Vo
    else:
        fn = node_frames(X, flex)
        Vn = frame_velocities(X, fn, flex)
    pos = _level_positions(X, fn, Vn, Xo, fo, Vo, r_old, prm, lp.axial_stiffness, flex, static)
    z0 = np.empty(ncell)
    z1 = np.empty(ncell)
    for j in range(nn):
        zj = ez[0] * pos[j, 0] + ez[1] * pos[j, 1] + ez[2] * pos[j, 2]
        if j < ncell:
            z0[j] = zj
        if j > 0:
            z1[j - 1] = zj
    wet = segment_wet_fraction(z0, z1)
    Yb, Ys, Yt = _cell_averages(X, Xo, ds_n, ds_o, cmove, th, prm[P_DT], static)
    uc = current_at(lp, prm[P_T_LOAD])
    load, added = _cell_loads(Yb, wet, lp, Pm, uc, flex, static)
    R = np.zeros(nn * nc)
    if fmark is not None:  # the flexible limit (flex); for a rod (None) pruned before typing
        _flexible_cells(R, Yb, Ys, Yt, load, added, lp, static)
    else:
        _bending_cells(R, Yb, Ys, Yt, load, added, lp, static)
    _boundary_rows(R, X, Xo, fn, Vn, wet[0], lp, Pm, uc, prm, vec, flg, fmark)
    # ``bp is None`` (no body) is pruned by numba before typing: a run without a body never
    # compiles the body's equation (tetherlab.vehicle), ~2 s of a cold start
    if bp is not None:
        if flg[F_BODY] == 1 and not static:
            _body_rows(R, X, fn, Vn, Xo, fo, Vo, r_old, lp, Pm, prm, vec, bp, flex)
    for k in range(R.shape[0]):
        R[k] *= rsc[k]
    return R


@numba.njit(cache=True, inline="always")
def _free_end_balance(
    X: np.ndarray, Xo: np.ndarray, wet0: float, static: bool, th: float, dt: float,
    lp: LoadParams, Pm: np.ndarray, uc: tuple,
) -> tuple:
    """Normal inertia and load at a free end of the flexible cable (time-centred), N/m.

    Returns (μ_n a_n, μ_n a_b, f_n, f_b) at node 0; the wet fraction is that of the first
    cell, the stretch is taken as 1 (T = 0 there).
    """
    nc = X.shape[1]
    Y = np.empty(nc)
    Yt = np.zeros(nc)
    for c in range(nc):
        if static:
            Y[c] = X[0, c]
        else:
            Y[c] = th * X[0, c] + (1.0 - th) * Xo[0, c]
            Yt[c] = (X[0, c] - Xo[0, c]) / dt
    f = frame(Y[4], Y[5], 0.0)
    if static:
        _, fn, fb, _ = material_load(lp, Pm, uc, wet0, f, 0.0, 0.0, 0.0, 1.0)
        return 0.0, 0.0, fn, fb
    _, fn, fb, added = material_load(lp, Pm, uc, wet0, f, Y[1], Y[2], Y[3], 1.0)
    mun = lp.mass_per_length + added
    sp = math.sin(Y[5])
    cp = math.cos(Y[5])
    wt = Yt[4] * sp
    wn = Yt[4] * cp
    wb = Yt[5]
    an = mun * (Yt[2] + wb * Y[1] - wt * Y[3])
    ab = mun * (Yt[3] + wt * Y[2] - wn * Y[1])
    return an, ab, fn, fb


@numba.njit(cache=True, inline="always")
def fd_jacobian(
    ab: np.ndarray, row0: int, X: np.ndarray, R0: np.ndarray, xsc: np.ndarray, Xo: np.ndarray, fo: np.ndarray,
    Vo: np.ndarray, ds_n: np.ndarray, ds_o: np.ndarray, cmove: np.ndarray, r_old: np.ndarray, lp: LoadParams,
    Pm: np.ndarray, prm: np.ndarray, vec: np.ndarray, flg: np.ndarray, rsc: np.ndarray, bp: BodyParams | None,
    fmark: bool | None,
) -> None:
    """Forward-difference Jacobian with two-colour grouping, into LAPACK banded storage, in place.

    Component c is perturbed at all even nodes at once, then at all odd nodes (2·nc residual
    evaluations); a node's column touches only its own boundary rows and the rows of its two
    cells, which never overlap within one colour.

    Parameters
    ----------
    ab : ndarray, shape (nn·nc, row0 + kl + ku + 1)
        The transposed band, written: ``ab[j, row0 + ku + i − j] = J[i, j]`` (row0 = 0: the
        transpose of ``scipy.linalg.solve_banded``'s layout; row0 = kl: of ``dgbtrf``'s, with
        room for the fill-in, as :func:`newton.band_lu` takes it); everything else zeroed.
    row0 : int
    X : ndarray, shape (nn, nc)
    R0 : ndarray, shape (nn·nc,)
        residual(X).
    xsc : ndarray, shape (nc,)
        Variable scales (the step is 1e-7·max(|x|, scale)).
    other arguments as in :func:`residual_core`.
    """
    flex = flg[F_FLEX] == 1
    nn = X.shape[0]
    nc = X.shape[1]
    nb0 = 3 if flex else 6
    ku = 2 * nc - 1 - nb0
    nrow = nn * nc
    N = nn - 1
    for i in range(ab.shape[0]):
        for k in range(ab.shape[1]):
            ab[i, k] = 0.0
    h = np.empty(nn)
    Xp = np.empty((nn, nc))
    for n in range(nn):
        for c in range(nc):
            Xp[n, c] = X[n, c]
    for c in range(nc):
        for parity in range(2):
            for n in range(parity, nn, 2):
                h[n] = 1e-7 * max(abs(X[n, c]), xsc[c])
                Xp[n, c] = X[n, c] + h[n]
            Rp = residual_core(Xp, Xo, fo, Vo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
            for n in range(parity, nn, 2):
                Xp[n, c] = X[n, c]
                col = n * nc + c
                lo = 0 if n == 0 else nb0 + (n - 1) * nc
                hi = nrow if n == N else nb0 + (n + 1) * nc
                for row in range(lo, hi):
                    ab[col, row0 + ku + row - col] = (Rp[row] - R0[row]) / h[n]


@numba.njit(cache=True)
def banded_jacobian(
    X: np.ndarray, R0: np.ndarray, xsc: np.ndarray, Xo: np.ndarray, ds_n: np.ndarray, ds_o: np.ndarray,
    cmove: np.ndarray, r_old: np.ndarray, lp: LoadParams, Pm: np.ndarray, prm: np.ndarray, vec: np.ndarray,
    flg: np.ndarray, rsc: np.ndarray, bp: BodyParams | None, fmark: bool | None,
) -> np.ndarray:
    """:func:`fd_jacobian` in ``scipy.linalg.solve_banded`` layout, shape (kl + ku + 1, nn·nc)."""
    flex = flg[F_FLEX] == 1
    nc = X.shape[1]
    nb0 = 3 if flex else 6
    ab = np.empty((X.shape[0] * nc, nb0 + nc - 1 + 2 * nc - 1 - nb0 + 1))
    if flg[F_STATIC] == 1:
        fo = Xo
        Vo = Xo
    else:
        fo = node_frames(Xo, flex)
        Vo = frame_velocities(Xo, fo, flex)
    fd_jacobian(ab, 0, X, R0, xsc, Xo, fo, Vo, ds_n, ds_o, cmove, r_old, lp, Pm, prm, vec, flg, rsc, bp, fmark)
    return ab.T.copy()
