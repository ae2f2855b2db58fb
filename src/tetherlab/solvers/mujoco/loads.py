"""External loads of the MuJoCo rod in one compiled call (private to the M4 scene).

The load formula itself is :func:`tetherlab.loads.distributed_load` with the scenario's
:class:`~tetherlab.loads.LoadParams` record; this module only maps the rod onto it and lumps
the result onto the vertices, so that the passive callback makes a single compiled call per
step and hands MuJoCo plain arrays:

* per edge e (vertices e, e+1): tangent t_e = (X_{e+1} − X_e)/|X_{e+1} − X_e|, stretch
  √(1 + max(ε_e, −½)) with ε_e = |X_{e+1} − X_e| / l_e − 1 (l_e the unstretched length),
  midpoint velocity ½(V_e + V_{e+1}), wet fraction of the straight edge
  (:func:`tetherlab.loads.segment_wet_fraction`, continuous across z = 0);
* edge load F_e = f_e · l_e (f_e per unstretched length, N/m), half to each end vertex;
* an optional numerical damping −c·V_i on every vertex (c in N s/m; not a physical load).

Added mass enters the vertex masses (:func:`vertex_added_mass`), isotropically lumped.

:func:`passive_loads` is the callback's one compiled call: it reads the vertex state from
MuJoCo's arrays (:func:`vertex_state`), evaluates :func:`rod_vertex_loads` and adds the
forces of the vertices that own their slide joints to the generalised-force array.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.extending import overload
from numpy.typing import NDArray

from tetherlab.loads import LoadParams, distributed_load, point_wet_fraction, segment_wet_fraction

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------
# the load record as one float64 array (cheap to pass)
# ---------------------------------------------------------------------------------------


def load_vector(p: LoadParams) -> FloatArray:
    """The load record's fields as one float64 array, in field order; shape (len(LoadParams._fields),).

    Passing this array into a compiled kernel costs ~0.1 µs; passing the 19-field record
    itself costs ~2 µs per call (numba unboxes every field), three calls per MuJoCo step.
    The kernels turn it back into the record with :func:`load_record`.
    """
    return np.array([float(v) for v in p], dtype=np.float64)


def load_record(p: LoadParams | FloatArray) -> LoadParams:
    """The :class:`~tetherlab.loads.LoadParams` of a record or of its :func:`load_vector` (also in compiled code)."""
    if isinstance(p, LoadParams):
        return p
    return LoadParams(*(float(v) for v in p))


def _record_from_array() -> object:
    # LoadParams(p[0], ..., p[n-1]) for however many fields the record has (numba builds the
    # named tuple in nopython mode; star-arguments of an array are not supported there)
    n = len(LoadParams._fields)
    src = "def impl(p):\n    return LoadParams(" + ", ".join(f"p[{i}]" for i in range(n)) + ")\n"
    namespace: dict[str, object] = {"LoadParams": LoadParams}
    exec(src, namespace)  # noqa: S102 - generated from the record's own field count
    return namespace["impl"]


@overload(load_record)
def _load_record_compiled(p):  # type: ignore[no-untyped-def]  # numba wants the impls' signature, unannotated
    if isinstance(p, types.Array):
        return _record_from_array()
    return lambda p: p


@numba.njit(cache=True)
def _edge_kinematics(X: FloatArray, V: FloatArray, rest: FloatArray, tangent: FloatArray, velocity: FloatArray,
                     stretch: FloatArray, z0: FloatArray, z1: FloatArray) -> None:
    """Stage 1: tangent, midpoint velocity, stretch √(1+ε) and end heights of every edge."""
    for e in range(rest.shape[0]):
        dx = X[e + 1, 0] - X[e, 0]
        dy = X[e + 1, 1] - X[e, 1]
        dz = X[e + 1, 2] - X[e, 2]
        le = math.sqrt(dx * dx + dy * dy + dz * dz)
        tangent[e, 0] = dx / le
        tangent[e, 1] = dy / le
        tangent[e, 2] = dz / le
        for k in range(3):
            velocity[e, k] = 0.5 * (V[e + 1, k] + V[e, k])
        strain = le / rest[e] - 1.0
        stretch[e] = math.sqrt(1.0 + max(strain, -0.5))
        z0[e] = X[e, 2]
        z1[e] = X[e + 1, 2]


@numba.njit(cache=True)
def _lump(force: FloatArray, rest: FloatArray, V: FloatArray, damping: float, vertex_force: FloatArray) -> None:
    """Stage 3: F_e = f_e l_e, half to each end vertex, then −c V_i (c = ``damping``)."""
    n = vertex_force.shape[0]
    ne = rest.shape[0]
    for i in range(n):
        for k in range(3):
            vertex_force[i, k] = 0.0
    for e in range(ne):
        for k in range(3):
            vertex_force[e, k] += 0.5 * (force[e, k] * rest[e])
    for e in range(ne):
        for k in range(3):
            vertex_force[e + 1, k] += 0.5 * (force[e, k] * rest[e])
    if damping > 0.0:
        for i in range(n):
            for k in range(3):
                vertex_force[i, k] -= damping * V[i, k]


@numba.njit(cache=True)
def rod_vertex_loads(p: LoadParams, t: float, X: FloatArray, V: FloatArray, rest: FloatArray, damping: float,
                     vertex_force: FloatArray) -> None:
    """External load of the whole rod lumped onto its vertices (weight, buoyancy, drag).

    Parameters
    ----------
    p : LoadParams
        The scenario's load record.
    t : float
        Time, s (current ramp).
    X, V : ndarray, shape (N, 3)
        Vertex positions (m) and velocities (m/s), world frame, from s = 0.
    rest : ndarray, shape (N−1,)
        Unstretched edge lengths, m.
    damping : float
        Numerical vertex damping c, N s/m (0: none).
    vertex_force : ndarray, shape (N, 3)
        Output: force on every vertex, N (world frame).
    """
    ne = rest.shape[0]
    tangent = np.empty((ne, 3))
    velocity = np.empty((ne, 3))
    stretch = np.empty(ne)
    z0 = np.empty(ne)
    z1 = np.empty(ne)
    _edge_kinematics(X, V, rest, tangent, velocity, stretch, z0, z1)
    wet = segment_wet_fraction(z0, z1)
    force = np.empty((ne, 3))
    added = np.empty(ne)
    no_normal = np.empty((0, 3))  # M4 models isotropic drag only (refused otherwise, before solving)
    distributed_load(p, t, wet, tangent, velocity, stretch, no_normal, force, added, True)
    _lump(force, rest, V, damping, vertex_force)


@numba.njit(cache=True)
def vertex_state(xpos: FloatArray, xmat: FloatArray, vertex_body: NDArray[np.int32], vertex_local: FloatArray,
                 qvel: FloatArray, free: NDArray[np.int64], free_dof: NDArray[np.int64], held: NDArray[np.int64],
                 held_origin: FloatArray, held_velocity: FloatArray, X: FloatArray, V: FloatArray) -> None:
    """Stage 0: vertex positions and velocities (world) from MuJoCo's arrays.

    X_i = x_b + R_b r_i (b the owning body, r_i the vertex in its frame); V_i = the slide
    velocities of a free vertex, ω × (X_i − x_ROV) + v_ROV for a vertex held by the ROV, 0 for
    one held by the static winch.

    Parameters
    ----------
    xpos : ndarray, shape (nbody, 3)
        ``data.xpos``, m.
    xmat : ndarray, shape (nbody, 9)
        ``data.xmat``.
    vertex_body : ndarray, shape (N,)
        Owning body of every vertex (``model.flex_vertbodyid``).
    vertex_local : ndarray, shape (N, 3)
        Vertex in its body frame (``model.flex_vert``), m.
    qvel : ndarray, shape (nv,)
        ``data.qvel``.
    free : ndarray, shape (n_free,)
        Vertices with their own three slide joints.
    free_dof : ndarray, shape (n_free, 3)
        Their x, y, z dof addresses.
    held : ndarray, shape (n_held,)
        Vertices held by the ROV.
    held_origin : ndarray, shape (3,)
        ROV body origin (world), m.
    held_velocity : ndarray, shape (6,)
        ROV angular (rad/s) then linear (m/s) velocity at its origin, world frame
        (``mj_objectVelocity(..., flg_local=0)``).
    X, V : ndarray, shape (N, 3)
        Output, m and m/s.
    """
    n = X.shape[0]
    for i in range(n):
        b = vertex_body[i]
        for k in range(3):
            X[i, k] = xpos[b, k] + (xmat[b, 3 * k] * vertex_local[i, 0] + xmat[b, 3 * k + 1] * vertex_local[i, 1]
                                    + xmat[b, 3 * k + 2] * vertex_local[i, 2])
            V[i, k] = 0.0
    for j in range(free.shape[0]):
        for k in range(3):
            V[free[j], k] = qvel[free_dof[j, k]]
    wx, wy, wz = held_velocity[0], held_velocity[1], held_velocity[2]
    for j in range(held.shape[0]):
        i = held[j]
        rx = X[i, 0] - held_origin[0]
        ry = X[i, 1] - held_origin[1]
        rz = X[i, 2] - held_origin[2]
        V[i, 0] = held_velocity[3] + (wy * rz - wz * ry)
        V[i, 1] = held_velocity[4] + (wz * rx - wx * rz)
        V[i, 2] = held_velocity[5] + (wx * ry - wy * rx)


@numba.njit(cache=True)
def passive_loads(p: LoadParams | FloatArray, t: float, xpos: FloatArray, xmat: FloatArray,
                  vertex_body: NDArray[np.int32], vertex_local: FloatArray, qvel: FloatArray,
                  free: NDArray[np.int64], free_dof: NDArray[np.int64], held: NDArray[np.int64],
                  held_origin: FloatArray, held_velocity: FloatArray, rest: FloatArray, damping: float,
                  X: FloatArray, V: FloatArray, vertex_force: FloatArray, out: FloatArray) -> None:
    """The load callback's compiled part: state, loads, and ``out[free dofs] += F``.

    Arguments as in :func:`vertex_state` and :func:`rod_vertex_loads`; ``X``, ``V`` and
    ``vertex_force`` (N, 3) are outputs, ``out`` (nv,) is added to (``qfrc_passive`` or
    ``qfrc_applied``). The forces on the ROV-held vertices are left to the caller
    (``mj_applyFT`` on the ROV body). ``p`` may be the record's :func:`load_vector`.
    """
    p = load_record(p)
    vertex_state(xpos, xmat, vertex_body, vertex_local, qvel, free, free_dof, held, held_origin, held_velocity, X, V)
    rod_vertex_loads(p, t, X, V, rest, damping, vertex_force)
    for j in range(free.shape[0]):
        for k in range(3):
            out[free_dof[j, k]] += vertex_force[free[j], k]


@numba.njit(cache=True)
def vertex_added_mass(p: LoadParams, z: FloatArray, half_width: float, share: FloatArray) -> FloatArray:
    """Lumped normal added mass of every vertex, C_a ρ(F_i) A · s_i, kg; shape (N,).

    Parameters
    ----------
    p : LoadParams
    z : ndarray, shape (N,)
        Vertex heights, m (wet fraction over ±``half_width``, the cable radius).
    half_width : float
        m.
    share : ndarray, shape (N,)
        Length each vertex represents, ½(l_{i−1} + l_i), m.
    """
    n = z.shape[0]
    wet = point_wet_fraction(z, half_width)
    force = np.empty((n, 3))
    added = np.empty(n)
    unused = np.empty((0, 3))  # no drag: tangent, velocity and normal are not read
    distributed_load(p, 0.0, wet, unused, unused, wet, unused, force, added, False)
    return added * share


@numba.njit(cache=True, inline="always")
def vertex_masses(p: LoadParams, rest: FloatArray, with_added: bool, xpos: FloatArray, xmat: FloatArray,
                  vertex_body: NDArray[np.int32], vertex_local: FloatArray, free: NDArray[np.int64],
                  free_body: NDArray[np.int64], half_width: float, body_mass: FloatArray, work: FloatArray) -> None:
    """Vertex masses m s_i (+ C_a ρ(F_i) A s_i), s_i = ½(l_{i−1} + l_i), into ``body_mass[free_body]``.

    The wet fraction is that of the vertex heights in ``xpos``/``xmat`` as they are (after
    ``mj_step`` they belong to the step's start); all zero (a fresh MjData) counts as z = 0.

    Parameters
    ----------
    p : LoadParams
    rest : ndarray, shape (N−1,)
        Unstretched edge lengths, m.
    with_added : bool
        Lump the added mass in.
    xpos, xmat, vertex_body, vertex_local : ndarray
        As in :func:`vertex_state`.
    free, free_body : ndarray, shape (n_free,)
        Vertices with their own slide joints and their bodies.
    half_width : float
        Cable radius, m (wet-fraction ramp).
    body_mass : ndarray, shape (nbody,)
        ``model.body_mass``, kg (output).
    work : ndarray, shape (3, N)
        Work space (share, heights).
    """
    n = rest.shape[0] + 1
    share = work[0]
    z = work[1]
    for i in range(n):
        share[i] = 0.0
        z[i] = 0.0
    for e in range(n - 1):
        share[e] += 0.5 * rest[e]
    for e in range(n - 1):
        share[e + 1] += 0.5 * rest[e]
    if with_added:
        placed = False
        for b in range(xpos.shape[0]):
            for k in range(3):
                if xpos[b, k] != 0.0:
                    placed = True
        if placed:
            for i in range(n):
                b = vertex_body[i]
                z[i] = xpos[b, 2] + (xmat[b, 6] * vertex_local[i, 0] + xmat[b, 7] * vertex_local[i, 1]
                                     + xmat[b, 8] * vertex_local[i, 2])
        added = vertex_added_mass(p, z, half_width, share)
        for j in range(free.shape[0]):
            i = free[j]
            body_mass[free_body[j]] = p.mass_per_length * share[i] + added[i]
    else:
        for j in range(free.shape[0]):
            i = free[j]
            body_mass[free_body[j]] = p.mass_per_length * share[i] + 0.0
