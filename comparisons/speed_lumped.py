"""Benchmark of M2 (lumped mass): wall time per simulated second on paper_acceleration.

For N = 25, 50, 100 segments (like-for-like, the cable's true EA unless ``--ea`` is given),
the script relaxes the initial state, warms the compiled kernels up, then times the RK4
loop over ``--span`` simulated seconds from t = 0 and reports

* Δt (s) and RK4 steps per simulated second,
* wall time per simulated second (s/s),
* cost per node per RK4 stage (ns) = wall / (steps · 4 stages · nodes), and the same from the
  process's CPU time (less sensitive to other jobs on a loaded machine; best of ``--repeats``).

Usage (numpy may be slowed by OPENBLAS_CORETYPE; unset it for this command only)::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python comparisons/speed_lumped.py [--span 1.0] [--ea 1e7]

Writes the table to stdout and, with ``--out``, as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from tetherlab.scenario import load_scenario
from tetherlab.solvers.lumped.model import LumpedModel
from tetherlab.solvers.lumped.relax import relax

SCENARIO = Path(__file__).resolve().parent / "scenarios" / "paper_acceleration.toml"


def measure(segments: int, span: float, ea: float | None, variant: str, repeats: int = 1) -> dict[str, float]:
    """Time ``span`` simulated seconds of the RK4 loop for one resolution (best of ``repeats``)."""
    sc = load_scenario(SCENARIO)
    opts: dict[str, object] = {"segments": segments}
    if ea is not None:
        opts["EA_numerical"] = ea
    model = LumpedModel.from_scenario(sc, variant, opts)
    relax(model)
    warm = min(0.01, span / 10.0)
    model.advance(warm)  # compile / load the cached kernels outside the timing
    wall = cpu = float("inf")
    steps = 0
    for k in range(max(1, repeats)):
        steps0 = model.steps
        start, cpu0 = time.perf_counter(), time.process_time()
        model.advance(warm + (k + 1) * span)
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - cpu0)
        steps = model.steps - steps0
    nodes = model.n
    return {
        "segments": segments,
        "nodes": nodes,
        "dt_s": model.settings.dt,
        "dt_limit_s": model.settings.dt_limit,
        "EA_N": model.settings.EA,
        "steps_per_simulated_s": steps / span,
        "wall_per_simulated_s": wall / span,
        "ns_per_node_stage": wall / (steps * 4 * nodes) * 1e9,
        "cpu_ns_per_node_stage": cpu / (steps * 4 * nodes) * 1e9,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--span", type=float, default=1.0, help="simulated seconds timed per resolution")
    ap.add_argument("--ea", type=float, default=None, help="EA_numerical, N (default: the cable's EA)")
    ap.add_argument("--variant", default="like-for-like", choices=("like-for-like", "published"))
    ap.add_argument("--segments", type=int, nargs="+", default=[25, 50, 100])
    ap.add_argument("--repeats", type=int, default=3, help="timed spans per resolution (best is kept)")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = ap.parse_args()
    rows = [measure(n, args.span, args.ea, args.variant, args.repeats) for n in args.segments]
    print(f"lumped[{args.variant}] on paper_acceleration, EA = {rows[0]['EA_N']:.4g} N, span {args.span} s")
    print(f"{'N':>5}{'dt (s)':>12}{'steps/s':>12}{'wall/sim s':>13}{'ns/node/stage':>15}{'CPU ns/node/stage':>19}")
    for r in rows:
        print(f"{r['segments']:>5}{r['dt_s']:>12.3e}{r['steps_per_simulated_s']:>12.0f}"
              f"{r['wall_per_simulated_s']:>13.3f}{r['ns_per_node_stage']:>15.1f}{r['cpu_ns_per_node_stage']:>19.1f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
