"""The prescribed ROV target of each MuJoCo step in one compiled call (private to the M4 scene).

The weld target of a step is the prescribed pose at t + B/(K imp) (the weld's lead, read
from the previous constraint solve, so it cannot be tabulated on the step grid before the
run). Evaluating :meth:`tetherlab.motion.Motion.vehicle_position` for one scalar time costs
~13 µs of numpy dispatch per step; :func:`write_target` evaluates the same closed forms of
:class:`tetherlab.motion.Trajectory` with the same floating-point operations in the same order
(``rest``, ``accelerate``, ``uniform``; the roll of :class:`tetherlab.motion.Roll` about the
static lower tangent) and writes ``mocap_pos``/``mocap_quat`` directly. A tabulated path keeps
the general Python path (:func:`target_law` returns None).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.motion import Motion, Roll

FloatArray = NDArray[np.float64]

#: trajectory kinds with a compiled closed form, and their codes
KINDS = {"rest": 0, "accelerate": 1, "uniform": 2}


def target_law(motion: Motion, quaternion: FloatArray | None,
               axis: FloatArray) -> tuple[int, FloatArray, FloatArray] | None:
    """The compiled target's arguments for a scenario's motion, or None (keep the Python path).

    Parameters
    ----------
    motion : Motion
        The scenario's motion (its ``trajectory`` and ``roll``).
    quaternion : ndarray, shape (4,), or None
        The constant target orientation (no roll); None: the vehicle rolls about ``axis``.
    axis : ndarray, shape (3,)
        The roll axis (the static lower tangent, not necessarily of unit length).

    Returns
    -------
    kind : int
        :data:`KINDS` code.
    constants : ndarray, shape (21,)
        t_start (s), acceleration (m/s²), max speed (m/s), the end of the acceleration t_a (s),
        the start position (m, 3), the unit direction (3), the uniform velocity (m/s, 3); then
        the roll: 1 (rolling) or 0, its start (s), rate (rad/s), largest angle (rad), the axis (3)
        and its norm.
    quaternion : ndarray, shape (4,)
        The target orientation without roll.
    """
    traj = getattr(motion, "trajectory", None)
    roll = getattr(motion, "roll", None)
    if traj is None or traj.kind not in KINDS or not isinstance(roll, Roll):
        return None
    if type(motion).vehicle_position is not Motion.vehicle_position or type(motion).roll_angle is not \
            Motion.roll_angle or type(roll).angle is not Roll.angle:
        return None   # a motion with its own path or roll law
    a, vmax = float(traj.acceleration), float(traj.max_speed)
    ta = vmax / a if a > 0 else 0.0   # as Trajectory.travel
    d = traj.direction / np.linalg.norm(traj.direction)   # as Trajectory.position
    ax = np.asarray(axis, float).reshape(3)
    rolling = [0.0 if quaternion is not None else 1.0, float(roll.start), float(roll.rate), float(roll.max_angle)]
    c = np.concatenate([[float(traj.t_start), a, vmax, ta], np.asarray(traj.start_position, float).reshape(3),
                        np.asarray(d, float).reshape(3), np.asarray(traj.velocity, float).reshape(3),
                        rolling, ax, [float(np.linalg.norm(ax))]])
    q = np.asarray(quaternion, float).copy() if quaternion is not None else np.array([1.0, 0.0, 0.0, 0.0])
    return KINDS[traj.kind], c, q


@numba.njit(cache=True)
def write_target(kind: int, c: FloatArray, t: float, quaternion: FloatArray, pos: FloatArray,
                 quat: FloatArray) -> None:
    """The prescribed position at time t into ``pos`` (m) and the orientation into ``quat``.

    The orientation is ``quaternion`` without roll, else [cos(γ/2), sin(γ/2) a/|a|] with
    γ = sign(rate)·min(|rate| max(t − start, 0), γ_max) (:meth:`tetherlab.motion.Roll.angle`).

    Parameters
    ----------
    kind : int
        :data:`KINDS` code.
    c : ndarray, shape (13,)
        :func:`target_law`'s constants.
    t : float
        Time, s.
    quaternion : ndarray, shape (4,)
        The orientation without roll.
    pos : ndarray, shape (3,)
        Output (``data.mocap_pos[id]``), m.
    quat : ndarray, shape (4,)
        Output (``data.mocap_quat[id]``).
    """
    tau = max(t - c[0], 0.0)
    if kind == 2:
        for k in range(3):
            pos[k] = c[4 + k] + tau * c[10 + k]
    else:
        s = 0.0
        if kind == 1:
            a, vmax, ta = c[1], c[2], c[3]
            if tau <= ta:
                s = 0.5 * a * tau ** 2
            else:
                s = 0.5 * a * ta ** 2 + vmax * (tau - ta)
        for k in range(3):
            pos[k] = c[4 + k] + s * c[7 + k]
    if c[13] == 0.0:
        for k in range(4):
            quat[k] = quaternion[k]
        return
    rate = c[15]
    sign = 1.0 if rate > 0.0 else (-1.0 if rate < 0.0 else 0.0)   # np.sign
    ang = sign * min(abs(rate) * max(t - c[14], 0.0), c[16])
    half_sin = math.sin(ang / 2)
    quat[0] = math.cos(ang / 2)
    for k in range(3):
        quat[1 + k] = half_sin * c[17 + k] / c[20]
