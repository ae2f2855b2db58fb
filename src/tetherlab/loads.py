"""External loads on the tether: weight, buoyancy, Morison drag and added mass.

This module is the single source of truth for external loads; every method (shooting,
lumped mass, box scheme, MuJoCo) and the statics call it. All forces are **per unit
unstretched length** (N/m) in the global frame unless said otherwise (physics.md §2.2).

The cable and medium parameters travel as one record, :class:`LoadParams`, built once from
the Scenario by :func:`load_params` and passed as an argument into compiled kernels. The
combined kernel is :func:`point_load` (one point) and :func:`distributed_load` (a batch);
:class:`CableLoads` is the Python convenience over the same building blocks.

Medium model
------------
A point or segment has a wet fraction F ∈ [0, 1]. Its density is ρ(F) = ρ_a + F (ρ_w − ρ_a)
for weight, buoyancy and added mass. Drag is the wet share of the water drag (relative to the
current) plus the dry share of the air drag (still air): F·D(ρ_w, U_c − V) + (1−F)·D(ρ_a, −V),
which is MoorDyn's partial-submergence rule.

Drag law (DA-6)
---------------
With V_r the relative velocity, V_rt = V_r·t its tangential part and V_rN its normal part,
the drag per unit unstretched length is D(ρ, V_r) = ½ρ √(1+ε) [C_n d |V_rN| V_rN +
C_t ℓ_t |V_rt| V_rt t] (isotropic, cross-flow). With C_b ≠ C_n, or the component-wise law,
the normal part is split on the material frame (n, b = t × n): f_n = ½ρ√(1+ε) C_n d W V_rn,
f_b = ½ρ√(1+ε) C_b d W V_rb, with W = |V_rN| (cross-flow) or W = |V_rn|, |V_rb| (component-wise).
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.cable import CableProperties
from tetherlab.environment import Environment

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------
# the parameter record
# ---------------------------------------------------------------------------------------


class LoadParams(typing.NamedTuple):
    """Cable and medium parameters of the load model, all float64 (one numba type).

    Built once from the Scenario by :func:`load_params`; pass it as an argument into
    compiled kernels. Flags are 1.0 (true) or 0.0 (false).
    """

    mass_per_length: float  #: m, kg/m
    area: float  #: A = π d²/4, m² (displaced area per length)
    diameter: float  #: d, m
    gravity: float  #: g, m/s²
    water_density: float  #: ρ_w, kg/m³
    air_density: float  #: ρ_a, kg/m³
    drag_normal: float  #: C_n
    drag_binormal: float  #: C_b
    drag_tangential_length: float  #: C_t × reference length (πd or d), m
    added_mass_coefficient: float  #: C_a
    anisotropic: float  #: 1.0 when C_b != C_n or drag_law == "componentwise"
    componentwise: float  #: 1.0 for drag_law == "componentwise"
    current_x: float  #: full current velocity, m/s (global frame)
    current_y: float
    current_z: float
    current_ramp_time: float  #: s; 0 = present from the start
    axial_stiffness: float  #: EA, N
    bending_stiffness: float  #: EI, N·m²
    torsional_stiffness: float  #: GJ, N·m²


def load_params(scenario_or_cable: typing.Any, environment: Environment | None = None) -> LoadParams:
    """Build the load record from a Scenario, or from a cable and an environment.

    Parameters
    ----------
    scenario_or_cable : Scenario or CableProperties
        A Scenario (its ``cable`` and ``environment`` are used), or the cable itself.
    environment : Environment, optional
        Required when the first argument is a cable.

    Returns
    -------
    LoadParams
    """
    if environment is None:
        cable: CableProperties = scenario_or_cable.cable
        environment = scenario_or_cable.environment
    else:
        cable = scenario_or_cable
    componentwise = cable.drag_law == "componentwise"
    anisotropic = cable.drag_binormal != cable.drag_normal or componentwise
    u = np.asarray(environment.current.velocity, dtype=float).reshape(3)
    return LoadParams(
        mass_per_length=float(cable.mass_per_length),
        area=float(cable.area),
        diameter=float(cable.diameter),
        gravity=float(environment.gravity),
        water_density=float(environment.water_density),
        air_density=float(environment.air_density),
        drag_normal=float(cable.drag_normal),
        drag_binormal=float(cable.drag_binormal),
        drag_tangential_length=float(cable.drag_tangential * cable.tangential_drag_length),
        added_mass_coefficient=float(cable.added_mass),
        anisotropic=1.0 if anisotropic else 0.0,
        componentwise=1.0 if componentwise else 0.0,
        current_x=float(u[0]),
        current_y=float(u[1]),
        current_z=float(u[2]),
        current_ramp_time=float(environment.current.ramp_time),
        axial_stiffness=float(cable.EA),
        bending_stiffness=float(cable.EI),
        torsional_stiffness=float(cable.GJ),
    )


# ---------------------------------------------------------------------------------------
# building blocks (scalar, compiled): each formula is written once, here
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def medium_density(water_density: float, air_density: float, wet: float) -> float:
    """ρ(F) = ρ_a + F (ρ_w − ρ_a), kg/m³, for a wet fraction F ∈ [0, 1]."""
    return air_density + wet * (water_density - air_density)


@numba.njit(cache=True)
def net_weight_per_length(mass_per_length: float, area: float, gravity: float, density: float) -> float:
    """Net weight W = (m − ρA) g in a medium of density ρ, N/m (positive sinks)."""
    return (mass_per_length - density * area) * gravity


@numba.njit(cache=True)
def added_mass_per_length(added_mass_coefficient: float, area: float, density: float) -> float:
    """Normal added mass C_a ρ A, kg/m."""
    return added_mass_coefficient * density * area


@numba.njit(cache=True)
def drag_crossflow(
    density: float,
    diameter: float,
    drag_normal: float,
    drag_tangential_length: float,
    tx: float,
    ty: float,
    tz: float,
    vx: float,
    vy: float,
    vz: float,
    stretch: float,
) -> tuple[float, float, float]:
    """Isotropic cross-flow Morison drag at one point, N/m (global frame).

    f = ½ρ√(1+ε) [C_n d |V_rN| V_rN + C_t ℓ_t |V_rt| V_rt t]; (t) unit tangent, (v) the
    relative velocity (fluid minus cable), m/s, ``stretch`` = √(1+ε).
    """
    vt = vx * tx + vy * ty + vz * tz
    nx = vx - vt * tx
    ny = vy - vt * ty
    nz = vz - vt * tz
    vn = math.sqrt(nx * nx + ny * ny + nz * nz)
    half_rho = 0.5 * density * stretch
    cn = half_rho * drag_normal * diameter * vn
    ct = half_rho * drag_tangential_length * abs(vt)
    return cn * nx + ct * vt * tx, cn * ny + ct * vt * ty, cn * nz + ct * vt * tz


@numba.njit(cache=True)
def drag_material(
    density: float,
    diameter: float,
    drag_normal: float,
    drag_binormal: float,
    drag_tangential_length: float,
    componentwise: bool,
    tx: float,
    ty: float,
    tz: float,
    nx: float,
    ny: float,
    nz: float,
    bx: float,
    by: float,
    bz: float,
    vx: float,
    vy: float,
    vz: float,
    stretch: float,
) -> tuple[float, float, float]:
    """Material-frame Morison drag at one point (separate C_n, C_b; DA-6 options), N/m.

    Cross-flow: f_n = ½ρ√(1+ε) C_n d |V_rN| V_rn, f_b likewise with C_b; component-wise uses
    |V_rn| V_rn and |V_rb| V_rb. (t, n, b) is the material frame, (v) the relative velocity.
    """
    vt = vx * tx + vy * ty + vz * tz
    vn = vx * nx + vy * ny + vz * nz
    vb = vx * bx + vy * by + vz * bz
    vN = math.sqrt(vn * vn + vb * vb)
    half_rho = 0.5 * density * stretch
    if componentwise:
        fn = half_rho * drag_normal * diameter * abs(vn) * vn
        fb = half_rho * drag_binormal * diameter * abs(vb) * vb
    else:
        fn = half_rho * drag_normal * diameter * vN * vn
        fb = half_rho * drag_binormal * diameter * vN * vb
    ft = half_rho * drag_tangential_length * abs(vt) * vt
    return (
        ft * tx + fn * nx + fb * bx,
        ft * ty + fn * ny + fb * by,
        ft * tz + fn * nz + fb * bz,
    )


# ---------------------------------------------------------------------------------------
# the combined kernel
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def current_at(p: LoadParams, t: float) -> tuple[float, float, float]:
    """Current velocity at time t, m/s: linear ramp from 0 at t = 0 over ``current_ramp_time``."""
    f = 1.0
    if p.current_ramp_time > 0.0:
        f = min(1.0, max(0.0, t / p.current_ramp_time))
    return f * p.current_x, f * p.current_y, f * p.current_z


@numba.njit(cache=True)
def _drag_in(
    p: LoadParams, density: float, tx: float, ty: float, tz: float, nx: float, ny: float, nz: float,
    vx: float, vy: float, vz: float, stretch: float,
) -> tuple[float, float, float]:
    """D(ρ, V_r) with the record's drag law (isotropic or material frame, b = t × n)."""
    if p.anisotropic != 0.0:
        bx = ty * nz - tz * ny
        by = tz * nx - tx * nz
        bz = tx * ny - ty * nx
        return drag_material(
            density, p.diameter, p.drag_normal, p.drag_binormal, p.drag_tangential_length,
            p.componentwise != 0.0, tx, ty, tz, nx, ny, nz, bx, by, bz, vx, vy, vz, stretch,
        )
    return drag_crossflow(density, p.diameter, p.drag_normal, p.drag_tangential_length, tx, ty, tz, vx, vy, vz, stretch)


@numba.njit(cache=True)
def point_drag(
    p: LoadParams, ux: float, uy: float, uz: float, wet: float, tx: float, ty: float, tz: float,
    vx: float, vy: float, vz: float, stretch: float, nx: float, ny: float, nz: float,
) -> tuple[float, float, float]:
    """Drag with partial submergence, F·D(ρ_w, U_c − V) + (1 − F)·D(ρ_a, −V), N/m: (fx, fy, fz);
    arguments as in :func:`point_load`."""
    if wet == 1.0:  # wholly in water (or, below, in air): the other share is exactly 0, the same sum
        return _drag_in(p, p.water_density, tx, ty, tz, nx, ny, nz, ux - vx, uy - vy, uz - vz, stretch)
    if wet == 0.0:
        return _drag_in(p, p.air_density, tx, ty, tz, nx, ny, nz, -vx, -vy, -vz, stretch)
    wx, wy, wz = _drag_in(p, p.water_density, tx, ty, tz, nx, ny, nz, ux - vx, uy - vy, uz - vz, stretch)
    ax, ay, az = _drag_in(p, p.air_density, tx, ty, tz, nx, ny, nz, -vx, -vy, -vz, stretch)
    dry = 1.0 - wet
    return wet * wx + dry * ax, wet * wy + dry * ay, wet * wz + dry * az


@numba.njit(cache=True)
def point_weight(p: LoadParams, wet: float) -> tuple[float, float]:
    """(net weight W = (m − ρ(F)A) g in N/m, positive downward; added mass C_a ρ(F) A in kg/m)."""
    rho = medium_density(p.water_density, p.air_density, wet)
    return (
        net_weight_per_length(p.mass_per_length, p.area, p.gravity, rho),
        added_mass_per_length(p.added_mass_coefficient, p.area, rho),
    )


@numba.njit(cache=True)
def point_load(
    p: LoadParams, ux: float, uy: float, uz: float, wet: float, tx: float, ty: float, tz: float,
    vx: float, vy: float, vz: float, stretch: float, nx: float, ny: float, nz: float,
) -> tuple[float, float, float, float]:
    """Distributed external load and normal added mass at one point.

    Parameters
    ----------
    p : LoadParams
    ux, uy, uz : float
        Current velocity, m/s (``current_at(p, t)``).
    wet : float
        Wet fraction F ∈ [0, 1].
    tx, ty, tz : float
        Unit tangent.
    vx, vy, vz : float
        Material (cable) velocity, m/s.
    stretch : float
        √(1+ε) (1 for an inextensible evaluation).
    nx, ny, nz : float
        Material normal; used only when ``p.anisotropic`` (the binormal is t × n).

    Returns
    -------
    fx, fy, fz : float
        Force per unit unstretched length, N/m, global frame: net weight (m − ρ(F)A) g
        downward plus F·D(ρ_w, U_c − V) + (1 − F)·D(ρ_a, −V).
    added_mass : float
        Normal added mass per unit length C_a ρ(F) A, kg/m.
    """
    w, ma = point_weight(p, wet)
    fx, fy, fz = point_drag(p, ux, uy, uz, wet, tx, ty, tz, vx, vy, vz, stretch, nx, ny, nz)
    return fx, fy, fz - w, ma


@numba.njit(cache=True)
def distributed_load(
    p: LoadParams,
    t: float,
    wet: FloatArray,
    tangent: FloatArray,
    velocity: FloatArray,
    stretch: FloatArray,
    normal: FloatArray,
    force_out: FloatArray,
    added_mass_out: FloatArray,
    include_drag: bool = True,
) -> None:
    """:func:`point_load` over n points or segments, written into the output arrays.

    Parameters
    ----------
    p : LoadParams
    t : float
        Time, s (for the current ramp).
    wet : ndarray, shape (n,)
        Wet fractions.
    tangent : ndarray, shape (n, 3)
        Unit tangents.
    velocity : ndarray, shape (n, 3)
        Material velocities, m/s.
    stretch : ndarray, shape (n,)
        √(1+ε).
    normal : ndarray, shape (n, 3) or (0, 3)
        Material normals; may be empty when ``p.anisotropic == 0``.
    force_out : ndarray, shape (n, 3)
        Output: force per unit unstretched length, N/m.
    added_mass_out : ndarray, shape (n,)
        Output: normal added mass per unit length, kg/m.
    include_drag : bool
        False gives weight, buoyancy and added mass only (tangent, velocity unused).
    """
    ux, uy, uz = current_at(p, t)
    has_normal = normal.shape[0] > 0
    for i in range(wet.shape[0]):
        w, ma = point_weight(p, wet[i])
        fx = 0.0
        fy = 0.0
        fz = 0.0
        if include_drag:
            nx = normal[i, 0] if has_normal else 0.0
            ny = normal[i, 1] if has_normal else 0.0
            nz = normal[i, 2] if has_normal else 0.0
            fx, fy, fz = point_drag(
                p, ux, uy, uz, wet[i], tangent[i, 0], tangent[i, 1], tangent[i, 2],
                velocity[i, 0], velocity[i, 1], velocity[i, 2], stretch[i], nx, ny, nz,
            )
        force_out[i, 0] = fx
        force_out[i, 1] = fy
        force_out[i, 2] = fz - w
        added_mass_out[i] = ma


# ---------------------------------------------------------------------------------------
# wet fractions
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
        1 for a segment fully in water, 0 fully in air, linear share otherwise."""
    out = np.empty(z0.shape[0])
    for i in range(z0.shape[0]):
        out[i] = segment_wet_fraction_at(z0[i], z1[i])
    return out


@numba.njit(cache=True)
def segment_wet_fraction_at(z0: float, z1: float) -> float:
    """:func:`segment_wet_fraction` of one segment from its end heights, m (scalar, no allocation)."""
    if z0 <= 0.0 and z1 <= 0.0:
        return 1.0
    return 0.0 if z0 >= 0.0 and z1 >= 0.0 else -min(z0, z1) / abs(z1 - z0)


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


# ---------------------------------------------------------------------------------------
# batch drag over arrays (CableLoads.drag_in and the tests of the drag laws): loops over the
# point formulas above, no formula of their own
# ---------------------------------------------------------------------------------------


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
    """Isotropic cross-flow drag (:func:`drag_crossflow`) over n points, N/m; shape (n, 3).

    ``density`` (n,) kg/m³, ``tangent`` and ``relative_velocity`` (n, 3), ``stretch_factor``
    (n,) = √(1+ε). Prefer :func:`point_load` / :func:`distributed_load`.
    """
    n = tangent.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = drag_crossflow(
            density[i], diameter, drag_normal, drag_tangential_length,
            tangent[i, 0], tangent[i, 1], tangent[i, 2],
            relative_velocity[i, 0], relative_velocity[i, 1], relative_velocity[i, 2], stretch_factor[i],
        )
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
    """Material-frame drag (:func:`drag_material`) over n points, N/m; shape (n, 3).

    Arrays as in :func:`drag_kernel`, plus ``normal`` and ``binormal`` (n, 3).
    Prefer :func:`point_load` / :func:`distributed_load`.
    """
    n = tangent.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = drag_material(
            density[i], diameter, drag_normal, drag_binormal, drag_tangential_length, componentwise,
            tangent[i, 0], tangent[i, 1], tangent[i, 2], normal[i, 0], normal[i, 1], normal[i, 2],
            binormal[i, 0], binormal[i, 1], binormal[i, 2],
            relative_velocity[i, 0], relative_velocity[i, 1], relative_velocity[i, 2], stretch_factor[i],
        )
    return out


@numba.njit(cache=True)
def _drag_batch(
    p: LoadParams, t: float, wet: FloatArray, tangent: FloatArray, velocity: FloatArray, stretch: FloatArray,
    normal: FloatArray, out: FloatArray,
) -> None:
    """:func:`point_drag` over n points into ``out`` (n, 3)."""
    ux, uy, uz = current_at(p, t)
    has_normal = normal.shape[0] > 0
    for i in range(wet.shape[0]):
        nx = normal[i, 0] if has_normal else 0.0
        ny = normal[i, 1] if has_normal else 0.0
        nz = normal[i, 2] if has_normal else 0.0
        out[i, 0], out[i, 1], out[i, 2] = point_drag(
            p, ux, uy, uz, wet[i], tangent[i, 0], tangent[i, 1], tangent[i, 2],
            velocity[i, 0], velocity[i, 1], velocity[i, 2], stretch[i], nx, ny, nz,
        )


# ---------------------------------------------------------------------------------------
# the Python convenience over the same kernels
# ---------------------------------------------------------------------------------------


def _vec(a: typing.Any, n: int | None = None) -> FloatArray:
    out = np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, 3))
    if n is not None and out.shape[0] != n:
        out = np.ascontiguousarray(np.broadcast_to(out, (n, 3)))
    return out


def _col(a: typing.Any, n: int) -> FloatArray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float).reshape(-1), (n,)))


@dataclass(frozen=True)
class CableLoads:
    """External loads of one cable in one environment, vectorised over points.

    A Python convenience over :func:`distributed_load` and its building blocks (same
    formulas, same :class:`LoadParams`).

    Parameters
    ----------
    cable : CableProperties
    environment : Environment
    """

    cable: CableProperties
    environment: Environment

    @cached_property
    def params(self) -> LoadParams:
        """The load record of this cable and environment (built once)."""
        return load_params(self.cable, self.environment)

    # -- weight, buoyancy, inertia -----------------------------------------------------
    def _weight_and_added_mass(self, wet_fraction: FloatArray) -> tuple[FloatArray, FloatArray]:
        wet = np.ascontiguousarray(np.asarray(wet_fraction, dtype=float).reshape(-1))
        n = wet.shape[0]
        force = np.empty((n, 3))
        added = np.empty(n)
        empty = np.zeros((0, 3))
        distributed_load(self.params, 0.0, wet, empty, empty, np.ones(n), empty, force, added, False)
        return force, added

    def net_weight(self, wet_fraction: FloatArray) -> FloatArray:
        """Net weight W per unit length (positive downward), N/m; shape (n,)."""
        return -self._weight_and_added_mass(wet_fraction)[0][:, 2]

    def weight_force(self, wet_fraction: FloatArray) -> FloatArray:
        """Weight plus buoyancy per unit length as global vectors, N/m; shape (n, 3)."""
        return self._weight_and_added_mass(wet_fraction)[0]

    def added_mass(self, wet_fraction: FloatArray) -> FloatArray:
        """Normal added mass per unit length C_a ρ(F) A, kg/m; shape (n,)."""
        return self._weight_and_added_mass(wet_fraction)[1]

    def normal_inertia(self, wet_fraction: FloatArray) -> FloatArray:
        """μ_n = m + C_a ρ(F) A, kg/m; shape (n,)."""
        return self.cable.mass_per_length + self.added_mass(wet_fraction)

    # -- drag ------------------------------------------------------------------------
    def _frame(self, n: int, normal: FloatArray | None) -> FloatArray:
        if self.params.anisotropic == 0.0:
            return np.zeros((0, 3))
        if normal is None:
            raise ValueError(
                "drag with drag_binormal != drag_normal or drag_law = 'componentwise' needs the material frame"
            )
        return _vec(normal, n)

    def drag_in(
        self,
        density: FloatArray,
        tangent: FloatArray,
        relative_velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
        binormal: FloatArray | None = None,
    ) -> FloatArray:
        """Drag D(ρ, V_r) per unit unstretched length in a medium of given density, N/m.

        Parameters
        ----------
        density : ndarray, shape (n,)
        tangent : ndarray, shape (n, 3)
        relative_velocity : ndarray, shape (n, 3)
            Fluid velocity minus cable velocity, m/s.
        strain : ndarray, shape (n,), optional
            Axial strain ε; the drag scales with √(1+ε). Omitted: ε = 0.
        normal, binormal : ndarray, shape (n, 3), optional
            Material frame; needed only when C_b ≠ C_n or the component-wise law is chosen
            (the binormal defaults to t × n).

        Returns
        -------
        ndarray, shape (n, 3)
        """
        p = self.params
        tangent = _vec(tangent)
        n = tangent.shape[0]
        vr = _vec(relative_velocity, n)
        rho = _col(density, n)
        stretch = np.ones(n) if strain is None else np.sqrt(1.0 + _col(strain, n))
        if p.anisotropic == 0.0:
            return drag_kernel(rho, p.diameter, p.drag_normal, p.drag_tangential_length, tangent, vr, stretch)
        nor = self._frame(n, normal)
        bin_ = np.cross(tangent, nor) if binormal is None else _vec(binormal, n)
        return drag_kernel_material(
            rho, p.diameter, p.drag_normal, p.drag_binormal, p.drag_tangential_length,
            tangent, nor, np.ascontiguousarray(bin_), vr, stretch, p.componentwise != 0.0,
        )

    def drag(
        self,
        t: float,
        wet_fraction: FloatArray,
        tangent: FloatArray,
        velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
    ) -> FloatArray:
        """Drag per unit unstretched length with partial submergence (:func:`point_drag`), N/m.

        Parameters
        ----------
        t : float
            Time, s (for the current ramp).
        wet_fraction : ndarray, shape (n,)
        tangent : ndarray, shape (n, 3)
        velocity : ndarray, shape (n, 3)
            Cable (material) velocity, m/s.
        strain : ndarray, shape (n,), optional
            Axial strain ε (drag ∝ √(1+ε)).
        normal : ndarray, shape (n, 3), optional
            Material normal (needed for anisotropic drag; the binormal is t × n).

        Returns
        -------
        ndarray, shape (n, 3)
        """
        v = _vec(velocity)
        n = v.shape[0]
        tan = _vec(tangent, n)
        wet = _col(wet_fraction, n)
        stretch = np.ones(n) if strain is None else np.sqrt(1.0 + _col(strain, n))
        out = np.empty((n, 3))
        _drag_batch(self.params, float(t), wet, tan, v, stretch, self._frame(n, normal), out)
        return out

    def distributed_force(
        self,
        t: float,
        wet_fraction: FloatArray,
        tangent: FloatArray,
        velocity: FloatArray,
        strain: FloatArray | None = None,
        normal: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Weight, buoyancy and drag (N/m, shape (n, 3)) and added mass (kg/m, shape (n,)).

        :func:`distributed_load` for Python callers; arguments as in :meth:`drag`.
        """
        v = _vec(velocity)
        n = v.shape[0]
        wet = _col(wet_fraction, n)
        stretch = np.ones(n) if strain is None else np.sqrt(1.0 + _col(strain, n))
        force = np.empty((n, 3))
        added = np.empty(n)
        distributed_load(self.params, float(t), wet, _vec(tangent, n), v, stretch, self._frame(n, normal), force, added)
        return force, added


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
# rigid bodies (tetherlab.vehicle, the MuJoCo ROV): the cable's ρ(F) and drag rules per axis
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def body_drag(
    density: float, cda_x: float, cda_y: float, cda_z: float, R: FloatArray, wx: float, wy: float, wz: float
) -> tuple[float, float, float]:
    """Quadratic drag of a rigid body, N (world): f = R diag(½ρ C_i A_i |u_i|) u, u = Rᵀ w; ``R``
    (3, 3) body → world, ``cda_i`` = C_i A_i per body axis (m²), w = fluid minus body velocity (m/s)."""
    ux = R[0, 0] * wx + R[1, 0] * wy + R[2, 0] * wz
    uy = R[0, 1] * wx + R[1, 1] * wy + R[2, 1] * wz
    uz = R[0, 2] * wx + R[1, 2] * wy + R[2, 2] * wz
    h = 0.5 * density
    fx, fy, fz = h * cda_x * abs(ux) * ux, h * cda_y * abs(uy) * uy, h * cda_z * abs(uz) * uz
    return (R[0, 0] * fx + R[0, 1] * fy + R[0, 2] * fz, R[1, 0] * fx + R[1, 1] * fy + R[1, 2] * fz,
            R[2, 0] * fx + R[2, 1] * fy + R[2, 2] * fz)


@numba.njit(cache=True)
def body_load(
    p: LoadParams, t: float, wet: float, mass: float, volume: float, cda_x: float, cda_y: float, cda_z: float,
    R: FloatArray, vx: float, vy: float, vz: float,
) -> tuple[float, float, float]:
    """External load on a rigid body, N (world): weight, buoyancy and drag (no thrust, no tether).

    (ρ(F) V − m) g upward plus F·D_b(ρ_w, U_c − V) + (1 − F)·D_b(ρ_a, −V), the cable's rule
    (:func:`point_drag`) with D_b of :func:`body_drag`. ``wet`` = F ∈ [0, 1]; ``mass`` kg; ``volume``
    m³ (fully submerged); ``cda_*`` m²; ``R`` (3, 3) body → world; (vx, vy, vz) body velocity, m/s;
    ``t`` s (current ramp)."""
    ux, uy, uz = current_at(p, t)
    ax, ay, az = body_drag(p.water_density, cda_x, cda_y, cda_z, R, ux - vx, uy - vy, uz - vz)
    bx, by, bz = body_drag(p.air_density, cda_x, cda_y, cda_z, R, -vx, -vy, -vz)
    rho = medium_density(p.water_density, p.air_density, wet)
    dry = 1.0 - wet
    return wet * ax + dry * bx, wet * ay + dry * by, wet * az + dry * bz + (rho * volume - mass) * p.gravity


def rigid_body_hydro(
    relative_velocity_body: FloatArray, wet_fraction: float, volume: float, drag_area: FloatArray,
    drag_coefficient: float, environment: Environment,
) -> tuple[FloatArray, FloatArray]:
    """Buoyancy and quadratic drag of a rigid body (the MuJoCo scene's ROV), per body axis.

    Buoyancy F_B = ρ(F) g V (world +z), ρ(F) = ρ_a + F (ρ_w − ρ_a) (:func:`medium_density`);
    drag f_i = −½ ρ(F) C_d A_i |u_i| u_i on each body axis i (one C_d; :func:`body_load` is the
    compiled per-axis form with the partial-submergence drag rule).

    Parameters
    ----------
    relative_velocity_body : ndarray, shape (3,)
        Body velocity minus fluid velocity, body frame, m/s.
    wet_fraction, volume : float
        Submerged share of the volume (0 … 1); displaced volume fully submerged, m³.
    drag_area : ndarray, shape (3,)
        Projected areas normal to the body x, y, z axes, m².
    drag_coefficient : float
    environment : Environment

    Returns
    -------
    buoyancy_world : ndarray, shape (3,)
        N, world frame.
    drag_body : ndarray, shape (3,)
        N, body frame.
    """
    F = float(min(1.0, max(0.0, wet_fraction)))
    rho = medium_density(environment.water_density, environment.air_density, F)
    buoy = np.array([0.0, 0.0, rho * environment.gravity * volume])
    u = np.asarray(relative_velocity_body, dtype=float)
    drag = -0.5 * rho * drag_coefficient * np.asarray(drag_area, dtype=float) * np.abs(u) * u
    return buoy, drag
