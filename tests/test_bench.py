"""tetherlab bench: the scoring against references, order fits, Pareto front, and a tiny bench run
that writes JSON, table and plots with every available method.

The scoring is checked on a pseudo-method built from the shared static state (which matches the
closed forms to ~1e-11): perturbations of known size must come back as errors of that size, and an
error made to fall as h² must come back as order 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tetherlab import bench
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario
from tetherlab.solvers import available_methods
from tetherlab.statics import static_state

#: the static state matches the closed-form catenary this well (relative end tension)
STATIC_VS_CLOSED_FORM = 1e-8
#: … and its shape this well (RMS, m: sampling of the static solution)
STATIC_SHAPE_VS_CLOSED_FORM = 1e-4
#: a known perturbation must be measured to this relative accuracy
PERTURBATION_RTOL = 1e-6
#: order recovered from an error built as C h^2 (exact power law)
ORDER_TOL = 1e-6
#: the tiny bench run: segment counts and scaling resolutions
TINY_SEGMENTS = (10, 20)
TINY_SCALING = (25, 50)
TINY_SCALING_DURATION = 0.2


def static_runner(
    tension_factor: Any = 1.0, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> Any:
    """A pseudo-method: the static state on the Result grid, tension × factor, position + shift.

    ``tension_factor`` may be a callable of the scenario (resolution-dependent errors).
    """

    def runner(scenario: Scenario, method: str, variant: str | None = None, options: Any = None, progress: bool = False) -> Result:
        st = static_state(scenario)
        f = tension_factor(scenario) if callable(tension_factor) else tension_factor
        rec = ResultRecorder(scenario.sigma())
        loads = st.loads()
        for t in scenario.output_times():
            rec.record(float(t), st.length, st.s, st.position + np.asarray(shift), {"tension": loads["tension"] * f})
        return rec.build({"method": method, "variant": variant, "wall_time_s": 1e-3 * scenario.simulation.segments, "steps": 7})

    return runner


@pytest.fixture(scope="module")
def two_media() -> Scenario:
    return bench.scenario_by_name("catenary_two_media")


def test_static_state_scores_zero_against_closed_form(two_media: Scenario) -> None:
    tgt = bench.closed_form_target(two_media)
    assert tgt is not None and tgt.kind == "closed_form"
    m = bench.score(static_runner()(two_media, "x"), tgt)
    assert m["tension_error"] < STATIC_VS_CLOSED_FORM
    assert m["shape_error"] < STATIC_SHAPE_VS_CLOSED_FORM


@pytest.mark.parametrize("delta", [0.01, -0.03])
def test_known_tension_perturbation_is_measured(two_media: Scenario, delta: float) -> None:
    tgt = bench.closed_form_target(two_media)
    m = bench.score(static_runner(1.0 + delta)(two_media, "x"), tgt)
    assert m["tension_error"] == pytest.approx(abs(delta), rel=PERTURBATION_RTOL, abs=STATIC_VS_CLOSED_FORM)


def test_known_shape_shift_is_measured(two_media: Scenario) -> None:
    tgt = bench.closed_form_target(two_media)
    shift = (0.03, -0.04, 0.0)  # |shift| = 0.05 m
    m = bench.score(static_runner(shift=shift)(two_media, "x"), tgt)
    assert m["shape_error"] == pytest.approx(0.05, abs=STATIC_SHAPE_VS_CLOSED_FORM)


def test_free_end_error_is_relative_to_the_other_end() -> None:
    sc = bench.scenario_by_name("tank_pinned")
    tgt = bench.closed_form_target(sc)
    assert tgt is not None
    sigma = sc.sigma()
    t_ref = tgt.tension(np.zeros(1), np.array([sc.cable.length]), sigma)[0]
    assert t_ref[0] == pytest.approx(0.0, abs=1e-12) and t_ref[-1] > 0
    # a Result equal to the reference in the window except +0.1 N at the free end
    times = sc.output_times()
    ten = np.tile(t_ref, (times.size, 1))
    ten[:, 0] += 0.1
    pos = np.tile(tgt.position(np.zeros(1), np.array([sc.cable.length]), sigma)[0], (times.size, 1, 1))
    zeros = np.zeros_like(ten)
    res = Result(time=times, length=np.full(times.size, sc.cable.length), wet_length=np.full(times.size, sc.cable.length),
                 entry_angle=np.full(times.size, np.nan), sigma=sigma, position=pos, tension=ten, shear_normal=zeros,
                 shear_binormal=zeros, moment_torsion=zeros, moment_normal=zeros, moment_binormal=zeros, twist=zeros)
    m = bench.score(res, tgt)
    assert m["tension_error"] == pytest.approx(0.1 / t_ref[-1], rel=1e-9)
    assert m["shape_error"] == pytest.approx(0.0, abs=1e-12)


def test_observed_order_of_a_second_order_error(two_media: Scenario) -> None:
    """A pseudo-method whose tension error is exactly 5 h² (h = ℓ/N): the sweep must find order 2."""
    ell = two_media.cable.length
    runner = static_runner(lambda sc: 1.0 + 5.0 * (ell / sc.simulation.segments) ** 2)
    tgt = bench.closed_form_target(two_media)
    pts = bench.sweep(two_media, "pseudo", None, tgt, segments=(10, 20, 40, 80), runner=runner, warmup=False)
    assert [p.status for p in pts] == ["ok"] * 4
    for p in pts:
        assert p.tension_error == pytest.approx(5.0 * p.h**2, rel=1e-6)
        assert p.steps == 7 and p.wall_time_s == pytest.approx(1e-3 * p.segments)
    assert bench.observed_order(pts, "tension_error", "space") == pytest.approx(2.0, abs=ORDER_TOL)


def test_observed_order_ignores_errors_at_reference_accuracy() -> None:
    pts = [bench.Point("m", None, "s", "space", n, 0.1, 1.0 / n, tension_error=e) for n, e in ((10, 1e-2), (20, 2.5e-3), (40, 1e-12))]
    assert bench.observed_order(pts) == pytest.approx(2.0, abs=1e-9)
    assert math.isnan(bench.observed_order(pts[:1]))


def test_pareto_front_keeps_only_undominated_points() -> None:
    mk = lambda w, e: bench.Point("m", None, "s", "space", 10, 0.1, 0.1, tension_error=e, wall_time_s=w)  # noqa: E731
    a, b, c, d = mk(1.0, 1e-2), mk(2.0, 1e-3), mk(3.0, 5e-3), mk(0.5, 1e-1)
    front = bench.pareto_front([a, b, c, d])
    assert front == [d, a, b]


def test_failing_method_is_reported_not_scored(two_media: Scenario) -> None:
    from tetherlab.solvers import SolverError

    def broken(scenario: Scenario, method: str, **kw: Any) -> Result:
        raise SolverError(method, "diverged on purpose", time=0.5, step=5)

    tgt = bench.closed_form_target(two_media)
    p = bench.run_point(two_media, "broken", None, tgt, sweep="space", h=1.0, runner=broken)
    assert p.status == "failed" and "diverged on purpose" in (p.error or "") and math.isnan(p.tension_error)


def test_tiny_bench_writes_json_table_plots_with_every_available_method(tmp_path: Path) -> None:
    pairs = bench.method_variants()
    config = bench.BenchConfig(
        methods=pairs,
        scenarios=["catenary_two_media"],
        segments=TINY_SEGMENTS,
        dt_factors=(),
        repeats=1,
        scaling_segments=TINY_SCALING,
        scaling_duration=TINY_SCALING_DURATION,
        moordyn_segments=(),
    )
    report = bench.run_bench(config)
    written = bench.write_report(report, tmp_path)
    data = json.loads(written["json"].read_text())
    assert data["machine"]["cpu_count"] >= 1 and data["versions"]["numpy"] == np.__version__
    labels = {(p["method"], p["variant"]) for p in data["points"]}
    assert labels == set(pairs), "every available method and variant appears in the sweep"
    for p in data["points"]:
        assert p["status"] == "ok" or p["error"], "a failed point carries its error message"
    scaled = {r["method"] for r in data["scaling"]["rows"]}
    assert scaled == {m for m, _ in pairs}, "every available method appears in the scaling study"
    table = written["table"].read_text()
    for m, v in pairs:
        assert (f"{m}[{v}]" if v else m) in table
    names = {p.name for p in written["plots"]}
    expected = {"pareto_catenary_two_media.png", "convergence_catenary_two_media.png"} | ({"scaling.png"} if pairs else set())
    assert expected <= names
    for p in written["plots"]:
        assert p.stat().st_size > 1000
    assert not list(tmp_path.glob(".*.tmp")), "no temporary files left behind"


def test_bench_cli_quick_on_one_method(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tetherlab.cli import main

    avail = available_methods()
    assert avail, "no method imports"
    monkeypatch.setattr(bench, "QUICK_SEGMENTS", TINY_SEGMENTS)
    monkeypatch.setattr(bench, "SCALING_SEGMENTS", TINY_SCALING)
    monkeypatch.setattr(bench, "QUICK_SCALING_DURATION", TINY_SCALING_DURATION)
    monkeypatch.setattr(bench, "QUICK_REPEATS", 1)
    monkeypatch.setattr(bench, "MOORDYN_SEGMENTS", ())
    method = "lumped" if "lumped" in avail else avail[0]
    out = tmp_path / "bench"
    rc = main(["bench", "--quick", "--methods", method, "--scenarios", "catenary_two_media", "--out", str(out)])
    data = json.loads((out / "results.json").read_text())
    assert {p["method"] for p in data["points"]} == {method}
    assert rc == (0 if any(p["status"] == "ok" for p in data["points"]) else 1)
    assert (out / "table.md").exists() and (out / "scaling.png").exists()
