"""Bit-identity check of every method's Result: hash now, hash after a change, compare.

For every shipped scenario x every registered method x each of its variants (read from the
method registry and each method's ``MethodSpec``), run the method on the scenario shortened to
``--duration`` (default 0.5 s after the pre-run; the pre-run is kept, so ``paper_compound``
still runs its 30 s pre-run), with every time step an output (``output_interval = dt``) and
the method's default options merged with the scenario's own ``[methods.<name>]`` table, and
record per run:

* the SHA-256 of every numpy-array field of the Result (the field list is read from the
  ``Result`` dataclass), over dtype, shape and ``np.ascontiguousarray(a).tobytes()``;
* the run statistics: every integer counter of ``RunStats`` (``time_steps``,
  ``nonlinear_iterations`` ...), ``static_residual`` and ``dt`` as ``repr`` of the float,
  ``dt_rule`` and ``warnings`` (the wall times are recorded but never compared);
* the SHA-256 of ``Result.meta`` without its wall-clock and file-path entries;
* for a run that fails, its error (``Type: message``) instead.

Everything runs serially in one process, so numba compiles each kernel once.

The regression baselines (``comparisons/baselines.json``, ``tetherlab.regression``) are hashed
too: their inputs (each case's scenario at the case's resolution and its reference, the closed
form or the converged M1 run, every array hashed) and every entry rerun and scored exactly as
``tests/test_regression.py`` does (``regression.rerun_entry``: the full case durations; the
metric values recorded as ``repr`` of the floats, beside the stored ones for information).
That takes ~10 s of CPU; ``--no-baselines`` skips it. The converged reference is computed afresh
in a private temporary cache (``--reference-cache DIR`` to use another one, e.g. ``logs/.cache``),
so it always comes from the code under test, never from a file cached by other code.

Usage (from the repository root)::

    python comparisons/result_hashes.py                         # -> logs/result_hashes.json
    python comparisons/result_hashes.py --out /tmp/before.json --only paper_
    python comparisons/result_hashes.py --no-baselines --duration 1.0
    python comparisons/result_hashes.py --compare /tmp/before.json /tmp/after.json   # exit 1 on a difference

``--compare`` prints every key whose hashes differ (and which fields), the runs present on one
side only, and exits 0 only when everything recorded on both sides is identical.
"""

from __future__ import annotations

# --- tetherlab imports ---------------------------------------------------------------------
# The ONLY lines that name tetherlab modules. The package layout is about to move (modules into
# packages): after the move, adapt this block and nothing else. The rest of the script uses
# only these names.
import tetherlab
from tetherlab.resources import scenario_path, shipped_scenarios
from tetherlab.scenario import load_scenario
from tetherlab.solvers import METHODS, method_spec, resolve, run
from tetherlab.result import Result, RunStats  # dataclasses: their field lists
from tetherlab import regression  # baselines: load_baselines, entry_label, rerun_entry
from tetherlab.bench import scenario_by_name, with_resolution  # baselines: a case's scenario
from tetherlab.evaluate import closed_form_reference, reference_for_scenario  # baselines: references
# --------------------------------------------------------------------------------------------

import argparse
import dataclasses
import hashlib
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "logs" / "result_hashes.json"
DEFAULT_BASELINES = REPO / "comparisons" / "baselines.json"
DEFAULT_DURATION = 0.5
FORMAT = 1
#: meta keys left out of the meta hash: wall-clock measurements and file paths (not results)
VOLATILE_META_KEYS = frozenset({
    "wall_time_s", "wall_time_total_s", "steps_per_second", "real_time_factor", "callback_share",
    "callback_us_per_call", "scenario_file", "reference_cache",
})
#: RunStats fields recorded but never compared (wall clock)
WALL_STATS = ("setup_wall_time", "stepping_wall_time")
#: the fields of a run entry that --compare compares (everything else is information)
COMPARED = ("status", "error", "arrays", "stats", "meta_sha256", "options", "overrides")


# ---------------------------------------------------------------------------------------
# hashing
# ---------------------------------------------------------------------------------------


def array_digest(a: Any) -> dict[str, Any]:
    """sha256 over dtype, shape and the C-ordered bytes of an array."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256()
    h.update(str(a.dtype).encode())
    h.update(b"\0")
    h.update(repr(tuple(a.shape)).encode())
    h.update(b"\0")
    h.update(a.tobytes())
    return {"sha256": h.hexdigest(), "dtype": str(a.dtype), "shape": list(a.shape)}


def _float_repr(v: Any) -> str:
    return repr(float(v))


def _stable(obj: Any) -> Any:
    """JSON-ready copy with floats as repr (exact, NaN-safe) and volatile meta keys dropped."""
    if isinstance(obj, dict):
        return {str(k): _stable(v) for k, v in obj.items() if str(k) not in VOLATILE_META_KEYS}
    if isinstance(obj, (list, tuple)):
        return [_stable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return array_digest(obj)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _float_repr(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return repr(obj)


def json_digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(_stable(obj), sort_keys=True).encode()).hexdigest()


def array_fields() -> list[str]:
    """Result fields that hold arrays: the dataclass fields except the non-array ones."""
    return [f.name for f in dataclasses.fields(Result) if f.name not in ("meta", "stats")]


def stats_record(stats: Any) -> dict[str, Any]:
    """Every RunStats field: ints as ints, floats as repr, strings and lists as they are."""
    out: dict[str, Any] = {}
    if stats is None:
        return {"missing": True}
    for f in dataclasses.fields(RunStats):
        v = getattr(stats, f.name)
        if f.name in WALL_STATS:
            continue
        if isinstance(v, bool):
            out[f.name] = v
        elif isinstance(v, (int, np.integer)):
            out[f.name] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[f.name] = _float_repr(v)
        elif isinstance(v, (list, tuple)):
            out[f.name] = [str(x) for x in v]
        else:
            out[f.name] = str(v)
    return out


def result_record(result: Any) -> dict[str, Any]:
    arrays: dict[str, Any] = {}
    for name in array_fields():
        value = getattr(result, name)
        if isinstance(value, np.ndarray):
            arrays[name] = array_digest(value)
        else:  # not an array (None): say so, it is part of the result
            arrays[name] = {"sha256": None, "value": repr(value)}
    return {
        "status": "ok",
        "arrays": arrays,
        "stats": stats_record(result.stats),
        "meta_sha256": json_digest(result.meta),
        "wall_s": {k: getattr(result.stats, k, None) for k in WALL_STATS} | {"run": result.meta.get("wall_time_s")},
    }


# ---------------------------------------------------------------------------------------
# the runs
# ---------------------------------------------------------------------------------------


def short(scenario: Any, duration: float) -> tuple[Any, dict[str, Any]]:
    """The scenario shortened to ``duration`` after the pre-run, every time step an output."""
    overrides = {"simulation": {"duration": float(duration), "output_interval": float(scenario.simulation.dt)}}
    return scenario.override(overrides), overrides


def run_keys() -> list[tuple[str, str, str]]:
    """(scenario, method, variant) for every shipped scenario, registered method and variant."""
    out = []
    for name in shipped_scenarios():
        for method in METHODS:
            for variant in method_spec(method).variants:
                out.append((name, method, variant))
    return out


def hash_runs(duration: float, only: str | None, log: Any) -> dict[str, Any]:
    runs: dict[str, Any] = {}
    keys = [k for k in run_keys() if only is None or only in "/".join(k)]
    loaded: dict[str, Any] = {}
    for i, (name, method, variant) in enumerate(keys, 1):
        key = f"{name}/{method}/{variant}"
        entry: dict[str, Any] = {"scenario": name, "method": method, "variant": variant, "options_given": {}}
        t0 = time.perf_counter()
        try:
            if name not in loaded:
                try:
                    loaded[name] = short(load_scenario(scenario_path(name)), duration)
                except Exception as exc:  # noqa: BLE001 -- recorded for every run of the scenario
                    loaded[name] = exc
            if isinstance(loaded[name], Exception):
                raise loaded[name]
            sc, overrides = loaded[name]
            entry["overrides"] = overrides
            entry["t_start"] = _float_repr(sc.t_start)
            _, _, options = resolve(sc, method, variant, {})
            entry["options"] = _stable(options)
            result = run(sc, method, variant=variant, options={})
            entry.update(result_record(result))
        except Exception as exc:  # noqa: BLE001 -- a failing run is recorded, the others still run
            entry["status"] = "failed"
            entry["error"] = f"{type(exc).__name__}: {exc}"
        entry["wall_total_s"] = time.perf_counter() - t0
        runs[key] = entry
        what = entry["status"] if entry["status"] == "ok" else f"FAILED {entry['error'][:160]}"
        steps = entry.get("stats", {}).get("time_steps", "")
        print(f"[{i:3d}/{len(keys)}] {key:<55} {entry['wall_total_s']:7.2f} s  steps {steps!s:>8}  {what}", file=log, flush=True)
    return runs


# ---------------------------------------------------------------------------------------
# the regression baselines
# ---------------------------------------------------------------------------------------


def reference_record(ref: Any) -> dict[str, Any]:
    """Hashes of an evaluate.Reference (every array field, scalars as repr)."""
    if ref is None:
        return {"reference": None}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(ref):
        v = getattr(ref, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = array_digest(v)
        elif isinstance(v, dict):
            out[f.name] = {str(k): (array_digest(x) if isinstance(x, np.ndarray) else _stable(x)) for k, x in sorted(v.items())}
        else:
            out[f.name] = _stable(v)
    return out


def _case_label(case: dict[str, Any]) -> str:
    tail = f"-{case['duration']:g}s" if case.get("duration") is not None else ""
    return f"{case['scenario']}-N{int(case['segments'])}{tail}"


def hash_baseline_inputs(path: Path, only: str | None, full: bool, log: Any) -> dict[str, Any]:
    """Per case: the scenario at its resolution and its reference (closed form always; the
    converged one only with ``full``)."""
    data = regression.load_baselines(path)
    out: dict[str, Any] = {}
    for case in data.get("cases", []):
        label = _case_label(case)
        if only is not None and only not in label:
            continue
        rec: dict[str, Any] = {"case": _stable(case)}
        t0 = time.perf_counter()
        try:
            sc = with_resolution(scenario_by_name(case["scenario"]), segments=int(case["segments"]), duration=case.get("duration"))
            rec["scenario_raw_sha256"] = json_digest(sc.raw)
            rec["output_times"] = array_digest(sc.output_times())
            ref = closed_form_reference(sc)
            if ref is not None:
                rec["reference"] = reference_record(ref)
            elif full:
                rec["reference"] = reference_record(reference_for_scenario(sc))
            else:
                rec["reference"] = "converged reference: not computed (needs --baselines)"
        except Exception as exc:  # noqa: BLE001
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["wall_s"] = time.perf_counter() - t0
        out[label] = rec
        print(f"[case] {label:<55} {rec['wall_s']:7.2f} s  {'FAILED ' + rec['error'] if 'error' in rec else 'ok'}", file=log, flush=True)
    return out


def hash_baselines(path: Path, only: str | None, log: Any) -> dict[str, Any]:
    """Every baseline entry rerun and scored as tests/test_regression.py does; metrics as repr."""
    data = regression.load_baselines(path)
    out: dict[str, Any] = {}
    entries = [e for e in data.get("entries", []) if only is None or only in regression.entry_label(e)]
    for i, e in enumerate(entries, 1):
        label = regression.entry_label(e)
        t0 = time.perf_counter()
        rec: dict[str, Any] = {"stored": {k: _stable(e.get(k)) for k in ("tension_error", "shape_error", "options", "dt")}}
        try:
            p = regression.rerun_entry(e)
            rec["status"] = p.status
            rec["error"] = p.error
            rec["target"] = p.target
            for k in ("tension_error", "shape_error", "dt_used"):
                v = getattr(p, k)
                rec[k] = None if v is None else _float_repr(v)
            rec["steps"], rec["iterations"] = p.steps, p.iterations
            rec["vehicle"] = {k: _float_repr(v) for k, v in sorted(p.vehicle.items())}
        except Exception as exc:  # noqa: BLE001
            rec["status"] = "failed"
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["wall_s"] = time.perf_counter() - t0
        out[label] = rec
        print(f"[baseline {i:2d}/{len(entries)}] {label:<60} {rec['wall_s']:7.2f} s  {rec['status']}  "
              f"tension {rec.get('tension_error')}  shape {rec.get('shape_error')}", file=log, flush=True)
    return out


# ---------------------------------------------------------------------------------------
# provenance
# ---------------------------------------------------------------------------------------


def versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "mujoco", "tetherlab"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def source_fingerprint() -> dict[str, Any]:
    """sha256 over the tetherlab package's .py files (relative names and contents) and git HEAD."""
    root = Path(tetherlab.__file__).resolve().parent
    h = hashlib.sha256()
    files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    per_file = {}
    for p in files:
        rel, text = p.relative_to(root).as_posix(), p.read_bytes()
        h.update(rel.encode() + b"\0" + text + b"\0")
        per_file[rel] = hashlib.sha256(text).hexdigest()
    out: dict[str, Any] = {"package_dir": str(root), "py_files": len(files), "py_sha256": h.hexdigest(), "files": per_file}
    try:
        out["git_head"] = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                                         timeout=30).stdout.strip() or None
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=30).stdout.splitlines()
        out["git_modified"] = sorted(line[3:] for line in dirty)
    except (OSError, subprocess.SubprocessError):
        out["git_head"] = None
    return out


# ---------------------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------------------


def _diff_fields(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Names of the compared fields that differ between two run entries."""
    out = []
    for f in COMPARED:
        va, vb = a.get(f), b.get(f)
        if isinstance(va, dict) and isinstance(vb, dict) and f in ("arrays", "stats"):
            for k in sorted(set(va) | set(vb)):
                if va.get(k) != vb.get(k):
                    out.append(f"{f}.{k}" if f == "stats" else k)
        elif va != vb:
            out.append(f)
    return out


def _diff_generic(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Leaf paths at which two JSON values differ (wall times ignored)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k.startswith("wall"):
                continue
            out += _diff_generic(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)
        return out
    return [] if a == b else [prefix or "value"]


def compare(old_path: Path, new_path: Path) -> int:
    old, new = (json.loads(Path(p).read_text()) for p in (old_path, new_path))
    print(f"old: {old_path}  ({old.get('created')}, git {str(old.get('source', {}).get('git_head'))[:12]})")
    print(f"new: {new_path}  ({new.get('created')}, git {str(new.get('source', {}).get('git_head'))[:12]})")
    notes = []
    if old.get("versions") != new.get("versions"):
        notes.append(f"versions differ: {old.get('versions')} vs {new.get('versions')}")
    sa, sb = old.get("settings", {}), new.get("settings", {})
    for k in sorted(set(sa) | set(sb)):
        if sa.get(k) != sb.get(k):
            notes.append(f"settings.{k} differs: {sa.get(k)!r} vs {sb.get(k)!r}")
    for name, d in (("old", old), ("new", new)):
        if d.get("source_changed_during_run"):
            notes.append(f"{name}: the tetherlab sources changed DURING its run ({', '.join(d['source_changed_during_run'])}): "
                         "its results may come from a mix of versions")
    so, sn = old.get("source", {}), new.get("source", {})
    if so.get("py_sha256") != sn.get("py_sha256"):
        fo, fn = so.get("files", {}), sn.get("files", {})
        changed = sorted(k for k in set(fo) | set(fn) if fo.get(k) != fn.get(k))
        shown = ", ".join(changed[:12]) + (f" … ({len(changed)} in all)" if len(changed) > 12 else "")
        notes.append(f"the tetherlab sources differ (expected across a restructuring): {shown or 'see py_sha256'}")
    rows: list[tuple[str, str]] = []
    missing: list[tuple[str, str]] = []
    for section in ("runs", "baseline_inputs", "baselines"):
        a, b = old.get(section), new.get(section)
        if a is None and b is None:
            continue
        if section == "baselines" and (a is None or b is None):  # optional (--baselines): a note, not a difference
            notes.append(f"section {section!r} only in {'new' if a is None else 'old'} (not compared)")
            continue
        a, b = a or {}, b or {}
        for key in sorted(set(a) | set(b)):
            label = key if section == "runs" else f"{section}:{key}"
            if key not in a:
                missing.append((label, "missing in OLD"))
            elif key not in b:
                missing.append((label, "missing in NEW"))
            else:
                diff = _diff_fields(a[key], b[key]) if section == "runs" else _diff_generic(a[key], b[key])
                if diff:
                    rows.append((label, ", ".join(diff)))
    n_runs = len(set(old.get("runs", {})) & set(new.get("runs", {})))
    for n in notes:
        print(f"note: {n}")
    if rows:
        width = max(len(k) for k, _ in rows)
        print(f"\n{len(rows)} differing:\n")
        print(f"| {'key':<{width}} | differing fields |")
        print(f"|{'-' * (width + 2)}|------------------|")
        for k, d in rows:
            print(f"| {k:<{width}} | {d} |")
    if missing:
        print(f"\n{len(missing)} on one side only:")
        for k, why in missing:
            print(f"  {k}: {why}")
    if not rows and not missing:
        print(f"\nidentical: {n_runs} runs in both"
              + "".join(f", {len(new[s])} {s}" for s in ("baseline_inputs", "baselines") if old.get(s) is not None and new.get(s) is not None))
        return 0
    return 1


# ---------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See the module docstring for what is hashed.")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON written (default {DEFAULT_OUT.relative_to(REPO)})")
    ap.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                    help=f"[simulation] duration of every run, s after the pre-run (default {DEFAULT_DURATION})")
    ap.add_argument("--only", metavar="SUBSTRING", help="only runs whose 'scenario/method/variant' key (and baseline label) holds this")
    ap.add_argument("--no-baselines", action="store_true",
                    help="skip the rerun of the baseline entries and the converged reference (~10 s CPU); "
                         "the baseline cases' scenarios and closed forms are still hashed")
    ap.add_argument("--reference-cache", type=Path, metavar="DIR",
                    help="cache folder of the converged reference ($TETHERLAB_CACHE; default: a fresh temporary folder)")
    ap.add_argument("--no-runs", action="store_true", help="skip the scenario x method runs (only the baselines)")
    ap.add_argument("--baselines-file", type=Path, default=DEFAULT_BASELINES, help="the baselines file (default comparisons/baselines.json)")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("OLD.json", "NEW.json"), help="compare two outputs; exit 1 on a difference")
    args = ap.parse_args(argv)

    if args.compare:
        return compare(*args.compare)
    if not (args.duration >= 0 and math.isfinite(args.duration)):
        ap.error(f"--duration {args.duration}: expected a finite number >= 0")

    baselines = not args.no_baselines
    tmp_cache = None
    if args.reference_cache is not None:
        os.environ["TETHERLAB_CACHE"] = str(args.reference_cache)
    elif baselines:
        tmp_cache = tempfile.mkdtemp(prefix="result_hashes_refcache_")
        os.environ["TETHERLAB_CACHE"] = tmp_cache
    start = time.perf_counter()
    cpu0 = time.process_time()
    log = sys.stdout
    data: dict[str, Any] = {
        "about": "tetherlab result hashes (comparisons/result_hashes.py): sha256 of every array field of each Result, "
                 "RunStats counters, meta without wall times/paths; compare with --compare OLD NEW",
        "format": FORMAT,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": [Path(sys.argv[0]).name] + (argv if argv is not None else sys.argv[1:]),
        "versions": versions(),
        "source": source_fingerprint(),
        "environment": {"NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR"), "cwd": os.getcwd(), "machine": platform.machine(),
                        "TETHERLAB_CACHE": "fresh temporary folder" if tmp_cache else os.environ.get("TETHERLAB_CACHE")},
        "settings": {
            "duration_s": args.duration,
            "overrides": "[simulation] duration = --duration, output_interval = the scenario's dt; prerun kept",
            "options_given": {},
            "options_note": "each run: the method's defaults merged with the scenario's [methods.<name>] table; "
                            "the validated options are each run's 'options'",
            "only": args.only,
            "array_fields": array_fields(),
            "meta_hash_excludes": sorted(VOLATILE_META_KEYS),
        },
    }
    if not args.no_runs:
        data["runs"] = hash_runs(args.duration, args.only, log)
    try:
        data["baseline_inputs"] = hash_baseline_inputs(args.baselines_file, args.only, baselines, log)
        if baselines:
            data["baselines"] = hash_baselines(args.baselines_file, args.only, log)
    finally:
        if tmp_cache is not None:
            shutil.rmtree(tmp_cache, ignore_errors=True)
    data["wall_time_s"] = time.perf_counter() - start
    data["cpu_time_s"] = time.process_time() - cpu0
    # other people edit the tree: say so when a source file changed while this ran
    end_files, start_files = source_fingerprint()["files"], data["source"]["files"]
    data["source_changed_during_run"] = sorted(k for k in set(end_files) | set(start_files)
                                               if end_files.get(k) != start_files.get(k))

    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + "\n")
    os.replace(tmp, args.out)
    runs = data.get("runs", {})
    failed = [k for k, v in runs.items() if v["status"] != "ok"]
    print(f"\n{len(runs)} runs ({len(failed)} failed), {len(data['baseline_inputs'])} baseline cases"
          + (f", {len(data['baselines'])} baseline entries" if "baselines" in data else "")
          + f" in {data['wall_time_s']:.1f} s wall, {data['cpu_time_s']:.1f} s CPU -> {args.out}")
    for k in failed:
        print(f"  FAILED {k}: {runs[k]['error']}")
    if data["source_changed_during_run"]:
        print(f"  WARNING: tetherlab sources changed during the run: {', '.join(data['source_changed_during_run'])}")
    # information only: a stored baseline is a tolerance floor (written by other code), not a bit-identity record
    moved, worst = 0, 0.0
    for k, rec in data.get("baselines", {}).items():
        if rec.get("status") != "ok":
            print(f"  baseline FAILED {k}: {rec.get('error')}")
            continue
        for m in ("tension_error", "shape_error"):
            now, was = rec.get(m), rec["stored"].get(m)
            if now != was and now is not None and was is not None:
                moved += 1
                worst = max(worst, abs(float(now) - float(was)) / max(abs(float(was)), 1e-300))
    if moved:
        print(f"  note: {moved} recomputed baseline metrics differ from the stored values in comparisons/baselines.json "
              f"(largest relative change {worst:.2e}; the regression test allows 10 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
