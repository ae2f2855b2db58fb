"""The vehicle as a rigid body: its record, loads, controllers and equation of motion (#12).

A ``[lower_end] kind = "body"`` scenario replaces the prescribed vehicle path by a body with
translational dynamics (3 DOF) whose attitude is prescribed (heading plus roll). Every method
that supports a body (``MethodSpec.supports_body``) couples its cable to the same pure,
compiled functions here; docs/vehicle.md says what each method does with them.

Equation of motion (world frame, z up)::

    M(t, z) a = F_ext(t, r, v) + F_thr + F_teth,       M = m I + (ρ(F)/ρ_w) R diag(m_a) Rᵀ

* F_ext: weight, buoyancy and drag (:func:`tetherlab.loads.body_load`): (ρ(F) V − m) g ẑ plus
  the quadratic drag ½ρ C_i A_i |u_i| u_i per body axis on the velocity relative to the current,
  F·D(ρ_w, U_c − v) + (1 − F)·D(ρ_a, −v), the cable's partial-submergence rule.
* F_thr: the thrust, held constant between the controller's sample instants (a digital
  controller, the same clock for every method; :func:`controller_update`).
* F_teth: the force of the tether on the body, the internal force at s = 0:
  F(0) = T t + S_n n + S_b b (physics.md §1.1; positive tension pulls the body toward the winch).
* R (3, 3): body → world, R = R_z(ψ) R_x(γ(t)): heading ψ, roll γ(t) about the body x axis
  (the ``roll_rate``/``roll_max``/``roll_start`` law of a prescribed vehicle).
* F ∈ [0, 1]: the body's wet fraction, a linear ramp over its height (sharp without ``size``).

The added mass is taken at the body's own acceleration (no fluid-acceleration term for a
ramped current, as for the cable). With M constant (fully wet, no roll), M a = d(M v)/dt, so
the momentum balance M Δv = ∫ (F_ext + F_thr + F_teth) dt holds exactly.

All compiled functions take the :class:`BodyParams` record ``b`` and the cable's
:class:`~tetherlab.loads.LoadParams` ``p`` (for the media, gravity and current) as arguments;
vectors are float64 arrays of shape (3,), written into ``out`` arrays (no allocation).
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams, body_load, current_at, medium_density

if typing.TYPE_CHECKING:  # pragma: no cover
    from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]

#: controller kinds and depth modes (``[lower_end.controller]``)
CONTROLLER_KINDS: tuple[str, ...] = ("track", "constant", "none")
DEPTH_MODES: tuple[str, ...] = ("hold", "free")


# ---------------------------------------------------------------------------------------
# the scenario's description (validated by tetherlab.scenario)
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerSpec:
    """``[lower_end.controller]``: how the body's thrust is chosen.

    Parameters
    ----------
    kind : {"track", "constant", "none"}
        ``track``: follow the lower end's motion law (``[lower_end.motion]``) with a PI speed
        controller on the horizontal velocity (its integral is the position error) plus an
        integral of the position error, so a steady pull does not leave the body behind its
        track, and, with ``depth = "hold"``, a PID on depth;
        ``constant``: a fixed thrust ``thrust`` (world frame, N; e.g. a bollard pull that holds
        the body off against its tether); ``none``: no thrust (the body hangs or drifts).
    depth : {"hold", "free"}
        ``free``: no vertical thrust (the world-vertical thrust component is removed).
    bandwidth : float
        ω, rad/s; default gains (a triple pole at −ω on each axis): speed k_p = 3ωM,
        k_i = 3ω²M, position k_ii = ω³M; depth k_p = 3ω²M, k_i = ω³M, k_d = 3ωM, with M the
        mass plus the added mass of the axis.
    speed_kp, speed_ki, position_ki, depth_kp, depth_ki, depth_kd : float or None
        Explicit gains (N·s/m, N/m, N/(m·s); N/m, N/(m·s), N·s/m); None = from ``bandwidth``.
    sample_time : float
        Controller period, s (a whole multiple of ``[simulation] dt``); the thrust is held
        between samples.
    thrust : tuple of float
        ``constant`` only: the thrust, N, world frame (x, y, z); not clipped by ``max_thrust``.
    """

    kind: str = "none"
    depth: str = "free"
    bandwidth: float = 0.5
    speed_kp: float | None = None
    speed_ki: float | None = None
    position_ki: float | None = None
    depth_kp: float | None = None
    depth_ki: float | None = None
    depth_kd: float | None = None
    sample_time: float = 0.1
    thrust: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class BodySpec:
    """``[lower_end] kind = "body"``: the vehicle's rigid-body data (SI, body axes x, y, z).

    Parameters
    ----------
    mass : float
        m, kg (in air).
    added_mass : ndarray, shape (3,)
        m_a per body axis when fully submerged, kg (scaled by ρ(F)/ρ_w out of the water).
    displaced_volume : float
        V, m³ (fully submerged).
    drag_coefficients, drag_areas : ndarray, shape (3,)
        C_i and the projected areas A_i normal to each body axis, m².
    max_thrust : ndarray, shape (3,)
        Largest thrust magnitude per body axis, N.
    size : ndarray, shape (3,), or None
        Box length, width, height, m (the wet-fraction ramp over the height; the drawing).
    heading : float
        ψ, azimuth of the body x axis from +x, anticlockwise about +z, rad.
    controller : ControllerSpec
    """

    mass: float
    added_mass: FloatArray
    displaced_volume: float
    drag_coefficients: FloatArray
    drag_areas: FloatArray
    max_thrust: FloatArray
    size: FloatArray | None = None
    heading: float = 0.0
    controller: ControllerSpec = field(default_factory=ControllerSpec)

    def net_buoyancy(self, water_density: float, gravity: float) -> float:
        """(ρ_w V − m) g, N, fully submerged (positive floats)."""
        return (water_density * self.displaced_volume - self.mass) * gravity


# ---------------------------------------------------------------------------------------
# the record for compiled code
# ---------------------------------------------------------------------------------------


class BodyParams(typing.NamedTuple):
    """The body's parameters as float64 (one numba type); built once by :func:`body_params`."""

    mass: float  #: m, kg
    volume: float  #: V, m³
    added_mass_x: float  #: m_a per body axis, fully submerged, kg
    added_mass_y: float
    added_mass_z: float
    cda_x: float  #: C_i A_i per body axis, m²
    cda_y: float
    cda_z: float
    max_thrust_x: float  #: N per body axis
    max_thrust_y: float
    max_thrust_z: float
    half_height: float  #: m; wet-fraction ramp F = clip(½ − z/(2h), 0, 1); 0 = sharp at z = 0
    heading: float  #: ψ, rad
    roll_rate: float  #: rad/s
    roll_max: float  #: rad (inf = no limit)
    roll_start: float  #: s
    controller: float  #: 0 = none, 1 = track, 2 = constant
    depth_hold: float  #: 1.0 = PID on depth, 0.0 = free depth
    speed_kp: float  #: N·s/m
    speed_ki: float  #: N/m
    position_ki: float  #: N/(m·s), on ∫ (r_ref − r) dt horizontally
    depth_kp: float  #: N/m
    depth_ki: float  #: N/(m·s)
    depth_kd: float  #: N·s/m
    sample_time: float  #: s
    thrust_x: float  #: controller ``constant``: the thrust, N, world
    thrust_y: float
    thrust_z: float


def body_params(scenario: "Scenario") -> BodyParams:
    """Build the body record from a body scenario.

    Raises
    ------
    ValueError
        If the scenario's lower end is not a body.
    """
    body = scenario.lower_end.body
    if body is None:
        raise ValueError(f"scenario {scenario.name!r}: the lower end is {scenario.lower_end.kind!r}, not a body")
    c = body.controller
    ma = np.asarray(body.added_mass, dtype=float)
    m_h = body.mass + 0.5 * (ma[0] + ma[1])
    m_z = body.mass + ma[2]
    roll = scenario.motion.roll

    def gain(value: float | None, default: float) -> float:
        return float(default if value is None else value)

    cda = np.asarray(body.drag_coefficients, dtype=float) * np.asarray(body.drag_areas, dtype=float)
    thr = np.asarray(body.max_thrust, dtype=float)
    w = c.bandwidth
    return BodyParams(
        mass=float(body.mass), volume=float(body.displaced_volume),
        added_mass_x=float(ma[0]), added_mass_y=float(ma[1]), added_mass_z=float(ma[2]),
        cda_x=float(cda[0]), cda_y=float(cda[1]), cda_z=float(cda[2]),
        max_thrust_x=float(thr[0]), max_thrust_y=float(thr[1]), max_thrust_z=float(thr[2]),
        half_height=0.0 if body.size is None else 0.5 * float(body.size[2]),
        heading=float(body.heading), roll_rate=float(roll.rate), roll_max=float(roll.max_angle),
        roll_start=float(roll.start),
        controller={"none": 0.0, "track": 1.0, "constant": 2.0}[c.kind], depth_hold=1.0 if c.depth == "hold" else 0.0,
        speed_kp=gain(c.speed_kp, 3.0 * w * m_h), speed_ki=gain(c.speed_ki, 3.0 * w * w * m_h),
        position_ki=gain(c.position_ki, w**3 * m_h),
        depth_kp=gain(c.depth_kp, 3.0 * w * w * m_z), depth_ki=gain(c.depth_ki, w**3 * m_z),
        depth_kd=gain(c.depth_kd, 3.0 * w * m_z), sample_time=float(c.sample_time),
        thrust_x=float(c.thrust[0]), thrust_y=float(c.thrust[1]), thrust_z=float(c.thrust[2]),
    )


def reference_track(scenario: "Scenario", t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The controller's reference: the lower end's motion law at times t.

    Returns
    -------
    position, velocity : ndarray, shape (n, 3)
        m and m/s (``scenario.motion``: the path a prescribed vehicle would follow).
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return (np.ascontiguousarray(np.atleast_2d(scenario.motion.vehicle_position(t))),
            np.ascontiguousarray(np.atleast_2d(scenario.motion.vehicle_velocity(t))))


# ---------------------------------------------------------------------------------------
# attitude, wet fraction, loads, mass matrix
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def roll_angle(b: BodyParams, t: float) -> float:
    """γ(t) = sign(rate)·min(|rate|·(t − start), roll_max) for t ≥ start, rad (as motion.Roll)."""
    tau = max(t - b.roll_start, 0.0)
    g = min(abs(b.roll_rate) * tau, b.roll_max)
    return g if b.roll_rate >= 0.0 else -g


@numba.njit(cache=True)
def attitude(b: BodyParams, t: float, R: FloatArray) -> None:
    """Body → world rotation R = R_z(ψ) R_x(γ(t)) into ``R`` (3, 3); columns are the body axes."""
    cp, sp = math.cos(b.heading), math.sin(b.heading)
    g = roll_angle(b, t)
    cg, sg = math.cos(g), math.sin(g)
    R[0, 0], R[1, 0], R[2, 0] = cp, sp, 0.0
    R[0, 1], R[1, 1], R[2, 1] = -sp * cg, cp * cg, sg
    R[0, 2], R[1, 2], R[2, 2] = sp * sg, -cp * sg, cg


@numba.njit(cache=True)
def wet_fraction(b: BodyParams, z: float) -> float:
    """F(z) of the body centre height z, m: the loads module's point rule over ±half_height."""
    if b.half_height > 0.0:
        return min(1.0, max(0.0, 0.5 - z / (2.0 * b.half_height)))
    return 1.0 if z < 0.0 else (0.0 if z > 0.0 else 0.5)


@numba.njit(cache=True)
def external_load(b: BodyParams, p: LoadParams, t: float, pos: FloatArray, vel: FloatArray, R: FloatArray,
                  out: FloatArray) -> None:
    """F_ext: weight, buoyancy and drag (:func:`tetherlab.loads.body_load`), N, into ``out`` (3,).

    ``pos`` (3,) m, ``vel`` (3,) m/s, ``R`` (3, 3) from :func:`attitude` at t.
    """
    F = wet_fraction(b, pos[2])
    out[0], out[1], out[2] = body_load(p, t, F, b.mass, b.volume, b.cda_x, b.cda_y, b.cda_z, R, vel[0], vel[1], vel[2])


@numba.njit(cache=True)
def drag_jacobian(b: BodyParams, p: LoadParams, t: float, pos: FloatArray, vel: FloatArray, R: FloatArray,
                  out: FloatArray) -> None:
    """∂F_ext/∂v, N·s/m, into ``out`` (3, 3): −Σ_media w_k R diag(ρ_k C_i A_i |u_i|) Rᵀ (for Newton)."""
    F = wet_fraction(b, pos[2])
    ux, uy, uz = current_at(p, t)
    cda = (b.cda_x, b.cda_y, b.cda_z)
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    for medium in range(2):
        rho, share = (p.water_density, F) if medium == 0 else (p.air_density, 1.0 - F)
        wx = (ux if medium == 0 else 0.0) - vel[0]
        wy = (uy if medium == 0 else 0.0) - vel[1]
        wz = (uz if medium == 0 else 0.0) - vel[2]
        for k in range(3):
            uk = R[0, k] * wx + R[1, k] * wy + R[2, k] * wz
            d = share * rho * cda[k] * abs(uk)
            for i in range(3):
                for j in range(3):
                    out[i, j] -= d * R[i, k] * R[j, k]


@numba.njit(cache=True)
def mass_matrix(b: BodyParams, p: LoadParams, z: float, R: FloatArray, out: FloatArray) -> None:
    """M = m I + (ρ(F)/ρ_w) R diag(m_a) Rᵀ, kg, into ``out`` (3, 3); z the centre height, m."""
    F = wet_fraction(b, z)
    scale = medium_density(p.water_density, p.air_density, F) / p.water_density
    ma = (b.added_mass_x, b.added_mass_y, b.added_mass_z)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R[i, k] * ma[k] * R[j, k]
            out[i, j] = scale * s + (b.mass if i == j else 0.0)


@numba.njit(cache=True)
def solve3(A: FloatArray, rhs: FloatArray, out: FloatArray) -> None:
    """x = A⁻¹ rhs for a 3 × 3 ``A`` (Cramer's rule, no allocation), into ``out`` (3,)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    x0 = (rhs[0] * c00 + A[0, 1] * (rhs[2] * A[1, 2] - rhs[1] * A[2, 2]) + A[0, 2] * (rhs[1] * A[2, 1] - rhs[2] * A[1, 1])) / det
    x1 = (A[0, 0] * (rhs[1] * A[2, 2] - rhs[2] * A[1, 2]) + rhs[0] * c01 + A[0, 2] * (rhs[2] * A[1, 0] - rhs[1] * A[2, 0])) / det
    x2 = (A[0, 0] * (rhs[2] * A[1, 1] - rhs[1] * A[2, 1]) + A[0, 1] * (rhs[1] * A[2, 0] - rhs[2] * A[1, 0]) + rhs[0] * c02) / det
    out[0], out[1], out[2] = x0, x1, x2


# ---------------------------------------------------------------------------------------
# the equation of motion
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def acceleration(b: BodyParams, p: LoadParams, t: float, pos: FloatArray, vel: FloatArray, thrust: FloatArray,
                 tether_force: FloatArray, out: FloatArray, extra_mass: float = 0.0) -> None:
    """a = (M + m_e I)⁻¹ (F_ext + F_thr + F_teth), m/s², into ``out`` (3,) (explicit methods: M2, M4).

    Parameters
    ----------
    b : BodyParams
    p : LoadParams
    t : float
        Time, s.
    pos, vel : ndarray, shape (3,)
        Body centre position (m) and velocity (m/s), world frame.
    thrust : ndarray, shape (3,)
        F_thr, N, world (:func:`controller_update`).
    tether_force : ndarray, shape (3,)
        F_teth = F(0), the force of the tether on the body, N, world.
    out : ndarray, shape (3,)
    extra_mass : float
        m_e, kg: mass lumped onto the body by the method (M2: the half segment at node 0, with
        its loads added to ``tether_force``); 0 for the body alone.
    """
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    f = np.empty(3)
    attitude(b, t, R)
    mass_matrix(b, p, pos[2], R, M)
    external_load(b, p, t, pos, vel, R, f)
    for i in range(3):
        f[i] += thrust[i] + tether_force[i]
        M[i, i] += extra_mass
    solve3(M, f, out)


@numba.njit(cache=True)
def residual(b: BodyParams, p: LoadParams, t: float, pos: FloatArray, vel: FloatArray, acc: FloatArray,
             thrust: FloatArray, tether_force: FloatArray, out: FloatArray) -> None:
    """Implicit form G = M a − F_ext(t, r, v) − F_thr − F_teth, N, into ``out`` (3,) (M1, M3).

    Zero when (pos, vel, acc) satisfy the equation of motion; ∂G/∂a = M (:func:`mass_matrix`),
    ∂G/∂v = −:func:`drag_jacobian`, ∂G/∂F_teth = −I (∂G/∂r only through the wet fraction).
    """
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    f = np.empty(3)
    attitude(b, t, R)
    mass_matrix(b, p, pos[2], R, M)
    external_load(b, p, t, pos, vel, R, f)
    for i in range(3):
        out[i] = M[i, 0] * acc[0] + M[i, 1] * acc[1] + M[i, 2] * acc[2] - f[i] - thrust[i] - tether_force[i]


@numba.njit(cache=True)
def bdf_step(b: BodyParams, p: LoadParams, t: float, dt: float, alpha: FloatArray, r_hist: FloatArray,
             v_hist: FloatArray, thrust: FloatArray, tether_force: FloatArray, r_out: FloatArray, v_out: FloatArray,
             tol: float = 1e-12, max_iter: int = 30) -> int:
    """The BDF-discretised body equation solved for the new position (M1: r(0) from F(0)).

    With v = (α₀ r + α₁ r_n + α₂ r_{n−1})/Δt and a = (α₀ v + α₁ v_n + α₂ v_{n−1})/Δt
    (BDF1: α = (1, −1, 0); BDF2: α = (3/2, −2, 1/2)), Newton on G(r) = :func:`residual` = 0.

    Parameters
    ----------
    t, dt : float
        New time and step, s.
    alpha : ndarray, shape (3,)
        BDF weights.
    r_hist, v_hist : ndarray, shape (2, 3)
        Positions (m) and velocities (m/s) at t_n (row 0) and t_{n−1} (row 1).
    thrust, tether_force : ndarray, shape (3,)
        N, world, at the new time.
    r_out, v_out : ndarray, shape (3,)
        The new position and velocity.
    tol : float
        Stop when |Δr| ≤ tol (1 + |r|), m.

    Returns
    -------
    int
        Newton iterations, or −1 without convergence in ``max_iter``.
    """
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    J = np.empty((3, 3))
    D = np.empty((3, 3))
    f = np.empty(3)
    acc = np.empty(3)
    g = np.empty(3)
    dr = np.empty(3)
    attitude(b, t, R)
    for i in range(3):
        r_out[i] = r_hist[0, i] + dt * v_hist[0, i]
    for it in range(1, max_iter + 1):
        for i in range(3):
            v_out[i] = (alpha[0] * r_out[i] + alpha[1] * r_hist[0, i] + alpha[2] * r_hist[1, i]) / dt
            acc[i] = (alpha[0] * v_out[i] + alpha[1] * v_hist[0, i] + alpha[2] * v_hist[1, i]) / dt
        mass_matrix(b, p, r_out[2], R, M)
        external_load(b, p, t, r_out, v_out, R, f)
        drag_jacobian(b, p, t, r_out, v_out, R, D)
        for i in range(3):
            g[i] = -(M[i, 0] * acc[0] + M[i, 1] * acc[1] + M[i, 2] * acc[2] - f[i] - thrust[i] - tether_force[i])
            for j in range(3):
                J[i, j] = M[i, j] * alpha[0] * alpha[0] / (dt * dt) - D[i, j] * alpha[0] / dt
        solve3(J, g, dr)
        size = 0.0
        for i in range(3):
            r_out[i] += dr[i]
            size = max(size, abs(dr[i]) / (1.0 + abs(r_out[i])))
        if size <= tol:
            for i in range(3):
                v_out[i] = (alpha[0] * r_out[i] + alpha[1] * r_hist[0, i] + alpha[2] * r_hist[1, i]) / dt
            return it
    return -1


# ---------------------------------------------------------------------------------------
# the controller (zero-order hold at the controller's sample instants)
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def controller_update(b: BodyParams, t: float, pos: FloatArray, vel: FloatArray, ref_pos: FloatArray,
                      ref_vel: FloatArray, integ: FloatArray, thrust_out: FloatArray, integ_out: FloatArray) -> None:
    """Thrust for the coming sample period and the next integrator state (state in → thrust out).

    Call at each sample instant t_k = t_start + k·``sample_time`` and hold the thrust until
    t_{k+1}. With e = r_ref − r, e_v = v_ref − v (horizontal x, y), e_z = z_ref − z,
    ė_z = ż_ref − ż::

        F = (k_p e_vx + k_i e_x + k_ii I_x,  k_p e_vy + k_i e_y + k_ii I_y,
             [hold] k_pz e_z + k_iz I_z + k_dz ė_z)

    (k_p, k_i: the PI speed controller, whose integral of the speed error is the position
    error; k_ii: the integral of the position error, which removes the lag F/k_i a steady
    tether pull would leave) is turned into body axes, clipped to ±max_thrust per axis and
    turned back; with free depth its world-vertical part is removed.
    I_{k+1} = I_k + T_s (e_x, e_y, e_z), frozen on an axis whose body thrust is saturated
    (anti-windup). Controller ``none``: zero thrust;
    ``constant``: the record's (thrust_x, thrust_y, thrust_z), the integrators unchanged.

    Parameters
    ----------
    pos, vel : ndarray, shape (3,)
        The body's state at t_k, m and m/s.
    ref_pos, ref_vel : ndarray, shape (3,)
        The reference track at t_k (:func:`reference_track`).
    integ : ndarray, shape (3,)
        I_k: ∫ e_x dt, ∫ e_y dt, ∫ e_z dt (m·s).
    thrust_out : ndarray, shape (3,)
        F_thr, N, world.
    integ_out : ndarray, shape (3,)
        I_{k+1} (may be the same array as ``integ``).
    """
    if b.controller != 1.0:
        constant = b.controller == 2.0
        thrust_out[0] = b.thrust_x if constant else 0.0
        thrust_out[1] = b.thrust_y if constant else 0.0
        thrust_out[2] = b.thrust_z if constant else 0.0
        for i in range(3):
            integ_out[i] = integ[i]
        return
    R = np.empty((3, 3))
    attitude(b, t, R)
    ex = ref_pos[0] - pos[0]
    ey = ref_pos[1] - pos[1]
    ez = ref_pos[2] - pos[2]
    fw0 = b.speed_kp * (ref_vel[0] - vel[0]) + b.speed_ki * ex + b.position_ki * integ[0]
    fw1 = b.speed_kp * (ref_vel[1] - vel[1]) + b.speed_ki * ey + b.position_ki * integ[1]
    fw2 = 0.0
    if b.depth_hold != 0.0:
        fw2 = b.depth_kp * ez + b.depth_ki * integ[2] + b.depth_kd * (ref_vel[2] - vel[2])
    limits = (b.max_thrust_x, b.max_thrust_y, b.max_thrust_z)
    fb = np.empty(3)
    saturated_h = False
    saturated_z = False
    for k in range(3):
        v = R[0, k] * fw0 + R[1, k] * fw1 + R[2, k] * fw2
        c = min(max(v, -limits[k]), limits[k])
        if c != v:
            # an axis mostly horizontal winds up the speed integrators, a vertical one the depth integrator
            if abs(R[2, k]) < 0.7071067811865476:
                saturated_h = True
            else:
                saturated_z = True
        fb[k] = c
    for i in range(3):
        thrust_out[i] = R[i, 0] * fb[0] + R[i, 1] * fb[1] + R[i, 2] * fb[2]
    if b.depth_hold == 0.0:
        thrust_out[2] = 0.0
    ts = b.sample_time
    i0, i1, i2 = integ[0], integ[1], integ[2]
    integ_out[0] = i0 if saturated_h else i0 + ts * ex
    integ_out[1] = i1 if saturated_h else i1 + ts * ey
    integ_out[2] = i2 if (saturated_z or b.depth_hold == 0.0) else i2 + ts * ez


def balanced_integrator(b: BodyParams, p: LoadParams, t: float, pos: FloatArray, tether_force: FloatArray) -> FloatArray:
    """Initial integrator state whose thrust holds the body at rest against F_ext + F_teth.

    For a body that starts in the static state (at rest, on its track): k_ii I = −(F_ext + F_teth)
    horizontally and, with depth hold, k_iz I_z = −(F_ext + F_teth)_z. Zero where a gain is 0
    (then the body starts to move until its position error carries the pull).

    Parameters
    ----------
    t : float
        Start time, s.
    pos, tether_force : array_like, shape (3,)
        Initial position (m) and the static tether force on the body F(0) (N).

    Returns
    -------
    ndarray, shape (3,)
    """
    R = np.empty((3, 3))
    attitude(b, float(t), R)
    f = np.empty(3)
    external_load(b, p, float(t), np.asarray(pos, dtype=float), np.zeros(3), R, f)
    need = -(f + np.asarray(tether_force, dtype=float))
    out = np.zeros(3)
    if b.controller != 1.0:
        return out
    if b.position_ki > 0.0:
        out[:2] = need[:2] / b.position_ki
    if b.depth_hold != 0.0 and b.depth_ki > 0.0:
        out[2] = need[2] / b.depth_ki
    return out


def terminal_speed(b: BodyParams, p: LoadParams, axis: int = 2) -> float:
    """Terminal sinking (or rising) speed along a body axis fully in still water, m/s.

    √(2 |W_net| / (ρ_w C A)) with W_net = (m − ρ_w V) g and C A of that body axis.
    """
    w = abs((b.mass - p.water_density * b.volume) * p.gravity)
    cda = (b.cda_x, b.cda_y, b.cda_z)[axis]
    return math.sqrt(2.0 * w / (p.water_density * cda)) if cda > 0 else math.inf


@numba.njit(cache=True)
def is_sample_instant(b: BodyParams, t_start: float, t: float) -> bool:
    """True when t = t_start + k·``sample_time`` (within 1e-9 of a period): update the thrust then.

    A method whose own step divides ``[simulation] dt`` lands on every sample instant; between
    two instants the thrust computed at the earlier one holds.
    """
    k = (t - t_start) / b.sample_time
    return abs(k - round(k)) <= 1e-9 * max(1.0, abs(k))


class BodyStart(typing.NamedTuple):
    """The body's state at t_start, shared by every method (:func:`body_start`)."""

    params: BodyParams  #: the body record
    loads: LoadParams  #: the cable's load record (media, gravity, current)
    position: FloatArray  #: (3,) m, ``[lower_end] position``
    velocity: FloatArray  #: (3,) m/s, at rest
    integrator: FloatArray  #: (3,) the controller's state for the second sample instant (the first update is done)
    thrust: FloatArray  #: (3,) N, world: the thrust of the first sample period [t_start, t_start + T_s)


def body_start(scenario: "Scenario", tether_force: FloatArray) -> BodyStart:
    """Records and initial state of a body scenario, from the static tether force on it.

    Parameters
    ----------
    scenario : Scenario
        A ``[lower_end] kind = "body"`` scenario.
    tether_force : array_like, shape (3,)
        F(0) of the static state (``statics.static_state(scenario).force[0]``), N.

    Returns
    -------
    BodyStart
        At rest at ``[lower_end] position``; the integrators balanced
        (:func:`balanced_integrator`) and updated once at t_start by :func:`controller_update`,
        which gives the thrust held until the next sample instant (:func:`is_sample_instant`).
    """
    from tetherlab.loads import load_params

    b = body_params(scenario)
    p = load_params(scenario)
    t0 = float(scenario.t_start)
    r0 = np.asarray(scenario.lower_end.position, dtype=float).copy()
    v0 = np.zeros(3)
    integ = balanced_integrator(b, p, t0, r0, np.asarray(tether_force, dtype=float))
    ref_pos, ref_vel = reference_track(scenario, np.array([t0]))
    thrust = np.zeros(3)
    nxt = np.empty(3)
    controller_update(b, t0, r0, v0, ref_pos[0], ref_vel[0], integ, thrust, nxt)
    return BodyStart(params=b, loads=p, position=r0, velocity=v0, integrator=nxt, thrust=thrust)
