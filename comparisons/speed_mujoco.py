"""Speed of the MuJoCo scene (M4) on paper_acceleration: full step against bare mj_step, scaling, cold start.

Usage::

    python comparisons/speed_mujoco.py [--vertices 20 40 80 160] [--duration 10] [--dt 0.005]
                                       [--chunk 100] [--repeats 1] [--cold] [--m1]
                                       [--dts 0.002 0.005 0.01 0.02] [--out logs/speed_mujoco.json]

For each vertex count the scene is stepped along the scenario exactly as
:func:`tetherlab.solvers.mujoco.method.solve` steps it (pay-out, target, loads with the compiled
callback, rest lengths, strain guard, measuring and recording at the output times), in chunks
of ``--chunk`` steps;
after every chunk the same compiled model is stepped ``--chunk`` times by a bare ``mj_step``
(no load callback, no bookkeeping) from a copy of the current state. The two are interleaved
so that the machine's load drifts equally over both, and the report is their ratio
(``full / bare``, issue #10 target 4: ≤ 1.5) with ``/proc/loadavg`` beside it, in CPU time of
the stepping thread (robust when other jobs share the cores) and in wall time. The real-time
factor is simulated time / full stepping time (settling excluded). ``--repeats R`` runs the
whole measurement R times per vertex count (a new scene each time) and reports the median
ratio with its range (the rows of every repeat are in the JSON).

The scaling exponent (target 7) is the least-squares slope of log(full per-step cost) against
log(mean vertex count) over the vertex counts given. ``--cold`` times a 1-s run in two fresh
processes sharing a new, empty ``NUMBA_CACHE_DIR`` (the first compiles, the second loads the
cache): target 2 asks for cold − warm ≤ 10 s. ``--m1`` also runs M1 once and reports, for each
MuJoCo Δt in ``--dts``, the largest relative difference of the two end tensions over the run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from tetherlab.result import ResultRecorder
from tetherlab.scenario import Scenario, load_scenario
from tetherlab.solvers import SolverError, run
from tetherlab.solvers.mujoco.method import TetherScene, _check_step, _settle, passive_callback, record_scene
from tetherlab.solvers.mujoco.ccallback import compiled_loads

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "scenarios" / "paper_acceleration.toml"
CROSS_CHECK_TOL = 0.05

log = logging.getLogger("speed_mujoco")


def loadavg() -> str:
    """The 1-, 5- and 15-minute load averages of the machine (the timings are only ratios within one run)."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:  # pragma: no cover
        return "n/a"


def _bare(model: mujoco.MjModel, data: mujoco.MjData, steps: int) -> tuple[float, float]:
    """CPU and wall time of ``steps`` bare mj_step calls on a copy of ``data``, s."""
    d2 = mujoco.MjData(model)
    mujoco.mj_copyData(d2, model, data)
    with passive_callback(None):
        c, w = time.thread_time(), time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, d2)
        return time.thread_time() - c, time.perf_counter() - w


def full_vs_bare(sc: Scenario, options: dict[str, Any], chunk: int) -> dict[str, Any]:
    """Step like ``solve`` does, interleaved with bare mj_step chunks on the same model; the timings.

    Returns
    -------
    dict
        ``full_s``, ``bare_s`` (CPU times of this thread, s: robust on a shared machine),
        ``full_wall_s``, ``bare_wall_s``, ``steps``, ``ratio`` = full / bare (CPU) and
        ``wall_ratio``, ``real_time_factor`` (simulated / CPU time) and ``wall_real_time_factor``,
        ``mean_vertices``, ``rebuilds``, ``loadavg``.
    """
    scene = TetherScene(sc, options)
    dt = scene.dt
    t0 = sc.t_start
    n_steps = math.ceil((sc.simulation.duration - t0) / dt - 1e-9)
    out_times = sc.output_times()
    rec = ResultRecorder(sc.sigma())
    motion = sc.motion
    t_step = np.array([t0 + k * dt for k in range(n_steps + 1)])
    t_meas = t_step + dt
    ell, rate = motion.length(t_step), motion.length_rate(t_step)
    ell_m, rate_m = motion.length(t_meas), motion.length_rate(t_meas)
    full = bare = full_wall = bare_wall = 0.0
    vertices = []
    with passive_callback(scene.callback), contextlib.ExitStack() as stack:
        _settle(scene, t0)
        stack.enter_context(compiled_loads(scene))   # as solve's march (bare steps: no callback at all)
        scene.forward(float(t_meas[0]), length=float(ell_m[0]), length_rate=float(rate_m[0]))
        k_out = 0
        k = 1
        while k <= n_steps:
            stop = min(n_steps, k + chunk - 1)
            c, w = time.thread_time(), time.perf_counter()
            for j in range(k, stop + 1):
                t = float(t_step[j])
                scene.step(t, length=float(ell[j]), length_rate=float(rate[j]))
                _check_step(scene, t, j)
                while k_out < out_times.size and out_times[k_out] <= t + 0.5 * dt:
                    scene.forward(float(t_meas[j]), length=float(ell_m[j]), length_rate=float(rate_m[j]))
                    scene.path_error()
                    record_scene(rec, scene, float(out_times[k_out]))
                    k_out += 1
            full += time.thread_time() - c
            full_wall += time.perf_counter() - w
            bc, bw = _bare(scene.model, scene.data, stop - k + 1)
            bare += bc
            bare_wall += bw
            vertices.append(scene.layout.n_vertices)
            k = stop + 1
    return {"full_s": full, "bare_s": bare, "full_wall_s": full_wall, "bare_wall_s": bare_wall, "steps": n_steps,
            "ratio": full / max(bare, 1e-12), "wall_ratio": full_wall / max(bare_wall, 1e-12),
            "real_time_factor": (sc.simulation.duration - t0) / max(full, 1e-12),
            "wall_real_time_factor": (sc.simulation.duration - t0) / max(full_wall, 1e-12),
            "mean_vertices": float(np.mean(vertices)), "rebuilds": scene.rebuilds, "loadavg": loadavg()}


def cold_start(duration: float = 1.0) -> dict[str, Any]:
    """Wall and CPU times of a short run in a process with an empty numba cache, then with it filled, s."""
    code = ("import time; t = time.perf_counter(); "
            "from tetherlab.scenario import load_scenario; from tetherlab.solvers import run; "
            f"sc = load_scenario({str(SCENARIO)!r}).override({{'simulation': {{'duration': {duration}}}}}); "
            "run(sc, 'mujoco', options={'vertices': 21}); print(time.perf_counter() - t)")
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            w = time.perf_counter()
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            out[label + "_process_s"] = time.perf_counter() - w
            out[label + "_process_cpu_s"] = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
            out[label + "_run_s"] = float(res.stdout.strip().splitlines()[-1])
            out[label + "_loadavg"] = loadavg()
    out["cold_minus_warm_s"] = out["cold_process_s"] - out["warm_process_s"]
    out["cold_minus_warm_cpu_s"] = out["cold_process_cpu_s"] - out["warm_process_cpu_s"]
    return out


def m1_cross_check(sc: Scenario, dts: list[float]) -> list[dict[str, Any]]:
    """Largest relative end-tension difference M4 − M1 over the run, per MuJoCo Δt."""
    m1 = run(sc, "shooting")
    checks: list[dict[str, Any]] = []
    for dt in dts:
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
    return checks


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vertices", type=int, nargs="+", default=[20, 40, 80, 160])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--m1", action="store_true")
    ap.add_argument("--dts", type=float, nargs="+", default=[0.002, 0.005, 0.01, 0.02])
    ap.add_argument("--out", default="logs/speed_mujoco.json")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    sc = load_scenario(SCENARIO).override({"simulation": {"duration": args.duration}})
    # warm the compiled kernels (and MuJoCo) before timing anything
    run(sc.override({"simulation": {"duration": 1.0}}), "mujoco", options={"vertices": 11, "settle": 0.1})
    rows = []
    for n in args.vertices:
        reps = []
        for _ in range(max(args.repeats, 1)):
            r = {"vertices": n, **full_vs_bare(sc, {"vertices": n, "dt": args.dt, "max_strain": 1.0}, args.chunk)}
            r["full_us_per_step"] = 1e6 * r["full_s"] / r["steps"]
            r["bare_us_per_step"] = 1e6 * r["bare_s"] / r["steps"]
            reps.append(r)
        row = dict(sorted(reps, key=lambda r: r["ratio"])[len(reps) // 2])   # the median repeat
        row["ratio_range"] = [min(r["ratio"] for r in reps), max(r["ratio"] for r in reps)]
        row["repeats"] = reps
        rows.append(row)
        log.info("N=%3d (mean %5.1f)  CPU: full %6.0f us/step  bare %6.0f us/step  full/bare %.2f [%.2f-%.2f] "
                 "RTF %6.2f | wall: full/bare %.2f  RTF %6.2f | rebuilds %d  load %s", n, row["mean_vertices"],
                 row["full_us_per_step"], row["bare_us_per_step"], row["ratio"], *row["ratio_range"],
                 row["real_time_factor"], row["wall_ratio"], row["wall_real_time_factor"], row["rebuilds"],
                 row["loadavg"])
    out: dict[str, Any] = {"scenario": str(SCENARIO), "duration": args.duration, "dt": args.dt, "speed": rows}
    if len(rows) >= 2:
        x = np.log([r["mean_vertices"] for r in rows])
        for key in ("full_us_per_step", "bare_us_per_step"):
            out[key.replace("_us_per_step", "_exponent")] = float(np.polyfit(x, np.log([r[key] for r in rows]), 1)[0])
        log.info("per-step cost ~ N^%.2f (full), N^%.2f (bare mj_step)", out["full_exponent"], out["bare_exponent"])
    if args.cold:
        out["cold_start"] = cold_start()
        c = out["cold_start"]
        log.info("cold process %.1f s (load %s), warm %.1f s (load %s): cold - warm = %.1f s wall, %.1f s CPU",
                 c["cold_process_s"], c["cold_loadavg"], c["warm_process_s"], c["warm_loadavg"],
                 c["cold_minus_warm_s"], c["cold_minus_warm_cpu_s"])
    if args.m1:
        out["m1_cross_check"] = m1_cross_check(load_scenario(SCENARIO).override(
            {"simulation": {"duration": args.duration}}), args.dts)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(out, indent=2))
    os.replace(tmp, path)
    log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
