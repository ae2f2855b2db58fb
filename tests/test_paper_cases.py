"""M1 on the paper's cases: time-step convergence (acceleration) and the compounded roll.

The convergence study runs ``paper_acceleration`` to t = 40 s at Δt = 0.2, 0.1 and 0.05 s
(the last beyond the single-shooting limit, so the κℓ rule switches to multiple shooting).
The RK4 step in s is scaled with Δt (ds = 2.5 Δt, 0.25 m at Δt = 0.1 s): the implicit step
makes the ODE in s stiffer as Δt shrinks (κ ∝ 1/Δt), and with a fixed ds the RK4 error
∝ (κ ds)⁴ grows as Δt → 0 and hides the time error (measured: with ds = 0.25 m fixed the
end tensions change by 6e-4 N from 0.4 → 0.2 s and by 1.1e-3 N from 0.2 → 0.1 s). With κ ds
fixed the observed order is BDF2's (1.9 measured). It is reported through ``record_property``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tetherlab import reference as ref
from tetherlab.solvers import run

HALVING_TOL = 1e-2  # end tensions at t = 40 s change by less than 1 % when Δt is halved (issue 2)
ORDER_RANGE = (1.5, 2.5)  # observed order in Δt at t = 40 s (BDF2)
DS_PER_DT = 2.5  # RK4 step in s per time step, m/s (κ·ds constant across the study)
TORSION_TOL = 2e-2  # compounded case: M_t(t) within 2 % of GJ·γ_v(t)/ℓ(t)
ROLL_TENSION_TOL = 1e-2  # compounded case: tension with roll minus without roll, relative
ROLL_SHEAR_TOL = 1e-2  # |S| at the vehicle with roll vs without, relative
ROLL_SHEAR_ANGLE_TOL = math.radians(10.0)  # the material-frame shear turns with γ (plus the coupling)
T_CHECK = 40.0


@pytest.fixture(scope="module")
def acceleration_runs(load_named):
    base = load_named("paper_acceleration")
    out = {}
    for dt in (0.2, 0.1, 0.05):
        sc = base.override({"simulation": {"dt": dt, "duration": T_CHECK, "output_interval": 0.4}})
        out[dt] = run(sc, "shooting", options={"ds": DS_PER_DT * dt})
    return out


def _end_tensions_at(res, t: float) -> np.ndarray:
    k = int(np.argmin(np.abs(res.time - t)))
    assert abs(res.time[k] - t) < 1e-9
    return res.tension[k, [0, -1]]


def test_acceleration_converges_when_dt_is_halved(acceleration_runs, record_property):
    T = {dt: _end_tensions_at(r, T_CHECK) for dt, r in acceleration_runs.items()}
    change = np.abs(T[0.05] - T[0.1]) / np.abs(T[0.05])
    assert np.all(change < HALVING_TOL)
    # the tension has grown a lot over the manoeuvre (chord pay-out), so the check is not vacuous
    assert np.all(T[0.05] > 2.0 * acceleration_runs[0.05].tension[0, [0, -1]])
    # Δt = 0.05 s is beyond the single-shooting limit: the κℓ rule chose multiple shooting
    used = acceleration_runs[0.05].meta["step_stats"]["shooting"]
    assert any(u.startswith("multiple") for u in used)
    assert acceleration_runs[0.05].meta["kappa_l_max"] > 15.0
    assert acceleration_runs[0.2].meta["step_stats"]["shooting"].count("single") == len(
        acceleration_runs[0.2].meta["step_stats"]["shooting"])
    for dt, res in acceleration_runs.items():  # the step actually used is the scenario's, every step counted
        assert res.stats.dt == dt and res.stats.time_steps == round(T_CHECK / dt)
        assert res.stats.nonlinear_iterations >= sum(res.meta["step_stats"]["iterations"])
    d1 = np.abs(T[0.2] - T[0.1])
    d2 = np.abs(T[0.1] - T[0.05])
    order = np.log2(d1 / d2)
    for end, k in (("lower", 0), ("upper", 1)):
        record_property(f"observed_order_{end}", float(order[k]))
        record_property(f"relative_change_{end}", float(change[k]))
    assert np.all((order > ORDER_RANGE[0]) & (order < ORDER_RANGE[1]))


@pytest.fixture(scope="module")
def compound_runs(load_named):
    sc = load_named("paper_compound")
    rolled = run(sc, "shooting")
    still = run(sc.override({"lower_end": {"roll_rate": 0.0}}), "shooting")
    return sc, rolled, still


def test_compound_torsion_follows_uniform_twist(compound_runs):
    sc, res, _ = compound_runs
    gamma_v = sc.motion.roll_angle(res.time)
    # Δγ = γ(ℓ) − γ(0) = −γ_v with the winch fixed in torsion
    expected = ref.uniform_torsion(sc.cable.GJ, -gamma_v, res.length)
    rolling = gamma_v > math.radians(5.0)
    assert np.count_nonzero(rolling) > 10
    for idx in (0, -1):
        Mt = res.moment_torsion[rolling, idx]
        assert np.max(np.abs(Mt / expected[rolling] - 1.0)) < TORSION_TOL
    # E4: the torsion is constant along the cable
    assert np.max(np.ptp(res.moment_torsion, axis=1)) < 1e-6 * np.max(np.abs(expected))


def test_compound_roll_leaves_tension_unchanged(compound_runs):
    sc, res, still = compound_runs
    dT = np.abs(res.tension - still.tension)
    assert np.max(dT / np.abs(still.tension)) < ROLL_TENSION_TOL
    # in the material frame the shears exchange: S_n → S_n0 cos γ, S_b → −S_n0 sin γ at the vehicle.
    # The shear magnitude is unchanged; its material-frame angle follows γ, turned further by
    # the torsion–bending coupling (≈ 5° at 90° of roll with M_t ≈ 470 N·m).
    gam = sc.motion.roll_angle(res.time)
    S_roll = np.hypot(res.shear_normal[:, 0], res.shear_binormal[:, 0])
    S_still = np.hypot(still.shear_normal[:, 0], still.shear_binormal[:, 0])
    assert np.max(np.abs(S_roll / S_still - 1.0)) < ROLL_SHEAR_TOL
    angle = np.arctan2(-res.shear_binormal[:, 0], res.shear_normal[:, 0]) - np.arctan2(
        -still.shear_binormal[:, 0], still.shear_normal[:, 0])
    turn = np.angle(np.exp(1j * (angle - gam)))  # wrapped to (−π, π]
    assert np.max(np.abs(turn)) < ROLL_SHEAR_ANGLE_TOL
    assert np.degrees(np.max(np.abs(gam))) == pytest.approx(90.0)
    assert res.twist[-1, 0] == pytest.approx(gam[-1], abs=1e-9)
