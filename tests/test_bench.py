"""tetherlab bench: the scoring against references, order fits, Pareto front, a bench that flags
a deliberately wrong method, and a tiny bench run that writes JSON, table and plots with every
available method.

The scoring is checked on a pseudo-method built from the shared static state (which matches the
closed forms to ~1e-11): perturbations of known size must come back as errors of that size, and an
error made to fall as h² must come back as order 2.
"""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tetherlab import bench, evaluate, solvers
from tetherlab.result import Result, ResultRecorder, RunStats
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
#: the deliberately wrong stand-in: its tensions × this (10 % high)
WRONG_FACTOR = 1.1
#: the tolerance the stand-ins declare (relative end tension against a closed form)
STANDIN_TOLERANCE = 0.005


def static_result(scenario: Scenario, method: str, variant: str | None = None, tension_factor: float = 1.0,
                  shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Result:
    """The static state held over the output times: tension × factor, position + shift, with RunStats."""
    st = static_state(scenario)
    rec = ResultRecorder(scenario.sigma())
    loads = st.loads()
    for t in scenario.output_times():
        rec.record(float(t), st.length, st.s, st.position + np.asarray(shift), {"tension": loads["tension"] * tension_factor})
    n = scenario.simulation.segments
    stats = RunStats(dt=scenario.simulation.dt, dt_rule="scenario [simulation] dt", time_steps=7, stepping_wall_time=1e-3 * n)
    return rec.build({"method": method, "variant": variant, "wall_time_s": 1e-3 * n}, stats=stats)


def static_runner(tension_factor: Any = 1.0, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
    """A pseudo-method runner; ``tension_factor`` may be a callable of the scenario (resolution-dependent errors)."""

    def runner(scenario: Scenario, method: str, variant: str | None = None, options: Any = None, progress: bool = False) -> Result:
        f = tension_factor(scenario) if callable(tension_factor) else tension_factor
        return static_result(scenario, method, variant, f, shift)

    return runner


def register_standin(monkeypatch: pytest.MonkeyPatch, name: str, factor: float) -> None:
    """Register a method ``name`` in the solver registry: the static state with tensions × factor,
    declaring a tolerance of STANDIN_TOLERANCE, run through solvers.run like any method."""
    def solve(scenario: Scenario, *, variant: str, options: dict[str, Any], progress: bool = False) -> Result:
        return static_result(scenario, name, None, factor)

    mod = types.ModuleType(f"tetherlab_test_{name}")
    mod.METHOD = solvers.MethodSpec(  # type: ignore[attr-defined]
        name=name, title=f"{name}: the static state, tensions x {factor}", variants=("default",), options=(),
        time_step=lambda sc, v, o: (sc.simulation.dt, "scenario [simulation] dt"), tolerance=STANDIN_TOLERANCE,
        tolerance_note="end tensions, static cases", models=lambda sc, v: frozenset({"tension", "twist"}), solve=solve)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(solvers.METHODS, name, mod.__name__)


@pytest.fixture(scope="module")
def two_media() -> Scenario:
    return bench.scenario_by_name("catenary_two_media")


def _ref(sc: Scenario) -> evaluate.Reference:
    ref = evaluate.closed_form_reference(sc)
    assert ref is not None and ref.kind == "closed_form"
    return ref


def test_static_state_scores_zero_against_closed_form(two_media: Scenario) -> None:
    m = evaluate.score(static_runner()(two_media, "x"), _ref(two_media))
    assert m.tension_error < STATIC_VS_CLOSED_FORM
    assert m.shape_error < STATIC_SHAPE_VS_CLOSED_FORM


@pytest.mark.parametrize("delta", [0.01, -0.03])
def test_known_tension_perturbation_is_measured(two_media: Scenario, delta: float) -> None:
    m = evaluate.score(static_runner(1.0 + delta)(two_media, "x"), _ref(two_media))
    assert m.tension_error == pytest.approx(abs(delta), rel=PERTURBATION_RTOL, abs=STATIC_VS_CLOSED_FORM)


def test_known_shape_shift_is_measured(two_media: Scenario) -> None:
    shift = (0.03, -0.04, 0.0)  # |shift| = 0.05 m
    m = evaluate.score(static_runner(shift=shift)(two_media, "x"), _ref(two_media))
    assert m.shape_error == pytest.approx(0.05, abs=STATIC_SHAPE_VS_CLOSED_FORM)


def test_free_end_error_is_relative_to_the_other_end() -> None:
    sc = bench.scenario_by_name("tank_pinned")
    ref = _ref(sc)
    t_ref = ref.fields["tension"][-1]
    assert t_ref[0] == pytest.approx(0.0, abs=1e-12) and t_ref[-1] > 0
    # a Result equal to the reference except +0.1 N at the free end
    times = sc.output_times()
    ten = ref.fields["tension"].copy()
    ten[:, 0] += 0.1
    zeros = np.zeros_like(ten)
    ell = np.full(times.size, sc.cable.length)
    res = Result(time=times, length=ell, wet_length=ell, entry_angle=np.full(times.size, np.nan), sigma=ref.sigma,
                 position=ref.position, tension=ten, shear_normal=zeros, shear_binormal=zeros, moment_torsion=zeros,
                 moment_normal=zeros, moment_binormal=zeros, twist=zeros)
    m = evaluate.score(res, ref)
    assert m.tension_error == pytest.approx(0.1 / t_ref[-1], rel=1e-9)
    assert m.shape_error == pytest.approx(0.0, abs=1e-12)


def test_observed_order_of_a_second_order_error(two_media: Scenario) -> None:
    """A pseudo-method whose tension error is exactly 5 h² (h = ℓ/N): the sweep must find order 2."""
    ell = two_media.cable.length
    runner = static_runner(lambda sc: 1.0 + 5.0 * (ell / sc.simulation.segments) ** 2)
    pts = bench.sweep(two_media, "pseudo", None, _ref(two_media), segments=(10, 20, 40, 80), runner=runner, warmup=False)
    assert [p.status for p in pts] == ["ok"] * 4
    for p in pts:
        assert p.tension_error == pytest.approx(5.0 * p.h**2, rel=1e-6)
        assert p.steps == 7 and p.wall_time_s == pytest.approx(1e-3 * p.segments)
        assert p.dt_used == two_media.simulation.dt and p.dt_rule == "scenario [simulation] dt"
    assert bench.observed_order(pts, "tension_error", "space") == pytest.approx(2.0, abs=ORDER_TOL)


def test_observed_order_ignores_errors_at_reference_accuracy() -> None:
    pts = [bench.Point("m", None, "s", "space", n, 0.1, 1.0 / n, tension_error=e) for n, e in ((10, 1e-2), (20, 2.5e-3), (40, 1e-12))]
    assert bench.observed_order(pts) == pytest.approx(2.0, abs=1e-9)
    assert math.isnan(bench.observed_order(pts[:1]))


def test_pareto_front_keeps_only_undominated_points() -> None:
    mk = lambda w, e: bench.Point("m", None, "s", "space", 10, 0.1, 0.1, tension_error=e, wall_time_s=w)  # noqa: E731
    a, b, c, d = mk(1.0, 1e-2), mk(2.0, 1e-3), mk(3.0, 5e-3), mk(0.5, 1e-1)
    assert bench.pareto_front([a, b, c, d]) == [d, a, b]


def test_failing_method_is_reported_not_scored(two_media: Scenario) -> None:
    def broken(scenario: Scenario, method: str, **kw: Any) -> Result:
        raise solvers.SolverError(method, "diverged on purpose", time=0.5, step=5)

    p = bench.run_point(two_media, "broken", None, _ref(two_media), sweep="space", h=1.0, runner=broken)
    assert p.status == "failed" and "diverged on purpose" in (p.error or "") and math.isnan(p.tension_error)
    assert bench.verdict(p) == "FAILED"


def test_bench_flags_a_wrong_method(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A registered stand-in that is 10 % off in tension is flagged in bench's table; an exact one is not."""
    register_standin(monkeypatch, "wrong", WRONG_FACTOR)
    register_standin(monkeypatch, "right", 1.0)
    config = bench.BenchConfig(methods=bench.method_variants(["wrong", "right"]), scenarios=["catenary_two_media"],
                               segments=TINY_SEGMENTS, dt_factors=(), repeats=1, scaling_segments=(), moordyn_segments=())
    report = bench.run_bench(config)
    pts = bench.report_points(report)
    wrong = [p for p in pts if p.method == "wrong"]
    right = [p for p in pts if p.method == "right"]
    assert len(wrong) == len(right) == len(TINY_SEGMENTS)
    assert all(p.status == "ok" and p.within is False and bench.verdict(p) == "EXCEEDS" for p in wrong)
    assert all(p.tension_error == pytest.approx(WRONG_FACTOR - 1.0, rel=1e-6) for p in wrong)
    assert all(p.within is True and bench.verdict(p) == "ok" for p in right)
    table = bench.write_report(report, tmp_path)["table"].read_text()
    rows = [line for line in table.splitlines() if line.startswith("| wrong |")]
    assert len(rows) == len(TINY_SEGMENTS) and all("EXCEEDS" in r and "0.5 %" in r for r in rows)
    assert not any("EXCEEDS" in line for line in table.splitlines() if line.startswith("| right |"))
    assert "**Flagged on catenary_two_media:** wrong (" in table


def test_bench_finds_scenarios_from_anywhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """By name from another directory (the shipped scenarios), by ./comparisons/scenarios/ first,
    and never relative to where the package is installed."""
    monkeypatch.chdir(tmp_path)
    assert bench.scenario_by_name("catenary_two_media").name == "catenary_two_media"
    local = tmp_path / "comparisons" / "scenarios"
    local.mkdir(parents=True)
    shipped = bench.scenario_path("catenary_two_media").parent
    for f in shipped.glob("*.toml"):  # with the files it names as its base
        (local / f.name).write_text(f.read_text())
    src = (local / "catenary_two_media.toml").read_text()
    assert 'name = "catenary_two_media"' in src
    (local / "catenary_two_media.toml").write_text(src.replace('name = "catenary_two_media"', 'name = "mine"'))
    assert bench.scenario_by_name("catenary_two_media").name == "mine"
    with pytest.raises(bench.ScenarioError, match="no_such_scenario"):
        bench.scenario_path("no_such_scenario")
    assert not bench.BENCH_LOG_DIR.is_absolute(), "outputs go under the current directory"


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
    assert report["incomplete"] is None
    written = bench.write_report(report, tmp_path)
    data = json.loads(written["json"].read_text())
    assert data["machine"]["cpu_count"] >= 1 and data["versions"]["numpy"] == np.__version__
    labels = {(p["method"], p["variant"]) for p in data["points"]}
    assert labels == set(pairs), "every available method and variant appears in the sweep"
    for p in data["points"]:
        assert p["status"] == "ok" or p["error"], "a failed point carries its error message"
        if p["status"] == "ok":  # the vehicle metrics against the closed form (a pinned vehicle: no offset)
            assert set(p["vehicle"]) == set(evaluate.VEHICLE_METRICS)
            assert p["vehicle"]["vehicle_position_error"] < 1e-9 and p["vehicle"]["thrust_error"] is None  # NaN -> null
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


def test_scaling_exponent_is_fitted_per_time_step() -> None:
    """cost ∝ N^p on log–log: an explicit method whose step shrinks as 1/N costs N² per simulated
    second at a linear cost per step; the target (issue #10) is the per-step exponent."""
    assert bench.exponent([(20, 1.0), (40, 2.0), (80, 4.0), (160, 8.0)]) == pytest.approx(1.0, abs=1e-12)
    assert bench.exponent([(20, 3.0), (40, 3.0)]) == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(bench.exponent([(20, 1.0), (40, float("nan")), (80, None)]))
    row = bench.ScalingRow("m", None, 40, 2.0, 1.0, 2.0, 0.5, 0.5, time_steps=1000)
    assert row.per_step_s == pytest.approx(0.5 * 2.0 / 1000)  # cost per simulated second × d / steps
