"""Compiled kernels of the box scheme (M3): residual of the whole grid and its banded Jacobian.

Pure functions free of I/O (numba). The physics is physics.md §2.3 (the PDE set E1–E12 and
its flexible limit) discretised as in §5 (Ablow & Schechter 1983): every equation is written
as R(Y, ∂sY, ∂tY) = 0 and evaluated at the centre of each space–time cell. External loads
come from :mod:`tetherlab.loads` (its kernels are called here; no load formula is written in
this module).

Layout of the unknowns per node (``nc`` components):

* bending (12): T, Sn, Sb, Mt, Mn, Mb, θ, φ, γ, u, v, w (static: x, y, z instead of u, v, w)
* flexible (6): T, u, v, w, θ, φ (static: x, y, z instead of u, v, w)

All vectors are components in the parametrization frame P (physics.md §1.3): the angles
are measured in P, gravity enters as −W·e_z with e_z = Pᵀẑ, positions are P components.

Rows of the residual: ``nb0`` lower-end conditions, then ``nc`` rows per cell j = 1..N,
then the ``nc − nb0`` upper-end conditions. Cell j couples nodes j−1 and j only, so the
Jacobian is banded with ``kl = nb0 + nc − 1`` sub- and ``ku = 2 nc − 1 − nb0`` super-diagonals,
and two-colour grouping (even / odd nodes) gives it in 2·nc residual evaluations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tetherlab.loads import (
    added_mass_kernel,
    drag_kernel,
    drag_kernel_material,
    net_weight_kernel,
    segment_wet_fraction,
)

# indices of the float parameter vector ``prm``
P_DT, P_THETA, P_EA, P_EI, P_GJ, P_MU_T, P_CA, P_UNUSED = 0, 1, 2, 3, 4, 5, 6, 7
P_RHO_W, P_RHO_A, P_D, P_CN, P_CTL, P_MASS, P_AREA, P_G = 8, 9, 10, 11, 12, 13, 14, 15
P_LDOT_N, P_LDOT_O, P_GAM_V, P_GAM_W, P_TH_V, P_PH_V, P_TH_W, P_PH_W, P_CB = 16, 17, 18, 19, 20, 21, 22, 23, 24
N_PRM = 25
# indices of the integer flag vector ``flg``
F_FLEX, F_STATIC, F_FREE, F_LCLAMP, F_UCLAMP, F_SWIVEL, F_ANISO, F_COMPWISE = 0, 1, 2, 3, 4, 5, 6, 7
N_FLG = 8
# rows of the vector table ``vec`` (each a 3-vector in P components)
V_EZ, V_UC, V_VV, V_RV, V_RW = 0, 1, 2, 3, 4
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
def node_velocities(X: np.ndarray, flex: bool) -> np.ndarray:
    """Material velocities V = u t + v n + w b of all nodes (dynamic layout), (nn, 3)."""
    nn = X.shape[0]
    fr = node_frames(X, flex)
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
def advance_positions(
    X: np.ndarray, Xo: np.ndarray, r_old: np.ndarray, dt: float, ldot_n: float, ldot_o: float, EA: float, flex: bool
) -> np.ndarray:
    """Trapezoidal position update r^i = r^{i−1} + Δt/2 (V^i + V^{i−1}), (nn, 3).

    The top node is the winch point (s = ℓ(t), not a material point): it moves with
    V + ℓ̇ (1+ε) t, which vanishes when the pay-out condition holds (up to the strain).
    """
    nn = X.shape[0]
    Vn = node_velocities(X, flex)
    Vo = node_velocities(Xo, flex)
    fn = node_frames(X, flex)
    fo = node_frames(Xo, flex)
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
def residual(
    X: np.ndarray,
    Xo: np.ndarray,
    ds_n: np.ndarray,
    ds_o: np.ndarray,
    cmove: np.ndarray,
    r_old: np.ndarray,
    prm: np.ndarray,
    vec: np.ndarray,
    flg: np.ndarray,
    rsc: np.ndarray,
) -> np.ndarray:
    """Scaled residual of the box equations on the whole grid.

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
    prm, vec, flg : parameter vectors (indices ``P_*``, ``V_*``, ``F_*`` of this module).
    rsc : ndarray, shape (nn·nc,)
        Row scales (the residual is returned multiplied by them).

    Returns
    -------
    ndarray, shape (nn·nc,)
    """
    flex = flg[F_FLEX] == 1
    static = flg[F_STATIC] == 1
    free = flg[F_FREE] == 1
    nn = X.shape[0]
    nc = X.shape[1]
    ncell = nn - 1
    nb0 = 3 if flex else 6
    dt = prm[P_DT]
    th = 1.0 if static else prm[P_THETA]
    EA = prm[P_EA]
    EI = prm[P_EI]
    GJ = prm[P_GJ]
    ez = vec[V_EZ]
    ip = 1 if flex else 9  # first velocity / position component
    ith = 4 if flex else 6  # θ
    R = np.zeros(nn * nc)

    # --- node positions (for the wet fraction) --------------------------------------
    if static:
        pos = X[:, ip:ip + 3].copy()
    else:
        r_new = advance_positions(X, Xo, r_old, dt, prm[P_LDOT_N], prm[P_LDOT_O], EA, flex)
        pos = th * r_new + (1.0 - th) * r_old
    zc = np.empty(nn)
    for j in range(nn):
        zc[j] = ez[0] * pos[j, 0] + ez[1] * pos[j, 1] + ez[2] * pos[j, 2]
    wet = segment_wet_fraction(zc[:ncell].copy(), zc[1:].copy())

    # --- cell-centre states -----------------------------------------------------------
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

    # --- loads at the cell centres (tetherlab.loads kernels) ----------------------
    tan = np.empty((ncell, 3))
    nor = np.empty((ncell, 3))
    bin_ = np.empty((ncell, 3))
    vrw = np.empty((ncell, 3))
    vra = np.empty((ncell, 3))
    stretch = np.empty(ncell)
    for j in range(ncell):
        if flex:
            f = frame(Yb[j, 4], Yb[j, 5], 0.0)
        else:
            f = frame(Yb[j, 6], Yb[j, 7], Yb[j, 8])
        for k in range(3):
            tan[j, k] = f[k]
            nor[j, k] = f[3 + k]
            bin_[j, k] = f[6 + k]
        for k in range(3):
            if static:
                V = 0.0
            else:
                V = Yb[j, ip] * f[k] + Yb[j, ip + 1] * f[3 + k] + Yb[j, ip + 2] * f[6 + k]
            vrw[j, k] = vec[V_UC, k] - V
            vra[j, k] = -V
        stretch[j] = math.sqrt(max(1.0 + Yb[j, 0] / EA, 0.0))
    rho_w = np.full(ncell, prm[P_RHO_W])
    rho_a = np.full(ncell, prm[P_RHO_A])
    if flg[F_ANISO] == 1:
        cw = flg[F_COMPWISE] == 1
        Dw = drag_kernel_material(rho_w, prm[P_D], prm[P_CN], prm[P_CB], prm[P_CTL], tan, nor, bin_, vrw, stretch, cw)
        Da = drag_kernel_material(rho_a, prm[P_D], prm[P_CN], prm[P_CB], prm[P_CTL], tan, nor, bin_, vra, stretch, cw)
    else:
        Dw = drag_kernel(rho_w, prm[P_D], prm[P_CN], prm[P_CTL], tan, vrw, stretch)
        Da = drag_kernel(rho_a, prm[P_D], prm[P_CN], prm[P_CTL], tan, vra, stretch)
    W = net_weight_kernel(prm[P_MASS], prm[P_AREA], prm[P_G], prm[P_RHO_W], prm[P_RHO_A], wet)
    madd = added_mass_kernel(prm[P_CA], prm[P_AREA], prm[P_RHO_W], prm[P_RHO_A], wet)

    # --- cell equations ---------------------------------------------------------------
    mut = prm[P_MU_T]
    for j in range(ncell):
        F = wet[j]
        fx = -W[j] * ez[0] + F * Dw[j, 0] + (1.0 - F) * Da[j, 0]
        fy = -W[j] * ez[1] + F * Dw[j, 1] + (1.0 - F) * Da[j, 1]
        fz = -W[j] * ez[2] + F * Dw[j, 2] + (1.0 - F) * Da[j, 2]
        ft = fx * tan[j, 0] + fy * tan[j, 1] + fz * tan[j, 2]
        fn = fx * nor[j, 0] + fy * nor[j, 1] + fz * nor[j, 2]
        fb = fx * bin_[j, 0] + fy * bin_[j, 1] + fz * bin_[j, 2]
        mun = prm[P_MASS] + madd[j]  # μ_n = m + C_a ρ A (physics.md §1.1)
        T = Yb[j, 0]
        eps = T / EA
        r0 = nb0 + j * nc
        if flex:
            phb = Yb[j, 5]
            cp = math.cos(phb)
            sp = math.sin(phb)
            Ot = Ys[j, 4] * sp
            On = Ys[j, 4] * cp
            Ob = Ys[j, 5]
            if static:
                R[r0 + 0] = Ys[j, 0] + ft
                R[r0 + 1] = T * Ob + fn
                R[r0 + 2] = -T * On + fb
                for k in range(3):
                    R[r0 + 3 + k] = Ys[j, 1 + k] - (1.0 + eps) * tan[j, k]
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
        else:
            Sn = Yb[j, 1]
            Sb = Yb[j, 2]
            Mt = Yb[j, 3]
            Mn = Yb[j, 4]
            Mb = Yb[j, 5]
            Ot = Mt / GJ
            On = Mn / EI
            Ob = Mb / EI
            cbt = 1.0 / EI - 1.0 / GJ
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
                for k in range(3):
                    R[r0 + 6 + k] = Ys[j, 9 + k] - (1.0 + eps) * tan[j, k]
            else:
                R[r0 + 6] = Ys[j, 9] - Yt[j, 0] / EA + On * w - Ob * v
                R[r0 + 7] = Ys[j, 10] - (1.0 + eps) * wb + Ob * u - Ot * w
                R[r0 + 8] = Ys[j, 11] + (1.0 + eps) * wn + Ot * v - On * u
            R[r0 + 9] = cp * Ys[j, 6] - (On * cg - Ob * sg)
            R[r0 + 10] = Ys[j, 7] - (On * sg + Ob * cg)
            R[r0 + 11] = Ys[j, 8] + Ys[j, 6] * sp - Ot

    # --- boundary conditions ------------------------------------------------------------
    N = nn - 1
    ru = nb0 + ncell * nc  # first upper-end row
    if static:
        Vl = X[0, ip:ip + 3] - vec[V_RV]
        Vu = X[N, ip:ip + 3] - vec[V_RW]
    else:
        Vnode = node_velocities(X, flex)
        fN = frame(X[N, ith], X[N, ith + 1], 0.0 if flex else X[N, 8])
        Vl = Vnode[0] - vec[V_VV]
        Vu = np.empty(3)
        for k in range(3):
            Vu[k] = Vnode[N, k] + prm[P_LDOT_N] * fN[k]
    if free and flex:
        R[0] = X[0, 0]  # T = 0; the end's normal balance μ_n a_n = f_n, μ_n a_b = f_b (the T → 0 limit)
        an, ab_, fn0, fb0 = _free_end_balance(X, Xo, wet[0], static, th, dt, prm, vec, flg)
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
    for k in range(R.shape[0]):
        R[k] *= rsc[k]
    return R


@numba.njit(cache=True)
def _free_end_balance(
    X: np.ndarray, Xo: np.ndarray, wet0: float, static: bool, th: float, dt: float,
    prm: np.ndarray, vec: np.ndarray, flg: np.ndarray,
) -> tuple:
    """Normal inertia and load at a free end of the flexible cable (time-centred), N/m.

    Returns (μ_n a_n, μ_n a_b, f_n, f_b) at node 0; the wet fraction is that of the first cell.
    """
    if static:
        Y = X[0].copy()
        Yt = np.zeros(X.shape[1])
    else:
        Y = th * X[0] + (1.0 - th) * Xo[0]
        Yt = (X[0] - Xo[0]) / dt
    f = frame(Y[4], Y[5], 0.0)
    tan = np.empty((1, 3))
    nor = np.empty((1, 3))
    bin_ = np.empty((1, 3))
    vrw = np.empty((1, 3))
    vra = np.empty((1, 3))
    for k in range(3):
        tan[0, k] = f[k]
        nor[0, k] = f[3 + k]
        bin_[0, k] = f[6 + k]
        V = 0.0 if static else Y[1] * f[k] + Y[2] * f[3 + k] + Y[3] * f[6 + k]
        vrw[0, k] = vec[V_UC, k] - V
        vra[0, k] = -V
    stretch = np.ones(1)
    wet = np.full(1, wet0)
    rho_w = np.full(1, prm[P_RHO_W])
    rho_a = np.full(1, prm[P_RHO_A])
    if flg[F_ANISO] == 1:
        cw = flg[F_COMPWISE] == 1
        Dw = drag_kernel_material(rho_w, prm[P_D], prm[P_CN], prm[P_CB], prm[P_CTL], tan, nor, bin_, vrw, stretch, cw)
        Da = drag_kernel_material(rho_a, prm[P_D], prm[P_CN], prm[P_CB], prm[P_CTL], tan, nor, bin_, vra, stretch, cw)
    else:
        Dw = drag_kernel(rho_w, prm[P_D], prm[P_CN], prm[P_CTL], tan, vrw, stretch)
        Da = drag_kernel(rho_a, prm[P_D], prm[P_CN], prm[P_CTL], tan, vra, stretch)
    W = net_weight_kernel(prm[P_MASS], prm[P_AREA], prm[P_G], prm[P_RHO_W], prm[P_RHO_A], wet)
    ez = vec[V_EZ]
    fn = 0.0
    fb = 0.0
    for k in range(3):
        fk = -W[0] * ez[k] + wet0 * Dw[0, k] + (1.0 - wet0) * Da[0, k]
        fn += fk * nor[0, k]
        fb += fk * bin_[0, k]
    if static:
        return 0.0, 0.0, fn, fb
    mun = prm[P_MASS] + added_mass_kernel(prm[P_CA], prm[P_AREA], prm[P_RHO_W], prm[P_RHO_A], wet)[0]
    sp = math.sin(Y[5])
    cp = math.cos(Y[5])
    wt = Yt[4] * sp
    wn = Yt[4] * cp
    wb = Yt[5]
    an = mun * (Yt[2] + wb * Y[1] - wt * Y[3])
    ab = mun * (Yt[3] + wt * Y[2] - wn * Y[1])
    return an, ab, fn, fb


@numba.njit(cache=True)
def banded_jacobian(
    X: np.ndarray,
    R0: np.ndarray,
    xsc: np.ndarray,
    Xo: np.ndarray,
    ds_n: np.ndarray,
    ds_o: np.ndarray,
    cmove: np.ndarray,
    r_old: np.ndarray,
    prm: np.ndarray,
    vec: np.ndarray,
    flg: np.ndarray,
    rsc: np.ndarray,
) -> np.ndarray:
    """Forward-difference Jacobian with two-colour grouping, in LAPACK banded storage.

    Component c is perturbed at all even nodes at once, then at all odd nodes (2·nc residual
    evaluations); a node's column touches only its own boundary rows and the rows of its two
    cells, which never overlap within one colour.

    Parameters
    ----------
    X : ndarray, shape (nn, nc)
    R0 : ndarray, shape (nn·nc,)
        residual(X).
    xsc : ndarray, shape (nc,)
        Variable scales (the step is 1e-7·max(|x|, scale)).
    other arguments as in :func:`residual`.

    Returns
    -------
    ndarray, shape (kl + ku + 1, nn·nc)
        ``ab[ku + i − j, j] = J[i, j]`` (``scipy.linalg.solve_banded`` layout).
    """
    flex = flg[F_FLEX] == 1
    nn = X.shape[0]
    nc = X.shape[1]
    nb0 = 3 if flex else 6
    kl = nb0 + nc - 1
    ku = 2 * nc - 1 - nb0
    nrow = nn * nc
    N = nn - 1
    ab = np.zeros((kl + ku + 1, nrow))
    h = np.empty(nn)
    for c in range(nc):
        for parity in range(2):
            Xp = X.copy()
            for n in range(parity, nn, 2):
                h[n] = 1e-7 * max(abs(X[n, c]), xsc[c])
                Xp[n, c] += h[n]
            Rp = residual(Xp, Xo, ds_n, ds_o, cmove, r_old, prm, vec, flg, rsc)
            for n in range(parity, nn, 2):
                col = n * nc + c
                lo = 0 if n == 0 else nb0 + (n - 1) * nc
                hi = nrow if n == N else nb0 + (n + 1) * nc
                for row in range(lo, hi):
                    ab[ku + row - col, col] = (Rp[row] - R0[row]) / h[n]
    return ab
