"""The cable's added mass in the dynamics of every method: the first transverse mode of a taut string.

A neutrally buoyant cable (m = ρ_w π d²/4, so W = 0 and gravity plays no part) is stretched
straight and horizontal between two fixed points under water: the loader lets a taut start
stretch the cable by up to 1e-3 (``scenario.MAX_START_STRAIN``), so a cable of unstretched
length ℓ = D/(1 + ε) between points D apart carries T = EA ε exactly, with no other load.
Drag is off, so the string rings. The lower end (a prescribed vehicle) is given one smooth
raised-cosine excursion across the string (a tabulated path, 2 mm, out and back) and then held;
the string then rings in its modes. The first mode's amplitude q1(t) is the discrete sine
coefficient of the displacement across the string (exact on the uniform σ grid of the Result,
so the higher modes drop out), and its frequency is read from the upward zero crossings of q1
after the excursion.

Closed form (physics.md §6.4, ``reference.string_frequencies``): with μ_n = m + C_a ρ_w π d²/4
per unstretched length, the string of stretched length D carries μ_n/(1 + ε) per metre, so
f1 = (1/2D) √(T (1 + ε)/μ_n). For this cable m_a = m: dropping the added mass raises f1 by √2
(+41 %), far outside every tolerance below. A second run with C_a = 0 checks the ratio
f1(C_a = 0)/f1(C_a = 1) = √(μ_n(1)/μ_n(0)) = √2, which is blind to errors the two runs share.
The flexible string runs each method's flexible equations; a third run gives the string a small
EI = GJ = 10 N·m² (pinned ends), so that the bending equations are checked too, against the
beam-string closed form (``reference.beam_string_frequencies``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tetherlab.reference import beam_string_frequencies, string_frequencies
from tetherlab.scenario import MAX_START_STRAIN, load_scenario
from tetherlab.solvers import METHODS, run

ALL_METHODS = tuple(METHODS)

#: the string: span (m), pre-strain, axial stiffness (N), so T = EA ε = 50 N; depth (m) of both ends
SPAN = 10.0
STRAIN = 5.0e-4
EA = 1.0e5
DEPTH = -5.0
SEGMENTS = 20
#: the cable: the paper's diameter, neutrally buoyant (W = 0), drag off; water density as documented
DIAMETER = 0.028
WATER_DENSITY = 1006.0
MASS = WATER_DENSITY * math.pi * DIAMETER**2 / 4.0
#: the excursion of the lower end across the string (m) and its duration in periods of the first mode
#: (2/3 of a period: the raised cosine's spectrum vanishes at 3 f1, and 2 mm changes T by < 1e-4)
PLUCK_AMPLITUDE = 2e-3
PLUCK_PERIODS = 2.0 / 3.0
#: periods simulated after the excursion
RING_PERIODS = 4.0
#: time steps per period of the first mode: ωΔt = 0.157 for the box scheme (trapezoidal phase
#: error −(ωΔt)²/12 ≈ −0.2 %, cancelled in part by its spatial error), ωΔt = 0.079 for M1
#: (BDF2's phase error is −0.80 % at 40 steps per period, −0.20 % at 80, from its root
#: z = 1/(2 − √(1 + 2iωΔt)); measured −0.79 % at 40)
STEPS_PER_PERIOD = {"shooting": 80, "lumped": 40, "boxfd": 40, "mujoco": 40}

#: relative error of f1 against the closed form, per method, 2.5–3× the measured error:
#: M1 −0.194 % (BDF2's phase error at 80 steps per period), M2 −0.093 % (the chain's dispersion
#: −(kΔs)²/24 = −0.10 %), M3 +0.010 %, M4 −0.29 %
TOL_FREQUENCY = {"shooting": 5e-3, "lumped": 2.5e-3, "boxfd": 3e-4, "mujoco": 7.5e-3}
#: relative error of the ratio f1(C_a = 0)/f1(C_a = 1) against √(μ_n(1)/μ_n(0)). The time grid
#: scales with 1/f1, so for M1–M3 the two runs are one dimensionless problem (measured < 1e-5);
#: M4 steps at a fixed 0.005 s (measured 1.7e-4)
TOL_RATIO = {"shooting": 1e-3, "lumped": 1e-3, "boxfd": 1e-3, "mujoco": 1e-3}
#: amplitude of the first mode in the last of three periods over that in the first: 1 with drag
#: off and no damping. Measured (string / beam-string): M3 1.00006 / 1.00009 (the centred box
#: scheme, θ_t = 0.5, has no numerical damping; θ_t = 0.51 loses ≈ 2 % over three periods),
#: M2 0.99923 / 0.99922, M4 0.99881 / 0.99764. M1's BDF2 damps by design (0.15 % over three
#: periods at 80 steps per period), so it is not held to this.
TOL_AMPLITUDE = {"lumped": 2e-3, "boxfd": 1e-3, "mujoco": 6e-3}
#: the beam-string variant: EI = GJ (N·m²), which raises f1 by 0.98 % over the string's
#: (EI k² / T = 2 %), and the relative error of f1 per method, 2.5–3× the measured error:
#: M1 −0.195 %, M2 −0.095 %, M3 +0.014 %, M4 −0.288 %
BENDING = 10.0
TOL_BEAM_FREQUENCY = {"shooting": 5e-3, "lumped": 2.5e-3, "boxfd": 4e-4, "mujoco": 7.5e-3}


def normal_inertia(added_mass: float) -> float:
    """μ_n = m + C_a ρ_w π d²/4, kg per unstretched metre (physics.md §1.1), from the test's own values."""
    return MASS + added_mass * WATER_DENSITY * math.pi * DIAMETER**2 / 4.0


def string_f1(added_mass: float, bending: float = 0.0) -> float:
    """The closed form f1 of the test string, Hz: (1/2D) √(T (1 + ε)/μ_n), or with a bending
    stiffness EI (pinned ends) the beam-string's √((EI k⁴ + T k²)(1 + ε)/μ_n)/2π, k = π/D."""
    tension = EA * STRAIN
    mu = normal_inertia(added_mass) / (1.0 + STRAIN)  # per stretched metre
    if bending > 0.0:
        return float(beam_string_frequencies(np.array([1]), SPAN, tension, bending, mu)[0])
    return float(string_frequencies(np.array([1]), SPAN, tension, mu)[0])


def pluck_table(amplitude: float, duration: float, end: float, start: tuple[float, float, float],
                across: tuple[float, float, float]) -> dict:
    """A ``[lower_end.motion]`` table: one raised-cosine excursion of ``amplitude`` (m) along
    ``across`` lasting ``duration`` (s) from t = 0, then at rest at ``start`` until ``end`` (s).

    The table is sampled densely (the path is a clamped cubic spline through the points) and
    holds zeros for another ``duration`` after the excursion, so the spline is at rest there.
    """
    t = np.linspace(0.0, 2.0 * duration, 49)
    offset = np.where(t <= duration, 0.5 * amplitude * (1.0 - np.cos(2.0 * np.pi * t / duration)), 0.0)
    times = [float(v) for v in t] + [float(end)]
    offset = np.append(offset, 0.0)
    pos = np.asarray(start, dtype=float)[None, :] + offset[:, None] * np.asarray(across, dtype=float)[None, :]
    return {"kind": "table", "time": times, "x": [float(v) for v in pos[:, 0]], "y": [float(v) for v in pos[:, 1]],
            "z": [float(v) for v in pos[:, 2]]}


def mode_one(result, across: np.ndarray) -> np.ndarray:
    """q1(t): the sine coefficient (2/(n−1)) Σ_j u_j sin(π σ_j) of the displacement u across the
    line (m), exact for the first mode on the uniform σ grid; shape (nt,)."""
    u = (result.position - result.position[0][None, :, :]) @ np.asarray(across, dtype=float)
    return u @ np.sin(np.pi * result.sigma) * 2.0 / (result.sigma.size - 1)


def ring_frequency_and_decay(time: np.ndarray, q: np.ndarray, after: float) -> tuple[float, float, int]:
    """(frequency, amplitude ratio, periods) of q(t) for t > ``after``.

    Frequency: the number of whole periods between the first and last upward zero crossing
    (linearly interpolated) over the time between them. Amplitude ratio: the largest |q| in
    the last period over the largest |q| in the first.
    """
    keep = time > after
    t, q = time[keep], q[keep]
    up = np.nonzero((q[:-1] < 0.0) & (q[1:] >= 0.0))[0]
    tz = t[up] - q[up] * (t[up + 1] - t[up]) / (q[up + 1] - q[up])
    periods = tz.size - 1
    assert periods >= 2, f"only {tz.size} upward crossings after t = {after}"
    amp = [float(np.max(np.abs(q[(t >= a) & (t < b)]))) for a, b in zip(tz[:-1], tz[1:])]
    return periods / float(tz[-1] - tz[0]), amp[-1] / amp[0], periods


def string_scenario(directory: Path, method: str, added_mass: float = 1.0, bending: float = 0.0):
    """The taut string (module docstring), its time grid set for ``method``; returns (scenario, pluck duration).

    ``bending`` > 0 gives it that EI (and GJ, N·m²): every method then solves its bending
    equations (M3's twelve-equation box, M2's discrete bending), not the flexible ones.
    """
    assert STRAIN < MAX_START_STRAIN
    f1 = string_f1(added_mass, bending)
    dt = 1.0 / (f1 * STEPS_PER_PERIOD[method])
    pluck = PLUCK_PERIODS / f1
    steps = math.ceil((pluck + RING_PERIODS / f1) / dt)
    duration = steps * dt
    start = (0.0, -SPAN, DEPTH)
    motion = pluck_table(PLUCK_AMPLITUDE, pluck, duration, start, (1.0, 0.0, 0.0))
    tag = f"{method}_ca{added_mass:g}_ei{bending:g}"
    text = f"""name = "taut_string_{tag}"
description = "taut neutrally buoyant string under water, drag off, plucked at the lower end"

[cable]
length = {SPAN / (1.0 + STRAIN)!r}
diameter = {DIAMETER!r}
mass_per_length = {MASS!r}
young_modulus = 550e9
shear_modulus = 180e9
axial_stiffness = {EA!r}
bending_stiffness = {bending!r}
torsional_stiffness = {bending!r}
drag_normal = 0.0
drag_binormal = 0.0
drag_tangential = 0.0
added_mass = {added_mass!r}

[environment]
water_depth = 20.0
water_density = {WATER_DENSITY!r}

[winch]
position = [0.0, 0.0, {DEPTH!r}]
payout = "fixed"
bending = "pinned"
torsion = "swivel"

[lower_end]
kind = "vehicle"
position = [{start[0]!r}, {start[1]!r}, {start[2]!r}]
bending = "pinned"
motion = {{ kind = "table", time = {motion["time"]!r}, x = {motion["x"]!r}, y = {motion["y"]!r}, z = {motion["z"]!r} }}

[simulation]
duration = {duration!r}
dt = {dt!r}
segments = {SEGMENTS}
output_interval = {dt!r}
output_points = {SEGMENTS + 1}
"""
    path = Path(directory) / f"taut_string_{tag}.toml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(path), pluck


@pytest.fixture(scope="module")
def string_runs(tmp_path_factory):
    """``get(method, C_a, EI)`` → (frequency, amplitude ratio, periods, Result), each run once."""
    directory = tmp_path_factory.mktemp("taut_string")
    cache: dict[tuple[str, float, float], tuple] = {}

    def get(method: str, added_mass: float = 1.0, bending: float = 0.0):
        key = (method, added_mass, bending)
        if key not in cache:
            sc, pluck = string_scenario(directory, method, added_mass, bending)
            result = run(sc, method)
            f, decay, periods = ring_frequency_and_decay(result.time, mode_one(result, np.array([1.0, 0.0, 0.0])), pluck)
            cache[key] = (f, decay, periods, result)
        return cache[key]

    return get


def test_added_mass_is_a_large_part_of_the_inertia():
    """The case bites: without the added mass f1 moves by far more than any tolerance (here √2)."""
    shift = string_f1(0.0) / string_f1(1.0) - 1.0
    assert shift > 20 * max(TOL_FREQUENCY.values())
    assert abs(string_f1(0.0) / string_f1(1.0) - math.sqrt(2.0)) < 1e-12  # m_a = m for this cable


@pytest.mark.parametrize("method", ALL_METHODS)
def test_string_frequency_includes_the_added_mass(method, string_runs):
    """f1 of the plucked taut string within the method's tolerance of (1/2D) √(T (1 + ε)/(m + C_a ρ_w π d²/4))."""
    f, _, periods, result = string_runs(method)
    f_ref = string_f1(1.0)
    # the string really is at T = EA ε before the pluck (a method that did not stretch it would ring lower)
    assert float(np.max(np.abs(result.tension[1] / (EA * STRAIN) - 1.0))) < 2e-2
    assert periods >= 3
    assert abs(f / f_ref - 1.0) < TOL_FREQUENCY[method], f"{method}: f1 = {f:.6f} Hz, closed form {f_ref:.6f} Hz"


@pytest.mark.parametrize("method", ALL_METHODS)
def test_added_mass_ratio(method, string_runs):
    """f1(C_a = 0)/f1(C_a = 1) = √(μ_n(1)/μ_n(0)) = √2: the added mass, and only it, sets the ratio."""
    f1_with, *_ = string_runs(method, 1.0)
    f1_without, *_ = string_runs(method, 0.0)
    want = math.sqrt(normal_inertia(1.0) / normal_inertia(0.0))
    got = f1_without / f1_with
    assert abs(got / want - 1.0) < TOL_RATIO[method], f"{method}: ratio {got:.6f}, closed form {want:.6f}"


@pytest.mark.parametrize("bending", [0.0, BENDING], ids=["string", "beam_string"])
@pytest.mark.parametrize("method", sorted(TOL_AMPLITUDE))
def test_string_keeps_ringing_without_drag(method, bending, string_runs):
    """Drag off, no damping: the first mode keeps its amplitude (M3: the centred box has no numerical damping)."""
    _, decay, _, _ = string_runs(method, 1.0, bending)
    assert abs(decay - 1.0) < TOL_AMPLITUDE[method], f"{method}: amplitude ratio over the run {decay:.5f}"


@pytest.mark.parametrize("method", ALL_METHODS)
def test_beam_string_frequency_includes_the_added_mass(method, string_runs):
    """With EI = GJ = BENDING (bending equations in every method): f1 of the pinned beam-string
    √((EI k⁴ + T k²)/μ)/2π with μ = (m + C_a ρ_w π d²/4)/(1 + ε) per stretched metre."""
    f, _, periods, result = string_runs(method, 1.0, BENDING)
    f_ref = string_f1(1.0, BENDING)
    assert np.all(np.isfinite(result.moment_binormal))  # the bending equations ran (flexible ones give NaN)
    assert periods >= 3
    assert abs(f / f_ref - 1.0) < TOL_BEAM_FREQUENCY[method], f"{method}: f1 = {f:.6f} Hz, closed form {f_ref:.6f} Hz"
