"""Jobs and their outcome, and the signal handling every way of running them shares.

A :class:`Job` is one method × variant on one scenario; :func:`execute` runs it (in any process)
and never raises; :func:`catch_signals` turns SIGINT/SIGTERM into a recorded signal or an
:class:`Interrupted`. :mod:`tetherlab.runner` (spawned processes) and :mod:`tetherlab.executor`
(Dask) both use them, so neither imports the other for them.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time as _time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from tetherlab.result import Result
from tetherlab.scenario import Scenario

log = logging.getLogger(__name__)


class Interrupted(KeyboardInterrupt):
    """Raised in-process when SIGINT or SIGTERM arrives during a serial run (a KeyboardInterrupt,
    so code that cleans up on Ctrl-C cleans up on SIGTERM too).

    Parameters
    ----------
    signum : int
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


@dataclass(frozen=True)
class Job:
    """One unit of work for :func:`run_methods`.

    Attributes
    ----------
    method, variant : str
    options : dict, optional
        Method options (merged over the scenario's ``[methods.<name>]``).
    overrides : dict, optional
        Scenario overrides for this job (e.g. the converged reference's finer Δt).
    reference : bool
        True for the converged-reference run (scheduled first when untimed).
    """

    method: str
    variant: str | None = None
    options: dict[str, Any] | None = None
    overrides: dict[str, Any] | None = None
    reference: bool = False

    @property
    def label(self) -> str:
        base = f"{self.method}[{self.variant}]" if self.variant else self.method
        return base + (" (reference)" if self.reference else "")


@dataclass
class Run:
    """One method × variant on one scenario: its Result, or why it has none.

    Attributes
    ----------
    method, variant : str
        ``variant`` is None for the method's only variant.
    result : Result or None
    error : str or None
        The failure message (``SolverError`` text, or the exception type and message).
    wall_time : float
        Wall time including process start-up, s.
    interrupted : bool
        True when the run was stopped by an interrupt before it finished.
    """

    method: str
    variant: str | None
    result: Result | None = None
    error: str | None = None
    wall_time: float = float("nan")
    interrupted: bool = False

    @property
    def label(self) -> str:
        """``method`` or ``method[variant]``."""
        return f"{self.method}[{self.variant}]" if self.variant else self.method

    @property
    def ok(self) -> bool:
        return self.result is not None


class RunList(list):  # type: ignore[type-arg]
    """The Runs in job order; ``interrupted`` is the signal number that stopped them, or None."""

    interrupted: int | None = None


def execute(payload: tuple[dict[str, Any], str | None], job: Job, progress: bool = False) -> dict[str, Any]:
    """Run one job (in a worker process or in-process); never raises an Exception.

    Returns
    -------
    dict
        ``{"result": Result | None, "error": str | None, "wall_time": float}``.
    """
    from tetherlab import solvers

    start = _time.perf_counter()
    try:
        scenario = Scenario.from_dict(payload[0], payload[1])
        if job.overrides:
            scenario = scenario.override(job.overrides)
        result = solvers.run(scenario, job.method, variant=job.variant, options=job.options, progress=progress)
        return {"result": result, "error": None, "wall_time": _time.perf_counter() - start}
    except solvers.SolverError as exc:
        msg = str(exc)
    except Exception as exc:  # noqa: BLE001 -- reported in the table, the other methods still run
        msg = f"{type(exc).__name__}: {exc}"
        log.debug("method %s failed:\n%s", job.method, traceback.format_exc())
    return {"result": None, "error": msg, "wall_time": _time.perf_counter() - start}


def die_with_parent() -> None:
    """Linux: this process gets SIGTERM when its parent dies (best effort elsewhere)."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG



# ---------------------------------------------------------------------------------------
# signals
# ---------------------------------------------------------------------------------------


class Caught:
    """The first signal caught (``signum``); ``raise_now`` makes the handler raise :class:`Interrupted`."""

    signum: int | None = None
    raise_now: bool = False


@contextlib.contextmanager
def catch_signals(raise_in_main: bool) -> Iterator[Caught]:
    """Catch SIGINT and SIGTERM while the block runs: record the signal, or (``raise_in_main``)
    raise :class:`Interrupted` in the main thread. Outside the main thread: no handlers."""
    caught = Caught()
    caught.raise_now = raise_in_main
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def handler(signum: int, _frame: Any) -> None:
        first = caught.signum is None
        caught.signum = caught.signum or signum
        if caught.raise_now and first:
            raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for s, h in old.items():
            signal.signal(s, h)
