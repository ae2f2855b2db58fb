"""Internal loads of the MuJoCo rod from its state (pure functions, private to the M4 scene).

The discrete elastic rod gives (mujoco.md §2): the tension per edge from the edge-equality
rows; the bending moment at an interior vertex i, M_i = EI κb_i / l̄_i + M_t t̄_i with the
discrete curvature binormal κb_i = 2 e_{i−1} × e_i / (|e_{i−1}||e_i| + e_{i−1}·e_i) and
l̄_i = ½(l_{i−1} + l_i); the torsion M_t = GJ Δθ_i / l̄_i from the twist state; the shear
F⊥ = t × dM/ds on each edge.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import unit
from tetherlab.loads import LoadParams
from tetherlab.solvers.mujoco.loads import load_record, vertex_masses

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



# ---------------------------------------------------------------------------------------
# per-step bookkeeping, compiled (TetherScene.prepare_step / finish_step call these)
# ---------------------------------------------------------------------------------------
# Each kernel does, in the same order and with the same floating-point operations, what the
# numpy code it replaced did, so the trajectories are bit-identical; only the Python path per
# step is gone (mujoco.md §21: the Python bookkeeping around mj_step cost 1.5–3× the step).
# The stages are inline='always': only before_step and after_step are compiled units (each
# compiled kernel costs ~0.3–1 s on a cold numba cache, issue #10 target 2).

_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)


@numba.njit(cache=True)
def numpy_sum(a: FloatArray) -> float:
    """Σ a in numpy's order (:func:`numpy_sum_with`, allocating its own stack)."""
    return numpy_sum_with(a, np.empty((64, 3), np.int64), np.empty(64))


@numba.njit(cache=True, inline="always")
def numpy_sum_with(a: FloatArray, frames: NDArray[np.int64], left: FloatArray) -> float:
    """Σ a in numpy's own order, so that the sum has numpy's bits.

    numpy sums a contiguous float64 array pairwise: halves split at n/2 rounded down to a
    multiple of 8, leaves of ≤ 128 summed in 8 interleaved partial sums (sequentially below 8).
    Non-recursive (an explicit stack; a cached recursive kernel crashed).

    Parameters
    ----------
    a : ndarray, shape (n,)
    frames : ndarray, shape (64, 3), int64
        Work space: (start, length, halves done) of each pending node.
    left : ndarray, shape (64,)
        Work space: the left half's sum of each pending node.
    """
    top = 0
    frames[0, 0], frames[0, 1], frames[0, 2] = 0, a.shape[0], 0
    value = 0.0
    while top >= 0:
        lo, n, done = frames[top, 0], frames[top, 1], frames[top, 2]
        if n <= 128:
            if n < 8:
                value = 0.0
                for i in range(n):
                    value += a[lo + i]
            else:
                r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
                r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
                i = 8
                while i < n - (n % 8):
                    r0 += a[lo + i]
                    r1 += a[lo + i + 1]
                    r2 += a[lo + i + 2]
                    r3 += a[lo + i + 3]
                    r4 += a[lo + i + 4]
                    r5 += a[lo + i + 5]
                    r6 += a[lo + i + 6]
                    r7 += a[lo + i + 7]
                    i += 8
                value = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                while i < n:
                    value += a[lo + i]
                    i += 1
            top -= 1
            continue
        h = n // 2
        h -= h % 8
        if done == 0:            # descend into the left half
            frames[top, 2] = 1
            top += 1
            frames[top, 0], frames[top, 1], frames[top, 2] = lo, h, 0
        elif done == 1:          # the left half is in value: keep it, descend into the right half
            left[top] = value
            frames[top, 2] = 2
            top += 1
            frames[top, 0], frames[top, 1], frames[top, 2] = lo + h, n - h, 0
        else:                    # both halves summed
            value = left[top] + value
            top -= 1
    return value


@numba.njit(cache=True, inline="always")
def filter_tension(tension: FloatArray, filtered: FloatArray, a: float) -> None:
    """Low-pass T_f += a (max(T, 0) − T_f) in place (the tension behind l0 (1 + T/EA)).

    Parameters
    ----------
    tension, filtered : ndarray, shape (ne,)
        Edge tensions and their filtered value, N.
    a : float
        min(1, dt / elastic_tau).
    """
    for e in range(filtered.shape[0]):
        c = tension[e]
        if c < 0.0:
            c = 0.0
        filtered[e] += a * (c - filtered[e])


@numba.njit(cache=True, inline="always")
def rest_lengths(rest: FloatArray, filtered: FloatArray, axial: bool, EA: float, ev: int, lead: float,
                 length0: FloatArray, bending: FloatArray, bend_vertex: NDArray[np.int64], EI: float, GJ: float,
                 twist_edges: NDArray[np.int64], twist_body: NDArray[np.int64], half_mass_per_length: float,
                 radius_squared: float, body_inertia: FloatArray) -> None:
    """Write the rod's runtime parameters: l0_e (1 + max(T_f, 0)/EA), the pay-out edge's records.

    Parameters
    ----------
    rest : ndarray, shape (ne,)
        Unstretched edge lengths l0, m.
    filtered : ndarray, shape (ne,)
        Filtered tension, N (read only when ``axial``).
    axial : bool
        Axial elasticity on.
    EA : float
        N.
    ev : int
        The variable (pay-out) edge.
    lead : float
        Added to its rest length, m: B/(K imp) · ℓ̇ (cancels the equality damping of a growing edge).
    length0 : ndarray, shape (ne,)
        Output: ``model.flexedge_length0`` of the cable, m.
    bending : ndarray
        ``model.flex_bending`` (records of 10 after a count; k1 at 4, kt at 8), updated for the
        vertices next to ``ev``: EI/(l_{v−1} + l_v), GJ/(l_{v−1} + l_v).
    bend_vertex : ndarray, shape (nrec,)
        Vertex of each bending record.
    EI, GJ : float
        The model's moduli, N m².
    twist_edges, twist_body : ndarray, shape (nt,)
        Edges with a twist hinge and its body.
    half_mass_per_length, radius_squared : float
        ½ m (kg/m) and r² (m²): the twist body's inertia is ½ m l_ev r².
    body_inertia : ndarray, shape (nbody, 3)
        ``model.body_inertia``.
    """
    ne = rest.shape[0]
    for e in range(ne):
        if axial:
            f = filtered[e]
            if f < 0.0:
                f = 0.0
            length0[e] = rest[e] * (1.0 + f / EA)
        else:
            length0[e] = rest[e]
    length0[ev] += lead
    for r in range(bend_vertex.shape[0]):
        v = bend_vertex[r]
        if v == ev or v == ev + 1:
            lsum = rest[v - 1] + rest[v]
            bending[1 + 10 * r + 4] = EI / lsum
            bending[1 + 10 * r + 8] = GJ / lsum
    for k in range(twist_edges.shape[0]):
        if twist_edges[k] == ev:
            jr = half_mass_per_length * rest[ev] * radius_squared
            for c in range(3):
                body_inertia[twist_body[k], c] = jr
            break


@numba.njit(cache=True, inline="always")
def edge_rows(efc_type: NDArray[np.int32], efc_id: NDArray[np.int32], efc_KBIP: FloatArray,
              efc_force: FloatArray, eq_id: int, weld_id: int, nonrigid: NDArray[np.int64],
              tension: FloatArray, impedance: FloatArray) -> None:
    """Edge tensions −efc_force and the equality rows' B/(K imp) from the last constraint solve.

    Parameters
    ----------
    efc_type, efc_id, efc_KBIP, efc_force : ndarray
        MuJoCo's constraint rows (shapes (nefc,), (nefc,), (nefc, 4), (nefc,)).
    eq_id, weld_id : int
        The edge equality and the ROV weld (−1: none).
    nonrigid : ndarray, shape (nr,)
        Edges with a row, in order (a rigid stub has none: it takes its neighbour's tension).
    tension : ndarray, shape (ne,)
        In/out, N: unchanged when the rows do not match the edges.
    impedance : ndarray, shape (2,)
        In/out: B/(K imp) of the last edge row and of the first weld row, s (kept where K or
        imp is not positive).
    """
    ne = tension.shape[0]
    n_rows = 0
    last = -1
    first_weld = -1
    for i in range(efc_type.shape[0]):
        if efc_type[i] == _EQUALITY:
            if efc_id[i] == eq_id:
                n_rows += 1
                last = i
            elif efc_id[i] == weld_id and first_weld < 0:
                first_weld = i
    if last >= 0:
        K, B, imp = efc_KBIP[last, 0], efc_KBIP[last, 1], efc_KBIP[last, 2]
        if K > 0 and imp > 0:
            impedance[0] = B / (K * imp)
    if first_weld >= 0:
        K, B, imp = efc_KBIP[first_weld, 0], efc_KBIP[first_weld, 1], efc_KBIP[first_weld, 2]
        if K > 0 and imp > 0:
            impedance[1] = B / (K * imp)
    if n_rows != ne and (n_rows == 0 or n_rows != nonrigid.shape[0]):
        return
    # every edge has a row, or the rows are the nonrigid edges in order (only the end stubs are
    # rigid); np.interp(arange(ne), nonrigid, −efc_force) then gives a stub its neighbour's value
    j = 0
    for i in range(efc_type.shape[0]):
        if efc_type[i] == _EQUALITY and efc_id[i] == eq_id:
            tension[j if n_rows == ne else nonrigid[j]] = -efc_force[i]
            j += 1
    if n_rows != ne:
        for e in range(ne):
            if e < nonrigid[0]:
                tension[e] = tension[nonrigid[0]]
            elif e > nonrigid[-1]:
                tension[e] = tension[nonrigid[-1]]


@numba.njit(cache=True, inline="always")
def step_strain(length: FloatArray, length0: FloatArray, ev: int, lead: float, qpos: FloatArray) -> float:
    """max_e |L_e / L0_e − 1| with ``lead`` added to L_ev; NaN when it or ``qpos`` is not finite.

    Parameters
    ----------
    length, length0 : ndarray, shape (ne,)
        ``data.flexedge_length`` and ``model.flexedge_length0`` of the cable, m.
    ev : int
        The pay-out edge.
    lead : float
        (h + B/(K imp)) ℓ̇, m: the prescribed offset of that edge right after ``mj_step``.
    qpos : ndarray, shape (nq,)
        ``data.qpos``.
    """
    for i in range(qpos.shape[0]):
        if not np.isfinite(qpos[i]):
            return np.nan
    worst = 0.0
    for e in range(length.shape[0]):
        L = length[e]
        if e == ev:
            L += lead
        r = abs(L / length0[e] - 1.0)
        if not r <= worst:
            if r != r:
                return np.nan
            worst = r
    return worst


@numba.njit(cache=True, inline="always")
def solver_iterations(niter: NDArray[np.int32], nisland: int) -> int:
    """Σ MuJoCo solver iterations over the islands of the last step (at least the first entry)."""
    n = 0
    for i in range(max(nisland, 1)):
        n += niter[i]
    return n


@numba.njit(cache=True)
def before_step(p: LoadParams | FloatArray, rest: FloatArray, ev: int, can_merge: bool, filtered: FloatArray,
                axial: bool, gain: float, length0: FloatArray, bending: FloatArray, bend_vertex: NDArray[np.int64],
                EI: float, GJ: float, twist_edges: NDArray[np.int64], twist_body: NDArray[np.int64],
                body_inertia: FloatArray, radius_squared: float, with_added: bool, xpos: FloatArray, xmat: FloatArray,
                vertex_body: NDArray[np.int32], vertex_local: FloatArray, free: NDArray[np.int64],
                free_body: NDArray[np.int64], body_mass: FloatArray, nominal: float, frames: NDArray[np.int64],
                left: FloatArray, work: FloatArray, ell: float, tension: FloatArray, lead: float,
                do_length: bool = True, do_rest: bool = True, do_masses: bool = True) -> int:
    """:meth:`TetherScene.prepare_step` without a rebuild, in one call: ℓ, rest lengths, masses.

    The pay-out edge takes ℓ − Σ others; then :func:`filter_tension` (when ``axial``),
    :func:`rest_lengths` and :func:`~tetherlab.solvers.mujoco.loads.vertex_masses`, with the
    arguments those take (``lead`` = B/(K imp) ℓ̇, m; ``nominal`` = the nominal edge length, m;
    ``radius_squared`` = (d/2)², m²; ``frames``, ``left``, ``work`` (3, N) are work space, so that
    the compiled unit allocates nothing). The arguments that change every step come last;
    ``do_length``, ``do_rest``, ``do_masses`` select the stages (the Python path of
    :class:`TetherScene` calls them one at a time). ``p``: the load record or its
    :func:`~tetherlab.solvers.mujoco.loads.load_vector` (cheaper to pass).

    Returns
    -------
    int
        0: done. 1: the edge reached 1.5 l (split), 2: it fell below 0.5 l and may merge,
        3: it is not positive; nothing was changed then (the caller takes the general path).
    """
    p = load_record(p)
    if do_length:
        others = numpy_sum_with(rest, frames, left) - rest[ev]
        lv = ell - others
        if lv >= 1.5 * nominal:
            return 1
        if lv < 0.5 * nominal and can_merge:
            return 2
        if lv <= 0.0:
            return 3
        rest[ev] = lv
    if do_rest:
        if axial:
            filter_tension(tension, filtered, gain)
        rest_lengths(rest, filtered, axial, p.axial_stiffness, ev, lead, length0, bending, bend_vertex, EI, GJ,
                     twist_edges, twist_body, 0.5 * p.mass_per_length, radius_squared, body_inertia)
    if do_masses:
        vertex_masses(p, rest, with_added, xpos, xmat, vertex_body, vertex_local, free, free_body,
                      0.5 * p.diameter, body_mass, work)
    return 0


@numba.njit(cache=True)
def after_step(p: LoadParams | FloatArray, rest: FloatArray, ev: int, filtered: FloatArray, axial: bool,
               gain: float, length0: FloatArray, bending: FloatArray, bend_vertex: NDArray[np.int64], EI: float,
               GJ: float, twist_edges: NDArray[np.int64], twist_body: NDArray[np.int64], body_inertia: FloatArray,
               radius_squared: float, niter: NDArray[np.int32], eq_id: int, weld_id: int,
               nonrigid: NDArray[np.int64], impedance: FloatArray, length: FloatArray, qpos: FloatArray, dt: float,
               nisland: int, efc_type: NDArray[np.int32], efc_id: NDArray[np.int32], efc_KBIP: FloatArray,
               efc_force: FloatArray, tension: FloatArray, payout_rate: float,
               do_rest: bool = True) -> tuple[int, float]:
    """:meth:`TetherScene.finish_step` and :meth:`TetherScene.step_strain` in one call.

    :func:`edge_rows`, then (when ``axial``) :func:`filter_tension` and :func:`rest_lengths`
    with lead = B/(K imp)·ℓ̇ of the new reading, then :func:`step_strain` with the offset
    (dt + B/(K imp)) ℓ̇ (``length`` = ``data.flexedge_length`` of the cable). The arguments
    that change every step come last; ``do_rest`` = False reads the rows only. ``p``: the
    load record or its :func:`~tetherlab.solvers.mujoco.loads.load_vector`.

    Returns
    -------
    iterations : int
        MuJoCo solver iterations of the step.
    strain : float
        Largest edge strain (NaN: a non-finite state).
    """
    p = load_record(p)
    n = solver_iterations(niter, nisland)
    edge_rows(efc_type, efc_id, efc_KBIP, efc_force, eq_id, weld_id, nonrigid, tension, impedance)
    if do_rest and axial:
        filter_tension(tension, filtered, gain)
        rest_lengths(rest, filtered, axial, p.axial_stiffness, ev, impedance[0] * payout_rate, length0, bending,
                     bend_vertex, EI, GJ, twist_edges, twist_body, 0.5 * p.mass_per_length, radius_squared,
                     body_inertia)
    return n, step_strain(length, length0, ev, (dt + impedance[0]) * payout_rate, qpos)
