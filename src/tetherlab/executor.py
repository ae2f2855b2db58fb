"""The one executor of tetherlab's many-job commands: a Dask cluster, local or remote.

:class:`Executor` runs a list of independent calls on Dask (``dask.distributed``):

* **Where.** ``scheduler`` (or ``$TETHERLAB_SCHEDULER``) names a running scheduler, e.g.
  ``tcp://SCHEDULER-HOST:8786``; without one a :class:`distributed.LocalCluster` is started on
  127.0.0.1 sized to the machine: worker *processes*, one thread each.
* **One simulation per process.** MuJoCo's passive-force callback is process-global, so no two
  simulations may share a process. Local workers have one thread; on a remote cluster whose
  workers have several threads every task still takes :func:`one_at_a_time`, a process-wide
  lock, so the tasks of one worker process run one after another.
* **Lost workers.** A worker process that dies mid-task (killed, out of memory) is noticed by
  the scheduler, which runs the task again elsewhere (up to its ``allowed-failures``); only then
  is the call reported as failed (``lost``), never silently dropped.
* **Interruption.** SIGINT (Ctrl-C, to the process group or to this process alone) or SIGTERM
  stops the work: every pending task is cancelled, and the worker processes busy with one are
  stopped (a local cluster is closed, which ends its worker processes; on a remote cluster the
  busy workers are restarted by their nannies). Local worker processes start with SIGINT
  ignored, leaving the decision to this process as :mod:`tetherlab.runner` does, and die with
  it (``PR_SET_PDEATHSIG``). Results already handed to ``on_done`` are kept;
  :meth:`Executor.run` returns the signal number.
* **Progress.** A bar over the calls (tqdm, silent when not on a terminal); the Dask dashboard
  address is logged (INFO) when the dashboard is available (it needs ``bokeh``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time as _time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

#: environment variable naming a running Dask scheduler
SCHEDULER_ENV: str = "TETHERLAB_SCHEDULER"
#: polling interval of the client while tasks run, s
POLL: float = 0.1
#: seconds allowed for closing a cluster or restarting busy workers after an interrupt
STOP_TIMEOUT: float = 10.0

_PROCESS_LOCK = threading.Lock()


@contextlib.contextmanager
def one_at_a_time() -> Iterator[None]:
    """Hold the process-wide simulation lock (MuJoCo's passive callback is process-global)."""
    with _PROCESS_LOCK:
        yield


@dataclass(frozen=True)
class Call:
    """One unit of work: ``fn(*args)`` in a worker.

    Attributes
    ----------
    key : str
        Unique among the calls of one :meth:`Executor.run` (Dask's task key is derived from it).
    fn : callable
        A module-level function (workers import it by name).
    args : tuple
    priority : float
        Higher runs earlier (e.g. the expected wall time: longest first).
    """

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    priority: float = 0.0


def default_workers() -> int:
    """Worker processes of the default local cluster: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


#: the scheduler "address" that asks for a local cluster even where $TETHERLAB_SCHEDULER is set
LOCAL: str = "local"


def scheduler_address(explicit: str | None = None) -> str | None:
    """The scheduler to use: ``explicit``, else ``$TETHERLAB_SCHEDULER``, else None (local);
    ``"local"`` is None too."""
    address = explicit or os.environ.get(SCHEDULER_ENV) or None
    return None if address == LOCAL else address


def wanted(explicit: str | None = None) -> bool:
    """True when a command should run through Dask: ``--scheduler`` given or ``$TETHERLAB_SCHEDULER`` set."""
    return bool(explicit or os.environ.get(SCHEDULER_ENV))


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while local worker processes are spawned (inherited across exec)."""
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, old)


class Executor:
    """A Dask client on a local or remote cluster (see the module docstring).

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (default ``$TETHERLAB_SCHEDULER``, else a local cluster).
    workers : int, optional
        Worker processes of the local cluster (default: :func:`default_workers`).

    Use as a context manager; :meth:`run` may be called several times.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        self.address = scheduler_address(scheduler)
        self.workers = workers or default_workers()
        self.cluster: Any = None
        self.client: Any = None

    @property
    def local(self) -> bool:
        return self.address is None

    def __enter__(self) -> "Executor":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def start(self) -> None:
        """Connect to the scheduler, or start the local cluster (127.0.0.1 only)."""
        import dask
        from distributed import Client, LocalCluster

        from tetherlab._dask_plugin import WorkerSetup

        dask.config.set({"distributed.admin.tick.limit": "60s"})  # a busy 2-core machine is not an error
        if not log.isEnabledFor(logging.DEBUG):  # Dask's own INFO/WARNING chatter only with tetherlab at DEBUG
            logging.getLogger("distributed").setLevel(logging.ERROR)
        if self.local:
            with _sigint_ignored():
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", scheduler_port=0, dashboard_address="127.0.0.1:0",
                                            silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
                self.client.register_plugin(WorkerSetup(), name=WorkerSetup.name)
        else:
            self.client = Client(self.address, timeout="20s")
            threads = self.client.nthreads()
            if any(n > 1 for n in threads.values()):
                log.info("workers with several threads: their tasks run one at a time per process (MuJoCo's callback)")
        link = getattr(self.client, "dashboard_link", None)
        scheduler = self.client.scheduler.address if self.client.scheduler is not None else self.address
        where = f"local cluster, {self.workers} worker processes" if self.local else "remote cluster"
        log.info("Dask scheduler %s (%s); dashboard %s", scheduler, where,
                 link if link and _dashboard_available() else "not available (needs bokeh)")

    def close(self) -> None:
        """Close the client and, for a local cluster, the cluster and its worker processes."""
        for obj in (self.client, self.cluster):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close(timeout=STOP_TIMEOUT) if obj is self.cluster else obj.close()
        self.client = self.cluster = None

    def warm_up(self, fn: Callable[[], Any]) -> dict[str, Any]:
        """Run ``fn()`` once on every worker now (imports, caches); worker address -> its value."""
        return dict(self.client.run(fn))

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> process id (for tests and diagnostics)."""
        return dict(self.client.run(os.getpid))

    def run(self, calls: Sequence[Call], on_done: Callable[[int, dict[str, Any]], None], *,
            desc: str = "tasks", progress: bool = True) -> int | None:
        """Run every call; hand each outcome to ``on_done(index, outcome)`` in this process.

        ``outcome`` is what the call returned, or ``{"result": None, "error": "lost: …"}`` when
        the scheduler gave up on it (its worker died too often) or it raised.

        Returns
        -------
        int or None
            The signal that stopped the run (SIGINT, SIGTERM), or None when every call finished.
        """
        from tqdm.auto import tqdm

        from tetherlab.jobs import catch_signals

        bar = tqdm(total=len(calls), desc=desc, unit="task", disable=None if progress else True)
        futures: dict[Any, int] = {}
        with catch_signals(raise_in_main=False) as caught:
            try:
                for i, c in enumerate(calls):
                    if caught.signum is not None:
                        break
                    fut = self.client.submit(c.fn, *c.args, key=f"tetherlab-{c.key}", pure=False, priority=c.priority)
                    futures[fut] = i
                while futures and caught.signum is None:
                    for fut in [f for f in futures if f.done()]:
                        i = futures.pop(fut)
                        on_done(i, _outcome(fut))
                        fut.release()
                        bar.update()
                    if futures:
                        _time.sleep(POLL)
            finally:
                if caught.signum is not None or futures:
                    self._stop(list(futures))
                bar.close()
        return caught.signum

    def _stop(self, futures: list[Any]) -> None:
        """Cancel the pending tasks and stop the worker processes busy with them."""
        busy: set[str] = set()
        with contextlib.suppress(Exception):
            keys = {f.key for f in futures}
            busy = {w for w, ks in self.client.processing().items() if keys & set(ks)}
        with contextlib.suppress(Exception):
            self.client.cancel(futures, force=True)
        if self.local:
            self.close()  # ends every local worker process, busy or not
        elif busy:
            with contextlib.suppress(Exception):
                self.client.restart_workers(sorted(busy), timeout=STOP_TIMEOUT, raise_for_error=False)


def _outcome(fut: Any) -> dict[str, Any]:
    """A finished future's value, or a ``lost`` outcome for an error or a cancellation."""
    try:
        out = fut.result()
    except BaseException as exc:  # noqa: BLE001 -- KilledWorker, CancelledError, a defect in fn
        if isinstance(exc, KeyboardInterrupt):
            raise
        return {"result": None, "error": f"lost: {type(exc).__name__}: {exc}", "wall_time": float("nan"), "lost": True}
    return out if isinstance(out, dict) else {"result": out, "error": None}


def _dashboard_available() -> bool:
    try:
        import bokeh  # noqa: F401  (only whether it imports)
    except ImportError:
        return False
    return True


# ---------------------------------------------------------------------------------------
# the tasks of compare and bench
# ---------------------------------------------------------------------------------------


def run_job(payload: tuple[dict[str, Any], str | None], job: Any, statics_cache: dict[str, Any]) -> dict[str, Any]:
    """One :class:`tetherlab.jobs.Job` in a worker: seed the parent's static state, run it
    (one simulation per process at a time). Returns :func:`tetherlab.jobs.execute`'s dict."""
    from tetherlab.jobs import execute

    with one_at_a_time():
        if statics_cache:
            from tetherlab import statics

            getattr(statics, "_CACHE", {}).update(statics_cache)
        return execute(payload, job)


def _solve(payload: tuple[dict[str, Any], str | None], method: str, variant: str | None, options: dict[str, Any] | None) -> Any:
    from tetherlab import solvers
    from tetherlab.scenario import Scenario

    with one_at_a_time():
        return solvers.run(Scenario.from_dict(payload[0], payload[1]), method, variant=variant, options=options)


class ClusterRunner:
    """A ``runner(scenario, method, variant=, options=) -> Result`` that solves on the executor's
    cluster (``tetherlab bench``'s runner argument): a failure raised here as in
    :func:`tetherlab.solvers.run`, an interrupt cancelling the task and stopping its worker.

    Bench calls its runner one solve at a time and times each one after an untimed warm-up, so
    every solve goes to the same worker process (another one only if that worker is lost): the
    warm-up's JIT compilation is then not counted in the next timing."""

    def __init__(self, executor: Executor) -> None:
        self.executor = executor
        workers = sorted(executor.client.scheduler_info().get("workers", {}))
        self.worker = workers[0] if workers else None

    def __call__(self, scenario: Any, method: str, *, variant: str | None = None, options: dict[str, Any] | None = None,
                 progress: bool = False) -> Any:
        payload = (scenario.raw, str(scenario.source) if scenario.source is not None else None)
        fut = self.executor.client.submit(_solve, payload, method, variant, options, pure=False,
                                          workers=[self.worker] if self.worker else None, allow_other_workers=True)
        try:
            return fut.result()
        except KeyboardInterrupt:  # Ctrl-C, or the CLI's SIGTERM: stop the worker busy with it
            with contextlib.suppress(Exception):
                self.executor._stop([fut])
            raise
