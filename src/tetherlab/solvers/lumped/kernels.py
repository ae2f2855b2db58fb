"""Compiled kernels of the lumped-mass method (physics.md §4); private to :mod:`.lumped`.

State layout (capacity ``cap`` nodes, ``n`` in use):

* ``r``, ``v`` : (cap, 3) node positions (m) and velocities (m/s); node 0 is the lower end,
  node n−1 the winch (fixed);
* ``seg_len`` : (cap − 1,) unstretched segment lengths, m; the top one (index n−2) follows
  ℓ(t) − (sum of the others) at every stage.

The cable and the media arrive as the shared record :class:`tetherlab.loads.LoadParams`
(``lp``, passed into every kernel); the method's own numerical parameters ``par`` (the axial
stiffness actually used, which ``EA_numerical`` may soften, the damping coefficient and the
segment lengths) and integer flags ``ipar`` are packed arrays (indices below), so that one
compiled signature serves every scenario. Weight, buoyancy, drag and added mass come from
:func:`tetherlab.loads.point_load`; no load formula is written here.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams, point_load, segment_wet_fraction_at

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# indices of par (the method's numerical parameters; the cable's are in LoadParams)
P_EA = 0  # axial stiffness used (the cable's EA or EA_numerical), N
P_DAMP = 1  # ζ √(EA m): B_A = P_DAMP · l_k, N·s/m
P_L0 = 2  # nominal segment length, m
P_LBAR_CLAMP = 3  # l̄ of a clamped lower end's virtual joint (l0/2), m
N_PAR = 4

# indices of ipar
I_NO_COMPRESSION = 0
I_BENDING = 1  # bending on (the stiffness is LoadParams.bending_stiffness)
I_CLAMP_TOP = 2
I_CLAMP_BOTTOM = 3
I_FREE_BOTTOM = 4
N_IPAR = 5

# rows of the two packed work arrays of make_work (w3: (4, cap, 3); w1: (7, cap))
W_FORCE, W_TANGENT, W_DIR, W_ACC = 0, 1, 2, 3
W_MASS, W_ADDED, W_STRETCH, W_TENSION, W_STRAIN, W_WET, W_INV = 0, 1, 2, 3, 4, 5, 6

# status codes of integrate()
OK = 0
NOT_FINITE = 1
BLOW_UP = 2
CAPACITY = 3
TOO_SHORT = 4

#: fast-math flags of the force kernels: no 'nnan'/'ninf', so NaN still propagates to the checks
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

#: a strain beyond this (or a node faster than MAX_SPEED) is a blow-up, not physics
MAX_STRAIN = 0.5
MAX_SPEED = 1.0e3
#: nodes re-placed after an insertion (the new one and those below it); with bending the
#: correction is not local (16 nodes left 15 % transients at N = 60), so by default all free nodes
INSERT_NODES = 10**6
#: a node's acceleration depends on the positions of the nodes at most this many away (its
#: tangent and wet share: ±1; the bending joints next to it: ±2), so ∂a/∂r is banded
REACH = 2


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def nodal_forces(
    r: FloatArray,
    v: FloatArray,
    n: int,
    seg_len: FloatArray,
    top_rate: float,
    uc: FloatArray,
    lp: LoadParams,
    par: FloatArray,
    ipar: IntArray,
    t_top: FloatArray,
    t_bot: FloatArray,
    work: tuple,
) -> None:
    """Total force on every node and the nodal mass data (physics.md §4).

    Parameters
    ----------
    r, v : ndarray, shape (cap, 3)
        Positions (m) and velocities (m/s); the first ``n`` rows are used.
    n : int
        Number of nodes.
    seg_len : ndarray, shape (cap − 1,)
        Unstretched segment lengths, m.
    top_rate : float
        dℓ/dt, m/s: the rate of the top segment's unstretched length (its strain rate has
        the term −λ l̇ / l²).
    uc : ndarray, shape (3,)
        Current velocity, m/s.
    lp : LoadParams
        Cable and media (:func:`tetherlab.loads.load_params`); EI is its bending stiffness.
    par, ipar : ndarray
        The method's numerical parameters and flags (module constants P_*, I_*).
    t_top, t_bot : ndarray, shape (3,)
        Clamp tangents (pointing from the lower end to the winch) of clamped ends.
    work : tuple
        From :func:`make_work`: the preallocated outputs below.
    force : ndarray, shape (cap, 3)
        Output: total force on each node (internal + bending + weight + drag), N.
    mass_axial, mass_added : ndarray, shape (cap,)
        Output: m Λ_i and the normal added mass C_a ρ A Λ_i of each node, kg.
    node_tangent : ndarray, shape (cap, 3)
        Output: nodal tangent q̂_i.
    seg_dir : ndarray, shape (cap − 1, 3)
        Output: segment directions q_k.
    seg_stretch : ndarray, shape (cap − 1,)
        Output: current segment lengths λ_k, m.
    seg_tension : ndarray, shape (cap − 1,)
        Output: segment tensions T_k, N.
    """
    w3 = work[11]
    # the accelerations (into the work array) come with it: the force code is compiled once, in _acc_a
    _acc_a(r, v, n, seg_len, top_rate, uc[0], uc[1], uc[2], lp, par, ipar, t_top, t_bot, w3[W_ACC], w3, work[12])


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _forces_a(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top_rate: float, ux: float, uy: float, uz: float,
    lp: LoadParams, par: FloatArray, ipar: IntArray, t_top: FloatArray, t_bot: FloatArray, w3: FloatArray,
    w1: FloatArray,
) -> None:
    """The force code (its three stages inlined) on the two packed work arrays of :func:`make_work`,
    indexed by row (no views: every array handed to a call, or taken from a tuple, costs atomic
    reference counts at every RK4 stage). Inlined only into :func:`_acc_a`: each compiled copy of
    it costs ≈ 6 s of a cold start."""
    _segment_tensions(r, v, n, seg_len, top_rate, par, ipar, w3, w1)
    _node_loads(r, v, n, seg_len, ux, uy, uz, lp, w3, w1)
    if ipar[I_BENDING] != 0:
        _bending_forces(w3, w1, seg_len, n, lp.bending_stiffness, par, ipar, t_top, t_bot)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _segment_tensions(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top_rate: float, par: FloatArray, ipar: IntArray,
    w3: FloatArray, w1: FloatArray,
) -> None:
    """Stage 1 of :func:`nodal_forces`: segment directions q_k, lengths λ_k (and 1/λ_k), strains
    ε_k = λ_k/l_k − 1, wet fractions (:func:`tetherlab.loads.segment_wet_fraction_at`) and
    tensions T_k = EA ε_k (0 for ε_k ≤ 0 with the no-compression switch) + B_A l_k ε̇_k, with
    ε̇_k = q_k·(v_{k+1} − v_k)/l_k (− λ l̇/l² for the top segment)."""
    ns = n - 1
    EA = par[P_EA]
    damp = par[P_DAMP]
    for k in range(ns):
        dx = r[k + 1, 0] - r[k, 0]
        dy = r[k + 1, 1] - r[k, 1]
        dz = r[k + 1, 2] - r[k, 2]
        lam = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / lam
        w1[W_STRETCH, k] = lam
        w1[W_INV, k] = inv
        qx = dx * inv
        qy = dy * inv
        qz = dz * inv
        w3[W_DIR, k, 0] = qx
        w3[W_DIR, k, 1] = qy
        w3[W_DIR, k, 2] = qz
        lk = seg_len[k]
        ilk = 1.0 / lk
        eps = lam * ilk - 1.0
        w1[W_STRAIN, k] = eps
        deps = (qx * (v[k + 1, 0] - v[k, 0]) + qy * (v[k + 1, 1] - v[k, 1]) + qz * (v[k + 1, 2] - v[k, 2])) * ilk
        if k == ns - 1:
            deps -= lam * top_rate * ilk * ilk
        if eps > 0.0 or ipar[I_NO_COMPRESSION] == 0:
            tens = EA * eps
        else:
            tens = 0.0
        w1[W_TENSION, k] = tens + damp * lk * deps
        w1[W_WET, k] = segment_wet_fraction_at(r[k, 2], r[k + 1, 2])


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _node_loads(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, ux: float, uy: float, uz: float, lp: LoadParams,
    w3: FloatArray, w1: FloatArray,
) -> None:
    """Stage 2 of :func:`nodal_forces`: external loads, nodal masses and the axial forces.

    Node i carries Λ_i = ½(l_{i−1} + l_i); its wet fraction is the Λ-weighted share of the
    wet fractions of its half segments (MoorDyn's partial submergence), its stretch √(1+ε̄)
    from the mean strain of the adjacent segments, its tangent q̂_i along r_{i+1} − r_{i−1}
    (the end segment at the ends). Force = Λ_i × :func:`tetherlab.loads.point_load` − T_{i−1}
    q_{i−1} + T_i q_i; masses m Λ_i and C_a ρ(F) A Λ_i. ``force`` is overwritten. The load
    record enters with its drag-law flags as literals (:func:`_isotropic`).
    """
    ns = n - 1
    lp = _isotropic(lp)
    for i in range(n):
        # nodal length Λ_i (half of each adjacent segment), its wet share and mean strain
        lt = 0.0
        lw = 0.0
        es = 0.0
        cnt = 0.0
        if i > 0:
            lt += 0.5 * seg_len[i - 1]
            lw += 0.5 * w1[W_WET, i - 1] * seg_len[i - 1]
            es += w1[W_STRAIN, i - 1]
            cnt += 1.0
        if i < ns:
            lt += 0.5 * seg_len[i]
            lw += 0.5 * w1[W_WET, i] * seg_len[i]
            es += w1[W_STRAIN, i]
            cnt += 1.0
        strain = max(es if cnt == 1.0 else 0.5 * es, -0.99)  # the mean (× 0.5 is exact, no division)
        # nodal tangent
        if i == 0:
            tx, ty, tz = w3[W_DIR, 0, 0], w3[W_DIR, 0, 1], w3[W_DIR, 0, 2]
        elif i == ns:
            tx, ty, tz = w3[W_DIR, ns - 1, 0], w3[W_DIR, ns - 1, 1], w3[W_DIR, ns - 1, 2]
        else:
            ax = r[i + 1, 0] - r[i - 1, 0]
            ay = r[i + 1, 1] - r[i - 1, 1]
            az = r[i + 1, 2] - r[i - 1, 2]
            ia = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
            tx, ty, tz = ax * ia, ay * ia, az * ia
        w3[W_TANGENT, i, 0] = tx
        w3[W_TANGENT, i, 1] = ty
        w3[W_TANGENT, i, 2] = tz
        # weight, buoyancy, drag (wet share in water relative to the current, dry share in
        # still air) and added mass per unit length: the shared kernel, times Λ_i
        stretch = math.sqrt(1.0 + strain)
        if lw == lt:
            # wholly wet (no division): the literal F = 1 lets the compiler drop the kernel's
            # partial-submergence branches from this copy (≈ 8 ns per node per stage)
            fx, fy, fz, ma = point_load(
                lp, ux, uy, uz, 1.0, tx, ty, tz, v[i, 0], v[i, 1], v[i, 2], stretch, 0.0, 0.0, 0.0,
            )
        else:
            fx, fy, fz, ma = point_load(
                lp, ux, uy, uz, lw / lt, tx, ty, tz, v[i, 0], v[i, 1], v[i, 2], stretch, 0.0, 0.0, 0.0,
            )
        w1[W_MASS, i] = lp.mass_per_length * lt
        w1[W_ADDED, i] = ma * lt
        fx *= lt
        fy *= lt
        fz *= lt
        # axial forces of the adjacent segments
        if i > 0:
            tk = w1[W_TENSION, i - 1]
            fx -= tk * w3[W_DIR, i - 1, 0]
            fy -= tk * w3[W_DIR, i - 1, 1]
            fz -= tk * w3[W_DIR, i - 1, 2]
        if i < ns:
            tk = w1[W_TENSION, i]
            fx += tk * w3[W_DIR, i, 0]
            fy += tk * w3[W_DIR, i, 1]
            fz += tk * w3[W_DIR, i, 2]
        w3[W_FORCE, i, 0] = fx
        w3[W_FORCE, i, 1] = fy
        w3[W_FORCE, i, 2] = fz


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _isotropic(lp: LoadParams) -> LoadParams:
    """``lp`` with the drag-law flags as literals 0 (cross-flow, C_b = C_n): the compiler then
    drops :func:`tetherlab.loads.point_load`'s material-frame branch. The lumped-mass method
    refuses any other drag law when it is built (:class:`.lumped.LumpedModel`), so this is the
    record's own law."""
    return LoadParams(
        lp.mass_per_length, lp.area, lp.diameter, lp.gravity, lp.water_density, lp.air_density, lp.drag_normal,
        lp.drag_normal, lp.drag_tangential_length, lp.added_mass_coefficient, 0.0, 0.0, lp.current_x, lp.current_y,
        lp.current_z, lp.current_ramp_time, lp.axial_stiffness, lp.bending_stiffness, lp.torsional_stiffness,
    )


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _bending_forces(
    w3: FloatArray, w1: FloatArray, seg_len: FloatArray, n: int, EI: float, par: FloatArray, ipar: IntArray,
    t_top: FloatArray, t_bot: FloatArray,
) -> None:
    """Stage 3 of :func:`nodal_forces`: bending forces −∇ Σ EI/l̄ (1 − q_{i−1}·q_i), with virtual
    segments along the clamp tangents at clamped ends (added to ``force``; ``seg_inv`` = 1/λ_k)."""
    ns = n - 1
    for i in range(1, ns):
        kb = EI / joint_length(seg_len, i, ns, par[P_L0])
        _joint(w3, w1, i, kb)
    if ipar[I_CLAMP_TOP] != 0:
        # l̄ = l_top/2 (physics.md §4 has l0/2): the top segment's length varies in
        # [0.5, 1.5) l0 and the joint angle to the clamp scales with it, so a fixed l̄ would
        # make the clamp moment jump threefold at every insertion
        kb = EI / (0.5 * seg_len[ns - 1])
        k = ns - 1
        # E = kb (1 − q_k · t_top); force on node k: −kb P_k t_top / λ_k, node k+1 the opposite
        dot = w3[W_DIR, k, 0] * t_top[0] + w3[W_DIR, k, 1] * t_top[1] + w3[W_DIR, k, 2] * t_top[2]
        for c in range(3):
            f = kb * (t_top[c] - dot * w3[W_DIR, k, c]) * w1[W_INV, k]
            w3[W_FORCE, k, c] -= f
            w3[W_FORCE, k + 1, c] += f
    if ipar[I_CLAMP_BOTTOM] != 0:
        kb = EI / par[P_LBAR_CLAMP]
        dot = w3[W_DIR, 0, 0] * t_bot[0] + w3[W_DIR, 0, 1] * t_bot[1] + w3[W_DIR, 0, 2] * t_bot[2]
        for c in range(3):
            f = kb * (t_bot[c] - dot * w3[W_DIR, 0, c]) * w1[W_INV, 0]
            w3[W_FORCE, 1, c] += f
            w3[W_FORCE, 0, c] -= f


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def joint_length(seg_len: FloatArray, i: int, ns: int, l0: float) -> float:
    """l̄_i of joint i (between segments i−1 and i), m.

    ½(l_{i−1} + l_i), except that the variable top segment enters with min(l_top, l0): the
    joint below a long top segment then has the same l̄ before and after a node is inserted
    (the new joint starts straight), so the bending forces stay continuous across insertion.
    """
    a = seg_len[i - 1]
    b = seg_len[i]
    if i == ns - 1 and b > l0:
        b = l0
    return 0.5 * (a + b)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _joint(w3: FloatArray, w1: FloatArray, i: int, kb: float) -> None:
    """Bending forces of joint i (between segments i−1 and i) with stiffness kb = EI/l̄_i
    (w1[W_INV] = 1/λ_k)."""
    dot = w3[W_DIR, i - 1, 0] * w3[W_DIR, i, 0] + w3[W_DIR, i - 1, 1] * w3[W_DIR, i, 1] + w3[W_DIR, i - 1, 2] * w3[W_DIR, i, 2]
    kp = kb * w1[W_INV, i]
    km = kb * w1[W_INV, i - 1]
    for c in range(3):
        fp = kp * (w3[W_DIR, i - 1, c] - dot * w3[W_DIR, i, c])  # on node i+1
        fm = -km * (w3[W_DIR, i, c] - dot * w3[W_DIR, i - 1, c])  # on node i−1
        w3[W_FORCE, i + 1, c] += fp
        w3[W_FORCE, i - 1, c] += fm
        w3[W_FORCE, i, c] -= fp + fm


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def accelerations(
    r: FloatArray,
    v: FloatArray,
    n: int,
    seg_len: FloatArray,
    top_rate: float,
    uc: FloatArray,
    lp: LoadParams,
    par: FloatArray,
    ipar: IntArray,
    t_top: FloatArray,
    t_bot: FloatArray,
    acc: FloatArray,
    work: tuple,
) -> None:
    """Nodal accelerations M_i⁻¹ F_i of the free nodes (ends with prescribed motion get 0).

    The nodal mass matrix m Λ I + a (I − q̂q̂ᵀ) is inverted in closed form:
    M⁻¹ f = (f·q̂) q̂ / (mΛ) + (f − (f·q̂) q̂) / (mΛ + a). ``work`` (:func:`make_work`) receives
    the outputs of :func:`nodal_forces`.
    """
    _accelerations(r, v, n, seg_len, top_rate, uc[0], uc[1], uc[2], lp, par, ipar, t_top, t_bot, acc, work)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FASTMATH)
def _accelerations(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top_rate: float, ux: float, uy: float, uz: float,
    lp: LoadParams, par: FloatArray, ipar: IntArray, t_top: FloatArray, t_bot: FloatArray, acc: FloatArray,
    work: tuple,
) -> None:
    """The body of :func:`accelerations` (``work`` unpacked, then :func:`_acc_a`)."""
    _acc_a(r, v, n, seg_len, top_rate, ux, uy, uz, lp, par, ipar, t_top, t_bot, acc, work[11], work[12])


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def _acc_a(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top_rate: float, ux: float, uy: float, uz: float,
    lp: LoadParams, par: FloatArray, ipar: IntArray, t_top: FloatArray, t_bot: FloatArray, acc: FloatArray,
    w3: FloatArray, w1: FloatArray,
) -> None:
    """:func:`_forces_a`, then M⁻¹F into ``acc`` (see :func:`accelerations`): the one compiled
    copy of the force code, called by the RK4 stages, :func:`accelerations` and :func:`nodal_forces`.
    Compiled without reference counting (``_nrt=False``): it allocates nothing and keeps no array
    beyond the call, whose caller holds every reference, so the ~34 NRT_incref/NRT_decref calls
    (each an atomic update) that the inlined stages made per call were pure overhead."""
    _forces_a(r, v, n, seg_len, top_rate, ux, uy, uz, lp, par, ipar, t_top, t_bot, w3, w1)
    first = 0 if ipar[I_FREE_BOTTOM] != 0 else 1
    for c in range(3):
        acc[n - 1, c] = 0.0
        if first == 1:
            acc[0, c] = 0.0
    for i in range(first, n - 1):
        qx = w3[W_TANGENT, i, 0]
        qy = w3[W_TANGENT, i, 1]
        qz = w3[W_TANGENT, i, 2]
        fq = w3[W_FORCE, i, 0] * qx + w3[W_FORCE, i, 1] * qy + w3[W_FORCE, i, 2] * qz
        ia = 1.0 / w1[W_MASS, i]
        it = 1.0 / (w1[W_MASS, i] + w1[W_ADDED, i])
        acc[i, 0] = fq * qx * ia + (w3[W_FORCE, i, 0] - fq * qx) * it
        acc[i, 1] = fq * qy * ia + (w3[W_FORCE, i, 1] - fq * qy) * it
        acc[i, 2] = fq * qz * ia + (w3[W_FORCE, i, 2] - fq * qz) * it


@numba.njit(cache=True, error_model="numpy")
def make_work(cap: int) -> tuple:
    """The work arrays of the kernels for ``cap`` nodes (preallocated once): views 0-10 for the
    Python users (force, mass_axial, mass_added, node_tangent, seg_dir, seg_stretch, seg_tension,
    then the segment strains, wet fractions and inverse lengths 1/λ_k, shape (cap − 1,), then the
    accelerations that :func:`nodal_forces` computes, shape (cap, 3)), then the two packed arrays
    they view, w3 (4, cap, 3) and w1 (7, cap) (rows W_*), which the compiled code indexes."""
    w3 = np.zeros((4, cap, 3))
    w1 = np.zeros((7, cap))
    w1[W_STRETCH] = 1.0
    w1[W_INV] = 1.0
    m = cap - 1
    return (w3[W_FORCE], w1[W_MASS], w1[W_ADDED], w3[W_TANGENT], w3[W_DIR, :m], w1[W_STRETCH, :m],
            w1[W_TENSION, :m], w1[W_STRAIN, :m], w1[W_WET, :m], w1[W_INV, :m], w3[W_ACC], w3, w1)


@numba.njit(cache=True, error_model="numpy")
def _consistent_insertion(
    r: FloatArray,
    v: FloatArray,
    n: int,
    seg_len: FloatArray,
    f: float,
    a_old: FloatArray,
    rate: float,
    uc: FloatArray,
    lp: LoadParams,
    par: FloatArray,
    ipar: IntArray,
    t_top: FloatArray,
    t_bot: FloatArray,
    work: tuple,
) -> None:
    """Re-place the newest node and the nodes below it so that the accelerations are continuous.

    A node inserted on the chord of a straight top segment carries weight that no kink
    supports: released there, it falls and, with a stiff EA, sets the whole line ringing. Here
    a few Newton steps (central-difference Jacobian) move the new node and the
    ``INSERT_NODES`` − 1 below it (sub-millimetre) so that their accelerations, and those of
    the next node down, match those of the same material just before the insertion (``a_old``,
    with the new node's target interpolated between node n−3 and the winch). Unstretched
    lengths, velocities and hence mass and momentum are untouched.

    An acceleration depends only on the nodes within ``REACH`` of it, so ∂a/∂r is banded: the
    columns of nodes 2 REACH + 1 apart are differenced in one evaluation (the same Jacobian as
    column by column, 30 evaluations per step instead of 6 N) and the square system is solved
    by banded Gaussian elimination (:func:`_band_solve`). With fewer moved nodes than checked
    ones (``INSERT_NODES`` below the node count) or a singular Jacobian the nodes stay where
    they are (no least squares: compiling np.linalg.lstsq cost seconds of every cold start).
    """
    first = 0 if ipar[I_FREE_BOTTOM] != 0 else 1
    j0 = max(n - 1 - INSERT_NODES, first)  # moved nodes j0 .. n−2
    k0 = max(j0 - 1, first)  # checked nodes k0 .. n−2 (one more below: least squares)
    m = 3 * (n - 1 - j0)
    mr = 3 * (n - 1 - k0)
    if m <= 0:
        return
    target = np.empty(mr)
    for j in range(k0, n - 1):
        for c in range(3):
            if j == n - 2:
                val = (1.0 - f) * a_old[n - 3, c]  # material between node n−3 and the winch (a ≈ 0)
            else:
                val = a_old[j, c]
            target[3 * (j - k0) + c] = val
    acc = np.zeros_like(r)
    x0 = np.empty(n)
    h = 1e-7 * par[P_L0]
    stride = 2 * REACH + 1
    J = np.zeros((mr, m))
    res = np.empty(mr)
    for it in range(4):
        accelerations(r, v, n, seg_len, rate, uc, lp, par, ipar, t_top, t_bot, acc, work)
        for j in range(k0, n - 1):
            for c in range(3):
                res[3 * (j - k0) + c] = acc[j, c] - target[3 * (j - k0) + c]
        for color in range(stride):
            for cc in range(3):
                for sign in range(2):
                    for jn in range(j0 + color, n - 1, stride):
                        if sign == 0:
                            x0[jn] = r[jn, cc]
                            r[jn, cc] = x0[jn] + h
                        else:
                            r[jn, cc] = x0[jn] - h
                    accelerations(r, v, n, seg_len, rate, uc, lp, par, ipar, t_top, t_bot, acc, work)
                    for jn in range(j0 + color, n - 1, stride):
                        col = 3 * (jn - j0) + cc
                        for j in range(max(k0, jn - REACH), min(n - 2, jn + REACH) + 1):
                            for c in range(3):
                                row = 3 * (j - k0) + c
                                if sign == 0:
                                    J[row, col] = acc[j, c]
                                else:
                                    J[row, col] = (J[row, col] - acc[j, c]) / (2.0 * h)
                for jn in range(j0 + color, n - 1, stride):
                    r[jn, cc] = x0[jn]
        dx = -res
        if mr != m or not _band_solve(J.copy(), dx, 3 * REACH + 2, 3 * REACH + 2):
            return  # fewer moved nodes than checked ones, or a singular Jacobian: leave the nodes
        big = 0.0
        for col in range(m):
            big = max(big, abs(dx[col]))
        if big > 0.05 * par[P_L0]:  # not a small correction: leave the nodes where they are
            return
        for col in range(m):
            r[j0 + col // 3, col % 3] += dx[col]
        if big < 1e-12 * par[P_L0]:
            return


@numba.njit(cache=True, error_model="numpy")
def _band_solve(A: FloatArray, b: FloatArray, kl: int, ku: int) -> bool:
    """Solve A x = b in place (x returned in ``b``, ``A`` overwritten) for a square matrix with
    ``kl`` sub- and ``ku`` super-diagonals: Gaussian elimination with partial pivoting confined
    to the band (the fill of U reaches kl + ku, as in LAPACK's dgbsv). False on a zero pivot."""
    m = A.shape[0]
    for p in range(m):
        last = min(p + kl, m - 1)
        right = min(p + kl + ku, m - 1)
        piv = p
        big = abs(A[p, p])
        for i in range(p + 1, last + 1):
            if abs(A[i, p]) > big:
                big = abs(A[i, p])
                piv = i
        if big == 0.0 or not math.isfinite(big):
            return False
        if piv != p:
            for c in range(p, right + 1):
                A[p, c], A[piv, c] = A[piv, c], A[p, c]
            b[p], b[piv] = b[piv], b[p]
        for i in range(p + 1, last + 1):
            g = A[i, p] / A[p, p]
            if g != 0.0:
                for c in range(p + 1, right + 1):
                    A[i, c] -= g * A[p, c]
                b[i] -= g * b[p]
    for p in range(m - 1, -1, -1):
        s = b[p]
        for c in range(p + 1, min(p + kl + ku, m - 1) + 1):
            s -= A[p, c] * b[c]
        b[p] = s / A[p, p]
    return True


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def integrate(
    r: FloatArray,
    v: FloatArray,
    seg_len: FloatArray,
    n: int,
    nsteps: int,
    dt: float,
    tab_rb: FloatArray,
    tab_vb: FloatArray,
    tab_len: FloatArray,
    tab_rate: FloatArray,
    tab_uc: FloatArray,
    lp: LoadParams,
    par: FloatArray,
    ipar: IntArray,
    t_top: FloatArray,
    t_bot: FloatArray,
    variable_length: bool,
    kinetic_damping: bool,
    counters: IntArray,
    smooth_insertion: bool = True,
) -> tuple:
    """Classical RK4 over ``nsteps`` fixed steps, with node insertion and merging.

    Parameters
    ----------
    r, v, seg_len : ndarray
        State (modified in place), see the module docstring.
    n : int
        Nodes in use at the start.
    nsteps : int
    dt : float
        Step, s.
    tab_rb, tab_vb : ndarray, shape (2 nsteps + 1, 3)
        Lower-end position and velocity at the stage times t0 + j dt/2 (ignored for a free end).
    tab_len, tab_rate : ndarray, shape (2 nsteps + 1,)
        ℓ and dℓ/dt at the stage times.
    tab_uc : ndarray, shape (2 nsteps + 1, 3)
        Current velocity at the stage times.
    lp, par, ipar, t_top, t_bot : see :func:`nodal_forces`.
    variable_length : bool
        Apply the top-segment rule (insert at l_top ≥ 1.5 l0, merge at l_top < 0.5 l0).
    kinetic_damping : bool
        Zero all velocities whenever the kinetic energy passes a maximum (relaxation).
    counters : ndarray, shape (2,)
        Insertions and merges, incremented in place.
    smooth_insertion : bool
        After inserting a node, nudge it and the two nodes below so that their accelerations
        equal those of the same material just before (see :func:`_consistent_insertion`).

    Returns
    -------
    n : int
        Nodes in use at the end.
    status : int
        OK or a failure code (NOT_FINITE, BLOW_UP, CAPACITY, TOO_SHORT).
    bad_step : int
        Step (0-based, within this call) of the failure, −1 if none.
    """
    cap = r.shape[0]
    work = make_work(cap)
    l0 = par[P_L0]
    free_bottom = ipar[I_FREE_BOTTOM] != 0
    fixed = 0.0
    for k in range(n - 2):
        fixed += seg_len[k]
    scratch = (np.empty_like(r), np.empty_like(v), np.empty_like(r), np.empty_like(v), np.empty_like(r),
               np.empty_like(v), np.empty_like(r), np.empty_like(v), np.empty_like(v))
    a_old = np.zeros_like(v)
    ke_prev = 0.0
    for step in range(nsteps):
        j0 = 2 * step
        _rk4_step(r, v, n, seg_len, fixed, dt, j0, tab_rb, tab_vb, tab_len, tab_rate, tab_uc, lp, par, ipar,
                  t_top, t_bot, free_bottom, scratch, work)
        status = _check_state(r, v, n, seg_len)
        if status != OK:
            return n, status, step
        if kinetic_damping:
            ke_prev = _kinetic_damping(v, n, work[1], ke_prev)
        # variable length: top-segment rule (physics.md §3)
        if variable_length:
            top = tab_len[j0 + 2] - fixed
            seg_len[n - 2] = top
            if top >= 1.5 * l0:
                if n + 1 > cap:
                    return n, CAPACITY, step
                if smooth_insertion:
                    accelerations(r, v, n, seg_len, tab_rate[j0 + 2], tab_uc[j0 + 2], lp, par, ipar, t_top, t_bot, a_old, work)
                f = _insert_node(r, v, n, seg_len, top, l0, tab_rate[j0 + 2])
                fixed += l0
                n += 1
                counters[0] += 1
                if smooth_insertion:
                    _consistent_insertion(r, v, n, seg_len, f, a_old, tab_rate[j0 + 2], tab_uc[j0 + 2],
                                          lp, par, ipar, t_top, t_bot, work)
            elif top < 0.5 * l0:
                if n <= 3:
                    return n, TOO_SHORT, step
                fixed = _merge_node(r, v, n, seg_len, top, fixed)
                n -= 1
                counters[1] += 1
    seg_len[n - 2] = tab_len[2 * nsteps] - fixed
    return n, OK, -1


@numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def _rk4_step(
    r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, fixed: float, dt: float, j0: int,
    tab_rb: FloatArray, tab_vb: FloatArray, tab_len: FloatArray, tab_rate: FloatArray, tab_uc: FloatArray,
    lp: LoadParams, par: FloatArray, ipar: IntArray, t_top: FloatArray, t_bot: FloatArray, free_bottom: bool,
    scratch: tuple, work: tuple,
) -> None:
    """One classical RK4 step of :func:`integrate` from the stage tables at j0, j0 + 1, j0 + 2.

    y' = (v, M⁻¹F(r, v)); k1 at t, k2 and k3 at t + Δt/2, k4 at t + Δt; y += Δt/6 (k1 + 2k2 +
    2k3 + k4). The top segment's unstretched length follows ℓ(t) − (the others) at each stage;
    a prescribed lower end is set from the tables at each stage and after the step. Not inlined:
    the tuples are unpacked once per step (each array taken from a tuple costs reference counts).
    No reference counting (``_nrt=False``, as :func:`_acc_a`): it allocates nothing.
    """
    # the stage states' velocities stay in their own buffers (k2r, k3r, v1; the first is v), so the
    # velocity parts of k1..k4 are those buffers and need no copy
    r1, v1, k1r, k1v, k2r, k2v, k3r, k3v, k4v = scratch
    w3, w1 = work[11], work[12]
    for stage in range(4):
        j = j0 + (stage + 1) // 2  # stage times t, t + Δt/2, t + Δt/2, t + Δt
        seg_len[n - 2] = tab_len[j] - fixed
        rs = r if stage == 0 else r1
        vs = v if stage == 0 else (k2r if stage == 1 else (k3r if stage == 2 else v1))
        if not free_bottom:
            for c in range(3):
                rs[0, c] = tab_rb[j, c]
                vs[0, c] = tab_vb[j, c]
        kv = k1v if stage == 0 else (k2v if stage == 1 else (k3v if stage == 2 else k4v))
        _acc_a(rs, vs, n, seg_len, tab_rate[j], tab_uc[j, 0], tab_uc[j, 1], tab_uc[j, 2], lp, par, ipar, t_top,
               t_bot, kv, w3, w1)
        if stage < 3:
            vn = k2r if stage == 0 else (k3r if stage == 1 else v1)
            _stage_state(r, v, vs, kv, r1, vn, n, 0.5 * dt if stage < 2 else dt)
    h6 = dt / 6.0
    for i in range(n):
        for c in range(3):
            r[i, c] += h6 * (v[i, c] + 2.0 * k2r[i, c] + 2.0 * k3r[i, c] + v1[i, c])
            v[i, c] += h6 * (k1v[i, c] + 2.0 * k2v[i, c] + 2.0 * k3v[i, c] + k4v[i, c])
    if not free_bottom:
        for c in range(3):
            r[0, c] = tab_rb[j0 + 2, c]
            v[0, c] = tab_vb[j0 + 2, c]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _stage_state(
    r: FloatArray, v: FloatArray, vs: FloatArray, kv: FloatArray, r1: FloatArray, vn: FloatArray, n: int, h: float,
) -> None:
    """Next stage's state r1 = r + h vs, vn = v + h kv (``vs`` is not ``vn``)."""
    for i in range(n):
        for c in range(3):
            r1[i, c] = r[i, c] + h * vs[i, c]
            vn[i, c] = v[i, c] + h * kv[i, c]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _check_state(r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray) -> int:
    """OK, NOT_FINITE (NaN/inf), or BLOW_UP (|v| > MAX_SPEED, a strain beyond MAX_SPEED or a
    segment shorter than 1e-9 of its length)."""
    for i in range(n):
        for c in range(3):
            if not (math.isfinite(r[i, c]) and math.isfinite(v[i, c])):
                return NOT_FINITE
            if abs(v[i, c]) > MAX_SPEED:
                return BLOW_UP
    hi = (1.0 + MAX_STRAIN) * (1.0 + MAX_STRAIN)
    for k in range(n - 1):
        dx = r[k + 1, 0] - r[k, 0]
        dy = r[k + 1, 1] - r[k, 1]
        dz = r[k + 1, 2] - r[k, 2]
        lam2 = dx * dx + dy * dy + dz * dz  # λ² against the bounds squared (no square root)
        l2 = seg_len[k] * seg_len[k]
        if lam2 > hi * l2 or lam2 < 1e-18 * l2:
            return BLOW_UP
    return OK


@numba.njit(cache=True, inline="always", error_model="numpy")
def _kinetic_damping(v: FloatArray, n: int, mass_axial: FloatArray, ke_prev: float) -> float:
    """Kinetic damping (relaxation): zero every velocity when Σ m Λ |v|² has passed a maximum;
    returns the value to compare with after the next step."""
    ke = 0.0
    for i in range(n):
        ke += mass_axial[i] * (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
    if ke < ke_prev:
        for i in range(n):
            for c in range(3):
                v[i, c] = 0.0
        return 0.0
    return ke


@numba.njit(cache=True, inline="always", error_model="numpy")
def _insert_node(r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top: float, l0: float, rate: float) -> float:
    """Split the top segment (top ≥ 1.5 l0): a new node at unstretched distance l0 above node
    n−2, on the chord; its velocity interpolates between node n−2 and the material leaving the
    winch, −(dℓ/dt) q_top (the winch node is a fixed point, not a material point). Returns
    f = l0/top (the new node's place on the chord); the caller increments n."""
    f = l0 / top
    dx = r[n - 1, 0] - r[n - 2, 0]
    dy = r[n - 1, 1] - r[n - 2, 1]
    dz = r[n - 1, 2] - r[n - 2, 2]
    lam = math.sqrt(dx * dx + dy * dy + dz * dz)
    vmat_x = -rate * dx / lam
    vmat_y = -rate * dy / lam
    vmat_z = -rate * dz / lam
    for c in range(3):
        r[n, c] = r[n - 1, c]
        v[n, c] = v[n - 1, c]
        r[n - 1, c] = r[n - 2, c] + f * (r[n, c] - r[n - 2, c])
    v[n - 1, 0] = v[n - 2, 0] + f * (vmat_x - v[n - 2, 0])
    v[n - 1, 1] = v[n - 2, 1] + f * (vmat_y - v[n - 2, 1])
    v[n - 1, 2] = v[n - 2, 2] + f * (vmat_z - v[n - 2, 2])
    seg_len[n - 2] = l0
    seg_len[n - 1] = top - l0
    return f


@numba.njit(cache=True, inline="always", error_model="numpy")
def _merge_node(r: FloatArray, v: FloatArray, n: int, seg_len: FloatArray, top: float, fixed: float) -> float:
    """Delete node n−2 (top < 0.5 l0): its segment and the top one merge. Returns the new
    length of the fixed segments; the caller decrements n."""
    for c in range(3):
        r[n - 2, c] = r[n - 1, c]
        v[n - 2, c] = v[n - 1, c]
    fixed -= seg_len[n - 3]
    seg_len[n - 3] = seg_len[n - 3] + top
    return fixed
