"""The method contract: every registered method declares itself (SPEC §3, docs/methods.md),
the one shared option validator, and what :func:`tetherlab.solvers.run` checks."""

from __future__ import annotations

import inspect
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tetherlab import solvers
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError, load_scenario
from tetherlab.solvers import (
    METHODS,
    MODELLABLE_FIELDS,
    MethodSpec,
    Option,
    SolverError,
    available_methods,
    load_method,
    method_spec,
    validate_options,
)

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"


# ---------------------------------------------------------------------------------------
# every registered method
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_declares_itself(name: str) -> None:
    module = load_method(name)  # an ImportError fails here, it is not skipped
    assert isinstance(getattr(module, "METHOD", None), MethodSpec), f"{module.__name__} defines no METHOD"
    params = inspect.signature(module.METHOD.solve).parameters
    assert list(params)[0] == "scenario"
    for kw in ("variant", "options", "progress"):
        assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, (name, kw)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_declared_method_provides_the_contract(name: str) -> None:
    spec = method_spec(name)
    assert spec.name == name and spec.title
    assert spec.tolerance > 0 and spec.tolerance_note
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    opts = validate_options(spec, None, "test")
    for o in spec.options:
        assert o.unit and o.meaning, (name, o.name)
    for variant in spec.variants:
        dt, rule = spec.time_step(sc, variant, opts)  # callable before solving
        assert isinstance(dt, float) and dt > 0 and isinstance(rule, str) and rule
        modelled = spec.models(sc, variant)
        assert isinstance(modelled, frozenset) and modelled <= MODELLABLE_FIELDS and "tension" in modelled


def test_available_methods_are_all_registered_methods() -> None:
    assert available_methods() == list(METHODS)


def test_unknown_method_is_named() -> None:
    with pytest.raises(KeyError, match="unknown method 'nope'"):
        load_method("nope")


# ---------------------------------------------------------------------------------------
# the shared validator
# ---------------------------------------------------------------------------------------


def _spec(**kw) -> MethodSpec:
    base = dict(
        name="fake",
        title="a stand-in",
        variants=("default", "other"),
        options=(
            Option("tol", float, 1e-8, "-", "Newton tolerance", low=1e-14, high=1e-2),
            Option("max_newton", int, 20, "-", "Newton iterations per step", low=1, high=200),
            Option("bending", bool, True, "-", "model bending"),
            Option("scheme", str, "bdf2", "-", "time scheme", choices=("bdf1", "bdf2")),
            Option("dt", float, None, "s", "time step (None: from the scenario)", low=1e-7),
        ),
        time_step=lambda sc, v, o: (float(o["dt"] or sc.simulation.dt), "scenario [simulation] dt"),
        tolerance=1e-3,
        tolerance_note="end tensions",
        models=lambda sc, v: frozenset(PROFILE_FIELDS) - ({"twist"} if v == "other" else set()),
        solve=lambda scenario, *, variant, options, progress: None,
    )
    base.update(kw)
    return MethodSpec(**base)


def test_validate_options_merges_defaults() -> None:
    spec = _spec()
    out = validate_options(spec, {"tol": 1e-6, "max_newton": 5}, "f.toml")
    assert out == {"tol": 1e-6, "max_newton": 5, "bending": True, "scheme": "bdf2", "dt": None}
    dt = validate_options(spec, {"dt": 1}, "f.toml")["dt"]  # an int given for a float option
    assert dt == 1.0 and isinstance(dt, float)
    assert validate_options(spec, None, "f.toml") == spec.defaults()


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("tl", 1e-6, "one of the options"),
        ("tol", "small", "a number"),
        ("tol", True, "a number"),
        ("tol", float("nan"), "a number"),
        ("tol", 1.0, r"in \[1e-14, 0.01\]"),
        ("max_newton", -3, r"in \[1, 200\]"),
        ("max_newton", 2.5, "an integer"),
        ("bending", 1, "true or false"),
        ("scheme", "rk4", r"one of \['bdf1', 'bdf2'\]"),
        ("tol", None, "a number"),
    ],
)
def test_validate_options_refuses(key, value, expected) -> None:
    with pytest.raises(ScenarioError, match=expected) as info:
        validate_options(_spec(), {key: value}, "f.toml")
    err = info.value
    assert err.source == "f.toml" and err.key == f"[methods.fake] {key}"


def test_validate_options_refuses_a_non_table() -> None:
    with pytest.raises(ScenarioError, match="a table of options"):
        validate_options(_spec(), [1, 2], "--options")  # type: ignore[arg-type]


def test_method_spec_checks_its_own_declaration() -> None:
    with pytest.raises(ValueError, match="default"):
        _spec(options=(Option("n", int, 0, "-", "count", low=1),))
    with pytest.raises(ValueError, match="duplicate"):
        _spec(options=(Option("n", int, 1, "-", "a"), Option("n", int, 1, "-", "b")))
    with pytest.raises(ValueError, match="variants"):
        _spec(variants=())
    with pytest.raises(ValueError, match="tolerance"):
        _spec(tolerance=0.0)


# ---------------------------------------------------------------------------------------
# run() through a registered stand-in method
# ---------------------------------------------------------------------------------------


def _result(sc: Scenario, stats: RunStats | None, twist: float = 0.0) -> Result:
    rec = ResultRecorder(sc.sigma())
    s = np.linspace(0.0, 10.0, 5)
    pos = np.stack([np.zeros(5), s, s - 5.0], axis=1)
    loads = {name: np.ones(5) for name in ("tension", "shear_normal", "shear_binormal", "moment_torsion",
                                          "moment_normal", "moment_binormal")}
    for t in (0.0, 1.0):
        rec.record(t, 10.0, s, pos, loads, twist=np.full(5, twist))
    res = rec.build({"method": "fake"}, stats)
    return res


@pytest.fixture
def fake_method(monkeypatch):
    calls: list[dict] = []
    module = types.ModuleType("tetherlab_test_fake_method")

    def solve(scenario, *, variant, options, progress):
        calls.append({"variant": variant, "options": dict(options)})
        stats = None if options["scheme"] == "bdf1" else RunStats(dt=0.01, dt_rule="own", time_steps=7, nonlinear_iterations=9)
        twist = np.nan if variant == "other" else 0.0
        return _result(scenario, stats, twist)

    module.METHOD = _spec(solve=solve)
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(solvers.METHODS, "fake", module.__name__)
    return calls


def test_run_validates_and_uses_the_declared_solve(fake_method) -> None:
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    res = solvers.run(sc, "fake", options={"tol": 1e-6})
    assert fake_method[-1] == {"variant": "default", "options": {**_spec().defaults(), "tol": 1e-6}}
    assert res.stats.time_steps == 7 and res.stats.nonlinear_iterations == 9
    assert "steps" not in res.meta and "iterations" not in res.meta  # nothing guessed beside the stats
    assert res.meta["settings"]["dt"] == 0.01  # the step used, not the scenario's
    res = solvers.run(sc, "fake", variant="other")
    assert "twist" in res.not_modelled
    assert solvers.variants("fake") == ("default", "other")


def test_run_refuses_before_solving(fake_method) -> None:
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    with pytest.raises(ScenarioError, match=r"\[methods.fake\] max_newton = -3"):
        solvers.run(sc, "fake", options={"max_newton": -3})
    with pytest.raises(ScenarioError, match="variant"):
        solvers.run(sc, "fake", variant="nosuch")
    bad = sc.override({"methods": {"fake": {"scheme": "rk4"}}})
    with pytest.raises(ScenarioError, match=r"catenary_two_media.toml: \[methods.fake\] scheme"):
        solvers.run(bad, "fake")
    assert fake_method == []


def test_run_requires_stats_from_a_declared_method(fake_method) -> None:
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    with pytest.raises(SolverError, match="no run statistics"):
        solvers.run(sc, "fake", options={"scheme": "bdf1"})


def test_run_refuses_values_in_a_field_declared_not_modelled(fake_method, monkeypatch) -> None:
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    spec = solvers.method_spec("fake")
    module = sys.modules[solvers.METHODS["fake"]]
    monkeypatch.setattr(module, "METHOD", _spec(solve=spec.solve, models=lambda s, v: frozenset({"tension"})))
    with pytest.raises(SolverError, match="not modelled"):
        solvers.run(sc, "fake")


def test_method_spec_of_an_undeclared_module(monkeypatch) -> None:
    module = types.ModuleType("tetherlab_test_old_method")
    module.VARIANTS = ("default",)  # the old contract is not enough any more
    module.solve = lambda scenario, *, variant, options, progress: None
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(solvers.METHODS, "old", module.__name__)
    with pytest.raises(AttributeError, match="defines no METHOD"):
        method_spec("old")
    with pytest.raises(AttributeError, match="defines no METHOD"):
        solvers.run(load_scenario(SCENARIOS / "catenary_two_media.toml"), "old")


def test_run_of_a_real_method_takes_counts_from_its_stats() -> None:
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    res = solvers.run(sc, "boxfd", variant="published")
    n_steps = round((sc.simulation.duration - sc.t_start) / sc.simulation.dt)
    assert res.stats is not None and res.stats.dt == sc.simulation.dt
    assert res.stats.time_steps == n_steps
    assert res.stats.nonlinear_iterations >= n_steps  # at least one Newton iteration per step


def test_docs_list_the_declared_methods() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "methods.md").read_text(encoding="utf-8")
    begin, end = "<!-- methods:begin -->\n", "<!-- methods:end -->"
    assert begin in text and end in text
    assert text.split(begin, 1)[1].split(end, 1)[0] == solvers.describe_methods(), (
        "docs/methods.md is out of date with the METHOD declarations: regenerate its generated section"
    )


# ---------------------------------------------------------------------------------------
# a body lower end (#12): declared support, the refusal up front, the vehicle series
# ---------------------------------------------------------------------------------------

BODY_SCENARIOS = ("paper_acceleration_free_depth", "paper_acceleration_depth_hold", "vehicle_drop")


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_method_declares_body_support(name: str) -> None:
    spec = method_spec(name)
    assert isinstance(spec.supports_body, bool)
    for scenario in BODY_SCENARIOS:
        sc = load_scenario(SCENARIOS / f"{scenario}.toml")
        if spec.supports_body:
            solvers.resolve(sc, name)
        else:
            with pytest.raises(ScenarioError, match=rf"\[lower_end\] kind = 'body'.*method '{name}'.*no equation of motion"):
                solvers.resolve(sc, name)


def test_run_refuses_a_body_before_solving(fake_method) -> None:
    sc = load_scenario(SCENARIOS / "vehicle_drop.toml")
    with pytest.raises(ScenarioError, match=r"vehicle_drop.toml: \[lower_end\] kind = 'body'.*method 'fake'") as info:
        solvers.run(sc, "fake")
    assert "docs/vehicle.md" in info.value.expected
    assert fake_method == []


def test_a_body_method_must_return_the_vehicle_series(fake_method, monkeypatch) -> None:
    sc = load_scenario(SCENARIOS / "vehicle_drop.toml")
    module = sys.modules[solvers.METHODS["fake"]]
    plain = solvers.method_spec("fake").solve
    monkeypatch.setattr(module, "METHOD", _spec(solve=plain, supports_body=True))
    with pytest.raises(SolverError, match="no vehicle series"):
        solvers.run(sc, "fake")

    def with_body(scenario, *, variant, options, progress):
        res = plain(scenario, variant=variant, options=options, progress=progress)
        nt = res.time.shape[0]
        res.vehicle_position = np.zeros((nt, 3))
        res.vehicle_velocity = np.zeros((nt, 3))
        res.thrust = np.full((nt, 3), 3.0)
        res.tether_force_on_vehicle = np.ones((nt, 3))
        return res

    monkeypatch.setattr(module, "METHOD", _spec(solve=with_body, supports_body=True))
    res = solvers.run(sc, "fake")
    assert np.all(res.thrust == 3.0) and "thrust" not in res.not_modelled  # the method's own, kept


def test_run_fills_the_vehicle_series_of_a_prescribed_vehicle(fake_method) -> None:
    from tetherlab.result import lower_end_force

    sc = load_scenario(SCENARIOS / "paper_acceleration.toml")
    res = solvers.run(sc, "fake")
    np.testing.assert_allclose(res.vehicle_position, sc.motion.vehicle_position(res.time))
    np.testing.assert_allclose(res.vehicle_velocity, sc.motion.vehicle_velocity(res.time))
    assert res.vehicle_velocity[-1, 1] == pytest.approx(-0.01 * res.time[-1])  # accelerating along −y
    assert np.all(np.isnan(res.thrust)) and "thrust" in res.not_modelled
    np.testing.assert_allclose(res.tether_force_on_vehicle, lower_end_force(res))
    assert np.all(np.isfinite(res.tether_force_on_vehicle))


def test_run_fills_the_vehicle_series_of_a_free_end(fake_method) -> None:
    sc = load_scenario(SCENARIOS / "tank_pinned.toml")
    res = solvers.run(sc, "fake")
    np.testing.assert_array_equal(res.vehicle_position, res.position[:, 0])
    np.testing.assert_allclose(res.vehicle_velocity, 0.0, atol=1e-12)  # the stand-in's shape does not move
    assert "thrust" in res.not_modelled and np.all(np.isnan(res.thrust))


def test_vehicle_series_of_a_real_method_match_the_catenary() -> None:
    """shooting on catenary_two_media (flexible: no shears, no twist): F(0) = (0, H, V_A) of §6.1."""
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    res = solvers.run(sc, "shooting")
    assert {"twist", "shear_normal", "thrust"} <= set(res.not_modelled)
    from tetherlab import reference

    a, b = sc.lower_end.position, sc.winch.position
    cat = reference.two_media_catenary(sc.cable.length, float(b[1] - a[1]), float(b[2] - a[2]), float(a[2]),
                                       sc.loads.net_weight([1.0])[0], sc.loads.net_weight([0.0])[0], sc.cable.EA)
    F = res.tether_force_on_vehicle[-1]
    assert abs(F[0]) < 1e-9 and abs(F[1] / cat.H - 1.0) < 5e-3 and abs(F[2] / cat.V_A - 1.0) < 5e-3, (F, cat.H, cat.V_A)
    np.testing.assert_array_equal(res.vehicle_position[-1], a)
