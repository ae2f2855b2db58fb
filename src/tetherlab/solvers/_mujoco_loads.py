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
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams, distributed_load, point_wet_fraction, segment_wet_fraction

FloatArray = NDArray[np.float64]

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
