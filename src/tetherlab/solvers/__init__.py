"""The solver contract that all four methods fill, and the registry of methods.

Each method is a module ``tetherlab.solvers.<name>`` exposing

* ``VARIANTS: tuple[str, ...]`` – the variants it offers (the first is the default), e.g.
  ``("like-for-like", "published")`` for the baselines, ``("default",)`` otherwise;
* ``solve(scenario, *, variant=None, options=None, progress=False) -> Result``.

``options`` are method-specific settings (merged over the scenario's ``[methods.<name>]``
table); a method rejects unknown options with :class:`~tetherlab.scenario.ScenarioError`.
Every Result's meta also carries ``steps`` (time steps taken) and ``iterations`` (nonlinear
iterations in total, None for an explicit scheme), filled by :func:`run` from whatever the
method records (:func:`solver_counts`). A method that fails raises :class:`SolverError` naming the step, the time and the reason; it
never returns a Result holding garbage. :func:`run` wraps every call with the common
bookkeeping (wall time, the scenario's identity, the finiteness check).
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Mapping, Sequence
from types import ModuleType
from typing import Any

import numpy as np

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
    meta["steps"], meta["iterations"] = solver_counts(meta)
    try:
        result.check_finite()
    except ValueError as exc:
        raise SolverError(method, f"returned non-finite values: {exc}") from None
    return result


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
