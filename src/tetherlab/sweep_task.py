"""The work of one sweep task in a Dask worker, and the code version in every task key.

:func:`run_task` runs one case × method (:func:`tetherlab.jobs.execute`, under the
process-wide simulation lock of :mod:`tetherlab.executor`) and computes the sweep metrics
(:func:`case_metrics`, the same function a test applies to a ``tetherlab run`` Result file).
:func:`code_version` is tetherlab's version and the solver code hash, part of every key.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from tetherlab.scenario import Scenario

log = logging.getLogger(__name__)

#: the metrics a sweep can collect: name -> (unit, meaning)
METRICS: dict[str, tuple[str, str]] = {
    "tension_upper_max": ("N", "largest tension at the upper end (s = ℓ) over the output times"),
    "tension_upper_min": ("N", "smallest tension at the upper end over the output times"),
    "tension_upper_final": ("N", "tension at the upper end at the last output time"),
    "tension_lower_max": ("N", "largest tension at the lower end (s = 0) over the output times"),
    "tension_lower_min": ("N", "smallest tension at the lower end over the output times"),
    "tension_lower_final": ("N", "tension at the lower end at the last output time"),
    "tension_error": ("1", "end-tension error against the case's closed form (tetherlab.evaluate.score); "
                           "NaN where the case has none"),
    "excursion": ("m", "largest distance of the vehicle (lower end) from its position at t = 0; "
                       "NaN for a free lower end (no body)"),
    "wall_time": ("s", "wall time of the method's solve in its worker (tetherlab.solvers.run)"),
    "steps": ("1", "time steps taken (Result.stats.time_steps)"),
    "cpu_time": ("s", "CPU time of the worker process over the task (solve and metrics): the cost on a machine "
                      "shared with other work, where the wall time also counts the waiting"),
}
#: metrics that are the same on every rerun of a task (wall time is not)
DETERMINISTIC_METRICS: tuple[str, ...] = tuple(m for m in METRICS if m not in ("wall_time", "cpu_time"))

#: environment variable pinning the code part of the task keys (see :func:`code_version`)
CODE_VERSION_ENV: str = "TETHERLAB_CODE_VERSION"


def code_version() -> dict[str, str]:
    """The code version in every task key: tetherlab's version and the solver code hash.

    The hash covers the files of :func:`tetherlab.evaluate.code_hash` (every module a solution
    depends on) and the metrics (:func:`_source_hash`), read from disk at each call, so a
    long-lived process sees an edit. Setting
    ``$TETHERLAB_CODE_VERSION`` (e.g. to a git commit) pins the code part instead, where the
    operator knows the code is the same everywhere (a cluster image, the tests).
    """
    from tetherlab import __version__

    pinned = os.environ.get(CODE_VERSION_ENV)
    return {"version": __version__, "code": f"pinned:{pinned}" if pinned else _source_hash()}


#: the sweep's orchestration modules: they do not change a Result or a metric (this one does)
NOT_IN_SWEEP_KEY: frozenset[str] = frozenset({"sweep.py", "sweep_store.py", "sweep_output.py", "executor.py", "_dask_plugin.py"})


def _source_hash() -> str:
    """sha256 over the files of :func:`tetherlab.evaluate.code_hash` (the solvers and the physics
    they import) and this module (the metrics), uncached; the sweep's orchestration left out."""
    from tetherlab.evaluate import NOT_IN_CODE_HASH

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root).as_posix()
        if rel not in NOT_IN_CODE_HASH and rel not in NOT_IN_SWEEP_KEY:
            h.update(rel.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def case_metrics(scenario: Scenario, result: Any, metrics: tuple[str, ...], reference: str = "closed") -> dict[str, float]:
    """The sweep metrics of one Result (definitions: :data:`METRICS`).

    Parameters
    ----------
    scenario : Scenario
        The case the Result was computed on.
    result : Result
    metrics : tuple of str
    reference : {"closed", "none"}

    Returns
    -------
    dict
        metric -> float (NaN where it does not apply).
    """
    out: dict[str, float] = {}
    tension = np.asarray(result.tension, dtype=float)
    for end, idx in (("upper", -1), ("lower", 0)):
        col = tension[:, idx]
        out[f"tension_{end}_max"] = float(np.max(col))
        out[f"tension_{end}_min"] = float(np.min(col))
        out[f"tension_{end}_final"] = float(col[-1])
    if "tension_error" in metrics:
        out["tension_error"] = _tension_error(scenario, result) if reference == "closed" else float("nan")
    if scenario.lower_end_free:
        out["excursion"] = float("nan")
    else:
        p = np.asarray(result.position, dtype=float)[:, 0, :]
        out["excursion"] = float(np.max(np.linalg.norm(p - p[0], axis=1)))
    out["wall_time"] = float(result.meta.get("wall_time_s", float("nan")))
    stats = result.stats
    out["steps"] = float(stats.time_steps) if stats is not None else float("nan")
    out["cpu_time"] = float("nan")  # measured around the task by run_task
    return {m: out[m] for m in metrics}


def _tension_error(scenario: Scenario, result: Any) -> float:
    from tetherlab.evaluate import closed_form_reference, score

    ref = closed_form_reference(scenario)
    if ref is None:
        return float("nan")
    try:
        return float(score(result, ref).tension_error)
    except ValueError as exc:
        log.info("no tension error for %s: %s", result.method, exc)
        return float("nan")


def _import_solvers() -> bool:
    import tetherlab.solvers  # noqa: F401  (imported for its side effect: modules and numba caches loaded)

    return True


def run_task(payload: tuple[dict[str, Any], str | None], method: str, variant: str, options: dict[str, Any],
             metrics: tuple[str, ...], reference: str, version: dict[str, str]) -> dict[str, Any]:
    """One task in a Dask worker: run the method (one at a time per process), compute the metrics.

    Returns
    -------
    dict
        ``{"result", "error", "wall_time", "metrics"}`` (``result`` None and ``error`` the message
        for a failed case). Never raises for a method failure.
    """
    from tetherlab.executor import one_at_a_time
    from tetherlab.jobs import Job, execute

    if code_version() != version:
        return {"result": None, "error": f"the worker runs other tetherlab code ({code_version()['code'][:12]}) than the client "
                f"({version['code'][:12]}): files changed since the sweep started, or another installation",
                "wall_time": float("nan"), "metrics": {}, "lost": True}
    with one_at_a_time():
        cpu = time.process_time()
        out = execute(payload, Job(method, variant, options or None))
        out["metrics"] = {}
        if out["result"] is not None:
            scenario = Scenario.from_dict(payload[0], payload[1])
            out["metrics"] = case_metrics(scenario, out["result"], metrics, reference)
        out["metrics"]["cpu_time"] = time.process_time() - cpu
    if out["error"]:
        out["error"] = re.sub(r"\x1b\[[0-9;]*m", "", str(out["error"]))  # numba's colour codes
    return out
