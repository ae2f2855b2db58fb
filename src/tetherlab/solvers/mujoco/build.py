"""Scene construction for the MuJoCo method (private to :mod:`tetherlab.solvers.mujoco.method`).

The cable is a raw 1D flex (a discrete elastic rod) built with :class:`mujoco.MjSpec`:
one body with three world-axis slide joints per free vertex, one twist body with a hinge per
non-clamped edge, the edge equality, and the rod elasticity (``young``/``shear`` chosen so
that E·πr⁴/4 = EI and G·πr⁴/2 = GJ exactly). Vertex 0 is the lower end (s = 0), the last
vertex the winch end (s = ℓ), so the flex order is the order of the arc length.

The rod is always built **straight** in qpos0 (a bent qpos0 becomes rest curvature,
mujoco.md pitfall 6): all vertices lie on the line through the winch along the static
upper tangent. The actual shape is then put into the slide ``qpos``.

Ends (mujoco.md §1):
* winch pinned: the last vertex is in the winch body (a ball); clamped: the last two
  (a short rigid stub along the static upper tangent, torsion transmitted);
* vehicle pinned: vertex 0 is in the ROV body; clamped: vertices 0 and 1 (a stub along
  the static lower tangent, torsion transmitted); the ROV is a free body welded to a mocap
  target that carries the prescribed path and roll;
* free lower end: vertex 0 is an ordinary free vertex and there is no ROV;
* a rigid-body vehicle (``[lower_end] kind = "body"``, :class:`BodyBuild`): the ROV has three
  world-axis slide joints (``rov_x``, ``rov_y``, ``rov_z``; mass m, armature the diagonal of
  the added mass) instead of a free joint and a weld, plus a ball joint ``rov_ball`` with a
  large armature when its end is clamped (its orientation is prescribed, see
  :mod:`tetherlab.solvers.mujoco.body`), and a connect equality ``rov_hold`` to the world
  that holds it while the scene settles.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from tetherlab.loads import LoadParams
from tetherlab.resources import model_path

FloatArray = NDArray[np.float64]

CABLE = "tether"
#: EI and GJ given to MuJoCo for a flexible cable (EI = GJ = 0), N m² (bending length √(EI/T) of cm)
FLEXIBLE_FLOOR = 0.05


@dataclass
class RodLayout:
    """Discretisation of the deployed cable, independent of MuJoCo.

    Attributes
    ----------
    rest : ndarray, shape (ne,)
        Unstretched edge lengths from the lower end, m (sum = ℓ).
    nominal : float
        Nominal edge length l, m.
    rov_clamped, winch_clamped : bool
        The first / last edge is a rigid stub in the ROV / winch body.
    has_rov : bool
        False for a free lower end.
    """

    rest: FloatArray
    nominal: float
    rov_clamped: bool
    winch_clamped: bool
    has_rov: bool

    @property
    def n_vertices(self) -> int:
        """N = ne + 1."""
        return int(self.rest.size + 1)

    @property
    def variable_edge(self) -> int:
        """Index of the pay-out edge (next to the winch, below the winch stub if clamped)."""
        return int(self.rest.size - (2 if self.winch_clamped else 1))

    def vertex_bodies(self) -> list[str]:
        """Owning body name of each vertex; shape (N,)."""
        n = self.n_vertices
        names = [f"{CABLE}_{i}" for i in range(n)]
        if self.has_rov:
            names[0] = "rov_hull"
            if self.rov_clamped:
                names[1] = "rov_hull"
        names[-1] = "winch_frame"
        if self.winch_clamped:
            names[-2] = "winch_frame"
        return names

    def free_vertices(self) -> NDArray[np.int64]:
        """Indices of the vertices that own their body (3 slide joints each)."""
        vb = self.vertex_bodies()
        return np.array([i for i, b in enumerate(vb) if b.startswith(CABLE)], dtype=np.int64)

    def twist_edges(self) -> NDArray[np.int64]:
        """Edges that carry a twist hinge (not the clamped stubs)."""
        ne = self.rest.size
        skip = set()
        if self.has_rov and self.rov_clamped:
            skip.add(0)
        if self.winch_clamped:
            skip.add(ne - 1)
        return np.array([e for e in range(ne) if e not in skip], dtype=np.int64)

    def twist_name(self, e: int) -> str:
        """MuJoCo's required name of the twist joint/body of edge e."""
        return f"{CABLE}_twist" if e == self.rest.size - 1 else f"{CABLE}_twist_{e}"

    def vertex_mass(self, mass_per_length: float) -> FloatArray:
        """Lumped physical mass of every vertex, m·(l_{i−1} + l_i)/2, kg; shape (N,)."""
        half = 0.5 * mass_per_length * self.rest
        out = np.zeros(self.n_vertices)
        out[:-1] += half
        out[1:] += half
        return out


def initial_layout(length: float, segments: int, *, rov_clamped: bool, winch_clamped: bool, has_rov: bool,
                   stub_fraction: float) -> RodLayout:
    """Edges for a deployed length: stubs at clamped ends, nominal edges, one variable edge.

    The variable (pay-out) edge takes the remainder and lies in [0.5 l, 1.5 l).

    Parameters
    ----------
    length : float
        Deployed length ℓ, m.
    segments : int
        Number of edges the nominal length is based on (l = ℓ / segments).
    stub_fraction : float
        Clamped stub length as a fraction of l.
    """
    nominal = length / segments
    stubs = []
    if has_rov and rov_clamped:
        stubs.append(stub_fraction * nominal)
    if winch_clamped:
        stubs.append(stub_fraction * nominal)
    free_len = length - sum(stubs)
    k = max(math.floor(free_len / nominal - 0.5), 0)
    variable = free_len - k * nominal
    mid = [nominal] * k + [variable]
    rest = ([stub_fraction * nominal] if has_rov and rov_clamped else []) + mid + (
        [stub_fraction * nominal] if winch_clamped else [])
    return RodLayout(np.asarray(rest, float), nominal, rov_clamped, winch_clamped, has_rov)


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """Quaternion (w, x, y, z) of the smallest rotation taking unit a to unit b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = float(a @ b)
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if c > 0:
            return np.array([1.0, 0.0, 0.0, 0.0])
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return np.array([0.0, *perp])
    ang = math.atan2(s, c)
    return np.array([math.cos(ang / 2), *(math.sin(ang / 2) * axis / s)])


@dataclass
class BodyBuild:
    """The ROV as a free body with a prescribed attitude (docs/vehicle.md §M4).

    Attributes
    ----------
    mass : float
        Body mass m plus the mass of the cable vertices it holds, kg.
    armature : ndarray, shape (3,)
        Added mass on the x, y, z slides, kg (the diagonal of (ρ(F)/ρ_w) R diag(m_a) Rᵀ).
    start : ndarray, shape (3,)
        The body's position at t_start (world), m: the anchor of ``rov_hold``.
    ball : bool
        Add the orientation joint (a clamped end: its stub turns with the prescribed roll).
    hold_solref : float
        Time constant of ``rov_hold``, s.
    """

    mass: float
    armature: FloatArray
    start: FloatArray
    ball: bool
    hold_solref: float


#: armature of the ROV's orientation joint, kg m² (a clamped body's attitude is prescribed:
#: reset every step, so the cable's moment turns it by τ h² / 1e9 ≈ 1e-11 rad per step)
BALL_ARMATURE = 1e9


@dataclass
class SceneSpec:
    """Numbers the builder needs (taken from the scenario by the caller).

    Cable and medium come from the scenario's one load record ``loads``
    (:class:`tetherlab.loads.LoadParams`): mass per length, diameter, EI, GJ and gravity
    (MuJoCo's gravity acts on the ROV body; the vertex bodies are gravity-compensated and
    get their net weight from :mod:`tetherlab.loads`).
    """

    winch: FloatArray                 # (3,) fairlead position, m
    upper_tangent: FloatArray         # (3,) static tangent at s = ℓ
    lower_tangent: FloatArray         # (3,) static tangent at s = 0
    loads: LoadParams                 # the scenario's cable and medium record
    water_depth: float                # m (pool floor)
    dt: float                         # s, the MuJoCo time step actually used
    edge_solref: float                # s (time constant of the edge equality)
    edge_dampratio: float             # damping ratio of the edge equality (see the options)
    weld_solref: float                # s (time constant of the ROV–target weld)
    rod_damping: float                # Rayleigh damping of the rod elasticity
    vertex_damping: float             # N s/m on every vertex (applied in the load callback)
    extent: FloatArray = field(default_factory=lambda: np.array([40.0, 40.0]))  # pool half sizes, m
    with_target: bool = True          # weld the ROV to a mocap target (prescribed motion)
    body: BodyBuild | None = None     # the ROV as a free body (then with_target is False)

    @property
    def radius(self) -> float:
        """Render/section radius d/2, m."""
        return 0.5 * self.loads.diameter


def _section_moduli(EI: float, GJ: float, radius: float) -> tuple[float, float]:
    """young, shear such that E πr⁴/4 = EI and G πr⁴/2 = GJ (tiny floors for a flexible cable)."""
    I = math.pi * radius**4 / 4.0
    # MuJoCo needs positive moduli to build the rod: a flexible cable gets FLEXIBLE_FLOOR N m²
    young = max(EI, FLEXIBLE_FLOOR) / I
    shear = max(GJ, FLEXIBLE_FLOOR) / (2.0 * I)
    return young, shear


def build_model(sp: SceneSpec, layout: RodLayout) -> tuple[mujoco.MjSpec, mujoco.MjModel, dict[str, FloatArray]]:
    """Compose the scene and compile it.

    Returns
    -------
    spec, model
    geometry : dict
        ``line`` (N, 3) the qpos0 vertex positions (world), ``rov_quat0`` (4,) the ROV's qpos0
        orientation, ``line_dir`` (3,) the direction of the straight qpos0 line.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "tetherlab_scene"
    opt = spec.option
    opt.timestep = sp.dt
    opt.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.gravity = [0.0, 0.0, -sp.loads.gravity]
    opt.density = 0.0
    opt.viscosity = 0.0
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    world = spec.worldbody

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pool = mujoco.MjSpec.from_file(str(model_path("pool.xml")))
        spec.attach(pool, prefix="pool_", frame=world.add_frame(pos=[0.0, 0.0, 0.0]))
    winch_child = mujoco.MjSpec.from_file(str(model_path("winch.xml")))
    wframe = world.add_frame(pos=list(sp.winch))
    wframe.attach_body(winch_child.body("frame"), "winch_", "")

    N = layout.n_vertices
    S = np.concatenate([[0.0], np.cumsum(layout.rest)])
    u = np.asarray(sp.upper_tangent, float) / np.linalg.norm(sp.upper_tangent)
    line = sp.winch[None, :] - (S[-1] - S)[:, None] * u[None, :]
    vb = layout.vertex_bodies()
    rov_quat0 = np.array([1.0, 0.0, 0.0, 0.0])
    tv = np.asarray(sp.lower_tangent, float) / np.linalg.norm(sp.lower_tangent)

    if layout.has_rov:
        rov_child = mujoco.MjSpec.from_file(str(model_path("rov.xml")))
        # qpos0 orientation: the stub direction (tv in the body frame) along the qpos0 line
        rov_quat0 = _rotation_between(tv, u)
        rframe = world.add_frame(pos=list(line[0]), quat=list(rov_quat0))
        rov = rframe.attach_body(rov_child.body("hull"), "rov_", "")
        if sp.body is None:
            rov.add_freejoint(name="rov_free")
        else:
            _body_joints(rov, sp.body, rov_quat0)
        if sp.with_target:
            tgt = world.add_body(name="rov_target", mocap=True, pos=list(line[0]), quat=list(rov_quat0))
            tgt.add_site(name="rov_target_site", size=[0.02, 0.02, 0.02], rgba=[0, 1, 0, 0.5])

    # free vertices
    mass = layout.vertex_mass(sp.loads.mass_per_length)
    for i in layout.free_vertices():
        b = world.add_body(name=vb[i], pos=list(line[i]), mass=float(mass[i]), inertia=[1e-6] * 3,
                           explicitinertial=True, gravcomp=1.0)
        for k, ax in enumerate(np.eye(3)):
            b.add_joint(name=f"{vb[i]}_{'xyz'[k]}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(ax))
    # twist bodies (order matters: _twist_0, _twist_1, …, _twist)
    for e in layout.twist_edges():
        me = sp.loads.mass_per_length * layout.rest[e]
        jr = 0.5 * me * sp.radius**2
        name = layout.twist_name(int(e))
        tb = world.add_body(name=name, pos=list(0.5 * (line[e] + line[e + 1])), mass=1e-9,
                            inertia=[jr, jr, jr], explicitinertial=True)
        tb.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1.0, 0.0, 0.0])

    # vertex coordinates in their owning bodies' (qpos0) frames
    vert = np.zeros((N, 3))
    if layout.has_rov and layout.rov_clamped:
        vert[1] = layout.rest[0] * tv       # in the ROV body frame: along the static lower tangent
    if layout.winch_clamped:
        vert[-2] = -layout.rest[-1] * u     # in the (world-aligned) winch frame
    young, shear = _section_moduli(sp.loads.bending_stiffness, sp.loads.torsional_stiffness, sp.radius)
    elem = np.column_stack([np.arange(N - 1), np.arange(1, N)]).reshape(-1)
    spec.add_flex(name=CABLE, dim=1, radius=sp.radius, vertbody=vb, vert=list(vert.reshape(-1)),
                  elem=[int(x) for x in elem], young=young, shear=shear, damping=sp.rod_damping,
                  contype=0, conaffinity=0, selfcollide=mujoco.mjtFlexSelf.mjFLEXSELF_NONE,
                  rgba=[0.9, 0.3, 0.1, 1.0])
    spec.add_equality(type=mujoco.mjtEq.mjEQ_FLEX, name="tether_edges", name1=CABLE, solref=[sp.edge_solref, sp.edge_dampratio])
    if layout.has_rov and sp.body is not None:
        # holds the body while the scene settles (deactivated at t_start; anchor set after compiling)
        spec.add_equality(type=mujoco.mjtEq.mjEQ_CONNECT, name="rov_hold", name1="rov_hull", name2="world",
                          objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[sp.body.hold_solref, 1.0],
                          data=[0.0] * 12)
    if layout.has_rov and sp.with_target:
        # identity relative pose: the ROV frame follows the target frame
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name="rov_weld", name1="rov_hull", name2="rov_target",
                          objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[sp.weld_solref, 1.0],
                          data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0])

    # pool sized from the scenario
    floor = spec.geom("pool_floor")
    floor.pos = [0.0, 0.0, -sp.water_depth]
    floor.size = [sp.extent[0], sp.extent[1], 0.1]
    hx, hy, hz = float(sp.extent[0]), float(sp.extent[1]), 0.5 * sp.water_depth + 1.0
    for name, pos, size in (
        ("pool_wall_xp", [hx, 0, -sp.water_depth + hz], [0.2, hy, hz]),
        ("pool_wall_xn", [-hx, 0, -sp.water_depth + hz], [0.2, hy, hz]),
        ("pool_wall_yp", [0, hy, -sp.water_depth + hz], [hx, 0.2, hz]),
        ("pool_wall_yn", [0, -hy, -sp.water_depth + hz], [hx, 0.2, hz]),
    ):
        g = spec.geom(name)
        g.pos = pos
        g.size = size
    ws = spec.geom("pool_water_surface")
    ws.size = [hx, hy, 0.001]
    model = spec.compile()
    if layout.has_rov and sp.body is not None:
        hold = model.equality("rov_hold").id
        model.eq_data[hold, 0:3] = 0.0                # the attachment point (body origin) ...
        model.eq_data[hold, 3:6] = sp.body.start      # ... at the start position (world)
    return spec, model, {"line": line, "rov_quat0": rov_quat0, "line_dir": u}


def _body_joints(rov: mujoco.MjsBody, body: BodyBuild, quat0: FloatArray) -> None:
    """Mass, slides (world axes) and the optional orientation joint of a free-body ROV.

    The body's centre is its frame origin, the tether's attachment point (so the slide dofs
    carry no rotational coupling); the slide axes are given in the body's qpos0 frame
    (orientation ``quat0``) so that they are the world axes.
    """
    rov.mass = float(body.mass)
    rov.ipos = [0.0, 0.0, 0.0]
    rov.iquat = [1.0, 0.0, 0.0, 0.0]
    rov.inertia = [1.0, 1.0, 1.0]
    rov.explicitinertial = True
    rov.gravcomp = 1.0   # its weight and buoyancy come from tetherlab.vehicle.external_load
    R0 = np.empty(9)
    mujoco.mju_quat2Mat(R0, np.asarray(quat0, float))
    R0 = R0.reshape(3, 3)
    for k, c in enumerate("xyz"):
        rov.add_joint(name=f"rov_{c}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(R0[k, :]),
                      armature=float(body.armature[k]))
    if body.ball:
        rov.add_joint(name="rov_ball", type=mujoco.mjtJoint.mjJNT_BALL, armature=BALL_ARMATURE)
