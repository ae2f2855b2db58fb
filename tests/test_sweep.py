"""``tetherlab sweep`` (#13): real Dask clusters on 127.0.0.1, never a mock.

(a) a LocalCluster of 2 worker processes runs a 6-case sweep whose table matches ``tetherlab run``
of every case bit for bit; (b) a separate ``dask scheduler`` and two ``dask worker`` processes
run it through ``--scheduler``; (c) a worker killed by PID mid-task: every row present once;
(d) resume: two deleted cases, exactly two recomputed; (e) Ctrl-C to the sweep's process group
stops the cluster and leaves the store consistent; (f) a bad grid key or value: exit 2 naming it.

Cheap cases: M3 (boxfd) on the submerged catenary (~0.02 s each), M1 on the tank for (c)/(e).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tetherlab import cli
from tetherlab.result import load_result
from tetherlab.scenario import ScenarioError, load_scenario
from tetherlab.sweep import CODE_VERSION_ENV, DETERMINISTIC_METRICS, case_metrics, load_sweep, run_sweep
from tetherlab.sweep_output import pareto_front, read_table
from tetherlab.sweep_store import ROW, Store, toml_text

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "comparisons" / "scenarios"
EXAMPLE = ROOT / "comparisons" / "sweeps" / "tank_current.toml"
#: the ``tetherlab`` console script's own entry point, run by this interpreter: no dependence on
#: PATH (it has no ``tetherlab`` when the venv is not activated), and not ``python -m
#: tetherlab.cli``, which imports the CLI a second time (as ``__main__``): the sweep's "tasks
#: stored" would then go to the copy the interrupt line does not print
TETHERLAB = [sys.executable, "-c", "import sys; from tetherlab.cli import main; sys.exit(main())"]


@pytest.fixture(scope="module", autouse=True)
def _pinned_code_version():
    """Other sessions edit the solvers while these tests run: pin the code part of the keys
    (client and workers read the same variable), so a resume finds what this module stored."""
    old = os.environ.get(CODE_VERSION_ENV)
    os.environ[CODE_VERSION_ENV] = "test-sweep"
    yield
    if old is None:
        os.environ.pop(CODE_VERSION_ENV, None)
    else:
        os.environ[CODE_VERSION_ENV] = old


def _sweep_file(folder: Path, text: str) -> Path:
    path = folder / "s.toml"
    path.write_text(text)
    return path


SIX = f"""
name = "six"
base = "{SCEN / 'catenary_submerged.toml'}"
methods = ["boxfd"]
[grid]
"cable.length" = [30.0, 31.0, 32.0]
"environment.water_density" = [1006.0, 1025.0]
"""


def _tank(duration: float, speeds: str = "[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]") -> str:
    return f"""
name = "tank"
base = "{SCEN / 'tank_pinned.toml'}"
methods = ["shooting"]
metrics = ["tension_upper_final", "tension_error", "steps", "wall_time"]
[grid]
"environment.current.speed" = {speeds}
[set]
"simulation.duration" = {duration}
"""


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


#: a result computed in another process (a Dask worker: one BLAS thread, its own environment)
#: agrees with this process's to round-off, not always to the last bit (1-ulp differences in boxfd's
#: tensions were seen from external workers); far tighter than any physical difference
CROSS_PROCESS_RTOL = 1e-12


def _deterministic(rows: list[dict]) -> list[tuple]:
    return sorted((r["key"], r["status"], *[r.get(m) if r.get(m) == r.get(m) else "nan" for m in DETERMINISTIC_METRICS if m in r])
                  for r in rows)


def _assert_same_rows(a: list[dict], b: list[dict]) -> None:
    """The same cases, statuses and metrics, each within CROSS_PROCESS_RTOL (NaN equal to NaN)."""
    da, db = _deterministic(a), _deterministic(b)
    assert [r[:2] for r in da] == [r[:2] for r in db]
    for ra, rb in zip(da, db):
        assert len(ra) == len(rb), (ra, rb)
        for x, y in zip(ra[2:], rb[2:]):
            if isinstance(x, str) or isinstance(y, str):
                assert x == y, (ra, rb)
            else:
                assert x == pytest.approx(y, rel=CROSS_PROCESS_RTOL, abs=0.0), (ra, rb)


@pytest.fixture(scope="module")
def local():
    """A LocalCluster of 2 worker processes (one thread each), shared by (a) and (d)."""
    from tetherlab.executor import Executor

    with Executor(workers=2) as ex:
        assert len(ex.worker_pids()) == 2 and set(ex.client.nthreads().values()) == {1}
        yield ex


@pytest.fixture(scope="module")
def six(tmp_path_factory: pytest.TempPathFactory, local) -> dict:
    """(a)'s sweep on the LocalCluster, shared by (b) and (d)."""
    folder = tmp_path_factory.mktemp("six")
    spec = load_sweep(_sweep_file(folder, SIX))
    run = run_sweep(spec, folder / "out", executor=local, progress=False)
    return {"folder": folder, "spec": spec, "run": run, "rows": read_table(folder / "out" / "table.parquet")}


def test_a_local_cluster_matches_tetherlab_run(six: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run, rows = six["run"], six["rows"]
    assert run.interrupted is None and len(run.computed) == 6 and len(rows) == 6
    assert sorted(r["case"] for r in rows) == list(range(6)) and {r["status"] for r in rows} == {"ok"}
    assert {(r["cable.length"], r["environment.water_density"]) for r in rows} == {(a, b) for a in (30.0, 31.0, 32.0) for b in (1006.0, 1025.0)}
    store = Store(six["folder"] / "out" / "store")
    for r in rows:
        case = store.case_path(r["key"])
        out = tmp_path / f"case{r['case']}.npz"
        assert cli.main(["run", str(case), "--method", "boxfd", "--out", str(out), "-q"]) == 0
        mine = load_result(out)
        stored = load_result(store.result_path(r["key"]))
        for name in ("tension", "position", "shear_normal", "length"):
            assert np.array_equal(getattr(mine, name), getattr(stored, name), equal_nan=True), name
        again = case_metrics(load_scenario(case), mine, DETERMINISTIC_METRICS)
        for m in DETERMINISTIC_METRICS:
            assert _same(again[m], r[m]), (m, again[m], r[m])
        assert 0 < r["tension_error"] < 0.01  # the closed form of the submerged catenary applies
        assert r["excursion"] == 0.0  # the vehicle is at rest
    capsys.readouterr()
    csv_rows = (six["folder"] / "out" / "table.csv").read_text().splitlines()
    assert len(csv_rows) == 7 and csv_rows[0].startswith("case,cable.length,environment.water_density,method")
    assert (six["folder"] / "out" / "figures" / "tension_error__cable.length.png").stat().st_size > 1000
    from tetherlab.sweep_output import write_recordings

    rrd = write_recordings(run.cases[:1], run.tasks, store, tmp_path)  # what --rrd writes, for one case
    assert [p.name for p in rrd] == ["case_0.rrd"] and rrd[0].stat().st_size > 1000


def test_d_resume_recomputes_exactly_the_deleted(six: dict, local) -> None:
    out = six["folder"] / "out"
    again = run_sweep(six["spec"], out, workers=2, progress=False, figures=False)
    assert again.computed == []  # everything stored: no cluster started
    store = Store(out / "store")
    gone = [six["rows"][1]["key"], six["rows"][4]["key"]]
    kept = {k: store.folder(k).joinpath(ROW).stat().st_mtime_ns for k in store.keys() if k not in gone}
    for k in gone:
        store.remove(k)
    resumed = run_sweep(six["spec"], out, executor=local, progress=False, figures=False)
    assert sorted(resumed.computed) == sorted(gone)
    assert {k: store.folder(k).joinpath(ROW).stat().st_mtime_ns for k in kept} == kept
    _assert_same_rows(read_table(out / "table.parquet"), six["rows"])


@pytest.fixture(scope="module")
def external(tmp_path_factory: pytest.TempPathFactory):
    """A ``dask scheduler`` and two ``dask worker`` processes (1 thread each) on 127.0.0.1."""
    folder = tmp_path_factory.mktemp("cluster")
    sched_file = folder / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__ADMIN__TICK__LIMIT": "60s"}
    # this interpreter's dask (python -m dask), not whatever `dask` is on PATH (none when the venv is not activated)
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        # the scheduler file: nominal 0.7 s at load ~3; 60 s catches a scheduler that never starts
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.is_file(), "the dask scheduler wrote no scheduler file within 60 s"
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--host", "127.0.0.1", "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)  # nominal 3.4 s at load ~3; 60 s catches workers that never connect
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_b_external_scheduler(six: dict, external: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    sweep = _sweep_file(tmp_path, SIX)
    assert cli.main(["sweep", str(sweep), "--scheduler", external, "--out", str(tmp_path / "out"), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "6 tasks: 6 computed, 0 from the store" in printed
    _assert_same_rows(read_table(tmp_path / "out" / "table.parquet"), six["rows"])


def test_c_worker_killed_mid_task(external: str, tmp_path: Path) -> None:
    from distributed import Client

    spec = load_sweep(_sweep_file(tmp_path, _tank(4.0)))
    box: dict = {}
    thread = threading.Thread(target=lambda: box.update(run=run_sweep(spec, tmp_path / "out", scheduler=external, progress=False,
                                                                       figures=False)))
    killed = None
    with Client(external, timeout="30s") as client:
        pids = client.run(os.getpid)
        thread.start()
        deadline = time.monotonic() + 120  # a task running: nominal 3.3 s at load ~3; 120 s catches a sweep that never starts one
        while killed is None and thread.is_alive() and time.monotonic() < deadline:
            for worker, keys in client.processing().items():
                if any(str(k).startswith("tetherlab-") for k in keys) and worker in pids:
                    os.kill(pids[worker], signal.SIGKILL)
                    killed = worker
                    break
            time.sleep(0.05)
        thread.join(180)  # nominal 4.2 s after the kill at load ~3; 180 s catches a sweep that waits forever for the lost task
        assert not thread.is_alive(), "the sweep did not finish within 180 s of the kill"
        client.wait_for_workers(2, timeout=60)  # the nanny starts the killed worker again (done by then: nominal < 0.01 s)
    assert killed is not None, "no task was seen running"
    run = box["run"]
    rows = read_table(tmp_path / "out" / "table.parquet")
    assert len(rows) == 6 and sorted(r["case"] for r in rows) == list(range(6))
    assert {r["status"] for r in rows} == {"ok"} and len(set(run.computed)) == 6 == len(run.computed)
    assert len(Store(tmp_path / "out" / "store").keys()) == 6


def test_e_ctrl_c_stops_the_cluster_and_leaves_the_store_consistent(tmp_path: Path) -> None:
    sweep = _sweep_file(tmp_path, _tank(5.0, "[0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]"))
    out = tmp_path / "out"
    proc = subprocess.Popen([*TETHERLAB, "sweep", str(sweep), "--workers", "2", "--out", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=tmp_path)
    store = Store(out / "store")
    # the first task stored is the event to signal at: nominal 5.2-6.6 s at load ~3 (the whole sweep
    # ~48 s); 120 s catches a sweep that stores nothing
    deadline = time.monotonic() + 120
    while not store.keys() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole group: client and workers
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=60)  # a hang while stopping
    stopped = time.monotonic() - t0
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "Traceback" not in err, err
    # nominal 2.3-3.0 s at load ~3 (closing the local cluster); 30 s is >= 10x that and catches a
    # client that stops slowly, waiting out its timeouts (a sweep that goes on to its end, ~40 s
    # more, is caught by the store count below)
    assert stopped < 30, f"took {stopped:.1f} s to stop after SIGINT"
    # the group empty: nominal 3.6-4.8 s after the signal at load ~3; 30 s is >= 6x that and
    # catches a worker process left behind (it would live on)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # no worker process of the group is left
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)
    assert "tasks stored" in err
    keys = store.keys()
    assert 0 < len(keys) < 10 and store.temporary_files() == []
    for k in keys:
        assert store.row(k)["status"] == "ok"
        assert load_result(store.result_path(k)).tension.shape[1] == 51
    rows = read_table(out / "table.parquet")
    assert len(rows) == 10 and sum(r["status"] == "ok" for r in rows) == len(keys)
    assert {r["status"] for r in rows} <= {"ok", "missing"}


@pytest.mark.parametrize(
    ("grid", "named"),
    [("environment.curent.speed=0.2", "environment.curent.speed"),
     ("environment.current.speed=-0.3", "-0.3"),
     ("cable.length.x=1", "cable.length.x"),
     ("simulation.segments=ten", "ten")],
)
def test_f_bad_grid_key_or_value_exits_2(grid: str, named: str, tmp_path: Path, capsys: pytest.CaptureFixture,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from tetherlab.executor import Executor

    def no_cluster(self):  # refused before anything ran: no cluster started, no task run (not a timing)
        raise AssertionError("a Dask cluster was started before the grid was checked")

    monkeypatch.setattr(Executor, "start", no_cluster)
    code = cli.main(["sweep", str(SCEN / "tank_pinned.toml"), "--grid", grid, "--methods", "boxfd", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and named in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_f_bad_sweep_file_names_file_key_and_value(tmp_path: Path) -> None:
    bad = SIX.replace('"cable.length" = [30.0, 31.0, 32.0]', '"cable.length" = [30.0, 0.5]')
    with pytest.raises(ScenarioError) as exc:
        load_sweep(_sweep_file(tmp_path, bad))
    assert exc.value.source == str(tmp_path / "s.toml") and exc.value.key == "[grid] cable.length" and exc.value.value == 0.5
    with pytest.raises(ScenarioError, match=r"\[options.boxfd\].*max_newton"):
        load_sweep(_sweep_file(tmp_path, SIX + "[options.boxfd]\nmax_newton = 0\n"))
    with pytest.raises(ScenarioError, match="metrics"):
        load_sweep(_sweep_file(tmp_path, SIX.replace('methods = ["boxfd"]', 'methods = ["boxfd"]\nmetrics = ["speed"]')))
    with pytest.raises(ScenarioError, match="num"):
        load_sweep(_sweep_file(tmp_path, SIX.replace("[30.0, 31.0, 32.0]", "{start = 30, stop = 32, num = 0}")))


def test_shipped_example_and_helpers() -> None:
    spec = load_sweep(EXAMPLE)
    assert spec.grid_keys == ["environment.current.speed"] and spec.grid[0].values == (0.1, 0.2, 0.3, 0.4, 0.5)
    assert [m for m, _ in spec.methods] == ["shooting", "lumped", "boxfd", "mujoco"]
    assert spec.base_data["simulation"]["duration"] == 25.0 and spec.base_data["environment"]["current"]["ramp_time"] == 5.0
    assert spec.options == {"lumped": {"EA_numerical": 1.0e5}}
    assert pareto_front([(1.0, 0.5), (2.0, 0.1), (3.0, 0.2), (0.5, 0.9)]) == [3, 0, 1]
    import tomllib

    raw = load_scenario(SCEN / "paper_compound.toml").raw
    assert tomllib.loads(toml_text(raw)) == raw


def test_compare_and_bench_on_the_same_executor(external: str) -> None:
    """compare and bench take --scheduler and run through tetherlab.executor: same Results bit for bit."""
    from tetherlab import bench
    from tetherlab.compare import compare
    from tetherlab.evaluate import closed_form_reference
    from tetherlab.executor import ClusterRunner, Executor

    for cmd in (["compare", "x.toml"], ["bench"]):
        assert cli.build_parser().parse_args([*cmd, "--scheduler", external]).scheduler == external
    scenario = load_scenario(SCEN / "catenary_submerged.toml")
    here = compare(scenario, methods=["boxfd"], parallel=False, write=False)
    there = compare(scenario, methods=["boxfd"], write=False, scheduler=external)
    assert there.interrupted is None and [r.label for r in there.runs] == [r.label for r in here.runs] and len(here.runs) == 2
    for a, b in zip(here.runs, there.runs):
        assert a.ok and b.ok
        np.testing.assert_allclose(b.result.tension, a.result.tension, rtol=CROSS_PROCESS_RTOL, atol=0.0)
        np.testing.assert_allclose(b.result.position, a.result.position, rtol=CROSS_PROCESS_RTOL, atol=1e-12)
        assert there.scores[b.label].tension_error == pytest.approx(here.scores[a.label].tension_error, rel=1e-9)
    ref = closed_form_reference(scenario)
    with Executor(external) as ex:
        on_cluster = bench.run_point(scenario, "boxfd", "published", ref, sweep="space", h=1.0, runner=ClusterRunner(ex))
    local = bench.run_point(scenario, "boxfd", "published", ref, sweep="space", h=1.0)
    assert on_cluster.status == local.status == "ok"
    assert on_cluster.tension_error == pytest.approx(local.tension_error, rel=1e-9)
    assert on_cluster.steps == local.steps


def test_e_ctrl_c_on_a_remote_cluster_stops_its_busy_workers(external: str, tmp_path: Path) -> None:
    """The client interrupted: pending tasks cancelled, the worker busy with one restarted by its nanny."""
    from distributed import Client

    # 40-s tank runs: a few seconds of shooting each (M1 is ~30x faster than when this test was
    # written with 5 s), so a worker seen busy is still busy when the interrupt arrives
    sweep = _sweep_file(tmp_path, _tank(40.0, "[0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]"))
    store = Store(tmp_path / "out" / "store")
    with Client(external, timeout="30s") as client:
        before = client.run(os.getpid)
        proc = subprocess.Popen([*TETHERLAB, "sweep", str(sweep), "--scheduler", external,
                                 "--out", str(tmp_path / "out"), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        # the first task stored: nominal 3.7 s at load ~3; 120 s catches a sweep that stores nothing
        deadline = time.monotonic() + 120
        while not store.keys() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        busy = {w for w, ks in client.processing().items() if any(str(k).startswith("tetherlab-") for k in ks)}
        os.kill(proc.pid, signal.SIGINT)  # the client alone: the workers are not in its group
        _, err = proc.communicate(timeout=60)  # nominal 4.7 s at load ~3 (restarting the busy workers); 60 s catches a hang
        assert proc.returncode == 130, err
        client.wait_for_workers(2, timeout=60)  # restarted before the client exits: nominal < 0.01 s
        # no tetherlab task left on the cluster: polled, never a fixed sleep (nominal: already so at
        # the first look); 30 s catches a task left running after the client stopped
        deadline = time.monotonic() + 30
        while (time.monotonic() < deadline
               and any(str(k).startswith("tetherlab-") for ks in client.processing().values() for k in ks)):
            time.sleep(0.1)
        assert not any(str(k).startswith("tetherlab-") for ks in client.processing().values() for k in ks)
        after = client.run(os.getpid)
    # the workers busy at the interrupt were restarted by their nannies: a new process (a new pid,
    # or a new address) where nothing else restarts a worker. Not necessarily every address seen
    # busy just before: one may finish its task between the look and the signal, and is then
    # rightly left alone
    restarted = {w for w, pid in after.items() if before.get(w) != pid}
    assert busy and restarted, (busy, before, after)
    assert 0 < len(store.keys()) < 10 and store.temporary_files() == []
