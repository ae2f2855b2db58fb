"""MoorDyn v2 as an external peer: the equivalent MoorDyn input built from a scenario, run, and
its output put into the common :class:`~tetherlab.result.Result`.

MoorDyn (Hall & Goupee 2015; the ``moordyn`` package, optional extra ``tetherlab[peers]``) is a
lumped-mass mooring code: point masses joined by axial springs and dampers, Morison drag and
added mass on the segments, weight and buoyancy. It can represent the lines of a scenario that

* lie wholly under water for the whole run (MoorDyn has no air drag and no air density),
* are flexible (``bending_stiffness = 0``: MoorDyn's lines carry no bending in this mapping),
* have a fixed deployed length (``payout = "fixed"``), no roll and no current,
* run between two points: the upper end fixed, the lower end a vehicle at rest or moving on its
  prescribed path (a MoorDyn *coupled* point whose position and velocity are handed in each step),
* stay clear of the pool floor (MoorDyn's seabed contact would otherwise act).

:func:`not_representable` says which of these a scenario breaks. The deck is written in a
temporary folder (MoorDyn's v2 plain-text format) and MoorDyn's console output is captured there
and logged at DEBUG level. Both ends are MoorDyn coupled points, so MoorDyn itself reports the end
forces (node tensions at the ends are segment tensions, half a segment away from the end).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import tempfile
import time as _time
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from tetherlab.result import Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: default damping ratio of the highest axial mode (MoorDyn's BA/-zeta input, physics.md §4)
DEFAULT_ZETA: float = 0.8
#: default time MoorDyn may spend finding its initial equilibrium (TmaxIC), s
DEFAULT_IC_TIME: float = 20.0


class PeerError(RuntimeError):
    """MoorDyn failed or returned non-finite values (names the time and the reason)."""


def moordyn_available() -> bool:
    """True when the ``moordyn`` package imports."""
    try:
        import moordyn  # noqa: F401
    except ImportError:
        return False
    return True


def not_representable(scenario: Scenario) -> str | None:
    """Why MoorDyn cannot represent this scenario, or None when it can.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    str or None
        The first reason found (a sentence naming the offending setting).
    """
    from tetherlab.statics import static_state

    if scenario.lower_end_free:
        return "the lower end is free (tank case); this mapping needs a vehicle end"
    if scenario.winch.payout != "fixed":
        return f"the deployed length varies (payout = {scenario.winch.payout!r}); this mapping needs payout = 'fixed'"
    if scenario.motion.roll.rate != 0.0:
        return "the vehicle rolls; MoorDyn's lines carry no torsion"
    if float(np.linalg.norm(scenario.environment.current.velocity)) != 0.0:
        return "there is a current; this mapping runs MoorDyn in still water"
    if not scenario.cable.is_flexible:
        return f"the cable has bending stiffness EI = {scenario.cable.EI:g} N·m²; this mapping needs a flexible line"
    t = np.linspace(scenario.t_start, scenario.simulation.duration, 401)
    zv = scenario.motion.vehicle_position(t)[:, 2]
    zw = float(scenario.winch.position[2])
    if zw >= 0.0 or np.any(zv >= 0.0):
        return "an end is not under water; MoorDyn has no air"
    st = static_state(scenario)
    if st.wet_length < st.length * (1.0 - 1e-12) or np.any(st.position[:, 2] >= 0.0):
        return "the static line crosses the water surface; MoorDyn has no air"
    if np.min(st.position[:, 2]) <= -scenario.environment.water_depth:
        return "the static line touches the pool floor; MoorDyn's seabed contact would act"
    return None


def write_deck(
    scenario: Scenario,
    path: str | Path,
    *,
    segments: int,
    dt: float,
    zeta: float = DEFAULT_ZETA,
    ic_time: float = DEFAULT_IC_TIME,
) -> Path:
    """Write the MoorDyn v2 input file equivalent to a scenario.

    Line end A is the vehicle (s = 0, coupled point 1), end B the winch (s = ℓ, coupled point 2,
    held still), so MoorDyn's node i sits at s = i ℓ/N as in tetherlab.

    Parameters
    ----------
    scenario : Scenario
        A scenario that :func:`not_representable` accepts.
    path : str or Path
        File to write.
    segments : int
        Number of line segments N.
    dt : float
        MoorDyn's integration step dtM, s (classical RK4).
    zeta : float
        Damping ratio of the highest axial mode (written as BA = −zeta).
    ic_time : float
        Longest time MoorDyn's initial-condition relaxation may take (TmaxIC), s.

    Returns
    -------
    Path
    """
    c = scenario.cable
    env = scenario.environment
    rv = np.asarray(scenario.motion.vehicle_position(scenario.t_start), dtype=float)
    rw = np.asarray(scenario.winch.position, dtype=float)
    # tangential drag: MoorDyn v2 applies CdAx on the surface π d; with the "d" reference the
    # coefficient is rescaled so that the force per length is the same
    cdt = c.drag_tangential if c.tangential_drag_reference == "pi_d" else c.drag_tangential / math.pi
    lines = [
        "--------------------- MoorDyn Input File ------------------------------------",
        f"tetherlab scenario {scenario.name}: equivalent MoorDyn line (tetherlab.peers.moordyn_peer)",
        "----------------------- LINE TYPES ------------------------------------------",
        "TypeName   Diam    Mass/m     EA     BA/-zeta    EI    Cd     Ca    CdAx    CaAx",
        "(name)     (m)     (kg/m)     (N)    (N-s/-)     (N-m^2)  (-)  (-)   (-)     (-)",
        f"tether  {c.diameter:.12g}  {c.mass_per_length:.12g}  {c.EA:.12g}  {-zeta:.6g}  0  "
        f"{c.drag_normal:.12g}  {c.added_mass:.12g}  {cdt:.12g}  0",
        "---------------------------- POINTS -----------------------------------------------------",
        "ID    Attachment  X       Y     Z     Mass   Volume  CdA    Ca",
        "(#)   (-)         (m)     (m)   (m)   (kg)   (m^3)   (m^2)  (-)",
        f"1  Coupled  {rv[0]:.12g}  {rv[1]:.12g}  {rv[2]:.12g}  0  0  0  0",
        f"2  Coupled  {rw[0]:.12g}  {rw[1]:.12g}  {rw[2]:.12g}  0  0  0  0",
        "---------------------- LINES ----------------------------------------",
        "ID    LineType   AttachA  AttachB  UnstrLen  NumSegs  LineOutputs",
        "(#)   (name)     (#)      (#)      (m)       (-)      (-)",
        f"1  tether  1  2  {float(scenario.motion.length(scenario.t_start)):.12g}  {int(segments)}  -",
        "---------------------- OPTIONS -----------------------------------------",
        f"{dt:.12g}  dtM",
        f"{env.gravity:.12g}  g",
        f"{env.water_depth:.12g}  WtrDpth",
        f"{env.water_density:.12g}  WtrDnsty",
        "RK4  tScheme",
        f"{ic_time:.12g}  TmaxIC",
        # dynamic relaxation for the initial condition: MoorDyn's default static IC solve leaves
        # this line far from equilibrium (measured: 1.3 m/s² residual, upper tension 30 N of 61 N)
        "1  ICgenDynamic",
        "0  writeLog",
        "------------------------- need this line -------------------------------------",
    ]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


@contextlib.contextmanager
def _captured_stdout(log_path: Path) -> Iterator[None]:
    """Send the C library's stdout and stderr (file descriptors 1, 2) to ``log_path``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    with open(log_path, "ab") as fh:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def run_moordyn(
    scenario: Scenario,
    *,
    segments: int | None = None,
    dt: float | None = None,
    zeta: float = DEFAULT_ZETA,
    ic_time: float = DEFAULT_IC_TIME,
    workdir: str | Path | None = None,
) -> Result:
    """Run MoorDyn on a scenario it can represent and return a common Result.

    Parameters
    ----------
    scenario : Scenario
    segments : int, optional
        Number of segments N (default: the scenario's ``[simulation] segments``).
    dt : float, optional
        MoorDyn's integration step dtM, s (default: 0.2 × the axial limit 2.8/ω_max with
        ω_max = (2/l)√(EA/m), physics.md §4).
    zeta : float
        Axial damping ratio (MoorDyn BA = −zeta).
    ic_time : float
        TmaxIC, s.
    workdir : str or Path, optional
        Folder for the deck and MoorDyn's console log (default: a temporary folder, removed).

    Returns
    -------
    Result
        Positions and tension along s (the other loads are NaN and listed as not modelled);
        ``meta`` holds ``wall_time_s`` (Create + Init + steps), ``wall_time_steps_s``,
        ``wall_time_init_s``, ``dt``, ``segments``, ``steps``, ``deck``.

    Raises
    ------
    ImportError
        If ``moordyn`` is not installed (``pip install tetherlab[peers]``).
    ScenarioError
        If the scenario is not representable (the message gives the reason).
    PeerError
        If MoorDyn fails or returns non-finite values.
    """
    import moordyn

    reason = not_representable(scenario)
    if reason is not None:
        raise ScenarioError(scenario.source, "moordyn peer", scenario.name, f"a scenario MoorDyn can represent: {reason}")
    n = int(segments if segments is not None else scenario.simulation.segments)
    ell = float(scenario.motion.length(scenario.t_start))
    c = scenario.cable
    given_dt = dt is not None
    if dt is None:
        omega = (2.0 / (ell / n)) * math.sqrt(c.EA / c.mass_per_length)
        dt = 0.2 * 2.8 / omega
    times = scenario.output_times()
    with contextlib.ExitStack() as stack:
        folder = Path(workdir) if workdir is not None else Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="moordyn_")))
        folder.mkdir(parents=True, exist_ok=True)
        deck = write_deck(scenario, folder / "tether.txt", segments=n, dt=dt, zeta=zeta, ic_time=ic_time)
        console = folder / "console.log"
        recorder = ResultRecorder(scenario.sigma())
        rw = np.asarray(scenario.winch.position, dtype=float)
        zero = np.zeros(3)

        def coupled(t: float) -> tuple[FloatArray, FloatArray]:
            x = np.concatenate([np.asarray(scenario.motion.vehicle_position(t), dtype=float), rw])
            v = np.concatenate([np.asarray(scenario.motion.vehicle_velocity(t), dtype=float), zero])
            return x, v

        try:
            with _captured_stdout(console):
                start = _time.perf_counter()
                system = moordyn.Create(str(deck))
                x, v = coupled(scenario.t_start)
                # MoorDyn's Init moves coupled points on by v × 1 s while it finalises the initial
                # condition (measured: a point handed v = 0.5 m/s starts 0.5 m off); the initial
                # state is the static one at the start position, so Init gets zero velocities
                err = moordyn.Init(system, x, np.zeros_like(v))
                init_done = _time.perf_counter()
                if err not in (None, 0):
                    raise PeerError(f"MoorDyn Init returned error code {err}")
                steps, step_time = _step_and_record(moordyn, system, scenario, times, dt, n, coupled, recorder)
                total = _time.perf_counter() - start
                moordyn.Close(system)
        finally:
            text = console.read_text(errors="replace") if console.exists() else ""
            log.debug("MoorDyn console output:\n%s", text)
        deck_text = deck.read_text()
    stats = RunStats(
        dt=float(dt),
        dt_rule="MoorDyn dtM as given" if given_dt else "MoorDyn dtM = 0.2 × 2.8/ω_max (ω_max = (2/l)√(EA/m))",
        time_steps=steps,
        function_evaluations=4 * steps,  # RK4
        setup_wall_time=init_done - start,
        stepping_wall_time=step_time,
    )
    return recorder.build(
        {
            "method": "moordyn",
            "variant": None,
            "scenario": scenario.name,
            "scenario_file": str(scenario.source) if scenario.source else None,
            "peer": "MoorDyn v2 (moordyn %s)" % _moordyn_version(),
            "wall_time_s": total,
            "wall_time_init_s": init_done - start,
            "wall_time_steps_s": step_time,
            "dt": dt,
            "segments": n,
            "steps": steps,
            "zeta": zeta,
            "ic_time": ic_time,
            "deck": deck_text,
            "not_modelled": ["shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal"],
        },
        stats,
    )


def _step_and_record(
    moordyn: Any, system: Any, scenario: Scenario, times: FloatArray, dt: float, n: int,
    coupled: Any, recorder: ResultRecorder,
) -> tuple[int, float]:
    """Step MoorDyn from output time to output time, recording positions and tensions.

    The end tensions are the forces MoorDyn reports on the two coupled points.

    Returns
    -------
    steps : int
        MoorDyn steps of dtM taken.
    step_time : float
        Wall time spent in ``moordyn.Step``, s.

    Raises
    ------
    PeerError
        On non-finite positions or tensions.
    """
    ell = float(scenario.motion.length(scenario.t_start))
    s_nodes = np.linspace(0.0, ell, n + 1)
    line = moordyn.GetLine(system, 1)
    points = (moordyn.GetPoint(system, 1), moordyn.GetPoint(system, 2))
    t = scenario.t_start
    step_time = 0.0
    steps = 0
    for k, t_out in enumerate(times):
        if t_out > t + 1e-12:
            x, v = coupled(t)
            t0 = _time.perf_counter()
            moordyn.Step(system, x, v, t, float(t_out - t))
            step_time += _time.perf_counter() - t0
            steps += int(round((t_out - t) / dt))
            t = float(t_out)
        pos = np.array([moordyn.GetLineNodePos(line, i) for i in range(n + 1)], dtype=float)
        ten = np.array([np.linalg.norm(moordyn.GetLineNodeTen(line, i)) for i in range(n + 1)])
        ten[0] = float(np.linalg.norm(moordyn.GetPointForce(points[0])))
        ten[-1] = float(np.linalg.norm(moordyn.GetPointForce(points[1])))
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(ten))):
            raise PeerError(f"MoorDyn returned non-finite values at t = {t:.6g} s (output {k})")
        recorder.record(t, ell, s_nodes, pos, {"tension": ten})
    return steps, step_time


def _moordyn_version() -> str:
    try:
        from importlib.metadata import version

        return version("moordyn")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


def compare_with_lumped(
    scenario: Scenario,
    segments: int,
    dt: float,
    *,
    variant: str | None = None,
    repeats: int = 1,
    duration: float | None = None,
) -> dict[str, Any]:
    """Run M2 (``lumped``) and MoorDyn at the same N, Δt and axial damping ratio; speed ratio and
    tension difference, measured in the same call.

    The speed ratio compares the cost of the time stepping alone, each code's own initial
    equilibrium (M2's relaxation, MoorDyn's dynamic IC) left out: for M2 the marginal cost
    (wall(2d) − wall(d)) / d from runs over the scenario's duration d and over 2d; for MoorDyn the
    wall time spent in its ``Step`` calls per simulated second (timed directly; its dynamic IC
    takes a run-to-run varying time that makes differences of totals noisy). The totals over d
    (set-up included) are reported beside it.

    Parameters
    ----------
    scenario : Scenario
        A scenario MoorDyn can represent.
    segments : int
        N for both.
    dt : float
        The RK4 step for both (M2's option ``dt``, MoorDyn's dtM), s.
    variant : str, optional
        M2 variant (default: its first).
    repeats : int
        Runs of each at each duration; wall times are medians.
    duration : float, optional
        d, s (default: the scenario's); longer runs make the marginal cost less noisy.

    Returns
    -------
    dict
        ``segments``, ``dt``, ``zeta``, ``duration``; ``wall_lumped_s``, ``wall_moordyn_s`` (totals over d,
        medians); ``marginal_lumped_s_per_s``, ``marginal_moordyn_s_per_s``; ``speed_ratio``
        (M2 / MoorDyn marginal cost; > 1: MoorDyn is faster), ``stepping_lumped_s_per_s`` and
        ``stepping_ratio`` (M2's ``result.stats.stepping_wall_time`` per simulated second over
        MoorDyn's) and ``total_ratio``; end tensions of
        both at the last output time (``tension_lower_*``, ``tension_upper_*``, N) and
        ``tension_rel_diff`` (max over the two ends of |T_M2 − T_MD| / |T_MD|).
    """
    import statistics

    from tetherlab.solvers import run

    d = float(duration if duration is not None else scenario.simulation.duration)
    sc = scenario.override({"simulation": {"segments": int(segments), "duration": d}})
    sc2 = scenario.override({"simulation": {"segments": int(segments), "duration": 2.0 * d}})
    first = run(sc, "lumped", variant=variant, options={"dt": dt})  # also compiles; untimed
    zeta = float(first.meta.get("damping_ratio", DEFAULT_ZETA))
    walls: dict[tuple[str, int], list[float]] = {}
    step_rates: list[float] = []
    lumped_rates: list[float] = []
    res_l = res_m = None
    for _ in range(max(1, repeats)):
        for k, s_ in ((1, sc), (2, sc2)):
            rl = run(s_, "lumped", variant=variant, options={"dt": dt})
            rm = run_moordyn(s_, segments=segments, dt=dt, zeta=zeta)
            walls.setdefault(("l", k), []).append(float(rl.meta["wall_time_s"]))
            walls.setdefault(("m", k), []).append(float(rm.meta["wall_time_s"]))
            step_rates.append(float(rm.meta["wall_time_steps_s"]) / (k * d))
            if rl.stats is not None:
                lumped_rates.append(rl.stats.stepping_wall_time / (k * d))
            if k == 1:
                res_l, res_m = rl, rm
    assert res_l is not None and res_m is not None
    med = {key: float(statistics.median(v)) for key, v in walls.items()}
    marg_l = (med[("l", 2)] - med[("l", 1)]) / d
    marg_m = float(statistics.median(step_rates))
    tl = (float(res_l.tension[-1, 0]), float(res_l.tension[-1, -1]))
    tm = (float(res_m.tension[-1, 0]), float(res_m.tension[-1, -1]))
    return {
        "segments": int(segments),
        "dt": float(dt),
        "zeta": zeta,
        "duration": d,
        "wall_lumped_s": med[("l", 1)],
        "wall_moordyn_s": med[("m", 1)],
        "marginal_lumped_s_per_s": marg_l,
        "marginal_moordyn_s_per_s": marg_m,
        "speed_ratio": marg_l / marg_m if marg_m > 0 and marg_l > 0 else float("nan"),
        "total_ratio": med[("l", 1)] / med[("m", 1)],
        # stepping alone on both sides (M2's result.stats.stepping_wall_time, MoorDyn's Step calls)
        "stepping_lumped_s_per_s": float(statistics.median(lumped_rates)) if lumped_rates else float("nan"),
        "stepping_ratio": (float(statistics.median(lumped_rates)) / marg_m) if lumped_rates and marg_m > 0 else float("nan"),
        "tension_lower_lumped": tl[0],
        "tension_upper_lumped": tl[1],
        "tension_lower_moordyn": tm[0],
        "tension_upper_moordyn": tm[1],
        "tension_rel_diff": max(abs(a - b) / abs(b) for a, b in zip(tl, tm)),
    }
