"""Accuracy regression: rerun every entry of comparisons/baselines.json and fail, with a table, on
an error that grew beyond ``bench.REGRESSION_REL_TOL`` relative plus ``bench.REGRESSION_ABS_FLOOR``.

* A method in the baselines that does not import fails loudly (it never passes by absence).
* A method (or variant) that imports but has no baseline fails too, naming the command that adds
  it: ``tetherlab bench --update-baselines --methods NAME`` (a new method lands with its baseline,
  in the same change, so the diff shows its accuracy).
* An entry recorded as failed (a variant that refuses the case by design, e.g. a flexible-only
  variant on a free end) must still fail; when it starts to run, the test says to rewrite the
  baseline so that its accuracy is guarded.
* Proof that the check bites: an error made worse on purpose (the method's own Result perturbed,
  and a tightened baseline) is reported as a regression.
"""

from __future__ import annotations

from typing import Any

import pytest

from tetherlab import bench
from tetherlab.result import Result
from tetherlab.solvers import available_methods, run

BASELINES = bench.load_baselines()
ENTRIES: list[dict[str, Any]] = BASELINES.get("entries", [])
#: the perturbation that makes a method worse on purpose: its tensions × (1 + this)
WORSE_ON_PURPOSE = 0.05

_RERUN: dict[tuple[Any, ...], bench.Point] = {}


def _entry_id(e: dict[str, Any]) -> str:
    lab = f"{e['method']}[{e['variant']}]" if e["variant"] else e["method"]
    return f"{lab}-{e['scenario']}-N{e['segments']}"


def _rerun(e: dict[str, Any]) -> bench.Point:
    key = (e["method"], e["variant"], e["scenario"], e["segments"])
    if key not in _RERUN:
        _RERUN[key] = bench.regression_point(e["method"], e["variant"], e["scenario"], e["segments"])
    return _RERUN[key]


def test_baselines_file_is_complete() -> None:
    assert ENTRIES, f"{bench.BASELINES_PATH} has no entries: run `tetherlab bench --update-baselines`"
    assert BASELINES["tolerance"] == {"relative": bench.REGRESSION_REL_TOL, "absolute_floor": bench.REGRESSION_ABS_FLOOR}, (
        "the tolerance in the baselines file differs from the code's: rewrite it with --update-baselines"
    )
    assert [tuple(c) for c in BASELINES["cases"]] == [tuple(c) for c in bench.REGRESSION_CASES]


def test_every_available_method_has_baselines() -> None:
    have = {(e["method"], e["variant"], e["scenario"], e["segments"]) for e in ENTRIES}
    missing = [
        (m, v, name, n) for m, v in bench.method_variants() for name, n in bench.REGRESSION_CASES if (m, v, name, n) not in have
    ]
    assert not missing, (
        "methods that import but have no accuracy baseline (add them with "
        f"`tetherlab bench --update-baselines --methods {','.join(sorted({m for m, *_ in missing}))}`): {missing}"
    )


@pytest.mark.parametrize("entry", ENTRIES, ids=[_entry_id(e) for e in ENTRIES])
def test_accuracy_has_not_regressed(entry: dict[str, Any]) -> None:
    if entry["method"] not in available_methods():
        pytest.fail(f"{entry['method']} is in the baselines but does not import: a method may not vanish silently")
    point = _rerun(entry)
    if entry["status"] != "ok":
        # a recorded failure (a variant refusing a case by design, or a method that cannot run it
        # yet) must still fail: once it runs, its accuracy is unguarded until the baseline is rewritten
        assert point.status == "failed", (
            f"{_entry_id(entry)} failed when the baselines were written ({entry['error']}) but now runs "
            f"(tension error {point.tension_error:.3e}): guard it with `tetherlab bench --update-baselines --methods {entry['method']}`"
        )
        return
    rows = bench.check_entry(entry, point)
    bad = [r for r in rows if r.regressed]
    assert not bad, "accuracy regressed beyond the tolerance:\n" + bench.regression_table(rows)


def _first_ok_entry() -> dict[str, Any]:
    avail = set(available_methods())
    for e in ENTRIES:
        if e["method"] in avail and e["status"] == "ok" and e["tension_error"] is not None:
            return e
    pytest.fail("no baseline entry of an importable method with a successful run: the regression check guards nothing")


def test_a_method_made_worse_on_purpose_is_caught() -> None:
    """The method's own Result with tensions × (1 + 5 %) must be reported as regressed."""
    e = _first_ok_entry()

    def worse(scenario: Any, method: str, **kw: Any) -> Result:
        res = run(scenario, method, **kw)
        res.tension = res.tension * (1.0 + WORSE_ON_PURPOSE)
        return res

    honest = bench.check_entry(e, _rerun(e))
    assert not any(r.regressed for r in honest), bench.regression_table(honest)
    rows = bench.check_entry(e, bench.regression_point(e["method"], e["variant"], e["scenario"], e["segments"], runner=worse))
    flagged = {r.metric for r in rows if r.regressed}
    assert flagged == {"tension_error"}, bench.regression_table(rows)
    assert "REGRESSED" in bench.regression_table(rows)


def test_a_tightened_baseline_is_caught() -> None:
    """The same rerun against a baseline a third of the recorded error must fail the check."""
    e = _first_ok_entry()
    perturbed = dict(e)
    for m in bench.METRICS:
        if perturbed[m] is not None:
            perturbed[m] = perturbed[m] / 3.0 - bench.REGRESSION_ABS_FLOOR[m]
    rows = bench.check_entry(perturbed, _rerun(e))
    # a metric regresses when the rerun exceeds limit = (base/3 − floor)(1 + tol) + floor
    for r in rows:
        expect = r.now is not None and r.now > r.limit
        assert r.regressed == expect
    assert any(r.regressed for r in rows), bench.regression_table(rows)


def test_failed_rerun_and_missing_method_are_regressions() -> None:
    e = _first_ok_entry()
    failed = bench.Point(e["method"], e["variant"], e["scenario"], "regression", e["segments"], e["dt"], 1.0, status="failed", error="SolverError: x")
    assert all(r.regressed for r in bench.check_entry(e, failed))
    ghost = dict(e, method="no_such_method")
    rows = bench.check_regression_entries([ghost])
    assert rows and all(r.regressed and r.note == "method not importable" for r in rows)
