"""Vehicle trajectory, roll and the deployed length ℓ(t) (physics.md §3).

One :class:`Motion` is built per scenario and handed to every method, so all methods see the
same vehicle path and the same pay-out law. Times are on the scenario clock: the simulation
starts at ``t_start`` (= −prerun, 0 without a pre-run) and the outputs begin at t = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """Prescribed path of the lower end (vehicle), starting at ``t_start``.

    Parameters
    ----------
    kind : {"rest", "accelerate", "uniform", "table"}
    start_position : ndarray, shape (3,)
        Position at ``t_start``, m.
    t_start : float
        Time the motion law starts from, s.
    direction : ndarray, shape (3,)
        Unit direction ("accelerate").
    acceleration, max_speed : float
        m/s² and m/s ("accelerate": from rest to max_speed, then constant speed).
    velocity : ndarray, shape (3,)
        Constant velocity ("uniform"), m/s.
    table_time : ndarray, shape (k,), table_position : ndarray, shape (k, 3)
        Tabulated path ("table"), interpolated by a cubic spline (clamped ends).
    """

    kind: str = "rest"
    start_position: FloatArray = field(default_factory=lambda: np.zeros(3))
    t_start: float = 0.0
    direction: FloatArray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))
    acceleration: float = 0.0
    max_speed: float = 0.0
    velocity: FloatArray = field(default_factory=lambda: np.zeros(3))
    table_time: FloatArray | None = None
    table_position: FloatArray | None = None

    def _spline(self) -> CubicSpline:
        assert self.table_time is not None and self.table_position is not None
        return CubicSpline(self.table_time, self.table_position, axis=0, bc_type="clamped")

    def travel(self, t: FloatArray) -> FloatArray:
        """Distance travelled along the path since ``t_start``, m; shape like t."""
        t = np.asarray(t, dtype=float)
        tau = np.maximum(t - self.t_start, 0.0)
        if self.kind == "rest":
            return np.zeros_like(tau)
        if self.kind == "accelerate":
            a, vmax = self.acceleration, self.max_speed
            ta = vmax / a if a > 0 else 0.0
            return np.where(tau <= ta, 0.5 * a * tau**2, 0.5 * a * ta**2 + vmax * (tau - ta))
        if self.kind == "uniform":
            return tau * float(np.linalg.norm(self.velocity))
        # table: integrate the speed on a fine grid
        grid = np.linspace(self.table_time[0], self.table_time[-1], 4001)  # type: ignore[index]
        speed = np.linalg.norm(self._spline()(grid, 1), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(grid))])
        return np.interp(t, grid, cum)

    def speed(self, t: FloatArray) -> FloatArray:
        """Speed along the path, m/s; shape like t."""
        return np.linalg.norm(np.atleast_2d(self.velocity_at(np.atleast_1d(t))), axis=-1).reshape(np.shape(t))

    def position(self, t: FloatArray) -> FloatArray:
        """Position, m; shape (3,) for scalar t, else (nt, 3)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "table":
            tt = np.clip(t, self.table_time[0], self.table_time[-1])  # type: ignore[index]
            return self._spline()(tt)
        if self.kind == "uniform":
            tau = np.maximum(t - self.t_start, 0.0)
            return self.start_position + np.multiply.outer(tau, self.velocity)
        d = self.direction / np.linalg.norm(self.direction)
        return self.start_position + np.multiply.outer(self.travel(t), d)

    def velocity_at(self, t: FloatArray) -> FloatArray:
        """Velocity, m/s; shape (3,) for scalar t, else (nt, 3)."""
        t = np.asarray(t, dtype=float)
        tau = t - self.t_start
        if self.kind == "rest":
            return np.zeros(t.shape + (3,))
        if self.kind == "table":
            inside = (t >= self.table_time[0]) & (t <= self.table_time[-1])  # type: ignore[index]
            v = self._spline()(np.clip(t, self.table_time[0], self.table_time[-1]), 1)  # type: ignore[index]
            return np.where(np.asarray(inside)[..., None], v, 0.0)
        if self.kind == "uniform":
            return np.multiply.outer(np.where(tau >= 0, 1.0, 0.0), self.velocity)
        d = self.direction / np.linalg.norm(self.direction)
        a, vmax = self.acceleration, self.max_speed
        sp = np.clip(a * np.maximum(tau, 0.0), 0.0, vmax)
        return np.multiply.outer(sp, d)

    def acceleration_at(self, t: FloatArray) -> FloatArray:
        """Acceleration, m/s²; shape (3,) for scalar t, else (nt, 3)."""
        t = np.asarray(t, dtype=float)
        tau = t - self.t_start
        if self.kind in ("rest", "uniform"):
            return np.zeros(t.shape + (3,))
        if self.kind == "table":
            inside = (t >= self.table_time[0]) & (t <= self.table_time[-1])  # type: ignore[index]
            acc = self._spline()(np.clip(t, self.table_time[0], self.table_time[-1]), 2)  # type: ignore[index]
            return np.where(np.asarray(inside)[..., None], acc, 0.0)
        d = self.direction / np.linalg.norm(self.direction)
        a, vmax = self.acceleration, self.max_speed
        ta = vmax / a if a > 0 else 0.0
        on = np.where((tau >= 0) & (tau < ta), a, 0.0)
        return np.multiply.outer(on, d)


@dataclass(frozen=True)
class Roll:
    """Vehicle roll imposed as twist at the lower end (physics.md §2.5 note 1).

    γ_v(t) = sign(rate)·min(|rate|·(t − start), max_angle) for t ≥ start, 0 before.

    Parameters
    ----------
    rate : float
        Roll rate, rad/s.
    max_angle : float
        Largest roll magnitude, rad (``inf`` for no limit).
    start : float
        Time the roll starts, s.
    """

    rate: float = 0.0
    max_angle: float = float("inf")
    start: float = 0.0

    def angle(self, t: FloatArray) -> FloatArray:
        """Roll angle γ_v, rad; shape like t."""
        tau = np.maximum(np.asarray(t, dtype=float) - self.start, 0.0)
        return np.sign(self.rate) * np.minimum(abs(self.rate) * tau, self.max_angle)

    def angle_rate(self, t: FloatArray) -> FloatArray:
        """Roll rate dγ_v/dt, rad/s; shape like t."""
        tau = np.asarray(t, dtype=float) - self.start
        rolling = (tau >= 0.0) & (abs(self.rate) * np.maximum(tau, 0.0) < self.max_angle)
        return np.where(rolling, self.rate, 0.0)


@dataclass(frozen=True)
class Payout:
    """Deployed unstretched length ℓ(t) (physics.md §3, DA-8).

    Parameters
    ----------
    law : {"chord", "travel", "fixed", "table"}
        chord: ℓ = ℓ0 + D(t) − D(t_start), D the winch–vehicle distance; travel: ℓ = ℓ0 + path
        travelled; fixed: ℓ = ℓ0; table: interpolated (t, ℓ) pairs.
    initial_length : float
        ℓ at ``t_start``, m.
    """

    law: str
    initial_length: float
    table_time: FloatArray | None = None
    table_length: FloatArray | None = None


@dataclass(frozen=True)
class Motion:
    """Everything prescribed in time: the vehicle path, its roll, the current and ℓ(t).

    Parameters
    ----------
    trajectory : Trajectory
        Path of the lower end (ignored for a free lower end).
    roll : Roll
    payout : Payout
    winch_position : ndarray, shape (3,)
        Fixed position of the upper end, m.
    lower_end_free : bool
        True for a free lower end (tank test); then the vehicle path is not prescribed.
    t_start : float
        Start of the simulation, s (−prerun).
    """

    trajectory: Trajectory
    roll: Roll
    payout: Payout
    winch_position: FloatArray
    lower_end_free: bool = False
    t_start: float = 0.0

    # -- vehicle -----------------------------------------------------------------------
    def vehicle_position(self, t: FloatArray) -> FloatArray:
        """Prescribed lower-end position r_v(t), m; (3,) or (nt, 3)."""
        return self.trajectory.position(t)

    def vehicle_velocity(self, t: FloatArray) -> FloatArray:
        """Prescribed lower-end velocity, m/s; (3,) or (nt, 3)."""
        return self.trajectory.velocity_at(t)

    def vehicle_acceleration(self, t: FloatArray) -> FloatArray:
        """Prescribed lower-end acceleration, m/s²; (3,) or (nt, 3)."""
        return self.trajectory.acceleration_at(t)

    def roll_angle(self, t: FloatArray) -> FloatArray:
        """Twist imposed at the lower end γ_v(t), rad."""
        return self.roll.angle(t)

    def roll_rate(self, t: FloatArray) -> FloatArray:
        """dγ_v/dt, rad/s."""
        return self.roll.angle_rate(t)

    # -- winch ------------------------------------------------------------------------
    def chord(self, t: FloatArray) -> FloatArray:
        """Straight winch–vehicle distance D(t), m; shape like t."""
        r = self.vehicle_position(t)
        return np.linalg.norm(np.asarray(self.winch_position) - r, axis=-1)

    def length(self, t: FloatArray) -> FloatArray:
        """Deployed unstretched length ℓ(t), m; shape like t."""
        p = self.payout
        t = np.asarray(t, dtype=float)
        if p.law == "fixed" or self.lower_end_free:
            if p.law == "table":
                return np.interp(t, p.table_time, p.table_length)  # type: ignore[arg-type]
            return np.full(t.shape, p.initial_length)
        if p.law == "chord":
            return p.initial_length + self.chord(t) - self.chord(np.asarray(self.t_start))
        if p.law == "travel":
            return p.initial_length + self.trajectory.travel(t)
        if p.law == "table":
            return np.interp(t, p.table_time, p.table_length)  # type: ignore[arg-type]
        raise ValueError(f"unknown payout law {p.law!r}")

    def length_rate(self, t: FloatArray, dt: float = 1e-4) -> FloatArray:
        """Pay-out rate dℓ/dt, m/s (central difference of :meth:`length`, exact for the laws here
        up to O(dt²))."""
        t = np.asarray(t, dtype=float)
        return (self.length(t + dt) - self.length(t - dt)) / (2.0 * dt)
