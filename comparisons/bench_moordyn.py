"""MoorDyn beside M2 (lumped) on the fully submerged catenary: speed ratio and tension difference
at the same N and Δt (issue 6, item 3). A benchmark, not a test.

Run (BLAS tuning variables unset for this command only)::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/bench_moordyn.py [--repeats 5]

Writes ``logs/bench/moordyn_<timestamp>.json`` and prints the Markdown table.

``--alternate`` instead times the stepping alone on a loaded machine: one M2 model and one
MoorDyn system per N (set-up and compilation outside the timing), then spans of ``--span`` s
advanced alternately by each, ``--repeats`` times, in CPU time (``time.process_time``); the
ratio is taken span by span, so both codes see the same load. ``--ei`` gives M2 a bending
stiffness (MoorDyn's lines have none) to time M2 with bending on::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/bench_moordyn.py --alternate [--ei 16.6]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tetherlab import bench
from tetherlab.atomic import atomic_write_text, jsonable


def alternate(segments: list[int], dt_step: float, span: float, repeats: int, ei: float) -> list[dict[str, Any]]:
    """Alternating CPU-time comparison (see the module docstring); one row per N."""
    import moordyn

    from tetherlab.peers import moordyn_peer as mp
    from tetherlab.solvers.lumped.model import LumpedModel
    from tetherlab.solvers.lumped.relax import relax

    base = bench.scenario_by_name(bench.MOORDYN_SCENARIO)
    rows = []
    for n in segments:
        sc = base.override({"simulation": {"segments": n, "duration": 1.0e3}})
        sc_m2 = sc.override({"cable": {"bending_stiffness": ei}}) if ei > 0 else sc
        model = LumpedModel.from_scenario(sc_m2, "like-for-like", {"dt": dt_step})
        relax(model)
        model.advance(model.t + 0.01)  # compiled kernels loaded outside the timing
        folder = Path(tempfile.mkdtemp(prefix="moordyn_alt_"))
        deck = mp.write_deck(sc, folder / "tether.txt", segments=n, dt=dt_step,
                             zeta=model.settings.damping_ratio, ic_time=mp.DEFAULT_IC_TIME)
        lower = np.asarray(sc.motion.vehicle_position(0.0), dtype=float)
        x = np.concatenate([lower, np.asarray(sc.winch.position, dtype=float)])
        still = np.zeros(6)
        m2: list[float] = []
        md: list[float] = []
        with mp._captured_stdout(folder / "console.log"):
            system = moordyn.Create(str(deck))
            moordyn.Init(system, x, still)
            t = 0.0
            for _ in range(max(1, repeats)):
                steps0, c0 = model.steps, time.process_time()
                model.advance(model.t + span)
                m2.append((time.process_time() - c0) / (model.steps - steps0))
                c0 = time.process_time()
                moordyn.Step(system, x, still, t, span)
                t += span
                md.append((time.process_time() - c0) / round(span / dt_step))
            moordyn.Close(system)
        ratios = [a / b for a, b in zip(m2, md)]
        rows.append({
            "segments": n, "bending": bool(model.settings.bending), "m2_us_per_step": 1e6 * statistics.median(m2),
            "moordyn_us_per_step": 1e6 * statistics.median(md), "ratio_median": statistics.median(ratios),
            "ratio_min": min(ratios), "ratio_max": max(ratios),
            "m2_ns_per_node_stage": 1e9 * statistics.median(m2) / (4 * (n + 1)),
        })
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="runs per code and duration (medians)")
    p.add_argument("--segments", default=",".join(str(n) for n in bench.MOORDYN_SEGMENTS))
    p.add_argument("--dt", type=float, default=bench.MOORDYN_DT, help="common RK4 step, s")
    p.add_argument("--duration", type=float, default=bench.FULL_MOORDYN_DURATION, help="simulated time d, s (runs d and 2d)")
    p.add_argument("--alternate", action="store_true", help="alternating CPU-time spans in one process (stepping only)")
    p.add_argument("--span", type=float, default=0.25, help="--alternate: simulated s per timed span")
    p.add_argument("--ei", type=float, default=0.0, help="--alternate: M2's bending stiffness, N m^2 (0: flexible)")
    args = p.parse_args()
    if args.alternate:
        rows = alternate([int(n) for n in args.segments.split(",")], args.dt, args.span, args.repeats, args.ei)
        print(f"load average {os.getloadavg()[0]:.2f}; dt {args.dt:g} s; span {args.span:g} s x {args.repeats}; "
              f"EI {args.ei:g}")
        print("| N | M2 us/step | MoorDyn us/step | M2/MoorDyn (median, min-max) | M2 ns/node/stage | bending |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['segments']} | {r['m2_us_per_step']:.2f} | {r['moordyn_us_per_step']:.2f} "
                  f"| {r['ratio_median']:.3f} ({r['ratio_min']:.3f}-{r['ratio_max']:.3f}) "
                  f"| {r['m2_ns_per_node_stage']:.1f} | {r['bending']} |")
        return 0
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
