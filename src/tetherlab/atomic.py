"""Atomic output files and JSON-safe metadata, shared by every writer in tetherlab.

Outputs are written to a temporary file in the destination folder and renamed onto the
final name only when complete, so a failed or interrupted run never leaves a half-written
Result, table, figure or recording behind.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


def publish(tmp: str | Path, path: str | Path) -> Path:
    """Give a finished temporary file the usual permissions (0666 minus the umask, not
    mkstemp's 0600) and rename it onto ``path`` atomically.

    Returns
    -------
    Path
        ``path``.
    """
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)
    return Path(path)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; publish it there on success, remove it on error.

    Parameters
    ----------
    path : str or Path
        Final destination (its folder is created).
    suffix : str, optional
        Suffix of the temporary file (default: the destination's suffix + ``.tmp``), for
        writers that infer the format from the name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix if suffix is not None else path.suffix + ".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        publish(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write text (UTF-8, newlines as given) atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
    return Path(path)


def atomic_savefig(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically; the format follows the suffix (default ``.png``)."""
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fig.savefig(fh, format=path.suffix.lstrip("."), dpi=dpi, bbox_inches="tight")
    return path


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, paths and non-finite floats (→ None) for ``json.dumps``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj
