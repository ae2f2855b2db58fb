"""Result: the common output of every method (design.md, docs/results.md).

Fields live on the output times (nt,) and a normalised arc-length grid σ ∈ [0, 1] (ns,),
with s = σ ℓ(t) and s = 0 at the vehicle. Internal loads are in the material frame
(tangent t, normal n, bi-normal b; :mod:`tetherlab.frames`). A quantity a method does not
model is NaN and listed in ``meta["not_modelled"]``; any other NaN is an error.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.atomic import atomic_path, jsonable
from tetherlab.frames import material_frame, unit

FloatArray = NDArray[np.float64]

#: the six internal loads, in the material frame, N and N·m
LOAD_FIELDS: tuple[str, ...] = (
    "tension",
    "shear_normal",
    "shear_binormal",
    "moment_torsion",
    "moment_normal",
    "moment_binormal",
)
#: all (nt, ns) fields; ``twist`` (rad) is the material-frame angle γ
PROFILE_FIELDS: tuple[str, ...] = LOAD_FIELDS + ("twist",)
#: all (nt,) fields
SERIES_FIELDS: tuple[str, ...] = ("time", "length", "wet_length", "entry_angle")
#: the vehicle's (nt, 3) series, world frame (docs/results.md); optional in files written before #12
VEHICLE_FIELDS: tuple[str, ...] = ("vehicle_position", "vehicle_velocity", "thrust", "tether_force_on_vehicle")
#: fields that may be NaN without being "not modelled" (no waterline crossing: entry_angle)
_MAY_BE_NAN: tuple[str, ...] = ("entry_angle",)


class ResultFileError(ValueError):
    """A file that is not a readable tetherlab Result: names the file and what is wrong."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: not a tetherlab Result: {problem}")


@dataclass
class RunStats:
    """What a method did to produce a Result; each key means the same for every method.

    Attributes
    ----------
    dt : float
        Time step actually used, s (the smallest if it varied).
    dt_rule : str
        How it was chosen, e.g. ``"scenario [simulation] dt"``,
        ``"stability: 0.5·Δs/c = 2.1e-5 s"``, ``"scenario dt, 4 substeps"``.
    time_steps : int
        Time steps taken (RK4 steps, BDF steps, mj_step calls).
    nonlinear_iterations : int
        Newton iterations in total (0 for explicit schemes).
    function_evaluations : int
        Right-hand-side or residual evaluations (RK4 stages, shots).
    nodes_inserted, nodes_removed : int
        Nodes added and removed by pay-out.
    rebuilds : int
        Model rebuilds (MuJoCo).
    setup_wall_time : float
        Wall time of the set-up (static state, model compilation, relaxation), s.
    stepping_wall_time : float
        Wall time of the time stepping, s.
    warnings : list of str
        E.g. ``"relaxation stopped at its cap"``.
    static_residual : float
        Achieved residual of the shared initial static state, relative to its own scale
        (dimensionless: end-position residual / ℓ for a flexible line, the collocation's relative
        residual for a rod; 0 for a closed form).
    round_off_stalls : int
        Newton solves (the static state's and the method's own) accepted at a round-off stall:
        no decrease possible with a fresh Jacobian and a residual within 100 × the tolerance.
    """

    dt: float
    dt_rule: str
    time_steps: int = 0
    nonlinear_iterations: int = 0
    function_evaluations: int = 0
    nodes_inserted: int = 0
    nodes_removed: int = 0
    rebuilds: int = 0
    setup_wall_time: float = 0.0
    stepping_wall_time: float = 0.0
    warnings: list[str] = field(default_factory=list)
    static_residual: float = 0.0
    round_off_stalls: int = 0

    def note_static(self, info: dict[str, Any]) -> None:
        """Take the static state's achieved residual and its round-off stall (not its warnings,
        which each method merges with its own).

        Parameters
        ----------
        info : dict
            ``StaticState.info`` (keys ``achieved_residual``, ``round_off_stall``).
        """
        self.static_residual = float(info.get("achieved_residual", 0.0))
        self.round_off_stalls += int(bool(info.get("round_off_stall", False)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field."""
        d = asdict(self)
        d["warnings"] = [str(w) for w in self.warnings]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunStats":
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        ValueError
            On a missing required key (dt, dt_rule), an unknown key or a wrong type.
        """
        if not isinstance(d, dict):
            raise ValueError(f"run statistics must be a JSON object, got {type(d).__name__}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ValueError(f"unknown run-statistics keys {unknown}")
        missing = [k for k in ("dt", "dt_rule") if k not in d]
        if missing:
            raise ValueError(f"run statistics lack {missing}")
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k == "warnings":
                if not isinstance(v, list):
                    raise ValueError(f"run statistics: warnings = {v!r}, expected a list of strings")
                kw[k] = [str(w) for w in v]
            elif k == "dt_rule":
                kw[k] = str(v)
            elif k in ("dt", "setup_wall_time", "stepping_wall_time", "static_residual"):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ValueError(f"run statistics: {k} = {v!r}, expected a number")
                kw[k] = float(v)
            else:
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ValueError(f"run statistics: {k} = {v!r}, expected an integer")
                kw[k] = int(v)
        return cls(**kw)


@dataclass
class Result:
    """Output of one method on one scenario.

    Attributes
    ----------
    time : ndarray, shape (nt,)
        Output times, s.
    length : ndarray, shape (nt,)
        Deployed unstretched length ℓ(t), m.
    wet_length : ndarray, shape (nt,)
        Unstretched length in water ℓ1, m (the s of the water-entry point in the usual set-up).
    entry_angle : ndarray, shape (nt,)
        Elevation of the tangent at the water-entry point, rad (NaN without a crossing).
    sigma : ndarray, shape (ns,)
        Normalised arc length s/ℓ(t).
    position : ndarray, shape (nt, ns, 3)
        Node positions, m.
    tension, shear_normal, shear_binormal : ndarray, shape (nt, ns)
        Internal force components T, S_n, S_b, N.
    moment_torsion, moment_normal, moment_binormal : ndarray, shape (nt, ns)
        Internal moment components M_t, M_n, M_b, N·m.
    twist : ndarray, shape (nt, ns)
        Twist angle γ of the material frame, rad.
    meta : dict
        JSON-serialisable: method, variant, scenario, scenario_file, settings, wall_time_s,
        not_modelled (list of field names), step_stats, and method-specific diagnostics.
    stats : RunStats or None
        What the method did (time step used, steps, iterations, wall times, warnings);
        every method fills it in its ``solve``.
    vehicle_position, vehicle_velocity : ndarray, shape (nt, 3)
        The vehicle's (lower end's) position, m, and velocity, m/s, world frame.
    thrust : ndarray, shape (nt, 3)
        The vehicle's thrust, N, world frame (NaN and not modelled for a prescribed vehicle).
    tether_force_on_vehicle : ndarray, shape (nt, 3)
        The tether's pull on the vehicle, the internal force at s = 0 (T t + S_n n + S_b b), N.

    The four vehicle series default to NaN (absent: a file written before they existed, or a
    method's raw output); :func:`tetherlab.solvers.run` fills them, so every run has them.
    """

    time: FloatArray
    length: FloatArray
    wet_length: FloatArray
    entry_angle: FloatArray
    sigma: FloatArray
    position: FloatArray
    tension: FloatArray
    shear_normal: FloatArray
    shear_binormal: FloatArray
    moment_torsion: FloatArray
    moment_normal: FloatArray
    moment_binormal: FloatArray
    twist: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)
    stats: RunStats | None = None
    vehicle_position: FloatArray | None = None
    vehicle_velocity: FloatArray | None = None
    thrust: FloatArray | None = None
    tether_force_on_vehicle: FloatArray | None = None

    # -- checks ------------------------------------------------------------------------
    def __post_init__(self) -> None:
        nt = np.asarray(self.time).shape[0]
        ns = np.asarray(self.sigma).shape[0]
        for name in SERIES_FIELDS:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (nt,):
                raise ValueError(f"Result.{name} has shape {arr.shape}, expected ({nt},)")
            setattr(self, name, arr)
        self.sigma = np.asarray(self.sigma, dtype=float)
        pos = np.asarray(self.position, dtype=float)
        if pos.shape != (nt, ns, 3):
            raise ValueError(f"Result.position has shape {pos.shape}, expected ({nt}, {ns}, 3)")
        self.position = pos
        for name in PROFILE_FIELDS:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (nt, ns):
                raise ValueError(f"Result.{name} has shape {arr.shape}, expected ({nt}, {ns})")
            setattr(self, name, arr)
        for name in VEHICLE_FIELDS:
            value = getattr(self, name)
            arr = np.full((nt, 3), np.nan) if value is None else np.asarray(value, dtype=float)
            if arr.shape != (nt, 3):
                raise ValueError(f"Result.{name} has shape {arr.shape}, expected ({nt}, 3)")
            setattr(self, name, arr)
        self.meta.setdefault("not_modelled", [])

    def has_vehicle_series(self) -> bool:
        """True when the vehicle series are filled (not all NaN; the thrust may be not modelled)."""
        return not np.all(np.isnan(self.vehicle_position))

    @property
    def not_modelled(self) -> list[str]:
        """Fields this method does not model (NaN by design)."""
        return list(self.meta.get("not_modelled", []))

    def check_finite(self) -> None:
        """Raise ``ValueError`` if a modelled field holds NaN or inf."""
        skip = set(self.not_modelled) | set(_MAY_BE_NAN)
        for name in ("position", "length", "wet_length") + PROFILE_FIELDS:
            if name in skip:
                continue
            arr = getattr(self, name)
            bad = ~np.isfinite(arr)
            if np.any(bad):
                k = int(np.argwhere(bad)[0][0])
                raise ValueError(f"Result.{name} is not finite at t = {self.time[k]:.6g} s (method {self.meta.get('method')})")
        for name in VEHICLE_FIELDS:  # absent (all NaN) or finite everywhere
            arr = getattr(self, name)
            bad = ~np.isfinite(arr)
            if name not in skip and np.any(bad) and not np.all(bad):
                k = int(np.argwhere(bad)[0][0])
                raise ValueError(f"Result.{name} is not finite at t = {self.time[k]:.6g} s (method {self.meta.get('method')})")

    # -- derived views -----------------------------------------------------------------
    @property
    def method(self) -> str:
        """Method name with variant, e.g. ``lumped[published]``."""
        m = str(self.meta.get("method", "?"))
        v = self.meta.get("variant")
        return f"{m}[{v}]" if v else m

    def arc_length(self) -> FloatArray:
        """Unstretched arc length s = σ ℓ(t), m; shape (nt, ns)."""
        return np.outer(self.length, self.sigma)

    def force_magnitude(self) -> FloatArray:
        """Resultant internal force |F| = √(T² + S_n² + S_b²), N; shape (nt, ns)."""
        sn = np.nan_to_num(self.shear_normal)
        sb = np.nan_to_num(self.shear_binormal)
        return np.sqrt(self.tension**2 + sn**2 + sb**2)

    def at_arc_length(self, name: str, s: float, from_end: str = "lower") -> FloatArray:
        """Time series of a profile field at a fixed unstretched distance from one end.

        Parameters
        ----------
        name : str
            A field of shape (nt, ns) (or ``"force_magnitude"``).
        s : float
            Distance along the cable, m.
        from_end : {"lower", "upper"}
            Measured from the lower end (s = 0) or from the winch (s = ℓ).

        Returns
        -------
        ndarray, shape (nt,)
        """
        data = self.force_magnitude() if name == "force_magnitude" else getattr(self, name)
        out = np.empty(self.time.shape[0])
        for k, ell in enumerate(self.length):
            sig = s / ell if from_end == "lower" else 1.0 - s / ell
            out[k] = np.interp(sig, self.sigma, data[k])
        return out

    def end_values(self, name: str) -> tuple[FloatArray, FloatArray]:
        """(lower-end, upper-end) time series of a profile field; each (nt,)."""
        data = getattr(self, name)
        return data[:, 0], data[:, -1]

    # -- I/O ---------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, Any]:
        """The npz payload: every field plus ``meta`` as a JSON string."""
        out: dict[str, Any] = {name: getattr(self, name) for name in SERIES_FIELDS + PROFILE_FIELDS + VEHICLE_FIELDS}
        out["sigma"] = self.sigma
        out["position"] = self.position
        meta = dict(self.meta)
        meta["stats"] = self.stats.to_dict() if self.stats is not None else None
        out["meta"] = np.array(json.dumps(jsonable(meta)))
        return out

    def save(self, path: str | Path) -> Path:
        """Write the Result as ``.npz`` atomically (temporary file in the same folder, then rename).

        Returns
        -------
        Path
            The path written.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self.to_arrays())
        return path


_ARRAY_KEYS: tuple[str, ...] = SERIES_FIELDS + PROFILE_FIELDS + ("sigma", "position")


def load_result(path: str | Path) -> Result:
    """Read a Result written by :meth:`Result.save`.

    Raises
    ------
    ResultFileError
        If the file is missing, empty, truncated, not an ``.npz``, corrupted, lacks a field,
        has a field of the wrong shape or type, or holds bad meta JSON; the message names
        the file and what is wrong.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ResultFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    if path.is_dir():
        raise ResultFileError(path, "is a directory")
    if size == 0:
        raise ResultFileError(path, "the file is empty")
    if not zipfile.is_zipfile(path):
        raise ResultFileError(path, "not an .npz archive (truncated, or another kind of file)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in _ARRAY_KEYS + ("meta",) if k not in data.files]
            if missing:
                raise ResultFileError(path, f"missing fields {missing}")
            kwargs = {k: np.array(data[k], dtype=float) for k in _ARRAY_KEYS}
            kwargs.update({k: np.array(data[k], dtype=float) for k in VEHICLE_FIELDS if k in data.files})
            meta_raw = data["meta"]
            if meta_raw.dtype.kind != "U" or meta_raw.shape != ():
                raise ResultFileError(path, f"meta is {meta_raw.dtype} of shape {meta_raw.shape}, expected a JSON string")
            meta_text = str(meta_raw)
    except ResultFileError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, TypeError, KeyError) as exc:
        raise ResultFileError(path, f"corrupted ({type(exc).__name__}: {exc})") from None
    try:
        meta = json.loads(meta_text)
    except json.JSONDecodeError as exc:
        raise ResultFileError(path, f"meta is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ResultFileError(path, f"meta is a JSON {type(meta).__name__}, expected an object")
    stats_raw = meta.pop("stats", None)
    try:
        stats = RunStats.from_dict(stats_raw) if stats_raw is not None else None
    except ValueError as exc:
        raise ResultFileError(path, f"meta stats: {exc}") from None
    try:
        return Result(meta=meta, stats=stats, **kwargs)
    except ValueError as exc:
        raise ResultFileError(path, str(exc)) from None


# ---------------------------------------------------------------------------------------
# helpers shared by the methods to fill a Result
# ---------------------------------------------------------------------------------------


def waterline_crossing(s: FloatArray, position: FloatArray) -> tuple[float, float]:
    """Wet length and entry angle of a discretised shape.

    Parameters
    ----------
    s : ndarray, shape (n,)
        Unstretched arc length of the nodes, m, increasing from the vehicle.
    position : ndarray, shape (n, 3)

    Returns
    -------
    wet_length : float
        Unstretched length in water (z < 0), m, with z linear between nodes. For the usual
        set-up (vehicle under water, winch in air) it is the s of the water-entry point.
    entry_angle : float
        Elevation of the chord of the segment holding the first crossing from the vehicle,
        rad (NaN without a crossing).
    """
    z = position[:, 2]
    ds = np.diff(s)
    frac = wet_fraction_linear(z[:-1], z[1:])
    wet_length = float(np.sum(frac * ds))
    below = z < 0.0
    change = np.nonzero(below[1:] != below[:-1])[0]
    if change.size == 0:
        return wet_length, float("nan")
    k = int(change[0]) + 1
    t = unit(position[k] - position[k - 1])
    return wet_length, float(np.arcsin(np.clip(t[2], -1.0, 1.0)))


def lower_end_force(result: Result) -> FloatArray:
    """The tether's force on the vehicle, F(0) = T t + S_n n + S_b b at σ = 0, N; shape (nt, 3).

    The tangent at s = 0 is the one-sided second-order difference of the Result's positions
    (−3 r₀ + 4 r₁ − r₂), the material frame turned by the twist at σ = 0 (:mod:`tetherlab.frames`);
    shears that are not modelled (NaN) count as 0, i.e. the force of a perfectly flexible cable,
    and a twist that is not modelled as 0 (the geometric frame).
    """
    r = result.position
    d = -3.0 * r[:, 0] + 4.0 * r[:, 1] - r[:, 2] if r.shape[1] >= 3 else r[:, 1] - r[:, 0]
    t = unit(d)
    n, b = material_frame(t, np.nan_to_num(result.twist[:, 0]))  # twist not modelled: the zero-twist frame
    sn = np.nan_to_num(result.shear_normal[:, 0])[:, None]
    sb = np.nan_to_num(result.shear_binormal[:, 0])[:, None]
    return result.tension[:, 0][:, None] * t + sn * n + sb * b


def wet_fraction_linear(z0: FloatArray, z1: FloatArray) -> FloatArray:
    """Submerged share of straight pieces from their end heights (the loads module's rule); shape (n,)."""
    from tetherlab.loads import wet_fraction_of_segments

    return wet_fraction_of_segments(z0, z1)


class ResultRecorder:
    """Collects snapshots on a method's own nodes and interpolates them onto the σ grid.

    Parameters
    ----------
    sigma : ndarray, shape (ns,)
        The Result's normalised grid (``scenario.sigma()``).
    """

    def __init__(self, sigma: FloatArray) -> None:
        self.sigma = np.asarray(sigma, dtype=float)
        self.rows: list[dict[str, Any]] = []

    def record(
        self,
        t: float,
        length: float,
        s: FloatArray,
        position: FloatArray,
        loads: dict[str, FloatArray],
        twist: FloatArray | None = None,
        wet_length: float | None = None,
        entry_angle: float | None = None,
        load_s: FloatArray | None = None,
        vehicle: dict[str, FloatArray] | None = None,
    ) -> None:
        """Store one output time.

        Parameters
        ----------
        t, length : float
            Time (s) and ℓ (m).
        s : ndarray, shape (n,)
            Unstretched arc length of the nodes (0 … ℓ), m.
        position : ndarray, shape (n, 3)
        loads : dict of ndarray, each shape (m,)
            Any of the six load fields; missing ones are NaN. Sampled at ``load_s``
            (defaults to ``s``), e.g. segment midpoints for a lumped model.
        twist : ndarray, shape (n,), optional
            γ at the nodes, rad (zeros if omitted).
        wet_length, entry_angle : float, optional
            Computed from the shape if omitted.
        load_s : ndarray, shape (m,), optional
        vehicle : dict of ndarray, each shape (3,), optional
            A body's ``vehicle_position``, ``vehicle_velocity``, ``thrust`` and
            ``tether_force_on_vehicle`` at t (world frame; give all four at every output).
        """
        s = np.asarray(s, dtype=float)
        position = np.asarray(position, dtype=float)
        if wet_length is None or entry_angle is None:
            wl, ea = waterline_crossing(s, position)
            wet_length = wl if wet_length is None else wet_length
            entry_angle = ea if entry_angle is None else entry_angle
        q = self.sigma * length
        row: dict[str, Any] = {
            "time": t,
            "length": length,
            "wet_length": wet_length,
            "entry_angle": entry_angle,
            "position": np.stack([np.interp(q, s, position[:, k]) for k in range(3)], axis=1),
            "twist": np.interp(q, s, twist) if twist is not None else np.zeros_like(q),
        }
        ls = s if load_s is None else np.asarray(load_s, dtype=float)
        for name in LOAD_FIELDS:
            if name in loads and loads[name] is not None:
                row[name] = np.interp(q, ls, np.asarray(loads[name], dtype=float))
            else:
                row[name] = np.full_like(q, np.nan)
        if vehicle is not None:
            for name in VEHICLE_FIELDS:
                row[name] = np.asarray(vehicle[name], dtype=float).reshape(3)
        self.rows.append(row)

    def build(self, meta: dict[str, Any], stats: RunStats | None = None) -> Result:
        """Assemble the Result; ``meta['not_modelled']`` lists the NaN fields.

        Parameters
        ----------
        meta : dict
        stats : RunStats, optional
            The run statistics (every method should give them).
        """
        if not self.rows:
            raise ValueError("no output recorded")
        kw = {name: np.array([r[name] for r in self.rows]) for name in SERIES_FIELDS + PROFILE_FIELDS}
        kw["position"] = np.array([r["position"] for r in self.rows])
        for name in VEHICLE_FIELDS:
            if all(name in r for r in self.rows):
                kw[name] = np.array([r[name] for r in self.rows])
        meta = dict(meta)
        nm = set(meta.get("not_modelled", []))
        for name in LOAD_FIELDS:
            if np.all(np.isnan(kw[name])):
                nm.add(name)
        meta["not_modelled"] = sorted(nm)
        return Result(sigma=self.sigma, meta=meta, stats=stats, **kw)
