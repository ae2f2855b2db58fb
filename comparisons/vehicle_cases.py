"""The three body scenarios of issue #12 through ``tetherlab compare``, with every method that
supports a body: the vehicle's depth, the tether's pull and the thrust, per case.

    python comparisons/vehicle_cases.py OUT_DIR [--cases NAME,...] [--methods NAME,...] [--reference MODE] [--serial]

For each case (``paper_acceleration_free_depth``, ``paper_acceleration_depth_hold``,
``vehicle_drop`` in ``comparisons/scenarios/``) it runs :func:`tetherlab.compare.compare` with the
methods whose ``MethodSpec.supports_body`` is True (found at run time, so methods are picked up
as they gain a body model) and writes the whole comparison into ``OUT_DIR/<case>/``: the tables
(``comparison.md``, ``vehicle.csv``), ``vehicle_depth.png``, ``vehicle_pull.png``,
``vehicle_thrust.png``, the other figures and ``comparison.rrd``. ``OUT_DIR/vehicle_cases.md``
collects the three vehicle tables and, for the free-depth case, paper case A's reported changes
(+1 m rise, +45 N / +55 N tension growth at the vehicle / the winch) beside each method's.

The reference: ``--reference`` as ``tetherlab compare`` takes it; by default M1 (``shooting``)
when it supports a body (the cross-method checks of issue #12 are against M1), else none.

With no method supporting a body yet it says so and writes nothing (exit status 0); exit status
1 when a case has no finished run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tetherlab import compare, solvers
from tetherlab.atomic import atomic_write_text
from tetherlab.resources import scenario_path
from tetherlab.vehicle_report import paper_case_markdown, paper_case_rows, vehicle_markdown, vehicle_rows

#: the body scenarios of issue #12
CASES: tuple[str, ...] = ("paper_acceleration_free_depth", "paper_acceleration_depth_hold", "vehicle_drop")
#: the figures of each case
FIGURES: tuple[str, ...] = ("vehicle_depth", "vehicle_pull", "vehicle_thrust")
#: the case whose numbers are set beside the paper's (physics.md §7.2 A)
PAPER_CASE = "paper_acceleration_free_depth"


def body_methods() -> list[str]:
    """The available methods whose declaration says they solve a body lower end."""
    out = []
    for name in solvers.available_methods():
        try:
            if solvers.method_spec(name).supports_body:
                out.append(name)
        except (ImportError, AttributeError, KeyError):
            continue
    return out


def default_reference(methods: list[str]) -> str:
    """``shooting``'s first planned label when M1 supports a body, else ``none``."""
    if "shooting" not in methods:
        return "none"
    plan = compare.plan_runs(["shooting"])
    return compare._label(*plan[0]) if plan else "none"  # noqa: SLF001 -- the comparison's own label rule


def run_case(case: str, methods: list[str], out_dir: Path, reference: str, parallel: bool) -> compare.Comparison:
    """One case through :func:`tetherlab.compare.compare`, written into ``out_dir / case``."""
    return compare.compare(scenario_path(case), methods=methods, reference=reference, out_dir=out_dir / case,
                           parallel=parallel, announce=lambda line: print(f"{case}: {line}", flush=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="output folder (one sub-folder per case)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, default {','.join(CASES)}")
    ap.add_argument("--methods", default=None,
                    help="comma-separated, among the methods with a body model (default: all of them)")
    ap.add_argument("--reference", default=None,
                    help="as tetherlab compare --reference (default: shooting if it supports a body, else none)")
    ap.add_argument("--serial", action="store_true", help="run the methods in this process, one after the other")
    args = ap.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; the cases are {list(CASES)}")
    methods = body_methods()
    if args.methods:
        asked = [m.strip() for m in args.methods.split(",") if m.strip()]
        left_out = [m for m in asked if m not in methods]
        if left_out:
            print(f"left out (no body model, or not available): {', '.join(left_out)}", flush=True)
        methods = [m for m in asked if m in methods]
    if not methods and args.methods:
        print("none of the methods asked for has a body model: nothing to compare, nothing written", flush=True)
        return 0
    if not methods:
        names = ", ".join(solvers.available_methods()) or "every method"
        print(f"no method supports a body yet (MethodSpec.supports_body is False for {names}): "
              "nothing to compare, nothing written", flush=True)
        return 0
    reference = args.reference or default_reference(methods)
    print(f"methods with a body model: {', '.join(methods)}; reference: {reference}", flush=True)
    report = ["# The vehicle cases of issue #12", "", f"Methods: {', '.join(methods)}; reference: {reference}.", ""]
    status = 0
    for case in cases:
        cmp = run_case(case, methods, args.out, reference, not args.serial)
        good = [r for r in cmp.runs if r.ok]
        if not good:
            status = 1
        report += [f"## {case}", ""] + [f"* {r.label}: {'ok' if r.ok else 'FAILED: ' + str(r.error)}" for r in cmp.runs]
        report.append(vehicle_markdown(vehicle_rows(cmp)))
        if case == PAPER_CASE and good:
            report += ["", "Paper case A (physics.md §7.2 A) beside the free-depth case: changes from t = 0 "
                       "to the last output time", "",
                       paper_case_markdown(paper_case_rows([r.result for r in good], [r.label for r in good]))]
        for fig in FIGURES:
            if fig in cmp.files:
                print(f"{case}: {fig}: {cmp.files[fig]}", flush=True)
                report.append(f"![{case} {fig}]({case}/{fig}.png)")
        report.append("")
    path = atomic_write_text(args.out / "vehicle_cases.md", "\n".join(report) + "\n")
    print(f"summary: {path}", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
