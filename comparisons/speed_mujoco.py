"""Speed of the MuJoCo scene (M4) on paper_acceleration: steps/s, real-time factor, load-callback share.

Usage::

    python comparisons/speed_mujoco.py [--vertices 20 40 80] [--duration 50] [--dt 0.005]
                                       [--m1] [--dts 0.002 0.005 0.01 0.02] [--out logs/speed_mujoco.json]

``--dt`` and ``--dts`` are the method option ``dt``, the largest MuJoCo step: the scenario's
dt (0.1 s) is split into equal substeps no longer than it, and the step actually used is reported
(``result.stats.dt``). ``--m1`` also runs M1 (tetherlab.solvers.shooting) once and reports,
for each MuJoCo Δt in ``--dts``, the largest relative difference of the two end tensions over
the whole run (the cross-check holds where it is below 5 %). Timings come from the Result's
run statistics (wall time of the stepping loop only; statics and settling excluded) and the
method's meta data (callback share). The strain and path guards are relaxed
(``max_strain`` = 1) so that a slow run is reported rather than aborted.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

import numpy as np

from tetherlab.scenario import load_scenario
from tetherlab.solvers import SolverError, run

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "scenarios" / "paper_acceleration.toml"
CROSS_CHECK_TOL = 0.05

log = logging.getLogger("speed_mujoco")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vertices", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--m1", action="store_true")
    ap.add_argument("--dts", type=float, nargs="+", default=[0.002, 0.005, 0.01, 0.02])
    ap.add_argument("--out", default="logs/speed_mujoco.json")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    sc = load_scenario(SCENARIO).override({"simulation": {"duration": args.duration}})
    rows = []
    for n in args.vertices:
        r = run(sc, "mujoco", options={"vertices": n, "dt": args.dt, "max_strain": 1.0})
        m, st = r.meta, r.stats
        row = {k: m[k] for k in ("vertices", "steps_per_second", "real_time_factor",
                                 "callback_share", "callback_us_per_call", "max_edge_strain")}
        row.update(dt=st.dt, steps=st.time_steps, rebuilds=st.rebuilds, stepping_wall_time=st.stepping_wall_time)
        rows.append(row)
        log.info("N=%3d  %7.0f steps/s  RTF %6.2f  callback %4.1f %% (%4.0f us/call)  rebuilds %d  max strain %.1e",
                 row["vertices"], row["steps_per_second"], row["real_time_factor"], 100 * row["callback_share"],
                 row["callback_us_per_call"], row["rebuilds"], row["max_edge_strain"])
    out: dict = {"scenario": str(SCENARIO), "duration": args.duration, "dt": args.dt, "speed": rows}
    if args.m1:
        m1 = run(sc, "shooting")
        checks = []
        for dt in args.dts:
            try:
                r = run(sc, "mujoco", options={"dt": dt, "max_strain": 1.0, "max_path_error": 1.0})
            except SolverError as exc:
                checks.append({"dt": dt, "error": str(exc)})
                continue
            errs = []
            for k in (0, -1):
                a = np.interp(m1.time, r.time, r.tension[:, k])
                errs.append(float(np.max(np.abs(a / m1.tension[:, k] - 1.0))))
            checks.append({"dt": r.stats.dt, "vehicle_rel_err": errs[0], "winch_rel_err": errs[1],
                           "holds": max(errs) < CROSS_CHECK_TOL})
            log.info("dt=%.4f  max |ΔT|/T vehicle %.3f  winch %.3f  %s", dt, errs[0], errs[1],
                     "holds" if max(errs) < CROSS_CHECK_TOL else "fails")
        out["m1_cross_check"] = checks
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(out, indent=2))
    os.replace(tmp, path)
    log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
