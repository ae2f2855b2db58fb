"""M1 with a rigid-body lower end (``[lower_end] kind = "body"``, docs/vehicle.md §M1).

The force at s = 0 is already one of the shooting unknowns (F itself, global components, in
both the rod and the flexible state). Each shot builds the state at s = 0 as for a pinned or
clamped vehicle (:func:`.kernel.lower_state`), takes F_teth = F(0) from it and
solves the body's BDF-discretised equation of motion for its new position
(:func:`tetherlab.vehicle.bdf_step`, with M1's own BDF weights and the body's history), which
replaces r(0); the shooting residual at the winch is unchanged. All of this is one compiled
call per shot (:func:`.kernel.lower_state_body`). The cable's velocity at s = 0, V = c_v r + h_v(0),
is then the body's velocity: the cable's stored history at s = 0 is the body's.

:class:`BodyMarch` keeps the body's side of the time march: its two history levels, the
controller's integrator and held thrust (updated at the sample instants after a step is
accepted, i.e. before the next step, from the state at that instant), and the four vehicle
series of the Result.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab import vehicle as V
from tetherlab.loads import LoadParams
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]


class BodyMarch:
    """The body's state along M1's time march (history, controller, vehicle series).

    Parameters
    ----------
    scenario : Scenario
        A ``[lower_end] kind = "body"`` scenario.
    times : ndarray, shape (n_time + 1,)
        M1's time nodes, s (the reference track is evaluated on them once).
    tether_force0 : ndarray, shape (3,)
        The shared static state's F(0), N (:func:`tetherlab.vehicle.body_start`).
    """

    def __init__(self, scenario: Scenario, times: FloatArray, tether_force0: FloatArray) -> None:
        st = V.body_start(scenario, np.asarray(tether_force0, dtype=float))
        self.b: V.BodyParams = st.params
        self.lp: LoadParams = st.loads
        self.t_start = float(scenario.t_start)
        self.ref_pos, self.ref_vel = V.reference_track(scenario, times)
        self.r_hist = np.vstack([st.position, st.position]).astype(float)
        self.v_hist = np.vstack([st.velocity, st.velocity]).astype(float)
        #: the controller's state for its next sample instant, and the thrust held until then (N)
        self.integ = np.asarray(st.integrator, dtype=float).copy()
        self.thrust = np.asarray(st.thrust, dtype=float).copy()
        #: the thrust that entered the body's equation at the last accepted time (N)
        self.thrust_used = self.thrust.copy()
        #: body Newton iterations, summed over every shot
        self.iterations = 0

    def shot_data(self, t: float, dt: float, bdf2: bool) -> tuple[Any, ...]:
        """The arguments of :func:`.kernel.lower_state_body` after (bc, p) for the step to t."""
        alpha = np.array([1.5, -2.0, 0.5]) if bdf2 else np.array([1.0, -1.0, 0.0])
        return (self.b, self.lp, float(t), float(dt), alpha, self.r_hist.copy(), self.v_hist.copy(),
                self.thrust.copy())

    def predicted_position(self, dt: float) -> FloatArray:
        """r_n + Δt v_n (the boundary record's r_lower before the first shot), m."""
        return self.r_hist[0] + dt * self.v_hist[0]

    def accept(self, i: int, t: float, r: FloatArray, v: FloatArray) -> None:
        """Push the accepted state of time node i; at a sample instant update the controller.

        The thrust computed here from the state at t holds over the following steps (docs/vehicle.md).
        """
        self.thrust_used = self.thrust.copy()
        self.r_hist[1] = self.r_hist[0]
        self.v_hist[1] = self.v_hist[0]
        self.r_hist[0] = r
        self.v_hist[0] = v
        if V.is_sample_instant(self.b, self.t_start, float(t)):
            V.controller_update(self.b, float(t), self.r_hist[0], self.v_hist[0], self.ref_pos[i], self.ref_vel[i],
                                self.integ, self.thrust, self.integ)

    def series(self, tether_force: FloatArray, at_start: bool = False) -> dict[str, FloatArray]:
        """The four vehicle values at the last accepted time (``ResultRecorder.record(vehicle=…)``).

        ``thrust`` is the held controller output at that time, a sample taken at t_n included
        (docs/results.md; at t_start the thrust of the first sample period): it acts from t_n
        on. The thrust in the body's equation at t_n is the previous output's when t_n is a
        sample instant (``thrust_used``).
        """
        return {
            "vehicle_position": self.r_hist[0].copy(),
            "vehicle_velocity": self.v_hist[0].copy(),
            "thrust": self.thrust.copy(),
            "tether_force_on_vehicle": np.asarray(tether_force, dtype=float).copy(),
        }
