"""The prescribed ROV target of each MuJoCo step in one compiled call (private to the M4 scene).

The weld target of a step is the prescribed pose at t + B/(K imp) (the weld's lead, read
from the previous constraint solve, so it cannot be tabulated on the step grid before the
run). Evaluating :meth:`tetherlab.motion.Motion.vehicle_position` for one scalar time costs
~13 µs of numpy dispatch per step; :func:`write_target` evaluates the same closed forms of
:class:`tetherlab.motion.Trajectory` with the same floating-point operations in the same order
(``rest``, ``accelerate``, ``uniform``) and writes ``mocap_pos``/``mocap_quat`` directly.
A tabulated path or a rolling vehicle keeps the general Python path (:func:`target_law`
returns None).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.motion import Motion

FloatArray = NDArray[np.float64]

#: trajectory kinds with a compiled closed form, and their codes
KINDS = {"rest": 0, "accelerate": 1, "uniform": 2}


def target_law(motion: Motion, quaternion: FloatArray | None) -> tuple[int, FloatArray, FloatArray] | None:
    """The compiled target's arguments for a scenario's motion, or None (keep the Python path).

    Parameters
    ----------
    motion : Motion
        The scenario's motion (its ``trajectory``).
    quaternion : ndarray, shape (4,), or None
        The constant target orientation (no roll); None: the roll turns the target, use Python.

    Returns
    -------
    kind : int
        :data:`KINDS` code.
    constants : ndarray, shape (13,)
        t_start (s), acceleration (m/s²), max speed (m/s), the end of the acceleration t_a (s),
        the start position (m, 3), the unit direction (3) and the uniform velocity (m/s, 3).
    quaternion : ndarray, shape (4,)
        The target orientation.
    """
    traj = getattr(motion, "trajectory", None)
    if quaternion is None or traj is None or traj.kind not in KINDS:
        return None
    if type(motion).vehicle_position is not Motion.vehicle_position:
        return None   # a motion with its own path law
    a, vmax = float(traj.acceleration), float(traj.max_speed)
    ta = vmax / a if a > 0 else 0.0   # as Trajectory.travel
    d = traj.direction / np.linalg.norm(traj.direction)   # as Trajectory.position
    c = np.concatenate([[float(traj.t_start), a, vmax, ta], np.asarray(traj.start_position, float).reshape(3),
                        np.asarray(d, float).reshape(3), np.asarray(traj.velocity, float).reshape(3)])
    return KINDS[traj.kind], c, np.asarray(quaternion, float).copy()


@numba.njit(cache=True)
def write_target(kind: int, c: FloatArray, t: float, quaternion: FloatArray, pos: FloatArray,
                 quat: FloatArray) -> None:
    """The prescribed position at time t into ``pos`` (m) and the constant orientation into ``quat``.

    Parameters
    ----------
    kind : int
        :data:`KINDS` code.
    c : ndarray, shape (13,)
        :func:`target_law`'s constants.
    t : float
        Time, s.
    quaternion : ndarray, shape (4,)
        The orientation.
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
    for k in range(4):
        quat[k] = quaternion[k]
