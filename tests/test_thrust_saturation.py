"""The track controller's thrust saturates at max_thrust per body axis, and the body is dragged.

The held body of ``body_cases`` (a body of net weight 20 N on 30 m of flexible cable, EA = 1e6 N)
starts at the closed-form equilibrium where its tether pulls it toward the winch with
H = 100 N (``reference.held_body_catenary``). Its controller is now ``track`` on a ``rest``
track (hold station, free depth): it starts with the thrust that holds the body against that
pull (``vehicle.balanced_integrator``), but ``max_thrust`` on the body axis (or axes) that must
carry it is below 100 N, so the thrust is clipped (docs/scenarios.md, docs/vehicle.md: "clipped
per body axis to max_thrust, integrators frozen while saturated"). Then

* the thrust never exceeds ``max_thrust`` on any body axis, and equals it while the demand is
  above it: the first thrust is the hold thrust clipped per axis, R clip(Rᵀ F_hold);
* the tether pull stays above what the thrust can give, so the body cannot hold its station:
  it is dragged toward the winch and its position error grows for the whole run;
* clipping per axis, not by magnitude: with the body turned 45° to the pull (``oblique``) both
  horizontal body axes saturate and the clipped thrust is no longer along the pull, so the
  body is also pushed sideways, to the side the closed form R clip(Rᵀ F_hold) says.

All four methods run both cases (6 s at Δt = 0.2 s, 1–2 s of CPU in all) and agree on where
the body has been dragged to.
"""

from __future__ import annotations

import numpy as np
import pytest

import body_cases as bc
from tetherlab import vehicle as V
from tetherlab.scenario import load_scenario
from tetherlab.solvers import METHODS, run
from tetherlab.statics import static_state

ALL_METHODS = tuple(METHODS)

DURATION = 6.0
DT = 0.2
#: per case: heading (deg) and max_thrust (N per body axis x, y, z). Body x points along the
#: heading; the pull of the tether is along +y (toward the winch), so the hold thrust is along −y:
#: "aligned" carries it on body x alone (60 < 100 N), "oblique" splits it 70.7 / −70.7 N onto
#: body x and y (limits 60 and 40 N)
CASES = {
    "aligned": (-90.0, (60.0, 400.0, 300.0)),
    "oblique": (-45.0, (60.0, 40.0, 300.0)),
}
#: the body axes that must saturate, and for how long (s) from the start at least (measured: the
#: aligned body x and the oblique body y stay saturated for the whole run, the oblique body x for
#: 2.8 s, after which the sideways drift lowers its demand below 60 N)
SATURATED = {"aligned": {0: DURATION}, "oblique": {0: 2.0, 1: DURATION}}
#: round-off allowed on a clipped thrust, relative to max_thrust
CLIP_ROUND_OFF = 1e-9
#: the body must be dragged at least this far toward the winch (m; measured 0.71 m aligned,
#: 0.53 m oblique, every method; 0 if the thrust held the pull) and, oblique, pushed this far
#: sideways (m; measured 0.69 m)
DRAGGED = 0.3
SIDEWAYS = 0.3
#: every method's final body position within this of M1's (m; measured ≤ 3.7 mm)
TOL_POSITION = 0.01


def saturated_scenario(directory, case: str):
    """The held body with a ``track`` controller at rest whose max_thrust is below the pull."""
    heading, limits = CASES[case]
    base = bc.held_body_scenario(directory, duration=DURATION, dt=DT, offset=(0.0, 0.0, 0.0))
    path = directory / f"saturated_{case}.toml"
    path.write_text(f'''base = "{base.as_posix()}"
name = "saturated_{case}"

[lower_end]
heading = {heading!r}
max_thrust = [{limits[0]!r}, {limits[1]!r}, {limits[2]!r}]

[lower_end.controller]
kind = "track"
depth = "free"
bandwidth = 0.5
''', encoding="utf-8")
    return load_scenario(path)


def body_axes_thrust(sc, result) -> np.ndarray:
    """The recorded (world) thrust in body axes, Rᵀ F_thr at every output; (nt, 3)."""
    b = V.body_params(sc)
    R = np.empty((3, 3))
    out = np.empty_like(result.thrust)
    for k, t in enumerate(result.time):
        V.attitude(b, float(t), R)
        out[k] = R.T @ result.thrust[k]
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``get(case, method)`` → (scenario, Result), each run once."""
    directory = tmp_path_factory.mktemp("saturation")
    scenarios: dict[str, object] = {}
    results: dict[tuple[str, str], object] = {}

    def get(case: str, method: str):
        if case not in scenarios:
            scenarios[case] = saturated_scenario(directory / case, case)
        if (case, method) not in results:
            results[(case, method)] = run(scenarios[case], method)
        return scenarios[case], results[(case, method)]

    return get


def test_the_pull_exceeds_the_thrust_limit(tmp_path):
    """The case is what it claims: the static pull (the closed form's H = 100 N) is above max_thrust."""
    for case, (_, limits) in CASES.items():
        sc = saturated_scenario(tmp_path / case, case)
        pull = static_state(sc).force[0]
        eq = bc.held_body_equilibrium()
        assert np.linalg.norm(sc.lower_end.position - eq.lower_position) < 1e-9  # starts at the closed form
        assert abs(float(np.hypot(pull[0], pull[1])) - bc.HELD_THRUST) < 1e-3 * bc.HELD_THRUST
        b = V.body_params(sc)
        R = np.empty((3, 3))
        V.attitude(b, sc.t_start, R)
        demand = R.T @ np.array([-pull[0], -pull[1], 0.0])  # the hold thrust in body axes
        assert all(abs(demand[k]) > limits[k] for k in SATURATED[case]), (case, demand)


@pytest.mark.parametrize("method", ALL_METHODS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_thrust_is_clipped_per_body_axis(case, method, runs):
    """|thrust| ≤ max_thrust on every body axis at every output; = max_thrust while the demand is above it."""
    sc, res = runs(case, method)
    limits = np.asarray(CASES[case][1])
    tb = body_axes_thrust(sc, res)
    assert np.all(np.abs(tb) <= limits * (1.0 + CLIP_ROUND_OFF)), np.max(np.abs(tb), axis=0)
    for axis, until in SATURATED[case].items():
        window = res.time <= until + 1e-9
        at_limit = np.abs(np.abs(tb[window, axis]) - limits[axis]) <= CLIP_ROUND_OFF * limits[axis]
        assert np.all(at_limit), (axis, res.time[window][~at_limit][:5])
    # the first thrust is the hold thrust clipped per body axis: R clip(Rᵀ F_hold)
    pull = static_state(sc).force[0]
    b = V.body_params(sc)
    R = np.empty((3, 3))
    V.attitude(b, sc.t_start, R)
    want = R @ np.clip(R.T @ np.array([-pull[0], -pull[1], 0.0]), -limits, limits)
    assert np.allclose(res.thrust[0], want, rtol=0.0, atol=1e-6 * limits[0]), (res.thrust[0], want)


@pytest.mark.parametrize("method", ALL_METHODS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_saturated_body_is_dragged_toward_the_winch(case, method, runs):
    """The pull beats the clipped thrust: the body moves toward the winch and its position error keeps growing."""
    sc, res = runs(case, method)
    r = np.asarray(res.vehicle_position, dtype=float)
    winch = np.asarray(sc.winch.position, dtype=float)
    start = np.asarray(sc.lower_end.position, dtype=float)
    reach = np.hypot(r[:, 0] - winch[0], r[:, 1] - winch[1])  # horizontal distance to the winch
    error = np.linalg.norm(r - start, axis=1)  # the track is "rest" at the start position
    every = max(1, round(1.0 / DT))  # once a second
    assert np.all(np.diff(reach[::every]) < 0.0), reach[::every]
    assert np.all(np.diff(error[::every]) > 0.0), error[::every]
    assert reach[0] - reach[-1] > DRAGGED, reach[0] - reach[-1]
    # the horizontal pull on the body stays above the thrust it can give on the way
    pull_h = np.hypot(res.tether_force_on_vehicle[:, 0], res.tether_force_on_vehicle[:, 1])
    thrust_h = np.hypot(res.thrust[:, 0], res.thrust[:, 1])
    assert np.all(pull_h > thrust_h), float(np.min(pull_h - thrust_h))
    if case == "oblique":
        # per-axis clipping turned the thrust off the pull: the body is pushed sideways, along
        # the side of R clip(Rᵀ F_hold) (magnitude clipping would keep it along the pull, no drift)
        side = np.sign(res.thrust[0, 0])
        assert side != 0.0
        assert side * (r[-1, 0] - start[0]) > SIDEWAYS, r[-1] - start


@pytest.mark.parametrize("method", [m for m in ALL_METHODS if m != "shooting"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_saturated_body_path_agrees_with_m1(case, method, runs):
    """Where the body is dragged to: within 1 cm of M1's at the end of the run."""
    _, ref = runs(case, "shooting")
    _, res = runs(case, method)
    d = float(np.linalg.norm(res.vehicle_position[-1] - ref.vehicle_position[-1]))
    assert d < TOL_POSITION, (case, method, d)
