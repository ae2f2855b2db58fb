"""Architecture contracts (issue #19): import-linter's contracts in pyproject.toml hold, and a
module that breaks one is caught.

The check runs ``lint-imports`` (import-linter, a test dependency) on the package as it is, and
on a copy of it with one throwaway module added that imports upward or sideways; the copy lives
in a temporary folder, so the source tree is never written.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"


def _lint(src: Path, config: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with the package under ``src`` first on the path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(src)
    exe = Path(sys.executable).parent / "lint-imports"  # the console script of this environment
    assert exe.is_file(), f"import-linter is a test dependency (pip install -e '.[test]'): no {exe}"
    return subprocess.run([str(exe), str(config), "--no-cache"], cwd=src.parent, env=env,
                          capture_output=True, text=True, timeout=300)


def test_contracts_hold():
    out = _lint(SRC, REPO / "pyproject.toml")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "0 broken" in out.stdout


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ``src/tetherlab`` (sources only) and of pyproject.toml in a temporary folder."""
    root = tmp_path_factory.mktemp("copy")
    shutil.copytree(SRC / "tetherlab", root / "src" / "tetherlab",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", "*.pyc"))
    shutil.copy2(REPO / "pyproject.toml", root / "pyproject.toml")
    return root


@pytest.mark.parametrize(
    ("where", "line", "contract"),
    [
        ("solvers/shooting/_probe.py", "from tetherlab.solvers.lumped import kernels", "method package never imports"),
        ("solvers/boxfd/_probe.py", "def f():\n    from tetherlab.solvers.mujoco import build\n", "method package never imports"),
        ("loads_probe.py", "from tetherlab import figures", "never import evaluation"),
        ("solvers/_probe.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from tetherlab.cli import main\n",
         "never import evaluation"),
    ],
    ids=["sideways", "sideways-in-a-function", "upward", "upward-type-checking"],
)
def test_a_breaking_module_is_caught(package_copy: Path, where: str, line: str, contract: str):
    probe = package_copy / "src" / "tetherlab" / where
    if where == "loads_probe.py":  # a physics module: make it one of the contract's sources
        probe = package_copy / "src" / "tetherlab" / "loads.py"
        original = probe.read_text(encoding="utf-8")
        probe.write_text(original + "\n" + line + "\n", encoding="utf-8")
    else:
        original = None
        probe.write_text(line + "\n", encoding="utf-8")
    try:
        out = _lint(package_copy / "src", package_copy / "pyproject.toml")
    finally:
        if original is None:
            probe.unlink()
        else:
            probe.write_text(original, encoding="utf-8")
    assert out.returncode != 0, out.stdout[-3000:]
    broken = [ln for ln in out.stdout.splitlines() if ln.rstrip().endswith("BROKEN")]
    assert any(contract in ln for ln in broken) or contract in out.stdout.split("Broken contracts")[-1], out.stdout[-3000:]
