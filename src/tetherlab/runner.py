"""Running method jobs side by side: one spawned process per job, longest first, interruptible.

:func:`run_methods` is the one place that starts solver processes for ``compare`` (and for
``comparisons/fig9.py``):

* **Static state once.** The shared static state (:func:`tetherlab.statics.static_state`) is
  solved in the parent and handed to every worker, which then does not solve it again; only
  the first (longest) job, started at once so that the second core is not idle meanwhile,
  solves its own.
* **Longest first.** Jobs start in decreasing order of their expected wall time: jobs never
  timed before first (the converged-reference run, then by the number of time steps of their
  declared step), then by the wall time of the same job on the same scenario last time (kept
  in ``<cache>/wall_times.json``).
* **One job per process.** MuJoCo's passive-force callback is process-global, so no two
  simulations share a process; a worker that crashes fails its own job only, and is never
  retried.
* **Interruption.** SIGINT (Ctrl-C, to the process group or to the parent alone) or SIGTERM
  stops every worker (SIGTERM, then SIGKILL after :data:`STOP_GRACE` s): workers ignore SIGINT
  and leave the decision to the parent, and die with it if the parent is killed (Linux
  ``PR_SET_PDEATHSIG``). Finished jobs keep their Results; unfinished ones are marked
  ``interrupted``; :attr:`RunList.interrupted` holds the signal number. Nothing is retried.
* **On Dask.** With ``scheduler`` (``--scheduler ADDRESS``, ``local``, or ``$TETHERLAB_SCHEDULER``)
  the same jobs go through :class:`tetherlab.executor.Executor` instead of the spawned
  processes: the static state is still solved here once and handed to every task, the jobs are
  submitted longest first (Dask priorities), each runs alone in its worker process, and
  SIGINT/SIGTERM cancel them and stop the busy workers. A worker lost mid-job is retried by the
  scheduler there (the one difference).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time as _time
from collections.abc import Sequence
from typing import Any

from tetherlab.jobs import Caught, Interrupted, Job, Run, RunList, catch_signals, die_with_parent, execute
from tetherlab.scenario import Scenario

log = logging.getLogger(__name__)

#: seconds between SIGTERM and SIGKILL when workers are stopped
STOP_GRACE: float = 2.0
#: polling interval of the parent while workers run, s
POLL: float = 0.2


# ---------------------------------------------------------------------------------------
# one job
# ---------------------------------------------------------------------------------------


def _worker(conn: Any, payload: tuple[dict[str, Any], str | None], job: Job, statics_cache: dict[str, Any]) -> None:
    """Worker process entry: seed the static state, run the job, send the outcome."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the parent decides
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()
    if statics_cache:
        from tetherlab import statics

        getattr(statics, "_CACHE", {}).update(statics_cache)
    out = execute(payload, job)
    try:
        conn.send(out)
    except Exception as exc:  # noqa: BLE001 -- e.g. an unpicklable Result: report it, do not hang
        conn.send({"result": None, "error": f"could not return the Result: {type(exc).__name__}: {exc}", "wall_time": out["wall_time"]})
    conn.close()


# ---------------------------------------------------------------------------------------
# scheduling
# ---------------------------------------------------------------------------------------


def _scenario_id(scenario: Scenario) -> str:
    return hashlib.sha256(json.dumps(scenario.raw, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _wall_times_path() -> Any:
    from tetherlab.evaluate import cache_dir

    return cache_dir() / "wall_times.json"


def _load_wall_times() -> dict[str, float]:
    try:
        data = json.loads(_wall_times_path().read_text())
        return {str(k): float(v) for k, v in data.items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def _save_wall_times(scenario: Scenario, jobs: Sequence[Job], runs: Sequence[Run]) -> None:
    from tetherlab.atomic import atomic_write_text

    known = _load_wall_times()
    sid = _scenario_id(scenario)
    for j, r in zip(jobs, runs):
        if r.ok and r.wall_time == r.wall_time:
            known[f"{sid}|{j.label}"] = float(r.wall_time)
    with contextlib.suppress(OSError):
        atomic_write_text(_wall_times_path(), json.dumps(known, indent=0, sort_keys=True) + "\n")


def schedule(scenario: Scenario, jobs: Sequence[Job]) -> list[int]:
    """Job indices, longest expected first: the jobs never timed first (the converged reference,
    then by the number of time steps their declared step gives, most first), then the timed ones
    by their last wall time on this scenario, longest first."""
    from tetherlab.evaluate import declared_time_step

    known = _load_wall_times()
    sid = _scenario_id(scenario)
    duration = scenario.simulation.duration + scenario.simulation.prerun

    def key(k: int) -> tuple[int, int, float, int]:
        job = jobs[k]
        w = known.get(f"{sid}|{job.label}")
        if w is not None:
            return (1, 0, -w, k)
        if job.reference:
            return (0, 0, 0.0, k)
        step = declared_time_step(scenario, job.method, job.variant, job.options)
        return (0, 1, -(duration / step[0]) if step and step[0] > 0 else 0.0, k)

    return sorted(range(len(jobs)), key=key)


def _static_cache(scenario: Scenario) -> dict[str, Any]:
    """Solve the shared static state here, once; the statics cache entries to hand to workers."""
    try:
        from tetherlab import statics

        statics.static_state(scenario)
        return dict(getattr(statics, "_CACHE", {}))
    except Exception as exc:  # noqa: BLE001 -- each method then reports the failure itself
        log.info("static state not solved in the parent: %s", exc)
        return {}


# ---------------------------------------------------------------------------------------
# signals
# ---------------------------------------------------------------------------------------


def _start_ignoring_sigint(proc: Any) -> None:
    """Start a worker with SIGINT ignored from its first instruction (a Ctrl-C to the group while
    it imports would otherwise print a KeyboardInterrupt traceback): the disposition is inherited
    across fork and exec, and Python keeps an inherited SIG_IGN. The parent's handler is back as
    soon as the process exists."""
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        proc.start()
    finally:
        if main:
            signal.signal(signal.SIGINT, old)


def _stop(procs: Sequence[Any]) -> None:
    """SIGTERM every live worker, SIGKILL what is still alive after :data:`STOP_GRACE` s."""
    for p in procs:
        if p.is_alive():
            with contextlib.suppress(Exception):
                p.terminate()
    deadline = _time.monotonic() + STOP_GRACE
    for p in procs:
        p.join(max(0.0, deadline - _time.monotonic()))
    for p in procs:
        if p.is_alive():
            with contextlib.suppress(Exception):
                p.kill()
            p.join(1.0)


# ---------------------------------------------------------------------------------------
# running many jobs
# ---------------------------------------------------------------------------------------


def _launch(ctx: Any, payload: tuple[dict[str, Any], str | None], job: Job, statics_cache: dict[str, Any]) -> tuple[Any, Any, float]:
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(send, payload, job, statics_cache), daemon=True, name=f"tetherlab-{job.label}")
    _start_ignoring_sigint(proc)
    send.close()
    return proc, recv, _time.perf_counter()


def _run_parallel(scenario: Scenario, jobs: list[Job], workers: int, bar: Any) -> tuple[list[dict[str, Any] | None], int | None]:
    """The parallel loop: the longest job starts at once (solving its own static state) while the
    parent solves the static state for all the others; then up to ``workers`` jobs run at a time."""
    payload = (scenario.raw, str(scenario.source) if scenario.source is not None else None)
    ctx = multiprocessing.get_context("spawn")
    order = schedule(scenario, jobs)
    outcomes: list[dict[str, Any] | None] = [None] * len(jobs)
    active: dict[int, tuple[Any, Any, float]] = {}
    with catch_signals(raise_in_main=True) as caught:
        try:
            k = order.pop(0)
            active[k] = _launch(ctx, payload, jobs[k], {})
            statics_cache = _static_cache(scenario)  # an interrupt here raises Interrupted
            caught.raise_now = False  # from here on the loop polls the flag
            while (order or active) and caught.signum is None:
                while order and len(active) < workers and caught.signum is None:
                    k = order.pop(0)
                    active[k] = _launch(ctx, payload, jobs[k], statics_cache)
                multiprocessing.connection.wait([c for _, c, _ in active.values()] + [p.sentinel for p, _, _ in active.values()], timeout=POLL)
                for k in list(active):
                    out = _collect(*active[k], caught)
                    if out is not None:
                        outcomes[k] = out
                        active.pop(k)[0].join(1.0)
                        bar.set_postfix_str(jobs[k].method)
                        bar.update()
        except Interrupted:
            pass
        finally:
            caught.raise_now = False
            _stop([p for p, _, _ in active.values()])
            for _, c, _ in active.values():
                c.close()
    return outcomes, caught.signum


def _run_on_dask(scenario: Scenario, jobs: list[Job], scheduler: str | None, workers: int | None,
                 bar: Any) -> tuple[list[dict[str, Any] | None], int | None]:
    """The jobs through :class:`tetherlab.executor.Executor`: static state here once, longest first."""
    import uuid

    from tetherlab.executor import Call, Executor, run_job

    payload = (scenario.raw, str(scenario.source) if scenario.source is not None else None)
    statics_cache = _static_cache(scenario)
    order = schedule(scenario, jobs)
    run_id = uuid.uuid4().hex[:8]
    calls = [Call(f"{run_id}-{k}-{jobs[k].label}", run_job, (payload, jobs[k], statics_cache), float(len(order) - rank))
             for rank, k in enumerate(order)]
    outcomes: list[dict[str, Any] | None] = [None] * len(jobs)

    def done(i: int, out: dict[str, Any]) -> None:
        k = order[i]
        outcomes[k] = out
        bar.set_postfix_str(jobs[k].method)
        bar.update()

    with Executor(scheduler, workers) as ex:
        signum = ex.run(calls, done, desc=f"compare {scenario.name}", progress=False)
    return outcomes, signum


def _collect(proc: Any, conn: Any, t0: float, caught: Caught) -> dict[str, Any] | None:
    """The outcome of a worker if it has one (or has died), else None."""
    if conn.poll():
        try:
            return conn.recv()  # type: ignore[no-any-return]
        except (EOFError, OSError):
            pass
    elif proc.is_alive():
        return None
    proc.join(1.0)
    if caught.signum is None:
        _time.sleep(0.05)  # a signal to the whole group reaches the parent too: let it land first
    if caught.signum is not None:
        return None
    code = proc.exitcode
    why = f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
    return {"result": None, "error": f"worker process died ({why}) before returning a Result", "wall_time": _time.perf_counter() - t0}


def run_methods(
    scenario: Scenario,
    jobs: Sequence[Job | tuple[str, str | None]],
    *,
    parallel: bool = True,
    max_workers: int | None = None,
    progress: bool = False,
    scheduler: str | None = None,
) -> RunList:
    """Run jobs, each in its own spawned process when ``parallel`` and there is more than one core.

    Parameters
    ----------
    scenario : Scenario
    jobs : sequence of Job or (method, variant)
    parallel : bool
        False runs the jobs in this process, one after another (SIGINT/SIGTERM then stop the
        current job at its next Python instruction).
    max_workers : int, optional
        Default: min(cores, jobs).
    progress : bool
        A progress bar over finished jobs (tqdm; silent when output is not a terminal); when
        serial, also each method's own progress bar.
    scheduler : str, optional
        Run on Dask (:mod:`tetherlab.executor`): a scheduler address, or ``"local"`` for a local
        cluster; default ``$TETHERLAB_SCHEDULER`` when set, else the spawned processes above.

    Returns
    -------
    RunList
        The Runs in the order of ``jobs``; ``interrupted`` is the signal that stopped them.
    """
    from tqdm.auto import tqdm

    from tetherlab.executor import wanted

    jobs = [j if isinstance(j, Job) else Job(j[0], j[1]) for j in jobs]
    workers = max_workers or min(os.cpu_count() or 1, len(jobs))
    bar = tqdm(total=len(jobs), desc=f"compare {scenario.name}", unit="run", disable=None if progress else True)
    signum: int | None = None
    if wanted(scheduler):
        outcomes, signum = _run_on_dask(scenario, jobs, scheduler, max_workers, bar)
    elif parallel and workers > 1 and len(jobs) > 1:
        outcomes, signum = _run_parallel(scenario, jobs, workers, bar)
    else:
        payload = (scenario.raw, str(scenario.source) if scenario.source is not None else None)
        outcomes = [None] * len(jobs)
        with catch_signals(raise_in_main=True):
            try:
                for k in schedule(scenario, jobs):
                    outcomes[k] = execute(payload, jobs[k], progress)
                    bar.update()
            except Interrupted as exc:
                signum = exc.signum
    bar.close()
    runs = RunList()
    runs.interrupted = signum
    name = signal.Signals(signum).name if signum else ""
    for j, out in zip(jobs, outcomes):
        if out is None:
            runs.append(Run(j.method, j.variant, None, f"interrupted ({name}) before it finished", interrupted=True))
        else:
            runs.append(Run(j.method, j.variant, out["result"], out["error"], out["wall_time"]))
    _save_wall_times(scenario, jobs, runs)
    return runs
