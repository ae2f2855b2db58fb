"""Real-time factors and cost per time step of every method at N = 20, 40, 80 (issue #10, "must show").

Runs ``paper_acceleration`` (each method × variant) at N segments (M4: N + 1 vertices) for
``--duration`` simulated seconds, in this one process, after one warm-up run per method and
variant that compiles (or loads) the numba kernels. The methods are interleaved per N and the
whole round is repeated ``--repeat`` times (the machine is shared: the median of the rounds is
reported, and every ratio comes from the same rounds). Per run: the stepping wall time
(``result.stats.stepping_wall_time``), the real-time factor (simulated time ÷ stepping wall
time), the wall cost per time step of the method's own step, and the CPU time of the whole
solve with its set-up (steadier than the wall time where the machine is shared). Writes a Markdown table to ``--out`` (default
``logs/bench/rtf_table.md``) and prints it, with the load average before and after.

    python comparisons/rtf_table.py [--duration 10] [--segments 20 40 80] [--repeat 3]

Numpy may be slowed by OPENBLAS_CORETYPE on some machines; for benchmarking only, run
``env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/rtf_table.py``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from tetherlab.atomic import atomic_write_text
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers import METHODS, method_spec, run

HERE = Path(__file__).resolve().parent


def _loadavg() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def _resolution(base: Scenario, segments: int, duration: float) -> Scenario:
    return base.override({"simulation": {"segments": int(segments), "duration": float(duration)}})


def _one(sc: Scenario, method: str, variant: str | None) -> tuple[float, float, int]:
    cpu0 = time.process_time()
    res = run(sc, method, variant=variant)
    cpu = time.process_time() - cpu0
    return float(res.stats.stepping_wall_time), cpu, int(res.stats.time_steps)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=HERE / "scenarios" / "paper_acceleration.toml")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--segments", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--out", type=Path, default=Path("logs") / "bench" / "rtf_table.md")
    args = ap.parse_args(argv)
    base = load_scenario(args.scenario)
    pairs = [(m, v) for m in args.methods.split(",") for v in method_spec(m).variants]
    load_before = _loadavg()
    for m, v in pairs:  # warm-up: compile or load the kernels
        run(_resolution(base, min(args.segments), 1.0), m, variant=v)
    rows: dict[tuple[str, str, int], list[tuple[float, float, int]]] = {}
    for _ in range(args.repeat):
        for n in args.segments:
            sc = _resolution(base, n, args.duration)
            for m, v in pairs:
                rows.setdefault((m, v, n), []).append(_one(sc, m, v))
    load_after = _loadavg()
    lines = [
        f"# Real-time factors on {base.name}, {args.duration:g} s simulated (`comparisons/rtf_table.py`)",
        "",
        f"Median of {args.repeat} interleaved rounds in one process; load average {load_before} before, "
        f"{load_after} after. RTF = simulated time ÷ stepping wall time; per step = the method's own "
        "time step (M2's explicit step, M4's MuJoCo step).",
        "",
        "| method | variant | N | steps | stepping wall (s) | RTF | wall per step (µs) | CPU, whole run with set-up (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for (m, v, n), runs in rows.items():
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        steps = runs[0][2]
        lines.append(f"| {m} | {v} | {n} | {steps} | {wall:.3f} | {args.duration / wall:.1f} | "
                     f"{1e6 * wall / steps:.1f} | {cpu:.3f} |")
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, text)
    print(text)  # a script's report (not library code)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
