"""Scenario: cable, media, ends, motion and simulation settings, read from TOML.

A scenario file has the tables ``[cable]``, ``[environment]``, ``[winch]``, ``[lower_end]``,
``[simulation]`` and optionally ``[methods.<name>]`` (options handed to one method); the top
level may hold ``name``, ``description`` and ``base = "other.toml"`` (start from another
scenario and override keys). Every key is documented in ``docs/scenarios.md``.

Bad input raises :class:`ScenarioError`, whose message names the file, the key, the value
and what was expected. Degrees appear only in the files; everything inside is SI.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from tetherlab.cable import CableProperties
from tetherlab.environment import Current, Environment
from tetherlab.loads import CableLoads
from tetherlab.motion import Motion, Payout, Roll, Trajectory
from tetherlab.vehicle import CONTROLLER_KINDS, DEPTH_MODES, BodySpec, ControllerSpec

FloatArray = NDArray[np.float64]


class ScenarioError(ValueError):
    """Invalid scenario input: names the file, the key, the value and what was expected."""

    def __init__(self, source: str | Path | None, key: str, value: Any, expected: str) -> None:
        self.source = str(source) if source is not None else "<scenario>"
        self.key = key
        self.value = value
        self.expected = expected
        super().__init__(f"{self.source}: {key} = {value!r}: expected {expected}")


# ---------------------------------------------------------------------------------------
# settings records
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WinchSpec:
    """The upper end (s = ℓ): position, bending and torsion conditions, pay-out law."""

    position: FloatArray
    bending: str = "clamped"
    torsion: str = "fixed"
    payout: str = "chord"


@dataclass(frozen=True)
class LowerEndSpec:
    """The lower end (s = 0): a vehicle with prescribed motion, a rigid body, or a free end.

    ``kind = "body"``: ``position`` is the body's initial position, ``body`` its data
    (:class:`tetherlab.vehicle.BodySpec`) and the scenario's motion law is the controller's
    reference track (also what the ``chord`` and ``travel`` pay-out laws follow).
    """

    kind: str = "vehicle"
    position: FloatArray | None = None
    bending: str = "pinned"
    body: BodySpec | None = None


@dataclass(frozen=True)
class SimulationSettings:
    """Time and space resolution.

    Parameters
    ----------
    duration : float
        Simulated time after the pre-run, s (outputs cover [0, duration]).
    dt : float
        Time step, s (each method may refine or refuse it, and says so).
    segments : int
        Number of cable segments (methods that discretise in s).
    output_interval : float
        Spacing of the output times, s.
    output_points : int
        Points of the normalised arc-length grid σ of the Result.
    prerun : float
        Pre-run before t = 0, s: the simulation starts at t = −prerun (physics.md §7.2 B).
    """

    duration: float
    dt: float
    segments: int
    output_interval: float
    output_points: int = 41
    prerun: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """Everything a solver needs, validated. Build with :func:`load_scenario` or :meth:`from_dict`."""

    name: str
    description: str
    source: Path | None
    cable: CableProperties
    environment: Environment
    winch: WinchSpec
    lower_end: LowerEndSpec
    simulation: SimulationSettings
    motion: Motion
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)

    # -- derived helpers ---------------------------------------------------------------
    @property
    def loads(self) -> CableLoads:
        """The shared external-load model bound to this cable and environment."""
        return CableLoads(self.cable, self.environment)

    @property
    def t_start(self) -> float:
        """Start of the simulation, s (−prerun)."""
        return -self.simulation.prerun

    @property
    def lower_end_free(self) -> bool:
        """True for a free lower end (tank test)."""
        return self.lower_end.kind == "free"

    @property
    def lower_end_body(self) -> bool:
        """True for a vehicle with its own equation of motion (``kind = "body"``, docs/vehicle.md)."""
        return self.lower_end.kind == "body"

    def output_times(self) -> FloatArray:
        """Output times 0, Δ, 2Δ, … up to duration, s; shape (nt,)."""
        sim = self.simulation
        n = int(math.floor(sim.duration / sim.output_interval + 1e-9))
        return np.arange(n + 1) * sim.output_interval

    def sigma(self) -> FloatArray:
        """Normalised arc-length grid σ ∈ [0, 1] of the Result (0 at the lower end); shape (ns,)."""
        return np.linspace(0.0, 1.0, self.simulation.output_points)

    def method_options(self, method: str) -> dict[str, Any]:
        """Options of ``[methods.<method>]`` (empty when absent)."""
        return dict(self.methods.get(method, {}))

    def override(self, changes: dict[str, Any]) -> "Scenario":
        """A new scenario with nested keys replaced, validated again.

        Parameters
        ----------
        changes : dict
            Nested tables, e.g. ``{"simulation": {"dt": 0.05}}``.
        """
        merged = _deep_merge(copy.deepcopy(self.raw), changes)
        return Scenario.from_dict(merged, self.source)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | Path | None = None) -> "Scenario":
        """Validate a scenario given as nested dicts (the TOML after ``base`` merging)."""
        return _build(copy.deepcopy(data), Path(source) if source is not None else None)


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Read, merge (``base``) and validate a scenario file.

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, bad TOML, unknown keys, wrong types and
        non-physical values.
    """
    path = Path(path)
    data = _read_with_base(path, ())
    return Scenario.from_dict(data, path)


def _read_with_base(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    resolved = path.resolve()
    if resolved in chain:
        raise ScenarioError(path, "base", str(path), "a base chain without cycles")
    if not path.is_file():
        raise ScenarioError(chain[-1] if chain else path, "base" if chain else "file", str(path), "an existing TOML file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "file", str(path), f"a readable file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            path, "file", f"byte {exc.start} = {raw[exc.start:exc.start + 1]!r}", "a UTF-8 text file (TOML)"
        ) from None
    if "\x00" in text:
        raise ScenarioError(path, "file", f"NUL character at byte {raw.index(0)}", "a text file (TOML), not binary data")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "file", str(path), f"valid TOML ({exc})") from None
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(path, "base", base, "a path (string) to another scenario file")
    parent = _read_with_base((path.parent / base), chain + (resolved,))
    parent.pop("name", None)
    parent.pop("description", None)
    return _deep_merge(parent, data)


def _deep_merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict) and not _is_atomic_table(k):
            a[k] = _deep_merge(a[k], v)
        else:
            a[k] = copy.deepcopy(v)
    return a


def _is_atomic_table(key: str) -> bool:
    # tables replaced as a whole by an override (a new motion law or controller is not merged with the old)
    return key in ("motion", "payout", "current", "controller")


# ---------------------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------------------

_TOP_KEYS = {"name", "description", "cable", "environment", "winch", "lower_end", "simulation", "methods"}
_CABLE_KEYS = {
    "length", "diameter", "mass_per_length", "young_modulus", "shear_modulus", "poisson_ratio",
    "drag_normal", "drag_binormal", "drag_tangential", "added_mass", "axial_stiffness",
    "bending_stiffness", "torsional_stiffness", "tangential_drag_reference", "drag_law",
}
_ENV_KEYS = {"water_depth", "water_density", "air_density", "gravity", "current"}
_WINCH_KEYS = {"position", "payout", "bending", "torsion"}
_BODY_KEYS = {
    "mass", "added_mass", "displaced_volume", "net_buoyancy", "drag_coefficients", "drag_areas", "max_thrust",
    "size", "heading", "controller",
}
_LOWER_KEYS = {"kind", "position", "motion", "roll_rate", "roll_max", "roll_start", "bending"} | _BODY_KEYS
_CONTROLLER_KEYS = {
    "kind", "depth", "bandwidth", "speed_kp", "speed_ki", "position_ki", "depth_kp", "depth_ki", "depth_kd", "sample_time",
    "thrust",
}
#: a taut start may stretch the cable this much (the winch–vehicle distance may exceed ℓ by it)
MAX_START_STRAIN = 1e-3
_SIM_KEYS = {"duration", "dt", "segments", "output_interval", "output_points", "prerun"}


#: a scenario name is used as a folder and file name under logs/: one path component
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
_SAFE_NAME_TEXT = (
    "a safe file name: 1 to 100 letters, digits, '.', '_' or '-', starting with a letter or digit "
    "(no '/', no '..')"
)


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text`` (the default scenario name from a file's stem).

    Characters outside ``[A-Za-z0-9._-]`` become ``_``; a leading ``.``, ``_`` or ``-`` is
    dropped; the result is at most 100 characters and never empty.
    """
    cleaned = re.sub(r"[^A-Za-z0-9._-]", "_", text).lstrip("._-")[:100]
    return cleaned if cleaned and _SAFE_NAME.fullmatch(cleaned) else "scenario"


def _check_methods(source: Path | None, methods: Any) -> dict[str, dict[str, Any]]:
    """``[methods.<name>]`` tables: one table of options per registered method.

    The options inside a table are checked by the method's own declaration
    (:func:`tetherlab.solvers.validate_options`) when it runs; here only the table names.
    """
    from tetherlab.solvers import METHODS  # late: tetherlab.solvers imports this module

    if not isinstance(methods, dict):
        raise ScenarioError(source, "methods", methods, f"tables [methods.<name>] of method options, <name> one of {sorted(METHODS)}")
    for key, table in methods.items():
        if key not in METHODS:
            raise ScenarioError(source, f"[methods.{key}]", table, f"a table for a known method: one of {sorted(METHODS)}")
        if not isinstance(table, dict):
            raise ScenarioError(source, f"[methods.{key}]", table, "a table of method options")
    return {k: dict(v) for k, v in methods.items()}


class _Reader:
    """Typed access to one table with errors that name file and key."""

    def __init__(self, source: Path | None, table: dict[str, Any], prefix: str, allowed: set[str]) -> None:
        self.source = source
        self.table = table
        self.prefix = prefix
        if not isinstance(table, dict):
            raise ScenarioError(source, prefix, table, "a table")
        for key in table:
            if key not in allowed:
                raise ScenarioError(source, self.key(key), table[key], f"no such key; allowed keys are {sorted(allowed)}")

    def key(self, k: str) -> str:
        return f"[{self.prefix}] {k}" if self.prefix else k

    def err(self, k: str, value: Any, expected: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(k), value, expected)

    def has(self, k: str) -> bool:
        return k in self.table

    def number(
        self,
        k: str,
        default: float | None = None,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        unit: str = "",
        check: Callable[[float], str | None] | None = None,
    ) -> float:
        if k not in self.table:
            if default is None:
                raise self.err(k, "<missing>", f"a number{' in ' + unit if unit else ''} (required)")
            return float(default)
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise self.err(k, v, f"a finite number{' in ' + unit if unit else ''}")
        v = float(v)
        if positive and v <= 0.0:
            raise self.err(k, v, f"a positive number{' in ' + unit if unit else ''}")
        if nonnegative and v < 0.0:
            raise self.err(k, v, f"a non-negative number{' in ' + unit if unit else ''}")
        if check is not None:
            msg = check(v)
            if msg:
                raise self.err(k, v, msg)
        return v

    def optional_number(self, k: str, **kw: Any) -> float | None:
        return self.number(k, **kw) if k in self.table else None

    def integer(self, k: str, default: int | None = None, minimum: int = 1) -> int:
        if k not in self.table:
            if default is None:
                raise self.err(k, "<missing>", "an integer (required)")
            return default
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, v, f"an integer ≥ {minimum}")
        if v < minimum:
            raise self.err(k, v, f"an integer ≥ {minimum}")
        return int(v)

    def choice(self, k: str, options: tuple[str, ...], default: str | None = None) -> str:
        if k not in self.table:
            if default is None:
                raise self.err(k, "<missing>", f"one of {list(options)} (required)")
            return default
        v = self.table[k]
        if not isinstance(v, str) or v not in options:
            raise self.err(k, v, f"one of {list(options)}")
        return v

    def vector(self, k: str, default: list[float] | None = None, *, unit: str = "m") -> FloatArray:
        if k not in self.table:
            if default is None:
                raise self.err(k, "<missing>", f"a 3-vector [x, y, z] in {unit} (required)")
            return np.asarray(default, dtype=float)
        v = self.table[k]
        if (
            not isinstance(v, list)
            or len(v) != 3
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)
        ):
            raise self.err(k, v, f"a 3-vector [x, y, z] of numbers in {unit}")
        return np.asarray(v, dtype=float)

    def number_list(self, k: str, *, min_len: int = 2) -> FloatArray:
        v = self.table.get(k)
        if (
            not isinstance(v, list)
            or len(v) < min_len
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)
        ):
            raise self.err(k, v, f"a list of at least {min_len} numbers")
        return np.asarray(v, dtype=float)


# ---------------------------------------------------------------------------------------
# the builder
# ---------------------------------------------------------------------------------------


def _build(data: dict[str, Any], source: Path | None) -> Scenario:
    top = _Reader(source, data, "", _TOP_KEYS)
    for section in ("cable", "environment", "winch", "lower_end", "simulation"):
        if section not in data:
            raise ScenarioError(source, f"[{section}]", "<missing>", f"a [{section}] table")
    if "name" in data:
        name = data["name"]
        if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name) or name in (".", ".."):
            raise top.err("name", name, _SAFE_NAME_TEXT)
    else:
        name = safe_name(source.stem) if source is not None else "scenario"
    description = data.get("description", "")
    if not isinstance(description, str):
        raise top.err("description", description, "a string")

    cable = _build_cable(_Reader(source, data["cable"], "cable", _CABLE_KEYS))
    environment = _build_environment(_Reader(source, data["environment"], "environment", _ENV_KEYS))
    sim = _build_simulation(_Reader(source, data["simulation"], "simulation", _SIM_KEYS))
    t_start = -sim.prerun

    wr = _Reader(source, data["winch"], "winch", _WINCH_KEYS)
    winch_pos = wr.vector("position")
    lr = _Reader(source, data["lower_end"], "lower_end", _LOWER_KEYS)
    kind = lr.choice("kind", ("vehicle", "free", "body"), "vehicle")
    if kind != "body":
        for k in sorted(_BODY_KEYS & set(lr.table)):
            raise lr.err(k, lr.table[k], f'nothing: only a rigid-body lower end (kind = "body") has {k}')

    # ends inside the pool
    floor = -environment.water_depth
    if winch_pos[2] < floor:
        raise wr.err("position", winch_pos.tolist(), f"an upper end above the pool floor (z ≥ {floor} m)")

    payout_law, payout = _build_payout(wr, cable.length, t_start)
    winch = WinchSpec(
        position=winch_pos,
        bending=wr.choice("bending", ("clamped", "pinned"), "clamped"),
        torsion=wr.choice("torsion", ("fixed", "swivel"), "fixed"),
        payout=payout_law,
    )

    if kind in ("vehicle", "body"):
        vpos = lr.vector("position")
        if vpos[2] < floor:
            raise lr.err("position", vpos.tolist(), f"a vehicle above the pool floor (z ≥ {floor} m)")
        chord = float(np.linalg.norm(winch_pos - vpos))
        if chord > cable.length * (1.0 + MAX_START_STRAIN):
            raise ScenarioError(
                source,
                "[cable] length",
                cable.length,
                f"at least the distance between winch and vehicle ({chord:.6g} m) less the stretch of a taut "
                f"elastic cable (at most {MAX_START_STRAIN:.0e} of the length): the cable cannot reach",
            )
        trajectory = _build_trajectory(lr, vpos, t_start, floor)
        bending = lr.choice("bending", ("pinned", "clamped"), "pinned")
        roll_rate = math.radians(lr.number("roll_rate", 0.0, unit="deg/s"))
        roll_max = lr.number("roll_max", math.inf if not lr.has("roll_max") else None, positive=True, unit="deg")
        roll_start = lr.number("roll_start", 0.0, unit="s")
        roll = Roll(rate=roll_rate, max_angle=math.radians(roll_max) if math.isfinite(roll_max) else math.inf, start=roll_start)
        body = _build_body(lr, environment, sim, trajectory, winch_pos, vpos) if kind == "body" else None
        lower = LowerEndSpec(kind=kind, position=vpos, bending=bending, body=body)
    else:
        for k in ("motion", "roll_rate", "roll_max", "roll_start", "position"):
            if lr.has(k):
                raise lr.err(k, lr.table[k], "nothing: a free lower end has no position, motion or roll")
        bending = lr.choice("bending", ("free",), "free") if lr.has("bending") else "free"
        lowest = winch_pos[2] - cable.length
        if lowest < floor:
            raise ScenarioError(
                source, "[cable] length", cable.length,
                f"a free-hanging cable that stays above the pool floor (at most {winch_pos[2] - floor:.6g} m)",
            )
        trajectory = Trajectory(kind="rest", start_position=winch_pos - np.array([0.0, 0.0, cable.length]), t_start=t_start)
        roll = Roll()
        lower = LowerEndSpec(kind="free", position=None, bending="free")

    motion = Motion(
        trajectory=trajectory,
        roll=roll,
        payout=payout,
        winch_position=winch_pos,
        lower_end_free=(kind == "free"),
        t_start=t_start,
    )
    if kind != "free":
        _check_reach(source, motion, sim, floor)

    methods = _check_methods(source, data.get("methods", {}))

    return Scenario(
        name=name,
        description=description,
        source=source,
        cable=cable,
        environment=environment,
        winch=winch,
        lower_end=lower,
        simulation=sim,
        motion=motion,
        methods=methods,
        raw=data,
    )


def _vector3(r: _Reader, k: str, unit: str, *, positive: bool = False) -> FloatArray:
    """A required 3-vector of non-negative (or positive) numbers, one per body axis."""
    v = r.vector(k, unit=unit)
    if np.any(v <= 0.0) if positive else np.any(v < 0.0):
        raise r.err(k, v.tolist(), f"3 {'positive' if positive else 'non-negative'} numbers in {unit} (body x, y, z)")
    return v


def _build_body(
    r: _Reader, env: Environment, sim: SimulationSettings, track: Trajectory, winch: FloatArray, start: FloatArray
) -> BodySpec:
    """``[lower_end] kind = "body"``: the body's data and ``[lower_end.controller]``."""
    mass = r.number("mass", positive=True, unit="kg")
    if r.has("displaced_volume") == r.has("net_buoyancy"):
        both = {k: r.table[k] for k in ("displaced_volume", "net_buoyancy") if r.has(k)}
        raise r.err("displaced_volume", both or "<missing>", "exactly one of displaced_volume (m³) or net_buoyancy (N)")
    if r.has("displaced_volume"):
        volume = r.number("displaced_volume", positive=True, unit="m³")
    else:
        buoy = r.number("net_buoyancy", unit="N")
        if env.gravity == 0.0 or buoy / env.gravity + mass <= 0.0:
            raise r.err("net_buoyancy", buoy, f"a net buoyancy (ρ_w V − m) g above −m g = {-mass * env.gravity:.6g} N "
                        "with gravity > 0 (else give displaced_volume)")
        volume = (buoy / env.gravity + mass) / env.water_density
    size = _vector3(r, "size", "m", positive=True) if r.has("size") else None
    if r.has("heading"):
        heading = math.radians(r.number("heading", unit="deg"))
    else:
        d = {"accelerate": track.direction, "uniform": track.velocity}.get(track.kind, start - winch)
        if track.kind == "table":
            d = track.table_position[-1] - track.table_position[0]  # type: ignore[index]
        heading = math.atan2(float(d[1]), float(d[0])) if float(np.hypot(d[0], d[1])) > 0.0 else 0.0
    c = r.table.get("controller", {"kind": "none"})
    cr = _Reader(r.source, c, "lower_end.controller", _CONTROLLER_KEYS)
    ckind = cr.choice("kind", CONTROLLER_KINDS)
    if ckind == "none":
        for k in sorted(set(cr.table) - {"kind"}):
            raise cr.err(k, cr.table[k], 'nothing: controller kind = "none" gives no thrust and has no settings')
        if track.kind != "rest":
            raise r.err("motion", r.table["motion"], 'nothing: a body without a controller (kind = "none") follows no '
                        "track (give the pay-out as a table)")
        controller = ControllerSpec(kind="none", sample_time=sim.dt)
    elif ckind == "constant":
        for k in sorted(set(cr.table) - {"kind", "thrust"}):
            raise cr.err(k, cr.table[k], 'only thrust: controller kind = "constant" holds a fixed world thrust')
        if track.kind != "rest":
            raise r.err("motion", r.table["motion"], 'nothing: a body with a constant thrust follows no track '
                        "(give the pay-out as a table)")
        if not cr.has("thrust"):
            raise cr.err("thrust", "<missing>", 'the thrust [x, y, z] in N, world frame (controller kind = "constant")')
        thrust = cr.vector("thrust", unit="N")
        controller = ControllerSpec(kind="constant", sample_time=sim.dt,
                                    thrust=(float(thrust[0]), float(thrust[1]), float(thrust[2])))
    else:
        if cr.has("thrust"):
            raise cr.err("thrust", cr.table["thrust"], 'nothing: thrust is for controller kind = "constant" only')
        gains = {k: cr.optional_number(k, nonnegative=True, unit=u) for k, u in (
            ("speed_kp", "N·s/m"), ("speed_ki", "N/m"), ("position_ki", "N/(m·s)"), ("depth_kp", "N/m"), ("depth_ki", "N/(m·s)"), ("depth_kd", "N·s/m"))}
        ts = cr.number("sample_time", sim.dt, positive=True, unit="s")
        if not _whole_multiple(ts, sim.dt) or ts < sim.dt * (1 - 1e-9):
            raise cr.err("sample_time", ts, f"a whole multiple of dt = {sim.dt} s (the thrust changes on the time steps)")
        controller = ControllerSpec(kind="track", depth=cr.choice("depth", DEPTH_MODES),
                                    bandwidth=cr.number("bandwidth", 0.5, positive=True, unit="rad/s"), sample_time=ts, **gains)
    return BodySpec(
        mass=mass,
        added_mass=_vector3(r, "added_mass", "kg"),
        displaced_volume=volume,
        drag_coefficients=_vector3(r, "drag_coefficients", "(dimensionless)"),
        drag_areas=_vector3(r, "drag_areas", "m²"),
        max_thrust=_vector3(r, "max_thrust", "N"),
        size=size,
        heading=heading,
        controller=controller,
    )


def _build_cable(r: _Reader) -> CableProperties:
    E = r.number("young_modulus", positive=True, unit="Pa")
    poisson = r.number("poisson_ratio", 0.5, check=lambda v: None if -1.0 < v <= 0.5 else "a Poisson ratio in (−1, 0.5]")
    G = r.number("shear_modulus", E / (2.0 * (1.0 + poisson)) if not r.has("shear_modulus") else None, positive=True, unit="Pa")
    cn = r.number("drag_normal", 1.44, nonnegative=True)
    return CableProperties(
        length=r.number("length", positive=True, unit="m"),
        diameter=r.number("diameter", positive=True, unit="m"),
        mass_per_length=r.number("mass_per_length", positive=True, unit="kg/m"),
        young_modulus=E,
        shear_modulus=G,
        poisson_ratio=poisson,
        drag_normal=cn,
        drag_binormal=r.number("drag_binormal", cn, nonnegative=True),
        drag_tangential=r.number("drag_tangential", 0.15, nonnegative=True),
        added_mass=r.number("added_mass", 1.0, nonnegative=True),
        axial_stiffness=r.optional_number("axial_stiffness", positive=True, unit="N"),
        bending_stiffness=r.optional_number("bending_stiffness", nonnegative=True, unit="N·m²"),
        torsional_stiffness=r.optional_number("torsional_stiffness", nonnegative=True, unit="N·m²"),
        tangential_drag_reference=r.choice("tangential_drag_reference", ("pi_d", "d"), "pi_d"),
        drag_law=r.choice("drag_law", ("crossflow", "componentwise"), "crossflow"),
    )


def _build_environment(r: _Reader) -> Environment:
    current = Current()
    if r.has("current"):
        c = r.table["current"]
        if isinstance(c, list):
            current = Current(velocity=r.vector("current", unit="m/s"), ramp_time=0.0)
        elif isinstance(c, dict):
            cr = _Reader(r.source, c, "environment.current", {"speed", "direction", "ramp_time"})
            speed = cr.number("speed", nonnegative=True, unit="m/s")
            direction = cr.vector("direction", [1.0, 0.0, 0.0], unit="(unit vector)")
            norm = float(np.linalg.norm(direction))
            if norm == 0.0:
                raise cr.err("direction", direction.tolist(), "a non-zero direction vector")
            current = Current(velocity=speed * direction / norm, ramp_time=cr.number("ramp_time", 0.0, nonnegative=True, unit="s"))
        else:
            raise r.err("current", c, "a 3-vector [ux, uy, uz] in m/s or a table {speed, direction, ramp_time}")
    return Environment(
        water_depth=r.number("water_depth", 20.0, positive=True, unit="m"),
        water_density=r.number("water_density", 1006.0, positive=True, unit="kg/m³"),
        air_density=r.number("air_density", 1.205, nonnegative=True, unit="kg/m³"),
        gravity=r.number("gravity", 9.81, nonnegative=True, unit="m/s²"),
        current=current,
    )


def _build_simulation(r: _Reader) -> SimulationSettings:
    duration = r.number("duration", nonnegative=True, unit="s")
    dt = r.number("dt", positive=True, unit="s")
    if duration > 0 and dt > duration:
        raise r.err("dt", dt, f"a time step no longer than the duration ({duration} s)")
    interval = r.number("output_interval", dt if not r.has("output_interval") else None, positive=True, unit="s")
    if interval < dt * (1 - 1e-9):
        raise r.err("output_interval", interval, f"an interval no shorter than dt ({dt} s)")
    # one rule for every method: outputs fall on the time grid t_start + k·dt
    if not _whole_multiple(interval, dt):
        raise r.err("output_interval", interval, f"a whole multiple of dt = {dt} s (outputs fall on the time steps)")
    if duration > 0 and interval > duration * (1 + 1e-9):
        raise r.err("output_interval", interval, f"an interval no longer than the duration ({duration} s)")
    prerun = r.number("prerun", 0.0, nonnegative=True, unit="s")
    if not _whole_multiple(prerun, dt):
        raise r.err("prerun", prerun, f"a whole multiple of dt = {dt} s (t = 0 falls on a time step)")
    return SimulationSettings(
        duration=duration,
        dt=dt,
        segments=r.integer("segments", 40, minimum=2),
        output_interval=interval,
        output_points=r.integer("output_points", 41, minimum=2),
        prerun=prerun,
    )


def _whole_multiple(value: float, step: float, rel: float = 1e-6) -> bool:
    """True when ``value`` = k·``step`` for an integer k ≥ 0, within ``rel``·``step``."""
    k = round(value / step)
    return abs(value - k * step) <= rel * step


def _build_payout(r: _Reader, length0: float, t_start: float) -> tuple[str, Payout]:
    p = r.table.get("payout", "chord")
    if isinstance(p, str):
        if p not in ("chord", "travel", "fixed"):
            raise r.err("payout", p, "one of ['chord', 'travel', 'fixed'] or a table {time = [...], length = [...]}")
        return p, Payout(law=p, initial_length=length0)
    if isinstance(p, dict):
        pr = _Reader(r.source, p, "winch.payout", {"time", "length"})
        tt = pr.number_list("time")
        ll = pr.number_list("length")
        if tt.shape != ll.shape:
            raise pr.err("length", ll.tolist(), f"as many lengths as times ({tt.size})")
        if np.any(np.diff(tt) <= 0):
            raise pr.err("time", tt.tolist(), "strictly increasing times in s")
        if np.any(ll <= 0):
            raise pr.err("length", ll.tolist(), "positive lengths in m")
        l_at_start = float(np.interp(t_start, tt, ll))
        if abs(l_at_start - length0) > 1e-9 * max(1.0, length0):
            raise pr.err("length", ll.tolist(), f"ℓ(t_start = {t_start} s) equal to [cable] length = {length0} m (got {l_at_start})")
        return "table", Payout(law="table", initial_length=length0, table_time=tt, table_length=ll)
    raise r.err("payout", p, "one of ['chord', 'travel', 'fixed'] or a table {time = [...], length = [...]}")


def _build_trajectory(r: _Reader, start: FloatArray, t_start: float, floor: float) -> Trajectory:
    m = r.table.get("motion", {"kind": "rest"})
    if not isinstance(m, dict):
        raise r.err("motion", m, "a table with kind = 'rest' | 'accelerate' | 'uniform' | 'table'")
    kind = m.get("kind", "rest")
    allowed = {
        "rest": {"kind"},
        "accelerate": {"kind", "direction", "acceleration", "max_speed"},
        "uniform": {"kind", "velocity"},
        "table": {"kind", "time", "x", "y", "z"},
    }
    if kind not in allowed:
        raise ScenarioError(r.source, "[lower_end.motion] kind", kind, f"one of {list(allowed)}")
    mr = _Reader(r.source, m, "lower_end.motion", allowed[kind])
    if kind == "rest":
        return Trajectory(kind="rest", start_position=start, t_start=t_start)
    if kind == "accelerate":
        direction = mr.vector("direction", unit="(unit vector)")
        if float(np.linalg.norm(direction)) == 0.0:
            raise mr.err("direction", direction.tolist(), "a non-zero direction vector")
        return Trajectory(
            kind="accelerate",
            start_position=start,
            t_start=t_start,
            direction=direction / np.linalg.norm(direction),
            acceleration=mr.number("acceleration", positive=True, unit="m/s²"),
            max_speed=mr.number("max_speed", positive=True, unit="m/s"),
        )
    if kind == "uniform":
        return Trajectory(kind="uniform", start_position=start, t_start=t_start, velocity=mr.vector("velocity", unit="m/s"))
    tt = mr.number_list("time")
    xyz = [mr.number_list(c) for c in ("x", "y", "z")]
    for c, arr in zip("xyz", xyz):
        if arr.shape != tt.shape:
            raise mr.err(c, arr.tolist(), f"as many values as times ({tt.size})")
    if np.any(np.diff(tt) <= 0):
        raise mr.err("time", tt.tolist(), "strictly increasing times in s")
    pos = np.stack(xyz, axis=1)
    if tt[0] > t_start:
        raise mr.err("time", tt.tolist(), f"a table that starts at or before the simulation start ({t_start} s)")
    if np.any(pos[:, 2] < floor):
        raise mr.err("z", pos[:, 2].tolist(), f"depths above the pool floor (z ≥ {floor} m)")
    traj = Trajectory(kind="table", start_position=start, t_start=t_start, table_time=tt, table_position=pos)
    p0 = traj.position(t_start)
    if float(np.linalg.norm(p0 - start)) > 1e-6:
        raise ScenarioError(
            r.source, "[lower_end] position", start.tolist(), f"the tabulated position at the start time ({p0.tolist()})"
        )
    return traj


def _check_reach(source: Path | None, motion: Motion, sim: SimulationSettings, floor: float) -> None:
    """The vehicle must stay above the floor and within reach of the deployed cable."""
    t = np.linspace(-sim.prerun, sim.duration, 2001)
    pos = motion.vehicle_position(t)
    below = pos[:, 2] < floor
    if np.any(below):
        k = int(np.argmax(below))
        raise ScenarioError(
            source, "[lower_end.motion]", f"z = {pos[k, 2]:.4g} m at t = {t[k]:.4g} s", f"a path above the pool floor (z ≥ {floor} m)"
        )
    length = motion.length(t)
    if np.any(length <= 0):
        k = int(np.argmax(length <= 0))
        raise ScenarioError(source, "[winch] payout", f"ℓ = {length[k]:.4g} m at t = {t[k]:.4g} s", "a positive deployed length")
    chord = motion.chord(t)
    short = chord > length * (1.0 + MAX_START_STRAIN)
    if np.any(short):
        k = int(np.argmax(short))
        raise ScenarioError(
            source,
            "[winch] payout",
            f"ℓ = {length[k]:.6g} m at t = {t[k]:.4g} s",
            f"a deployed length at least the winch–vehicle distance ({chord[k]:.6g} m) less a taut elastic "
            f"cable's stretch (at most {MAX_START_STRAIN:.0e} of ℓ): the cable cannot reach",
        )
