"""Every registered method imports and fills the solver contract (no method may vanish silently)."""

from __future__ import annotations

import inspect

import pytest

from tetherlab.solvers import METHODS, available_methods, load_method


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_imports_and_declares_the_contract(name: str) -> None:
    module = load_method(name)  # an ImportError fails here, it is not skipped
    variants = getattr(module, "VARIANTS")
    assert isinstance(variants, tuple) and variants and all(isinstance(v, str) for v in variants)
    params = inspect.signature(module.solve).parameters
    assert list(params)[0] == "scenario"
    for kw in ("variant", "options", "progress"):
        assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, (name, kw)


def test_available_methods_are_all_registered_methods() -> None:
    assert available_methods() == list(METHODS)


def test_unknown_method_is_named() -> None:
    with pytest.raises(KeyError, match="unknown method 'nope'"):
        load_method("nope")


def test_run_fills_steps_and_iterations() -> None:
    from pathlib import Path

    from tetherlab.scenario import load_scenario
    from tetherlab.solvers import run

    sc = load_scenario(Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "catenary_two_media.toml")
    res = run(sc, "boxfd", variant="published")
    n_steps = round((sc.simulation.duration - sc.t_start) / sc.simulation.dt)
    assert res.meta["steps"] == n_steps
    assert res.meta["iterations"] >= n_steps  # at least one Newton iteration per step
