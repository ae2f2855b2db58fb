"""Installs anywhere (issue #11 item 1): a built wheel in a fresh virtual environment runs
every method on a shipped scenario from an unrelated folder, finds its MJCF models and
scenario files as package data, and writes only under that folder's ``logs/``.

The wheel is built from a copy of the sources (nothing is written into the checkout). The venv
is made without ``--system-site-packages`` (that would give the *base* interpreter's
site-packages, not those of the venv the tests may run in) and installs only tetherlab itself
(``--no-deps --no-index``); a ``.pth`` file in its site-packages then appends the site-packages of
the environment the tests run in (a venv or a system Python), so it sees the same dependencies.
That environment has the checkout installed editable: its editable-install ``.pth`` files are
skipped, and the wheel's own site-packages comes first on ``sys.path`` anyway, so ``import
tetherlab`` is the wheel (asserted). No network is needed beyond the build back-end, taken from
this environment when it is recent enough, else fetched by pip's build isolation.
"""

from __future__ import annotations

import json
import os
import shutil
import site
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
    """Whether this environment's setuptools can build the wheel without build isolation
    (pyproject.toml asks for setuptools>=77; a fresh venv has an older one, or none)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return int(version("setuptools").split(".")[0]) >= 77
    except (PackageNotFoundError, ValueError):
        return False


def _parent_site_dirs() -> list[str]:
    """The site-packages folders of the environment the tests run in, in its own order (user
    site first, where it is enabled and on ``sys.path``, as ``site`` puts it)."""
    dirs = []
    if site.ENABLE_USER_SITE and site.getusersitepackages() in sys.path:
        dirs.append(site.getusersitepackages())
    dirs += site.getsitepackages()
    return [d for d in dict.fromkeys(dirs) if Path(d).is_dir()]


#: the module that the wheel venv's ``.pth`` file imports: appends the parent environment's site
#: folders after the wheel venv's own and runs their ``.pth`` files, except tetherlab's editable
#: install (``__editable__.tetherlab-*.pth``, whose finder would map ``tetherlab`` to the checkout)
_PARENT_SITE = '''"""Written by tetherlab's tests/test_install.py: this venv sees the test environment's packages."""
import os
import site
import sys

for _d in {dirs!r}:
    _known = {{os.path.normcase(os.path.abspath(p)) for p in sys.path if p}}
    if os.path.normcase(_d) in _known:
        continue
    sys.path.append(_d)
    _known.add(os.path.normcase(_d))
    for _name in sorted(os.listdir(_d)):
        if _name.endswith(".pth") and not _name.startswith(("__editable__.tetherlab-", "__editable___tetherlab_")):
            site.addpackage(_d, _name, _known)
'''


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
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(bindir / "python"), "install", "--no-deps", "--no-index",
                    "--quiet", str(wheels[0])], check=True, capture_output=True, text=True)
    purelib = Path(subprocess.run([str(bindir / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    # the dependencies: those of the environment the tests run in, after the wheel's own folder
    (purelib / "_tetherlab_test_parent_site.py").write_text(_PARENT_SITE.format(dirs=_parent_site_dirs()))
    (purelib / "_tetherlab_test_parent_site.pth").write_text("import _tetherlab_test_parent_site\n")
    return {"root": env_dir, "bin": bindir, "source": src, "wheel": wheels[0], "site": purelib}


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
    site_dir = venv["site"].resolve()
    assert len(out) == 3 and all(Path(p).resolve().is_relative_to(site_dir) for p in out), out
    assert not any(Path(p).resolve().is_relative_to(REPO) for p in out), out


def test_wheel_venv_sees_this_environments_dependencies(venv, tmp_path):
    """The dependencies come from the environment the tests run in (a venv or not), through the
    ``.pth`` file, after the wheel's own site-packages; the editable install's finder is not loaded."""
    code = ("import json, sys, numba, mujoco; print(json.dumps({'deps': [numba.__file__, mujoco.__file__], "
            "'path': sys.path, 'finders': [getattr(f, '__module__', '') for f in sys.meta_path]}))")
    out = json.loads(subprocess.run([str(venv["bin"] / "python"), "-c", code], cwd=tmp_path, env=_clean_env(tmp_path),
                                    check=True, capture_output=True, text=True).stdout)
    parents = [Path(d).resolve() for d in _parent_site_dirs()]
    for mod in out["deps"]:
        assert any(Path(mod).resolve().is_relative_to(d) for d in parents), (mod, parents)
    assert not any("__editable__" in m for m in out["finders"]), out["finders"]
    path = [Path(p).resolve() for p in out["path"] if p]
    own = path.index(venv["site"].resolve())
    assert all(path.index(d) > own for d in parents), out["path"]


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
    # matplotlib's own font cache (~/.cache/matplotlib, made on its first use in a new home) is not tetherlab's
    assert {p for p in _tree(home) if not p.startswith(".cache/matplotlib/")} == set(), _tree(home)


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
