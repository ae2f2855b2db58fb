"""Fig. 9 of the paper, rerun honestly: the tank test (physics.md §7.2 C, §6.6).

On ``tank_pinned`` and ``tank_clamped``, runs every available method and variant, and
writes, per scenario, the tension (and, for the clamped rig, the resultant |F| its gauges
read) over time at the four observation points 0.30, 0.85, 1.40 and 1.95 m from the free
end beside the closed form, and the relative error per point as the paper computes it (mean
over the final 10 s), in a table laid out like the paper's (point, error of each method).

Usage::

    python comparisons/fig9.py [--methods shooting,lumped] [--out logs/fig9] [--serial]

Outputs: ``logs/fig9/fig9_<scenario>.md|.csv`` and ``fig9_<scenario>_<quantity>.png``;
the tables are printed, with the paper's own errors (20 %, 10 %, 3.5 %, 1.5 %) beside.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tetherlab.compare import fig9
from tetherlab.reference import PAPER_TANK_ERRORS, TANK_OBSERVATION_POINTS

SCENARIOS = Path(__file__).resolve().parent / "scenarios"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--methods", default=None, help="comma-separated methods (default: all available)")
    p.add_argument("--variants", default=None, help="comma-separated variants of the baselines (default: all)")
    p.add_argument("--scenarios", default="tank_pinned,tank_clamped")
    p.add_argument("--out", default="logs/fig9")
    p.add_argument("--serial", action="store_true", help="run the methods one after another in this process")
    args = p.parse_args(argv)
    methods = args.methods.split(",") if args.methods else None
    variants = args.variants.split(",") if args.variants else None
    print("paper's reported errors against the measurements (Fig. 9): "
          + ", ".join(f"point {k + 1} (s = {s:.2f} m): {100 * e:g} %" for k, (s, e) in enumerate(zip(TANK_OBSERVATION_POINTS, PAPER_TANK_ERRORS))))
    ok = False
    for name in args.scenarios.split(","):
        tables, files = fig9(SCENARIOS / f"{name}.toml", methods, variants, args.out, parallel=not args.serial, progress=True)
        for tab in tables:
            print()
            print(tab.markdown())
            ok = ok or any(math.isfinite(v) for e in tab.errors.values() for v in e)
        for key, path in files.items():
            print(f"{key}: {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
