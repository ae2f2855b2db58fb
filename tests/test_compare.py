"""tetherlab.compare: the comparison mathematics on closed forms with known perturbations,
the pipeline (tables, failures, exit status, CLI) with an in-process stand-in method, and
end to end with every method available at test time (catenary_two_media; Fig. 9 with M1)."""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

from tetherlab import cli, compare, evaluate, solvers
from tetherlab.reference import TANK_OBSERVATION_POINTS, reference_for
from tetherlab.result import Result, ResultRecorder, RunStats
from tetherlab.scenario import ScenarioError, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"

#: exactness of the comparison arithmetic on constructed Results (floating point only)
EXACT = 1e-9
#: a perturbation large against EXACT and small against any tolerance
PERTURBATION = 0.003
#: a shape offset, m
OFFSET = 0.02
#: the tolerance the stand-in declares (above PERTURBATION)
STANDIN_TOLERANCE = 0.005
#: variants documented by their method as refusing a flexible cable (EI = GJ = 0): on the
#: flexible catenary they may fail with a message naming EI; if they run they must meet the tolerance
REFUSES_FLEXIBLE: dict[str, str] = {"boxfd[like-for-like]": "EI"}
#: Fig. 9 tolerances of M1 on tank_pinned (issue 5): points 2–4, and point 1 (near the free end)
FIG9_TOLERANCE = 0.02
FIG9_TOLERANCE_POINT1 = 0.05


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
    stats = RunStats(dt=scenario.simulation.dt, dt_rule="scenario [simulation] dt", time_steps=len(times),
                     nonlinear_iterations=2 * len(times))
    return rec.build({"method": label, "variant": variant, "scenario": scenario.name}, stats=stats)


@pytest.fixture(autouse=True)
def _private_cache(monkeypatch, tmp_path_factory):
    """Cached references and wall times of these tests go to a temporary folder."""
    monkeypatch.setenv(evaluate.CACHE_ENV, str(tmp_path_factory.mktemp("cache")))


@pytest.fixture
def standin(monkeypatch):
    """Register an in-process method ``standin`` (variants exact / perturbed / broken) built
    from the closed form; ``broken`` raises SolverError at a named step and time."""
    mod = types.ModuleType("tetherlab_test_standin")

    def solve(scenario, *, variant=None, options=None, progress=False):
        if variant == "broken":
            raise solvers.SolverError("standin", "Newton did not converge (made to fail)", time=0.5, step=5, residual=1.0)
        return closed_form_result(scenario, 1.0 + (PERTURBATION if variant == "perturbed" else 0.0), variant=variant)

    mod.solve = solve
    mod.METHOD = solvers.MethodSpec(
        name="standin", title="the closed form, made exact, perturbed or broken", variants=("exact", "perturbed", "broken"),
        options=(), time_step=lambda sc, v, o: (sc.simulation.dt, "scenario [simulation] dt"), tolerance=STANDIN_TOLERANCE,
        tolerance_note="end tensions, closed forms", models=lambda sc, v: frozenset({"tension", "twist"}),
        solve=lambda sc, **kw: mod.solve(sc, **kw))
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
    # the steady closed form holds over the final 10 s only, and is compared with the mean there
    assert cf.valid.sum() == round(compare.STEADY_WINDOW / sc.simulation.output_interval) + 1
    assert cf.time[cf.valid][0] == pytest.approx(t[-1] - compare.STEADY_WINDOW)
    assert cf.average
    # a tension that is 2 % high and drifts linearly over the window: the paper's metric
    # (mean over the final window) sees the mean of the drift
    drift = 0.001
    res = closed_form_result(sc, 1.02, time_factor=drift)
    pts = TANK_OBSERVATION_POINTS
    errs = compare.observation_errors(res, pts, ref.tension(np.array(pts)))
    t_mean = float(np.mean(res.time[res.time >= res.time[-1] - compare.STEADY_WINDOW - 1e-9]))
    expect = 1.02 * (1 + drift * t_mean) - 1.0
    assert errs == pytest.approx(np.full(len(pts), expect), rel=1e-6)
    # the same mean sets the end-tension error; the free end (T_ref = 0, here T = 0 too) is
    # measured against the winch end's tension and adds nothing
    sc_ = compare.score(res, cf)
    assert sc_.tension_error == pytest.approx(expect, rel=1e-6)


def test_free_end_error_is_relative_to_the_other_end():
    sc = _scenario("tank_pinned")
    cf = compare.closed_form_reference(sc)
    res = closed_form_result(sc)
    res.tension[:, 0] += 0.1  # 0.1 N at the free end, where the reference carries none
    t_top = float(np.mean(cf.fields["tension"][cf.valid, -1]))
    assert compare.score(res, cf).tension_error == pytest.approx(0.1 / t_top, rel=1e-6)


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


def test_stats_are_read_from_the_result():
    sc = _scenario("catenary_two_media")
    res = closed_form_result(sc)
    res.stats = RunStats(dt=0.025, dt_rule="stability: test", time_steps=40, nonlinear_iterations=80,
                         warnings=["relaxation stopped at its cap"])
    cells = evaluate.stats_cells(res)
    assert cells["dt_used_s"] == 0.025 and cells["time_steps"] == 40 and cells["nonlinear_iterations"] == 80
    assert cells["warnings"] == ["relaxation stopped at its cap"]
    table = evaluate.stats_table(["standin"], [res])
    assert "| standin | 0.025 | stability: test | 40 | 80 |" in table and "relaxation stopped at its cap" in table
    assert evaluate.stats_cells(None)["dt_used_s"] is None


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
    calls = []
    monkey = standin.solve
    standin.solve = lambda *a, **k: calls.append(1) or monkey(*a, **k)
    with pytest.raises(ScenarioError, match="--reference"):
        compare.compare(sc, methods=["standin"], variants=["exact"], reference="bogus", parallel=False, write=False)
    assert not calls, "a bogus reference is refused before any solving"


def test_compare_all_failed_exit_status(standin, tmp_path):
    sc = _scenario("catenary_two_media")
    cmp = compare.compare(sc, methods=["standin"], variants=["broken"], out_dir=tmp_path, parallel=False)
    assert cmp.exit_status == 1
    with pytest.raises(ScenarioError, match="no_such_method"):
        compare.compare(sc, methods=["standin", "no_such_method"], out_dir=tmp_path, parallel=False)


def test_cli_refuses_a_bogus_reference_before_solving(standin, tmp_path, capsys):
    calls = []
    solve = standin.solve
    standin.solve = lambda *a, **k: calls.append(1) or solve(*a, **k)
    out = tmp_path / "out"
    status = cli.main(["compare", str(SCENARIOS / "catenary_two_media.toml"), "--methods", "standin", "--reference", "bogus",
                       "--out", str(out), "--serial", "-q"])
    err = capsys.readouterr().err
    assert status == 2 and "--reference" in err and "bogus" in err and len(err.strip().splitlines()) == 1
    assert not calls and not out.exists(), "refused before any solving or writing"


def test_serial_interrupt_keeps_finished_runs(standin, tmp_path, monkeypatch):
    """SIGINT during the second run: the first Result is kept, nothing after it runs, the tables
    say INCOMPLETE, the exit status is 130 and no figure or temporary file is written."""
    from tetherlab import runner

    monkeypatch.setattr(runner, "schedule", lambda scenario, jobs: list(range(len(jobs))))  # plan order
    solve = standin.solve

    def interrupting(scenario, *, variant=None, options=None, progress=False):
        if variant == "perturbed":
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5.0)  # a long solve: the handler interrupts it at once (one that only noted the signal would let it end "ok")
        return solve(scenario, variant=variant, options=options, progress=progress)

    standin.solve = interrupting
    # this process's own handlers, whatever it inherited (SIGINT is ignored when pytest, and so its
    # xdist workers, started as a background job; else Python's default handler): compare puts them back
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    cmp = compare.compare(_scenario("catenary_two_media"), methods=["standin"], out_dir=tmp_path, parallel=False)
    assert cmp.interrupted == signal.SIGINT and cmp.exit_status == 130
    assert cmp.run("standin[exact]").ok
    assert all(cmp.run(lab).interrupted and not cmp.run(lab).ok for lab in ("standin[perturbed]", "standin[broken]"))
    md = (tmp_path / "comparison.md").read_text()
    assert "INCOMPLETE: interrupted by SIGINT" in md and "Finished: standin[exact]" in md
    assert "| standin[broken] | INTERRUPTED" in md
    assert (tmp_path / "results" / "standin_exact.npz").is_file()
    assert not (tmp_path / "end_loads.png").exists() and not list(tmp_path.rglob("*.tmp"))
    assert all(signal.getsignal(s) is h for s, h in before.items()), "handlers restored"


def test_converged_reference_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv(evaluate.CACHE_ENV, str(tmp_path))
    sc = _scenario("catenary_two_media")
    calls = []

    def runner(scenario, method, **kw):
        calls.append((method, scenario.simulation.dt))
        return closed_form_result(scenario)

    a = evaluate.converged_reference(sc, runner=runner)
    assert calls == [(evaluate.CONVERGED_METHOD, sc.simulation.dt / evaluate.REFINEMENT)]
    b = evaluate.converged_reference(sc, runner=runner)
    assert len(calls) == 1, "the second call reads the cache"
    assert np.array_equal(a.tension, b.tension) and np.array_equal(a.position, b.position)
    (entry,) = (tmp_path / "references").glob("*.npz")
    # the key follows the scenario's content, the settings and the code
    assert evaluate.reference_key(sc.override({"cable": {"drag_normal": 1.3}})) != evaluate.reference_key(sc)
    assert evaluate.reference_key(sc, refinement=8) != evaluate.reference_key(sc)
    monkeypatch.setattr(evaluate, "_CODE_HASH", "another version of the solvers")
    assert evaluate.reference_key(sc) != entry.stem.split("-")[-1]
    monkeypatch.setattr(evaluate, "_CODE_HASH", None)
    # a damaged entry is recomputed, never trusted
    entry.write_bytes(b"not an npz")
    evaluate.converged_reference(sc, runner=runner)
    assert len(calls) == 2 and not list(tmp_path.rglob("*.tmp"))


def test_longest_jobs_first(tmp_path, monkeypatch):
    from tetherlab import runner

    monkeypatch.setenv(evaluate.CACHE_ENV, str(tmp_path))
    sc = _scenario("catenary_two_media")
    jobs = [runner.Job("a"), runner.Job("b"), runner.Job("c"), runner.Job("shooting", reference=True), runner.Job("d")]
    # never timed: the reference first, then in plan order
    assert runner.schedule(sc, jobs) == [3, 0, 1, 2, 4]
    done = [runner.Run(j.method, None, closed_form_result(sc), None, w) for j, w in zip(jobs, (1.0, 30.0, 5.0, 60.0, 2.0))]
    runner._save_wall_times(sc, jobs, done)
    assert runner.schedule(sc, jobs) == [3, 1, 2, 4, 0]
    assert runner.schedule(sc, jobs + [runner.Job("new")]) == [5, 3, 1, 2, 4, 0], "untimed jobs first"


def test_untimed_jobs_by_their_declared_steps(tmp_path, monkeypatch, standin):
    """Never timed: the job whose declared time step is smallest (most steps) starts first."""
    from tetherlab import runner

    monkeypatch.setenv(evaluate.CACHE_ENV, str(tmp_path))
    sc = _scenario("catenary_two_media")
    spec = standin.METHOD
    monkeypatch.setattr(standin, "METHOD", dataclasses.replace(
        spec, time_step=lambda s, v, o: (s.simulation.dt / (10.0 if v == "broken" else 1.0), "test")))
    jobs = [runner.Job("standin", "exact"), runner.Job("standin", "broken"), runner.Job("shooting", reference=True)]
    assert runner.schedule(sc, jobs) == [2, 1, 0]


@pytest.mark.parametrize(("target", "args", "why"), [(os._exit, (3,), "exit code 3"), (signal.raise_signal, (signal.SIGKILL,), "killed by SIGKILL")])
def test_a_dead_worker_fails_its_own_job(target, args, why):
    """A worker that dies without a Result is one failed run, with how it died (never retried)."""
    import multiprocessing

    from tetherlab import runner

    ctx = multiprocessing.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=target, args=args)
    proc.start()
    send.close()
    proc.join(30)  # nominal 0.05-0.2 s (a spawned interpreter that dies at once); 30 s catches a worker that never dies
    out = runner._collect(proc, recv, time.perf_counter(), runner.Caught())
    assert out is not None and out["result"] is None and why in out["error"]
    # the same death while the parent is being interrupted is the interrupt's, not a failure
    caught = runner.Caught()
    caught.signum = signal.SIGINT
    assert runner._collect(proc, recv, time.perf_counter(), caught) is None


def test_static_state_is_solved_once_for_the_workers():
    from tetherlab import runner, statics

    sc = _scenario("catenary_two_media")
    cache = runner._static_cache(sc)
    st = statics.static_state(sc)
    assert any(v is st for v in cache.values()), "the parent's static state is what the workers receive"


def test_compare_cli_prints_table(standin, tmp_path, capsys):
    status = cli.main(["compare", str(SCENARIOS / "catenary_two_media.toml"), "--methods", "standin",
                       "--variants", "exact,broken", "--out", str(tmp_path), "--serial", "-q"])
    out = capsys.readouterr().out
    assert status == 0
    assert "| standin[exact] | ok |" in out and "| standin[broken] | FAILED" in out
    # the declared time step is announced before the table (before any solving)
    assert out.index("standin[exact]: time step 0.1 s (scenario [simulation] dt)") < out.index("# Comparison on")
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
        tol = evaluate.method_tolerance(r.method)[0]
        assert np.isfinite(tol), f"{r.method} declares no tolerance (METHOD.tolerance)"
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


def test_compare_computes_the_converged_reference_once(tmp_path):
    """The converged M1 reference (here asked for on the first second of the tank test, quick to
    set up and to solve): the first compare runs it beside the method and caches it; the second
    reads it and scores identically. Against it, M3 agrees with M1 inside M3's closed-form tolerance."""
    from tetherlab.bench import with_resolution

    sc = with_resolution(_scenario("tank_pinned"), segments=20, duration=1.0)
    kw = dict(methods=["boxfd"], variants=["like-for-like"], reference="converged", parallel=True)
    first = compare.compare(sc, out_dir=tmp_path / "a", **kw)
    assert first.reference is not None and first.reference.kind == "converged", first.reference_error
    assert first.reference_source == "computed" and "reference_run" in first.timings
    assert f"dt/{evaluate.REFINEMENT}" in first.reference.name
    second = compare.compare(sc, out_dir=tmp_path / "b", **kw)
    assert second.reference_source == "cache" and "reference_run" not in second.timings
    assert "(read from the cache)" in (tmp_path / "b" / "comparison.md").read_text()
    a, b = first.scores["boxfd[like-for-like]"], second.scores["boxfd[like-for-like]"]
    assert a.tension_error == b.tension_error and a.shape_error == b.shape_error
    assert a.within is None, "no tolerance verdict against a converged solution"
    assert a.tension_error < evaluate.method_tolerance("boxfd")[0]


def test_fig9_shooting_on_tank_pinned():
    sc = _scenario("tank_pinned")
    runs = compare.run_methods(sc, [("shooting", None)], parallel=False)
    assert runs[0].ok, runs[0].error
    (tab,) = [t for t in compare.observation_tables(sc, runs) if t.quantity == "tension"]
    err = tab.errors["shooting"]
    assert err[0] <= FIG9_TOLERANCE_POINT1, tab.markdown()
    assert np.all(err[1:] <= FIG9_TOLERANCE), tab.markdown()


def test_compare_refuses_a_body_scenario_no_method_can_solve_before_solving(tmp_path, capsys, monkeypatch):
    """A body lower end that no planned method models is one line and exit 2, nothing solved or written.

    Every shipped method models a body, so M3's declaration is replaced by one without body
    support for this test (the refusal is the contract a new method meets until it has one).
    """
    import dataclasses

    from tetherlab import cli, solvers
    from tetherlab.resources import scenario_path

    sc = load_scenario(scenario_path("vehicle_drop"))
    module = solvers.load_method("boxfd")
    monkeypatch.setattr(module, "METHOD", dataclasses.replace(module.METHOD, supports_body=False))
    out = tmp_path / "out"
    code = cli.main(["compare", str(sc.source), "--methods", "boxfd", "--serial", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "[lower_end] kind" in err[0] and "body" in err[0]
    assert not out.exists()


# ---------------------------------------------------------------------------------------
# the vehicle (issue #12): metrics, table, figures, on fabricated body-like Results
# ---------------------------------------------------------------------------------------

#: a body-like Result's rise rate, m/s, and thrust law (world, N): F(t) = THRUST0 + THRUST_RATE · t
RISE_RATE = 0.01
THRUST0 = np.array([30.0, -10.0, 5.0])
THRUST_RATE = np.array([0.5, 0.0, -1.0])


def body_like_result(scenario, label="bodystand", variant=None, *, dz=0.0, pull_factor=1.0, thrust_offset=0.0):
    """The scenario's static state held over its output times, with vehicle series as a body
    method records them: the body rising at RISE_RATE (+ dz · t/t_end), the static end force ×
    pull_factor as the tether's pull, the thrust THRUST0 + THRUST_RATE·t (+ thrust_offset ẑ)."""
    from tetherlab.statics import static_state

    st = static_state(scenario)
    loads = st.loads()
    rec = ResultRecorder(scenario.sigma())
    times = scenario.output_times()
    for t in times:
        rise = RISE_RATE * t + dz * t / times[-1]
        veh = {"vehicle_position": st.position[0] + [0.0, 0.0, rise], "vehicle_velocity": [0.0, 0.0, RISE_RATE],
               "thrust": THRUST0 + THRUST_RATE * t + [0.0, 0.0, thrust_offset], "tether_force_on_vehicle": st.force[0] * pull_factor}
        rec.record(float(t), st.length, st.s, st.position, {"tension": loads["tension"]}, vehicle=veh)
    stats = RunStats(dt=scenario.simulation.dt, dt_rule="stand-in", time_steps=len(times))
    return rec.build({"method": label, "variant": variant, "scenario": scenario.name}, stats=stats)


#: known differences of the ``offset`` body stand-in: depth (m, at the end), pull (relative), vertical thrust (N)
DZ, DPULL, DTHRUST = 0.05, 0.02, 4.0


@pytest.fixture
def bodystand(monkeypatch):
    """An in-process method with a body model: variants ``exact`` and ``offset`` (DZ, DPULL, DTHRUST)."""
    mod = types.ModuleType("tetherlab_test_bodystand")

    def solve(scenario, *, variant=None, options=None, progress=False):
        if variant == "offset":
            return body_like_result(scenario, variant=variant, dz=DZ, pull_factor=1 + DPULL, thrust_offset=DTHRUST)
        return body_like_result(scenario, variant=variant)

    mod.METHOD = solvers.MethodSpec(
        name="bodystand", title="a held static state with fabricated body series", variants=("exact", "offset"), options=(),
        time_step=lambda sc, v, o: (sc.simulation.dt, "stand-in"), tolerance=1.0, tolerance_note="none",
        models=lambda sc, v: frozenset({"tension", "twist"}), solve=solve, supports_body=True)
    monkeypatch.setitem(sys.modules, "tetherlab_test_bodystand", mod)
    monkeypatch.setitem(solvers.METHODS, "bodystand", "tetherlab_test_bodystand")
    return mod


def test_resample_keeps_the_vehicle_series():
    sc = _scenario("vehicle_drop")
    res = body_like_result(sc)
    t = res.time
    mid = 0.5 * (t[:-1] + t[1:])
    r = evaluate.resample(res, mid, res.sigma)
    assert r.has_vehicle_series()
    assert np.allclose(r.vehicle_position[:, 2], res.vehicle_position[0, 2] + RISE_RATE * mid, rtol=0, atol=EXACT)
    assert np.allclose(r.thrust, THRUST0 + np.outer(mid, THRUST_RATE), rtol=0, atol=EXACT)
    assert np.allclose(r.tether_force_on_vehicle, res.tether_force_on_vehicle[0], rtol=0, atol=EXACT)
    # a Result without thrust keeps it absent (all NaN), not zeros
    res.thrust[:] = np.nan
    assert np.all(np.isnan(evaluate.resample(res, mid, res.sigma).thrust))


def test_vehicle_scores_recover_known_offsets():
    sc = _scenario("vehicle_drop")
    a = body_like_result(sc)
    b = body_like_result(sc, dz=DZ, pull_factor=1 + DPULL, thrust_offset=DTHRUST)
    ref = evaluate.result_reference(a, sc.output_times(), sc.sigma())
    assert set(ref.vehicle) == {"vehicle_position", "vehicle_velocity", "thrust", "tether_force_on_vehicle"}
    s = evaluate.score(b, ref)
    assert s.vehicle_position_error == pytest.approx(DZ, abs=EXACT)
    assert s.vehicle_depth_error == pytest.approx(DZ, abs=EXACT)
    assert s.tether_force_error == pytest.approx(DPULL, rel=EXACT)
    assert s.tether_force_max == pytest.approx(DPULL * np.linalg.norm(a.tether_force_on_vehicle[0]), rel=EXACT)
    assert s.thrust_max == pytest.approx(DTHRUST, rel=EXACT)
    assert s.thrust_error == pytest.approx(DTHRUST / np.max(np.linalg.norm(a.thrust, axis=1)), rel=EXACT)
    same = evaluate.score(a, ref)
    assert all(getattr(same, m) == 0.0 for m in evaluate.VEHICLE_METRICS)
    # no thrust on one side: no thrust error (NaN), the rest still scored
    b.thrust[:] = np.nan
    b.meta["not_modelled"] = sorted(set(b.not_modelled) | {"thrust"})
    s = evaluate.score(b, ref)
    assert np.isnan(s.thrust_error) and np.isnan(s.thrust_max) and s.vehicle_depth_error == pytest.approx(DZ, abs=EXACT)


def test_compare_vehicle_table_figures_and_recording(bodystand, tmp_path):
    """The vehicle table's numbers are the series' values and the known offsets; the vehicle
    figures and the recording's vehicle entities are written."""
    from matplotlib.image import imread
    from rerun.chunk import RrdReader

    sc = _scenario("vehicle_drop")
    cmp = compare.compare(sc, methods=["bodystand"], reference="bodystand[exact]", out_dir=tmp_path, parallel=False)
    assert [r.label for r in cmp.runs if r.ok] == ["bodystand[exact]", "bodystand[offset]"]
    rows = {r["method"]: r for r in csv.DictReader((tmp_path / "vehicle.csv").open())}
    assert set(rows) == {"bodystand[exact]", "bodystand[offset]"}  # a method reference is one of the rows already
    off = cmp.run("bodystand[offset]").result
    row = rows["bodystand[offset]"]
    z, F, thr = off.vehicle_position[:, 2], off.tether_force_on_vehicle, off.thrust
    assert float(row["z_start_m"]) == pytest.approx(z[0], abs=EXACT) and float(row["z_end_m"]) == pytest.approx(z[-1], abs=EXACT)
    assert float(row["rise_m"]) == pytest.approx(RISE_RATE * off.time[-1] + DZ, abs=EXACT)
    assert float(row["pull_max_N"]) == pytest.approx(np.max(np.linalg.norm(F, axis=1)), rel=EXACT)
    assert float(row["pull_vertical_end_N"]) == pytest.approx(F[-1, 2], rel=EXACT)
    assert float(row["thrust_vertical_end_N"]) == pytest.approx(thr[-1, 2], rel=EXACT)
    assert float(row["thrust_vertical_max_N"]) == pytest.approx(thr[np.argmax(np.abs(thr[:, 2])), 2], rel=EXACT)
    assert float(row["thrust_horizontal_max_N"]) == pytest.approx(np.max(np.hypot(thr[:, 0], thr[:, 1])), rel=EXACT)
    assert float(row["vehicle_depth_error"]) == pytest.approx(DZ, abs=EXACT)
    assert float(row["tether_force_error"]) == pytest.approx(DPULL, rel=1e-9)
    assert float(row["thrust_max"]) == pytest.approx(DTHRUST, rel=1e-9)
    assert float(rows["bodystand[exact]"]["vehicle_position_error"]) == 0.0
    md = (tmp_path / "comparison.md").read_text()
    assert "| method | z(0) (m) | z(end) (m) | rise z(end) − z(0) (m) |" in md
    assert f"| bodystand[offset] | {evaluate.fmt(z[0])} | {evaluate.fmt(z[-1])} |" in md
    for name in ("vehicle_depth", "vehicle_pull", "vehicle_thrust"):
        img = imread(cmp.files[name])
        assert cmp.files[name].name == f"{name}.png" and img.ndim == 3 and float(np.std(img[..., :3])) > 0.01
    nt = sc.output_times().size
    chunks: dict[str, list] = {}
    for ch in RrdReader(str(cmp.files["rrd"])).store().stream().to_chunks():
        chunks.setdefault(ch.entity_path, []).append(ch)
    for lab in ("bodystand_exact", "bodystand_offset"):
        for part in ("body", "tether_pull", "thrust"):
            assert sum(c.num_rows for c in chunks[f"/vehicle/{lab}/{part}"] if not c.is_static) == nt, (lab, part)


def test_prescribed_vehicle_table_has_no_thrust(standin):
    sc = _scenario("catenary_two_media")
    from tetherlab.vehicle_report import vehicle_markdown, vehicle_rows

    cmp = compare.compare(sc, methods=["standin"], variants=["exact"], parallel=False, write=False)
    res = cmp.run("standin[exact]").result
    (row, ref_row) = vehicle_rows(cmp)
    assert row["method"] == "standin[exact]" and ref_row["method"] == "reference"  # the closed form's lower end
    assert row["z_end_m"] == pytest.approx(sc.motion.vehicle_position(res.time[-1:])[..., 2].item(), abs=EXACT)
    assert row["thrust_vertical_end_N"] is None and row["thrust_error"] is None
    assert "| standin[exact] |" in vehicle_markdown([row]) and " — | — |" in vehicle_markdown([row])
    assert row["vehicle_position_error"] < 1e-6
    # the closed form's pull T(0) t(0) against the Result's end load (tangent by differences on its σ grid)
    assert row["tether_force_error"] < 1e-3
    assert ref_row["pull_max_N"] == pytest.approx(row["pull_max_N"], rel=1e-3)


def test_vehicle_cases_script(bodystand, tmp_path, monkeypatch, capsys):
    """comparisons/vehicle_cases.py: the body-capable methods through compare, the three figures
    per case and the summary; with no body-capable method one clear line and nothing written."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("vehicle_cases", SCENARIOS.parent / "vehicle_cases.py")
    vc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vc)
    assert vc.main([str(tmp_path / "out"), "--cases", "vehicle_drop", "--methods", "bodystand", "--serial"]) == 0
    for fig in vc.FIGURES:
        assert (tmp_path / "out" / "vehicle_drop" / f"{fig}.png").stat().st_size > 10_000
    summary = (tmp_path / "out" / "vehicle_cases.md").read_text()
    assert "## vehicle_drop" in summary and "| bodystand[offset] |" in summary
    monkeypatch.setattr(vc, "body_methods", lambda: [])
    capsys.readouterr()
    assert vc.main([str(tmp_path / "none")]) == 0
    assert "no method supports a body yet" in capsys.readouterr().out and not (tmp_path / "none").exists()
