"""Statics that converge on any machine (issue #18 item 2).

The shared static solver judges convergence relative to the problem's own scale and accepts a
line search that stalls at the round-off of its residual, within ``ROUND_OFF_FACTOR`` × the
tolerance, as converged (recording the achieved residual); a residual that stays further above
is a real non-convergence and raises. Before this rule the statics' test was an absolute
1e-10 m, and with today's numpy/scipy the neutral-body case stalled at 1.2e-7 m: every method
failed at step 0 (issue #18's table).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tetherlab.resources import scenario_path, shipped_scenarios
from tetherlab.scenario import load_scenario
from tetherlab.solvers import run
from tetherlab.statics import ROUND_OFF_FACTOR, STATIC_RTOL, StaticsError, newton, static_state

sys.path.insert(0, str(Path(__file__).resolve().parent))
import body_cases as bc  # noqa: E402

#: a collocation (rod) static state is accepted by scipy's solve_bvp at this relative residual
COLLOCATION_TOL = 1e-6


def _floored(floor: float, root: float = 3.0):
    """r(p) = (p − root) + floor·sign(p − root): a residual that jumps by 2·floor at its root and
    never falls below ``floor``, the shape of an adaptive s-integration's end residual whose step
    sequence changes discretely near the root. Newton creeps up to the jump and its line search
    then finds no decrease, at |r| just above ``floor``."""

    def residual(p: np.ndarray) -> np.ndarray:
        d = float(p[0]) - root
        return np.array([d + math.copysign(floor, d)])

    return residual


def test_round_off_stall_is_accepted_with_a_tiny_tolerance():
    """A tolerance far below what the residual can resolve (1e-16 of the scale): Newton stalls at
    the residual's round-off and is accepted as converged, with the achieved residual returned."""
    scale = 10.0
    rtol = 1e-16
    tol = rtol * scale
    out = newton(_floored(20.0 * tol), np.array([0.0]), rtol=rtol, residual_scale=scale, max_iter=200,
                 scale=np.array([1.0]), what="floored")
    assert out.stalled
    assert out.tolerance == pytest.approx(tol)
    assert tol < out.residual <= ROUND_OFF_FACTOR * tol
    assert out.x[0] == pytest.approx(3.0, abs=1e-12)
    # the old absolute test (1e-10 m) with this tolerance had raised: the stall is what saves it


def test_smooth_problem_converges_without_a_stall():
    out = newton(lambda p: np.array([p[0] ** 2 - 2.0]), np.array([1.0]), rtol=1e-12, residual_scale=2.0,
                 max_iter=50, scale=np.array([1.0]), what="sqrt2")
    assert not out.stalled and out.residual < 2e-12
    assert out.x[0] == pytest.approx(math.sqrt(2.0), rel=1e-12)


def test_real_non_convergence_is_rejected():
    """A residual that stalls 1e3 × above the tolerance is not round-off: it raises, naming the
    residual and the tolerance. Two ways: noise 1e3 × the tolerance, and no root at all
    (r = p² + 1e3 tol, whose smallest residual is 1e3 × the tolerance)."""
    scale, rtol = 10.0, 1e-9
    tol = rtol * scale
    with pytest.raises(StaticsError, match="line search failed.*tolerance"):
        newton(_floored(1e3 * tol), np.array([0.0]), rtol=rtol, residual_scale=scale, max_iter=200,
               scale=np.array([1.0]), what="floored")
    with pytest.raises(StaticsError, match="tolerance"):
        newton(lambda p: np.array([p[0] ** 2 + 1e3 * tol]), np.array([1.0]), rtol=rtol, residual_scale=scale,
               max_iter=200, scale=np.array([1.0]), what="no root")


def test_tolerance_is_relative_to_the_scale():
    """The same relative problem at scales 1e-3 and 1e3 converges in the same iterations."""
    its = []
    for scale in (1e-3, 1.0, 1e3):
        out = newton(lambda p, s=scale: np.array([(p[0] ** 3 - 8.0) * s]), np.array([1.0]), rtol=1e-12,
                     residual_scale=scale, max_iter=60, scale=np.array([1.0]), what="cubic")
        assert out.x[0] == pytest.approx(2.0, rel=1e-10)
        its.append(out.iterations)
    assert len(set(its)) == 1, its


def _assert_converged(st, sc) -> None:
    name = sc.name
    info = st.info
    assert np.all(np.isfinite(st.force)) and np.all(np.isfinite(st.position)), name
    if "residual_relative" in info:  # the flexible Newton ran: judged relative to ℓ
        assert info["residual_relative"] <= ROUND_OFF_FACTOR * STATIC_RTOL, (name, info)
    if str(info.get("method", "")).startswith(("collocation", "dynamic relaxation")):
        assert info["achieved_residual"] <= COLLOCATION_TOL, (name, info)
    # the end positions are the scenario's
    assert np.allclose(st.position[-1], sc.winch.position, atol=1e-6 * st.length), name


@pytest.mark.parametrize("name", shipped_scenarios())
def test_shared_statics_converge_on_every_shipped_scenario(name):
    sc = load_scenario(scenario_path(name))
    _assert_converged(static_state(sc), sc)


BODY_CASES = {
    "held": lambda d: bc.held_body_scenario(d, duration=1.0),
    "neutral": lambda d: bc.neutral_body_scenario(d, duration=1.0),
    "drop": lambda d: bc.drop_scenario(d),
}


@pytest.mark.parametrize("case", sorted(BODY_CASES))
def test_shared_statics_converge_on_the_body_cases(case, tmp_path):
    sc = load_scenario(BODY_CASES[case](tmp_path))
    _assert_converged(static_state(sc), sc)


def test_neutral_body_stall_reaches_run_stats(tmp_path):
    """The neutral body's line hangs straight down to a zero end force, where the flexible
    Newton stalls at round-off: the run goes on, and RunStats records the achieved residual and
    the stall."""
    sc = load_scenario(bc.neutral_body_scenario(tmp_path, duration=0.2))
    st = static_state(sc)
    res = run(sc, "boxfd")
    assert res.stats is not None
    assert res.stats.static_residual == pytest.approx(st.info["achieved_residual"])
    assert res.stats.round_off_stalls >= int(st.info.get("round_off_stall", False))
    assert res.stats.static_residual <= COLLOCATION_TOL
