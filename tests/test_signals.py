"""Interruption of a real ``tetherlab compare`` and ``tetherlab bench`` in a subprocess (#11 item 4).

Each test starts the command in its own session, waits until it is solving (compare: until two
worker processes have each computed :data:`SOLVING_CPU` s; bench: until the command has computed
``3 * SOLVING_CPU`` s since its output folder appeared), signals it as a user would (Ctrl-C reaches
the whole process group; ``kill`` reaches the parent alone) and asserts: the exit status (130
SIGINT, 143 SIGTERM), an exit within :data:`STOP_LIMIT` s of the signal, a message saying what was
finished, no process of the session left behind, no ``.tmp`` file anywhere, and the tables marked
INCOMPLETE.

Nothing here depends on the test process or the machine's load: the command installs its own
signal handlers (whatever dispositions it inherits, e.g. SIGINT ignored when pytest, and so its
xdist workers, started as a background job), and the moment of the signal is set by the
command's CPU time, not by wall time, so a loaded machine delays the signal as much as it
delays the command.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
#: CPU time (user + system) each busy process has used when the command is signalled, s: past a
#: compare worker's start-up (interpreter and imports: 1.0-1.1 s measured) into its solve. CPU time
#: rather than a sleep: a loaded machine slows the command and this clock alike, so the signal
#: lands at the same point of the command's work however busy the machine is
SOLVING_CPU = 2.0
#: longest wait for the command to start solving, s; catches a command that hangs before it
#: solves. Nominal (2 cores at load 2-4, warm numba cache): compare's two workers busy 13-22 s
#: after the start, bench 0.8-1.7 s to its output folder and 9-10 s to 3 * SOLVING_CPU beyond it;
#: a cold numba cache adds the compilation (~7-10 s per method). 120 s is >= 5x the slowest
START_LIMIT = 120.0
#: the command must have exited this long after the signal, s. Nominal (2 cores at load 2-4):
#: compare 0.7-1.2 s, bench 1.1-2.2 s wall for 1.0-1.4 s of CPU (the INCOMPLETE report and its
#: plots); 15 s is >= 6x that. Catches a command that goes on solving instead of stopping (it has
#: >= 60 s of solving left at the signal: compare's long case below, bench's ~70 s of CPU in all)
#: or hangs while stopping (then :func:`_signal_and_check` kills it after STOP_LIMIT + 10 s)
STOP_LIMIT = 15.0
#: how long the other processes of the session may outlive the command, s (a resource tracker
#: exits when its pipe closes). Nominal: under 0.05 s (not measurable at a 20-ms poll); 5 s is far
#: above it and far below the life of a worker left behind or started again (it goes on solving)
REAP_LIMIT = 5.0

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux) to list processes")


def _session_members(sid: int) -> list[int]:
    """Pids of the live (not zombie) processes in session ``sid``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            out.append(int(d.name))
    return out


def _cpu_seconds(pid: int) -> float:
    """CPU time (user + system) process ``pid`` has used so far, s; 0 once it is gone."""
    try:
        fields = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _long_case(tmp_path: Path) -> Path:
    """paper_acceleration at a tenth of its step: M1 alone computes ~70 s (its reference at
    Δt/4 four times that), so a compare that went on solving after the signal could not exit
    within :data:`STOP_LIMIT`."""
    case = tmp_path / "long.toml"
    case.write_text(f'base = "{SCENARIOS / "paper_acceleration.toml"}"\nname = "long"\n\n[simulation]\ndt = 0.01\n')
    return case


def _start(args: list[str], tmp_path: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, TETHERLAB_CACHE=str(tmp_path / "cache"), PYTHONUNBUFFERED="1")
    env.pop("TETHERLAB_SCHEDULER", None)  # the command's own worker processes, never a Dask cluster
    return subprocess.Popen([sys.executable, "-m", "tetherlab.cli", *args], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for(cond, limit: float, proc: subprocess.Popen[str]) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + limit
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended before it was signalled (status {proc.returncode}):\n{out}\n{err}")
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)  # its workers too
            proc.communicate()
            pytest.fail(f"the command did not start solving within {limit:g} s")
        time.sleep(0.1)


def _signal_and_check(proc: subprocess.Popen[str], sig: int, group: bool, tmp_path: Path) -> tuple[str, str]:
    (os.killpg if group else os.kill)(proc.pid, sig)
    t0 = time.monotonic()
    try:
        out, err = proc.communicate(timeout=STOP_LIMIT + 10.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"still running {STOP_LIMIT + 10:g} s after {signal.Signals(sig).name}:\n{out}\n{err}")
    stopped = time.monotonic() - t0
    left = _session_members(proc.pid)
    deadline = time.monotonic() + REAP_LIMIT
    while left and time.monotonic() < deadline:  # a resource tracker exits when its pipe closes
        time.sleep(0.1)
        left = _session_members(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, f"status {proc.returncode}\n{out}\n{err}"
    assert stopped <= STOP_LIMIT, f"took {stopped:.1f} s to stop after {signal.Signals(sig).name}"
    assert not left, f"processes left behind: {left}"
    assert not [p for p in tmp_path.rglob("*.tmp")], "temporary files left behind"
    assert f"interrupted by {signal.Signals(sig).name}" in out + err
    assert "Traceback" not in err, err
    return out, err


@pytest.mark.parametrize(("sig", "group"), [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGINT, False)],
                         ids=["ctrl-c-to-group", "sigterm-to-parent", "sigint-to-parent"])
def test_interrupted_compare_stops_every_worker(tmp_path: Path, sig: int, group: bool) -> None:
    out_dir = tmp_path / "out"
    proc = _start(["compare", str(_long_case(tmp_path)), "--methods", "shooting,mujoco", "--out", str(out_dir), "-q"],
                  tmp_path)

    def solving() -> bool:  # two workers past their start-up (a resource tracker never computes that long)
        return sum(_cpu_seconds(p) >= SOLVING_CPU for p in _session_members(proc.pid) if p != proc.pid) >= 2

    _wait_for(solving, START_LIMIT, proc)
    out, _ = _signal_and_check(proc, sig, group, tmp_path)
    assert "finished" in out
    md = (out_dir / "comparison.md").read_text()
    assert f"INCOMPLETE: interrupted by {signal.Signals(sig).name}" in md
    assert "INTERRUPTED" in md, "the unfinished runs are listed"
    assert not (out_dir / "comparison.rrd").exists()


def test_interrupted_bench_reports_what_it_finished(tmp_path: Path) -> None:
    out_dir = tmp_path / "bench"
    proc = _start(["bench", "--quick", "--methods", "shooting", "--scenarios", "catenary_two_media,current_two_point",
                   "--out", str(out_dir)], tmp_path)
    _wait_for(out_dir.is_dir, START_LIMIT, proc)  # made just before the bench solves
    solved_from = _cpu_seconds(proc.pid)
    _wait_for(lambda: _cpu_seconds(proc.pid) >= solved_from + 3 * SOLVING_CPU, START_LIMIT, proc)
    out, _ = _signal_and_check(proc, signal.SIGINT, True, tmp_path)
    report = json.loads((out_dir / "results.json").read_text())
    assert report["incomplete"] == "interrupted by SIGINT"
    assert "INCOMPLETE: interrupted by SIGINT" in (out_dir / "table.md").read_text()
    assert "finished" in out
