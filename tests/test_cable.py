"""The paper's cable and its pay-out law, pinned to numbers printed in physics.md and issue #9.

Every expected value here is written out from the documents, not recomputed by the code under
test: a wrong GJ or a wrong pay-out law is shared by every method and every reference, so no
comparison between them can catch it. The tolerance is half a unit in the last printed digit.
"""

from __future__ import annotations

import numpy as np
import pytest

from tetherlab.cable import CableProperties


def _half_ulp(printed: str) -> float:
    """Half a unit in the last digit of a printed decimal such as ``"3.387e8"`` or ``"31.867"``."""
    mant, _, exp = printed.lower().partition("e")
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 0.5 * 10.0 ** (-decimals + (int(exp) if exp else 0))


def _within_print(value: float, printed: str) -> bool:
    return abs(value - float(printed)) <= _half_ulp(printed)


def test_half_ulp_helper() -> None:
    assert _half_ulp("3.387e8") == pytest.approx(5e4)
    assert _half_ulp("31.867") == pytest.approx(5e-4)
    assert _within_print(3.38664e8, "3.387e8") and not _within_print(3.3864e8, "3.387e8")


# physics.md §1.4 (d = 0.028 m, E = 550 GPa, G = 180 GPa, solid circular section)
PHYSICS_1_4 = {
    "area_m2": "6.1575e-4",
    "I_m4": "3.0172e-8",
    "J_m4": "6.0344e-8",
    "EA_N": "3.387e8",
    "EI_Nm2": "1.6595e4",
    "GJ_Nm2": "1.0862e4",
    "weight_N_per_m": "9.3195",
    "wet_weight_N_per_m": "3.2427",
    "dry_weight_N_per_m": "9.3122",
    "normal_inertia_water_kg_per_m": "1.5694",
    "axial_wave_speed_m_per_s": "1.888e4",
    "bending_length_m": "17.2",
}


@pytest.fixture
def paper_cable(load_named) -> CableProperties:
    return load_named("paper_acceleration").cable


@pytest.mark.parametrize("name", ["EA", "EI", "GJ"])
def test_paper_stiffnesses_match_physics_1_4(paper_cable, name) -> None:
    value = getattr(paper_cable, name)
    printed = PHYSICS_1_4[f"{name}_N" if name == "EA" else f"{name}_Nm2"]
    assert _within_print(value, printed), (name, value, printed)


@pytest.mark.parametrize("key", sorted(PHYSICS_1_4))
def test_paper_derived_table_matches_physics_1_4(paper_cable, load_named, key) -> None:
    env = load_named("paper_acceleration").environment
    d = paper_cable.derived(env.water_density, env.air_density, env.gravity)
    assert _within_print(d[key], PHYSICS_1_4[key]), (key, d[key])


def test_stiffness_overrides_win(paper_cable) -> None:
    from dataclasses import replace

    c = replace(paper_cable, axial_stiffness=1.0e6, bending_stiffness=240.0, torsional_stiffness=12.0)
    assert (c.EA, c.EI, c.GJ) == (1.0e6, 240.0, 12.0)
    assert c.flexible().EI == 0.0 and c.flexible().GJ == 0.0 and c.flexible().is_flexible


# issue #9 item 7: ℓ(t) of paper_acceleration (chord law)
PAPER_ACCELERATION_LENGTH = {20.0: "31.867", 40.0: "37.552", 50.0: "41.392"}


def test_paper_acceleration_chord_payout(load_named) -> None:
    sc = load_named("paper_acceleration")
    assert sc.winch.payout == "chord"
    times = np.array(sorted(PAPER_ACCELERATION_LENGTH))
    got = sc.motion.length(times)
    for t, ell in zip(times, got):
        assert _within_print(float(ell), PAPER_ACCELERATION_LENGTH[float(t)]), (t, ell)
    assert float(sc.motion.length(np.array([0.0]))[0]) == pytest.approx(30.0, abs=5e-4)
