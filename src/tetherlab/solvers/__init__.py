"""The solver contract that all four methods fill, and the registry of methods.

Each method is a module ``tetherlab.solvers.<name>`` that declares itself with a module-level
``METHOD: MethodSpec`` (docs/methods.md lists exactly what a method must provide):

* its variants (the first is the default), its options schema (:class:`Option`: name, type,
  unit, meaning, range or choices), checked by the one shared :func:`validate_options`;
* how it chooses its time step (``time_step(scenario, variant, options) -> (dt, rule)``,
  callable before solving);
* its documented tolerance against a closed form, and what it models (the NaN policy);
* ``solve(scenario, *, variant, options, progress) -> Result``, which receives validated
  options and fills ``Result.stats`` (:class:`~tetherlab.result.RunStats`).

A method that fails raises :class:`SolverError` naming the step, the time and the reason; it
never returns a Result holding garbage. :func:`run` wraps every call with the common
bookkeeping (validation, wall time, the scenario's identity, the finiteness check).

Until every method module defines ``METHOD``, :func:`run` falls back to the old contract
(``VARIANTS`` and ``solve``, options unchecked here) and fills the deprecated
``meta["steps"]``/``meta["iterations"]`` from ``result.stats`` when present, else from
:func:`solver_counts`.
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from tetherlab.result import PROFILE_FIELDS, Result
from tetherlab.scenario import Scenario, ScenarioError

#: method name -> module path
METHODS: dict[str, str] = {
    "shooting": "tetherlab.solvers.shooting",
    "lumped": "tetherlab.solvers.lumped",
    "boxfd": "tetherlab.solvers.boxfd",
    "mujoco": "tetherlab.solvers.mujoco_scene",
}

#: Result fields a method may leave unmodelled (NaN by design, listed in meta["not_modelled"])
MODELLABLE_FIELDS: frozenset[str] = frozenset(PROFILE_FIELDS)

_OPTION_TYPES: tuple[type, ...] = (float, int, bool, str)


# ---------------------------------------------------------------------------------------
# method declarations
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Option:
    """One method option: its schema for the shared validator and the docs.

    Parameters
    ----------
    name : str
        Key in ``[methods.<method>]`` or ``--options``.
    type : type
        ``float``, ``int``, ``bool`` or ``str``. A float option also accepts an int.
    default : Any
        Value when not given; ``None`` means "chosen by the method" (then ``None`` may be
        given explicitly too).
    unit : str
        SI unit, ``"-"`` for dimensionless.
    meaning : str
        One line for the docs and error messages.
    low, high : float, optional
        Inclusive range for numbers.
    choices : tuple, optional
        Allowed values for str options.
    """

    name: str
    type: type
    default: Any
    unit: str
    meaning: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None

    def expected(self) -> str:
        """What a valid value looks like, for error messages."""
        if self.choices is not None:
            return f"one of {list(self.choices)} ({self.meaning})"
        kind = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[self.type]
        if self.low is not None and self.high is not None:
            rng = f" in [{self.low:g}, {self.high:g}]"
        elif self.low is not None:
            rng = f" ≥ {self.low:g}"
        elif self.high is not None:
            rng = f" ≤ {self.high:g}"
        else:
            rng = ""
        unit = f" {self.unit}" if self.unit and self.unit != "-" else ""
        return f"{kind}{rng}{unit} ({self.meaning})"

    def check(self, value: Any) -> str | None:
        """None if ``value`` is valid, else what was expected."""
        if value is None:
            return None if self.default is None else self.expected()
        if self.type is bool:
            ok = isinstance(value, (bool, np.bool_))
        elif self.type is int:
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
        elif self.type is float:
            ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
            ok = ok and not math.isnan(float(value))
        else:
            ok = isinstance(value, str)
        if not ok:
            return self.expected()
        if self.type in (int, float):
            if (self.low is not None and value < self.low) or (self.high is not None and value > self.high):
                return self.expected()
        if self.choices is not None and value not in self.choices:
            return self.expected()
        return None


@dataclass(frozen=True)
class MethodSpec:
    """What a method declares about itself (module-level ``METHOD``; docs/methods.md).

    Parameters
    ----------
    name : str
        The ``--method`` key, e.g. ``"shooting"``.
    title : str
        One line, e.g. ``"M1: the paper's method (BDF in time, shooting in s)"``.
    variants : tuple of str
        First is the default; ``("default",)`` if none.
    options : tuple of Option
    time_step : callable
        ``(scenario, variant, validated options) -> (dt in s, rule text)``; callable before
        solving.
    tolerance : float
        Documented relative tolerance against a closed form.
    tolerance_note : str
        On what, e.g. ``"end tensions, N = 20, static cases"``.
    models : callable
        ``(scenario, variant) -> frozenset`` of the Result fields (of
        :data:`MODELLABLE_FIELDS`) the variant models; the others are NaN and listed in
        ``meta["not_modelled"]``.
    solve : callable
        ``solve(scenario, *, variant, options, progress) -> Result`` with ``Result.stats`` filled.
    """

    name: str
    title: str
    variants: tuple[str, ...]
    options: tuple[Option, ...]
    time_step: Callable[[Scenario, str, dict[str, Any]], tuple[float, str]]
    tolerance: float
    tolerance_note: str
    models: Callable[[Scenario, str], frozenset[str]]
    solve: Callable[..., Result]

    def __post_init__(self) -> None:
        if not self.variants or not all(isinstance(v, str) and v for v in self.variants):
            raise ValueError(f"method {self.name!r}: variants must be a non-empty tuple of names")
        names = [o.name for o in self.options]
        if len(set(names)) != len(names):
            raise ValueError(f"method {self.name!r}: duplicate option names in {names}")
        for o in self.options:
            if o.type not in _OPTION_TYPES:
                raise ValueError(f"method {self.name!r}: option {o.name!r} has type {o.type!r}, expected one of float, int, bool, str")
            if o.check(o.default) is not None:
                raise ValueError(f"method {self.name!r}: option {o.name!r} default {o.default!r} is not {o.expected()}")
        if not (isinstance(self.tolerance, (int, float)) and self.tolerance > 0 and math.isfinite(self.tolerance)):
            raise ValueError(f"method {self.name!r}: tolerance must be a positive number")

    def option(self, name: str) -> Option:
        """The option called ``name`` (KeyError if there is none)."""
        for o in self.options:
            if o.name == name:
                return o
        raise KeyError(f"method {self.name!r} has no option {name!r}")

    def defaults(self) -> dict[str, Any]:
        """Every option at its default."""
        return {o.name: o.default for o in self.options}


def validate_options(spec: MethodSpec, options: Mapping[str, Any] | None, source: str | Path | None) -> dict[str, Any]:
    """Check method options against the method's schema; the one shared validator.

    Parameters
    ----------
    spec : MethodSpec
    options : mapping or None
        The options given (``[methods.<name>]`` and/or ``--options``).
    source : str or Path or None
        Where they came from (the scenario file, ``"--options"`` …), for the message.

    Returns
    -------
    dict
        The defaults merged with ``options``.

    Raises
    ------
    ScenarioError
        ``ScenarioError(source, f"[methods.{name}] {key}", value, expected)`` for an unknown
        key, a wrong type, a value out of range or not among the choices.
    """
    out = spec.defaults()
    if options is None:
        return out
    if not isinstance(options, Mapping):
        raise ScenarioError(source, f"[methods.{spec.name}]", options, "a table of options")
    known = {o.name: o for o in spec.options}
    for key, value in options.items():
        opt = known.get(key)
        if opt is None:
            expected = f"one of the options {sorted(known)}" if known else "no options (this method has none)"
            raise ScenarioError(source, f"[methods.{spec.name}] {key}", value, expected)
        problem = opt.check(value)
        if problem is not None:
            raise ScenarioError(source, f"[methods.{spec.name}] {key}", value, problem)
        out[key] = float(value) if opt.type is float and value is not None else value
    return out


class SolverError(RuntimeError):
    """A method failed: says which method, at which step and time, and why.

    Parameters
    ----------
    method : str
    reason : str
        What failed (no convergence, singular Jacobian, NaN, stability limit …).
    time : float, optional
        Simulation time of the failure, s.
    step : int, optional
        Time-step index of the failure.
    residual : float, optional
        Residual norm at the failure (for iterative solvers).
    """

    def __init__(
        self,
        method: str,
        reason: str,
        *,
        time: float | None = None,
        step: int | None = None,
        residual: float | None = None,
    ) -> None:
        self.method = method
        self.reason = reason
        self.time = time
        self.step = step
        self.residual = residual
        where = []
        if step is not None:
            where.append(f"step {step}")
        if time is not None:
            where.append(f"t = {time:.6g} s")
        if residual is not None:
            where.append(f"residual norm {residual:.3e}")
        super().__init__(f"{method} failed" + (f" at {', '.join(where)}" if where else "") + f": {reason}")


def load_method(name: str) -> ModuleType:
    """Import a method module by name.

    Raises
    ------
    KeyError
        For an unknown method name (the message lists the known ones).
    """
    if name not in METHODS:
        raise KeyError(f"unknown method {name!r}; known methods are {sorted(METHODS)}")
    return importlib.import_module(METHODS[name])


def method_spec(name: str) -> MethodSpec:
    """The declaration ``METHOD`` of a registered method.

    Raises
    ------
    KeyError
        For an unknown method name.
    AttributeError
        If the method module does not (yet) define ``METHOD``.
    """
    module = load_method(name)
    spec = getattr(module, "METHOD", None)
    if not isinstance(spec, MethodSpec):
        raise AttributeError(f"method module {module.__name__} defines no METHOD: MethodSpec (docs/methods.md)")
    return spec


def _spec_or_none(module: ModuleType) -> MethodSpec | None:
    spec = getattr(module, "METHOD", None)
    return spec if isinstance(spec, MethodSpec) else None


def available_methods() -> list[str]:
    """Methods whose module imports in this installation, in registry order."""
    out = []
    for name in METHODS:
        try:
            load_method(name)
        except ImportError:
            continue
        out.append(name)
    return out


def variants(name: str) -> tuple[str, ...]:
    """The variants a method offers (first = default)."""
    module = load_method(name)
    spec = _spec_or_none(module)
    if spec is not None:
        return spec.variants
    return tuple(getattr(module, "VARIANTS", ("default",)))


def resolve(
    scenario: Scenario, method: str, variant: str | None = None, options: Mapping[str, Any] | None = None
) -> tuple[MethodSpec, str, dict[str, Any]]:
    """Check a method, its variant and its options before any solving.

    Options are ``scenario.method_options(method)`` (checked against the scenario file)
    merged with ``options`` (checked as ``--options``).

    Returns
    -------
    spec, variant, options
        The declaration, the variant (its default if None) and the validated options.

    Raises
    ------
    KeyError
        Unknown method.
    AttributeError
        The method defines no ``METHOD``.
    ScenarioError
        Unknown variant, or a bad option.
    """
    spec = method_spec(method)
    if variant is None:
        variant = spec.variants[0]
    if variant not in spec.variants:
        raise ScenarioError(scenario.source, f"{method} variant", variant, f"one of {list(spec.variants)}")
    own = scenario.method_options(method)
    validate_options(spec, own, scenario.source)
    validate_options(spec, options, "--options")
    merged = validate_options(spec, {**own, **dict(options or {})}, scenario.source)
    return spec, variant, merged


def run(
    scenario: Scenario,
    method: str,
    *,
    variant: str | None = None,
    options: dict[str, Any] | None = None,
    progress: bool = False,
) -> Result:
    """Run one method on one scenario and return its checked Result.

    Parameters
    ----------
    scenario : Scenario
    method : str
        A key of :data:`METHODS`.
    variant : str, optional
        One of the method's variants (default: its first).
    options : dict, optional
        Method options, merged over ``scenario.method_options(method)``.
    progress : bool
        Show a progress bar (silent when output is not a terminal).

    Raises
    ------
    ScenarioError
        Unknown variant or bad option (before any solving).
    SolverError
        If the method fails, returns no run statistics, or returns non-finite values in a
        modelled field.
    """
    module = load_method(method)
    spec = _spec_or_none(module)
    if spec is not None:
        spec, variant, opts = resolve(scenario, method, variant, options)
        solve = spec.solve
    else:  # the old contract, until every method declares METHOD
        known = tuple(getattr(module, "VARIANTS", ("default",)))
        if variant is None:
            variant = known[0]
        if variant not in known:
            raise KeyError(f"method {method!r} has no variant {variant!r}; it offers {list(known)}")
        opts = scenario.method_options(method)
        opts.update(options or {})
        solve = module.solve
    start = _time.perf_counter()
    result: Result = solve(scenario, variant=variant, options=opts, progress=progress)
    wall = _time.perf_counter() - start
    _fill_meta(result, scenario, method, variant, opts, wall)
    if spec is not None:
        _check_declared(result, spec, scenario, variant)
    try:
        result.check_finite()
    except ValueError as exc:
        raise SolverError(method, f"returned non-finite values: {exc}") from None
    return result


def _fill_meta(result: Result, scenario: Scenario, method: str, variant: str, opts: dict[str, Any], wall: float) -> None:
    """The common bookkeeping in ``result.meta``."""
    meta = result.meta
    meta.setdefault("method", method)
    meta["variant"] = variant if variant != "default" else None
    meta.setdefault("scenario", scenario.name)
    meta.setdefault("scenario_file", str(scenario.source) if scenario.source else None)
    meta.setdefault("options", opts)
    meta["wall_time_s"] = wall
    stats = result.stats
    meta.setdefault(
        "settings",
        {
            "dt": stats.dt if stats is not None else scenario.simulation.dt,
            "segments": scenario.simulation.segments,
            "duration": scenario.simulation.duration,
            "prerun": scenario.simulation.prerun,
        },
    )
    # deprecated: kept until compare and bench read result.stats
    if stats is not None:
        meta["steps"] = stats.time_steps
        meta["iterations"] = stats.nonlinear_iterations
    else:
        meta["steps"], meta["iterations"] = solver_counts(meta)


def _check_declared(result: Result, spec: MethodSpec, scenario: Scenario, variant: str) -> None:
    """A declared method must give run statistics and respect its ``models`` declaration."""
    if result.stats is None:
        raise SolverError(spec.name, "returned no run statistics (Result.stats is None)")
    modelled = frozenset(spec.models(scenario, variant))
    unknown = modelled - MODELLABLE_FIELDS
    if unknown:
        raise SolverError(spec.name, f"declares unknown modelled fields {sorted(unknown)}")
    nm = set(result.meta.get("not_modelled", []))
    for name in sorted(MODELLABLE_FIELDS - modelled):
        if not np.all(np.isnan(getattr(result, name))):
            raise SolverError(spec.name, f"declares {name} not modelled for variant {variant!r} but returned values")
        nm.add(name)
    result.meta["not_modelled"] = sorted(nm)


# ---------------------------------------------------------------------------------------
# steps and iterations, whatever layout a method records them in
# ---------------------------------------------------------------------------------------

_STEP_KEYS = ("steps", "n_steps", "time_steps", "num_steps")
#: step counts used only when no per-step statistics exist (an explicit scheme's RK4 steps)
_FALLBACK_STEP_KEYS = ("rk4_steps",)
_ITER_TOTAL_KEYS = ("iterations", "newton_iterations", "total_iterations", "iterations_total", "newton_iterations_total")
_ITER_LIST_KEYS = ("iterations", "newton_iterations", "iters", "newton")
_ITER_MEAN_KEYS = ("newton_iterations_mean", "iterations_mean")


def solver_counts(meta: Mapping[str, Any]) -> tuple[int | None, int | None]:
    """(time steps, solver iterations) from a Result's meta, whatever the method's layout.

    Looks in ``meta`` and in ``meta["step_stats"]`` for step counts (``steps``, ``n_steps`` …,
    else the length of the per-step lists, else ``rk4_steps``), iteration totals (``iterations``, ``newton_iterations`` …), per-step
    lists (``step_stats`` as a dict of lists or a list of dicts) and per-step means times the
    step count. None where the method reports nothing (e.g. no iterations in an explicit scheme).
    """
    stats = meta.get("step_stats")
    places: list[Mapping[str, Any]] = [meta] + ([stats] if isinstance(stats, Mapping) else [])
    steps = next((v for p in places if (v := _first_int(p, _STEP_KEYS)) is not None), None)
    iters = next((v for p in places if (v := _first_int(p, _ITER_TOTAL_KEYS)) is not None), None)
    per_step: list[float] | None = None
    if isinstance(stats, Mapping):
        for key in _ITER_LIST_KEYS:
            vals = stats.get(key)
            if isinstance(vals, (list, tuple)) and vals:
                per_step = [float(v) for v in vals if v is not None]
                break
        if per_step is None and steps is None:
            lens = [len(v) for v in stats.values() if isinstance(v, (list, tuple))]
            steps = max(lens) if lens else None
    elif isinstance(stats, (list, tuple)) and stats:
        if isinstance(stats[0], Mapping):
            key = next((k for k in _ITER_LIST_KEYS if k in stats[0]), None)
            if key is not None:
                per_step = [float(st.get(key) or 0) for st in stats]
        if steps is None:
            steps = len(stats)
    if per_step is not None:
        steps = steps if steps is not None else len(per_step)
        iters = iters if iters is not None else round(sum(per_step))
    if steps is None:
        steps = _first_int(meta, _FALLBACK_STEP_KEYS)
    if iters is None and steps is not None:
        for p in places:
            mean = p.get(next((k for k in _ITER_MEAN_KEYS if k in p), ""), None)
            if isinstance(mean, (int, float)) and math.isfinite(float(mean)):
                iters = round(float(mean) * steps)
                break
    return steps, iters


def _first_int(meta: Mapping[str, Any], keys: Sequence[str]) -> int | None:
    for k in keys:
        v = meta.get(k)
        if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(float(v)):
            return int(v)
    return None
