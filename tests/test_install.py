"""Installs anywhere (issue #11 item 1): a built wheel in a fresh virtual environment runs
every method on a shipped scenario from an unrelated folder, finds its MJCF models and
scenario files as package data, and writes only under that folder's ``logs/``.

The wheel is built from a copy of the sources (nothing is written into the checkout); the
venv reuses this interpreter's site-packages for the dependencies (``--system-site-packages``)
and installs only tetherlab itself (``--no-deps --no-index``), so no network is needed beyond
the build back-end (taken from this environment when it is recent enough).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tetherlab.resources import shipped_scenarios

REPO = Path(__file__).resolve().parents[1]
#: a short shipped scenario that every method's default variant runs (2 s, 48 segments)
SCENARIO = "current_two_point"
METHODS = ("shooting", "lumped", "boxfd", "mujoco")


def _tree(root: Path, skip_caches: bool = False) -> set[str]:
    """Every file under ``root`` (relative), optionally without ``__pycache__`` contents."""
    out = set()
    for p in root.rglob("*"):
        if p.is_file() and not (skip_caches and "__pycache__" in p.parts):
            out.add(str(p.relative_to(root)))
    return out


def _setuptools_recent() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


def _copy_sources(dest: Path) -> Path:
    """The files a wheel is built from, copied without caches or build leftovers."""
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc", "*.nbi", "*.nbc")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, dest / name)
    for folder in ("src", "models", "comparisons/scenarios"):
        shutil.copytree(REPO / folder, dest / folder, ignore=ignore)
    return dest


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build the wheel from a source copy and install it (alone) in a fresh venv."""
    src = _copy_sources(tmp_path_factory.mktemp("source"))
    dist = tmp_path_factory.mktemp("dist")
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(src)]
    if _setuptools_recent():
        build.insert(4, "--no-build-isolation")
    subprocess.run(build, check=True, capture_output=True, text=True, cwd=src)
    wheels = list(dist.glob("tetherlab-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = tmp_path_factory.mktemp("venv")
    # no pip inside the venv (ensurepip costs seconds): this interpreter's pip installs into it
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(env_dir)], check=True)
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(bindir / "python"), "install", "--no-deps", "--no-index",
                    "--quiet", str(wheels[0])], check=True, capture_output=True, text=True)
    return {"root": env_dir, "bin": bindir, "source": src, "wheel": wheels[0]}


def _clean_env(home: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["HOME"] = str(home)
    env.setdefault("MUJOCO_GL", "egl")
    return env


def test_wheel_ships_models_and_scenarios(venv):
    import zipfile

    names = set(zipfile.ZipFile(venv["wheel"]).namelist())
    for p in (REPO / "models").glob("*.xml"):
        assert f"tetherlab/models/{p.name}" in names
    for name in shipped_scenarios():
        assert f"tetherlab/scenarios/{name}.toml" in names


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO / "src").parts) for p in (REPO / "src").rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages in pyproject.toml"


def test_installed_package_is_the_wheel_not_the_checkout(venv, tmp_path):
    code = ("import tetherlab, tetherlab.resources as r; print(tetherlab.__file__); "
            "print(r.model_path('pool')); print(r.scenario_path('paper_acceleration'))")
    out = subprocess.run([str(venv["bin"] / "python"), "-c", code], cwd=tmp_path, env=_clean_env(tmp_path),
                         check=True, capture_output=True, text=True).stdout.split()
    root = str(venv["root"].resolve())
    assert all(str(Path(p).resolve()).startswith(root) for p in out), out


@pytest.mark.parametrize("method", METHODS)
def test_run_from_anywhere_writes_only_under_cwd(venv, tmp_path, method):
    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir()
    home.mkdir()
    before_venv = _tree(venv["root"], skip_caches=True)
    before_src = _tree(venv["source"])
    proc = subprocess.run([str(venv["bin"] / "tetherlab"), "run", SCENARIO, "--method", method, "-q"],
                          cwd=work, env=_clean_env(home), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    written = _tree(work)
    assert len(written) == 1 and written.pop().startswith(f"logs/{SCENARIO}/{method}"), _tree(work)
    assert f"result written to logs/{SCENARIO}/{method}" in proc.stdout
    assert _tree(venv["root"], skip_caches=True) == before_venv  # numba/pyc caches only
    assert _tree(venv["source"]) == before_src
    assert _tree(home) == set()


def test_every_shipped_scenario_loads_from_the_wheel(venv, tmp_path):
    code = ("from tetherlab.resources import scenario_path, shipped_scenarios; from tetherlab.scenario import load_scenario; "
            "names = shipped_scenarios(); [load_scenario(scenario_path(n)) for n in names]; print(len(names))")
    out = subprocess.run([str(venv["bin"] / "python"), "-c", code], cwd=tmp_path, env=_clean_env(tmp_path),
                         check=True, capture_output=True, text=True).stdout
    assert int(out) == len(shipped_scenarios()) >= 9
    assert _tree(tmp_path) == set()


def test_info_from_anywhere(venv, tmp_path):
    proc = subprocess.run([str(venv["bin"] / "tetherlab"), "info", "catenary_two_media"], cwd=tmp_path,
                          env=_clean_env(tmp_path), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert str(venv["root"].resolve()) in proc.stdout  # the scenario file read is the installed one
    assert _tree(tmp_path) == set()


@pytest.mark.slow
def test_compare_from_anywhere_writes_only_under_cwd(venv, tmp_path):
    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir()
    home.mkdir()
    before_venv = _tree(venv["root"], skip_caches=True)
    proc = subprocess.run([str(venv["bin"] / "tetherlab"), "compare", "catenary_two_media", "--methods", "lumped,mujoco",
                           "--serial", "-q"], cwd=work, env=_clean_env(home), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _tree(work) and all(p.startswith("logs/") for p in _tree(work))
    assert _tree(venv["root"], skip_caches=True) == before_venv
    assert _tree(home) == set()


def test_resources_in_this_install():
    from tetherlab.resources import model_path, models_dir, scenario_path

    assert model_path("pool").is_file() and model_path("rov.xml").parent == models_dir()
    assert {p.stem for p in (REPO / "comparisons" / "scenarios").glob("*.toml")} == set(shipped_scenarios())
    assert scenario_path("tank_pinned.toml") == scenario_path("tank_pinned")
    for bad in ("nosuch", "../models/pool", "/etc/passwd"):
        with pytest.raises(FileNotFoundError, match="paper_acceleration"):
            scenario_path(bad)
    with pytest.raises(FileNotFoundError, match="pool"):
        model_path("nosuch")
