"""MoorDyn beside M2 (lumped) on the fully submerged catenary: speed ratio and tension difference
at the same N and Δt (issue 6, item 3). A benchmark, not a test.

Run (BLAS tuning variables unset for this command only)::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/bench_moordyn.py [--repeats 5]

Writes ``logs/bench/moordyn_<timestamp>.json`` and prints the Markdown table.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json

from tetherlab import bench
from tetherlab.atomic import atomic_write_text, jsonable


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="runs per code and duration (medians)")
    p.add_argument("--segments", default=",".join(str(n) for n in bench.MOORDYN_SEGMENTS))
    p.add_argument("--dt", type=float, default=bench.MOORDYN_DT, help="common RK4 step, s")
    p.add_argument("--duration", type=float, default=bench.FULL_MOORDYN_DURATION, help="simulated time d, s (runs d and 2d)")
    args = p.parse_args()
    section = bench.moordyn_section(segments=[int(n) for n in args.segments.split(",")], dt=args.dt, repeats=args.repeats, duration=args.duration)
    report = {
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": bench.machine_info(),
        "versions": bench.package_versions(),
        "config": {"segments": args.segments, "dt": args.dt, "repeats": args.repeats, "duration": args.duration},
        "targets": {},
        "points": [],
        "orders": [],
        "scaling": {"rows": [], "exponents": {}},
        "moordyn": section,
    }
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = bench.BENCH_LOG_DIR / f"moordyn_{stamp}.json"
    atomic_write_text(out, json.dumps(jsonable(report), indent=1) + "\n")
    print(bench.markdown_report(report))
    print("Stepping only (result.stats.stepping_wall_time for M2, Step calls for MoorDyn), s per simulated s:")
    for r in section["rows"]:
        print(f"  N = {r['segments']}: M2 {r['stepping_lumped_s_per_s']:.4g}, MoorDyn {r['marginal_moordyn_s_per_s']:.4g}, "
              f"M2 / MoorDyn {r['stepping_ratio']:.3f}")
    print(f"written to {out}")
    return 0 if section["status"] == "ok" else 1


if __name__ == "__main__":
    raise SystemExit(main())
