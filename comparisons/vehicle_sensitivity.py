"""Paper case A with a free-depth ROV: the rise and the tension growth against the paper, and
their sensitivity to the assumed buoyancy and drag (issue #12, item 6).

For each variant of the assumed vehicle (comparisons/vehicle.md, DA-V) the body starts at rest
in equilibrium: a buoyancy B other than the DA-9 static pull moves the start depth to the z0
where the static tether's vertical pull on the body equals −B (found with the shared statics),
so the manoeuvre is not mixed with a settling. Every variant runs
``comparisons/scenarios/paper_acceleration_free_depth.toml`` with one method (M1 by default)
and reports, at the end of the run, the rise z(end) − z(0) and the growth of the end tensions
T(0) (vehicle) and T(ℓ) (winch) from t = 0, beside the paper's +1 m / +45 N / +55 N.

    python comparisons/vehicle_sensitivity.py --out logs/vehicle_sensitivity [--method shooting]

Writes ``<out>/vehicle_sensitivity.md`` (the table) and ``<out>/vehicle_sensitivity.csv``.
"""

from __future__ import annotations

import argparse
import copy
import csv
import logging
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from tetherlab.atomic import atomic_write_text
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers import run
from tetherlab.statics import static_state

HERE = Path(__file__).resolve().parent
FREE_DEPTH = HERE / "scenarios" / "paper_acceleration_free_depth.toml"
#: the paper's reported changes for case A (physics.md §7.2 A): rise (m), ΔT(0), ΔT(ℓ) (N)
PAPER = {"rise": 1.0, "dT_vehicle": 45.0, "dT_winch": 55.0}

log = logging.getLogger("vehicle_sensitivity")


def _with(base: Scenario, *, buoyancy: float | None = None, drag_scale: float = 1.0, z0: float | None = None) -> Scenario:
    data = copy.deepcopy(base.raw)
    low = data["lower_end"]
    if buoyancy is not None:
        low["net_buoyancy"] = float(buoyancy)
        low.pop("displaced_volume", None)
    if drag_scale != 1.0:
        low["drag_coefficients"] = [float(c) * drag_scale for c in low["drag_coefficients"]]
    if z0 is not None:
        low["position"] = [float(low["position"][0]), float(low["position"][1]), float(z0)]
    return Scenario.from_dict(data, base.source)


def equilibrium_depth(base: Scenario, buoyancy: float, span: float = 0.3) -> float:
    """Start depth z0 (m) at which the static tether pulls the body down by exactly ``buoyancy`` (N)."""
    z_ref = float(base.raw["lower_end"]["position"][2])

    def residual(z: float) -> float:
        sc = _with(base, buoyancy=buoyancy, z0=z)
        return float(static_state(sc).force[0][2]) + buoyancy

    return float(brentq(residual, z_ref - span, z_ref + span, xtol=1e-5))


def measure(sc: Scenario, method: str) -> dict[str, float]:
    """Run one case and return its rise (m), tension growths (N), largest thrust (N) and wall time (s)."""
    start = time.perf_counter()
    res = run(sc, method)
    wall = time.perf_counter() - start
    z = res.vehicle_position[:, 2]
    return {
        "z0": float(z[0]),
        "rise": float(z[-1] - z[0]),
        "rise_max": float(np.max(z) - z[0]),
        "dT_vehicle": float(res.tension[-1, 0] - res.tension[0, 0]),
        "dT_winch": float(res.tension[-1, -1] - res.tension[0, -1]),
        "T_vehicle_end": float(res.tension[-1, 0]),
        "T_winch_end": float(res.tension[-1, -1]),
        "thrust_max": float(np.nanmax(np.linalg.norm(res.thrust, axis=1))),
        "wall": wall,
    }


def cases(base: Scenario) -> list[tuple[str, float, float]]:
    """(label, net buoyancy N, drag scale) of the sweep: DA-V, buoyancy ± 5 N, drag × 0.5 and × 2."""
    b0 = float(base.lower_end.body.net_buoyancy(base.environment.water_density, base.environment.gravity))
    return [
        ("DA-V (assumed)", b0, 1.0),
        ("buoyancy − 5 N", b0 - 5.0, 1.0),
        ("buoyancy + 5 N", b0 + 5.0, 1.0),
        ("drag × 0.5", b0, 0.5),
        ("drag × 2", b0, 2.0),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("logs/vehicle_sensitivity"))
    ap.add_argument("--method", default="shooting")
    ap.add_argument("--scenario", type=Path, default=FREE_DEPTH)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    base = load_scenario(args.scenario)
    rows = []
    for label, buoyancy, drag in cases(base):
        z0 = equilibrium_depth(base, buoyancy)
        sc = _with(base, buoyancy=buoyancy, drag_scale=drag, z0=z0)
        m = measure(sc, args.method)
        rows.append({"case": label, "net_buoyancy": buoyancy, "drag_scale": drag, **m})
        log.info("%-16s B = %7.3f N  drag × %.1f  z0 = %8.4f m  rise = %+.3f m  ΔT(0) = %+7.1f N  ΔT(ℓ) = %+7.1f N  "
                 "(%.1f s)", label, buoyancy, drag, z0, m["rise"], m["dT_vehicle"], m["dT_winch"], m["wall"])
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# Paper case A, free depth: the paper against {args.method} (`comparisons/vehicle_sensitivity.py`)",
        "",
        f"End of the run (t = {base.simulation.duration:g} s); changes from t = 0. The body starts at rest in",
        "equilibrium at z0 (a buoyancy other than DA-V's moves the start depth).",
        "",
        "| case | B (N) | drag | z0 (m) | rise (m) | largest rise (m) | ΔT(0) (N) | ΔT(ℓ) (N) | T(0), T(ℓ) at end (N) | largest thrust (N) |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| **paper** | | | | **+{PAPER['rise']:g}** | | **+{PAPER['dT_vehicle']:g}** | **+{PAPER['dT_winch']:g}** | | |",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['net_buoyancy']:.3f} | × {r['drag_scale']:g} | {r['z0']:.3f} | {r['rise']:+.3f} | "
            f"{r['rise_max']:+.3f} | {r['dT_vehicle']:+.1f} | {r['dT_winch']:+.1f} | {r['T_vehicle_end']:.1f}, "
            f"{r['T_winch_end']:.1f} | {r['thrust_max']:.1f} |")
    atomic_write_text(args.out / "vehicle_sensitivity.md", "\n".join(lines) + "\n")
    keys = list(rows[0])
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(args.out / "vehicle_sensitivity.csv", buf.getvalue())
    log.info("wrote %s", args.out / "vehicle_sensitivity.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
