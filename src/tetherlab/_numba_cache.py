"""Numba's on-disk cache, made to notice a change anywhere in tetherlab.

Numba keys a cached kernel on the content of the one file that defines it. A tetherlab kernel
compiled with ``cache=True`` inlines the compiled functions it calls from other modules (the
load kernel of :mod:`tetherlab.loads`, the body of :mod:`tetherlab.vehicle`), so after an edit
of ``loads.py`` numba would load the old machine code of every method's kernels and run the
old physics, silently. :func:`install` puts one locator in front of numba's list: for a file
inside the tetherlab package it finds the cache directory exactly as numba would (the same
locators, in the same order) but stamps the entry with the defining file's hash *and* a hash
of every ``.py`` file of the package, so any change to the package's source recompiles every
tetherlab kernel once. Functions outside the package are left to numba's own locators.

:func:`install` runs when :mod:`tetherlab` is imported, before any kernel is decorated (numba
picks a function's locator when it is decorated). It changes no environment variable.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def package_source_hash(root: str | None = None) -> str:
    """sha256 of the names and contents of the ``.py`` files under ``root`` that use numba (hex digest).

    Only the files that mention numba can hold or inline compiled code, so an edit of the
    command line or of a document does not recompile the kernels.
    """
    h = hashlib.sha256()
    base = Path(root) if root is not None else PACKAGE_DIR
    for path in sorted(base.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        text = path.read_bytes()
        if b"numba" not in text:
            continue
        h.update(str(path.relative_to(base)).encode())
        h.update(b"\0")
        h.update(text)
        h.update(b"\0")
    return h.hexdigest()


def _impl_class(caching: Any) -> Any:
    """numba's cache implementation class (``CacheImpl``; ``_CacheImpl`` before numba 0.60)."""
    return getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)


def _locator_class() -> type:
    from numba.core import caching

    class PackageStampedLocator(caching._CacheLocator):  # type: ignore[misc, name-defined]
        """Numba's own locator for a tetherlab file, its stamp extended by the package's source hash."""

        def __init__(self, inner: Any) -> None:
            self._inner = inner

        def ensure_cache_path(self) -> None:
            self._inner.ensure_cache_path()

        def get_cache_path(self) -> str:
            return str(self._inner.get_cache_path())

        def get_source_stamp(self) -> Any:
            return (self._inner.get_source_stamp(), package_source_hash(str(PACKAGE_DIR)))

        def get_disambiguator(self) -> str:
            return str(self._inner.get_disambiguator())

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            try:
                inside = Path(py_file).resolve().is_relative_to(PACKAGE_DIR)
            except (OSError, ValueError):
                inside = False
            if not inside:
                return None
            for other in _impl_class(caching)._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
            return None

    return PackageStampedLocator


def _save_by_key(self: Any, key: Any, data: Any) -> None:
    """``IndexDataCacheFile.save`` with one data file per key, written before the index entry.

    Numba numbers a new entry's data file 1, 2, … from the index it has just read, so two
    processes compiling two specialisations of one kernel at the same time (a compare's
    workers, the test run's) both take ``.1.nbc``: one index entry then names the other's
    machine code, and every later run fails to type the call ("Known signatures: …"). Named by
    a hash of the key, two keys never share a file; a lost index entry only costs a recompile.
    """
    overloads = self._load_index()
    data_name = overloads.get(key)
    if data_name is None:  # numba's own naming, with a number no sequential writer takes
        digest = int(hashlib.sha256(pickle.dumps(key, protocol=4)).hexdigest()[:15], 16)
        data_name = self._data_name(10**6 + digest % 10**15)
    self._save_data(data_name, data)
    if overloads.get(key) != data_name:
        overloads = self._load_index()  # read again: another process may have added its entries
        overloads[key] = data_name
        self._save_index(overloads)


def install() -> None:
    """Put the package-stamped locator first in numba's list, and give each cache entry its own
    data file (idempotent; a no-op without numba; the locator is left out when
    ``NUMBA_CACHE_LOCATOR_CLASSES`` chooses the locators explicitly)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    cache_file = getattr(caching, "IndexDataCacheFile", None)
    if cache_file is not None and getattr(cache_file.save, "__name__", "") != "_save_by_key":
        cache_file.save = _save_by_key
    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"):
        return
    impl = _impl_class(caching)
    if impl is None or not hasattr(caching, "_CacheLocator"):  # pragma: no cover - another numba layout
        return
    classes = impl._locator_classes
    if any(getattr(c, "__name__", "") == "PackageStampedLocator" for c in classes):
        return
    classes.insert(0, _locator_class())
