"""MoorDyn as an external peer (optional extra ``tetherlab[peers]``): the equivalent deck on the
fully submerged two-point catenary against the closed form, a moving vehicle end followed exactly,
the scenarios it cannot represent refused with their reason, and M2 beside it at the same N and Δt.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("moordyn", reason="moordyn is not installed (pip install -e .[peers]); CI installs it")

from tetherlab import bench  # noqa: E402
from tetherlab.peers.moordyn_peer import compare_with_lumped, not_representable, run_moordyn, write_deck  # noqa: E402
from tetherlab.reference import reference_for  # noqa: E402
from tetherlab.scenario import ScenarioError  # noqa: E402

pytestmark = pytest.mark.peers

#: end tensions: MoorDyn against the closed form, M2 against MoorDyn and the closed form (issue 6)
END_TENSION_TOL = 0.01
#: a MoorDyn coupled point sits where it is put (m)
PRESCRIBED_END_TOL = 1e-9
#: the common resolution of the M2 / MoorDyn comparison
SEGMENTS = 40
DT = 2.0e-4


@pytest.fixture(scope="module")
def submerged():
    return bench.scenario_by_name("catenary_submerged")


@pytest.fixture(scope="module")
def closed_form_ends(submerged):
    ref = reference_for(submerged)
    assert ref is not None, "the submerged catenary must have its closed form in tetherlab.reference"
    return np.asarray(ref.tension(np.array([0.0, submerged.cable.length])), dtype=float)


def test_submerged_catenary_is_representable_and_others_are_refused(submerged) -> None:
    assert not_representable(submerged) is None
    reasons = {name: not_representable(bench.scenario_by_name(name)) for name in
               ("catenary_two_media", "paper_acceleration", "current_two_point", "tank_pinned", "catenary_air")}
    assert "not under water" in reasons["catenary_two_media"]
    assert "payout" in reasons["paper_acceleration"]
    assert "current" in reasons["current_two_point"]
    assert "free" in reasons["tank_pinned"]
    assert "not under water" in reasons["catenary_air"]
    with pytest.raises(ScenarioError, match="MoorDyn can represent"):
        run_moordyn(bench.scenario_by_name("catenary_two_media"))


def test_deck_carries_the_scenario(submerged, tmp_path) -> None:
    deck = write_deck(submerged, tmp_path / "d.txt", segments=17, dt=3e-4).read_text()
    assert "1  tether  1  2  30  17  -" in deck
    assert "0.028  0.95  1000000" in deck and "1006  WtrDnsty" in deck and "RK4  tScheme" in deck
    assert "1  Coupled  0  -20  -6" in deck and "2  Coupled  0  0  -1" in deck


def test_moordyn_end_tensions_match_the_closed_form(submerged, closed_form_ends) -> None:
    res = run_moordyn(submerged, segments=SEGMENTS, dt=DT)
    ends = res.tension[:, [0, -1]]  # every output time, the initial condition included
    rel = np.abs(ends / closed_form_ends[None, :] - 1.0)
    assert np.all(rel < END_TENSION_TOL), f"MoorDyn {ends} vs closed form {closed_form_ends}: {rel}"
    assert set(res.not_modelled) == {"shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal"}
    assert res.stats is not None and res.stats.time_steps == round(submerged.simulation.duration / DT)
    assert res.stats.dt == DT and res.stats.function_evaluations == 4 * res.stats.time_steps
    np.testing.assert_allclose(res.position[:, 0], np.tile([0.0, -20.0, -6.0], (res.time.size, 1)), atol=PRESCRIBED_END_TOL)
    np.testing.assert_allclose(res.position[:, -1], np.tile([0.0, 0.0, -1.0], (res.time.size, 1)), atol=PRESCRIBED_END_TOL)


def test_moving_vehicle_end_follows_its_path(submerged) -> None:
    moving = submerged.override({"lower_end": {"motion": {"kind": "uniform", "velocity": [0.0, 0.5, 0.0]}}})
    assert not_representable(moving) is None
    res = run_moordyn(moving, segments=20, dt=DT)
    expect = moving.motion.vehicle_position(res.time)
    np.testing.assert_allclose(res.position[:, 0], expect, atol=PRESCRIBED_END_TOL)
    # moving 1 m towards the winch over the run slackens the line: the upper tension falls
    assert res.tension[-1, -1] < res.tension[0, -1]


def test_lumped_beside_moordyn_same_n_and_dt(submerged, closed_form_ends) -> None:
    row = compare_with_lumped(submerged, SEGMENTS, DT)
    assert row["tension_rel_diff"] < END_TENSION_TOL, row
    lumped = np.array([row["tension_lower_lumped"], row["tension_upper_lumped"]])
    assert np.all(np.abs(lumped / closed_form_ends - 1.0) < END_TENSION_TOL), (lumped, closed_form_ends)
    # the speed ratio is reported by `tetherlab bench` and comparisons/bench_moordyn.py, never asserted
    assert row["segments"] == SEGMENTS and row["dt"] == DT and row["zeta"] > 0
    assert row["stepping_lumped_s_per_s"] > 0
