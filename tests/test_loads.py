"""The shared load module against hand formulas (physics.md §1.4, §2.2; DA-3 to DA-6)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tetherlab.cable import CableProperties
from tetherlab.environment import Current, Environment
from tetherlab.frames import geometric_frame
from tetherlab.loads import (
    CableLoads,
    LoadParams,
    current_at,
    distributed_load,
    drag_kernel_material,
    load_params,
    point_load,
    wet_fraction_of_points,
    wet_fraction_of_segments,
)

REL_PRINTED = 2e-4  # physics.md prints 5 significant digits
EXACT = 1e-12  # relative, for identities between two evaluations of the same formula

D = 0.028
RHO_W = 1006.0
RHO_A = 1.205
G = 9.81
CN = 1.44
CT = 0.15

CABLE = CableProperties(length=30.0, diameter=D, mass_per_length=0.95, young_modulus=550e9, shear_modulus=180e9)
ENV = Environment()
LOADS = CableLoads(CABLE, ENV)
Y = np.array([[0.0, 1.0, 0.0]])  # a tangent along +y


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def test_weight_and_buoyancy():
    W = LOADS.net_weight(np.array([1.0, 0.0, 0.5]))
    assert rel(W[0], 3.2427) < REL_PRINTED
    assert rel(W[1], 9.3122) < REL_PRINTED
    # hand formula (m − ρA) g, and the linear mix for a half-wet point
    A = math.pi * D**2 / 4
    assert rel(W[0], (0.95 - RHO_W * A) * G) < EXACT
    assert rel(W[2], (0.95 - 0.5 * (RHO_W + RHO_A) * A) * G) < EXACT
    f = LOADS.weight_force(np.array([1.0]))
    assert f[0, 0] == 0.0 and f[0, 1] == 0.0 and rel(-f[0, 2], W[0]) < EXACT
    assert rel(CABLE.net_weight(RHO_W, G), W[0]) < EXACT


def test_added_mass_and_normal_inertia():
    assert rel(float(LOADS.added_mass(np.array([1.0]))[0]), 0.6194) < REL_PRINTED
    assert rel(float(LOADS.normal_inertia(np.array([1.0]))[0]), 1.5694) < REL_PRINTED
    assert rel(float(LOADS.normal_inertia(np.array([0.0]))[0]), 0.95 + RHO_A * math.pi * D**2 / 4) < EXACT


def test_normal_drag_at_0p4():
    # the cable moves at 0.4 m/s normal to itself in still water: drag opposes the motion
    f = LOADS.drag(0.0, np.array([1.0]), Y, np.array([[0.0, 0.0, 0.4]]))
    hand = 0.5 * RHO_W * CN * D * 0.4**2
    assert rel(hand, 3.24) < 2e-3  # physics.md §1.4: "3.24 N/m"
    assert rel(-f[0, 2], hand) < EXACT
    assert abs(f[0, 0]) < 1e-15 and abs(f[0, 1]) < 1e-15


@pytest.mark.parametrize("reference, length", [("pi_d", math.pi * D), ("d", D)])
def test_tangential_drag_reference_length(reference, length):
    loads = CableLoads(replace(CABLE, tangential_drag_reference=reference), ENV)
    f = loads.drag(0.0, np.array([1.0]), Y, np.array([[0.0, 0.5, 0.0]]))
    hand = 0.5 * RHO_W * CT * length * 0.5**2
    assert rel(-f[0, 1], hand) < EXACT
    assert abs(f[0, 0]) < 1e-15 and abs(f[0, 2]) < 1e-15


def test_crossflow_oblique_flow():
    # a current at 30° to the tangent: normal part from the normal velocity only (cross-flow form)
    U = 0.35
    a = math.radians(30.0)
    env = Environment(current=Current(velocity=np.array([0.0, U * math.cos(a), U * math.sin(a)])))
    f = CableLoads(CABLE, env).drag(0.0, np.array([1.0]), Y, np.zeros((1, 3)))
    vn, vt = U * math.sin(a), U * math.cos(a)
    assert rel(f[0, 2], 0.5 * RHO_W * CN * D * vn * vn) < EXACT
    assert rel(f[0, 1], 0.5 * RHO_W * CT * math.pi * D * vt * vt) < EXACT


def test_relative_velocity_and_strain_factor():
    env = Environment(current=Current(velocity=np.array([0.3, 0.0, 0.0])))
    loads = CableLoads(CABLE, env)
    # a cable moving with the current feels no water drag
    assert np.max(np.abs(loads.drag(0.0, np.array([1.0]), Y, np.array([[0.3, 0.0, 0.0]])))) < 1e-15
    # drag per unstretched length scales with √(1+ε)
    eps = 0.01
    f0 = loads.drag(0.0, np.array([1.0]), Y, np.zeros((1, 3)))
    f1 = loads.drag(0.0, np.array([1.0]), Y, np.zeros((1, 3)), strain=np.array([eps]))
    assert rel(f1[0, 0], f0[0, 0] * math.sqrt(1 + eps)) < EXACT


def test_current_ramp():
    env = Environment(current=Current(velocity=np.array([0.35, 0.0, 0.0]), ramp_time=10.0))
    loads = CableLoads(CABLE, env)
    full = loads.drag(20.0, np.array([1.0]), Y, np.zeros((1, 3)))[0, 0]
    half = loads.drag(5.0, np.array([1.0]), Y, np.zeros((1, 3)))[0, 0]
    assert loads.drag(0.0, np.array([1.0]), Y, np.zeros((1, 3)))[0, 0] == 0.0
    assert rel(half, 0.25 * full) < EXACT  # U ∝ t, drag ∝ U²
    assert rel(full, 0.5 * RHO_W * CN * D * 0.35**2) < EXACT


def test_drag_in_air_vs_water():
    env = Environment(current=Current(velocity=np.array([0.2, 0.0, 0.0])))
    loads = CableLoads(CABLE, env)
    v = np.array([[0.0, 0.0, 0.4]])
    water = loads.drag(0.0, np.array([1.0]), Y, v)
    air = loads.drag(0.0, np.array([0.0]), Y, v)
    # the air is still: the current does not act above the surface
    assert abs(air[0, 0]) < 1e-15
    assert rel(-air[0, 2], 0.5 * RHO_A * CN * D * 0.4**2) < EXACT
    # same relative velocity: drag scales with density
    still = CableLoads(CABLE, Environment())
    assert rel(still.drag(0.0, np.array([1.0]), Y, v)[0, 2] * RHO_A / RHO_W, air[0, 2]) < EXACT
    # a half-wet point: the mean of the two
    half = loads.drag(0.0, np.array([0.5]), Y, v)
    assert np.allclose(half, 0.5 * (water + air), rtol=EXACT, atol=1e-15)


def test_no_air_drag_when_air_density_zero():
    loads = CableLoads(CABLE, Environment(air_density=0.0))
    assert np.all(loads.drag(0.0, np.array([0.0]), Y, np.array([[1.0, 0.0, 0.0]])) == 0.0)


def test_wet_fractions():
    seg = wet_fraction_of_segments(np.array([-1.0, -3.0, -1.0, 1.0, 2.0]), np.array([1.0, 1.0, -2.0, 2.0, -2.0]))
    assert np.allclose(seg, [0.5, 0.75, 1.0, 0.0, 0.5], atol=EXACT)
    sharp = wet_fraction_of_points(np.array([-1e-9, 0.0, 1e-9]))
    assert np.array_equal(sharp, [1.0, 0.5, 0.0])
    ramp = wet_fraction_of_points(np.array([-0.02, -0.007, 0.0, 0.007, 0.02]), half_width=0.014)
    assert np.allclose(ramp, [1.0, 0.75, 0.5, 0.25, 0.0], atol=EXACT)


@pytest.mark.parametrize("twist_deg", [0.0, 17.0, 90.0, 211.0])
def test_crossflow_drag_invariant_under_twist(twist_deg):
    rng = np.random.default_rng(12345)
    t = rng.normal(size=(5, 3))
    t /= np.linalg.norm(t, axis=1)[:, None]
    vr = rng.normal(size=(5, 3)) * 0.5
    n0, b0 = geometric_frame(t)
    g = math.radians(twist_deg)
    n = math.cos(g) * n0 + math.sin(g) * b0
    b = -math.sin(g) * n0 + math.cos(g) * b0
    rho = np.full(5, RHO_W)
    one = np.ones(5)
    ct_len = CT * math.pi * D
    base = LOADS.drag_in(rho, t, vr)
    cross = drag_kernel_material(rho, D, CN, CN, ct_len, t, n, b, vr, one, False)
    assert np.allclose(cross, base, rtol=1e-12, atol=1e-15)
    # the component-wise law is frame dependent: it changes with twist (and is never larger)
    comp0 = drag_kernel_material(rho, D, CN, CN, ct_len, t, n0, b0, vr, one, True)
    comp = drag_kernel_material(rho, D, CN, CN, ct_len, t, n, b, vr, one, True)
    normal_mag = np.linalg.norm(base - (np.sum(base * t, axis=1)[:, None] * t), axis=1)
    assert np.all(np.linalg.norm(comp - np.sum(comp * t, axis=1)[:, None] * t, axis=1) <= normal_mag * (1 + 1e-12))
    if twist_deg % 90.0 != 0.0:
        assert np.max(np.abs(comp - comp0)) > 1e-6


def test_anisotropic_drag_needs_the_material_frame():
    loads = CableLoads(replace(CABLE, drag_binormal=1.0), ENV)
    with pytest.raises(ValueError):
        loads.drag(0.0, np.array([1.0]), Y, np.array([[0.0, 0.0, 0.4]]))


# ---------------------------------------------------------------------------------------
# the record and the combined kernel (SPEC §1)
# ---------------------------------------------------------------------------------------

A_HAND = math.pi * D**2 / 4


def _point(p, t, wet, tan, vel, stretch=1.0, nor=(0.0, 0.0, 0.0)):
    ux, uy, uz = current_at(p, t)
    return point_load(p, ux, uy, uz, wet, *tan, *vel, stretch, *nor)


def test_load_params_fields():
    p = load_params(CABLE, ENV)
    assert isinstance(p, LoadParams) and all(isinstance(v, float) for v in p)
    assert p.mass_per_length == 0.95 and p.diameter == D and p.gravity == G
    assert p.water_density == RHO_W and p.air_density == RHO_A
    assert rel(p.area, A_HAND) < EXACT
    assert rel(p.drag_tangential_length, CT * math.pi * D) < EXACT
    assert p.anisotropic == 0.0 and p.componentwise == 0.0
    assert load_params(replace(CABLE, drag_binormal=1.0), ENV).anisotropic == 1.0
    cw = load_params(replace(CABLE, drag_law="componentwise"), ENV)
    assert cw.anisotropic == 1.0 and cw.componentwise == 1.0
    assert p.axial_stiffness == CABLE.EA and p.bending_stiffness == CABLE.EI and p.torsional_stiffness == CABLE.GJ


def test_load_params_from_scenario():
    from tetherlab.scenario import load_scenario

    sc = load_scenario(Path(__file__).parents[1] / "comparisons" / "scenarios" / "paper_acceleration.toml")
    assert load_params(sc) == load_params(sc.cable, sc.environment)


def test_point_load_isotropic_by_hand():
    # wet, cable moving at 0.4 m/s normal and 0.5 m/s along itself, still water, ε = 0.02
    p = load_params(CABLE, ENV)
    st = math.sqrt(1.02)
    fx, fy, fz, ma = _point(p, 0.0, 1.0, (0.0, 1.0, 0.0), (0.0, 0.5, 0.4), st)
    W = (0.95 - RHO_W * A_HAND) * G
    assert rel(fy, -0.5 * RHO_W * st * CT * math.pi * D * 0.25) < EXACT
    assert rel(fz, -W - 0.5 * RHO_W * st * CN * D * 0.16) < EXACT
    assert fx == 0.0
    assert rel(ma, 1.0 * RHO_W * A_HAND) < EXACT
    # the same as the Python convenience, exactly
    f_cl = LOADS.weight_force(np.array([1.0])) + LOADS.drag(
        0.0, np.array([1.0]), Y, np.array([[0.0, 0.5, 0.4]]), strain=np.array([0.02])
    )
    assert np.allclose([fx, fy, fz], f_cl[0], rtol=EXACT, atol=0.0)


@pytest.mark.parametrize("law", ["crossflow", "componentwise"])
def test_point_load_material_frame_by_hand(law):
    # tangent +y, normal +z, so b = t × n = +x; current (0.3, 0, 0.4) on a still cable
    cab = replace(CABLE, drag_binormal=1.0, drag_law=law)
    env = Environment(current=Current(velocity=np.array([0.3, 0.0, 0.4])))
    p = load_params(cab, env)
    fx, fy, fz, _ = _point(p, 0.0, 1.0, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), 1.0, (0.0, 0.0, 1.0))
    W = (0.95 - RHO_W * A_HAND) * G
    q = 0.5 * RHO_W * D
    if law == "crossflow":
        fb, fn = q * 1.0 * 0.5 * 0.3, q * CN * 0.5 * 0.4
    else:
        fb, fn = q * 1.0 * 0.3 * 0.3, q * CN * 0.4 * 0.4
    assert rel(fx, fb) < EXACT and rel(fz, fn - W) < EXACT and fy == 0.0
    # the Python convenience gives the same with the same frame
    loads = CableLoads(cab, env)
    f_cl = loads.weight_force(np.array([1.0])) + loads.drag(
        0.0, np.array([1.0]), Y, np.zeros((1, 3)), normal=np.array([[0.0, 0.0, 1.0]])
    )
    assert np.allclose([fx, fy, fz], f_cl[0], rtol=EXACT, atol=1e-15)


def test_point_load_partly_wet_by_hand():
    # F = 0.25: ρ(F) for weight and added mass; ¼ water drag (relative to the current) + ¾ air drag
    env = Environment(current=Current(velocity=np.array([0.2, 0.0, 0.0])))
    p = load_params(CABLE, env)
    F = 0.25
    fx, fy, fz, ma = _point(p, 0.0, F, (0.0, 1.0, 0.0), (0.0, 0.0, 0.4))
    rho = RHO_A + F * (RHO_W - RHO_A)
    # water: V_r = (0.2, 0, −0.4), |V_rN| = √0.2; air: V_r = (0, 0, −0.4)
    vn = math.sqrt(0.2**2 + 0.4**2)
    water = 0.5 * RHO_W * CN * D * vn * np.array([0.2, 0.0, -0.4])
    air = 0.5 * RHO_A * CN * D * 0.4 * np.array([0.0, 0.0, -0.4])
    hand = F * water + (1 - F) * air - np.array([0.0, 0.0, (0.95 - rho * A_HAND) * G])
    assert np.allclose([fx, fy, fz], hand, rtol=EXACT, atol=1e-15)
    assert rel(ma, 1.0 * rho * A_HAND) < EXACT


def test_current_at_ramp():
    env = Environment(current=Current(velocity=np.array([0.35, 0.0, -0.1]), ramp_time=10.0))
    p = load_params(CABLE, env)
    assert current_at(p, -5.0) == (0.0, 0.0, 0.0)
    assert np.allclose(current_at(p, 2.5), (0.0875, 0.0, -0.025), rtol=EXACT, atol=0)
    assert current_at(p, 10.0) == (0.35, 0.0, -0.1) and current_at(p, 99.0) == (0.35, 0.0, -0.1)
    still_ramp = load_params(CABLE, Environment(current=Current(velocity=np.array([0.35, 0.0, 0.0]))))
    assert current_at(still_ramp, -5.0) == (0.35, 0.0, 0.0)


def test_distributed_load_matches_point_load_and_weight_only():
    rng = np.random.default_rng(7)
    n = 6
    cab = replace(CABLE, drag_binormal=1.1)
    env = Environment(current=Current(velocity=np.array([0.3, -0.1, 0.05]), ramp_time=4.0))
    p = load_params(cab, env)
    tan = rng.normal(size=(n, 3))
    tan /= np.linalg.norm(tan, axis=1)[:, None]
    nor, _ = geometric_frame(tan)
    vel = rng.normal(size=(n, 3)) * 0.3
    wet = np.array([0.0, 0.3, 1.0, 1.0, 0.5, 0.0])
    st = np.sqrt(1 + rng.uniform(0, 0.01, n))
    f = np.empty((n, 3))
    ma = np.empty(n)
    distributed_load(p, 2.0, wet, tan, vel, st, np.ascontiguousarray(nor), f, ma)
    for i in range(n):
        one = _point(p, 2.0, wet[i], tan[i], vel[i], st[i], nor[i])
        assert np.allclose(f[i], one[:3], rtol=EXACT, atol=0) and ma[i] == one[3]
    # without drag: weight and added mass only; tangent and velocity unused
    distributed_load(p, 2.0, wet, np.zeros((0, 3)), np.zeros((0, 3)), st, np.zeros((0, 3)), f, ma, False)
    rho = RHO_A + wet * (RHO_W - RHO_A)
    assert np.allclose(f[:, 2], -(0.95 - rho * A_HAND) * G, rtol=EXACT, atol=0)
    assert np.all(f[:, :2] == 0.0) and np.allclose(ma, rho * A_HAND, rtol=EXACT, atol=0)


def test_point_load_from_another_compiled_function():
    import numba

    @numba.njit
    def total_vertical(p, wet):
        s = 0.0
        for w in wet:
            s += point_load(p, 0.0, 0.0, 0.0, w, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)[2]
        return s

    p = load_params(CABLE, ENV)
    got = total_vertical(p, np.array([1.0, 0.0]))
    assert rel(got, -((0.95 - RHO_W * A_HAND) * G + (0.95 - RHO_A * A_HAND) * G)) < EXACT


def test_numba_cache_is_used_with_the_record():
    # a second interpreter loads the compiled point_load/distributed_load from the cache
    import subprocess
    import sys

    code = (
        "import numpy as np\n"
        "from tetherlab.cable import CableProperties\n"
        "from tetherlab.environment import Environment\n"
        "from tetherlab.loads import load_params, distributed_load, point_load\n"
        "p = load_params(CableProperties(length=30.0, diameter=0.028, mass_per_length=0.95, young_modulus=5e11,"
        " shear_modulus=1.8e11), Environment())\n"
        "f = np.empty((1, 3)); m = np.empty(1); z = np.zeros((1, 3)); z[0, 0] = 1.0\n"
        "distributed_load(p, 0.0, np.ones(1), z, z, np.ones(1), np.zeros((0, 3)), f, m)\n"
        "point_load(p, 0., 0., 0., 1., 1., 0., 0., 0., 0., 0., 1., 0., 0., 0.)\n"
        "print(sum(distributed_load.stats.cache_hits.values()), sum(point_load.stats.cache_hits.values()))\n"
    )
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert int(out[0]) >= 1 and int(out[1]) >= 1
