"""M3's rigid-body lower end (``[lower_end] kind = "body"``, docs/vehicle.md §M3): the Python side.

The body's equation is part of the Newton system of every time level
(:func:`kernels._body_rows`: the body block condensed onto node 0, whose velocity and
position are the body's); this module holds what lives between the time levels:

* the start (:func:`start`): :func:`tetherlab.vehicle.body_start` from the static tether force
  ``StaticState.force[0]``: the records, the balanced controller and the thrust of the first
  sample period;
* the controller (:func:`sample`): at every sample instant t_k after t_start,
  :func:`tetherlab.vehicle.controller_update` from the body's state at t_k; the thrust is held
  (a constant of the Newton system) until the next instant;
* the Result's vehicle series (:func:`series`): the body's position and velocity, the held thrust
  and F_teth, computed by the same compiled function (:func:`kernels.body_state`) from
  the same node-0 unknowns as the force that entered the body's equation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from tetherlab import vehicle
from tetherlab.solvers.boxfd import kernels as K
from tetherlab.vehicle import BodyParams

if TYPE_CHECKING:  # pragma: no cover
    from tetherlab.scenario import Scenario
    from tetherlab.solvers.boxfd.problem import Problem

FloatArray = NDArray[np.float64]



@dataclass
class BodyRun:
    """The body's controller state through a run (the body's r, v are node 0's unknowns)."""

    params: BodyParams  #: the body record (:func:`tetherlab.vehicle.body_params`)
    t_start: float  #: s, the controller's clock origin
    thrust: FloatArray  #: (3,) N, world: the thrust held since the last sample instant
    integrator: FloatArray  #: (3,) the controller's integrator state for the next sample instant
    static_force: FloatArray  #: (3,) N, world: the F_teth given to body_start (StaticState.force[0])
    updates: int = 0  #: controller updates after t_start
    start_force: FloatArray | None = None  #: (3,) N: F_teth of M3's refined static state at t_start
    #: the reference track on the step times (times, positions (n, 3), velocities (n, 3)), once per run
    reference: tuple[FloatArray, FloatArray, FloatArray] | None = None


def start(scenario: "Scenario", st: Any) -> BodyRun | None:
    """The body of a body scenario (None otherwise), from the shared static state ``st``."""
    if not scenario.lower_end_body:
        return None
    f0 = np.asarray(st.force[0], dtype=float).copy()
    bs = vehicle.body_start(scenario, f0)
    return BodyRun(params=bs.params, t_start=float(scenario.t_start), thrust=np.array(bs.thrust, dtype=float),
                   integrator=np.array(bs.integrator, dtype=float), static_force=f0)


def state(pb: "Problem", X: FloatArray, r: FloatArray) -> FloatArray:
    """The body's (r_v, v_v, F_teth) at a time level, world frame, shape (3, 3) (rows m, m/s, N).

    ``X`` (nn, nc) the unknowns and ``r`` (nn, 3) the node positions (P components) of the level.
    """
    x0 = np.ascontiguousarray(X[:1])
    fr = K.node_frames(x0, pb.flex)
    v = K.frame_velocities(x0, fr, pb.flex)
    out = np.empty((3, 3))
    K.body_state(x0[0], fr[0], v[0], np.ascontiguousarray(r[0]), pb.P, pb.flex, out)
    return out


def sample(pb: "Problem", X: FloatArray, r: FloatArray, times: FloatArray, k: int) -> None:
    """At a controller sample instant t = times[k] > t_start: the thrust for the coming period from the
    state (X, r) at t; the reference track is evaluated once on the step times ``times`` (s)."""
    run = pb.body
    t = float(times[k])
    if run is None or t <= run.t_start or not vehicle.is_sample_instant(run.params, run.t_start, t):
        return
    if run.reference is None or run.reference[0] is not times:
        run.reference = (times, *vehicle.reference_track(pb.sc, times))
    s = state(pb, X, r)
    vehicle.controller_update(run.params, t, s[0], s[1], run.reference[1][k], run.reference[2][k], run.integrator,
                              run.thrust, run.integrator)
    run.updates += 1


def series(pb: "Problem", X: FloatArray, r: FloatArray) -> dict[str, FloatArray]:
    """The four vehicle series of the Result at a time level (``ResultRecorder.record(vehicle=…)``)."""
    assert pb.body is not None
    s = state(pb, X, r)
    return {"vehicle_position": s[0], "vehicle_velocity": s[1], "thrust": pb.body.thrust.copy(),
            "tether_force_on_vehicle": s[2]}


def start_steps(pb: "Problem") -> int:
    """Backward-Euler steps (θ_t = 1) at the start: ``restart_steps`` for a body, 0 otherwise.

    A body released out of equilibrium (a held body off its equilibrium, a sinking body) gives
    the cable a step load at t_start; the centred scheme (θ_t = ½) would carry its unresolved
    stiff part on as an undamped two-step oscillation of the tension, as after a remesh.
    """
    return 0 if pb.body is None else int(pb.opts["restart_steps"])


def begin(pb: "Problem", X: FloatArray, r: FloatArray) -> None:
    """Note F_teth of the initial level (M3's refined static state; it enters the first step)."""
    if pb.body is not None:
        pb.body.start_force = state(pb, X, r)[2]


def meta(pb: "Problem") -> dict[str, Any]:
    """The body's entries of ``result.meta`` (empty without a body)."""
    run = pb.body
    if run is None:
        return {}
    out: dict[str, Any] = {
        "body_equation": "condensed onto node 0 (v_v = V(0), r_v = r(0) by the trapezoidal rule), "
                         "θ_t-weighted vehicle.residual; Jacobian by forward differences with the cable's",
        "body_controller_updates": run.updates,
        "body_static_force_N": run.static_force.tolist(),
    }
    if run.start_force is not None:  # the refined static state against the shared one
        out["body_start_force_mismatch_N"] = float(np.linalg.norm(run.start_force - run.static_force))
    return out
