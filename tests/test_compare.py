"""tetherlab.compare: the comparison mathematics on closed forms with known perturbations,
the pipeline (tables, failures, exit status, CLI) with an in-process stand-in method, and
end to end with every method available at test time (catenary_two_media; Fig. 9 with M1)."""

from __future__ import annotations

import csv
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tetherlab import cli, compare, solvers
from tetherlab.reference import TANK_OBSERVATION_POINTS, reference_for
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"

#: exactness of the comparison arithmetic on constructed Results (floating point only)
EXACT = 1e-9
#: a perturbation large against EXACT and small against any tolerance
PERTURBATION = 0.003
#: a shape offset, m
OFFSET = 0.02
#: variants documented by their method as refusing a flexible cable (EI = GJ = 0): on the
#: flexible catenary they may fail with a message naming EI; if they run they must meet the tolerance
REFUSES_FLEXIBLE: dict[str, str] = {"boxfd[like-for-like]": "EI"}


def _scenario(name: str):
    return load_scenario(SCENARIOS / f"{name}.toml")


def closed_form_result(scenario, factor=1.0, offset=0.0, label="standin", variant=None, time_factor=None) -> Result:
    """A Result sampled from the scenario's closed form: tension × factor (× (1 + time_factor·t)),
    position shifted by ``offset`` along x, on a grid finer than the scenario's σ grid."""
    ref = reference_for(scenario)
    assert ref is not None
    rec = ResultRecorder(np.linspace(0.0, 1.0, 2 * scenario.simulation.output_points - 1))
    ell = ref.length
    s = np.linspace(0.0, ell, 801)
    pos = ref.position(s) + np.array([offset, 0.0, 0.0])
    T = ref.tension(s)
    times = scenario.output_times()
    for t in times:
        f = factor * (1.0 + (time_factor or 0.0) * t)
        rec.record(float(t), ell, s, pos, {"tension": T * f})
    return rec.build({"method": label, "variant": variant, "scenario": scenario.name, "step_stats": {"iterations": [2] * len(times)}})


@pytest.fixture
def standin(monkeypatch):
    """Register an in-process method ``standin`` (variants exact / perturbed / broken) built
    from the closed form; ``broken`` raises SolverError at a named step and time."""
    mod = types.ModuleType("tetherlab_test_standin")
    mod.VARIANTS = ("exact", "perturbed", "broken")

    def solve(scenario, *, variant=None, options=None, progress=False):
        if variant == "broken":
            raise solvers.SolverError("standin", "Newton did not converge (made to fail)", time=0.5, step=5, residual=1.0)
        return closed_form_result(scenario, 1.0 + (PERTURBATION if variant == "perturbed" else 0.0), variant=variant)

    mod.solve = solve
    monkeypatch.setitem(sys.modules, "tetherlab_test_standin", mod)
    monkeypatch.setitem(solvers.METHODS, "standin", "tetherlab_test_standin")
    return mod


# ---------------------------------------------------------------------------------------
# mathematics on constructed Results
# ---------------------------------------------------------------------------------------


def test_score_recovers_known_perturbation():
    sc = _scenario("catenary_two_media")
    t, sig = sc.output_times(), sc.sigma()
    ref = compare.closed_form_reference(sc, t, sig)
    assert ref is not None and ref.closed_form and ref.position is not None
    res = compare.resample(closed_form_result(sc, 1.0 + PERTURBATION, offset=OFFSET), t, sig)
    s = compare.score(res, ref, tolerance=2 * PERTURBATION)
    assert s.end_tension_error == pytest.approx(PERTURBATION, rel=1e-6)
    assert s.position_rms == pytest.approx(OFFSET, rel=1e-6)
    assert s.tension_max == pytest.approx(PERTURBATION * float(np.max(ref.fields["tension"])), rel=1e-6)
    assert s.within is True
    assert compare.score(res, ref, tolerance=0.5 * PERTURBATION).within is False
    exact = compare.score(compare.resample(closed_form_result(sc), t, sig), ref, tolerance=EXACT)
    assert exact.end_tension_error < EXACT and exact.within is True


def test_resample_is_exact_for_bilinear_fields():
    sc = _scenario("catenary_two_media")
    base = closed_form_result(sc)
    tt, ss = base.time, base.sigma
    lin = 3.0 + 2.0 * tt[:, None] - 5.0 * ss[None, :] + 0.7 * tt[:, None] * ss[None, :]
    base.tension = lin
    t_new = np.linspace(tt[0], tt[-1], 7)
    s_new = np.linspace(0.0, 1.0, 13)
    r = compare.resample(base, t_new, s_new)
    expect = 3.0 + 2.0 * t_new[:, None] - 5.0 * s_new[None, :] + 0.7 * t_new[:, None] * s_new[None, :]
    assert np.max(np.abs(r.tension - expect)) < EXACT
    with pytest.raises(ValueError, match="do not cover"):
        compare.resample(base, np.array([tt[0], tt[-1] + 1.0]), s_new)


def test_tank_window_and_observation_errors():
    sc = _scenario("tank_pinned")
    ref = reference_for(sc)
    t = sc.output_times()
    cf = compare.closed_form_reference(sc, t, sc.sigma())
    # the steady closed form holds over the final 10 s only
    assert cf.valid.sum() == round(compare.STEADY_WINDOW / sc.simulation.output_interval) + 1
    assert cf.time[cf.valid][0] == pytest.approx(t[-1] - compare.STEADY_WINDOW)
    # a tension that is 2 % high at the end and drifts linearly over the window: the paper's
    # metric (mean over the final window) sees the mean of the drift
    drift = 0.001
    res = closed_form_result(sc, 1.02, time_factor=drift)
    pts = TANK_OBSERVATION_POINTS
    errs = compare.observation_errors(res, pts, ref.tension(np.array(pts)))
    t_mean = float(np.mean(res.time[res.time >= res.time[-1] - compare.STEADY_WINDOW - 1e-9]))
    assert errs == pytest.approx(np.full(len(pts), 1.02 * (1 + drift * t_mean) - 1.0), rel=1e-6)
    # the free end carries no tension: the end-tension error is the winch end's, over the window
    sc_ = compare.score(compare.resample(res, t, sc.sigma()), cf)
    assert sc_.end_tension_error == pytest.approx(1.02 * (1 + drift * t[-1]) - 1.0, rel=1e-6)


def test_fig9_table_layout_and_errors(standin):
    sc = _scenario("tank_clamped")
    runs = compare.run_methods(sc, compare.plan_runs(["standin"]), parallel=False)
    tables = compare.observation_tables(sc, runs)
    # the clamped rig: axial tension and the resultant |F| the gauges read
    assert [t.quantity for t in tables] == ["tension", "force_magnitude"]
    tab = tables[0]
    assert tab.points == TANK_OBSERVATION_POINTS
    assert np.all(tab.errors["standin[exact]"] < EXACT)
    assert tab.errors["standin[perturbed]"] == pytest.approx(np.full(4, PERTURBATION), rel=1e-6)
    # the stand-in models no shears: no |F| error is claimed for it
    assert np.all(np.isnan(tables[1].errors["standin[exact]"]))
    md = tab.markdown()
    assert "| point | s from free end (m) | reference (N) | standin[exact] | standin[perturbed] |" in md
    assert "| 3 | 1.40 |" in md and "standin[broken]: FAILED" in md
    rms = tab.rms_between[("standin[exact]", "standin[perturbed]")]
    assert rms.shape == (4,) and np.all(rms > 0)


def test_solver_counts_layouts():
    assert compare.solver_counts({"steps": 10, "iterations": 31}) == (10, 31)
    assert compare.solver_counts({"step_stats": {"newton_iterations": [1, 2, 3], "residual": [0, 0, 0]}}) == (3, 6)
    assert compare.solver_counts({"step_stats": [{"iterations": 2}, {"iterations": 4}]}) == (2, 6)
    assert compare.solver_counts({}) == (None, None)
    assert compare.solver_counts({"rk4_steps": 1340}) == (1340, None)
    # per-step lists win over an RK4 count in s; totals win over sums
    assert compare.solver_counts({"rk4_steps": 166, "newton_iterations_total": 7,
                                  "step_stats": {"time": [0.1, 0.2], "newton_iterations": [3, 3]}}) == (2, 7)
    assert compare.solver_counts({"step_stats": {"steps": 20, "newton_iterations_mean": 1.5}}) == (20, 30)


def test_plan_runs_expands_variants(standin):
    plan = compare.plan_runs(["standin"])
    assert plan == [("standin", "exact"), ("standin", "perturbed"), ("standin", "broken")]
    assert compare.plan_runs(["standin"], ["perturbed"]) == [("standin", "perturbed")]


# ---------------------------------------------------------------------------------------
# the pipeline, in process
# ---------------------------------------------------------------------------------------


def test_compare_pipeline_reports_failure_and_scores(standin, tmp_path):
    sc = _scenario("catenary_two_media")
    cmp = compare.compare(sc, methods=["standin"], out_dir=tmp_path, parallel=False)
    assert [r.label for r in cmp.runs] == ["standin[exact]", "standin[perturbed]", "standin[broken]"]
    assert cmp.exit_status == 0
    broken = cmp.run("standin[broken]")
    assert not broken.ok and "step 5" in broken.error and "t = 0.5 s" in broken.error
    assert cmp.scores["standin[perturbed]"].end_tension_error == pytest.approx(PERTURBATION, rel=1e-4)
    assert cmp.scores["standin[exact]"].end_tension_error < 1e-6
    # the pairwise max |ΔT| is the perturbation of the largest tension
    tmax = float(np.max(cmp.reference.fields["tension"]))
    assert cmp.pairwise[("standin[exact]", "standin[perturbed]")] == pytest.approx(PERTURBATION * tmax, rel=1e-4)
    trms = float(np.sqrt(np.mean(cmp.reference.fields["tension"] ** 2)))
    assert cmp.pairwise_rms[("standin[perturbed]", "standin[exact]")] == pytest.approx(PERTURBATION * trms, rel=1e-3)
    md = (tmp_path / "comparison.md").read_text()
    assert "standin[broken] | FAILED" in md and "Newton did not converge" in md
    rows = list(csv.DictReader((tmp_path / "comparison.csv").open()))
    assert [r["method"] for r in rows] == [r.label for r in cmp.runs]
    assert rows[2]["status"] == "failed"
    assert float(rows[1]["end_tension_rel_error"]) == pytest.approx(PERTURBATION, rel=1e-4)
    for name in ("end_loads", "shapes", "reference_difference", "rrd"):
        assert cmp.files[name].stat().st_size > 1000, name
    assert cmp.timings["logging"] > 0.0 and cmp.timings["total"] >= cmp.timings["logging"]


def test_compare_against_a_method(standin):
    sc = _scenario("catenary_two_media")
    cmp = compare.compare(sc, methods=["standin"], variants=["exact", "perturbed"], reference="standin[exact]",
                          parallel=False, write=False)
    assert cmp.reference is not None and not cmp.reference.closed_form and not cmp.files
    s = cmp.scores["standin[perturbed]"]
    assert s.end_tension_error == pytest.approx(PERTURBATION, rel=1e-6) and s.within is None
    assert cmp.scores["standin[exact]"].end_tension_error == 0.0
    none = compare.compare(sc, methods=["standin"], variants=["exact"], reference="none", parallel=False, write=False)
    assert none.reference is None and not none.scores
    with pytest.raises(KeyError, match="neither a mode"):
        compare.compare(sc, methods=["standin"], variants=["exact"], reference="bogus", parallel=False, write=False)


def test_compare_all_failed_exit_status(standin, tmp_path):
    sc = _scenario("catenary_two_media")
    cmp = compare.compare(sc, methods=["standin", "no_such_method"], variants=["broken"], out_dir=tmp_path, parallel=False)
    assert cmp.exit_status == 1
    assert "unknown method 'no_such_method'" in cmp.run("no_such_method").error


def test_compare_cli_prints_table(standin, tmp_path, capsys):
    status = cli.main(["compare", str(SCENARIOS / "catenary_two_media.toml"), "--methods", "standin",
                       "--variants", "exact,broken", "--out", str(tmp_path), "--serial", "-q"])
    out = capsys.readouterr().out
    assert status == 0
    assert "| standin[exact] | ok |" in out and "| standin[broken] | FAILED" in out
    assert (tmp_path / "comparison.md").is_file() and (tmp_path / "pairwise.csv").is_file()


# ---------------------------------------------------------------------------------------
# end to end with the methods available now
# ---------------------------------------------------------------------------------------


def _available() -> list[str]:
    return solvers.available_methods()


def test_compare_every_available_method_within_tolerance(tmp_path):
    methods = _available()
    assert methods == list(solvers.METHODS), f"every registered method must import, have {methods}"
    cmp = compare.compare(_scenario("catenary_two_media"), methods=methods, out_dir=tmp_path, parallel=True)
    md = (tmp_path / "comparison.md").read_text()
    failures = []
    for r in cmp.runs:
        assert f"| {r.label} |" in md
        if not r.ok:
            if r.label in REFUSES_FLEXIBLE and REFUSES_FLEXIBLE[r.label] in r.error:
                assert f"| {r.label} | FAILED" in md
                continue
            failures.append(f"{r.label}: failed: {r.error}")
            continue
        sc = cmp.scores[r.label]
        tol = compare.tolerance_for(r.label, r.method)
        assert np.isfinite(tol), f"{r.method} has no documented tolerance in compare.TOLERANCES"
        if not sc.within:
            failures.append(f"{r.label}: end-tension error {100 * sc.end_tension_error:.3f} % > {100 * tol:g} %")
    assert cmp.exit_status == 0
    assert not failures, "\n".join(failures)


def test_compare_method_made_to_fail_others_finish(tmp_path):
    methods = _available()
    assert len(methods) >= 2, f"needs two importable methods, have {methods}"
    victim = methods[0]
    methods = [victim, methods[-1]]  # the victim fails at once on its options; one other method runs
    cmp = compare.compare(_scenario("catenary_two_media"), methods=methods, out_dir=tmp_path, parallel=True,
                          options={victim: {"no_such_option_xyz": 1}})
    victims = [r for r in cmp.runs if r.method == victim]
    assert victims and all(not r.ok and "no_such_option_xyz" in r.error for r in victims)
    others = [r for r in cmp.runs if r.method != victim]
    assert any(r.ok for r in others), [r.error for r in others]
    assert cmp.exit_status == 0
    md = (tmp_path / "comparison.md").read_text()
    assert all(f"| {r.label} | FAILED" in md for r in victims)


def test_fig9_shooting_on_tank_pinned():
    sc = _scenario("tank_pinned")
    runs = compare.run_methods(sc, [("shooting", None)], parallel=False)
    assert runs[0].ok, runs[0].error
    (tab,) = [t for t in compare.observation_tables(sc, runs) if t.quantity == "tension"]
    err = tab.errors["shooting"]
    assert err[0] <= compare.FIG9_TOLERANCE_POINT1, tab.markdown()
    assert np.all(err[1:] <= compare.FIG9_TOLERANCE), tab.markdown()
