"""Local frames along the cable and the projection of internal loads onto them.

Conventions (physics.md §1.3): the tangent t points from the vehicle (s = 0) toward the winch;
the geometric frame at zero twist is b0 = t × ẑ / |t × ẑ| (horizontal) and n0 = b0 × t (the
"upward" normal in the vertical plane); the material frame turns (n0, b0) through the twist γ
about t: n = cγ n0 + sγ b0, b = −sγ n0 + cγ b0. Euler angles: φ = asin(t_z) (elevation),
θ = atan2(−t_x, t_y) (azimuth from +y).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: fallback horizontal axis for a vertical tangent (gimbal lock)
_VERTICAL_FALLBACK = np.array([1.0, 0.0, 0.0])


def unit(v: FloatArray) -> FloatArray:
    """Normalise vectors along the last axis; shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def geometric_frame(tangent: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Zero-twist normal and bi-normal (n0, b0) for unit tangents.

    Parameters
    ----------
    tangent : ndarray, shape (..., 3)

    Returns
    -------
    n0, b0 : ndarray, shape (..., 3)
        For a vertical tangent b0 falls back to the x axis (made orthogonal to t).
    """
    t = unit(tangent)
    b0 = np.cross(t, np.array([0.0, 0.0, 1.0]))
    norm = np.linalg.norm(b0, axis=-1, keepdims=True)
    vertical = norm[..., 0] < 1e-12
    fallback = _VERTICAL_FALLBACK - np.sum(_VERTICAL_FALLBACK * t, axis=-1, keepdims=True) * t
    b0 = np.where(vertical[..., None], fallback, b0)
    b0 = unit(b0)
    n0 = np.cross(b0, t)
    return n0, b0


def material_frame(tangent: FloatArray, twist: FloatArray | float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Material normal and bi-normal (n, b) turned by the twist γ about t.

    Parameters
    ----------
    tangent : ndarray, shape (..., 3)
    twist : float or ndarray, shape (...)
        γ, rad.

    Returns
    -------
    n, b : ndarray, shape (..., 3)
    """
    n0, b0 = geometric_frame(tangent)
    g = np.asarray(twist, dtype=float)[..., None]
    c, s = np.cos(g), np.sin(g)
    return c * n0 + s * b0, -s * n0 + c * b0


def euler_angles(tangent: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Azimuth θ (from +y, anticlockwise about z) and elevation φ of unit tangents, rad.

    Parameters
    ----------
    tangent : ndarray, shape (..., 3)

    Returns
    -------
    theta, phi : ndarray, shape (...)
    """
    t = unit(tangent)
    phi = np.arcsin(np.clip(t[..., 2], -1.0, 1.0))
    theta = np.arctan2(-t[..., 0], t[..., 1])
    return theta, phi


def tangent_from_angles(theta: FloatArray, phi: FloatArray) -> FloatArray:
    """Unit tangent from azimuth and elevation (inverse of :func:`euler_angles`); shape (..., 3)."""
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    return np.stack([-np.cos(phi) * np.sin(theta), np.cos(phi) * np.cos(theta), np.sin(phi)], axis=-1)


def project_loads(
    force: FloatArray, moment: FloatArray, tangent: FloatArray, twist: FloatArray | float = 0.0
) -> dict[str, FloatArray]:
    """Internal force and moment (global vectors) → the six material-frame components.

    Parameters
    ----------
    force : ndarray, shape (..., 3)
        Internal force F exerted by the part (s, ℓ] on [0, s], N.
    moment : ndarray, shape (..., 3)
        Internal moment M, same convention, N·m.
    tangent : ndarray, shape (..., 3)
    twist : float or ndarray, shape (...)
        γ, rad.

    Returns
    -------
    dict
        ``tension``, ``shear_normal``, ``shear_binormal``, ``moment_torsion``,
        ``moment_normal``, ``moment_binormal``, each of shape (...).
    """
    t = unit(tangent)
    n, b = material_frame(t, twist)
    F = np.asarray(force, dtype=float)
    M = np.asarray(moment, dtype=float)
    return {
        "tension": np.sum(F * t, axis=-1),
        "shear_normal": np.sum(F * n, axis=-1),
        "shear_binormal": np.sum(F * b, axis=-1),
        "moment_torsion": np.sum(M * t, axis=-1),
        "moment_normal": np.sum(M * n, axis=-1),
        "moment_binormal": np.sum(M * b, axis=-1),
    }


def to_geometric_frame(normal: FloatArray, binormal: FloatArray, twist: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Material-frame (n, b) components → geometric-frame (n0, b0) components.

    With n = cγ n0 + sγ b0 and b = −sγ n0 + cγ b0, a vector with components (a_n, a_b) has
    a_n0 = cγ a_n − sγ a_b and a_b0 = sγ a_n + cγ a_b. Shapes are broadcast.
    """
    c, s = np.cos(twist), np.sin(twist)
    return c * normal - s * binormal, s * normal + c * binormal
