"""The vehicle-as-a-body cases of issue #12, item 5: scenarios and the checks every method passes.

Each ``*_scenario`` writes a TOML file into a directory and returns its path, so a method runs
it through the same loader as a user's file. Each ``*_error`` takes the method's Result (and
the scenario) and returns the measured error; the tests in ``test_body.py`` assert the limits
named here (``LIMITS``). The closed forms come from :mod:`tetherlab.reference`
(``held_body_catenary``) and :mod:`tetherlab.vehicle` (``terminal_speed``, ``mass_matrix``,
``external_load``), the one place they are written.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tetherlab import vehicle as V
from tetherlab.loads import load_params
from tetherlab.reference import HeldBody, held_body_catenary
from tetherlab.result import Result
from tetherlab.scenario import Scenario

#: the issue's limits (issue #12 item 5)
LIMITS = {
    "held_position": 0.005,  # × ℓ: end positions of the held body
    "held_tension": 0.005,  # relative: end tensions of the held body
    "neutral_drift": 1e-3,  # m over the run (10 s)
    "terminal": 0.01,  # relative: W_net − F_up = ½ ρ C_z A_z v²
    "momentum": 1e-3,  # relative: M Δv against ∫ F dt
}

# the submerged two-point catenary of comparisons/scenarios/catenary_submerged.toml: flexible,
# EA = 1e6 N, wet weight W = 3.2427 N/m, upper end a fixed frame 1 m under water
_CABLE = """
[cable]
length = {length}
diameter = 0.028
mass_per_length = 0.95
young_modulus = 550e9
shear_modulus = 180e9
poisson_ratio = 0.5
axial_stiffness = 1.0e6
bending_stiffness = {EI}
torsional_stiffness = {GJ}
drag_normal = 1.44
drag_binormal = 1.44
drag_tangential = 0.15
added_mass = 1.0

[environment]
water_depth = 40.0
water_density = 1006.0
air_density = 1.205
gravity = 9.81

[winch]
position = [0.0, 0.0, -1.0]
payout = "fixed"
bending = "pinned"
torsion = "swivel"
"""

# the inspection ROV of comparisons/vehicle.md (100 kg, added mass 50/80/100 kg, C·A 0.48/0.66/0.96 m²)
_BODY = """
[lower_end]
kind = "body"
position = [{x:.12g}, {y:.12g}, {z:.12g}]
bending = "pinned"
motion = {{ kind = "rest" }}
mass = 100.0
added_mass = [50.0, 80.0, 100.0]
net_buoyancy = {buoyancy}
drag_coefficients = [1.0, 1.1, 1.2]
drag_areas = [0.48, 0.60, 0.80]
max_thrust = [600.0, 400.0, 300.0]
size = [1.0, 0.8, 0.6]
heading = -90.0

[lower_end.controller]
{controller}

[simulation]
duration = {duration}
dt = {dt}
segments = {segments}
output_interval = {output_interval}
output_points = 21
"""

#: held body: the thrust F_h (N, along −y, away from the winch) and the net weight W_b (N)
HELD_THRUST = 100.0
HELD_WEIGHT = 20.0
HELD_LENGTH = 30.0
#: the held body starts this far from its equilibrium (m, world): it must move there itself
HELD_OFFSET = (0.0, 0.3, 0.3)


def _write(directory: Path, name: str, text: str) -> Path:
    Path(directory).mkdir(parents=True, exist_ok=True)
    path = Path(directory) / f"{name}.toml"
    path.write_text(f'name = "{name}"\ndescription = "issue #12 test case {name}"\n' + text, encoding="utf-8")
    return path


def cable_wet_weight() -> float:
    """W = (m − ρ_w π d²/4) g of the test cable, N/m."""
    return (0.95 - 1006.0 * math.pi * 0.028**2 / 4.0) * 9.81


def held_body_equilibrium() -> HeldBody:
    """The closed-form equilibrium of the held body (``reference.held_body_catenary``)."""
    return held_body_catenary(HELD_LENGTH, cable_wet_weight(), HELD_THRUST, HELD_WEIGHT, np.array([0.0, 0.0, -1.0]),
                              direction=(0.0, 1.0, 0.0), EA=1.0e6)


def held_body_scenario(directory: Path, *, duration: float = 40.0, dt: float = 0.1, segments: int = 20,
                       offset: tuple[float, float, float] = HELD_OFFSET) -> Path:
    """A body of net weight W_b held off by a constant horizontal thrust F_h on a flexible cable.

    It starts at rest ``offset`` (m) from the closed-form equilibrium, so it has to move there.
    """
    eq = held_body_equilibrium()
    x, y, z = (eq.lower_position + np.asarray(offset, dtype=float)).tolist()
    text = _CABLE.format(length=HELD_LENGTH, EI=0.0, GJ=0.0) + _BODY.format(
        x=x, y=y, z=z, buoyancy=-HELD_WEIGHT,
        controller=f'kind = "constant"\nthrust = [0.0, {-HELD_THRUST}, 0.0]',
        duration=duration, dt=dt, segments=segments, output_interval=dt)
    return _write(directory, "held_body", text)


def held_body_errors(result: Result) -> dict[str, float]:
    """Final-state errors of the held body against the closed form.

    Returns
    -------
    dict
        ``position``: |r(end) − r_A| / ℓ; ``tension_vehicle``, ``tension_winch``: relative
        errors of T(0) and T(ℓ) at the end of the run.
    """
    eq = held_body_equilibrium()
    T_A, T_B = eq.end_tensions
    r = np.asarray(result.vehicle_position[-1], dtype=float)
    return {
        "position": float(np.linalg.norm(r - eq.lower_position)) / HELD_LENGTH,
        "tension_vehicle": abs(float(result.tension[-1, 0]) - T_A) / T_A,
        "tension_winch": abs(float(result.tension[-1, -1]) - T_B) / T_B,
    }


#: neutral body: the hanging cable's length (m)
NEUTRAL_LENGTH = 10.0


def neutral_body_scenario(directory: Path, *, duration: float = 10.0, dt: float = 0.1, segments: int = 20) -> Path:
    """A neutrally buoyant body with no thrust at the natural end of a straight hanging cable.

    The cable (EI = 1 N·m² so that the straight line is regular for every method) hangs from
    the fixed upper end at z = −1 m; its lower end sits where a free end would be,
    z = −1 − L − W L²/(2 EA), so the static tether force on the body is zero.
    """
    W = cable_wet_weight()
    z = -1.0 - NEUTRAL_LENGTH - W * NEUTRAL_LENGTH**2 / (2.0 * 1.0e6)
    text = _CABLE.format(length=NEUTRAL_LENGTH, EI=1.0, GJ=1.0) + _BODY.format(
        x=0.0, y=0.0, z=z, buoyancy=0.0, controller='kind = "none"', duration=duration, dt=dt,
        segments=segments, output_interval=dt)
    return _write(directory, "neutral_body", text)


def neutral_drift(result: Result) -> float:
    """Largest |r(t) − r(t_start)| over the run, m."""
    r = np.asarray(result.vehicle_position, dtype=float)
    return float(np.max(np.linalg.norm(r - r[0], axis=1)))


#: the momentum case: vehicle_drop with a fine step, outputs at every step, and the window
#: after the release transient (the cable's step response at release is resolved neither by
#: the outputs nor by a trapezoid of them; after it the forces are smooth)
MOMENTUM_DT = 0.01
MOMENTUM_DURATION = 3.0
MOMENTUM_AFTER = 0.2


def drop_scenario(directory: Path, *, dt: float = MOMENTUM_DT, duration: float = MOMENTUM_DURATION) -> Path:
    """The shipped ``vehicle_drop`` with a step ``dt`` (s), an output at every step, over ``duration`` (s)."""
    base = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "vehicle_drop.toml"
    Path(directory).mkdir(parents=True, exist_ok=True)
    path = Path(directory) / "vehicle_drop_every_step.toml"
    path.write_text(f'base = "{base}"\nname = "vehicle_drop_every_step"\n\n[simulation]\ndt = {dt}\n'
                    f'output_interval = {dt}\nduration = {duration}\n', encoding="utf-8")
    return path


def terminal_velocity_error(result: Result, scenario: Scenario, window: float = 2.0) -> float:
    """Relative misfit of W_net − F_up = ½ ρ C_z A_z v² over the last ``window`` seconds.

    W_net is the body's net weight in water, F_up the upward component of the tether's pull
    (``tether_force_on_vehicle``) and v the sinking speed; both sides are averaged over the
    window (the body must be steady there and fully submerged).

    Returns
    -------
    float
        |(W_net − F_up) − ½ ρ C_z A_z v²| / (W_net − F_up).
    """
    b, p = V.body_params(scenario), load_params(scenario)
    t = np.asarray(result.time, dtype=float)
    tail = t >= t[-1] - window
    w_net = (b.mass - p.water_density * b.volume) * p.gravity
    f_up = float(np.mean(result.tether_force_on_vehicle[tail, 2]))
    v = -float(np.mean(result.vehicle_velocity[tail, 2]))
    lhs = w_net - f_up
    return abs(lhs - 0.5 * p.water_density * b.cda_z * v * abs(v)) / abs(lhs)


def momentum_balance_error(result: Result, scenario: Scenario, after: float = MOMENTUM_AFTER) -> float:
    """Relative misfit of M Δv = ∫ (thrust + net weight + drag + tether force) dt over [after, end].

    M is the body's mass matrix with added mass (``vehicle.mass_matrix``) at the first output,
    the external load ``vehicle.external_load`` is evaluated at every recorded state, and the
    integral is the trapezoid rule over the outputs (so the run must write every time step and
    the body must stay fully submerged, M constant). The thrust is held between controller
    samples; with ``sample_time = dt`` and outputs at every step the trapezoid of a held
    thrust is exact to the integrator's order.

    Returns
    -------
    float
        |M Δv − ∫ F dt| / max(|M Δv|, |∫ F dt|).
    """
    b, p = V.body_params(scenario), load_params(scenario)
    t = np.asarray(result.time, dtype=float)
    r = np.asarray(result.vehicle_position, dtype=float)
    v = np.asarray(result.vehicle_velocity, dtype=float)
    thrust = np.nan_to_num(np.asarray(result.thrust, dtype=float))
    pull = np.asarray(result.tether_force_on_vehicle, dtype=float)
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    V.attitude(b, float(t[0]), R)
    V.mass_matrix(b, p, float(r[0, 2]), R, M)
    force = np.empty_like(r)
    f = np.empty(3)
    for k in range(t.size):
        V.attitude(b, float(t[k]), R)
        V.external_load(b, p, float(t[k]), r[k], v[k], R, f)
        force[k] = f + thrust[k] + pull[k]
    k = int(np.searchsorted(t, after - 1e-9))
    impulse = np.trapezoid(force[k:], t[k:], axis=0)
    change = M @ (v[-1] - v[k])
    return float(np.linalg.norm(change - impulse) / max(np.linalg.norm(change), np.linalg.norm(impulse)))
