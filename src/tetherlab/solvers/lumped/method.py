"""M2: Du-style lumped-mass model with classical RK4 (physics.md §4, §3, §2.2, §2.7).

Nodes i = 0..N (0 at the lower end, N at the winch) joined by axial springs with the
no-compression switch and internal damping B_A = ζ l √(EA m); bending through the discrete
energy Σ EI/l̄ (1 − q_{i−1}·q_i) with a virtual segment at clamped ends (l̄ = half the
adjacent segment; at the winch that is half the variable top segment) (variant
``like-for-like``; ``published`` is flexible, as Du). Weight, buoyancy, drag and added mass
come from the compiled kernels of :mod:`tetherlab.loads`, with MoorDyn's partial
submergence of the segments that cross the waterline.

Time integration is classical RK4 with a fixed step below the axial (and bending) stability
limit; the whole step loop between two output times is one compiled call
(:mod:`.kernels`). The deployed length ℓ(t) is followed by the top segment, with
node insertion and merging (physics.md §3). An inserted node starts on the chord with the
velocity interpolated between the node below and the material leaving the winch
(−ℓ̇ q_top); then a few Gauss–Newton steps nudge it and the nodes below (sub-millimetre) so
that the accelerations are continuous — released on the chord its weight would be carried by
no kink and, with a stiff EA, ring the whole line. The initial state is the shared static state
(the flexible one, EI = GJ = 0, for the flexible variant) interpolated onto the nodes and
relaxed with the ends held before the run starts at ``scenario.t_start`` (a Newton solve of
the discrete statics, :mod:`.relax`; kinetic-damping dynamic relaxation where Newton
does not converge); a pre-run is simulated as motion.

A ``[lower_end] kind = "body"`` vehicle (issue #12) rides on node 0: the node moves with the
body's equation (:mod:`tetherlab.vehicle`) with the half segment lumped onto it, in a compiled
step loop of its own; see :mod:`.body` (static start, thrust, the recorded force).

Torsion is not a degree of freedom: M_t = GJ (γ_v − γ_w)/ℓ is reported quasi-statically
(flagged in ``meta["torsion"]``). Shears come from the moments, F⊥ = t × M'/(1+ε) (§2.7),
except at the two ends, where the force is the discrete reaction of the end node.

Options (``[methods.lumped]`` or ``options=``) are declared in :data:`OPTIONS` (name, unit,
range, meaning) and checked by :func:`tetherlab.solvers.validate_options`. The time step is the
method's own stability rule (:func:`time_step`); ``[simulation] dt`` only fixes the output grid.
A static state that carries compression is refused with ``no_compression`` on (the chain cannot
carry it); a relaxation that stops at its cap, and segments that go slack during the run, are
warnings in ``result.stats.warnings`` and ``meta``.
"""

from __future__ import annotations

import logging
import math
import time as _time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.result import Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario
from tetherlab.solvers import MethodSpec
from tetherlab.solvers.lumped import relax as relaxation
from tetherlab.solvers.lumped.model import LumpedModel
from tetherlab.solvers.lumped.settings import LumpedSettings, NAME, OPTIONS, TOLERANCE, VARIANTS, models, time_step
from tetherlab.solvers.lumped.body import LumpedBody

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


def solve(
    scenario: Scenario,
    *,
    variant: str | None = None,
    options: dict[str, Any] | None = None,
    progress: bool = False,
) -> Result:
    """Run the lumped-mass method on a scenario (contract of :mod:`tetherlab.solvers`).

    Parameters
    ----------
    scenario : Scenario
    variant : {"like-for-like", "published"}, optional
        With bending (the cable's EI) or flexible as Du (default: like-for-like).
    options : dict, optional
        See :data:`OPTIONS` (validated here too, for direct calls).
    progress : bool
        Show a tqdm bar over the output times.

    Returns
    -------
    Result
        Moments and shears NaN (not modelled) in the published variant; torsion is quasi-static.
        ``result.stats``: the RK4 step used and its rule, RK4 steps (4 evaluations each), Newton
        iterations of the static start, nodes inserted and removed, set-up (static state and
        relaxation) and stepping wall times, and the warnings (relaxation stopped at its cap,
        slack segments), also in ``meta["warnings"]``.

    Raises
    ------
    SolverError
        For a step above the stability limit, a static state in compression (with
        ``no_compression``), a blow-up or NaN (with time and step).
    ScenarioError
        For unknown or bad options.
    """
    t0 = _time.perf_counter()
    model = LumpedModel.from_scenario(scenario, variant, options)
    st = model.settings
    relax_info = relaxation.relax(model) if st.relax else {"relax_time_s": 0.0, "relax_converged": False}
    body = LumpedBody(model) if scenario.lower_end_body else None
    advance = body.advance if body is not None else model.advance
    t1 = _time.perf_counter()
    times = scenario.output_times()
    interval = scenario.simulation.output_interval
    # pre-run as motion, in chunks of one output interval
    t = scenario.t_start
    while t < -1e-12:
        t = min(t + interval, 0.0)
        advance(t)
    rec = ResultRecorder(scenario.sigma())
    nodes_hist: list[int] = []
    slack = {"output_times": 0, "segments_max": 0, "min_strain": 0.0, "first_time_s": None}
    iterator: Any = times
    if progress:
        from tqdm import tqdm

        iterator = tqdm(times, desc=f"lumped[{st.variant}]", unit="out", disable=None)
    for tk in iterator:
        advance(float(tk))
        vehicle = body.series(float(tk)) if body is not None else None
        ld = model.loads(float(tk), None if vehicle is None else vehicle["tether_force_on_vehicle"])
        s_nodes = model.arc_length()
        loads = {k: ld[k] for k in ("tension", "shear_normal", "shear_binormal", "moment_normal", "moment_binormal") if k in ld}
        if st.bending:
            loads["moment_torsion"] = ld["moment_torsion"]
        rec.record(float(tk), float(s_nodes[-1]), s_nodes, model.r[: model.n].copy(), loads,
                   twist=ld["twist_nodes"], load_s=ld["s_load"], vehicle=vehicle)
        nodes_hist.append(model.n)
        if st.no_compression and ld["slack_segments"]:
            slack["output_times"] += 1
            slack["segments_max"] = max(slack["segments_max"], ld["slack_segments"])
            slack["min_strain"] = min(slack["min_strain"], ld["min_strain"])
            if slack["first_time_s"] is None:
                slack["first_time_s"] = float(tk)
    t2 = _time.perf_counter()
    warnings = model.static_notes + _run_warnings(st, relax_info, slack, len(times))
    dt_used, rule = time_step(scenario, st.variant, options)
    stats = RunStats(
        dt=model.dt_min if math.isfinite(model.dt_min) else dt_used,
        dt_rule=rule,
        time_steps=model.steps,
        nonlinear_iterations=int(relax_info.get("relax_iterations", 0)),
        function_evaluations=4 * model.steps,
        nodes_inserted=int(model.counters[0]),
        nodes_removed=int(model.counters[1]),
        setup_wall_time=t1 - t0,
        stepping_wall_time=t2 - t1,
        warnings=warnings,
    )
    if model.static is not None:
        stats.note_static(model.static.info)
    meta: dict[str, Any] = {
        "method": NAME,
        "variant": st.variant,
        "bending": st.bending,
        "torsion": "quasi-static GJ·(γ_v − γ_w)/ℓ (no torsional degree of freedom)" if st.bending else "not modelled",
        "EA_numerical": st.EA if st.EA != st.EA_cable else None,
        "EA_used_N": st.EA,
        "EA_cable_N": st.EA_cable,
        "EI_used_Nm2": st.EI,
        "dt_s": st.dt,
        "dt_limit_s": st.dt_limit,
        "omega_max_rad_s": st.omega_max,
        "safety": st.dt / st.dt_limit,
        "segments_initial": st.segments,
        "segment_length_m": st.l0,
        "damping_ratio": st.damping_ratio,
        "no_compression": st.no_compression,
        "slack": slack,
        "warnings": list(warnings),
        "nodes_initial": st.segments + 1,
        "nodes_final": model.n,
        "nodes_max": max(nodes_hist),
        **relax_info,
        **(body.meta() if body is not None else {}),
    }
    if not st.bending:
        meta["not_modelled"] = ["shear_normal", "shear_binormal", "moment_torsion", "moment_normal", "moment_binormal"]
    return rec.build(meta, stats)


def _run_warnings(st: LumpedSettings, relax_info: dict[str, Any], slack: dict[str, Any], n_out: int) -> list[str]:
    """The run's warnings: an unconverged static start, slack segments (no compression carried)."""
    out: list[str] = []
    if st.relax and not relax_info.get("relax_converged", False):
        capped = " at its cap" if relax_info.get("relax_capped") else ""
        out.append(
            f"static relaxation ({relax_info.get('relax_method')}) stopped{capped} after "
            f"{relax_info.get('relax_time_s', 0.0):g} s of pseudo-time with residual "
            f"{relax_info.get('relax_residual', math.nan):.3g} > relax_tolerance {st.relax_tolerance:g}: "
            "the run starts from an unconverged static state"
        )
    if slack["output_times"]:
        out.append(
            f"segments slack (strain < 0, no compression carried) at {slack['output_times']} of {n_out} output "
            f"times from t = {slack['first_time_s']:g} s (up to {slack['segments_max']} segments, strain down to "
            f"{slack['min_strain']:.3g}); where the true state needs compression (a stiff or short rod) "
            "the lumped chain does not represent it"
        )
    return out


METHOD = MethodSpec(
    name=NAME,
    title="M2: Du-style lumped mass (axial springs, discrete bending, RK4 at its own stability limit)",
    variants=VARIANTS,
    options=OPTIONS,
    time_step=time_step,
    tolerance=TOLERANCE,
    tolerance_note="end tensions, H and shape against the closed forms of physics.md §6: 0.5 % for the "
                   "catenaries in one and two media (N = 40, static); 1 % for the two-point cable in a current, "
                   "the tank cases (terminal angle within 0.5°), the cantilever elastica and the first string frequency",
    models=models,
    solve=solve,
    supports_body=True,
)
