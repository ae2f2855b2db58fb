"""M4: the tether as a MuJoCo 4 discrete elastic rod, with the ROV, the winch and the pool.

The scene (``models/*.xml`` plus a cable generated with :class:`mujoco.MjSpec`, see
:mod:`tetherlab.solvers.mujoco.build`) is integrated with ``integrator="discrete"`` and the
Newton solver. This module declares the method (:data:`METHOD`) and drives the scene
(:class:`~tetherlab.solvers.mujoco.tether.TetherScene`) through a scenario. Everything else
follows the common ground:

* **Time step**: ``[simulation] dt`` split into equal substeps no longer than the option
  ``dt`` (0.005 s; :mod:`tetherlab.solvers.mujoco.options` says why), a smaller
  scenario dt honoured as it is; ``result.stats`` says which step was used and why.

* **Initial state**: :func:`tetherlab.statics.static_state` sampled at the vertices, put into
  the slide ``qpos`` of a rod built straight in qpos0; a settling phase with the ends held.
* **Loads**: weight, buoyancy and Morison drag from :func:`tetherlab.loads.distributed_load`
  with the scenario's :class:`~tetherlab.loads.LoadParams`, per edge, with the MoorDyn wet
  fraction of each edge (continuous across z = 0), half to each vertex, in one compiled call
  per step (:mod:`tetherlab.solvers.mujoco.loads`) inside ``mjcb_passive``
  (:func:`passive_callback` restores the previous callback always); while a prescribed scene
  steps, that callback is a compiled C function with no Python at all
  (:mod:`tetherlab.solvers.mujoco.ccallback`, bit-identical to the Python one). MuJoCo's own gravity on the vertex bodies is cancelled by ``gravcomp`` so the net
  weight comes from ``loads.py`` alone. Added mass is lumped into the vertex masses
  (isotropic approximation of C_a ρ A, normal-only in the continuum model).
* **Axial elasticity**: the edge equality is (nearly) inextensible; each step the edge rest
  lengths are set to l0·(1 + T/EA) from the last tension, which gives the cable's EA.
* **Per-step bookkeeping** (pay-out edge, tension filter, rest lengths, vertex masses, the
  constraint rows' tension, the strain guard) is compiled: two calls per step around
  ``mj_step`` (:func:`~tetherlab.solvers.mujoco.rod.before_step`,
  :func:`~tetherlab.solvers.mujoco.rod.after_step`), bit-identical to the Python path that
  the dm_control environment and the settling phase use; the pay-out law is evaluated once
  for all step times, and the weld target of each step in one compiled call
  (:mod:`tetherlab.solvers.mujoco.target`). ``comparisons/speed_mujoco.py`` measures the full step against a bare
  ``mj_step`` on the same model.
* **Pay-out**: the edge next to the winch (below the winch stub when clamped) has a variable
  rest length ℓ(t) − Σ others; at 1.5 l it is split (new vertex inserted, model rebuilt with
  the state carried over), below 0.5 l merged (physics.md §3 rule, mujoco.md §4 approach 3).
* **Motion**: the ROV is a free body welded to a mocap target that follows
  ``scenario.motion`` (path and roll about the static lower tangent).
* **Rigid-body vehicle** (``[lower_end] kind = "body"``, docs/vehicle.md §M4,
  :mod:`tetherlab.solvers.mujoco.body`): the ROV has three world-axis slides (mass m plus the
  held half segment, armature = the added-mass diagonal) and a prescribed attitude; its
  ``external_load`` and held thrust enter in the load callback's one compiled call; the
  controller runs at its sample instants on the MuJoCo clock; it is held while the scene
  settles, then free for the last 0.5 s (with the static imbalance compensated) and stopped
  at t_start. ``tether_force_on_vehicle`` closes the body's own equation with MuJoCo's qacc
  (M ā − F_ext − F_thr), which is the end segment's force on the body proper; the pay-out
  rate of each step is taken at its midpoint (a tabulated pay-out that ends at the run's end
  does not trip the strain guard).
* **Internal loads**: tension = −efc_force of the edge-equality rows; bending moment, shear
  and torsion from the rod state (mujoco.md §2); projected with :func:`frames.project_loads`.

Failures (strain above ``max_strain``, ROV path error above ``max_path_error``, NaN) raise
:class:`~tetherlab.solvers.SolverError` with the time, the step and the value.

Moving ends (measured, fixed). Under ``integrator="discrete"`` MuJoCo's reference acceleration of
a soft equality row is aref = −(B v + K I (r + h v)) / (1 + h B + h² K I) (fitted to ``efc_aref``
to 4 digits): it uses the residual predicted at the end of the step. A straight cable whose
rest length is ramped, or whose anchor moves, carries exactly its tension (zero spurious
force at 0.05–0.4 m/s for solref dampratio 0.2–5): the step itself is consistent. The old
"+130 N at the winch" came from four defects of this module, each measured on
paper_acceleration:

1. the loads were read by an ``mj_forward`` with the rest lengths and weld target of time t
   while the state moves at ℓ̇ (predicted residual h·ℓ̇): the edge forces of that solve are
   not those of the step (+50 N at the winch at 0.03 m/s, +200 % at 0.4 m/s). They are now
   measured with the next step's parameters (:meth:`TetherScene.forward` with ``t_next``),
   which is that step's own constraint solve;
2. a mocap body has no velocity, so the weld damping resisted the vehicle speed: the ROV lagged
   B v/(K I) = 8 mm at 0.4 m/s, shortening the chord of an almost taut cable (−4 % tension);
   the target now leads by B/(K I);
3. the compliance of the edge rows (solref 5e-4) added ≈ 4 mm of length at 600 N (−3 %):
   the default is now 1e-4;
4. a rebuild read the vertex positions before refreshing the kinematics (one step stale) and
   split the growing edge at a fraction of its (lead-shortened) length: kicks of ±1 kN for
   ~50 ms after each split. Both fixed.

A 1 s settling phase also left −27 % at t = 0 (the settle is 5 s now). With these fixes the
end tensions agree with M1 within 1.2 % (vehicle) and 1.6 % (winch) over the whole run at
dt = 0.005 (60 edges, 23 rebuilds).
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import project_loads
from tetherlab.result import PROFILE_FIELDS, Result, ResultRecorder, RunStats
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import MethodSpec, SolverError
from tetherlab.solvers.mujoco.build import FLEXIBLE_FLOOR
from tetherlab.solvers.mujoco.ccallback import compiled_loads
from tetherlab.solvers.mujoco.options import NAME, OPTIONS, time_step
from tetherlab.solvers.mujoco.rod import extrapolated, rod_internal_loads
from tetherlab.solvers.mujoco.tether import TetherScene, passive_callback

__all__ = ["METHOD", "TetherScene", "passive_callback", "record_scene", "rod_internal_loads", "solve"]

FloatArray = NDArray[np.float64]

#: documented tolerance of the end tensions against the closed forms (see METHOD.tolerance_note)
TOLERANCE = 0.01


def models(scenario: Scenario, variant: str) -> frozenset[str]:
    """Every profile field: tension, shears, moments and twist come from the rod state.

    A flexible cable (EI = GJ = 0) reports zero moments and twist, which is its model.
    """
    return frozenset(PROFILE_FIELDS)


# ---------------------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------------------


def record_scene(rec: ResultRecorder, scene: TetherScene, t: float,
                 vehicle: dict[str, FloatArray] | None = None) -> dict[str, FloatArray]:
    """Measure the scene (after :meth:`TetherScene.forward`) and add one row to ``rec``.

    ``vehicle``: a body's four series at t (:meth:`ResultRecorder.record`).

    Returns
    -------
    dict
        The end-extrapolated profiles of the projected loads, keyed like
        :func:`tetherlab.frames.project_loads`.
    """
    L = scene.internal_loads()
    ell = scene.deployed_length
    loads = project_loads(L["force"], L["moment"], L["tangent"], L["twist"])
    s_load = None
    ext = {}
    for k, v in loads.items():
        s_load, ext[k] = extrapolated(L["s_edge"], v, ell)
    _, gam = extrapolated(L["s_edge"], L["twist"], ell)
    twist_v = np.interp(L["s_vertex"], s_load, gam)
    rec.record(t, ell, L["s_vertex"], L["position"], ext, twist=twist_v, load_s=s_load, vehicle=vehicle)
    return ext


def _progress_bar(progress: bool, total: int) -> Any:
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, desc=NAME, unit="step", leave=False)


def _settle(scene: TetherScene, t0: float) -> int:
    """Step with the ends held for ``settle`` seconds (towards the shared static state); the step count."""
    n_settle = round(float(scene.opts["settle"]) / scene.dt)
    for k in range(n_settle):
        scene.step(t0, hold=True)
        if not np.all(np.isfinite(scene.data.qpos)):
            raise SolverError(NAME, "non-finite state while settling", time=t0, step=-n_settle + k)
    return n_settle


#: the last part of the settling phase in which a body is free (s, at most half the settling):
#: the rod's residual end force relaxes against the body instead of the hold (the edge rows'
#: compliance adds ~1e-6 m to a straight hanging line, which a held end answers with newtons)
BODY_FREE_SETTLE = 0.5


def _settle_body(scene: TetherScene, t0: float) -> int:
    """:func:`_settle` for a body; the steps.

    Held by ``rov_hold``, then free for the last :data:`BODY_FREE_SETTLE` s, damped (rate
    ``settle_damping`` × its mass) and with the static imbalance −(F_ext + F_thr + F(0)) of the
    shared static state added (so an unbalanced body stays where it is and only the rod's own
    discrepancy moves it), then stopped at t_start with that force removed.
    """
    cp = scene.coupling
    assert cp is not None
    total = float(scene.opts["settle"])
    n_free = round(min(BODY_FREE_SETTLE, 0.5 * total) / scene.dt)
    n_settle = round(total / scene.dt)
    cp.settle_damping = float(scene.opts["settle_damping"]) * (cp.b.mass + cp.b.added_mass_z)
    thrust = cp.thrust.copy()
    for k in range(n_settle):
        if k == n_settle - n_free:
            scene.release()
            cp.thrust[:] = thrust - cp.static_imbalance(t0, scene.static.force[0])
        scene.step(t0, hold=True)
        if not np.all(np.isfinite(scene.data.qpos)):
            raise SolverError(NAME, "non-finite state while settling", time=t0, step=-n_settle + k)
    scene.release()
    cp.thrust[:] = thrust
    scene.stop_body()
    return n_settle


def _check_step(scene: TetherScene, t: float, k: int) -> float:
    """The step's edge strain, after the finiteness and strain guards."""
    opts = scene.opts
    strain = scene.step_strain()   # NaN when the state is not finite
    if not math.isfinite(strain):
        raise SolverError(NAME, "non-finite state", time=t, step=k)
    if strain > float(opts["max_strain"]):
        raise SolverError(NAME, f"edge strain {strain:.3e} exceeds max_strain = {opts['max_strain']:.1e} "
                                f"(reduce the option dt or edge_solref)", time=t, step=k)
    return strain


def _march(scene: TetherScene, rec: ResultRecorder, out_times: FloatArray, t0: float, n_steps: int,
           bar: Any) -> tuple[float, float]:
    """The time stepping from t0 over ``n_steps`` MuJoCo steps, recording at ``out_times``.

    Returns
    -------
    max_strain : float
        Largest numerical edge strain.
    max_path : float
        Largest ROV distance from its prescribed path at the output times, m.
    """
    dt = scene.dt
    max_path_error = float(scene.opts["max_path_error"])
    max_strain = max_path = 0.0
    k_out = 0
    # the pay-out law at every step time and at every measuring time (t + dt, see
    # TetherScene.forward), evaluated once: the same values as one call per step, bit for bit
    motion = scene.sc.motion
    t_step = np.array([t0 + k * dt for k in range(n_steps + 1)])
    t_meas = np.array([t + dt for t in t_step])
    ell, rate = motion.length(t_step), motion.length_rate(t_step)
    ell_m, rate_m = motion.length(t_meas), motion.length_rate(t_meas)
    scene.forward(float(t_meas[0]), length=float(ell_m[0]), length_rate=float(rate_m[0]))
    if out_times.size and abs(out_times[0] - t0) < 0.5 * dt:
        record_scene(rec, scene, float(out_times[0]))
        k_out = 1
    for k in range(1, n_steps + 1):
        t = float(t_step[k])
        scene.step(t, length=float(ell[k]), length_rate=float(rate[k]))
        if bar is not None:
            bar.update(1)
        max_strain = max(max_strain, _check_step(scene, t, k))
        while k_out < out_times.size and out_times[k_out] <= t + 0.5 * dt:
            scene.forward(float(t_meas[k]), length=float(ell_m[k]), length_rate=float(rate_m[k]))
            perr = scene.path_error()
            max_path = max(max_path, perr)
            if perr > max_path_error:
                raise SolverError(NAME, f"ROV is {perr:.4g} m from its prescribed path "
                                        f"(max_path_error = {max_path_error} m)", time=t, step=k)
            record_scene(rec, scene, float(out_times[k_out]))
            k_out += 1
    return max_strain, max_path


def _record_body(rec: ResultRecorder, scene: TetherScene, t: float, a_before: FloatArray | None,
                 t_next: float, ell: float, rate: float, final: bool = False) -> None:
    """Measure and record a body scenario at t (the state after the step that ends at t).

    The tether force on the body is M ā − F_ext − F_thr with ā the mean of the acceleration of
    the step that ends at t (``a_before``; None at t_start, where the body was held) and of the
    step that starts there (the measuring forward with the next step's parameters). At the end
    of the run (``final``) there is no next step: ā = ``a_before``, and the loads are measured
    with the pay-out continued at the last step's rate (a pay-out law that ends there does not
    kick the measurement).
    Summed over the steps, M ā is then exactly the body's momentum change (the trapezoid
    rule on every step's outputs gives Σ M (v⁺ − v) up to ¼ h² of the end jerk).
    """
    cp = scene.coupling
    assert cp is not None
    scene.forward(t_next, length=ell, length_rate=rate)
    a_after = scene.body_acceleration()
    if final and a_before is not None:
        acc = a_before
    else:
        acc = a_after if a_before is None else 0.5 * (a_before + a_after)
    pos, vel = scene.body_state()
    teth = cp.tether_force(t, pos, vel, acc)
    record_scene(rec, scene, t, vehicle={"vehicle_position": pos, "vehicle_velocity": vel,
                                         "thrust": cp.thrust.copy(), "tether_force_on_vehicle": teth})


def _march_body(scene: TetherScene, rec: ResultRecorder, out_times: FloatArray, t0: float, n_steps: int,
                bar: Any) -> float:
    """:func:`_march` for a body scenario (the controller runs in :meth:`TetherScene.step`): the vehicle series.

    Returns
    -------
    float
        Largest numerical edge strain.
    """
    dt = scene.dt
    max_strain = 0.0
    k_out = 0
    motion = scene.sc.motion
    t_step = np.array([t0 + k * dt for k in range(n_steps + 1)])
    t_meas = np.array([t + dt for t in t_step])
    # the pay-out rate of each step at its midpoint (a step's mean rate; at the end of a
    # tabulated pay-out the rate at the step's end, 0, would offset the growing edge's
    # rest-length lead by h ℓ̇ and trip the strain guard)
    ell, rate = motion.length(t_step), motion.length_rate(t_step - 0.5 * dt)
    ell_m, rate_m = motion.length(t_meas), motion.length_rate(t_meas - 0.5 * dt)
    scene.release()
    if out_times.size and abs(out_times[0] - t0) < 0.5 * dt:
        _record_body(rec, scene, float(out_times[0]), None, float(t_meas[0]), float(ell_m[0]), float(rate_m[0]))
        k_out = 1
    else:
        scene.forward(float(t_meas[0]), length=float(ell_m[0]), length_rate=float(rate_m[0]))
    for k in range(1, n_steps + 1):
        t = float(t_step[k])
        scene.step(t, length=float(ell[k]), length_rate=float(rate[k]))
        if bar is not None:
            bar.update(1)
        max_strain = max(max_strain, _check_step(scene, t, k))   # the controller ran in step()
        while k_out < out_times.size and out_times[k_out] <= t + 0.5 * dt:
            if k == n_steps:
                _record_body(rec, scene, float(out_times[k_out]), scene.body_acceleration(), t + dt,
                             float(ell[k]) + dt * float(rate[k]), float(rate[k]), final=True)
            else:
                _record_body(rec, scene, float(out_times[k_out]), scene.body_acceleration(), float(t_meas[k]),
                             float(ell_m[k]), float(rate_m[k]))
            k_out += 1
    return max_strain


def _warnings(scene: TetherScene) -> list[str]:
    """What the user should see in the Result: the shared static state's own warnings (e.g. a
    relaxation fallback; it is the initial shape) and M4's modelling substitutions."""
    p = scene.params
    out = [str(w) for w in scene.static.info.get("warnings", [])]
    out += [f"{name} = {value:g} N·m² is modelled as {FLEXIBLE_FLOOR:g} N·m² in MuJoCo's rod (it needs positive "
            f"moduli)" for name, value in (("EI", p.bending_stiffness), ("GJ", p.torsional_stiffness))
            if value < FLEXIBLE_FLOOR]
    return out


def solve(scenario: Scenario, *, variant: str | None = None, options: dict[str, Any] | None = None,
          progress: bool = False) -> Result:
    """Run the MuJoCo scene on a scenario.

    Parameters
    ----------
    scenario : Scenario
    variant : str, optional
        Only ``"default"``.
    options : dict, optional
        ``METHOD.options`` (validated by :func:`tetherlab.solvers.run`; checked again by
        :class:`TetherScene` when called directly).
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    Result
        With ``result.stats``: the MuJoCo step used and its rule, the mj_step calls of the
        stepping phase (``time_steps``; the settling steps are in ``meta["settle_steps"]``),
        MuJoCo's solver iterations, the load evaluations (``function_evaluations``: one per
        mj_step and one per measuring mj_forward), the vertices inserted/removed by pay-out
        and the rebuilds, set-up (statics, compilation, settling) and stepping wall times.

    Raises
    ------
    SolverError
        Edge strain above ``max_strain``, ROV path error above ``max_path_error``, non-finite state.
    """
    if variant not in (None, "default"):
        raise ScenarioError(scenario.source, f"{NAME} variant", variant, "one of ['default']")
    wall0 = _time.perf_counter()
    scene = TetherScene(scenario, options)
    dt = scene.dt
    _, dt_rule = time_step(scenario, "default", scene.opts)
    rec = ResultRecorder(scenario.sigma())
    out_times = scenario.output_times()
    t0 = scenario.t_start
    n_steps = math.ceil((scenario.simulation.duration - t0) / dt - 1e-9)
    bar = _progress_bar(progress, n_steps)
    with passive_callback(scene.callback):
        n_settle = _settle(scene, t0) if scene.coupling is None else _settle_body(scene, t0)
        scene.cb_time = 0.0
        scene.cb_calls = 0
        settle_iterations = scene.newton_iterations
        if scene.coupling is None:
            with compiled_loads(scene) as compiled:   # the load callback without Python per mj_step
                step_wall0 = _time.perf_counter()     # (its compilation, once per process, is set-up)
                max_strain, max_path = _march(scene, rec, out_times, t0, n_steps, bar)
        else:
            compiled = False
            step_wall0 = _time.perf_counter()
            max_strain, max_path = _march_body(scene, rec, out_times, t0, n_steps, bar), 0.0
        step_wall = _time.perf_counter() - step_wall0
    if bar is not None:
        bar.close()
    if not rec.rows:
        raise SolverError(NAME, "no output time inside the simulated interval")
    stats = RunStats(
        dt=dt,
        dt_rule=dt_rule,
        time_steps=scene.mj_steps - n_settle,
        nonlinear_iterations=scene.newton_iterations - settle_iterations,
        function_evaluations=scene.cb_calls,
        nodes_inserted=scene.nodes_inserted,
        nodes_removed=scene.nodes_removed,
        rebuilds=scene.rebuilds,
        setup_wall_time=step_wall0 - wall0,
        stepping_wall_time=step_wall,
        warnings=_warnings(scene),
    )
    stats.note_static(scene.static.info)
    steps = max(n_steps, 1)
    meta = {
        "method": NAME,
        "vertices": scene.layout.n_vertices,
        "options": dict(scene.opts),
        "substeps": scene.substeps,
        "settle_steps": n_settle,
        "max_edge_strain": max_strain,
        "max_path_error_m": max_path,
        "steps_per_second": steps / max(step_wall, 1e-12),
        "real_time_factor": (scenario.simulation.duration - t0) / max(step_wall, 1e-12),
        # the compiled callback is not timed (NaN): only the Python one's share is measured
        "callback_compiled": compiled,
        "callback_share": math.nan if compiled else scene.cb_time / max(step_wall, 1e-12),
        "callback_us_per_call": math.nan if compiled else 1e6 * scene.cb_time / max(scene.cb_calls, 1),
        "EI_model": scene.EI_model,
        "GJ_model": scene.GJ_model,
        "notes": "added mass lumped isotropically into vertex masses; twist reference frames re-initialised at rebuilds",
        "wall_time_total_s": _time.perf_counter() - wall0,
    }
    result = rec.build(meta, stats)
    if scene.coupling is not None:
        from tetherlab.result import lower_end_force

        # the body's own tether force against the end segment's (the other methods' F(0))
        result.meta["tether_force_on_vehicle"] = "M a - F_ext - F_thr, a = MuJoCo's qacc around each output"
        result.meta["tether_force_vs_end_segment_N"] = float(np.max(np.linalg.norm(
            result.tether_force_on_vehicle - lower_end_force(result), axis=1)))
    return result


METHOD = MethodSpec(
    name=NAME,
    title="M4: MuJoCo 4 discrete elastic rod (1D flex) with the ROV, the winch and the pool",
    variants=("default",),
    options=OPTIONS,
    time_step=time_step,
    tolerance=TOLERANCE,
    tolerance_note="end tensions against the closed-form catenaries (physics.md §6.1): 0.5 % in air at 41 "
                   "vertices, 1 % across the waterline where the medium switches inside an edge; static cases",
    models=models,
    solve=solve,
    supports_body=True,
)
