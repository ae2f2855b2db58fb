"""Command line: ``tetherlab run | info | compare | bench | view | render``.

Every command is a thin wrapper over library functions that tests and ``comparisons/``
scripts call directly.

Exit status (the same for every command):

====  =================================================================================
0     done
1     the command ran but produced nothing useful (e.g. every method of a compare failed)
2     bad input: scenario file, command-line option, output path; one line on stderr,
      naming the file or option, the key, the value and what was expected
3     a method failed (:class:`~tetherlab.solvers.SolverError`: step, time, reason)
130   interrupted by SIGINT (Ctrl-C); 143 by SIGTERM. Nothing half-written is left behind.
====  =================================================================================

The entry point, not the library, decides the process environment: :func:`main` sets
``MUJOCO_GL=egl`` when there is no display (and the variable is unset), before any MuJoCo
import; no library module sets an environment variable.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any, NoReturn, Sequence

import numpy as np

from tetherlab.scenario import ScenarioError, load_scenario
from tetherlab.solvers import SolverError

log = logging.getLogger("tetherlab")

EXIT_OK, EXIT_INPUT, EXIT_SOLVER = 0, 2, 3
#: where command-line errors say they come from
CLI_SOURCE = "command line"


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM received by the ``tetherlab`` process (a KeyboardInterrupt, so code
    that cleans up on Ctrl-C cleans up on SIGTERM too).

    Parameters
    ----------
    signum : int
        The signal number (``signal.SIGINT`` or ``signal.SIGTERM``).
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)


class _Progress:
    """What the running command is doing and what it has finished (for the interrupt line)."""

    def __init__(self) -> None:
        self.stage = "starting"
        self.done: list[str] = []

    def summary(self) -> str:
        finished = f"finished: {', '.join(self.done)}" if self.done else "nothing was written"
        return f"while {self.stage}; {finished}"


_progress = _Progress()


# ---------------------------------------------------------------------------------------
# input checks (all before any solving)
# ---------------------------------------------------------------------------------------


def resolve_scenario(arg: str) -> Path:
    """The scenario file named on the command line: a path, or the name of a shipped scenario.

    Parameters
    ----------
    arg : str
        ``path/to/case.toml``, or ``paper_acceleration`` (see ``tetherlab.resources``).

    Returns
    -------
    Path
        The path as given when it exists (or looks like a path), else the shipped file.
    """
    path = Path(arg)
    if path.exists() or "/" in arg or os.sep in arg or arg.endswith(".toml"):
        return path
    from tetherlab.resources import scenario_path

    try:
        return scenario_path(arg)
    except FileNotFoundError:
        return path  # load_scenario says "an existing TOML file"


def check_output_path(value: str | Path, option: str, suffix: str | None = None) -> Path:
    """Check that a file can be written at ``value``, without writing anything.

    Parameters
    ----------
    value : str or Path
        The output file.
    option : str
        The option it came from (``--out``, ``--rrd``), for the message.
    suffix : str, optional
        Suffix the writer adds when missing (``.npz`` for a Result).

    Returns
    -------
    Path
        The path that will be written.

    Raises
    ------
    ScenarioError
        For an existing directory, a folder that cannot be created (a file in the way) or a
        folder that is not writable.
    """
    path = Path(value)
    if path.is_dir() or str(value).endswith(("/", os.sep)):
        raise ScenarioError(CLI_SOURCE, option, str(value), "a file path; this names a directory")
    if suffix and path.suffix != suffix:
        path = path.with_suffix(suffix)
    if path.is_dir():
        raise ScenarioError(CLI_SOURCE, option, str(value), f"a file path; {path} is an existing directory")
    _check_creatable(path.parent, option, value)
    return path


def check_output_folder(value: str | Path, option: str) -> Path:
    """Check that files can be written in the folder ``value`` (created if missing), without
    writing anything.

    Raises
    ------
    ScenarioError
        For an existing file, a folder that cannot be created or is not writable.
    """
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise ScenarioError(CLI_SOURCE, option, str(value), "a folder; this is an existing file")
    _check_creatable(path, option, value)
    return path


def _check_creatable(folder: Path, option: str, value: str | Path) -> None:
    """``folder`` exists and is writable, or can be created inside a writable ancestor."""
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ScenarioError(CLI_SOURCE, option, str(value), f"a path whose folders can be created; {existing} is a file")
    try:  # the only sure test of writability (root ignores mode bits; read-only mounts)
        fd, probe = tempfile.mkstemp(prefix=".tetherlab-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ScenarioError(CLI_SOURCE, option, str(value), f"a path in a writable folder; {existing}: {exc.strerror or exc}") from None


def check_method_list(text: str | None, option: str = "--methods") -> None:
    """``--methods a,b``: every name a registered method (``tetherlab.solvers.METHODS``).

    Raises
    ------
    ScenarioError
        Naming the first unknown method.
    """
    from tetherlab.solvers import METHODS

    for name in (m.strip() for m in (text or "").split(",")):
        if name and name not in METHODS:
            raise ScenarioError(CLI_SOURCE, option, name, f"comma-separated methods from {sorted(METHODS)}")


def check_variant_list(text: str | None, methods: str | None) -> None:
    """``--variants a,b``: every name a variant of at least one of the chosen methods."""
    if not text:
        return
    from tetherlab import solvers

    chosen = [m.strip() for m in (methods or "").split(",") if m.strip()] or list(solvers.METHODS)
    offered: set[str] = set()
    for m in chosen:
        try:
            offered.update(solvers.variants(m))
        except ImportError:
            continue
    for name in (v.strip() for v in text.split(",")):
        if name and name not in offered:
            raise ScenarioError(CLI_SOURCE, "--variants", name, f"comma-separated variants of {', '.join(chosen)}: {sorted(offered)}")


def check_scenario_list(text: str | None, option: str = "--scenarios") -> None:
    """``--scenarios x,y``: every item an existing file or a shipped scenario name."""
    from tetherlab.resources import shipped_scenarios

    shipped = shipped_scenarios()
    for item in (x.strip() for x in (text or "").split(",")):
        if item and not Path(item).is_file() and item.removesuffix(".toml") not in shipped:
            raise ScenarioError(CLI_SOURCE, option, item, f"scenario files or shipped scenario names from {shipped}")


def parse_options(text: str | None) -> dict[str, Any]:
    """``--options`` JSON: an object of method options (empty when not given).

    Raises
    ------
    ScenarioError
        For invalid JSON or JSON that is not an object.
    """
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(CLI_SOURCE, "--options", text, f"a JSON object, e.g. '{{\"dt\": 0.01}}' ({exc.msg} at character {exc.pos})") from None
    if not isinstance(value, dict):
        raise ScenarioError(CLI_SOURCE, "--options", text, "a JSON object {\"option\": value, ...}")
    return value


def check_method(scenario: Any, method: str, variant: str | None, cli_options: dict[str, Any]) -> str:
    """Check ``--method``, ``--variant`` and every option (scenario table and ``--options``).

    Options go through the method's declaration (``METHOD`` with
    :func:`tetherlab.solvers.validate_options`) when it has one; a method not yet declared
    checks its own options when it runs.

    Returns
    -------
    str
        The variant to run (the method's default when ``variant`` is None).

    Raises
    ------
    ScenarioError
        Unknown method or variant, or a bad option (naming ``[methods.<name>] key``).
    """
    from tetherlab import solvers

    if method not in solvers.METHODS:
        raise ScenarioError(CLI_SOURCE, "--method", method, f"one of {sorted(solvers.METHODS)}")
    try:
        module = solvers.load_method(method)
    except ImportError as exc:
        raise ScenarioError(CLI_SOURCE, "--method", method, f"a method available in this installation ({exc})") from None
    spec_type = getattr(solvers, "MethodSpec", None)
    spec = getattr(module, "METHOD", None)
    spec = spec if spec_type is not None and isinstance(spec, spec_type) else None
    known = tuple(spec.variants) if spec is not None else tuple(getattr(module, "VARIANTS", ("default",)))
    chosen = known[0] if variant is None else variant
    if chosen not in known:
        raise ScenarioError(CLI_SOURCE, "--variant", variant, f"a variant of {method}: one of {list(known)}")
    if spec is not None:
        solvers.validate_options(spec, scenario.method_options(method), scenario.source)
        solvers.validate_options(spec, cli_options, "--options")
    return chosen


# ---------------------------------------------------------------------------------------
# commands
# ---------------------------------------------------------------------------------------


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


def _default_out(scenario_name: str, method: str, variant: str) -> Path:
    """``./logs/<scenario>/<method>[_<variant>].npz`` (the variant unless it is ``default``)."""
    label = method if variant == "default" else f"{method}_{variant}"
    return Path("logs") / scenario_name / f"{label}.npz"


def cmd_run(args: argparse.Namespace) -> int:
    """``tetherlab run``: check everything, solve one method, write its Result (and extras)."""
    from tetherlab import solvers

    _progress.stage = "reading the scenario"
    scenario = load_scenario(resolve_scenario(args.scenario))
    options = parse_options(args.options)
    variant = check_method(scenario, args.method, args.variant, options)
    out = check_output_path(args.out or _default_out(scenario.name, args.method, variant), "--out", ".npz")
    rrd = check_output_path(args.rrd, "--rrd") if args.rrd else None
    _progress.stage = f"solving {args.method} on {scenario.name}"
    log.info("%s; the Result goes to %s", _progress.stage, out)
    result = solvers.run(scenario, args.method, variant=variant, options=options or None, progress=not args.quiet)
    _progress.stage = f"writing the Result to {out}"
    path = result.save(out)
    _progress.done.append(f"Result {path}")
    print(_summary(result))
    print(f"result written to {path}")
    if rrd is not None:
        from tetherlab.rerun_log import write_recording

        _progress.stage = f"writing the recording {rrd}"
        written = write_recording([result], scenario, rrd)
        _progress.done.append(f"recording {written}")
        print(f"rerun recording written to {written}")
    if args.figures:
        from tetherlab.figures import paper_figures

        _progress.stage = "writing the figures"
        for fig in paper_figures(result, path.parent):
            _progress.done.append(f"figure {fig}")
            print(f"figure written to {fig}")
    return EXIT_OK


def cmd_info(args: argparse.Namespace) -> int:
    """``tetherlab info``: derived cable properties and the initial static state."""
    from tetherlab.statics import static_state

    scenario = load_scenario(resolve_scenario(args.scenario))
    env = scenario.environment
    print(f"scenario {scenario.name} ({scenario.source})")
    if scenario.description:
        print(f"  {scenario.description}")
    print("derived cable properties:")
    for k, v in scenario.cable.derived(env.water_density, env.air_density, env.gravity).items():
        print(f"  {k:<34}{v:>14.6g}")
    _progress.stage = "solving the static state"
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
    return EXIT_OK


def _delegate(module: str, func: str, args: argparse.Namespace) -> int:
    """Check what the command line can check, then hand over to ``module.func(args)``."""
    import importlib

    if getattr(args, "scenario", None) is not None:
        args.scenario = str(resolve_scenario(args.scenario))
    check_method_list(getattr(args, "methods", None))
    check_variant_list(getattr(args, "variants", None), getattr(args, "methods", None))
    check_scenario_list(getattr(args, "scenarios", None))
    if getattr(args, "out", None) is not None:
        if args.command == "render":
            _check_creatable(Path(args.out).parent, "--out", args.out)
        else:
            check_output_folder(args.out, "--out")
    mod = importlib.import_module(module)
    _progress.stage = f"running {args.command}"
    return int(getattr(mod, func)(args))


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``tetherlab`` argument parser (sub-commands run, info, compare, bench, view, render)."""
    p = _Parser(prog="tetherlab", description="ROV tether testbed: four methods side by side")
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    scen_help = "scenario TOML file, or the name of a shipped scenario (e.g. paper_acceleration)"

    r = sub.add_parser("run", help="run one method on a scenario and write its Result")
    r.add_argument("scenario", help=scen_help)
    r.add_argument("--method", default="shooting", help="shooting | lumped | boxfd | mujoco")
    r.add_argument("--variant", default=None, help="method variant (e.g. published | like-for-like)")
    r.add_argument("--options", default=None, help="method options as JSON, e.g. '{\"EA_numerical\": 1e7}'")
    r.add_argument("--out", default=None, help="Result path (.npz); default ./logs/<scenario>/<method>.npz")
    r.add_argument("--rrd", default=None, help="also write a rerun recording to this path")
    r.add_argument("--figures", action="store_true", help="also write the paper-style figures beside the Result")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    i = sub.add_parser("info", help="derived cable properties and the initial static state")
    i.add_argument("scenario", help=scen_help)
    i.set_defaults(func=cmd_info)

    c = sub.add_parser("compare", help="run several methods on one scenario side by side")
    c.add_argument("scenario", help=scen_help)
    c.add_argument("--methods", default=None, help="comma-separated methods (default: all available)")
    c.add_argument("--variants", default=None, help="comma-separated variants for the baselines (default: all)")
    c.add_argument("--reference", default=None, help="reference name (default: the scenario's closed form or converged M1)")
    c.add_argument("--out", default=None, help="output folder (default ./logs/<scenario>/)")
    c.add_argument("--serial", action="store_true", help="run the methods in this process, one after another")
    c.add_argument("--scheduler", default=None, help="run on Dask: a scheduler address or 'local' (default $TETHERLAB_SCHEDULER, else local processes)")
    c.add_argument("-q", "--quiet", action="store_true")
    c.set_defaults(func=lambda a: _delegate("tetherlab.compare", "compare_cli", a))

    b = sub.add_parser("bench", help="accuracy against cost: sweeps, scaling, regression baselines")
    b.add_argument("--methods", default=None)
    b.add_argument("--scenarios", default=None)
    b.add_argument("--quick", action="store_true")
    b.add_argument("--update-baselines", action="store_true")
    b.add_argument("--out", default=None)
    b.add_argument("--scheduler", default=None, help="solve on Dask: a scheduler address or 'local' (default $TETHERLAB_SCHEDULER, else here)")
    b.set_defaults(func=lambda a: _delegate("tetherlab.bench", "bench_cli", a))

    v = sub.add_parser("view", help="open MuJoCo's interactive viewer on the scenario's scene")
    v.add_argument("scenario", help=scen_help)
    v.set_defaults(func=lambda a: _delegate("tetherlab.presentation", "view_cli", a))

    rd = sub.add_parser("render", help="render the MuJoCo scene off-screen (MUJOCO_GL=egl)")
    rd.add_argument("scenario", help=scen_help)
    rd.add_argument("--out", required=True, help="logs/NAME.mp4 or a folder for a PNG sequence")
    rd.add_argument("--duration", type=float, default=None)
    rd.add_argument("--fps", type=float, default=10.0)
    rd.set_defaults(func=lambda a: _delegate("tetherlab.presentation", "render_cli", a))

    sw = sub.add_parser("sweep", help="a grid of scenarios x methods on Dask, resumable (docs/sweeps.md)")
    sw.add_argument("sweep", help="sweep TOML file, or a base scenario (file or shipped name) with --grid")
    sw.add_argument("--grid", action="append", default=None, help="KEY=V1,V2,...: a dotted scenario key and its values (repeatable)")
    sw.add_argument("--methods", default=None, help="comma-separated methods (default: the sweep file's, else all available)")
    sw.add_argument("--variants", default=None, help="comma-separated variants (default: the sweep file's, else each method's first)")
    sw.add_argument("--metrics", default=None, help="comma-separated metrics (docs/sweeps.md; default: all)")
    sw.add_argument("--out", default=None, help="output folder with the store and the table (default ./logs/sweeps/<name>/)")
    sw.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (default $TETHERLAB_SCHEDULER, else a local cluster)")
    sw.add_argument("--workers", type=int, default=None, help="worker processes of the local cluster (default: the cores)")
    sw.add_argument("--rrd", action="store_true", help="also write one rerun recording per case")
    sw.add_argument("--retry-failed", action="store_true", help="compute the cases stored as failed again")
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=lambda a: _delegate("tetherlab.sweep", "sweep_cli", a))
    return p


# ---------------------------------------------------------------------------------------
# the entry point
# ---------------------------------------------------------------------------------------


def _headless_default() -> None:
    """``MUJOCO_GL=egl`` when unset and there is no display (Linux): off-screen rendering."""
    no_display = not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")
    if "MUJOCO_GL" not in os.environ and no_display and sys.platform.startswith("linux"):
        os.environ["MUJOCO_GL"] = "egl"


def _install_signal_handlers() -> dict[int, Any]:
    """SIGINT and SIGTERM raise :class:`Interrupted` once (the cleanup then runs undisturbed).

    Returns the previous handlers (empty outside the main thread, where none can be set).
    """
    main_pid = os.getpid()
    fired: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if os.getpid() != main_pid:  # a forked child keeps the usual behaviour
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if fired:
            return  # already stopping: let the cleanup finish
        fired.append(signum)
        raise Interrupted(signum)

    previous: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread
        pass
    return previous


#: (module, class, exit status) of the other errors that report a failure, not a defect;
#: looked up only when the module is loaded (an exception of an unloaded module cannot occur)
_FAILURES = (
    ("tetherlab.statics", "StaticsError", EXIT_SOLVER),
    ("tetherlab.peers.moordyn_peer", "PeerError", EXIT_SOLVER),
    ("tetherlab.result", "ResultFileError", EXIT_INPUT),
)


def _known_failure(exc: BaseException) -> int | None:
    """Exit status for a known failure type (static state, peer, Result file), else None."""
    for module, name, code in _FAILURES:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return code
    return None


def _error(message: str) -> None:
    """One line on stderr (newlines inside a message are folded)."""
    print("tetherlab: error: " + " ".join(str(message).split()), file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``tetherlab`` command line; returns the exit status (see the module docstring)."""
    global _progress
    _progress = _Progress()
    previous = _install_signal_handlers()  # first: a Ctrl-C while importing is one line too
    try:
        _headless_default()
        args = build_parser().parse_args(argv)
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
        return int(args.func(args))
    except ScenarioError as exc:
        _error(str(exc))
        return EXIT_INPUT
    except SolverError as exc:
        _error(str(exc))
        return EXIT_SOLVER
    except (ValueError, RuntimeError) as exc:
        code = _known_failure(exc)
        if code is None:
            raise  # a defect, not an input or a method failure: keep the traceback
        _error(str(exc))
        return code
    except OSError as exc:
        _error(f"{str(exc.filename) + ': ' if getattr(exc, 'filename', None) else ''}{exc.strerror or exc}")
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        signum = int(getattr(exc, "signum", None) or signal.SIGINT)  # ours, tetherlab.runner's, or Ctrl-C
        if sys.stderr.isatty():
            print(file=sys.stderr)  # after a progress bar's unfinished line
        print(f"tetherlab: interrupted by {signal.Signals(signum).name} {_progress.summary()}", file=sys.stderr)
        return 128 + signum
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


if __name__ == "__main__":
    # `python -m tetherlab.cli`: run the package's copy of this module, not a second one (__main__),
    # whose module state (e.g. what an interrupted sweep had stored) the handlers would not see
    from tetherlab.cli import main as _package_main

    sys.exit(_package_main())
