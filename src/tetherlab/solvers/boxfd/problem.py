"""The record of one M3 run: everything fixed for it, its scales and its counters (private to M3)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams
from tetherlab.scenario import Scenario
from tetherlab.solvers.boxfd import kernels as K

FloatArray = NDArray[np.float64]


@dataclass
class Problem:
    """Everything fixed for one run (and the run's counters)."""

    sc: Scenario
    flex: bool
    nc: int
    P: FloatArray
    lp: LoadParams
    prm: FloatArray
    flg: NDArray[np.int64]
    vec: FloatArray
    xsc: FloatArray
    l0: float
    vscale: float
    opts: dict[str, Any]
    twist_offset: tuple[float, float] = (0.0, 0.0)
    #: Jacobians, residual evaluations, Newton iterations, line searches accepted at the floor
    counts: dict[str, int] = field(default_factory=lambda: {"jacobians": 0, "residuals": 0, "newton": 0, "floor": 0})
    #: the kept factorised Jacobian (key, factors, pivots) of :func:`tetherlab.solvers.boxfd.newton.newton`
    lu: tuple[Any, FloatArray, NDArray[np.int64]] | None = None
    #: dynamic row scales by node count
    rsc_cache: dict[int, FloatArray] = field(default_factory=dict)
    #: the rigid-body lower end and its controller (docs/vehicle.md), None for other lower ends
    body: Any = None  # a boxfd.body.BodyRun (not imported: that module takes this record)

    @property
    def bp(self) -> Any:
        """The body record for the kernels; None without a body (numba then prunes the body's rows)."""
        return None if self.body is None else self.body.params

    @property
    def fmark(self) -> bool | None:
        """True in the flexible limit, None for a rod (numba then prunes the flexible equations)."""
        return True if self.flex else None

    @property
    def nb0(self) -> int:
        return 3 if self.flex else 6

    @property
    def band(self) -> tuple[int, int]:
        return self.nb0 + self.nc - 1, 2 * self.nc - 1 - self.nb0

    def row_scales(self, nn: int, static: bool) -> FloatArray:
        """Row scales of the residual: each row divided by its natural size."""
        F, M, V, ell = self.xsc[0], (self.xsc[3] if not self.flex else 1.0), self.vscale, self.sc.cable.length
        l0 = self.l0
        if self.flex:
            cell = np.array([l0 / F, l0 / F, l0 / F] + ([1.0] * 3 if static else [l0 / V] * 3))
            up = np.full(3, 1.0 / ell if static else 1.0 / V)
            low = np.array([1.0 / F, l0 / F, l0 / F]) if self.flg[K.F_FREE] == 1 else up.copy()
        else:
            cell = np.array([l0 / F] * 3 + [l0 / M] * 3 + ([1.0] * 3 if static else [l0 / V] * 3) + [l0] * 3)
            if self.flg[K.F_FREE] == 1:
                low = np.array([1.0 / F] * 3 + [1.0 / M] * 3)
            else:
                low = np.array([1.0 / ell if static else 1.0 / V] * 3 + [1.0, 1.0 / M, 1.0 / M])
                if self.flg[K.F_LCLAMP] == 1:
                    low[4:6] = 1.0
            up = np.array([1.0 / ell if static else 1.0 / V] * 3 + [1.0 / M if self.flg[K.F_SWIVEL] == 1 else 1.0, 1.0 / M, 1.0 / M])
            if self.flg[K.F_UCLAMP] == 1:
                up[4:6] = 1.0
        if self.body is not None and not static:  # the body's equation of motion, N
            low[:3] = 1.0 / F
        return np.concatenate([low, np.tile(cell, nn - 1), up])

    def static_xsc(self) -> FloatArray:
        """Scales of the static unknowns (positions instead of velocities: the cable length)."""
        x = self.xsc.copy()
        ip = 1 if self.flex else 9  # the position unknowns
        x[ip:ip + 3] = self.sc.cable.length
        return x
