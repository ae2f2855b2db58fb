"""Command line: ``tetherlab run | info | compare | bench | view | render``.

Every command is a thin wrapper over library functions that tests and ``comparisons/``
scripts call directly.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tetherlab.scenario import ScenarioError, load_scenario

log = logging.getLogger("tetherlab")


def _summary(result: Any) -> str:
    """One table of end loads at the first and last output time."""
    lines = [f"method {result.method} on {result.meta.get('scenario')}: wall time {result.meta.get('wall_time_s', float('nan')):.2f} s"]
    lines.append(f"{'quantity':<28}{'t = %.3g s' % result.time[0]:>16}{'t = %.3g s' % result.time[-1]:>16}")
    for name, unit in (("tension", "N"), ("shear_normal", "N"), ("shear_binormal", "N"),
                       ("moment_torsion", "N·m"), ("moment_normal", "N·m"), ("moment_binormal", "N·m")):
        for end, idx in (("lower", 0), ("upper", -1)):
            a, b = getattr(result, name)[0, idx], getattr(result, name)[-1, idx]
            lines.append(f"{name + ' ' + end + ' (' + unit + ')':<28}{a:>16.4f}{b:>16.4f}")
    lines.append(f"{'deployed length (m)':<28}{result.length[0]:>16.4f}{result.length[-1]:>16.4f}")
    lines.append(f"{'wet length (m)':<28}{result.wet_length[0]:>16.4f}{result.wet_length[-1]:>16.4f}")
    ea0, ea1 = (math.degrees(x) if np.isfinite(x) else float("nan") for x in (result.entry_angle[0], result.entry_angle[-1]))
    lines.append(f"{'entry angle (deg)':<28}{ea0:>16.3f}{ea1:>16.3f}")
    if result.not_modelled:
        lines.append(f"not modelled (NaN): {', '.join(result.not_modelled)}")
    return "\n".join(lines)


def cmd_run(args: argparse.Namespace) -> int:
    from tetherlab.solvers import SolverError, run

    scenario = load_scenario(args.scenario)
    options = json.loads(args.options) if args.options else None
    try:
        result = run(scenario, args.method, variant=args.variant, options=options, progress=not args.quiet)
    except SolverError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    out = Path(args.out) if args.out else Path("logs") / scenario.name / f"{result.method.replace('[', '_').replace(']', '')}.npz"
    path = result.save(out)
    print(_summary(result))
    print(f"result written to {path}")
    if args.rrd:
        from tetherlab.rerun_log import write_recording

        rrd = write_recording([result], scenario, args.rrd)
        print(f"rerun recording written to {rrd}")
    if args.figures:
        from tetherlab.figures import paper_figures

        for fig in paper_figures(result, path.parent):
            print(f"figure written to {fig}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from tetherlab.statics import static_state

    scenario = load_scenario(args.scenario)
    env = scenario.environment
    print(f"scenario {scenario.name} ({scenario.source})")
    if scenario.description:
        print(f"  {scenario.description}")
    print("derived cable properties:")
    for k, v in scenario.cable.derived(env.water_density, env.air_density, env.gravity).items():
        print(f"  {k:<34}{v:>14.6g}")
    st = static_state(scenario)
    L = st.loads()
    print(f"initial static state at t = {scenario.t_start + 0.0:g} s ({st.info.get('method')}):")
    print(f"  {'':<26}{'lower end':>14}{'upper end':>14}")
    for name, unit in (("tension", "N"), ("shear_normal", "N"), ("moment_binormal", "N·m")):
        print(f"  {name + ' (' + unit + ')':<26}{L[name][0]:>14.4f}{L[name][-1]:>14.4f}")
    phi = np.degrees(np.arcsin(np.clip(st.tangent[[0, -1], 2], -1, 1)))
    print(f"  {'elevation (deg)':<26}{phi[0]:>14.4f}{phi[1]:>14.4f}")
    ea = f"{math.degrees(st.entry_angle):.4f} deg" if np.isfinite(st.entry_angle) else "none (no waterline crossing)"
    print(f"  wet length {st.wet_length:.4f} m, dry length {st.length - st.wet_length:.4f} m, entry angle {ea}")
    return 0


def _delegate(module: str, func: str, args: argparse.Namespace) -> int:
    import importlib

    mod = importlib.import_module(module)
    return int(getattr(mod, func)(args))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tetherlab", description="ROV tether testbed: four methods side by side")
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run one method on a scenario and write its Result")
    r.add_argument("scenario", help="scenario TOML file")
    r.add_argument("--method", default="shooting", help="shooting | lumped | boxfd | mujoco")
    r.add_argument("--variant", default=None, help="method variant (e.g. published | like-for-like)")
    r.add_argument("--options", default=None, help="method options as JSON, e.g. '{\"EA_numerical\": 1e7}'")
    r.add_argument("--out", default=None, help="Result path (.npz); default logs/<scenario>/<method>.npz")
    r.add_argument("--rrd", default=None, help="also write a rerun recording to this path")
    r.add_argument("--figures", action="store_true", help="also write the paper-style figures beside the Result")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    i = sub.add_parser("info", help="derived cable properties and the initial static state")
    i.add_argument("scenario")
    i.set_defaults(func=cmd_info)

    c = sub.add_parser("compare", help="run several methods on one scenario side by side")
    c.add_argument("scenario")
    c.add_argument("--methods", default=None, help="comma-separated methods (default: all available)")
    c.add_argument("--variants", default=None, help="comma-separated variants for the baselines (default: all)")
    c.add_argument("--reference", default=None, help="reference name (default: the scenario's closed form or converged M1)")
    c.add_argument("--out", default=None, help="output folder (default logs/<scenario>/)")
    c.add_argument("--serial", action="store_true", help="run the methods in this process, one after another")
    c.add_argument("-q", "--quiet", action="store_true")
    c.set_defaults(func=lambda a: _delegate("tetherlab.compare", "compare_cli", a))

    b = sub.add_parser("bench", help="accuracy against cost: sweeps, scaling, regression baselines")
    b.add_argument("--methods", default=None)
    b.add_argument("--scenarios", default=None)
    b.add_argument("--quick", action="store_true")
    b.add_argument("--update-baselines", action="store_true")
    b.add_argument("--out", default=None)
    b.set_defaults(func=lambda a: _delegate("tetherlab.bench", "bench_cli", a))

    v = sub.add_parser("view", help="open MuJoCo's interactive viewer on the scenario's scene")
    v.add_argument("scenario")
    v.set_defaults(func=lambda a: _delegate("tetherlab.presentation", "view_cli", a))

    rd = sub.add_parser("render", help="render the MuJoCo scene off-screen (MUJOCO_GL=egl)")
    rd.add_argument("scenario")
    rd.add_argument("--out", required=True, help="logs/NAME.mp4 or a folder for a PNG sequence")
    rd.add_argument("--duration", type=float, default=None)
    rd.add_argument("--fps", type=float, default=10.0)
    rd.set_defaults(func=lambda a: _delegate("tetherlab.presentation", "render_cli", a))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
