"""The command line (issue #11 items 2 and 4): every bad input is one line on stderr and exit
status 2, checked before any solving, with the file or option, the key and the value named;
SIGINT and SIGTERM stop ``tetherlab run`` with 130 and 143, one line, and no temporary file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from tetherlab import cli
from tetherlab.atomic import atomic_path
from tetherlab.resources import scenario_path

SHIPPED = scenario_path("catenary_two_media")


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``tetherlab argv`` in this process: (exit status, stdout, stderr)."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse
        code = int(exc.code) if exc.code is not None else 0
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    for n in needles:
        assert n in lines[0], (n, lines[0])


def scenario_file(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    """A scenario that starts from a shipped one (absolute ``base``) and adds ``text``."""
    path = tmp_path / name
    path.write_text(f'base = "{SHIPPED.as_posix()}"\n{text}', encoding="utf-8")
    return path


@pytest.fixture()
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in an empty folder ``tmp_path/cwd`` (to see that nothing is written)."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return cwd


# ---------------------------------------------------------------------------------------
# bad scenario files, for every command that reads one
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["run", "info", "compare"])
@pytest.mark.parametrize(
    "content, needle",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00", "file"),        # binary
        ('name = "caf\xe9"\n'.encode("latin-1"), "UTF-8"),              # not UTF-8
        (b"[cable]\nlength = 1\x00\n", "binary"),                       # NUL inside text
        (b"[cable\nlength = ", "valid TOML"),
    ],
)
def test_unreadable_scenario_file(in_tmp, capsys, command, content, needle):
    path = in_tmp.parent / "bad.toml"
    path.write_bytes(content)
    code, _, err = run_cli([command, str(path)], capsys)
    assert_one_line_error(code, err, str(path), needle)
    assert _files(in_tmp) == set()


def test_scenario_is_a_directory_or_missing(in_tmp, capsys):
    for arg in (str(in_tmp.parent), str(in_tmp / "nosuch.toml"), "nosuch_shipped_name"):
        code, _, err = run_cli(["run", arg], capsys)
        assert_one_line_error(code, err, "file", "an existing TOML file")


@pytest.mark.parametrize(
    "text, key, value",
    [
        ('[methods.shootng]\nmax_newton = -3\n', "[methods.shootng]", "max_newton"),
        ('[methods.nosuch]\n', "[methods.nosuch]", "{}"),
        ('name = "../../evil"\n', "name", "../../evil"),
        ('name = "/tmp/evil"\n', "name", "/tmp/evil"),
        ('name = ".."\n', "name", ".."),
        ('name = "a b"\n', "name", "a b"),
        ('[simulation]\ndt = 0.1\noutput_interval = 0.15\n', "output_interval", "0.15"),
        ('[simulation]\nduration = 1.0\noutput_interval = 5.0\n', "output_interval", "5.0"),
        ('[simulation]\ndt = 0.1\nprerun = 0.05\n', "prerun", "0.05"),
    ],
)
def test_scenario_rules_before_solving(in_tmp, capsys, text, key, value):
    path = scenario_file(in_tmp.parent, text)
    for method in ("shooting", "lumped", "boxfd", "mujoco"):  # every method agrees
        code, _, err = run_cli(["run", str(path), "--method", method], capsys)
        assert_one_line_error(code, err, str(path), key, value)
    assert _files(in_tmp) == set()


def test_default_name_from_an_unsafe_file_stem_is_made_safe(tmp_path):
    from tetherlab.scenario import load_scenario

    path = scenario_file(tmp_path, "", name="my case (v2).toml")
    assert load_scenario(path).name == "my_case__v2_"


# ---------------------------------------------------------------------------------------
# bad command-line options
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--method", "nosuch"], ["--method", "'nosuch'", "shooting"]),
        (["--variant", "nosuch"], ["--variant", "'nosuch'"]),
        (["--method", "lumped", "--variant", "nosuch"], ["--variant", "like-for-like"]),
        (["--options", "{bad json"], ["--options", "{bad json", "JSON object"]),
        (["--options", "[1, 2]"], ["--options", "[1, 2]", "JSON object"]),
        (["--options", '"text"'], ["--options", "JSON object"]),
        (["--options", "null"], ["--options", "JSON object"]),
        (["--bogus"], ["--bogus"]),
        (["--method"], ["--method"]),
    ],
)
def test_bad_options(in_tmp, capsys, extra, needles):
    code, _, err = run_cli(["run", str(SHIPPED), *extra], capsys)
    assert_one_line_error(code, err, *needles)
    assert _files(in_tmp) == set()


@pytest.mark.parametrize("method", ["shooting", "lumped", "boxfd", "mujoco"])
def test_unknown_method_option(in_tmp, capsys, method):
    code, _, err = run_cli(["run", str(SHIPPED), "--method", method, "--options", '{"nosuch_option": 1}', "-q"], capsys)
    assert_one_line_error(code, err, "nosuch_option")
    assert _files(in_tmp) == set()


def test_missing_arguments(capsys):
    for argv in ([], ["run"], ["nosuch-command"]):
        code, _, err = run_cli(argv, capsys)
        assert_one_line_error(code, err, "error")


# ---------------------------------------------------------------------------------------
# output paths, checked before solving
# ---------------------------------------------------------------------------------------


def _read_only_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write in (chmod, or sysfs for root), else skip."""
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        fd, probe = tempfile.mkstemp(dir=folder)
    except OSError:
        return folder
    os.close(fd)
    os.unlink(probe)
    folder.chmod(0o755)
    for candidate in (Path("/sys/kernel"), Path("/sys"), Path("/proc")):
        try:
            fd, probe = tempfile.mkstemp(dir=candidate)
        except OSError:
            if candidate.is_dir():
                return candidate
            continue
        os.close(fd)
        os.unlink(probe)
    pytest.skip("no read-only folder available to this user")


@pytest.mark.parametrize("option", ["--out", "--rrd"])
@pytest.mark.parametrize("case", ["read_only", "under_a_file", "existing_directory", "trailing_slash"])
def test_output_path_checked_before_solving(in_tmp, capsys, monkeypatch, option, case):
    from tetherlab import solvers

    def no_solving(*args, **kwargs):  # the check must come first
        raise AssertionError("solver started before the output path was checked")

    monkeypatch.setattr(solvers, "run", no_solving)
    base = in_tmp.parent
    if case == "read_only":
        target = _read_only_folder(base) / "x.npz"
    elif case == "under_a_file":
        (base / "a_file").write_text("x")
        target = base / "a_file" / "sub" / "x.npz"
    elif case == "existing_directory":
        target = base / "dir"
        (base / "dir.npz" if option == "--out" else target).mkdir()
    else:
        target = str(base / "newdir") + "/"
    code, _, err = run_cli(["run", str(SHIPPED), option, str(target), "-q"], capsys)
    assert_one_line_error(code, err, option, str(target))
    assert _files(in_tmp) == set()


def test_valid_run_writes_under_cwd_logs(in_tmp, capsys):
    code, out, err = run_cli(["run", "catenary_two_media", "--method", "lumped", "--variant", "published", "-q"], capsys)
    assert code == 0, err
    assert _files(in_tmp) == {"logs", "logs/catenary_two_media", "logs/catenary_two_media/lumped_published.npz"}
    assert "result written to logs/catenary_two_media/lumped_published.npz" in out


# ---------------------------------------------------------------------------------------
# environment: the entry point chooses the GL back-end, no library module does
# ---------------------------------------------------------------------------------------


def test_library_import_sets_no_environment_variable():
    code = (  # import every module of the package (an optional peer that is not installed is skipped)
        "import os, json, importlib, pkgutil; before = dict(os.environ); import tetherlab\n"
        "for m in pkgutil.walk_packages(tetherlab.__path__, 'tetherlab.'):\n"
        "    try: importlib.import_module(m.name)\n"
        "    except ImportError as exc:\n"
        "        if 'moordyn' not in str(exc).lower(): raise\n"
        "after = dict(os.environ); print(json.dumps(sorted(k for k in after if before.get(k) != after[k])))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_entry_point_sets_headless_gl_without_display(monkeypatch):
    for k in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(k, raising=False)
    cli._headless_default()
    assert os.environ.get("MUJOCO_GL") == ("egl" if sys.platform.startswith("linux") else None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    cli._headless_default()
    assert os.environ["MUJOCO_GL"] == "osmesa"  # the user's choice stays


# ---------------------------------------------------------------------------------------
# interruption (real processes, real signals)
# ---------------------------------------------------------------------------------------


def _wait_for_line(stream, needle: str, timeout: float) -> list[str]:
    """Read lines from ``stream`` until one contains ``needle`` (in a thread, bounded)."""
    lines: list[str] = []
    found = threading.Event()

    def reader() -> None:
        for line in stream:
            lines.append(line)
            if needle in line:
                found.set()
                return

    threading.Thread(target=reader, daemon=True).start()
    assert found.wait(timeout), f"never saw {needle!r}: {lines}"
    return lines


#: longest wait for ``tetherlab run`` to reach its time march, s; catches a hang before it. Nominal
#: (2 cores at load ~3, warm numba cache): the progress bar 4.9 s after the start (6.0 s with a
#: CPU hog on its core); a cold cache adds M1's compilation (~7-10 s). 120 s is >= 7x that
RUN_START_LIMIT = 120.0
#: ``tetherlab run`` must have exited this long after the signal, s. Nominal (2 cores at load ~3):
#: 0.7-0.9 s wall (1.0 s with a CPU hog on its core), 0.4-0.5 s of CPU (mostly the interpreter's
#: exit); 15 s is >= 15x that. Catches a solve that goes on instead of stopping: the time march
#: has ~70 s of CPU left at the signal
RUN_STOP_LIMIT = 15.0


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_run_interrupted_while_solving(tmp_path, sig, status):
    out = tmp_path / "out" / "r.npz"
    # paper_acceleration at a tenth of its step: 5,000 steps, ~70 s of CPU for M1, so the signal
    # surely arrives while it solves
    case = tmp_path / "long.toml"
    case.write_text(f'base = "{scenario_path("paper_acceleration")}"\nname = "long"\n\n[simulation]\ndt = 0.01\n')
    # not -q: M1's time-march progress bar (tqdm on stderr, also when it is a pipe) is the event
    # that the solve is stepping; the signal follows it at once, never a fixed sleep
    proc = subprocess.Popen(
        [sys.executable, "-m", "tetherlab.cli", "-v", "run", str(case), "--method", "shooting", "--out", str(out)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        _wait_for_line(proc.stderr, "shooting long", timeout=RUN_START_LIMIT)
        t0 = time.perf_counter()
        proc.send_signal(sig)
        try:
            proc.wait(timeout=RUN_STOP_LIMIT + 10)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running {RUN_STOP_LIMIT + 10:g} s after {signal.Signals(sig).name}")
        stopped = time.perf_counter() - t0
        rest = proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == status, rest
    assert stopped < RUN_STOP_LIMIT, f"took {stopped:.1f} s to stop after {signal.Signals(sig).name}"
    assert "Traceback" not in rest
    last = rest.strip().splitlines()[-1]
    assert f"interrupted by {signal.Signals(sig).name}" in last and "nothing was written" in last, last
    assert not out.parent.exists()  # the check before solving creates nothing
    assert not list(tmp_path.rglob("*.tmp"))


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_while_writing_leaves_no_temporary_file(tmp_path, sig, status):
    """A signal inside :func:`atomic_path` (as while a Result is written) removes the temp file."""
    target = tmp_path / "r.npz"
    code = (
        "import sys, time; from tetherlab import cli; from tetherlab.atomic import atomic_path\n"
        "cli._install_signal_handlers()\n"
        "try:\n"
        f"    with atomic_path({str(target)!r}) as tmp:\n"
        "        tmp.write_bytes(b'half'); print(tmp, flush=True); time.sleep(60)\n"
        "except KeyboardInterrupt as exc:\n"
        "    sys.exit(128 + getattr(exc, 'signum', 2))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        # the temporary file's path on stdout is the event (nominal 1.0-1.6 s at load ~3: the
        # imports); 60 s catches a hang before it
        tmp = Path(_wait_for_line(proc.stdout, str(tmp_path), timeout=60)[-1].strip())
        assert tmp.exists() and tmp.parent == tmp_path
        proc.send_signal(sig)
        # nominal 0.3-0.5 s to exit at load ~3; 10 s is >= 20x that and catches the 60-s sleep
        # going on uninterrupted
        assert proc.wait(timeout=10) == status
    finally:
        proc.kill()
        proc.wait()
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_removes_its_file_on_interrupt(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(tmp_path / "x.npz") as tmp:
            tmp.write_bytes(b"partial")
            raise cli.Interrupted(signal.SIGTERM)
    assert list(tmp_path.iterdir()) == []


def test_static_state_failure_is_one_line_and_exit_3(capsys, monkeypatch):
    from tetherlab import statics

    def fails(scenario, *args, **kwargs):
        raise statics.StaticsError("collocation stopped: the maximum number of mesh nodes is exceeded")

    monkeypatch.setattr(statics, "static_state", fails)
    code, _, err = run_cli(["info", str(SHIPPED)], capsys)
    assert code == 3 and "Traceback" not in err
    assert err.strip().splitlines() == ["tetherlab: error: collocation stopped: the maximum number of mesh nodes is exceeded"]


def test_a_defect_keeps_its_traceback(capsys, monkeypatch):
    """Only input errors and method failures become one line; a bug still shows where it is."""
    from tetherlab import statics

    monkeypatch.setattr(statics, "static_state", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        cli.main(["info", str(SHIPPED)])


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["compare", str(SHIPPED), "--methods", "shooting,nosuch"], ["--methods", "'nosuch'"]),
        (["compare", str(SHIPPED), "--variants", "nosuch"], ["--variants", "'nosuch'", "published"]),
        (["bench", "--methods", "nosuch"], ["--methods", "'nosuch'"]),
        (["bench", "--scenarios", "paper_acceleration,nosuch"], ["--scenarios", "'nosuch'"]),
        (["compare", "nosuch_scenario"], ["nosuch_scenario", "an existing TOML file"]),
    ],
)
def test_compare_and_bench_inputs_checked_before_running(in_tmp, capsys, argv, needles):
    code, _, err = run_cli(argv, capsys)
    assert_one_line_error(code, err, *needles)
    assert _files(in_tmp) == set()


@pytest.mark.parametrize("command", ["compare", "bench", "render"])
def test_compare_bench_render_out_checked_before_running(in_tmp, capsys, command):
    (in_tmp.parent / "a_file").write_text("x")
    target = str(in_tmp.parent / "a_file" / "sub")
    argv = {"compare": ["compare", str(SHIPPED)], "bench": ["bench", "--quick"], "render": ["render", str(SHIPPED)]}[command]
    code, _, err = run_cli([*argv, "--out", target], capsys)
    assert_one_line_error(code, err, "--out", target, "is a file")
    assert _files(in_tmp) == set()


def test_leftover_of_a_killed_writer_is_removed_by_the_next_write(tmp_path):
    from tetherlab.atomic import STALE_AGE, atomic_write_text

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".r.{dead}.abc123.npz.tmp"
    live = tmp_path / f".r.{os.getpid()}.def456.npz.tmp"
    young = tmp_path / f".r.{dead}.ghi789.npz.tmp"
    other = tmp_path / ".q.1.x.npz.tmp"
    for p in (stale, live, young, other):
        p.write_text("half")
    old = time.time() - 2 * STALE_AGE
    for p in (stale, live, other):
        os.utime(p, (old, old))
    atomic_write_text(tmp_path / "r.npz", "done")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, young.name, other.name, "r.npz"])
