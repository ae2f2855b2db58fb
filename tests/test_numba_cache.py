"""Numba's disk cache notices an edit of a module a cached kernel calls (tetherlab._numba_cache)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import tetherlab  # noqa: F401  (installs the locator)
from tetherlab import _numba_cache


def test_tetherlab_kernels_are_stamped_with_the_package_hash():
    from tetherlab import loads

    locator = loads.point_load._cache._impl._locator
    assert type(locator).__name__ == "PackageStampedLocator"
    assert locator.get_source_stamp()[1] == _numba_cache.package_source_hash(str(_numba_cache.PACKAGE_DIR))


def test_the_hash_follows_numba_files_only(tmp_path):
    (tmp_path / "k.py").write_text("import numba\n")
    (tmp_path / "cli.py").write_text("x = 1\n")
    h0 = _numba_cache.package_source_hash(str(tmp_path))
    (tmp_path / "cli.py").write_text("x = 2\n")
    assert _numba_cache.package_source_hash.__wrapped__(str(tmp_path)) == h0
    (tmp_path / "k.py").write_text("import numba  # edited\n")
    assert _numba_cache.package_source_hash.__wrapped__(str(tmp_path)) != h0


_RUN = """
import sys
from pathlib import Path
import tetherlab._numba_cache as c
c.PACKAGE_DIR = Path(sys.argv[1]).resolve() / "pkg"
if sys.argv[2] == "fixed":
    c.install()
else:  # numba's own locators only
    from numba.core import caching
    impl = c._impl_class(caching)
    impl._locator_classes[:] = [k for k in impl._locator_classes if k.__name__ != "PackageStampedLocator"]
sys.path.insert(0, sys.argv[1])
from pkg.a import outer
print(outer())
"""


def _run(root: Path, mode: str, cache: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", _RUN, str(root), mode], env=env, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip()


def test_an_edit_of_a_called_module_recompiles_the_caller(tmp_path):
    """outer() (pkg/a.py, cache=True) inlines inner() from pkg/b.py; b.py changes from 1 to 2."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(textwrap.dedent("""
        import numba
        from pkg.b import inner

        @numba.njit(cache=True)
        def outer():
            return inner()
    """))
    b = pkg / "b.py"
    for mode in ("numba-only", "fixed"):
        cache = tmp_path / f"cache-{mode}"
        b.write_text("import numba\n\n@numba.njit(cache=True)\ndef inner():\n    return 1\n")
        assert _run(tmp_path, mode, cache) == "1"
        b.write_text("import numba\n\n@numba.njit(cache=True)\ndef inner():\n    return 2\n")
        got = _run(tmp_path, mode, cache)
        # numba alone keeps the stale machine code of outer(); the package stamp recompiles it
        assert got == ("1" if mode == "numba-only" else "2"), (mode, got)


def test_two_writers_of_one_kernel_never_share_a_data_file(tmp_path):
    """Two processes that compile two specialisations of one kernel at once both read the index
    before either writes it. Numba alone numbers both data files ``.1.nbc``: if A writes its data
    after B wrote the index, B's index entry names A's machine code, and every later run fails to
    type the call ("Known signatures: …", seen here after interrupted test runs). With tetherlab's
    save each key has its own file: a key reads back its own data, or nothing (a recompile)."""
    import tetherlab  # noqa: F401  (installs the save)
    from numba.core import caching

    def writer():
        return caching.IndexDataCacheFile(str(tmp_path), "kernel.f-1.py311", ("stamp", "pkg"))

    a, b = writer(), writer()
    before = a._load_index()  # both read the empty index
    pending = []
    a._save_data = lambda name, data: pending.append((name, data))  # A is slow to write its data
    b._load_index = lambda: dict(before)  # B's view is from before A saved
    a.save(("sig-none",), ("code for flex = None",))
    b.save(("sig-int64",), ("code for flex = int64",))
    for name, data in pending:  # A's data lands last
        caching.IndexDataCacheFile._save_data(a, name, data)
    reader = writer()
    assert reader.load(("sig-int64",)) == ("code for flex = int64",)
    assert reader.load(("sig-none",)) in (("code for flex = None",), None)


def test_the_save_is_installed():
    import tetherlab  # noqa: F401
    from numba.core import caching

    assert caching.IndexDataCacheFile.save.__name__ == "_save_by_key"
