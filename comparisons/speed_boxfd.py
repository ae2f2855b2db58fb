"""Speed of M3 (box scheme): wall time per simulated second on paper_acceleration.

Runs both variants for N = 25, 50, 100 segments (Δt from the scenario, 0.1 s) after one
warm-up run that compiles the numba kernels, and writes a table to
``logs/bench/speed_boxfd.txt`` (and stdout).

Usage::

    python comparisons/speed_boxfd.py [--duration 50] [--segments 25 50 100] [--repeat 1]

Numpy may be slowed by OPENBLAS_CORETYPE on some machines; for benchmarking only, run e.g.
``env -u OPENBLAS_CORETYPE OPENBLAS_L2_SIZE=... python comparisons/speed_boxfd.py``.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

from tetherlab.scenario import load_scenario
from tetherlab.solvers import boxfd

HERE = Path(__file__).resolve().parent


def bench(duration: float, segments: list[int], repeat: int) -> list[dict[str, float | int | str]]:
    """Time both variants on paper_acceleration; one row per (variant, N)."""
    base = load_scenario(HERE / "scenarios" / "paper_acceleration.toml")
    warm = base.override({"simulation": {"duration": 0.5, "segments": 10}})
    variants = boxfd.METHOD.variants
    for variant in variants:
        boxfd.solve(warm, variant=variant)
    rows = []
    for variant in variants:
        for n in segments:
            sc = base.override({"simulation": {"duration": duration, "segments": n}})
            best = float("inf")
            res = None
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = boxfd.solve(sc, variant=variant)
                best = min(best, time.perf_counter() - t0)
            assert res is not None and res.stats is not None
            stats = res.stats
            rows.append({
                "variant": variant,
                "N": n,
                "N_final": res.meta["segments_final"],
                "wall_s": best,
                "wall_per_sim_s": best / duration,
                "setup_s": stats.setup_wall_time,
                "steps": stats.time_steps,
                "newton_mean": stats.nonlinear_iterations / max(1, stats.time_steps),
                "residuals_per_step": stats.function_evaluations / max(1, stats.time_steps),
                "ms_per_newton_iteration": 1e3 * stats.stepping_wall_time / max(1, stats.nonlinear_iterations),
            })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--segments", type=int, nargs="+", default=[25, 50, 100])
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    rows = bench(args.duration, args.segments, args.repeat)
    lines = [
        f"boxfd speed on paper_acceleration, {args.duration:g} s simulated, dt = 0.1 s "
        f"({platform.processor() or platform.machine()}, python {platform.python_version()})",
        f"{'variant':<15}{'N':>5}{'N_end':>7}{'wall s':>10}{'setup s':>9}{'wall/sim s':>12}{'steps':>7}"
        f"{'Newton/step':>13}{'R evals/step':>14}{'ms/iter':>9}",
    ]
    for r in rows:
        lines.append(
            f"{r['variant']:<15}{r['N']:>5}{r['N_final']:>7}{r['wall_s']:>10.3f}{r['setup_s']:>9.3f}"
            f"{r['wall_per_sim_s']:>12.4f}{r['steps']:>7}{r['newton_mean']:>13.2f}{r['residuals_per_step']:>14.1f}"
            f"{r['ms_per_newton_iteration']:>9.3f}"
        )
    text = "\n".join(lines)
    print(text)
    out = HERE.parent / "logs" / "bench" / "speed_boxfd.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")


if __name__ == "__main__":
    main()
