"""Accuracy regression: rerun every entry of comparisons/baselines.json and fail, with a table, on
a metric that grew beyond its own baseline × (1 + ``regression.REGRESSION_REL_TOL``).

* Floors are relative to each baseline (plus a 1e-9 absolute part that only keeps a zero
  checkable): M1's 3.6e-6 on the two-media catenary may grow to 3.96e-6, not to 1e-4.
* The cases include what users run: ``paper_acceleration`` (motion and pay-out) at a quick
  resolution, every method, against the cached converged reference.
* A failed run is a failure, never a baseline: the file holds successful runs only, and a
  rerun that fails is a regression.
* A method in the baselines that does not import fails loudly; a method (or variant) that
  imports but has no baseline for a case fails too, naming the command that adds it.
* Proof that the check bites: the method's own Result made 5 % worse is reported as regressed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tetherlab import bench, regression
from tetherlab.reference import reference_for
from tetherlab.result import Result
from tetherlab.solvers import available_methods, run

BASELINES_FILE = Path(__file__).resolve().parents[1] / "comparisons" / "baselines.json"
BASELINES = regression.load_baselines(BASELINES_FILE)
ENTRIES: list[dict[str, Any]] = BASELINES.get("entries", [])
CASES: list[dict[str, Any]] = BASELINES.get("cases", [])
#: the perturbation that makes a method worse on purpose: its tensions × (1 + this)
WORSE_ON_PURPOSE = 0.05
#: (method, variant, scenario) that refuse a case today, with the issue that makes them run: each is
#: rerun and expected to fail (strict), so the day it runs the test says to add its baseline
KNOWN_REFUSALS: dict[tuple[str, str | None, str], str] = {}

_RERUN: dict[tuple[Any, ...], bench.Point] = {}


def _rerun(e: dict[str, Any]) -> bench.Point:
    key = regression.entry_key(e)
    if key not in _RERUN:
        _RERUN[key] = regression.rerun_entry(e)
    return _RERUN[key]


def test_baselines_file_is_complete() -> None:
    assert ENTRIES, f"{BASELINES_FILE} has no entries: run `tetherlab bench --update-baselines`"
    assert BASELINES["tolerance"] == regression.tolerance(), (
        "the tolerance in the baselines file differs from the code's: rewrite it with --update-baselines"
    )
    assert CASES == [dict(c) for c in regression.DEFAULT_CASES]
    assert all("status" not in e and e["tension_error"] is not None for e in ENTRIES), "only successful runs are baselines"
    # a dynamic case with pay-out, scored against the converged reference, for every method
    dynamic = [c for c in CASES if reference_for(bench.scenario_by_name(c["scenario"])) is None]
    assert dynamic, "no case without a closed form (the dynamic case with pay-out)"
    for c in dynamic:
        sc = bench.scenario_by_name(c["scenario"])
        assert sc.winch.payout != "fixed" and not bench.is_static(sc)
        have = {(e["method"], e["variant"]) for e in ENTRIES if regression.case_key(e) == regression.case_key(c)}
        assert have == set(bench.method_variants()), f"{c['scenario']}: baselines for {sorted(have, key=str)}"
        assert all(e["reference"].startswith("converged shooting") for e in ENTRIES if regression.case_key(e) == regression.case_key(c))


def _combos() -> list[Any]:
    out = []
    for m, v in bench.method_variants():
        for c in CASES:
            why = KNOWN_REFUSALS.get((m, v, c["scenario"]))
            marks = [pytest.mark.xfail(strict=True, reason=f"{why}; XPASS: it runs now, add its baseline")] if why else []
            out.append(pytest.param(m, v, c, marks=marks, id=regression.entry_label({"method": m, "variant": v, **c})))
    return out


@pytest.mark.parametrize(("method", "variant", "case"), _combos())
def test_every_available_method_has_baselines(method: str, variant: str | None, case: dict[str, Any]) -> None:
    have = {regression.entry_key(e) for e in ENTRIES}
    if (method, variant, *regression.case_key(case)) in have:
        return
    if (method, variant, case["scenario"]) in KNOWN_REFUSALS:
        # expected to fail until the method runs the case; then this passes, the strict xfail turns
        # it into a failure (XPASS): add its baseline and remove it from KNOWN_REFUSALS
        p = regression.regression_point(method, variant, case)
        assert p.status == "ok", p.error
        return
    pytest.fail(f"{method}[{variant}] has no accuracy baseline on {case['scenario']}: add it with "
                f"`tetherlab bench --update-baselines --methods {method}` (a run that fails cannot be a baseline)")


@pytest.mark.parametrize("entry", ENTRIES, ids=[regression.entry_label(e) for e in ENTRIES])
def test_accuracy_has_not_regressed(entry: dict[str, Any]) -> None:
    if entry["method"] not in available_methods():
        pytest.fail(f"{entry['method']} is in the baselines but does not import: a method may not vanish silently")
    point = _rerun(entry)
    assert point.status == "ok", f"{regression.entry_label(entry)} failed: {point.error}"
    rows = regression.check_entry(entry, point)
    assert not any(r.regressed for r in rows), "accuracy regressed beyond the tolerance:\n" + regression.regression_table(rows)


def _first_entry() -> dict[str, Any]:
    avail = set(available_methods())
    for e in ENTRIES:
        if e["method"] in avail and e.get("duration") is None:
            return e
    pytest.fail("no baseline entry of an importable method: the regression check guards nothing")


def test_a_method_made_worse_on_purpose_is_caught() -> None:
    """The method's own Result with tensions × (1 + 5 %) must be reported as regressed."""
    e = _first_entry()

    def worse(scenario: Any, method: str, **kw: Any) -> Result:
        res = run(scenario, method, **kw)
        res.tension = res.tension * (1.0 + WORSE_ON_PURPOSE)
        return res

    honest = regression.check_entry(e, _rerun(e))
    assert not any(r.regressed for r in honest), regression.regression_table(honest)
    rows = regression.check_entry(e, regression.rerun_entry(e, runner=worse))
    assert {r.metric for r in rows if r.regressed} == {"tension_error"}, regression.regression_table(rows)
    assert "REGRESSED" in regression.regression_table(rows)


def test_the_floor_is_relative_to_each_baseline() -> None:
    """A small baseline gets a small limit: growth by 20 % of a 3.6e-6 error is caught."""
    e = dict(_first_entry(), tension_error=3.6e-6, shape_error=1.0e-5)
    p = bench.Point(e["method"], e["variant"], e["scenario"], "regression", e["segments"], e["dt"], 1.0,
                    tension_error=3.6e-6 * 1.2, shape_error=1.0e-5 * 1.05)
    rows = {r.metric: r for r in regression.check_entry(e, p)}
    assert rows["tension_error"].regressed and not rows["shape_error"].regressed
    assert rows["tension_error"].limit == pytest.approx(3.6e-6 * (1 + regression.REGRESSION_REL_TOL) + regression.REGRESSION_ABS_TOL)


def test_failed_rerun_and_missing_method_are_regressions() -> None:
    e = _first_entry()
    failed = bench.Point(e["method"], e["variant"], e["scenario"], "regression", e["segments"], e["dt"], 1.0, status="failed",
                         error="SolverError: x")
    assert all(r.regressed for r in regression.check_entry(e, failed))
    ghost = dict(e, method="no_such_method")
    rows = regression.check_regression_entries([ghost])
    assert rows and all(r.regressed and r.note == "method not importable" for r in rows)


def test_update_refuses_to_store_a_failure(tmp_path: Path) -> None:
    """A run that fails when the baselines are written is an error: no file, exit status 1."""
    from tetherlab.solvers import SolverError

    def broken(scenario: Any, method: str, **kw: Any) -> Result:
        raise SolverError(method, "made to fail")

    path = tmp_path / "baselines.json"
    path.write_text(BASELINES_FILE.read_text())
    before = path.read_text()
    data, failed = regression.update_baselines([ENTRIES[0]["method"]], path, runner=broken)
    assert failed and all(p.status == "failed" for p in failed)
    assert path.read_text() == before, "nothing written when a run failed"
