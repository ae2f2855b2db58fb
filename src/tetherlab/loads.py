"""External loads on the tether: weight, buoyancy, Morison drag and added mass.

This module is the single source of truth for external loads; every method (shooting,
lumped mass, box scheme, MuJoCo) calls it. All forces are **per unit unstretched length**
(N/m) in the global frame unless said otherwise (physics.md §2.2).

The kernels are ``numba.njit`` functions over arrays, free of I/O, callable from Python and
from other compiled kernels. :class:`CableLoads` binds them to one cable and environment.

Medium model
------------
A point or segment has a wet fraction F ∈ [0, 1]. Its density is ρ_a + F (ρ_w − ρ_a) for
weight, buoyancy and added mass. Drag is the wet share of the water drag (relative to the
current) plus the dry share of the air drag (still air): F·D(ρ_w, U_c − V) + (1−F)·D(ρ_a, −V),
which is MoorDyn's partial-submergence rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.cable import CableProperties
from tetherlab.environment import Environment

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------
# compiled kernels
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def segment_wet_fraction(z0: FloatArray, z1: FloatArray) -> FloatArray:
    """Submerged fraction of straight segments from their end heights (MoorDyn calcSubSeg).

    Parameters
    ----------
    z0, z1 : ndarray, shape (n,)
        Heights of the two ends, m (water where z < 0).

    Returns
    -------
    ndarray, shape (n,)
        1 for a segment fully in water, 0 fully in air, linear share otherwise.
    """
    n = z0.shape[0]
    out = np.empty(n)
    for i in range(n):
        a = z0[i]
        b = z1[i]
        if a <= 0.0 and b <= 0.0:
            out[i] = 1.0
        elif a >= 0.0 and b >= 0.0:
            out[i] = 0.0
        else:
            out[i] = -min(a, b) / abs(b - a)
    return out


@numba.njit(cache=True)
def point_wet_fraction(z: FloatArray, half_width: float) -> FloatArray:
    """Wet fraction of points: sharp at z = 0, or a linear ramp over ±half_width.

    Parameters
    ----------
    z : ndarray, shape (n,)
        Heights, m.
    half_width : float
        Half width of the ramp, m (e.g. the cable radius). 0 gives the sharp switch, with
        F = 1 for z < 0, 0 for z > 0 and 0.5 at z = 0.

    Returns
    -------
    ndarray, shape (n,)
    """
    n = z.shape[0]
    out = np.empty(n)
    for i in range(n):
        if half_width > 0.0:
            f = 0.5 - z[i] / (2.0 * half_width)
            out[i] = min(1.0, max(0.0, f))
        else:
            out[i] = 1.0 if z[i] < 0.0 else (0.0 if z[i] > 0.0 else 0.5)
    return out


@numba.njit(cache=True)
def net_weight_kernel(
    mass_per_length: float,
    area: float,
    gravity: float,
    water_density: float,
    air_density: float,
    wet_fraction: FloatArray,
) -> FloatArray:
    """Net weight per unit length W = (m − ρA) g for each wet fraction, N/m (positive sinks).

    Parameters
    ----------
    wet_fraction : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    n = wet_fraction.shape[0]
    out = np.empty(n)
    for i in range(n):
        rho = air_density + wet_fraction[i] * (water_density - air_density)
        out[i] = (mass_per_length - rho * area) * gravity
    return out


@numba.njit(cache=True)
def added_mass_kernel(
    added_mass_coefficient: float,
    area: float,
    water_density: float,
    air_density: float,
    wet_fraction: FloatArray,
) -> FloatArray:
    """Normal added mass per unit length C_a ρ A for each wet fraction, kg/m.

    Same rule as :meth:`CableLoads.added_mass` (ρ = ρ_a + F (ρ_w − ρ_a)), callable from
    compiled code.

    Parameters
    ----------
    wet_fraction : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    n = wet_fraction.shape[0]
    out = np.empty(n)
    for i in range(n):
        rho = air_density + wet_fraction[i] * (water_density - air_density)
        out[i] = added_mass_coefficient * rho * area
    return out


@numba.njit(cache=True)
def drag_kernel(
    density: FloatArray,
    diameter: float,
    drag_normal: float,
    drag_tangential_length: float,
    tangent: FloatArray,
    relative_velocity: FloatArray,
    stretch_factor: FloatArray,
) -> FloatArray:
    """Morison drag per unit unstretched length, cross-flow form (DA-6), global frame.

    f = ½ρ [C_n d |V_rN| V_rN + C_t ℓ_t |V_rt| V_rt t] · √(1+ε), where V_rN is the part of the
    relative velocity normal to the tangent and ℓ_t = C_t-reference length (πd or d).

    Parameters
    ----------
    density : ndarray, shape (n,)
        Fluid density at each point, kg/m³.
    diameter : float
        d, m.
    drag_normal : float
        C_n.
    drag_tangential_length : float
        C_t multiplied by its reference length (C_t·πd or C_t·d), m.
    tangent : ndarray, shape (n, 3)
        Unit tangents.
    relative_velocity : ndarray, shape (n, 3)
        Fluid velocity minus cable velocity, m/s.
    stretch_factor : ndarray, shape (n,)
        √(1+ε) (ones for an inextensible evaluation).

    Returns
    -------
    ndarray, shape (n, 3)
        Drag force per unit unstretched length, N/m.
    """
    n = tangent.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        tx = tangent[i, 0]
        ty = tangent[i, 1]
        tz = tangent[i, 2]
        vx = relative_velocity[i, 0]
        vy = relative_velocity[i, 1]
        vz = relative_velocity[i, 2]
        vt = vx * tx + vy * ty + vz * tz
        nx = vx - vt * tx
        ny = vy - vt * ty
        nz = vz - vt * tz
        vn = math.sqrt(nx * nx + ny * ny + nz * nz)
        half_rho = 0.5 * density[i] * stretch_factor[i]
        cn = half_rho * drag_normal * diameter * vn
        ct = half_rho * drag_tangential_length * abs(vt)
        out[i, 0] = cn * nx + ct * vt * tx
        out[i, 1] = cn * ny + ct * vt * ty
        out[i, 2] = cn * nz + ct * vt * tz
    return out


@numba.njit(cache=True)
def drag_kernel_material(
    density: FloatArray,
    diameter: float,
    drag_normal: float,
    drag_binormal: float,
    drag_tangential_length: float,
    tangent: FloatArray,
    normal: FloatArray,
    binormal: FloatArray,
    relative_velocity: FloatArray,
    stretch_factor: FloatArray,
    componentwise: bool,
) -> FloatArray:
    """Morison drag with separate C_n and C_b in the material frame (DA-6 options).

    Cross-flow: f_n = ½ρC_n d V_rN V_rn, f_b = ½ρC_b d V_rN V_rb; component-wise uses |V_rn| V_rn
    and |V_rb| V_rb instead. Arrays as in :func:`drag_kernel`, plus ``normal`` and ``binormal``
    (n, 3), the material-frame unit vectors.

    Returns
    -------
    ndarray, shape (n, 3)
        Drag per unit unstretched length, global frame, N/m.
    """
    n = tangent.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        vt = 0.0
        vn = 0.0
        vb = 0.0
        for k in range(3):
            vt += relative_velocity[i, k] * tangent[i, k]
            vn += relative_velocity[i, k] * normal[i, k]
            vb += relative_velocity[i, k] * binormal[i, k]
        vN = math.sqrt(vn * vn + vb * vb)
        half_rho = 0.5 * density[i] * stretch_factor[i]
        if componentwise:
            fn = half_rho * drag_normal * diameter * abs(vn) * vn
            fb = half_rho * drag_binormal * diameter * abs(vb) * vb
        else:
            fn = half_rho * drag_normal * diameter * vN * vn
            fb = half_rho * drag_binormal * diameter * vN * vb
        ft = half_rho * drag_tangential_length * abs(vt) * vt
        for k in range(3):
            out[i, k] = ft * tangent[i, k] + fn * normal[i, k] + fb * binormal[i, k]
    return out


# ---------------------------------------------------------------------------------------
# the bound interface every method uses
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CableLoads:
    """External loads of one cable in one environment, vectorised over points.

    Parameters
    ----------
    cable : CableProperties
    environment : Environment
    """

    cable: CableProperties
    environment: Environment

    # -- media -----------------------------------------------------------------------
    def density(self, wet_fraction: FloatArray) -> FloatArray:
        """Fluid density for wet fractions, kg/m³; shape (n,)."""
        return self.environment.density(wet_fraction)

    # -- weight and buoyancy ---------------------------------------------------------
    def net_weight(self, wet_fraction: FloatArray) -> FloatArray:
        """Net weight W per unit length (positive downward), N/m.

        Parameters
        ----------
        wet_fraction : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
        """
        env = self.environment
        return net_weight_kernel(
            self.cable.mass_per_length,
            self.cable.area,
            env.gravity,
            env.water_density,
            env.air_density,
            np.ascontiguousarray(wet_fraction, dtype=float),
        )

    def weight_force(self, wet_fraction: FloatArray) -> FloatArray:
        """Weight plus buoyancy per unit length as global vectors, N/m; shape (n, 3)."""
        w = self.net_weight(wet_fraction)
        out = np.zeros((w.shape[0], 3))
        out[:, 2] = -w
        return out

    # -- inertia ---------------------------------------------------------------------
    def added_mass(self, wet_fraction: FloatArray) -> FloatArray:
        """Normal added mass per unit length C_a ρ A, kg/m; shape (n,)."""
        return self.cable.added_mass * self.cable.area * self.density(wet_fraction)

    def normal_inertia(self, wet_fraction: FloatArray) -> FloatArray:
        """μ_n = m + C_a ρ A, kg/m; shape (n,)."""
        return self.cable.mass_per_length + self.added_mass(wet_fraction)

    # -- drag ------------------------------------------------------------------------
    def drag_in(
        self,
        density: FloatArray,
        tangent: FloatArray,
        relative_velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
        binormal: FloatArray | None = None,
    ) -> FloatArray:
        """Drag per unit unstretched length in a medium of given density, N/m.

        Parameters
        ----------
        density : ndarray, shape (n,)
        tangent : ndarray, shape (n, 3)
        relative_velocity : ndarray, shape (n, 3)
            Fluid velocity minus cable velocity, m/s.
        strain : ndarray, shape (n,), optional
            Axial strain ε; the drag scales with √(1+ε). Omitted: ε = 0.
        normal, binormal : ndarray, shape (n, 3), optional
            Material frame; needed only when C_b ≠ C_n or the component-wise law is chosen.

        Returns
        -------
        ndarray, shape (n, 3)
        """
        c = self.cable
        tangent = np.ascontiguousarray(tangent, dtype=float).reshape(-1, 3)
        vr = np.ascontiguousarray(relative_velocity, dtype=float).reshape(-1, 3)
        n = tangent.shape[0]
        rho = np.ascontiguousarray(np.broadcast_to(np.asarray(density, dtype=float), (n,)))
        stretch = (
            np.ones(n) if strain is None else np.sqrt(1.0 + np.broadcast_to(np.asarray(strain, dtype=float), (n,)))
        )
        ct_len = c.drag_tangential * c.tangential_drag_length
        anisotropic = c.drag_binormal != c.drag_normal or c.drag_law == "componentwise"
        if not anisotropic:
            return drag_kernel(rho, c.diameter, c.drag_normal, ct_len, tangent, vr, np.ascontiguousarray(stretch))
        if normal is None or binormal is None:
            raise ValueError(
                "drag with drag_binormal != drag_normal or drag_law = 'componentwise' needs the material frame"
            )
        return drag_kernel_material(
            rho,
            c.diameter,
            c.drag_normal,
            c.drag_binormal,
            ct_len,
            tangent,
            np.ascontiguousarray(normal, dtype=float).reshape(-1, 3),
            np.ascontiguousarray(binormal, dtype=float).reshape(-1, 3),
            vr,
            np.ascontiguousarray(stretch),
            c.drag_law == "componentwise",
        )

    def drag(
        self,
        t: float,
        wet_fraction: FloatArray,
        tangent: FloatArray,
        velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
        binormal: FloatArray | None = None,
    ) -> FloatArray:
        """Drag per unit unstretched length with partial submergence, N/m.

        F·D(ρ_w, U_c(t) − V) + (1−F)·D(ρ_a, −V), see the module docstring.

        Parameters
        ----------
        t : float
            Time, s (for the current ramp).
        wet_fraction : ndarray, shape (n,)
        tangent : ndarray, shape (n, 3)
        velocity : ndarray, shape (n, 3)
            Cable (material) velocity, m/s.
        strain, normal, binormal : see :meth:`drag_in`.

        Returns
        -------
        ndarray, shape (n, 3)
        """
        env = self.environment
        wet = np.asarray(wet_fraction, dtype=float).reshape(-1)
        v = np.asarray(velocity, dtype=float).reshape(-1, 3)
        n = v.shape[0]
        wet = np.broadcast_to(wet, (n,))
        out = np.zeros((n, 3))
        if np.any(wet > 0.0):
            uc = env.current.at(t)
            dw = self.drag_in(np.full(n, env.water_density), tangent, uc[None, :] - v, strain, normal, binormal)
            out += wet[:, None] * dw
        if np.any(wet < 1.0) and env.air_density > 0.0:
            da = self.drag_in(np.full(n, env.air_density), tangent, -v, strain, normal, binormal)
            out += (1.0 - wet)[:, None] * da
        return out

    def distributed_force(
        self,
        t: float,
        wet_fraction: FloatArray,
        tangent: FloatArray,
        velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
        binormal: FloatArray | None = None,
    ) -> FloatArray:
        """Weight, buoyancy and drag per unit unstretched length, N/m; shape (n, 3).

        Added mass is not a force here: it enters each method's inertia through
        :meth:`added_mass` (normal components only).
        """
        return self.weight_force(wet_fraction) + self.drag(t, wet_fraction, tangent, velocity, strain, normal, binormal)


def wet_fraction_of_points(z: FloatArray, half_width: float = 0.0) -> FloatArray:
    """Python wrapper of :func:`point_wet_fraction` for any array-like, shape (n,)."""
    return point_wet_fraction(np.ascontiguousarray(np.asarray(z, dtype=float).reshape(-1)), float(half_width))


def wet_fraction_of_segments(z0: FloatArray, z1: FloatArray) -> FloatArray:
    """Python wrapper of :func:`segment_wet_fraction`, shape (n,)."""
    return segment_wet_fraction(
        np.ascontiguousarray(np.asarray(z0, dtype=float).reshape(-1)),
        np.ascontiguousarray(np.asarray(z1, dtype=float).reshape(-1)),
    )


# ---------------------------------------------------------------------------------------
# rigid bodies (the ROV of the MuJoCo scene): a small, separate addition
# ---------------------------------------------------------------------------------------


def rigid_body_hydro(
    relative_velocity_body: FloatArray,
    wet_fraction: float,
    volume: float,
    drag_area: FloatArray,
    drag_coefficient: float,
    environment: Environment,
) -> tuple[FloatArray, FloatArray]:
    """Buoyancy and quadratic drag of a rigid body (the ROV), per body axis.

    Buoyancy F_B = ρ(F) g V (world +z), ρ(F) = ρ_a + F (ρ_w − ρ_a); drag f_i = −½ ρ(F) C_d A_i |u_i| u_i on each body
    axis i, with u the body's velocity relative to the fluid (body frame).

    Parameters
    ----------
    relative_velocity_body : ndarray, shape (3,)
        Body velocity minus fluid velocity, in the body frame, m/s.
    wet_fraction : float
        Submerged share of the body's volume (0 … 1).
    volume : float
        Displaced volume when fully submerged, m³.
    drag_area : ndarray, shape (3,)
        Projected areas normal to the body x, y, z axes, m².
    drag_coefficient : float
        C_d.
    environment : Environment

    Returns
    -------
    buoyancy_world : ndarray, shape (3,)
        N, world frame.
    drag_body : ndarray, shape (3,)
        N, body frame.
    """
    F = float(min(1.0, max(0.0, wet_fraction)))
    rho = environment.air_density + F * (environment.water_density - environment.air_density)
    buoy = np.array([0.0, 0.0, rho * environment.gravity * volume])
    u = np.asarray(relative_velocity_body, dtype=float)
    drag = -0.5 * rho * drag_coefficient * np.asarray(drag_area, dtype=float) * np.abs(u) * u
    return buoy, drag
