"""Boundary data and solutions of M1's ODE in s at one time node (see :mod:`.shooting`).

:class:`NodeProblem` maps the unknowns at s = 0 to the kernel's initial state and the state
at s = ℓ to scaled residuals; :class:`NodeSolution` holds one converged node. Both are
pure data with small numpy helpers; the integration is :mod:`.kernel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import geometric_frame, project_loads, unit
from tetherlab.loads import LoadParams
from tetherlab.solvers.shooting import kernel as K

FloatArray = NDArray[np.float64]


class _NewtonFailure(Exception):
    def __init__(self, reason: str, residual: float) -> None:
        super().__init__(reason)
        self.reason = reason
        self.residual = residual


def _perp_basis(t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors orthogonal to the unit vector t (continuous away from t ≈ ±x).

    e1 = unit(a − (a·t) t) with a = x̂ (or ŷ when |t_x| ≥ 0.9), e2 = t × e1; in scalars
    (called twice per time step).
    """
    tx, ty, tz = float(t[0]), float(t[1]), float(t[2])
    ax, ay = (1.0, 0.0) if abs(tx) < 0.9 else (0.0, 1.0)
    at = ax * tx + ay * ty + 0.0 * tz
    ex, ey, ez = ax - at * tx, ay - at * ty, 0.0 - at * tz
    n = math.sqrt(ex * ex + ey * ey + ez * ez)
    ex, ey, ez = ex / n, ey / n, ez / n
    return np.array([ex, ey, ez]), np.array([ty * ez - tz * ey, tz * ex - tx * ez, tx * ey - ty * ex])


def _twist_of(t: FloatArray, d: FloatArray) -> FloatArray:
    """Twist γ of the material normal d from the geometric normal n0, rad; t, d (n, 3) → (n,)."""
    n0, b0 = geometric_frame(t)
    return np.arctan2(np.sum(d * b0, axis=-1), np.sum(d * n0, axis=-1))


# ---------------------------------------------------------------------------------------
# boundary data of one time node
# ---------------------------------------------------------------------------------------


@dataclass
class NodeProblem:
    """Boundary data and parameters of the ODE in s at one time node.

    Parameters
    ----------
    length : float
        ℓ, m.
    n_steps : int
        RK4 steps along [0, ℓ].
    lower : {"pinned", "clamped", "free"}
    upper_bending : {"clamped", "pinned"}
    upper_torsion : {"fixed", "swivel"}
    flexible : bool
        EI = GJ = 0 (state r, F).
    r_lower : ndarray, shape (3,)
        Vehicle position (ignored for a free end), m.
    r_upper : ndarray, shape (3,)
        Winch position, m.
    t_lower_ref : ndarray, shape (3,)
        Reference (pinned) or clamp (clamped) tangent at s = 0.
    t_upper : ndarray, shape (3,)
        Clamp tangent at s = ℓ.
    twist_lower : float
        γ_v, rad.
    lp : LoadParams
        Cable and medium (:func:`tetherlab.loads.load_params`).
    par : ndarray, shape (N_PAR,)
        Numerical kernel parameters (BDF coefficients, time; :mod:`.kernel`).
    hist : tuple of ndarray
        The two stored time levels (knots, coefficients, extension rows) for the kernel.
    breaks : ndarray, shape (nb,)
        Kinks of the history (its waterline crossings), where the RK4 steps are split.
    body : tuple, optional
        A rigid-body lower end (:mod:`.body`): r(0) follows from F(0) by the body's
        BDF step in every shot (``r_lower`` is then only its prediction).
    """

    length: float
    n_steps: int
    lower: str
    upper_bending: str
    upper_torsion: str
    flexible: bool
    r_lower: FloatArray
    r_upper: FloatArray
    t_lower_ref: FloatArray
    t_upper: FloatArray
    twist_lower: float
    lp: LoadParams
    par: FloatArray
    hist: tuple[FloatArray, FloatArray, FloatArray]
    breaks: FloatArray
    EI: float
    GJ: float
    force_scale: float
    tol_position: float
    tol_angle: float
    tol_continuity: float
    #: a body lower end: the arguments of :func:`.kernel.lower_state_body` after (bc, p)
    body: tuple[Any, ...] | None = None
    e_lower: tuple[FloatArray, FloatArray] = field(init=False)
    e_upper: tuple[FloatArray, FloatArray] = field(init=False)
    _htab: FloatArray | None = field(init=False, default=None, repr=False)
    _bc: FloatArray | None = field(init=False, default=None, repr=False)
    _segment_cache: dict[int, tuple[int, NDArray[np.int_]]] = field(init=False, default_factory=dict, repr=False)
    _body_rv: FloatArray = field(init=False, default_factory=lambda: np.zeros(6), repr=False)

    def __setattr__(self, name: str, value: object) -> None:
        # the compiled boundary record and the history table follow the fields they are built from
        if not name.startswith("_"):
            object.__setattr__(self, "_bc", None)
            object.__setattr__(self, "_htab", None)
            object.__setattr__(self, "_segment_cache", {})
        object.__setattr__(self, name, value)

    def __post_init__(self) -> None:
        self.e_lower = _perp_basis(self.t_lower_ref)
        self.e_upper = _perp_basis(self.t_upper)

    @property
    def htab(self) -> FloatArray:
        """The history at the RK4 stages of every grid step, shape (n_steps, 3, 6); (1, 3, 0) when static.

        Computed once per node problem (:func:`.kernel.history_table`) and shared by
        every shot of the time step.
        """
        if self._htab is None:
            if self.par[K.P_DYN] > 0.0:
                hk, hc, he = self.hist
                self._htab = K.history_table(self.n_steps, self.h, self.par, hk, hc, he, self.breaks)
            else:
                self._htab = np.empty((1, 3, 0))
        return self._htab

    @property
    def h(self) -> float:
        return self.length / self.n_steps

    @property
    def ny(self) -> int:
        return 6 if self.flexible else 15

    @property
    def n_unknowns(self) -> int:
        if self.flexible:
            return 3
        if self.lower == "free":
            # F = M = 0 at a free end: M_t ≡ 0, the twist is a rigid rotation fixed after the solve
            return 5
        return 6

    @property
    def bc(self) -> FloatArray:
        """The boundary record of the compiled :func:`.kernel.lower_state` and ``end_residual``."""
        if self._bc is None:
            bc = np.zeros(K.N_BC)
            bc[K.BC_LOWER] = K.LOWER_CODES[self.lower]
            bc[K.BC_UPPER_BEND] = 0.0 if self.upper_bending == "clamped" else 1.0
            bc[K.BC_UPPER_TORS] = 0.0 if self.upper_torsion == "fixed" else 1.0
            bc[K.BC_FLEX] = 1.0 if self.flexible else 0.0
            bc[K.BC_R_LOWER:K.BC_R_LOWER + 3] = self.r_lower
            bc[K.BC_R_UPPER:K.BC_R_UPPER + 3] = self.r_upper
            bc[K.BC_T_REF:K.BC_T_REF + 3] = self.t_lower_ref
            bc[K.BC_EL1:K.BC_EL1 + 3], bc[K.BC_EL2:K.BC_EL2 + 3] = self.e_lower
            bc[K.BC_EU1:K.BC_EU1 + 3], bc[K.BC_EU2:K.BC_EU2 + 3] = self.e_upper
            bc[K.BC_TWIST] = self.twist_lower
            bc[K.BC_EI], bc[K.BC_GJ], bc[K.BC_LENGTH] = self.EI, self.GJ, self.length
            bc[K.BC_TOL_POS], bc[K.BC_TOL_ANG] = self.tol_position, self.tol_angle
            bc[K.BC_NPAR] = self.n_unknowns
            bc[K.BC_D_PROJECT] = 1.0 if self.vertical_reference else 0.0
            self._bc = bc
        return self._bc

    @property
    def vertical_reference(self) -> bool:
        """True when t_lower_ref is within ``VERTICAL_REF`` of vertical (the lower normal is projected)."""
        t = self.t_lower_ref
        return math.hypot(float(t[0]), float(t[1])) < K.VERTICAL_REF * float(np.linalg.norm(t))

    # -- unknowns at s = 0 ----------------------------------------------------------------
    def p_scale(self) -> FloatArray:
        """Typical size of each unknown (Jacobian steps, Newton step limits)."""
        ell, Fs = self.length, self.force_scale
        if self.flexible:
            return np.full(3, ell if self.lower == "free" else Fs)
        Ms = max(self.EI / ell, 1e-12)
        if self.lower == "pinned":
            return np.array([Fs, Fs, Fs, max(self.GJ / ell, 1e-12), 1.0, 1.0])
        if self.lower == "clamped":
            return np.array([Fs, Fs, Fs, Ms, Ms, Ms])
        return np.array([ell, ell, ell, 1.0, 1.0])

    def tangent_lower(self, a: float, b: float) -> FloatArray:
        e1, e2 = self.e_lower
        return unit(self.t_lower_ref + a * e1 + b * e2)

    def lower_state(self, p: FloatArray) -> FloatArray:
        """The state at s = 0 from the unknowns p; shape (ny,) (compiled: :func:`.kernel.lower_state`)."""
        out = np.empty(self.ny)
        if self.body is not None:
            K.lower_state_body(self.bc, np.ascontiguousarray(p, dtype=float), *self.body, out, self._body_rv)
            return out
        K.lower_state(self.bc, np.ascontiguousarray(p, dtype=float), out)
        return out

    def lower_state_reference(self, p: FloatArray) -> FloatArray:
        """:meth:`lower_state` in numpy (the specification the compiled one is tested against)."""
        if self.flexible:
            if self.lower == "free":
                # F = 0 at the tip: the kernel starts from the series solution (free_tip_tangent)
                return np.concatenate([p[0:3], np.zeros(3)])
            return np.concatenate([self.r_lower, p[0:3]])
        if self.lower == "pinned":
            t = self.tangent_lower(p[4], p[5])
            r, F, M, gam = self.r_lower, p[0:3], p[3] * t, self.twist_lower
        elif self.lower == "clamped":
            t = self.t_lower_ref
            r, F, M, gam = self.r_lower, p[0:3], p[3:6], self.twist_lower
        else:
            t = self.tangent_lower(p[3], p[4])
            d = _perp_basis(t)[0]  # continuous through a vertical tangent
            return np.concatenate([p[0:3], t, np.zeros(3), np.zeros(3), d])
        n0, b0 = geometric_frame(self.t_lower_ref if self.vertical_reference else t)
        d = math.cos(gam) * n0 + math.sin(gam) * b0
        if self.vertical_reference:
            d = unit(d - (d @ t) * t)
        return np.concatenate([r, t, F, M, d])

    def p_of_state(self, y: FloatArray) -> FloatArray:
        """Inverse of :meth:`lower_state` (a guess from a full state at s = 0)."""
        if self.flexible:
            return (y[0:3] if self.lower == "free" else y[3:6]).copy()
        t = unit(y[3:6])
        e1, e2 = self.e_lower
        c = t @ self.t_lower_ref
        a, b = (t @ e1) / c, (t @ e2) / c
        if self.lower == "pinned":
            return np.array([y[6], y[7], y[8], y[9:12] @ t, a, b])
        if self.lower == "clamped":
            return y[6:12].copy()
        return np.array([y[0], y[1], y[2], a, b])

    # -- residuals at s = ℓ ---------------------------------------------------------------
    def end_residual(self, y: FloatArray) -> FloatArray:
        """Winch-end residuals divided by their tolerances (converged when all |·| ≤ 1); compiled."""
        out = np.empty(self.n_unknowns)
        K.end_residual(self.bc, np.ascontiguousarray(y, dtype=float), out)
        return out

    def end_residual_reference(self, y: FloatArray) -> FloatArray:
        """:meth:`end_residual` in numpy (the specification the compiled one is tested against)."""
        dr = (y[0:3] - self.r_upper) / self.tol_position
        if self.flexible:
            return dr
        t = y[3:6]
        tn = t / math.sqrt(t @ t)
        M = y[9:12]
        ell = self.length
        if self.upper_bending == "clamped":
            e1, e2 = self.e_upper
            bend = np.array([tn @ e1, tn @ e2])
        else:
            # M⊥ in a basis fixed by the reference winch tangent (continuous through vertical)
            e1, e2 = self.e_upper
            Mp = M - (M @ tn) * tn
            bend = np.array([Mp @ e1, Mp @ e2]) * ell / self.EI
        out = [dr, bend / self.tol_angle]
        if self.n_unknowns == 6:
            if self.upper_torsion == "fixed":
                n0, b0 = geometric_frame(tn)
                d = y[12:15]
                tors = math.atan2(float(d @ b0), float(d @ n0))
            else:
                tors = float(M @ tn) * ell / max(self.GJ, 1e-300)
            out.append(np.array([tors / self.tol_angle]))
        return np.concatenate(out)

    def state_scale(self) -> FloatArray:
        """Scale of each state component (multiple-shooting unknowns and continuity)."""
        ell, Fs = self.length, self.force_scale
        if self.flexible:
            return np.array([ell] * 3 + [Fs] * 3)
        Ms = max(self.EI / ell, Fs * ell * 1e-3)
        return np.array([ell] * 3 + [1.0] * 3 + [Fs] * 3 + [Ms] * 3 + [1.0] * 3)


@dataclass
class NodeSolution:
    """Converged solution at one time node.

    Attributes
    ----------
    s : ndarray, shape (n,)
        Node arc lengths, m.
    y : ndarray, shape (n, ny)
        States at the nodes (see :mod:`tetherlab.solvers.shooting.kernel`).
    p : ndarray
        Unknowns at s = 0.
    wet_length : float
        s of the first waterline crossing (ℓ all wet, 0 all dry), m.
    entry_angle : float
        Elevation of the tangent at the crossing, rad (NaN without one).
    iterations, jacobians : int
    residual : float
        Largest residual / tolerance at convergence.
    segments : int
        1 for single shooting, K for multiple shooting.
    crossings : ndarray, shape (m, 1 + ny)
        s and the state at each waterline crossing.
    """

    s: FloatArray
    y: FloatArray
    p: FloatArray
    wet_length: float
    entry_angle: float
    iterations: int
    jacobians: int
    residual: float
    segments: int
    flexible: bool
    crossings: FloatArray = field(default_factory=lambda: np.zeros((0, 16)))

    @property
    def position(self) -> FloatArray:
        return self.y[:, 0:3]

    @property
    def tangent(self) -> FloatArray:
        return unit(self.y[:, 3:6])

    @property
    def force(self) -> FloatArray:
        return self.y[:, 3:6] if self.flexible else self.y[:, 6:9]

    @property
    def moment(self) -> FloatArray:
        return np.zeros((self.y.shape[0], 3)) if self.flexible else self.y[:, 9:12]

    def twist(self) -> FloatArray:
        """γ at the nodes, rad; zeros in the flexible limit."""
        if self.flexible:
            return np.zeros(self.y.shape[0])
        return _twist_of(self.tangent, self.y[:, 12:15])

    def loads(self, twist: FloatArray | None = None) -> dict[str, FloatArray]:
        """The six material-frame loads at the nodes; each shape (n,)."""
        return project_loads(self.force, self.moment, self.tangent, self.twist() if twist is None else twist)


def kappa_length(EI: float, T: float, mu_n: float, dt: float, c: float, ell: float) -> float:
    """κℓ of the modified Helmholtz operator of one implicit step (physics.md §2.6).

    EI κ⁴ − T κ² − c μ_n/Δt² = 0 (c = 1 BDF1, 9/4 BDF2); flexible: κ² = c μ_n/(T Δt²);
    static (dt = inf): κ² = T/EI.
    """
    T = max(T, 1e-9)
    q = 0.0 if not math.isfinite(dt) else c * mu_n / dt**2
    if EI > 0.0:
        k2 = (T + math.sqrt(T * T + 4.0 * EI * q)) / (2.0 * EI)
    else:
        k2 = q / T
    return math.sqrt(k2) * ell


def segment_nodes(pb: NodeProblem, segments: int) -> tuple[int, NDArray[np.int_]]:
    """Shooting segments K and their grid nodes (indices 0 … n_steps), shape (K + 1,).

    Equal segments, except in the flexible limit with a free lower end: there T ≈ g s and
    κ ∝ 1/√s near the tip, so the nodes s_j = ℓ (j/K)² give every segment the same ∫κ ds.
    """
    cache = pb._segment_cache
    if segments in cache:
        return cache[segments]
    N = pb.n_steps
    Kseg = max(1, min(segments, N // 4))
    frac = np.linspace(0.0, 1.0, Kseg + 1)
    if pb.flexible and pb.lower == "free":
        frac = frac**2
    nodes = np.round(frac * N).astype(int)
    if np.any(np.diff(nodes) < 1):
        nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
    cache[segments] = (Kseg, nodes)
    return Kseg, nodes
