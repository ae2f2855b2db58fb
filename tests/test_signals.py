"""Interruption of a real ``tetherlab compare`` and ``tetherlab bench`` in a subprocess (#11 item 4).

Each test starts the command in its own session, waits until it is solving (compare: until its
worker processes exist), signals it as a user would (Ctrl-C reaches the whole process group;
``kill`` reaches the parent alone) and asserts: the exit status (130 SIGINT, 143 SIGTERM), an
exit within :data:`STOP_LIMIT` s of the signal, a message saying what was finished, no process
of the session left behind, no ``.tmp`` file anywhere, and the tables marked INCOMPLETE.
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
#: every worker must be gone and the command must have exited this long after the signal, s
STOP_LIMIT = 5.0
#: longest wait for the command to start solving, s
START_LIMIT = 60.0
#: how long the command solves before it is signalled, s
SOLVING = 1.5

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


def _start(args: list[str], tmp_path: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, TETHERLAB_CACHE=str(tmp_path / "cache"), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "tetherlab.cli", *args], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for(cond, limit: float, proc: subprocess.Popen[str]) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + limit
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended before it was signalled (status {proc.returncode}):\n{out}\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the command did not start solving in time")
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
    deadline = time.monotonic() + 2.0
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
    proc = _start(["compare", str(SCENARIOS / "paper_acceleration.toml"), "--methods", "shooting,mujoco",
                   "--out", str(out_dir), "-q"], tmp_path)
    _wait_for(lambda: len(_session_members(proc.pid)) >= 3, START_LIMIT, proc)  # parent + two workers
    time.sleep(SOLVING)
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
    _wait_for(lambda: (out_dir).is_dir(), START_LIMIT, proc)
    time.sleep(3 * SOLVING)
    out, _ = _signal_and_check(proc, signal.SIGINT, True, tmp_path)
    report = json.loads((out_dir / "results.json").read_text())
    assert report["incomplete"] == "interrupted by SIGINT"
    assert "INCOMPLETE: interrupted by SIGINT" in (out_dir / "table.md").read_text()
    assert "finished" in out
