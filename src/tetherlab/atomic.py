"""Atomic output files and JSON-safe metadata, shared by every writer in tetherlab.

Outputs are written to a temporary file in the destination folder and renamed onto the
final name only when complete, so a failed or interrupted run never leaves a half-written
Result, table, figure or recording behind, nor its temporary file (removed on any exception,
including KeyboardInterrupt; the ``tetherlab`` command turns SIGTERM into one). Only SIGKILL,
which no process can catch, can leave a ``.<name>.<pid>.*.tmp`` file; the next write of the same
name removes it once its process is gone. The final name is never corrupt.
"""

from __future__ import annotations

import contextlib
import glob
import math
import os
import signal
import tempfile
import time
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
    tail = suffix if suffix is not None else path.suffix + ".tmp"
    remove_stale_temporaries(path, tail)
    tmp: str | None = None
    try:
        with _signals_deferred():  # no interrupt between creating the file and knowing its name
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.{os.getpid()}.", suffix=tail, dir=path.parent)
            os.close(fd)
        yield Path(tmp)
        with _signals_deferred():
            publish(tmp, path)
    except BaseException:  # also KeyboardInterrupt and the CLI's SIGTERM (tetherlab.cli.Interrupted)
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: a temporary file younger than this is never taken for a leftover, s
STALE_AGE = 60.0


def remove_stale_temporaries(path: str | Path, tail: str) -> list[Path]:
    """Remove the temporary files of ``path`` left by a writer that was killed (SIGKILL).

    A temporary file is named ``.<stem>.<pid>.<random><tail>``; it is removed when it is
    older than :data:`STALE_AGE` and its process is gone. Files of a live process, young
    files and files of any other pattern are left alone.

    Parameters
    ----------
    path : str or Path
        The final destination whose leftovers are looked for (in its folder).
    tail : str
        The temporary files' suffix (``.npz.tmp`` …).

    Returns
    -------
    list of Path
        The files removed.
    """
    path = Path(path)
    head = f".{path.stem}."
    removed = []
    now = time.time()
    for p in path.parent.glob(glob.escape(head) + "*" + glob.escape(tail)):
        pid = p.name[len(head):].split(".", 1)[0]
        try:
            if not pid.isdigit() or now - p.stat().st_mtime < STALE_AGE or _alive(int(pid)):
                continue
            p.unlink()
        except OSError:
            continue
        removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    """True if a process ``pid`` exists (or may: not ours to signal)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError, OverflowError):
        return True
    return True


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the few system calls inside (POSIX, any thread).

    A signal that arrives meanwhile is delivered when the block ends, so its handler (a
    KeyboardInterrupt, or the CLI's SIGTERM exception) is raised where the caller can still
    remove the temporary file. Without ``pthread_sigmask`` (Windows) this does nothing.
    """
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None:
        yield
        return
    old = mask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        mask(signal.SIG_SETMASK, old)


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
