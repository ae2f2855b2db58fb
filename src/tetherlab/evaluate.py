"""One evaluation stack for ``compare`` and ``bench``: the reference, the scores, the formatter.

Everything that judges a :class:`~tetherlab.result.Result` lives here, once:

* :class:`Reference` — the one reference type, on a (time, σ) grid: a closed form
  (:func:`closed_form_reference`, from :func:`tetherlab.reference.reference_for`), the converged
  solution (:func:`converged_reference`) or another method's Result (:func:`result_reference`).
* **The converged-reference rule** (physics.md §8.1): M1 (:data:`CONVERGED_METHOD`) on the
  scenario at its own N and output grid with the time step divided by :data:`REFINEMENT`
  (one refinement, Δt/4, for every caller). It is cached on disk (:func:`cache_dir`), keyed by
  the sha256 of the resolved scenario content, these settings, the tetherlab version and the
  source of every module the solution depends on (:func:`reference_key`). Its accuracy,
  measured on ``paper_acceleration`` (N = 20, 10 s) against M1 at Δt/8: 6.4e-5 in the max
  relative end tension and 2.9e-5 m RMS in shape (M1 at Δt itself: 2.9e-4 and 5.3e-5 m), so it
  resolves differences down to ~1e-4, below every declared tolerance but M1's own (1e-4). M1's
  time convergence there is below first order (the pay-out), so a finer refinement buys little.
* **The error metrics** (:func:`score`), one definition each, free ends handled once:

  - ``tension_error`` — max over the scored samples and both ends of |T − T_ref| / d, with
    d = |T_ref| at a loaded end and d = max(|T_ref(0)|, |T_ref(ℓ)|) at a free end (where
    |T_ref| ≤ :data:`FREE_END_FRACTION` of the larger end tension: the tank's lower end);
  - ``shape_error`` — RMS over the samples and σ of |r − r_ref|, m;
  - ``tension_max`` / ``tension_rms`` — max and RMS of |T − T_ref| over the samples and σ, N;
  - the vehicle metrics (:func:`vehicle_scores`, issue #12; NaN where the reference has no
    vehicle series): ``vehicle_position_error`` — max over the samples of |r_v − r_v,ref|, m;
    ``vehicle_depth_error`` — max of |z_v − z_v,ref|, m; ``tether_force_error`` — max over the
    samples of |F − F_ref| / d for the tether's pull on the vehicle (``tether_force_on_vehicle``),
    d = |F_ref| or, where |F_ref| ≤ :data:`FREE_END_FRACTION` of the larger reference end
    tension (a slack or free end), that end tension (the tension rule), and ``tether_force_max``
    = max |F − F_ref|, N; ``thrust_error`` — max |F_thr − F_thr,ref| / max |F_thr,ref| (the
    largest reference thrust: the thrust crosses zero), only when both model thrust, and
    ``thrust_max`` = max |F_thr − F_thr,ref|, N.

  The *scored samples* are the output times where the reference holds (``Reference.valid``);
  a steady closed form (``Reference.average``) is compared with the mean of the Result over
  that window (the closed forms' contract, :attr:`tetherlab.reference.Reference.window`),
  otherwise every time counts and the worst one sets the max.
* The Fig. 9 metric of the tank test (:func:`observation_errors`, physics.md §7.2 C).
* **The formatter** (:func:`fmt`, :func:`percent`, :func:`markdown_table`, :func:`csv_text`)
  and the run statistics shown by both tables (:func:`stats_cells`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.reference import TANK_AVERAGE_WINDOW, reference_for
from tetherlab.result import LOAD_FIELDS, VEHICLE_FIELDS, Result, load_result
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: the method of the converged reference (physics.md §8.1)
CONVERGED_METHOD: str = "shooting"
#: the one Δt refinement of the converged reference over the scenario's [simulation] dt
REFINEMENT: int = 4
#: an end whose reference tension is at most this fraction of the larger end tension is free
FREE_END_FRACTION: float = 1e-9
#: averaging window of the tank test's error metric (physics.md §7.2 C: the final 10 s), s
STEADY_WINDOW: float = TANK_AVERAGE_WINDOW
#: environment variable naming the cache folder (default ``./logs/.cache``)
CACHE_ENV: str = "TETHERLAB_CACHE"
#: modules that do not change a solution (presentation and evaluation): left out of the code hash
NOT_IN_CODE_HASH: frozenset[str] = frozenset(
    {"compare.py", "bench.py", "figures.py", "evaluate.py", "cli.py", "rerun_log.py", "mujoco_env.py",
     "runner.py", "regression.py", "bench_report.py", "observations.py", "presentation.py", "resources.py",
     "vehicle_report.py", "_rerun_vehicle.py"}
)
#: the loads reported at the ends, with units
END_QUANTITIES: tuple[tuple[str, str], ...] = (
    ("tension", "N"),
    ("shear_normal", "N"),
    ("shear_binormal", "N"),
    ("moment_torsion", "N·m"),
    ("moment_normal", "N·m"),
    ("moment_binormal", "N·m"),
)
#: the metrics every score reports (bench sweeps, regression baselines)
METRICS: tuple[str, ...] = ("tension_error", "shape_error")
#: the vehicle metrics of a score (:func:`vehicle_scores`; NaN without reference vehicle series)
VEHICLE_METRICS: tuple[str, ...] = ("vehicle_position_error", "vehicle_depth_error", "tether_force_error",
                                    "tether_force_max", "thrust_error", "thrust_max")

Runner = Callable[..., Result]


# ---------------------------------------------------------------------------------------
# the reference
# ---------------------------------------------------------------------------------------


@dataclass
class Reference:
    """A reference on a (time, σ) grid.

    Attributes
    ----------
    name : str
        What it is (``"closed form: …"``, ``"converged shooting (dt = 0.025 s)"``, ``"method x"``).
    kind : {"closed_form", "converged", "method"}
    time : ndarray, shape (nt,)
        s.
    sigma : ndarray, shape (ns,)
    fields : dict of ndarray, each shape (nt, ns)
        At least ``tension`` (N); any of the six loads and ``force_magnitude`` where defined.
    position : ndarray, shape (nt, ns, 3), or None
        m.
    valid : ndarray of bool, shape (nt,)
        Times at which the reference holds (a steady closed form: its window only).
    average : bool
        Compare the mean of a Result over the valid times (a steady closed form), not each time.
    scalars : dict
        Named scalars (H, sag, … for a closed form; ``dt``, ``wall_time_s`` for a converged one).
    vehicle : dict of ndarray, each shape (nt, 3)
        The reference's vehicle series where it has them (:data:`tetherlab.result.VEHICLE_FIELDS`;
        a Result's: those not all NaN; a closed form's: its shape at s = 0 and, where it defines
        the tension, the pull T(0) t(0)).
    """

    name: str
    kind: str
    time: FloatArray
    sigma: FloatArray
    fields: dict[str, FloatArray]
    position: FloatArray | None = None
    valid: NDArray[np.bool_] | None = None
    average: bool = False
    scalars: dict[str, float] = field(default_factory=dict)
    vehicle: dict[str, FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.valid is None:
            self.valid = np.ones(self.time.shape, dtype=bool)

    @property
    def closed_form(self) -> bool:
        """True for a closed form (the methods' documented tolerances apply)."""
        return self.kind == "closed_form"

    @property
    def scored_times(self) -> FloatArray:
        """The valid output times, s."""
        return self.time[np.asarray(self.valid, dtype=bool)]


#: reference field names → Result field names (where they differ)
_REFERENCE_FIELD_NAMES: dict[str, str] = {"resultant_force": "force_magnitude"}


def closed_form_reference(scenario: Scenario, time: FloatArray | None = None, sigma: FloatArray | None = None,
                          ref: Any = None) -> Reference | None:
    """The closed form of :func:`tetherlab.reference.reference_for` on a grid, or None.

    Every field the closed form defines (``tension`` always; ``position``, ``resultant_force``
    → ``force_magnitude`` … where defined) is evaluated at s = σ ℓ(t). It holds over its window
    (the whole run for static cases, the final 10 s of the tank test) and is compared with the
    mean of a Result over that window (``average``).

    Parameters
    ----------
    scenario : Scenario
    time, sigma : ndarray, optional
        The grid (default: the scenario's output times and σ grid).
    ref : tetherlab.reference.Reference, optional
        Default: ``reference_for(scenario)``.
    """
    ref = ref if ref is not None else reference_for(scenario)
    if ref is None:
        return None
    time = scenario.output_times() if time is None else np.asarray(time, dtype=float)
    sigma = scenario.sigma() if sigma is None else np.asarray(sigma, dtype=float)
    s = np.outer(scenario.motion.length(time), sigma)
    fields: dict[str, FloatArray] = {}
    position = None
    for key, fn in ref.fields.items():
        vals = np.array([np.asarray(fn(row), dtype=float) for row in s])
        if key == "position":
            position = vals
        else:
            fields[_REFERENCE_FIELD_NAMES.get(key, key)] = vals
    lo, hi = ref.window
    eps = 1e-9 * max(1.0, float(np.max(np.abs(time)))) if time.size else 0.0
    valid = (time >= lo - eps) & (time <= hi + eps)
    vehicle = _closed_form_vehicle(ref, scenario.motion.length(time), position)
    scalars = {k: float(v) for k, v in ref.scalars.items()}
    return Reference(name=f"closed form: {ref.description}", kind="closed_form", time=time, sigma=sigma, fields=fields,
                     position=position, valid=valid, average=True, scalars=scalars, vehicle=vehicle)


#: step of the one-sided tangent of a closed form's shape at s = 0, share of ℓ
_TANGENT_STEP: float = 1e-4


def _closed_form_vehicle(ref: Any, length: FloatArray, position: FloatArray | None) -> dict[str, FloatArray]:
    """A closed form's vehicle series: ``vehicle_position`` = its shape at s = 0 and, for a
    flexible closed form (tension and shape defined), ``tether_force_on_vehicle`` = T(0) t(0), the
    tangent by the one-sided second-order difference over :data:`_TANGENT_STEP` ℓ (error ~1e-8)."""
    if position is None:
        return {}
    out = {"vehicle_position": position[:, 0].copy()}
    if "tension" in ref.fields and "position" in ref.fields:
        force = np.empty((length.size, 3))
        for i, ell in enumerate(np.asarray(length, dtype=float)):
            h = _TANGENT_STEP * ell
            p = np.asarray(ref.fields["position"](np.array([0.0, h, 2.0 * h])), dtype=float)
            d = -3.0 * p[0] + 4.0 * p[1] - p[2]
            force[i] = float(np.asarray(ref.fields["tension"](np.array([0.0])), dtype=float)[0]) * d / np.linalg.norm(d)
        out["tether_force_on_vehicle"] = force
    return out


def result_reference(result: Result, time: FloatArray | None = None, sigma: FloatArray | None = None, *,
                     name: str | None = None, kind: str = "method") -> Reference:
    """A Result (converged, or another method's) as the Reference: every modelled load, |F|, shape.

    Scored at every time (no averaging). ``time``/``sigma`` default to the Result's own grid.
    """
    r = resample(result, result.time if time is None else time, result.sigma if sigma is None else sigma)
    fields = {n: getattr(r, n) for n in LOAD_FIELDS if n not in r.not_modelled}
    fields["force_magnitude"] = r.force_magnitude()
    stats = _stats_dict(result)
    dt = stats.get("dt", result.meta.get("settings", {}).get("dt", float("nan")))
    vehicle = {n: getattr(r, n) for n in VEHICLE_FIELDS if _has(r, n)}
    scalars = {"dt": float(dt), "wall_time_s": float(result.meta.get("wall_time_s", float("nan")))}
    return Reference(name=name or f"method {result.method}", kind=kind, time=r.time, sigma=r.sigma, fields=fields,
                     position=r.position, scalars=scalars, vehicle=vehicle)


# ---------------------------------------------------------------------------------------
# grids
# ---------------------------------------------------------------------------------------


def _interp_time(t_new: FloatArray, t: FloatArray, data: FloatArray) -> FloatArray:
    """Linear interpolation along axis 0 (time) of an array of any trailing shape."""
    if t.shape == t_new.shape and np.allclose(t, t_new, rtol=0, atol=1e-12):
        return data.copy()
    flat = data.reshape(t.size, -1)
    out = np.empty((t_new.size, flat.shape[1]))
    for j in range(flat.shape[1]):
        out[:, j] = np.interp(t_new, t, flat[:, j])
    return out.reshape((t_new.size,) + data.shape[1:])


def _interp_sigma(s_new: FloatArray, s: FloatArray, data: FloatArray) -> FloatArray:
    """Linear interpolation along axis 1 (σ) of a (nt, ns, ...) array."""
    if s.shape == s_new.shape and np.allclose(s, s_new, rtol=0, atol=1e-12):
        return data.copy()
    moved = np.moveaxis(data, 1, -1)
    flat = moved.reshape(-1, s.size)
    out = np.array([np.interp(s_new, s, row) for row in flat])
    return np.moveaxis(out.reshape(moved.shape[:-1] + (s_new.size,)), -1, 1)


def resample(result: Result, time: FloatArray, sigma: FloatArray) -> Result:
    """A Result on another (time, σ) grid, by linear interpolation in σ, then in time (a copy
    when the grids already agree).

    Parameters
    ----------
    result : Result
    time : ndarray, shape (nt,)
        Must lie inside the Result's time span (no extrapolation), s.
    sigma : ndarray, shape (ns,)

    Raises
    ------
    ValueError
        If ``time`` reaches outside the Result's output times.
    """
    time = np.asarray(time, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(result.time))))
    if time.size and (time.min() < result.time[0] - tol or time.max() > result.time[-1] + tol):
        raise ValueError(
            f"{result.method}: output times {result.time[0]:g}…{result.time[-1]:g} s do not cover {time.min():g}…{time.max():g} s"
        )
    kw: dict[str, Any] = {}
    for name in ("length", "wet_length", "entry_angle"):
        kw[name] = _interp_time(time, result.time, getattr(result, name))
    kw["position"] = _interp_time(time, result.time, _interp_sigma(sigma, result.sigma, result.position))
    for name in LOAD_FIELDS + ("twist",):
        kw[name] = _interp_time(time, result.time, _interp_sigma(sigma, result.sigma, getattr(result, name)))
    for name in VEHICLE_FIELDS:  # (nt, 3), world frame; all NaN (absent, not modelled) stays all NaN
        kw[name] = _interp_time(time, result.time, getattr(result, name))
    out = Result(time=time, sigma=sigma, meta=dict(result.meta), **kw)
    if getattr(result, "stats", None) is not None:
        out.stats = result.stats  # type: ignore[attr-defined]
    return out


def common_grid(scenario: Scenario, results: Sequence[Result]) -> tuple[FloatArray, FloatArray]:
    """The scenario's output times inside every Result's span, and its σ grid."""
    t = scenario.output_times()
    if results:
        lo = max(float(r.time[0]) for r in results)
        hi = min(float(r.time[-1]) for r in results)
        t = t[(t >= lo - 1e-9) & (t <= hi + 1e-9)]
    return t, scenario.sigma()


# ---------------------------------------------------------------------------------------
# the converged reference and its cache
# ---------------------------------------------------------------------------------------


def converged_overrides(scenario: Scenario, refinement: int = REFINEMENT) -> dict[str, Any]:
    """Scenario overrides of the converged-reference run: [simulation] dt / ``refinement``."""
    return {"simulation": {"dt": scenario.simulation.dt / refinement}}


def converged_name(scenario: Scenario, refinement: int = REFINEMENT) -> str:
    """Human-readable name of the converged reference of a scenario."""
    sim = scenario.simulation
    return f"converged {CONVERGED_METHOD} (N = {sim.segments}, dt = {sim.dt / refinement:g} s = dt/{refinement})"


def cache_dir() -> Path:
    """The cache folder: ``$TETHERLAB_CACHE`` if set, else ``./logs/.cache`` (current directory)."""
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path("logs") / ".cache"


_CODE_HASH: str | None = None


def code_hash() -> str:
    """sha256 over the source of every tetherlab module a solution depends on (the solver
    package and the physics it imports; presentation and evaluation modules left out)."""
    global _CODE_HASH
    if _CODE_HASH is None:
        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            rel = p.relative_to(root).as_posix()
            if rel in NOT_IN_CODE_HASH:
                continue
            h.update(rel.encode())
            h.update(p.read_bytes())
        _CODE_HASH = h.hexdigest()
    return _CODE_HASH


def reference_key(scenario: Scenario, refinement: int = REFINEMENT) -> str:
    """Cache key of the converged reference: sha256 of the resolved scenario content, the
    reference settings, the tetherlab version and :func:`code_hash`."""
    from tetherlab import __version__

    payload = {
        "scenario": scenario.raw,
        "settings": {"method": CONVERGED_METHOD, "variant": None, "refinement": refinement},
        "version": __version__,
        "code": code_hash(),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def _cache_path(scenario: Scenario, refinement: int) -> Path:
    return cache_dir() / "references" / f"{scenario.name}-{reference_key(scenario, refinement)[:32]}.npz"


def cached_reference(scenario: Scenario, refinement: int = REFINEMENT) -> Result | None:
    """The cached converged reference of this scenario, or None (absent or unreadable)."""
    path = _cache_path(scenario, refinement)
    if not path.is_file():
        return None
    try:
        res = load_result(path)
    except Exception as exc:  # noqa: BLE001 -- a damaged cache entry is recomputed, never trusted
        log.warning("ignoring unreadable cached reference %s: %s", path, exc)
        return None
    res.meta["reference_cache"] = str(path)
    return res


def store_reference(scenario: Scenario, result: Result, refinement: int = REFINEMENT) -> Path | None:
    """Write a converged reference to the cache (atomically); None when the folder is not writable."""
    result.meta["reference_refinement"] = refinement
    try:
        return result.save(_cache_path(scenario, refinement))
    except OSError as exc:
        log.warning("could not cache the converged reference: %s", exc)
        return None


def converged_reference(scenario: Scenario, refinement: int = REFINEMENT, *, runner: Runner | None = None,
                        use_cache: bool = True) -> Result:
    """The converged reference of physics.md §8.1: M1 at Δt / ``refinement``, from the cache
    or computed (and then cached).

    Raises
    ------
    SolverError
        If the refined run fails.
    """
    if use_cache:
        hit = cached_reference(scenario, refinement)
        if hit is not None:
            return hit
    if runner is None:
        from tetherlab.solvers import run as runner
    result = runner(scenario.override(converged_overrides(scenario, refinement)), CONVERGED_METHOD)
    result.meta["reference_refinement"] = refinement
    if use_cache:
        store_reference(scenario, result, refinement)
    return result


def reference_for_scenario(scenario: Scenario, mode: str = "auto", *, runner: Runner | None = None) -> Reference | None:
    """The reference of a scenario on its own output grid: the closed form when there is one
    (``auto``/``closed``), else the converged reference (``auto``/``converged``); None for ``none``."""
    if mode in ("auto", "closed"):
        ref = closed_form_reference(scenario)
        if ref is not None or mode == "closed":
            return ref
    if mode in ("auto", "converged"):
        res = converged_reference(scenario, runner=runner)
        return result_reference(res, scenario.output_times(), scenario.sigma(), name=converged_name(scenario), kind="converged")
    return None


# ---------------------------------------------------------------------------------------
# scores
# ---------------------------------------------------------------------------------------


@dataclass
class Score:
    """One Result against a Reference (definitions: module docstring).

    Attributes
    ----------
    tension_error : float
        Max relative end-tension error (1).
    shape_error : float
        RMS position error, m (NaN without a reference shape).
    tension_max, tension_rms : float
        Max and RMS of |T − T_ref| over the samples and σ, N.
    tolerance : float
        The method's documented tolerance (NaN: none).
    within : bool or None
        ``tension_error <= tolerance`` against a closed form; None when no verdict applies.
    vehicle_position_error, vehicle_depth_error : float
        Max |r_v − r_v,ref| and max |z_v − z_v,ref| over the samples, m.
    tether_force_error, tether_force_max : float
        The tether's pull on the vehicle: max relative error (1) and max |F − F_ref|, N.
    thrust_error, thrust_max : float
        Max |F_thr − F_thr,ref| relative to the largest reference thrust (1), and in N.

    The vehicle metrics are NaN where the reference (or the Result) lacks the series.
    """

    tension_error: float
    shape_error: float
    tension_max: float
    tension_rms: float
    tolerance: float = float("nan")
    within: bool | None = None
    vehicle_position_error: float = float("nan")
    vehicle_depth_error: float = float("nan")
    tether_force_error: float = float("nan")
    tether_force_max: float = float("nan")
    thrust_error: float = float("nan")
    thrust_max: float = float("nan")

    @property
    def end_tension_error(self) -> float:
        """Alias of ``tension_error``."""
        return self.tension_error

    @property
    def position_rms(self) -> float:
        """Alias of ``shape_error``, m."""
        return self.shape_error


def end_tension_error(tension: FloatArray, reference: FloatArray) -> float:
    """Max over samples and both ends of |T − T_ref| / d (free ends: module docstring).

    Parameters
    ----------
    tension, reference : ndarray, shape (n, ns)
        N.
    """
    if tension.size == 0:
        return float("nan")
    ends = [0, -1]
    t, tr = tension[:, ends], reference[:, ends]
    scale = np.max(np.abs(tr), axis=1, keepdims=True)
    denom = np.where(np.abs(tr) > FREE_END_FRACTION * scale, np.abs(tr), scale)
    return float(np.max(np.abs(t - tr) / denom))


def _has(result: Result, name: str) -> bool:
    return name not in result.not_modelled and not bool(np.all(np.isnan(getattr(result, name))))


def tether_force_error(force: FloatArray, reference: FloatArray, end_tension: FloatArray) -> float:
    """Max over samples of |F − F_ref| / d, d = |F_ref|, or at a slack or free end (|F_ref| ≤
    :data:`FREE_END_FRACTION` × the larger reference end tension) that end tension.

    Parameters
    ----------
    force, reference : ndarray, shape (n, 3)
        The tether's pull on the vehicle, N.
    end_tension : ndarray, shape (n,)
        The larger of |T_ref(0)| and |T_ref(ℓ)| at each sample, N.
    """
    if force.size == 0:
        return float("nan")
    mag = np.linalg.norm(reference, axis=1)
    scale = np.abs(np.asarray(end_tension, dtype=float))
    denom = np.where(mag > FREE_END_FRACTION * scale, mag, scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.max(np.linalg.norm(force - reference, axis=1) / denom))


def vehicle_scores(result: Result, reference: Reference) -> dict[str, float]:
    """The vehicle metrics (:data:`VEHICLE_METRICS`, module docstring) of a Result already on the
    reference's grid, over the scored samples (their mean for an averaging reference).

    Returns
    -------
    dict
        metric -> value; NaN where the Result or the reference lacks the series.
    """
    out = {m: float("nan") for m in VEHICLE_METRICS}
    v = np.asarray(reference.valid, dtype=bool)
    if not np.any(v) or not result.has_vehicle_series():
        return out

    def pair(name: str) -> tuple[FloatArray, FloatArray] | None:
        ref = reference.vehicle.get(name)
        if ref is None or not _has(result, name) or np.all(np.isnan(ref)):
            return None
        a, b = getattr(result, name)[v], ref[v]
        return (a.mean(axis=0, keepdims=True), b.mean(axis=0, keepdims=True)) if reference.average else (a, b)

    if (p := pair("vehicle_position")) is not None:
        out["vehicle_position_error"] = float(np.max(np.linalg.norm(p[0] - p[1], axis=1)))
        out["vehicle_depth_error"] = float(np.max(np.abs(p[0][:, 2] - p[1][:, 2])))
    if (p := pair("tether_force_on_vehicle")) is not None:
        Tr = reference.fields["tension"][v][:, [0, -1]]
        Tr = Tr.mean(axis=0, keepdims=True) if reference.average else Tr
        out["tether_force_error"] = tether_force_error(p[0], p[1], np.max(np.abs(Tr), axis=1))
        out["tether_force_max"] = float(np.max(np.linalg.norm(p[0] - p[1], axis=1)))
    if (p := pair("thrust")) is not None:
        d = np.linalg.norm(p[0] - p[1], axis=1)
        scale = float(np.max(np.linalg.norm(p[1], axis=1)))
        out["thrust_max"] = float(np.max(d))
        out["thrust_error"] = float(np.max(d) / scale) if scale > 0 else (0.0 if np.max(d) == 0 else float("inf"))
    return out


def score(result: Result, reference: Reference, tolerance: float = float("nan")) -> Score:
    """Score a Result against a reference (put on the reference's grid first).

    Raises
    ------
    ValueError
        If the Result does not cover the reference's times, or no time is valid.
    """
    r = resample(result, reference.time, reference.sigma)
    v = np.asarray(reference.valid, dtype=bool)
    if not np.any(v):
        raise ValueError(f"no output time of {result.method} where the reference holds")
    T, Tr = r.tension[v], reference.fields["tension"][v]
    P = r.position[v]
    Pr = reference.position[v] if reference.position is not None else None
    if reference.average:
        T, Tr, P = T.mean(axis=0, keepdims=True), Tr.mean(axis=0, keepdims=True), P.mean(axis=0, keepdims=True)
        Pr = Pr.mean(axis=0, keepdims=True) if Pr is not None else None
    d = T - Tr
    shape = float(np.sqrt(np.mean(np.linalg.norm(P - Pr, axis=-1) ** 2))) if Pr is not None else float("nan")
    err = end_tension_error(T, Tr)
    within = bool(err <= tolerance) if reference.closed_form and math.isfinite(tolerance) else None
    return Score(tension_error=err, shape_error=shape, tension_max=float(np.max(np.abs(d))),
                 tension_rms=float(np.sqrt(np.mean(d**2))), tolerance=tolerance, within=within,
                 **vehicle_scores(r, reference))


def pairwise_differences(results: Mapping[str, Result], rms: bool = False) -> dict[tuple[str, str], float]:
    """max |T_a − T_b| (or, with ``rms``, the RMS of T_a − T_b) for every ordered pair (a ≠ b) of
    Results on one grid, N."""
    out: dict[tuple[str, str], float] = {}
    for a, ra in results.items():
        for b, rb in results.items():
            if a != b:
                d = ra.tension - rb.tension
                out[(a, b)] = float(np.sqrt(np.mean(d**2)) if rms else np.max(np.abs(d)))
    return out


def observation_values(result: Result, points: Sequence[float], quantity: str = "tension") -> FloatArray:
    """A quantity over time at distances ``points`` (m) from the lower end; shape (nt, npoints)."""
    return np.stack([result.at_arc_length(quantity, float(s), "lower") for s in points], axis=1)


def observation_errors(result: Result, points: Sequence[float], reference_values: Sequence[float], *,
                       quantity: str = "tension", window: float = STEADY_WINDOW) -> FloatArray:
    """The paper's tank-test error per point: |mean over the final window of q(s_k) − q_ref(s_k)| / q_ref(s_k).

    Parameters
    ----------
    result : Result
    points : sequence of float
        Distances from the free (lower) end, m.
    reference_values : sequence of float
        Closed-form value at each point, N.
    quantity : str
        ``tension`` or ``force_magnitude`` (the clamped rig's gauges read |F|).
    window : float
        Averaging window at the end of the run, s (physics.md §7.2 C: 10 s).

    Returns
    -------
    ndarray, shape (npoints,)
    """
    vals = observation_values(result, points, quantity)
    sel = result.time >= result.time[-1] - window - 1e-9
    ref = np.asarray(reference_values, dtype=float)
    return np.abs(vals[sel].mean(axis=0) - ref) / np.abs(ref)


# ---------------------------------------------------------------------------------------
# what a method declares, what a run reports
# ---------------------------------------------------------------------------------------


def method_tolerance(method: str) -> tuple[float, str]:
    """(documented tolerance, what it is on) from the method's declaration; (NaN, "") without one."""
    try:
        from tetherlab.solvers import method_spec

        spec = method_spec(method)
    except Exception:  # noqa: BLE001 -- an unknown or undeclared method has no tolerance
        return float("nan"), ""
    return float(spec.tolerance), str(getattr(spec, "tolerance_note", ""))


def declared_time_step(scenario: Scenario, method: str, variant: str | None = None,
                       options: Mapping[str, Any] | None = None) -> tuple[float, str] | None:
    """The time step a method declares it will use on a scenario, before solving: (dt in s, rule);
    None when the method has no declaration or refuses the options (its run then says why)."""
    try:
        from tetherlab.solvers import method_spec, validate_options

        spec = method_spec(method)
        opts = validate_options(spec, {**scenario.method_options(method), **dict(options or {})}, scenario.source)
        dt, rule = spec.time_step(scenario, variant or spec.variants[0], opts)
        return float(dt), str(rule)
    except Exception:  # noqa: BLE001 -- undeclared or refused: nothing to announce
        return None


def _stats_dict(result: Result | None) -> dict[str, Any]:
    if result is None:
        return {}
    st = getattr(result, "stats", None)
    if st is not None:
        return st.to_dict() if hasattr(st, "to_dict") else dict(vars(st))
    st = result.meta.get("stats")
    return dict(st) if isinstance(st, Mapping) else {}


def stats_cells(result: Result | None) -> dict[str, Any]:
    """What a run reports about itself (``result.stats``): the time step used and its rule, time
    steps, nonlinear iterations, function evaluations, set-up and stepping wall time, warnings.
    Missing entries are None."""
    st = _stats_dict(result)
    return {
        "dt_used_s": st.get("dt"),
        "dt_rule": st.get("dt_rule"),
        "time_steps": st.get("time_steps"),
        "nonlinear_iterations": st.get("nonlinear_iterations"),
        "function_evaluations": st.get("function_evaluations"),
        "setup_wall_s": st.get("setup_wall_time"),
        "stepping_wall_s": st.get("stepping_wall_time"),
        "warnings": list(st.get("warnings") or []),
    }


# ---------------------------------------------------------------------------------------
# the formatter
# ---------------------------------------------------------------------------------------


def file_label(label: str) -> str:
    """A method label (``lumped[published]``) as a file-name part (``lumped_published``)."""
    return label.replace("[", "_").replace("]", "").replace("/", "_").replace(" ", "_")


def fmt(x: Any, digits: int = 4) -> str:
    """One table cell: None/NaN → ``—``, bool → yes/NO, int as is, float with ``digits`` significant."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(xf):
        return "—"
    return f"{xf:.{digits}g}"


def percent(x: Any, digits: int = 3) -> str:
    """A fraction as a percentage cell (``—`` when missing)."""
    return "—" if x is None or not isinstance(x, (int, float)) or not math.isfinite(float(x)) else f"{fmt(100 * float(x), digits)} %"


def cell(text: Any) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "/").replace("\n", " ")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]], align: str | None = None) -> str:
    """A Markdown table; ``align`` has one letter per column (``l`` left, ``r`` right, ``c`` centre)."""
    align = align or "l" + "r" * (len(header) - 1)
    marks = {"l": "---", "r": "---:", "c": ":-:"}
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(marks[a] for a in align) + "|"]
    out += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(out) + "\n"


def csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows (same keys) as CSV text; None → empty cell."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()))
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buf.getvalue()


def stats_table(labels: Sequence[str], results: Sequence[Result | None]) -> str:
    """The run statistics of each run (time step used and why, counts, wall time split, warnings)."""
    rows = []
    for lab, res in zip(labels, results):
        if res is None:
            continue
        c = stats_cells(res)
        rows.append([lab, fmt(c["dt_used_s"]), c["dt_rule"] or "—", fmt(c["time_steps"]), fmt(c["nonlinear_iterations"]),
                     fmt(c["function_evaluations"]), fmt(c["setup_wall_s"], 3), fmt(c["stepping_wall_s"], 3),
                     "; ".join(c["warnings"]) or "—"])
    head = ["method", "Δt used (s)", "Δt rule", "time steps", "nonlinear iterations", "function evaluations",
            "set-up (s)", "stepping (s)", "warnings"]
    return markdown_table(head, rows, "lrlrrrrrl")
