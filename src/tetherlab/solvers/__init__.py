"""The solver contract that all four methods fill, and the registry of methods.

Each method is a module ``tetherlab.solvers.<name>`` that declares itself with a module-level
``METHOD: MethodSpec`` (docs/methods.md lists exactly what a method must provide):

* its variants (the first is the default), its options schema (:class:`Option`: name, type,
  unit, meaning, range or choices), checked by the one shared :func:`validate_options`;
* how it chooses its time step (``time_step(scenario, variant, options) -> (dt, rule)``,
  callable before solving);
* its documented tolerance against a closed form, and what it models (the NaN policy);
* ``solve(scenario, *, variant, options, progress) -> Result``, which receives validated
  options and fills ``Result.stats`` (:class:`~tetherlab.result.RunStats`);
* whether it supports a rigid-body lower end (``supports_body``; docs/vehicle.md): :func:`run`
  refuses a ``[lower_end] kind = "body"`` scenario up front for a method that does not.

A method that fails raises :class:`SolverError` naming the step, the time and the reason; it
never returns a Result holding garbage. :func:`run` wraps every call with the common
bookkeeping (validation, wall time, the scenario's identity, the finiteness check); the
counts (steps, iterations, the step used) are the method's own ``Result.stats``, never guessed.
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from tetherlab.result import PROFILE_FIELDS, VEHICLE_FIELDS, Result, lower_end_force
from tetherlab.scenario import Scenario, ScenarioError

#: method name -> module path
METHODS: dict[str, str] = {
    "shooting": "tetherlab.solvers.shooting.method",
    "lumped": "tetherlab.solvers.lumped.method",
    "boxfd": "tetherlab.solvers.boxfd.method",
    "mujoco": "tetherlab.solvers.mujoco.method",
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
    supports_body : bool
        True when every variant solves a ``[lower_end] kind = "body"`` scenario (the vehicle's
        own equation of motion, :mod:`tetherlab.vehicle`) and fills the four vehicle series of
        the Result (docs/vehicle.md). False (the default): :func:`run` refuses such a scenario
        before solving, with a :class:`~tetherlab.scenario.ScenarioError`.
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
    supports_body: bool = False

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


class OptionSet(NamedTuple):
    """A method's name and options schema: what :func:`validate_options` checks against.

    A :class:`MethodSpec` has both too; a method's own modules that validate options before
    its declaration exists (its set-up, its scene) use this, so they need not import it.
    """

    name: str
    options: tuple[Option, ...]


def validate_options(spec: MethodSpec | OptionSet, options: Mapping[str, Any] | None, source: str | Path | None) -> dict[str, Any]:
    """Check method options against the method's schema; the one shared validator.

    Parameters
    ----------
    spec : MethodSpec or OptionSet
        The method's name and options schema.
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
    out = {o.name: o.default for o in spec.options}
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
    return method_spec(name).variants


def describe_methods(names: list[str] | None = None) -> str:
    """Markdown of the registered methods, read from their declarations (docs/methods.md).

    Parameters
    ----------
    names : list of str, optional
        Methods to describe (default: all registered, in registry order).

    Returns
    -------
    str
        One section per method: title, variants, tolerance and the options table.
    """
    out: list[str] = []
    for name in names if names is not None else list(METHODS):
        spec = method_spec(name)
        out.append(f"### `{spec.name}`: {spec.title}")
        out.append("")
        out.append(f"Variants: {', '.join(f'`{v}`' for v in spec.variants)} (the first is the default). "
                   f"Tolerance against a closed form: {spec.tolerance:g} ({spec.tolerance_note}).")
        out.append("")
        out.append("| option | type | default | unit | range | meaning |")
        out.append("|---|---|---|---|---|---|")
        for o in spec.options:
            if o.choices is not None:
                rng = ", ".join(f"`{c}`" for c in o.choices)
            elif o.low is not None or o.high is not None:
                lo = "−∞" if o.low is None else f"{o.low:g}"
                hi = "∞" if o.high is None else f"{o.high:g}"
                rng = f"[{lo}, {hi}]"
            else:
                rng = "—"
            default = "chosen by the method" if o.default is None else f"`{o.default!r}`".replace("|", "\\|")
            meaning = o.meaning.replace("|", "\\|")
            out.append(f"| `{o.name}` | {o.type.__name__} | {default} | {o.unit} | {rng} | {meaning} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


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
        Unknown variant, a bad option, or a body lower end for a method without a body model.
    """
    spec = method_spec(method)
    if variant is None:
        variant = spec.variants[0]
    if variant not in spec.variants:
        raise ScenarioError(scenario.source, f"{method} variant", variant, f"one of {list(spec.variants)}")
    check_body_support(spec, scenario)
    own = scenario.method_options(method)
    validate_options(spec, own, scenario.source)
    validate_options(spec, options, "--options")
    merged = validate_options(spec, {**own, **dict(options or {})}, scenario.source)
    return spec, variant, merged


def check_body_support(spec: MethodSpec, scenario: Scenario) -> None:
    """Refuse a body lower end for a method that has no body model (before any solving).

    Raises
    ------
    ScenarioError
        ``[lower_end] kind = 'body'``, naming the method and what it lacks.
    """
    if scenario.lower_end_body and not spec.supports_body:
        raise ScenarioError(
            scenario.source, "[lower_end] kind", "body",
            f"a lower end that method {spec.name!r} supports: it has no equation of motion for a rigid-body vehicle yet "
            '(MethodSpec.supports_body is False; docs/vehicle.md says what it needs); use kind = "vehicle" '
            "(prescribed path) or another method",
        )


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
        Unknown variant or bad option, or a body lower end the method does not support
        (before any solving).
    SolverError
        If the method fails, returns no run statistics, returns non-finite values in a
        modelled field, or (body scenarios) returns no vehicle series.
    """
    spec, variant, opts = resolve(scenario, method, variant, options)
    start = _time.perf_counter()
    result: Result = spec.solve(scenario, variant=variant, options=opts, progress=progress)
    wall = _time.perf_counter() - start
    _check_declared(result, spec, scenario, variant)
    _fill_vehicle(result, scenario, spec)
    _fill_meta(result, scenario, method, variant, opts, wall)
    try:
        result.check_finite()
    except ValueError as exc:
        raise SolverError(method, f"returned non-finite values: {exc}") from None
    return result


def _fill_vehicle(result: Result, scenario: Scenario, spec: MethodSpec) -> None:
    """The four vehicle series (docs/results.md): the method's own for a body, else filled here.

    Prescribed vehicle: position and velocity from the motion law (:mod:`tetherlab.motion`),
    the tether's pull from the end load (:func:`~tetherlab.result.lower_end_force`), the thrust
    NaN and listed as not modelled (no body data). Free lower end: the free end's position and
    its finite-difference velocity, the end load (≈ 0), no thrust.
    """
    if scenario.lower_end_body:
        missing = [n for n in VEHICLE_FIELDS if np.all(np.isnan(getattr(result, n)))]
        if missing:
            raise SolverError(spec.name, f"solved a body scenario but returned no vehicle series {missing}")
        return
    t = result.time
    if scenario.lower_end_free:
        pos = result.position[:, 0].copy()
        vel = np.gradient(pos, t, axis=0) if t.shape[0] >= 2 else np.zeros_like(pos)
    else:
        pos = np.atleast_2d(scenario.motion.vehicle_position(t)).reshape(t.shape[0], 3)
        vel = np.atleast_2d(scenario.motion.vehicle_velocity(t)).reshape(t.shape[0], 3)
    result.vehicle_position = np.asarray(pos, dtype=float)
    result.vehicle_velocity = np.asarray(vel, dtype=float)
    result.thrust = np.full((t.shape[0], 3), np.nan)
    result.tether_force_on_vehicle = lower_end_force(result)
    result.meta["not_modelled"] = sorted(set(result.meta.get("not_modelled", [])) | {"thrust"})
    for name in ("vehicle_position", "vehicle_velocity", "tether_force_on_vehicle"):
        if not np.all(np.isfinite(getattr(result, name))):
            raise SolverError(spec.name, f"returned a lower end from which {name} is not finite")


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
    assert stats is not None  # _check_declared
    meta.setdefault(
        "settings",
        {
            "dt": stats.dt,
            "segments": scenario.simulation.segments,
            "duration": scenario.simulation.duration,
            "prerun": scenario.simulation.prerun,
        },
    )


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
