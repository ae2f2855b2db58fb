"""The initial static state, solved once and handed to every method.

The static equilibrium (all ∂/∂t dropped, the current at ``t_start`` acting on a cable at
rest) is solved in global vectors with the arc length s measured from the lower end:

    r' = (1+ε) t,   F' = −f(r, t),   M' = −(1+ε) t × F,   t' = (M/EI) × t,   ε = F·t/EA,

with f the shared distributed load (:func:`tetherlab.loads.point_load` and
:func:`~tetherlab.loads.distributed_load` with the scenario's
:class:`~tetherlab.loads.LoadParams`; zero twist, so the material normal is the geometric
one). In the flexible limit
(EI = 0) the state is (r, F) with t = F/|F|. The medium switches exactly at z = 0 through
an integration event (sharp switch, as in the shooting method).

Both ends are pinned in the static problem: a clamped end is clamped at the static tangent
(physics.md §2.5 note 2), so the initial state of every method is the pinned–pinned
equilibrium. A free lower end (tank test) hangs straight down in still water.

The flexible equilibrium is solved by single shooting from the lower end (damped Newton,
forward-difference Jacobian). With bending stiffness it is the start of a collocation solve
(``scipy.integrate.solve_bvp``, a wet and a dry sub-domain joined at the waterline), with EI
raised by continuation from a value where the flexible shape is a good guess.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from tetherlab.frames import geometric_frame, project_loads, unit
from tetherlab.loads import current_at, distributed_load, load_params, point_load, point_weight
from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


class StaticsError(RuntimeError):
    """The static equilibrium could not be found (names the scenario, residual and reason)."""


@dataclass(frozen=True)
class StaticState:
    """Static equilibrium sampled along the cable.

    Attributes
    ----------
    s : ndarray, shape (n,)
        Unstretched arc length from the lower end, m.
    position, tangent : ndarray, shape (n, 3)
    force, moment : ndarray, shape (n, 3)
        Internal force F and moment M (global vectors), N and N·m.
    wet_length : float
        Unstretched length in water, m (the s of the water-entry point when the vehicle is
        under water and the winch in air).
    entry_angle : float
        Elevation of the tangent at the crossing, rad (NaN without a crossing).
    length : float
        ℓ at ``t_start``, m.
    info : dict
        Solver statistics: method (single shooting, collocation, dynamic relaxation +
        collocation, analytic), iterations, residual, and ``warnings`` (list of str, e.g. that
        the fallback was used) for the method's ``RunStats.warnings``.
    """

    s: FloatArray
    position: FloatArray
    tangent: FloatArray
    force: FloatArray
    moment: FloatArray
    wet_length: float
    entry_angle: float
    length: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def tension(self) -> FloatArray:
        """Axial tension T = F·t, N; shape (n,)."""
        return np.sum(self.force * self.tangent, axis=1)

    def loads(self) -> dict[str, FloatArray]:
        """The six material-frame loads (zero twist); each shape (n,)."""
        return project_loads(self.force, self.moment, self.tangent, 0.0)

    def interpolate(self, s: FloatArray) -> dict[str, FloatArray]:
        """Linear interpolation of position, tangent, force and moment at arc lengths s.

        Parameters
        ----------
        s : ndarray, shape (m,)

        Returns
        -------
        dict with ``position``, ``tangent`` (renormalised), ``force``, ``moment``: (m, 3)
        """
        s = np.asarray(s, dtype=float)
        out = {}
        for name in ("position", "tangent", "force", "moment"):
            arr = getattr(self, name)
            out[name] = np.stack([np.interp(s, self.s, arr[:, k]) for k in range(3)], axis=1)
        out["tangent"] = unit(out["tangent"])
        return out

    @property
    def lower_tangent(self) -> FloatArray:
        """Tangent at s = 0; shape (3,)."""
        return self.tangent[0].copy()

    @property
    def upper_tangent(self) -> FloatArray:
        """Tangent at s = ℓ (the fairlead clamp direction); shape (3,)."""
        return self.tangent[-1].copy()


# ---------------------------------------------------------------------------------------
# piecewise integration with the waterline event (shared with the shooting method)
# ---------------------------------------------------------------------------------------


def integrate_across_waterline(
    rhs: Callable[[float, FloatArray, float], FloatArray],
    y0: FloatArray,
    s_span: tuple[float, float],
    z_index: int = 2,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    dense: bool = False,
    max_crossings: int = 8,
) -> tuple[FloatArray, list[float], list[Any]]:
    """Integrate y' = rhs(s, y, wet) in s, switching the medium where z = y[z_index] crosses 0.

    Parameters
    ----------
    rhs : callable
        ``rhs(s, y, wet) -> dy/ds`` with wet = 1 (water) or 0 (air).
    y0 : ndarray, shape (k,)
    s_span : (float, float)
    z_index : int
        Index of z in the state.
    rtol, atol : float
        DOP853 tolerances.
    dense : bool
        Keep dense output of every piece.
    max_crossings : int
        Refuse more crossings than this (a cable folding about the surface).

    Returns
    -------
    y_end : ndarray, shape (k,)
    crossings : list of float
        Arc lengths of the waterline crossings.
    pieces : list
        (s0, s1, wet, OdeSolution or None) for each piece.
    """
    s0, s1 = s_span
    y = np.asarray(y0, dtype=float)
    z0 = y[z_index]
    if z0 < 0.0:
        wet = 1.0
    elif z0 > 0.0:
        wet = 0.0
    else:  # on the surface: the medium the cable is heading into
        dz = rhs(s0, y, 1.0)[z_index]
        wet = 1.0 if dz < 0.0 else 0.0
    crossings: list[float] = []
    pieces: list[Any] = []
    s = s0
    while True:
        def event(_s: float, yy: FloatArray) -> float:
            return float(yy[z_index])

        event.terminal = True  # type: ignore[attr-defined]
        event.direction = 1.0 if wet == 1.0 else -1.0  # type: ignore[attr-defined]
        w = wet
        sol = solve_ivp(
            lambda ss, yy: rhs(ss, yy, w),
            (s, s1),
            y,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            events=event,
            dense_output=dense,
        )
        if sol.status < 0:
            raise FloatingPointError(f"integration failed at s = {sol.t[-1]:.6g} m: {sol.message}")
        if sol.status == 1 and sol.t_events[0].size:
            s_ev = float(sol.t_events[0][0])
            pieces.append((s, s_ev, wet, sol.sol))
            y = np.array(sol.y_events[0][0], dtype=float)
            y[z_index] = 0.0
            s = s_ev
            crossings.append(s_ev)
            wet = 1.0 - wet
            if len(crossings) > max_crossings:
                raise FloatingPointError(f"more than {max_crossings} waterline crossings")
            if s >= s1:
                return y, crossings, pieces
            continue
        pieces.append((s, s1, wet, sol.sol))
        yend = sol.y[:, -1]
        if not np.all(np.isfinite(yend)):
            raise FloatingPointError("non-finite state")
        return yend, crossings, pieces


# ---------------------------------------------------------------------------------------
# the static ODEs
# ---------------------------------------------------------------------------------------


class _StaticProblem:
    def __init__(self, scenario: Scenario) -> None:
        self.sc = scenario
        self.params = load_params(scenario)
        self.EA = scenario.cable.EA
        self.EI = scenario.cable.EI
        self.t0 = scenario.t_start
        self.uc = current_at(self.params, self.t0)
        self.has_current = any(u != 0.0 for u in self.uc)
        self.anisotropic = self.params.anisotropic != 0.0

    def load(self, t: FloatArray, wet: float, eps: float) -> FloatArray:
        """Distributed load on the cable at rest, N/m; shape (3,) (:func:`point_load`)."""
        nx = ny = nz = 0.0
        if self.anisotropic:
            nx, ny, nz = geometric_frame(t[None, :])[0][0]
        ux, uy, uz = self.uc
        fx, fy, fz, _ = point_load(
            self.params, ux, uy, uz, wet, t[0], t[1], t[2], 0.0, 0.0, 0.0, math.sqrt(1.0 + eps), nx, ny, nz
        )
        return np.array([fx, fy, fz])

    def net_weight(self, wet: float) -> float:
        """Net weight (m − ρ(F)A) g, N/m (:func:`point_weight`)."""
        return point_weight(self.params, wet)[0]

    def load_batch(self, t: FloatArray, wet: float, eps: FloatArray) -> FloatArray:
        """Distributed load at m points of one medium, N/m; shape (m, 3) (:func:`distributed_load`)."""
        m = t.shape[0]
        tc = np.ascontiguousarray(t)
        normal = np.ascontiguousarray(geometric_frame(tc)[0]) if self.anisotropic else np.zeros((0, 3))
        force = np.empty((m, 3))
        added = np.empty(m)
        distributed_load(
            self.params, self.t0, np.full(m, wet), tc, np.zeros((m, 3)), np.sqrt(1.0 + eps), normal, force, added,
            self.has_current and wet > 0.0,
        )
        return force

    def rhs_flexible(self, s: float, y: FloatArray, wet: float) -> FloatArray:
        F = y[3:6]
        T = math.sqrt(F @ F)
        t = F / T
        eps = T / self.EA
        dy = np.empty(6)
        dy[0:3] = (1.0 + eps) * t
        dy[3:6] = -self.load(t, wet, eps)
        return dy

    def rhs_bending(self, s: float, y: FloatArray, wet: float) -> FloatArray:
        t = y[3:6]
        F = y[6:9]
        M = y[9:12]
        eps = float(F @ t) / self.EA
        dy = np.empty(12)
        dy[0:3] = (1.0 + eps) * t
        dy[3:6] = np.cross(M / self.EI, t)
        dy[6:9] = -self.load(t, wet, eps)
        dy[9:12] = -(1.0 + eps) * np.cross(t, F)
        return dy


#: the shared statics' Newton converges when the end-position residual is below this × ℓ (the
#: problem's own length scale; the s-integration runs at rtol 1e-10, and its global error in the
#: end position reaches ~1e-8 ℓ on a slack or vertical line, so a tighter test would chase noise)
STATIC_RTOL = 1e-9
#: a Newton iteration whose line search finds no decrease, with a fresh Jacobian, has reached the
#: round-off of its own residual when that residual is within this factor of the tolerance: it is
#: accepted as converged (the achieved residual is recorded); above it, it is a real non-convergence
ROUND_OFF_FACTOR = 100.0


@dataclass(frozen=True)
class NewtonOutcome:
    """How a Newton solve ended.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The unknowns.
    iterations : int
        Newton iterations taken.
    residual : float
        Achieved residual (max norm), in the residual's units.
    tolerance : float
        The tolerance it was judged against, same units.
    stalled : bool
        True when it was accepted at a round-off stall (residual between the tolerance and
        ``ROUND_OFF_FACTOR`` × the tolerance, no decrease possible).
    """

    x: FloatArray
    iterations: int
    residual: float
    tolerance: float
    stalled: bool


def newton(
    residual: Callable[[FloatArray], FloatArray],
    p0: FloatArray,
    *,
    rtol: float,
    residual_scale: float,
    max_iter: int,
    scale: FloatArray,
    what: str,
    max_step: FloatArray | None = None,
) -> NewtonOutcome:
    """Damped Newton with a forward-difference Jacobian, a step limit and backtracking.

    Convergence is judged relative to the problem's own scale: the residual (max norm) must
    fall below ``rtol × residual_scale``. A line search that finds no decrease means the
    iteration has reached what its residual can resolve; that is accepted as converged when
    the residual is within ``ROUND_OFF_FACTOR`` of the tolerance (``stalled`` = True) and is a
    failure otherwise.

    Parameters
    ----------
    residual : callable
        ``residual(p) -> r``, r of shape (m,) in the units of ``residual_scale``.
    p0 : ndarray, shape (n,)
        Start.
    rtol : float
        Relative tolerance (dimensionless).
    residual_scale : float
        The residual's own scale (e.g. the cable length ℓ for an end-position residual, m).
    max_iter : int
    scale : ndarray, shape (n,)
        Scales of the unknowns (difference steps).
    what : str
        Names the solve in an error.
    max_step : ndarray, shape (n,), optional
        Caps each component of a Newton step, which keeps the iteration on the branch it
        starts from (a pinned stiff cable also has compressed, buckled equilibria).

    Raises
    ------
    StaticsError
        Singular Jacobian, no decrease above the round-off band, or no convergence in
        ``max_iter`` iterations; the message gives the residual and the tolerance.
    """
    if not (rtol > 0.0 and residual_scale > 0.0 and math.isfinite(rtol * residual_scale)):
        raise ValueError(f"{what}: rtol ({rtol!r}) and residual_scale ({residual_scale!r}) must be positive")
    tol = rtol * residual_scale
    p = np.asarray(p0, dtype=float).copy()
    r = residual(p)
    norm = float(np.max(np.abs(r)))
    for it in range(1, max_iter + 1):
        if norm < tol:
            return NewtonOutcome(p, it - 1, norm, tol, False)
        J = np.empty((r.size, p.size))
        for k in range(p.size):
            h = 1e-7 * max(abs(p[k]), scale[k])
            dp = p.copy()
            dp[k] += h
            J[:, k] = (residual(dp) - r) / h
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            raise StaticsError(f"{what}: singular Jacobian at iteration {it} (residual {norm:.3e}, "
                               f"tolerance {tol:.1e})") from None
        if max_step is not None:
            ratio = float(np.max(np.abs(step) / max_step))
            if ratio > 1.0:
                step = step / ratio
        lam = 1.0
        while lam > 1e-4:
            try:
                r_new = residual(p + lam * step)
                n_new = float(np.max(np.abs(r_new)))
            except FloatingPointError:
                n_new = math.inf
            if np.isfinite(n_new) and n_new < norm * (1.0 - 1e-4 * lam) or n_new < tol:
                break
            lam *= 0.5
        else:
            if norm <= ROUND_OFF_FACTOR * tol:
                # round-off: e.g. at a zero end force (a line hanging straight down to a neutral
                # body) r(ℓ) has a kink in F(0) and the difference Jacobian can go no further
                return NewtonOutcome(p, it, norm, tol, True)
            raise StaticsError(f"{what}: line search failed at iteration {it} (residual {norm:.3e}, "
                               f"{norm / tol:.3g} × the tolerance {tol:.1e})")
        p = p + lam * step
        r, norm = r_new, n_new
    if norm < tol:
        return NewtonOutcome(p, max_iter, norm, tol, False)
    raise StaticsError(f"{what}: no convergence in {max_iter} iterations (residual {norm:.3e}, tolerance {tol:.1e})")


def catenary_guess(
    chord: FloatArray, length: float, load: FloatArray
) -> FloatArray:
    """Inextensible-catenary estimate of the internal force at the lower end, N; shape (3,).

    The cable is treated as a catenary in the plane of the chord and the (uniform) load
    ``load`` (N/m, global), which gives a robust initial guess for shooting.

    Parameters
    ----------
    chord : ndarray, shape (3,)
        Vector from the lower end to the upper end, m.
    length : float
        Unstretched length, m.
    load : ndarray, shape (3,)
        Distributed load per unit length (e.g. net weight), N/m.
    """
    wmag = float(np.linalg.norm(load))
    e_down = load / wmag
    e_up = -e_down
    b = float(chord @ e_up)
    horiz = chord - b * e_up
    a = float(np.linalg.norm(horiz))
    L = max(length, math.hypot(a, b) * (1 + 1e-9))
    if a < 1e-9 * L:
        # chord along the load: hanging straight, tension of the part below
        return e_up * wmag * L * 0.5 + 1e-3 * np.cross(e_up, [1.0, 0.0, 0.0])
    e_a = horiz / a
    target = math.sqrt(max(L**2 - b**2, a**2 * (1 + 1e-12)))

    def f(c: float) -> float:
        return 2.0 * c * math.sinh(min(a / (2.0 * c), 700.0)) - target

    lo, hi = a / 1400.0, 1e3 * L
    while f(hi) > 0 and hi < 1e12 * L:
        hi *= 10.0
    c = brentq(f, lo, hi, xtol=1e-12 * L, maxiter=500)
    v = math.atanh(np.clip(b / L, -1 + 1e-15, 1 - 1e-15)) - a / (2.0 * c)
    H = c * wmag
    return H * (e_a + math.sinh(v) * e_up)


def _sample(pieces: list[Any], n: int, ell: float, dim: int) -> tuple[FloatArray, FloatArray]:
    s_grid = np.linspace(0.0, ell, n)
    knots = sorted({p[0] for p in pieces} | {p[1] for p in pieces})
    s_all = np.unique(np.concatenate([s_grid, np.asarray(knots)]))
    y = np.empty((s_all.size, dim))
    for k, s in enumerate(s_all):
        for s0, s1, _wet, sol in pieces:
            if s0 - 1e-12 <= s <= s1 + 1e-12:
                y[k] = sol(s)
                break
    return s_all, y


# ---------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------

_CACHE: dict[str, StaticState] = {}


def _key(scenario: Scenario) -> str:
    relevant = {k: scenario.raw.get(k) for k in ("cable", "environment", "winch", "lower_end")}
    relevant["prerun"] = scenario.simulation.prerun
    return hashlib.sha1(json.dumps(relevant, sort_keys=True, default=str).encode()).hexdigest()


def static_state(scenario: Scenario, n_samples: int = 401) -> StaticState:
    """The pinned–pinned static equilibrium at ``t_start`` (cached per scenario content).

    Parameters
    ----------
    scenario : Scenario
    n_samples : int
        Number of samples along s (the waterline crossing is added as a knot).

    Raises
    ------
    StaticsError
        If no equilibrium is found.
    """
    key = f"{_key(scenario)}:{n_samples}"
    if key not in _CACHE:
        _CACHE[key] = _solve(scenario, n_samples)
    return _CACHE[key]


def _solve(scenario: Scenario, n_samples: int) -> StaticState:
    pb = _StaticProblem(scenario)
    ell = float(scenario.motion.length(scenario.t_start))
    rw = np.asarray(scenario.winch.position, dtype=float)
    if scenario.lower_end_free:
        return _free_hanging(scenario, pb, ell, rw, n_samples)
    rv = np.asarray(scenario.motion.vehicle_position(scenario.t_start), dtype=float)
    chord = rw - rv
    if abs(np.linalg.norm(chord) - ell) < 1e-12 * ell:
        raise StaticsError(f"{scenario.name}: the cable is exactly taut; a static state needs slack or elasticity")
    w_mid = pb.load(unit(chord), 1.0 if (rv[2] + rw[2]) < 0 else 0.0, 0.0)
    if np.linalg.norm(w_mid) < 1e-9:
        w_mid = np.array([0.0, 0.0, -1e-3])
    F0 = catenary_guess(chord, ell, w_mid)

    def res_flex(p: FloatArray) -> FloatArray:
        y0 = np.concatenate([rv, p])
        yend, _, _ = integrate_across_waterline(pb.rhs_flexible, y0, (0.0, ell))
        return yend[0:3] - rw

    scale_f = np.full(3, max(1.0, float(np.linalg.norm(F0))))
    out = newton(res_flex, F0, rtol=STATIC_RTOL, residual_scale=ell, max_iter=60, scale=scale_f,
                 what=f"{scenario.name}: flexible statics")
    F0 = out.x
    info: dict[str, Any] = {"flexible_iterations": out.iterations, "residual_m": out.residual,
                            "residual_relative": out.residual / ell, "round_off_stall": out.stalled}

    if scenario.cable.EI == 0.0:
        y0 = np.concatenate([rv, F0])
        _, crossings, pieces = integrate_across_waterline(pb.rhs_flexible, y0, (0.0, ell), dense=True)
        s_all, y = _sample(pieces, n_samples, ell, 6)
        tangent = unit(y[:, 3:6])
        info["method"] = "single shooting (flexible)"
        return _state(s_all, y[:, 0:3], tangent, y[:, 3:6], np.zeros_like(tangent), crossings, ell, info)

    # bending: collocation started from the flexible shape
    T_est = float(np.linalg.norm(F0))
    info["kappa_l"] = math.sqrt(max(T_est, 1e-9) / scenario.cable.EI) * ell
    y0 = np.concatenate([rv, F0])
    _, crossings, pieces = integrate_across_waterline(pb.rhs_flexible, y0, (0.0, ell), dense=True)
    s_f, y_f = _sample(pieces, n_samples, ell, 6)
    T_max = float(np.max(np.linalg.norm(y_f[:, 3:6], axis=1)))
    stages = _continuation_stages(T_max, ell, scenario.cable.EI)
    try:
        s_all, y, crossings, col_info = _collocation(
            pb, _flexible_guess(s_f, y_f), crossings, (rv, rw, ell), scenario.name, stages, len(s_f)
        )
    except StaticsError as exc:
        # several equilibria (slack, light, bending-dominated cable): the one the dynamics settle to
        s_all, y, crossings, col_info = _relaxed_collocation(pb, s_f, y_f, (rv, rw, ell), scenario.name, str(exc))
    info.update(col_info)
    return _state(s_all, y[:, 0:3], unit(y[:, 3:6]), y[:, 6:9], y[:, 9:12], crossings, ell, info)


def _rhs_bending_vec(pb: "_StaticProblem", y: FloatArray, wet: float) -> FloatArray:
    """Vectorised static rod equations, y shape (12, m) → dy/ds shape (12, m)."""
    t = y[3:6].T
    F = y[6:9].T
    M = y[9:12].T
    eps = np.sum(F * t, axis=1) / pb.EA
    f = pb.load_batch(t, wet, eps)
    dy = np.empty_like(y)
    dy[0:3] = ((1.0 + eps)[:, None] * t).T
    dy[3:6] = np.cross(M / pb.EI, t).T
    dy[6:9] = -f.T
    dy[9:12] = (-(1.0 + eps)[:, None] * np.cross(t, F)).T
    return dy


GuessFn = Callable[[FloatArray, float], FloatArray]


def _flexible_guess(s_f: FloatArray, y_f: FloatArray) -> GuessFn:
    """``guess(s, EI) -> (12, m)`` from the flexible shape: r, t, F and M = EI t × t'."""
    t_f = unit(y_f[:, 3:6])
    F_f = y_f[:, 3:6]
    dt_ds = np.gradient(t_f, s_f, axis=0)

    def guess_at(s: FloatArray, ei: float) -> FloatArray:
        r = np.stack([np.interp(s, s_f, y_f[:, k]) for k in range(3)])
        t = unit(np.stack([np.interp(s, s_f, t_f[:, k]) for k in range(3)]).T).T
        F = np.stack([np.interp(s, s_f, F_f[:, k]) for k in range(3)])
        kap = np.stack([np.interp(s, s_f, dt_ds[:, k]) for k in range(3)])
        M = ei * np.cross(t.T, kap.T).T
        return np.vstack([r, t, F, M])

    return guess_at


def _continuation_stages(T_est: float, ell: float, EI_target: float, per_decade: int = 3) -> FloatArray:
    """EI values from one where the flexible shape is a good guess (T ℓ²/400) up to the target."""
    ei_start = min(EI_target, max(T_est, 1e-9) * ell**2 / 400.0)
    n_stages = (
        int(np.clip(math.ceil(math.log10(EI_target / ei_start) * per_decade), 1, 10 * per_decade))
        if EI_target > ei_start
        else 1
    )
    return np.geomspace(ei_start, EI_target, n_stages)


def _collocation(
    pb: "_StaticProblem",
    guess_at: GuessFn,
    crossings: list[float],
    ends: tuple[FloatArray, FloatArray, float],
    name: str,
    stages: FloatArray,
    n_out: int,
    max_nodes: int = 5000,
) -> tuple[FloatArray, FloatArray, list[float], dict[str, Any]]:
    """Pinned–pinned rod statics by collocation (``solve_bvp``) through the EI ``stages``.

    With one waterline crossing the cable is split into a wet and a dry sub-domain, each
    mapped to x ∈ [0, 1], joined at the unknown s_P with z(s_P) = 0 (physics.md §2.6), so the
    medium switch stays sharp. ``ends`` = (r at s = 0, r at s = ℓ, ℓ); ``guess_at(s, EI)``
    gives the (12, m) start; the result is sampled at about ``n_out`` points.
    """
    from scipy.integrate import solve_bvp

    rv, rw, ell = ends
    EI_target = pb.EI
    split = len(crossings) == 1
    sP0 = crossings[0] if split else 0.0
    if len(crossings) > 1:
        raise StaticsError(f"{name}: the static cable crosses the waterline {len(crossings)} times; not supported")
    wet_lower = 1.0 if rv[2] < 0.0 else 0.0
    x = np.linspace(0.0, 1.0, 41)
    scaleM = ell / EI_target

    def end_bc(ya: FloatArray, yb: FloatArray) -> list[FloatArray]:
        n0, b0 = geometric_frame(yb[3:6])
        Mb = yb[9:12]
        return [
            ya[0:3] - rv,
            ya[9:12] * scaleM,
            np.array([ya[3:6] @ ya[3:6] - 1.0]),
            yb[0:3] - rw,
            np.array([Mb @ n0 * scaleM, Mb @ b0 * scaleM]),
        ]

    def fun_split(xx: FloatArray, Y: FloatArray, p: FloatArray) -> FloatArray:
        sP = p[0]
        dw = sP * _rhs_bending_vec(pb, Y[:12], 1.0 if wet_lower else 0.0)
        da = (ell - sP) * _rhs_bending_vec(pb, Y[12:], 0.0 if wet_lower else 1.0)
        return np.vstack([dw, da])

    def bc_split(ya: FloatArray, yb: FloatArray, p: FloatArray) -> FloatArray:
        return np.concatenate(end_bc(ya[:12], yb[12:]) + [yb[:12] - ya[12:], [yb[2]]])

    def fun_one(xx: FloatArray, Y: FloatArray) -> FloatArray:
        return ell * _rhs_bending_vec(pb, Y, wet_lower)

    def bc_one(ya: FloatArray, yb: FloatArray) -> FloatArray:
        return np.concatenate(end_bc(ya, yb))

    ei0 = float(stages[0])
    if split:
        Y = np.vstack([guess_at(sP0 * x, ei0), guess_at(sP0 + (ell - sP0) * x, ei0)])
    else:
        Y = guess_at(ell * x, ei0)
    params: FloatArray | None = np.array([sP0]) if split else None
    xs = x
    sol = None
    try:
        for ei in stages:
            pb.EI = float(ei)
            if split:
                sol = solve_bvp(fun_split, bc_split, xs, Y, p=params, tol=1e-6, max_nodes=max_nodes)
            else:
                sol = solve_bvp(fun_one, bc_one, xs, Y, tol=1e-6, max_nodes=max_nodes)
            log.debug("stage EI=%g status=%s nodes=%d T0=%s", ei, sol.status, sol.x.size, sol.y[6:9, 0] @ sol.y[3:6, 0])
            if sol.status != 0:
                raise StaticsError(f"{name}: static collocation failed at EI = {ei:.4g} N·m²: {sol.message}")
            xs, Y = sol.x, sol.y
            if split:
                params = sol.p
    finally:
        pb.EI = EI_target
    assert sol is not None
    s_all, y, out_cross = _sample_collocation(sol, params, ell, n_out)
    return s_all, y, out_cross, {
        "method": "collocation (solve_bvp" + (", two sub-domains" if split else "") + ")",
        "continuation_stages": len(stages),
        "mesh_nodes": int(sol.x.size),
        "residual": float(np.max(sol.rms_residuals)),
    }


def _relaxed_collocation(
    pb: "_StaticProblem",
    s_f: FloatArray,
    y_f: FloatArray,
    ends: tuple[FloatArray, FloatArray, float],
    name: str,
    why: str,
) -> tuple[FloatArray, FloatArray, list[float], dict[str, Any]]:
    """Fallback: release the rod from the flexible shape, damp it to rest, then collocate at EI.

    Gives the equilibrium the dynamics settle to from the flexible catenary (dynamic
    relaxation, :mod:`tetherlab._statics_relax`), polished by one collocation solve.
    """
    from tetherlab._statics_relax import relax, rod_fields

    rv, rw, ell = ends
    n_seg = int(np.clip(math.ceil(ell / 0.5), 40, 200))
    s_nodes = np.linspace(0.0, ell, n_seg + 1)
    x0 = np.stack([np.interp(s_nodes, s_f, y_f[:, k]) for k in range(3)], axis=1)
    x0[0], x0[-1] = rv, rw
    T_max = float(np.max(np.linalg.norm(y_f[:, 3:6], axis=1)))
    ea_relax = min(pb.EA, 300.0 * max(T_max, 1e-3))
    rel = relax(x0, ell, pb.params, pb.t0, include_drag=pb.has_current, axial_stiffness=ea_relax)
    if not rel.converged and rel.residual > 1e-3:
        raise StaticsError(
            f"{name}: no static state: {why}; the dynamic relaxation fallback stopped at its cap of "
            f"{rel.iterations} iterations (force residual {rel.residual:.2e} of the load per node)"
        )
    z = rel.position[:, 2]
    k = np.nonzero(np.sign(z[1:]) * np.sign(z[:-1]) < 0)[0]
    crossings = [float(s_nodes[i] + (s_nodes[i + 1] - s_nodes[i]) * z[i] / (z[i] - z[i + 1])) for i in k]
    s_g, y_g = rod_fields(rel, pb.EI, ea_relax)

    def guess_at(s: FloatArray, ei: float) -> FloatArray:
        return np.stack([np.interp(s, s_g, y_g[:, j]) for j in range(12)])

    try:
        s_all, y, out_cross, info = _collocation(
            pb, guess_at, crossings, ends, name, np.array([pb.EI]), len(s_f), max_nodes=50000
        )
    except StaticsError as exc:
        raise StaticsError(f"{name}: no static state: {why}; after dynamic relaxation: {exc}") from None
    info["method"] = f"dynamic relaxation ({n_seg} segments) + {info['method']}"
    info["relaxation_iterations"] = rel.iterations
    info["relaxation_residual"] = rel.residual
    info["relaxation_gap_m"] = float(
        np.max(np.linalg.norm(rel.position - np.stack([np.interp(s_nodes, s_all, y[:, j]) for j in range(3)], axis=1), axis=1))
    )
    info["warnings"] = [f"static state by dynamic relaxation from the flexible catenary ({why})"]
    return s_all, y, out_cross, info


def _sample_collocation(
    sol: Any, params: FloatArray | None, ell: float, n_out: int
) -> tuple[FloatArray, FloatArray, list[float]]:
    """A collocation solution on a uniform s grid (plus the crossing): s (m,), y (m, 12), crossings."""
    if params is not None:
        sP = float(params[0])
        xw = np.linspace(0.0, 1.0, max(int(n_out * sP / ell), 20))
        xa = np.linspace(0.0, 1.0, max(int(n_out * (ell - sP) / ell), 20))
        yw = sol.sol(xw)[:12]
        ya = sol.sol(xa)[12:]
        s_all = np.concatenate([sP * xw, sP + (ell - sP) * xa[1:]])
        return s_all, np.hstack([yw, ya[:, 1:]]).T, [sP]
    xx = np.linspace(0.0, 1.0, n_out)
    return ell * xx, sol.sol(xx).T, []


def _free_hanging(scenario: Scenario, pb: _StaticProblem, ell: float, rw: FloatArray, n: int) -> StaticState:
    if pb.has_current:
        raise StaticsError(
            f"{scenario.name}: a free lower end starts hanging in still water; ramp the current from rest "
            "([environment.current] ramp_time > 0)"
        )
    s = np.linspace(0.0, ell, n)
    z_top = rw[2]
    # hanging straight down: z(s) = z_top − (ℓ − s)(stretch neglected in the position, < 1e-6 here)
    pos = np.tile(rw, (n, 1))
    pos[:, 2] = z_top - (ell - s)
    # tension of the part below s: T(s) = ∫0^s W ds', exact across the waterline
    crossings: list[float] = []
    if pos[0, 2] < 0.0 < z_top:
        sP = ell - z_top
        crossings.append(sP)
        Ww, Wa = pb.net_weight(1.0), pb.net_weight(0.0)
        T = np.where(s <= sP, Ww * s, Ww * sP + Wa * (s - sP))
    elif pos[0, 2] >= 0.0:
        T = pb.net_weight(0.0) * s
    else:
        T = pb.net_weight(1.0) * s
    tangent = np.tile([0.0, 0.0, 1.0], (n, 1))
    force = T[:, None] * tangent
    info = {"method": "analytic (free hanging, still water)", "iterations": 0, "residual": 0.0}
    return _state(s, pos, tangent, force, np.zeros_like(force), crossings, ell, info)


def _state(
    s: FloatArray,
    pos: FloatArray,
    tangent: FloatArray,
    force: FloatArray,
    moment: FloatArray,
    crossings: list[float],
    ell: float,
    info: dict[str, Any],
) -> StaticState:
    # wet length = unstretched length in water: the pieces between crossings alternate in medium
    bounds = [0.0] + sorted(crossings) + [ell]
    wet = pos[0, 2] < 0.0 if pos[0, 2] != 0.0 else (pos[min(1, len(pos) - 1), 2] < 0.0)
    wet_length = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        if wet:
            wet_length += b - a
        wet = not wet
    if crossings:
        sP = crossings[0]
        tP = unit(np.array([np.interp(sP, s, tangent[:, j]) for j in range(3)]))
        entry = float(math.asin(np.clip(tP[2], -1, 1)))
    else:
        entry = float("nan")
    info["crossings"] = list(crossings)
    info.setdefault("warnings", [])
    # the residual the state was accepted at, relative to its own scale: the collocation's (a rod),
    # else the flexible Newton's end-position residual over ℓ; 0 for the closed form
    info.setdefault("achieved_residual", float(info.get("residual", info.get("residual_relative", 0.0))))
    return StaticState(s=s, position=pos, tangent=tangent, force=force, moment=moment,
                       wet_length=float(wet_length), entry_angle=entry, length=ell, info=info)
