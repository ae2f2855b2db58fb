"""M1, the paper's method: backward differences in time, shooting in arc length.

At each time node t_i the rod equations become an ODE in s (physics.md §2.4, Form B:
positions are states, V^i = 𝒟r^i and a^i = 𝒟V^i with BDF1 on the first step and BDF2
after, the history r^{i-1}, r^{i-2}, V^{i-1}, V^{i-2} interpolated in s by cubic splines split
at each level's waterline crossings, where the curvature jumps).
The ODE is integrated from the vehicle end (s = 0) to the winch (s = ℓ) by a compiled
fixed-step RK4 (:mod:`tetherlab.solvers._shooting_kernel`) in global vectors (r, t, F, M and
the material normal d), which avoids the Euler-angle gimbal lock at a vertical tangent; the
medium switches sharply at z = 0 inside the step that crosses the surface.

The unknowns at s = 0 (physics.md §2.6) are found by damped Newton on the winch-end
residuals (position, tangent or moments, twist or torsion), with a forward-difference
Jacobian that is reused across steps while it keeps converging, a linear predictor from the
two previous steps and residuals scaled by their tolerances. Implicit inertia makes single
shooting ill-conditioned when κℓ is large (EI κ⁴ − T κ² − c μ_n/Δt² = 0); multiple shooting
(segments ≲ 8/κ by default — 12/κ proved too long for the forward-difference Jacobian at
Δt = 0.025 s —, full states at the interior nodes, continuity residuals) is used then, chosen
per step by the κℓ rule (option ``shooting``); in ``auto`` mode a step that fails is retried
with twice and four times the segments. The RK4 step in s keeps κ·ds ≤ 0.15: the implicit
step makes the ODE in s stiff, and the RK4 error ∝ (κ ds)⁴ is fed back through 1/Δt².

Start-up: the pinned–pinned static state from :func:`tetherlab.statics.static_state` is the
initial guess of M1's own static solve (same shooting, ∂/∂t dropped); the history starts at
rest (r^{-1} = r^{-2} = r^0, V = 0). New material paid out at the winch gets the virtual
history r^j(s) = r_w + (s − ℓ^j) t_w, V^j(s) = V^j(ℓ^j) (physics.md §3).

Boundary conditions (physics.md §2.5): vehicle pinned (M⊥ = 0, tangent unknown) or clamped
(tangent fixed at the static one, moments unknown), twist γ(0) = γ_v(t); or a free lower
end (F = M = 0, position and tangent unknown; M_t ≡ 0, so the twist is a rigid turn, set by
γ(ℓ) = 0 after the solve). Winch clamped at the static tangent or pinned; torsion
fixed (γ = 0) or swivel (M_t = 0). Flexible limit (EI = GJ = 0): state (r, F), t = F/|F|.
"""

from __future__ import annotations

import itertools
import logging
import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from tetherlab.frames import geometric_frame, project_loads, unit
from tetherlab.result import Result, ResultRecorder
from tetherlab.scenario import Scenario, ScenarioError
from tetherlab.solvers import SolverError
from tetherlab.solvers import _shooting_kernel as K
from tetherlab.statics import static_state

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

VARIANTS: tuple[str, ...] = ("default",)
METHOD = "shooting"

#: option name -> (default, description)
OPTIONS: dict[str, tuple[Any, str]] = {
    "shooting": ("auto", "auto | single | multiple: shooting variant (auto: the κℓ rule)"),
    "kappa_l_max": (15.0, "auto rule: single shooting while κℓ ≤ this"),
    "segment_kappa": (8.0, "multiple shooting: segments of length ≲ segment_kappa/κ"),
    "ms_segments": (0, "number of multiple-shooting segments (0: from segment_kappa)"),
    "ds": (0.25, "largest RK4 step in s, m"),
    "kappa_h_max": (0.15, "largest κ·ds of the implicit step (RK4 accuracy on the stiff modes)"),
    "min_steps": (40, "fewest RK4 steps along the cable"),
    "max_steps": (4000, "most RK4 steps along the cable"),
    "tol_position": (1e-8, "Newton tolerance on the winch position residual, m"),
    "tol_angle": (1e-9, "Newton tolerance on angle residuals (and moments × ℓ/EI), rad"),
    "tol_continuity": (1e-10, "multiple shooting: tolerance on scaled continuity residuals"),
    "max_newton": (30, "largest number of Newton iterations per time step"),
    "fd_step": (1e-8, "relative step of the forward-difference Jacobian"),
    "reuse_jacobian": (True, "reuse the previous Jacobian while Newton keeps converging"),
    "inertia": (True, "false: the quasi-steady sub-case (drag kept, inertia dropped)"),
}


def _check_options(scenario: Scenario, options: dict[str, Any] | None) -> dict[str, Any]:
    opts = {k: v[0] for k, v in OPTIONS.items()}
    for key, value in (options or {}).items():
        if key not in OPTIONS:
            raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value,
                                f"one of the shooting options {sorted(OPTIONS)}")
        default = OPTIONS[key][0]
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "true or false")
        elif isinstance(default, str):
            if value not in ("auto", "single", "multiple"):
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "auto, single or multiple")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "a non-negative integer")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ScenarioError(scenario.source, f"[methods.shooting] {key}", value, "a positive number")
            value = float(value)
        opts[key] = value
    return opts


class _NewtonFailure(Exception):
    def __init__(self, reason: str, residual: float) -> None:
        super().__init__(reason)
        self.reason = reason
        self.residual = residual


def _perp_basis(t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors orthogonal to the unit vector t (continuous away from t ≈ ±x)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = unit(a - (a @ t) * t)
    e2 = np.cross(t, e1)
    return e1, e2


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
    par : ndarray, shape (N_PAR,)
        Kernel parameters (BDF coefficients, current, material).
    hist : tuple of ndarray
        The two stored time levels (knots, coefficients, extension rows) for the kernel.
    breaks : ndarray, shape (nb,)
        Kinks of the history (its waterline crossings), where the RK4 steps are split.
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
    par: FloatArray
    hist: tuple[FloatArray, FloatArray, FloatArray]
    breaks: FloatArray
    EI: float
    GJ: float
    force_scale: float
    tol_position: float
    tol_angle: float
    tol_continuity: float
    e_lower: tuple[FloatArray, FloatArray] = field(init=False)
    e_upper: tuple[FloatArray, FloatArray] = field(init=False)

    def __post_init__(self) -> None:
        self.e_lower = _perp_basis(self.t_lower_ref)
        self.e_upper = _perp_basis(self.t_upper)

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

    # -- unknowns at s = 0 ----------------------------------------------------------------
    def p_scale(self) -> FloatArray:
        """Typical size of each unknown (Jacobian steps, Newton step limits)."""
        ell, Fs = self.length, self.force_scale
        if self.flexible:
            return np.full(3, Fs)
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
        """The state at s = 0 from the unknowns p; shape (ny,)."""
        if self.flexible:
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
        n0, b0 = geometric_frame(t)
        d = math.cos(gam) * n0 + math.sin(gam) * b0
        return np.concatenate([r, t, F, M, d])

    def p_of_state(self, y: FloatArray) -> FloatArray:
        """Inverse of :meth:`lower_state` (a guess from a full state at s = 0)."""
        if self.flexible:
            return y[3:6].copy()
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
        """Winch-end residuals divided by their tolerances (converged when all |·| ≤ 1)."""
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
        States at the nodes (see :mod:`tetherlab.solvers._shooting_kernel`).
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


# ---------------------------------------------------------------------------------------
# the shooting solve at one time node
# ---------------------------------------------------------------------------------------


class _Shooter:
    """Single or multiple shooting with damped Newton and a (reusable) FD Jacobian."""

    def __init__(self, opts: dict[str, Any]) -> None:
        self.opts = opts
        self.J: FloatArray | None = None
        self.J_key: tuple[Any, ...] | None = None
        self.cross = np.zeros(4)
        self.xrec = np.zeros((8, 16))

    def _integrate(self, pb: NodeProblem, y0: FloatArray, i0: int, i1: int, rec: FloatArray | None = None) -> FloatArray:
        record = 1 if rec is not None else 0
        buf = rec if rec is not None else np.empty((1, pb.ny))
        hk, hc, he = pb.hist
        return K.integrate(y0, i0, i1, pb.h, 1 if pb.flexible else 0, pb.par, hk, hc, he, pb.breaks, buf, record,
                           self.cross, self.xrec)

    def solve(self, pb: NodeProblem, x0: FloatArray, segments: int) -> tuple[FloatArray, int, int, float]:
        """Newton on the unknowns x (p, then the interior states for segments > 1).

        Returns
        -------
        x, iterations, jacobian evaluations, final residual (max |R|/tol)
        """
        N = pb.n_steps
        Kseg = max(1, min(segments, N // 4))
        nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
        npar = pb.n_unknowns
        ny = pb.ny
        sc = pb.state_scale()
        xs = np.concatenate([pb.p_scale()] + [sc] * (Kseg - 1))
        n_end = npar

        def starts(x: FloatArray) -> list[FloatArray]:
            return [pb.lower_state(x[:npar])] + [x[npar + ny * j: npar + ny * (j + 1)] for j in range(Kseg - 1)]

        def seg_res(j: int, yend: FloatArray, x: FloatArray) -> FloatArray:
            if j < Kseg - 1:
                nxt = x[npar + ny * j: npar + ny * (j + 1)]
                return (yend - nxt) / sc / pb.tol_continuity
            return pb.end_residual(yend)

        def residual(x: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
            st = starts(x)
            ends = []
            out = []
            for j in range(Kseg):
                ye = self._integrate(pb, st[j], nodes[j], nodes[j + 1])
                if not np.all(np.isfinite(ye)):
                    raise FloatingPointError("non-finite state in the s-integration")
                ends.append(ye)
                out.append(seg_res(j, ye, x))
            return np.concatenate(out), ends

        def row_block(j: int) -> slice:
            return slice(ny * j, ny * (j + 1)) if j < Kseg - 1 else slice(ny * (Kseg - 1), ny * (Kseg - 1) + n_end)

        def jacobian(x: FloatArray, r: FloatArray, ends: list[FloatArray]) -> FloatArray:
            n = x.size
            J = np.zeros((r.size, n))
            fd = self.opts["fd_step"]
            for k in range(n):
                hk = fd * max(abs(x[k]), xs[k])
                xp = x.copy()
                xp[k] += hk
                j = 0 if k < npar else 1 + (k - npar) // ny
                s0 = pb.lower_state(xp[:npar]) if j == 0 else xp[npar + ny * (j - 1): npar + ny * j]
                ye = self._integrate(pb, s0, nodes[j], nodes[j + 1])
                rb = row_block(j)
                J[rb, k] = (seg_res(j, ye, xp) - r[rb]) / hk
                if j >= 1:  # the continuity residual of the previous segment
                    rp = row_block(j - 1)
                    J[rp, k] = (seg_res(j - 1, ends[j - 1], xp) - r[rp]) / hk
            return J

        x = np.asarray(x0, dtype=float).copy()
        try:
            r, ends = residual(x)
        except FloatingPointError as exc:
            raise _NewtonFailure(f"predictor: {exc}", math.inf) from None
        norm = float(np.max(np.abs(r)))
        key = (Kseg, x.size, pb.flexible, pb.lower)
        J = self.J if (self.opts["reuse_jacobian"] and self.J_key == key) else None
        fresh = False
        n_jac = 0
        max_step = xs * np.where(np.arange(x.size) < npar, 0.5, 0.5)
        if not pb.flexible and pb.lower in ("pinned", "free"):
            ang = [4, 5] if pb.lower == "pinned" else [3, 4]
            max_step[ang] = 0.3
        it = 0
        while norm > 1.0:
            if it >= self.opts["max_newton"]:
                raise _NewtonFailure(f"no convergence in {it} Newton iterations", norm)
            if J is None:
                J = jacobian(x, r, ends)
                n_jac += 1
                fresh = True
            it += 1
            try:
                with np.errstate(all="ignore"):
                    step = np.linalg.solve(J, -r)
                if not np.all(np.isfinite(step)):
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:
                raise _NewtonFailure("singular shooting Jacobian", norm) from None
            ratio = float(np.max(np.abs(step) / max_step))
            if ratio > 1.0:
                step = step / ratio
            lam = 1.0
            accepted = False
            while lam > 1e-3:
                try:
                    r_new, ends_new = residual(x + lam * step)
                    n_new = float(np.max(np.abs(r_new)))
                except FloatingPointError:
                    n_new = math.inf
                if np.isfinite(n_new) and (n_new < (0.5 if not fresh else 1.0 - 1e-4 * lam) * norm or n_new <= 1.0):
                    accepted = True
                    break
                if not fresh:
                    break
                lam *= 0.5
            if not accepted:
                if not fresh:
                    J = None  # stale Jacobian: recompute here and retry
                    continue
                raise _NewtonFailure(f"line search failed at Newton iteration {it}", norm)
            dx = lam * step
            if self.opts["reuse_jacobian"]:
                # Broyden's rank-one update keeps the reused Jacobian close to the current one
                J = J + np.outer((r_new - r) - J @ dx, dx) / float(dx @ dx)
            x = x + dx
            r, ends, norm = r_new, ends_new, n_new
            fresh = False
        self.J, self.J_key = J, key
        return x, it, n_jac, norm

    def finish(self, pb: NodeProblem, x: FloatArray, segments: int) -> NodeSolution:
        """Integrate the converged unknowns once more, recording every node."""
        N = pb.n_steps
        Kseg = max(1, min(segments, N // 4))
        nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
        npar, ny = pb.n_unknowns, pb.ny
        rec = np.empty((N + 1, ny))
        first_cross = math.nan
        tz = math.nan
        crossings: list[FloatArray] = []
        for j in range(Kseg):
            y0 = pb.lower_state(x[:npar]) if j == 0 else x[npar + ny * (j - 1): npar + ny * j]
            self._integrate(pb, y0, nodes[j], nodes[j + 1], rec)
            nc = min(int(self.cross[0]), self.xrec.shape[0])
            crossings += [self.xrec[c, : 1 + ny].copy() for c in range(nc)]
            if self.cross[0] > 0 and not np.isfinite(first_cross):
                first_cross, tz = float(self.cross[1]), float(self.cross[2])
        if pb.lower == "free" and not pb.flexible:
            # M_t ≡ 0: the material frame is fixed up to a rigid turn; choose γ(ℓ) = 0
            t = unit(rec[:, 3:6])
            d = rec[:, 12:15]
            g_top = float(_twist_of(t[-1:], d[-1:])[0])
            c, sn = math.cos(-g_top), math.sin(-g_top)
            rec[:, 12:15] = c * d + sn * np.cross(t, d)
            for xc in crossings:
                tc, dc = unit(xc[4:7]), xc[13:16].copy()
                xc[13:16] = c * dc + sn * np.cross(tc, dc)
        s = np.linspace(0.0, pb.length, N + 1)
        if np.isfinite(first_cross):
            wet, entry = first_cross, math.asin(max(-1.0, min(1.0, tz)))
        else:
            wet, entry = (pb.length if rec[0, 2] < 0 else 0.0), math.nan
        return NodeSolution(s=s, y=rec, p=x[:npar].copy(), wet_length=wet, entry_angle=entry, iterations=0,
                            jacobians=0, residual=0.0, segments=Kseg, flexible=pb.flexible,
                            crossings=np.array(sorted(crossings, key=lambda r: r[0])).reshape(-1, 1 + ny))


# ---------------------------------------------------------------------------------------
# scenario → kernel parameters
# ---------------------------------------------------------------------------------------


def _base_par(scenario: Scenario, opts: dict[str, Any]) -> FloatArray:
    c = scenario.cable
    env = scenario.environment
    ld = scenario.loads
    Ww, Wa = ld.net_weight(np.array([1.0, 0.0]))
    mun_w, mun_a = ld.normal_inertia(np.array([1.0, 0.0]))
    par = np.zeros(K.N_PAR)
    par[K.P_EA] = c.EA
    par[K.P_EI] = c.EI
    par[K.P_GJ] = c.GJ
    par[K.P_M] = c.mass_per_length
    par[K.P_MUN_W] = mun_w
    par[K.P_MUN_A] = mun_a
    par[K.P_W_W] = Ww
    par[K.P_W_A] = Wa
    par[K.P_RHO_W] = env.water_density
    par[K.P_RHO_A] = env.air_density
    par[K.P_D] = c.diameter
    par[K.P_CN] = c.drag_normal
    par[K.P_CB] = c.drag_binormal
    par[K.P_CTL] = c.drag_tangential * c.tangential_drag_length
    par[K.P_ANISO] = 1.0 if (c.drag_binormal != c.drag_normal or c.drag_law == "componentwise") else 0.0
    par[K.P_COMPWISE] = 1.0 if c.drag_law == "componentwise" else 0.0
    par[K.P_INERTIA] = 1.0 if opts["inertia"] else 0.0
    return par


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


# ---------------------------------------------------------------------------------------
# the time loop
# ---------------------------------------------------------------------------------------


@dataclass
class _History:
    """One stored time level: (r, V) piecewise cubic in s, split at the waterline crossings.

    The curvature jumps where the weight does, so one spline across the waterline would carry
    an O(h²) interpolation error into 𝒟r and 𝒟²r (amplified by 1/Δt and 1/Δt²); splitting at
    the crossings keeps the history O(h⁴) on each smooth piece.
    """

    knots: FloatArray  # (n,)
    coef: FloatArray  # (n, 4, 6), the last row unused
    ext: FloatArray  # (N_EXT,)
    cuts: FloatArray  # (m,) the waterline crossings (kinks)

    def at(self, s: FloatArray) -> FloatArray:
        """(r, V) at arc lengths s with the virtual extension beyond ℓ^j; shape (m, 6)."""
        return K.piece_eval_many(np.ascontiguousarray(s, dtype=float), self.knots, self.coef, self.ext)


def _history_of(sol: NodeSolution, V_nodes: FloatArray, V_cross: FloatArray) -> _History:
    """Piecewise-cubic history from a converged node solution and its material velocities."""
    y = sol.y
    pts_s = [sol.s]
    pts_r = [y[:, 0:3]]
    pts_v = [V_nodes]
    cut = [float(c[0]) for c in sol.crossings]
    if cut:
        pts_s.append(sol.crossings[:, 0])
        pts_r.append(sol.crossings[:, 1:4])
        pts_v.append(V_cross)
    s_all = np.concatenate(pts_s)
    vals = np.hstack([np.concatenate(pts_r), np.concatenate(pts_v)])
    order = np.argsort(s_all, kind="stable")
    s_all, vals = s_all[order], vals[order]
    # drop nodes that nearly coincide with a crossing (keep the crossing)
    h = sol.s[1] - sol.s[0]
    keep = np.ones(s_all.size, dtype=bool)
    for c in cut:
        near = (np.abs(s_all - c) < 1e-6 * h) & (np.abs(s_all - c) > 0.0)
        keep &= ~near
    s_all, vals = s_all[keep], vals[keep]
    breaks = [0.0] + cut + [float(sol.s[-1])]
    knots_l: list[FloatArray] = []
    coef_l: list[FloatArray] = []
    for a, b in itertools.pairwise(breaks):
        m = (s_all >= a - 1e-12) & (s_all <= b + 1e-12)
        sp, vp = s_all[m], vals[m]
        if sp.size < 2:
            continue
        if sp.size >= 4:
            c = CubicSpline(sp, vp, axis=0).c  # (4, n-1, 6)
        else:  # two or three points: piecewise linear
            c = np.zeros((4, sp.size - 1, 6))
            c[2] = np.diff(vp, axis=0) / np.diff(sp)[:, None]
            c[3] = vp[:-1]
        knots_l.append(sp[:-1])
        coef_l.append(np.transpose(c, (1, 0, 2)))
    knots = np.concatenate(knots_l + [np.array([float(sol.s[-1])])])
    coef = np.concatenate(coef_l + [np.zeros((1, 4, 6))])
    if sol.flexible:
        F = y[-1, 3:6]
        T = float(np.linalg.norm(F))
        dr = F / T  # the stretch (< 1e-5 for the cables in use) is left out of the extension
    else:
        dr = unit(y[-1, 3:6])
    ext = np.zeros(K.N_EXT)
    ext[0] = float(sol.s[-1])
    ext[1:4] = y[-1, 0:3]
    ext[4:7] = dr
    ext[7:10] = V_nodes[-1]
    ext[10] = knots.size
    return _History(knots=np.ascontiguousarray(knots), coef=np.ascontiguousarray(coef), ext=ext,
                    cuts=np.array(cut, dtype=float))


def _hv_at(levels: list[_History], w1: float, w2: float, s: FloatArray) -> FloatArray:
    """History part of the velocity, w1 r^{i-1}(s) + w2 r^{i-2}(s); shape (m, 3)."""
    out = w1 * levels[0].at(s)[:, 0:3]
    if w2 != 0.0:
        out += w2 * levels[1].at(s)[:, 0:3]
    return out


def _pack(levels: list[_History]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The kernel's history arrays (hk, hc, he) from up to two stored levels (newest first)."""
    n = max(h.knots.size for h in levels)
    hk = np.full((2, n), np.inf)
    hc = np.zeros((2, n, 4, 6))
    he = np.zeros((2, K.N_EXT))
    for j, h in enumerate(levels[:2]):
        hk[j, : h.knots.size] = h.knots
        hc[j, : h.coef.shape[0]] = h.coef
        he[j] = h.ext
    if len(levels) == 1:
        hk[1], hc[1], he[1] = hk[0], hc[0], he[0]
    return hk, hc, he


_NO_HISTORY = (np.full((2, 2), np.inf), np.zeros((2, 2, 4, 6)), np.zeros((2, K.N_EXT)))


def _problem(scenario: Scenario, opts: dict[str, Any], par: FloatArray, t: float, ell: float, n_steps: int,
             hist: tuple[FloatArray, FloatArray, FloatArray], t_lower_ref: FloatArray, t_upper: FloatArray, static: bool,
             force_scale: float, breaks: FloatArray | None = None) -> NodeProblem:
    c = scenario.cable
    flexible = c.EI == 0.0
    if scenario.lower_end_free:
        lower = "free"
    else:
        lower = "pinned" if static else scenario.lower_end.bending
    return NodeProblem(
        length=ell, n_steps=n_steps, lower=lower,
        upper_bending="pinned" if static else scenario.winch.bending,
        upper_torsion=scenario.winch.torsion, flexible=flexible,
        r_lower=np.zeros(3) if scenario.lower_end_free else np.asarray(scenario.motion.vehicle_position(t), dtype=float),
        r_upper=np.asarray(scenario.winch.position, dtype=float),
        t_lower_ref=t_lower_ref, t_upper=t_upper,
        twist_lower=0.0 if scenario.lower_end_free else float(scenario.motion.roll_angle(t)),
        par=par, hist=hist, breaks=np.zeros(0) if breaks is None else np.sort(np.asarray(breaks, dtype=float)),
        EI=c.EI, GJ=c.GJ, force_scale=force_scale,
        tol_position=opts["tol_position"], tol_angle=opts["tol_angle"], tol_continuity=opts["tol_continuity"],
    )


def _validate(scenario: Scenario) -> None:
    c = scenario.cable
    if c.EI == 0.0 and scenario.lower_end_free:
        raise ScenarioError(scenario.source, "[cable] bending_stiffness", 0.0,
                            "EI > 0 with a free lower end (the flexible limit is singular at T = 0)")
    if c.EI > 0.0 and c.GJ == 0.0 and not scenario.lower_end_free and scenario.winch.torsion == "fixed":
        raise ScenarioError(scenario.source, "[cable] torsional_stiffness", 0.0,
                            "GJ > 0 with a torsion-fixed winch, or [winch] torsion = \"swivel\"")
    if c.EI == 0.0 and (c.drag_binormal != c.drag_normal or c.drag_law == "componentwise"):
        raise ScenarioError(scenario.source, "[cable] drag_binormal", c.drag_binormal,
                            "drag_binormal = drag_normal and the cross-flow law in the flexible limit (no material frame)")


def _n_steps(scenario: Scenario, opts: dict[str, Any], ell_max: float, dt: float) -> int:
    """RK4 steps along the cable: ds ≤ ``ds`` and κ·ds ≤ ``kappa_h_max``.

    The implicit step turns the ODE in s into a stiff one with growth rate κ (largest where
    the tension is lowest, estimated from the initial static state); RK4 resolves it to
    O((κ ds)⁴), and this error is fed back through the 1/Δt² of the BDF acceleration.
    """
    n = max(int(opts["min_steps"]), math.ceil(ell_max / opts["ds"]))
    st = static_state(scenario)
    T_min = float(np.min(np.linalg.norm(st.force, axis=1)))
    mu_n = float(scenario.loads.normal_inertia(np.array([1.0]))[0])
    if scenario.cable.EI == 0.0:
        T_min = max(T_min, 1e-6)
    kappa = kappa_length(scenario.cable.EI, T_min, mu_n, dt, 2.25, 1.0)
    n = max(n, math.ceil(ell_max * kappa / opts["kappa_h_max"]))
    if n > opts["max_steps"]:
        raise ScenarioError(scenario.source, "[methods.shooting] max_steps", opts["max_steps"],
                            f"at least {n} RK4 steps (κ = {kappa:.3g} 1/m at Δt = {dt} s, κ·ds ≤ {opts['kappa_h_max']})")
    return n


def static_solve(scenario: Scenario, options: dict[str, Any] | None = None, *,
                 upper_tangent: FloatArray | None = None, upper_bending: str | None = None,
                 lower_twist: float | None = None, guess: dict[str, FloatArray] | None = None,
                 n_steps: int | None = None) -> NodeSolution:
    """M1's own static solve at ``scenario.t_start`` (the shooting at one node with ∂/∂t dropped).

    By default pinned–pinned, started from :func:`tetherlab.statics.static_state`. The
    keywords give other boundary data for tests (e.g. a horizontally clamped cantilever).

    Parameters
    ----------
    scenario : Scenario
    options : dict, optional
        Shooting options (see :data:`OPTIONS`).
    upper_tangent : ndarray, shape (3,), optional
        Clamp tangent at s = ℓ (implies ``upper_bending = "clamped"`` unless given).
    upper_bending : {"clamped", "pinned"}, optional
    lower_twist : float, optional
        γ at the vehicle, rad (default γ_v(t_start)).
    guess : dict, optional
        ``p`` (unknowns at s = 0) and/or ``lower_tangent``: replaces the statics guess.
    n_steps : int, optional
        RK4 steps along the cable (default from the options ``ds`` and ``min_steps``).

    Returns
    -------
    NodeSolution
    """
    _validate(scenario)
    opts = _check_options(scenario, options)
    par = _base_par(scenario, opts)
    par[K.P_UX:K.P_UZ + 1] = scenario.environment.current.at(scenario.t_start)
    t0 = scenario.t_start
    ell = float(scenario.motion.length(t0))
    if n_steps is None:
        n_steps = max(int(opts["min_steps"]), math.ceil(ell / opts["ds"]))
    if guess is None or "p" not in guess:
        st = static_state(scenario)
        y_low = np.concatenate([st.position[0], st.tangent[0], st.force[0], st.moment[0], np.zeros(3)])
        t_ref = unit(st.tangent[0])
        Fs = max(float(np.max(np.linalg.norm(st.force, axis=1))), 1e-6)
        t_up = unit(st.tangent[-1])
    else:
        st = None
        y_low = None
        t_ref = unit(np.asarray(guess.get("lower_tangent", upper_tangent if upper_tangent is not None else [0, 1, 0]), dtype=float))
        Fs = max(abs(scenario.loads.net_weight(np.array([1.0]))[0]) * ell, scenario.cable.EI / ell**2, 1e-3)
        t_up = t_ref
    if upper_tangent is not None:
        t_up = unit(np.asarray(upper_tangent, dtype=float))
    pb = _problem(scenario, opts, par, t0, ell, n_steps, _NO_HISTORY, t_ref, t_up, True, Fs)
    if upper_tangent is not None or upper_bending is not None:
        pb.upper_bending = upper_bending or "clamped"
    if lower_twist is not None:
        pb.twist_lower = float(lower_twist)
    if guess is not None and "p" in guess:
        p0 = np.asarray(guess["p"], dtype=float)
        if pb.lower != "free":
            pb.force_scale = max(pb.force_scale, float(np.linalg.norm(p0[0:3])))
    elif pb.flexible:
        p0 = st.force[0].copy()
    else:
        p0 = pb.p_of_state(y_low)
    T_est = Fs
    kl = kappa_length(pb.EI, T_est, par[K.P_MUN_W], math.inf, 1.0, ell)
    sh = _Shooter(opts)
    segments = 1
    if opts["shooting"] == "multiple" or (opts["shooting"] == "auto" and kl > opts["kappa_l_max"]):
        segments = opts["ms_segments"] or max(2, math.ceil(kl / opts["segment_kappa"]))
    x0 = p0
    if segments > 1:
        x0 = _interior_guess_from_static(pb, p0, st, segments)
    try:
        x, it, nj, res = sh.solve(pb, x0, segments)
    except _NewtonFailure as exc:
        raise SolverError(METHOD, f"static start-up: {exc.reason}", time=t0 + 0.0, step=0, residual=exc.residual) from None
    sol = sh.finish(pb, x, segments)
    sol.iterations, sol.jacobians, sol.residual = it, nj, res
    return sol


def _interior_guess_from_static(pb: NodeProblem, p0: FloatArray, st: Any, segments: int) -> FloatArray:
    N = pb.n_steps
    Kseg = max(1, min(segments, N // 4))
    nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
    parts = [p0]
    for j in range(1, Kseg):
        s = nodes[j] * pb.h
        if st is None:
            raise ScenarioError(None, "[methods.shooting] shooting", "multiple", "single shooting with a custom guess")
        g = st.interpolate(np.array([s]))
        t = g["tangent"][0]
        n0, _ = geometric_frame(t)
        y = np.concatenate([g["position"][0], t, g["force"][0], g["moment"][0], n0])
        parts.append(y[:pb.ny] if not pb.flexible else np.concatenate([g["position"][0], g["force"][0]]))
    return np.concatenate(parts)


def solve(scenario: Scenario, *, variant: str | None = None, options: dict[str, Any] | None = None,
          progress: bool = False) -> Result:
    """Run M1 on a scenario (the solver contract of :mod:`tetherlab.solvers`).

    Parameters
    ----------
    scenario : Scenario
    variant : str, optional
        Only ``"default"``.
    options : dict, optional
        See :data:`OPTIONS`; unknown keys raise ScenarioError.
    progress : bool
        tqdm progress bar.

    Returns
    -------
    Result
        Outputs at ``scenario.output_times()``; meta["step_stats"] holds per step the time,
        Newton iterations, Jacobian evaluations, residual (max |R|/tol), κℓ and the
        shooting variant used.

    Raises
    ------
    SolverError
        No convergence, singular Jacobian or a non-finite state, naming step, time, residual.
    ScenarioError
        Unknown or invalid options; output times off the time grid.
    """
    if variant not in (None, "default"):
        raise KeyError(f"method 'shooting' has no variant {variant!r}; it offers {list(VARIANTS)}")
    wall0 = _time.perf_counter()
    opts = _check_options(scenario, options)
    _validate(scenario)
    sim = scenario.simulation
    dt = sim.dt
    t_start = scenario.t_start
    n_time = round((sim.duration + sim.prerun) / dt)
    times = t_start + dt * np.arange(n_time + 1)
    out_times = scenario.output_times()
    out_steps = np.round((out_times - t_start) / dt).astype(int)
    off = np.abs(times[np.clip(out_steps, 0, n_time)] - out_times)
    if np.any(off > 1e-6 * dt) or np.any(out_steps > n_time):
        raise ScenarioError(scenario.source, "[simulation] output_interval", sim.output_interval,
                            f"a multiple of dt = {dt} s (M1 outputs at its time nodes)")
    want = {int(k): float(tt) for k, tt in zip(out_steps, out_times)}

    lengths = np.asarray(scenario.motion.length(times), dtype=float)
    ell_max = float(np.max(lengths))
    n_steps = _n_steps(scenario, opts, ell_max, dt)

    # static start-up (M1's own solve from the shared static state)
    sol0 = static_solve(scenario, options, n_steps=n_steps)
    recorder = ResultRecorder(scenario.sigma())
    stats: dict[str, list[Any]] = {"time": [], "iterations": [], "jacobians": [], "residual": [], "kappa_l": [],
                                   "shooting": []}

    def record(i: int, sol: NodeSolution) -> None:
        if i not in want:
            return
        gam = sol.twist()
        recorder.record(want[i], float(sol.s[-1]), sol.s, sol.position, sol.loads(gam), twist=gam,
                        wet_length=sol.wet_length, entry_angle=sol.entry_angle)

    record(0, sol0)
    t_up = sol0.tangent[-1].copy()
    t_low = sol0.tangent[0].copy()
    par0 = _base_par(scenario, opts)
    par0[K.P_DYN] = 1.0
    mu_n_w = float(par0[K.P_MUN_W])
    hist: list[_History] = [_history_of(sol0, np.zeros((sol0.s.size, 3)), np.zeros((sol0.crossings.shape[0], 3)))]
    sols: list[NodeSolution] = [sol0]
    shooter = _Shooter(opts)
    Fs = max(float(np.max(np.linalg.norm(sol0.force, axis=1))), 1e-6)
    iterator: Any = range(1, n_time + 1)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"shooting {scenario.name}", unit="step", leave=False)
    for i in iterator:
        t = float(times[i])
        ell = float(lengths[i])
        bdf2 = i >= 2
        if bdf2:
            cv, w1, w2 = 1.5 / dt, -2.0 / dt, 0.5 / dt
        else:
            cv, w1, w2 = 1.0 / dt, -1.0 / dt, 0.0
        levels = [hist[-1], hist[-2]] if bdf2 else [hist[-1]]
        par = par0.copy()
        par[K.P_CV] = cv
        par[K.P_CA] = cv
        par[K.P_HW1] = w1
        par[K.P_HW2] = w2
        par[K.P_UX:K.P_UZ + 1] = scenario.environment.current.at(t)

        pb = _problem(scenario, opts, par, t, ell, n_steps, _pack(levels), t_low, t_up, False, Fs,
                      breaks=np.concatenate([lv.cuts for lv in levels]))

        # shooting variant by the κℓ rule
        # (κ grows with T for a rod, and as 1/√T in the flexible limit)
        T_prev = np.linalg.norm(sols[-1].force, axis=1)
        T_kappa = float(np.min(T_prev)) if pb.flexible else float(np.max(T_prev))
        kl = kappa_length(pb.EI, T_kappa, mu_n_w, dt, 2.25 if bdf2 else 1.0, ell)
        mode = opts["shooting"]
        if mode == "auto":
            mode = "single" if kl <= opts["kappa_l_max"] else "multiple"
        segments = 1 if mode == "single" else (opts["ms_segments"] or max(2, math.ceil(kl / opts["segment_kappa"])))
        try:
            sol = _solve_with_fallback(shooter, pb, sols, segments, kl, opts)
        except _NewtonFailure as exc:
            raise SolverError(METHOD, f"{exc.reason} ({'single' if segments == 1 else f'multiple shooting, {segments} segments'}, κℓ = {kl:.3g})",
                              time=t, step=i, residual=exc.residual) from None
        it, nj, res = sol.iterations, sol.jacobians, sol.residual
        V = cv * sol.position + _hv_at(levels, w1, w2, sol.s)
        xc = sol.crossings
        Vc = cv * xc[:, 1:4] + _hv_at(levels, w1, w2, xc[:, 0]) if xc.shape[0] else np.zeros((0, 3))
        hist.append(_history_of(sol, V, Vc))
        if len(hist) > 2:
            hist.pop(0)
        sols.append(sol)
        if len(sols) > 3:
            sols.pop(0)
        for key, val in (("time", t), ("iterations", it), ("jacobians", nj), ("residual", res), ("kappa_l", kl),
                         ("shooting", "single" if sol.segments == 1 else f"multiple:{sol.segments}")):
            stats[key].append(val)
        record(i, sol)
    meta = {
        "method": METHOD,
        "scheme": "Form B, BDF1 then BDF2 in time, RK4 in s with a sharp waterline switch",
        "rk4_steps": n_steps,
        "static_start": {"iterations": sol0.iterations, "residual": sol0.residual, "segments": sol0.segments},
        "step_stats": stats,
        "shooting_used": sorted(set(stats["shooting"])),
        "kappa_l_max": max(stats["kappa_l"]) if stats["kappa_l"] else None,
        "newton_iterations_total": int(sum(stats["iterations"])),
        "jacobians_total": int(sum(stats["jacobians"])),
        "solve_wall_time_s": _time.perf_counter() - wall0,
        "flexible": scenario.cable.EI == 0.0,
    }
    return recorder.build(meta)


def _solve_with_fallback(shooter: _Shooter, pb: NodeProblem, sols: list[NodeSolution], segments: int, kl: float,
                         opts: dict[str, Any]) -> NodeSolution:
    """Solve one step; in ``auto`` mode a failure is retried with more segments (twice at most)."""
    tries = [segments]
    if opts["shooting"] == "auto" and not opts["ms_segments"]:
        k = max(2, math.ceil(kl / opts["segment_kappa"])) if segments == 1 else segments
        tries += [2 * k if segments > 1 else k, 4 * k if segments > 1 else 2 * k]
    its = 0
    njs = 0
    F_prev = float(np.max(np.linalg.norm(sols[-1].force, axis=1)))
    for n, seg in enumerate(tries):
        try:
            x, it, nj, res = shooter.solve(pb, _predict(pb, sols, seg), seg)
            its, njs = its + it, njs + nj
            sol = shooter.finish(pb, x, seg)
            # a converged root far from the previous state is another branch, not this one
            F_new = float(np.max(np.linalg.norm(sol.force, axis=1)))
            if not np.all(np.isfinite(sol.y)) or F_new > 10.0 * F_prev + 10.0 * pb.force_scale:
                raise _NewtonFailure(f"implausible jump of the largest internal force ({F_prev:.4g} → {F_new:.4g} N)", res)
            sol.iterations, sol.jacobians, sol.residual = its, njs, res
            return sol
        except _NewtonFailure as exc:
            shooter.J = None
            if n == len(tries) - 1:
                raise
            log.info("%s with %d segment(s); retrying with %d", exc.reason, seg, tries[n + 1])
    raise AssertionError("unreachable")


def _predict(pb: NodeProblem, sols: list[NodeSolution], segments: int) -> FloatArray:
    """Linear predictor 2x^{i-1} − x^{i-2} for p and the interior states (node-index aligned)."""
    N = pb.n_steps
    Kseg = max(1, min(segments, N // 4))
    nodes = np.round(np.linspace(0, N, Kseg + 1)).astype(int)
    last = sols[-1]
    prev = sols[-2] if len(sols) >= 2 else None

    def ext(a: FloatArray, b: FloatArray | None) -> FloatArray:
        return a if b is None else 2.0 * a - b

    def at(sol: NodeSolution, s: float) -> FloatArray:
        return np.array([np.interp(s, sol.s, sol.y[:, c]) for c in range(sol.y.shape[1])])

    p = ext(pb.p_of_state(last.y[0]), pb.p_of_state(prev.y[0]) if prev is not None else None)
    parts = [p]
    for j in range(1, Kseg):
        s = nodes[j] * pb.h
        parts.append(ext(at(last, s), at(prev, s) if prev is not None else None))
    return np.concatenate(parts)
