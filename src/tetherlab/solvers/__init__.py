"""The solver contract that all four methods fill, and the registry of methods.

Each method is a module ``tetherlab.solvers.<name>`` exposing

* ``VARIANTS: tuple[str, ...]`` – the variants it offers (the first is the default), e.g.
  ``("like-for-like", "published")`` for the baselines, ``("default",)`` otherwise;
* ``solve(scenario, *, variant=None, options=None, progress=False) -> Result``.

``options`` are method-specific settings (merged over the scenario's ``[methods.<name>]``
table); a method rejects unknown options with :class:`~tetherlab.scenario.ScenarioError`.
A method that fails raises :class:`SolverError` naming the step, the time and the reason; it
never returns a Result holding garbage. :func:`run` wraps every call with the common
bookkeeping (wall time, the scenario's identity, the finiteness check).
"""

from __future__ import annotations

import importlib
import time as _time
from types import ModuleType
from typing import Any

from tetherlab.result import Result
from tetherlab.scenario import Scenario

#: method name -> module path
METHODS: dict[str, str] = {
    "shooting": "tetherlab.solvers.shooting",
    "lumped": "tetherlab.solvers.lumped",
    "boxfd": "tetherlab.solvers.boxfd",
    "mujoco": "tetherlab.solvers.mujoco_scene",
}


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
    return tuple(getattr(load_method(name), "VARIANTS", ("default",)))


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
        One of the method's ``VARIANTS`` (default: its first).
    options : dict, optional
        Method options, merged over ``scenario.method_options(method)``.
    progress : bool
        Show a progress bar (silent when output is not a terminal).

    Raises
    ------
    SolverError
        If the method fails, or returns non-finite values in a modelled field.
    """
    module = load_method(method)
    known = tuple(getattr(module, "VARIANTS", ("default",)))
    if variant is None:
        variant = known[0]
    if variant not in known:
        raise KeyError(f"method {method!r} has no variant {variant!r}; it offers {list(known)}")
    opts = scenario.method_options(method)
    opts.update(options or {})
    start = _time.perf_counter()
    result: Result = module.solve(scenario, variant=variant, options=opts, progress=progress)
    wall = _time.perf_counter() - start
    meta = result.meta
    meta.setdefault("method", method)
    meta["variant"] = variant if variant != "default" else None
    meta.setdefault("scenario", scenario.name)
    meta.setdefault("scenario_file", str(scenario.source) if scenario.source else None)
    meta.setdefault("options", opts)
    meta["wall_time_s"] = wall
    meta.setdefault(
        "settings",
        {
            "dt": scenario.simulation.dt,
            "segments": scenario.simulation.segments,
            "duration": scenario.simulation.duration,
            "prerun": scenario.simulation.prerun,
        },
    )
    try:
        result.check_finite()
    except ValueError as exc:
        raise SolverError(method, f"returned non-finite values: {exc}") from None
    return result
