"""The shared load module against hand formulas (physics.md §1.4, §2.2; DA-3 to DA-6)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tetherlab.cable import CableProperties
from tetherlab.environment import Current, Environment
from tetherlab.frames import geometric_frame
from tetherlab.loads import (
    CableLoads,
    drag_kernel_material,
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
