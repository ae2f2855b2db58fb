"""Files shipped inside the package: the MJCF models and the scenario files.

The sources stay at the top of the repository (``models/`` and ``comparisons/scenarios/``);
``pyproject.toml`` maps them into the package as ``tetherlab.models`` and
``tetherlab.scenarios``, so they are found the same way in an editable install, a wheel and a
plain ``pip install .``: through :mod:`importlib.resources`, never relative to the working
directory or to where the source tree happens to be.

>>> model_path("pool.xml").name
'pool.xml'
>>> "paper_acceleration" in shipped_scenarios()
True
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

_MODELS_PACKAGE = "tetherlab.models"
_SCENARIOS_PACKAGE = "tetherlab.scenarios"
# Used only when the package is imported from a source tree (``src/tetherlab``) and the data
# packages cannot be imported: setuptools' editable finder does not resolve a namespace
# subpackage mapped outside its parent, and a bare checkout on sys.path has no mapping at all.
# The files are then the sources themselves, beside src/. An installed wheel never gets here.
_HERE = Path(__file__).resolve().parent
_REPO = _HERE.parents[1] if _HERE.parent.name == "src" else None
_SOURCE_DIRS = {
    _MODELS_PACKAGE: _REPO / "models" if _REPO else None,
    _SCENARIOS_PACKAGE: _REPO / "comparisons" / "scenarios" if _REPO else None,
}


def _data_dir(package: str) -> Path:
    """Folder of a data package on disk.

    Parameters
    ----------
    package : str
        ``"tetherlab.models"`` or ``"tetherlab.scenarios"``.

    Returns
    -------
    Path
        The folder holding the package's files.

    Raises
    ------
    FileNotFoundError
        When neither the installed package data nor the source folder exists.
    """
    try:
        root = importlib.resources.files(package)
    except ModuleNotFoundError:
        root = None
    if root is not None:
        # a regular folder gives a Path; a namespace package (no __init__.py) gives a
        # MultiplexedPath whose children are Paths
        if isinstance(root, Path) and root.is_dir():
            return root
        for child in root.iterdir():
            if isinstance(child, Path):
                return child.parent
    source = _SOURCE_DIRS[package]
    if source is not None and source.is_dir():
        return source
    raise FileNotFoundError(f"tetherlab's package data {package!r} is not installed (reinstall tetherlab)")


def _with_suffix(name: str, suffix: str) -> str:
    return name if name.endswith(suffix) else name + suffix


def model_path(name: str) -> Path:
    """Path of a shipped MJCF model file.

    Parameters
    ----------
    name : str
        ``"pool.xml"`` or ``"pool"``.

    Returns
    -------
    Path
        Absolute path of the file (it exists).

    Raises
    ------
    FileNotFoundError
        For a name that is not shipped.
    """
    path = _data_dir(_MODELS_PACKAGE) / _with_suffix(name, ".xml")
    if not path.is_file():
        raise FileNotFoundError(f"no shipped model {name!r} (have: {', '.join(_names(_MODELS_PACKAGE, '.xml'))})")
    return path


def models_dir() -> Path:
    """Folder of the shipped MJCF models (for includes relative to it)."""
    return _data_dir(_MODELS_PACKAGE)


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file.

    Parameters
    ----------
    name : str
        ``"paper_acceleration"`` or ``"paper_acceleration.toml"``.

    Returns
    -------
    Path
        Absolute path of the TOML file (it exists).

    Raises
    ------
    FileNotFoundError
        For a name that is not shipped (the message lists the shipped ones).
    """
    path = _data_dir(_SCENARIOS_PACKAGE) / _with_suffix(name, ".toml")
    if "/" in name or "\\" in name or not path.is_file():
        raise FileNotFoundError(f"no shipped scenario {name!r} (have: {', '.join(shipped_scenarios())})")
    return path


def _names(package: str, suffix: str) -> list[str]:
    return sorted(p.name[: -len(suffix)] for p in _data_dir(package).iterdir() if p.name.endswith(suffix))


def shipped_scenarios() -> list[str]:
    """Names (without ``.toml``) of the shipped scenario files, sorted."""
    return _names(_SCENARIOS_PACKAGE, ".toml")
