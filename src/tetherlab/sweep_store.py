"""The content-addressed store of a sweep: one folder per task key, written atomically.

Layout under the sweep's output folder::

    store/<key[:2]>/<key>/case.toml    the resolved scenario of the case (``tetherlab run`` reads it)
    store/<key[:2]>/<key>/result.npz   the Result (absent for a failed case)
    store/<key[:2]>/<key>/row.json     the row: method, variant, status, message, metrics

``row.json`` is written last (temporary file, then rename): a task is *stored* exactly when its
``row.json`` exists and reads, and then its ``result.npz`` (status ``ok``) is complete. An
interrupt between the files leaves at most a folder without ``row.json``, which counts as
missing and is written again by the next run. Only the sweep's client process writes here.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

from tetherlab.atomic import atomic_write_text, jsonable

#: file names inside a task folder
ROW, RESULT, CASE = "row.json", "result.npz", "case.toml"


class Store:
    """The store under ``root`` (``<out>/store``).

    Parameters
    ----------
    root : Path
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def folder(self, key: str) -> Path:
        """The folder of one task key."""
        return self.root / key[:2] / key

    def row(self, key: str) -> dict[str, Any] | None:
        """The stored row of ``key`` (JSON nulls back to NaN for metrics), or None when missing."""
        path = self.folder(key) / ROW
        try:
            row = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(row, dict) or row.get("key") != key:
            return None
        if row.get("status") == "ok" and not (self.folder(key) / RESULT).is_file():
            return None
        row["metrics"] = {k: (float("nan") if v is None else v) for k, v in (row.get("metrics") or {}).items()}
        return row

    def has(self, key: str) -> bool:
        return self.row(key) is not None

    def write(self, key: str, row: dict[str, Any], result: Any, scenario_raw: dict[str, Any]) -> Path:
        """Store one task: ``case.toml``, ``result.npz`` (when there is a Result), ``row.json`` last."""
        folder = self.folder(key)
        atomic_write_text(folder / CASE, toml_text(scenario_raw))
        if result is not None:
            result.save(folder / RESULT)
        return atomic_write_text(folder / ROW, json.dumps(jsonable({**row, "key": key}), indent=1, sort_keys=True) + "\n")

    def remove(self, key: str) -> None:
        """Delete one task's folder (it then counts as missing)."""
        shutil.rmtree(self.folder(key), ignore_errors=True)

    def result_path(self, key: str) -> Path:
        return self.folder(key) / RESULT

    def case_path(self, key: str) -> Path:
        return self.folder(key) / CASE

    def keys(self) -> list[str]:
        """Every stored key (any sweep that wrote here)."""
        if not self.root.is_dir():
            return []
        return sorted(p.parent.name for p in self.root.glob(f"*/*/{ROW}") if self.has(p.parent.name))

    def temporary_files(self) -> list[Path]:
        """Leftover ``.tmp`` files (only SIGKILL can leave one)."""
        return sorted(self.root.rglob("*.tmp")) if self.root.is_dir() else []


# ---------------------------------------------------------------------------------------
# a scenario dict as TOML (tomllib reads, nothing in the standard library writes)
# ---------------------------------------------------------------------------------------


def _toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "_-" for c in k) and k.isascii()
    return k if bare else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # the shortest text that reads back to the same double
    if isinstance(v, str):
        return json.dumps(v)  # TOML basic strings take JSON's escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def toml_text(data: dict[str, Any]) -> str:
    """TOML text of a scenario dict that :func:`tomllib.loads` reads back equal (floats exactly).

    Top-level values first, then one ``[table]`` per top-level table; deeper tables inline.
    """
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_toml_key(k)}]")
            lines.extend(f"{_toml_key(str(kk))} = {_toml_value(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"
