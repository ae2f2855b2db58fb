"""Speed of M3 (box scheme): real-time factor and cost per time step against N.

Runs paper_acceleration (both variants) and flexible_tether (issue #10 target 7's scaling
scenario, like-for-like) for N = 20, 40, 80, 160 segments at the scenario's Δt (0.1 s), after
one warm-up run per variant that compiles (or loads) the numba kernels. For each run it gives
the stepping wall time (``result.stats``), the CPU time of the whole solve (less sensitive to
other jobs on a shared machine than the wall time), the real-time factor (simulated time ÷
stepping wall time), the cost per time step, the Newton iterations and Jacobians per step,
and per scenario and variant the fitted exponent p of cost per step ∝ N^p (least squares on
log–log; issue #10 target 7 asks p ≤ 1.1). The table goes to ``logs/bench/speed_boxfd.txt``
(and stdout), with the load average before and after.

Usage::

    python comparisons/speed_boxfd.py [--duration 50] [--segments 20 40 80 160] [--repeat 1]
        [--scenarios paper_acceleration flexible_tether] [--json out.json]

Numpy may be slowed by OPENBLAS_CORETYPE on some machines; for benchmarking only, run e.g.
``env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/speed_boxfd.py``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from tetherlab.scenario import load_scenario
from tetherlab.solvers.boxfd import method as boxfd

HERE = Path(__file__).resolve().parent
#: (scenario, variants) timed by default
DEFAULT_SCENARIOS = ("paper_acceleration", "flexible_tether")


def _loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ")[0]
    except OSError:  # pragma: no cover - not Linux
        return "?"


def bench(duration: float, segments: list[int], repeat: int, scenarios: list[str]) -> list[dict[str, float | int | str]]:
    """Time M3 on each scenario, variant and N; one row per (scenario, variant, N)."""
    rows = []
    for name in scenarios:
        base = load_scenario(HERE / "scenarios" / f"{name}.toml")
        variants = boxfd.METHOD.variants if name == "paper_acceleration" else boxfd.METHOD.variants[:1]
        for variant in variants:
            boxfd.solve(base.override({"simulation": {"duration": 0.5, "segments": 10}}), variant=variant)  # warm-up
            for n in segments:
                sc = base.override({"simulation": {"duration": duration, "segments": n}})
                best, best_cpu, res = float("inf"), float("inf"), None
                for _ in range(repeat):
                    c0 = time.process_time()
                    r = boxfd.solve(sc, variant=variant)
                    cpu = time.process_time() - c0
                    assert r.stats is not None
                    if r.stats.stepping_wall_time < best:
                        best, res = r.stats.stepping_wall_time, r
                    best_cpu = min(best_cpu, cpu)
                assert res is not None and res.stats is not None
                st = res.stats
                steps = max(1, st.time_steps)
                rows.append({
                    "scenario": name,
                    "variant": variant,
                    "N": n,
                    "N_final": res.meta["segments_final"],
                    "stepping_wall_s": best,
                    "solve_cpu_s": best_cpu,
                    "setup_s": st.setup_wall_time,
                    "real_time_factor": duration / best,
                    "real_time_factor_cpu": duration / best_cpu,
                    "per_step_us": 1e6 * best / steps,
                    "per_step_cpu_us": 1e6 * best_cpu / steps,
                    "steps": st.time_steps,
                    "newton_per_step": st.nonlinear_iterations / steps,
                    "jacobians_per_step": res.meta["jacobian_evaluations"] / steps,
                    "loadavg": _loadavg(),
                })
    return rows


def exponents(rows: list[dict[str, float | int | str]]) -> dict[str, tuple[float, float]]:
    """Fitted p in cost per step ∝ N^p, (wall, CPU), per scenario[variant]."""
    out = {}
    for key in dict.fromkeys((r["scenario"], r["variant"]) for r in rows):
        sel = [r for r in rows if (r["scenario"], r["variant"]) == key]
        if len(sel) < 2:
            continue
        n = np.log([float(r["N"]) for r in sel])
        pw = float(np.polyfit(n, np.log([float(r["per_step_us"]) for r in sel]), 1)[0])
        pc = float(np.polyfit(n, np.log([float(r["per_step_cpu_us"]) for r in sel]), 1)[0])
        out[f"{key[0]}[{key[1]}]"] = (pw, pc)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--segments", type=int, nargs="+", default=[20, 40, 80, 160])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS))
    ap.add_argument("--json", type=Path, default=None, help="also write the rows and exponents as JSON here")
    args = ap.parse_args()
    load0 = _loadavg()
    rows = bench(args.duration, args.segments, args.repeat, args.scenarios)
    exps = exponents(rows)
    lines = [
        f"boxfd speed, {args.duration:g} s simulated, scenario dt ({platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}); load average {load0} before, {_loadavg()} after",
        f"{'scenario[variant]':<36}{'N':>5}{'N_end':>6}{'step wall s':>12}{'cpu s':>7}{'RTF':>7}{'RTF cpu':>8}"
        f"{'us/step':>9}{'cpu us/step':>12}{'Newton/step':>12}{'Jac/step':>9}{'load':>6}",
    ]
    for r in rows:
        lines.append(
            f"{r['scenario'] + '[' + str(r['variant']) + ']':<36}{r['N']:>5}{r['N_final']:>6}{r['stepping_wall_s']:>12.3f}"
            f"{r['solve_cpu_s']:>7.2f}{r['real_time_factor']:>7.1f}{r['real_time_factor_cpu']:>8.1f}{r['per_step_us']:>9.0f}"
            f"{r['per_step_cpu_us']:>12.0f}{r['newton_per_step']:>12.2f}{r['jacobians_per_step']:>9.2f}{r['loadavg']:>6}"
        )
    lines.append("fitted exponent p of the cost per step ∝ N^p (wall, CPU):")
    for k, (pw, pc) in exps.items():
        lines.append(f"  {k:<36} {pw:.2f}, {pc:.2f}")
    text = "\n".join(lines)
    print(text)
    out = Path.cwd() / "logs" / "bench" / "speed_boxfd.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "exponents": exps}, indent=1))


if __name__ == "__main__":
    main()
