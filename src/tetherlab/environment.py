"""Media: water below z = 0, air above; densities, gravity and the current.

Frame O-xyz: origin on the still water surface, z up, water where z < 0 (design.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Current:
    """A uniform current in the water, optionally ramped linearly from rest.

    Parameters
    ----------
    velocity : ndarray, shape (3,)
        Full current velocity in the global frame, m/s.
    ramp_time : float
        Time over which the current grows linearly from 0 (at t = 0) to ``velocity``, s.
        Zero means the current is present from the start (and before it).
    """

    velocity: FloatArray = field(default_factory=lambda: np.zeros(3))
    ramp_time: float = 0.0

    def at(self, t: float | FloatArray) -> FloatArray:
        """Current velocity at time(s) t, m/s.

        Parameters
        ----------
        t : float or ndarray, shape (nt,)

        Returns
        -------
        ndarray, shape (3,) or (nt, 3)
        """
        t_arr = np.asarray(t, dtype=float)
        if self.ramp_time > 0.0:
            factor = np.clip(t_arr / self.ramp_time, 0.0, 1.0)
        else:
            factor = np.ones_like(t_arr)
        return np.multiply.outer(factor, np.asarray(self.velocity, dtype=float))

    @property
    def is_still(self) -> bool:
        """True when there is no current at any time."""
        return not np.any(np.asarray(self.velocity) != 0.0)


@dataclass(frozen=True)
class Environment:
    """The pool: water below z = 0 down to the floor at z = −water_depth, air above.

    Parameters
    ----------
    water_depth : float
        Depth of the pool floor below the surface, m.
    water_density, air_density : float
        ρ_w and ρ_a, kg/m³.
    gravity : float
        g, m/s².
    current : Current
        The current in the water (air is still).
    """

    water_depth: float = 20.0
    water_density: float = 1006.0
    air_density: float = 1.205
    gravity: float = 9.81
    current: Current = field(default_factory=Current)
