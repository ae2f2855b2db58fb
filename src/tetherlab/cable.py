"""Cable properties: section, mass, stiffness and hydrodynamic coefficients.

All values are SI: m, kg/m, Pa, N, N·m². The derived stiffnesses follow the solid circular
section (physics.md §1.4) unless overridden explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CableProperties:
    """Mechanical and hydrodynamic data of the tether.

    Parameters
    ----------
    length : float
        Deployed unstretched length at the start of the simulation, m.
    diameter : float
        Outer (hydrodynamic) diameter d, m.
    mass_per_length : float
        Dry mass per unit unstretched length m, kg/m.
    young_modulus, shear_modulus : float
        E and G, Pa.
    poisson_ratio : float
        ν, informative (volume conservation at ν = 0.5).
    drag_normal, drag_binormal, drag_tangential : float
        Morison coefficients C_n, C_b, C_t (dimensionless).
    added_mass : float
        Normal added-mass coefficient C_a (dimensionless); tangential added mass is zero.
    axial_stiffness, bending_stiffness, torsional_stiffness : float or None
        Overrides of EA (N), EI (N·m²), GJ (N·m²). ``None`` derives them from E, G and d.
    tangential_drag_reference : {"pi_d", "d"}
        Reference length of the tangential drag (DA-5): perimeter πd or diameter d.
    drag_law : {"crossflow", "componentwise"}
        Normal drag law (DA-6).
    """

    length: float
    diameter: float
    mass_per_length: float
    young_modulus: float
    shear_modulus: float
    poisson_ratio: float = 0.5
    drag_normal: float = 1.44
    drag_binormal: float = 1.44
    drag_tangential: float = 0.15
    added_mass: float = 1.0
    axial_stiffness: float | None = None
    bending_stiffness: float | None = None
    torsional_stiffness: float | None = None
    tangential_drag_reference: str = "pi_d"
    drag_law: str = "crossflow"

    @property
    def area(self) -> float:
        """Cross-section area A = πd²/4, m²."""
        return math.pi * self.diameter**2 / 4.0

    @property
    def second_moment(self) -> float:
        """Second moment of area I = πd⁴/64, m⁴."""
        return math.pi * self.diameter**4 / 64.0

    @property
    def polar_moment(self) -> float:
        """Polar moment J = πd⁴/32, m⁴."""
        return math.pi * self.diameter**4 / 32.0

    @property
    def EA(self) -> float:
        """Axial stiffness, N."""
        if self.axial_stiffness is not None:
            return float(self.axial_stiffness)
        return self.young_modulus * self.area

    @property
    def EI(self) -> float:
        """Bending stiffness, N·m²."""
        if self.bending_stiffness is not None:
            return float(self.bending_stiffness)
        return self.young_modulus * self.second_moment

    @property
    def GJ(self) -> float:
        """Torsional stiffness, N·m²."""
        if self.torsional_stiffness is not None:
            return float(self.torsional_stiffness)
        return self.shear_modulus * self.polar_moment

    @property
    def is_flexible(self) -> bool:
        """True in the flexible limit EI = GJ = 0 (catenary references, published baselines)."""
        return self.EI == 0.0 and self.GJ == 0.0

    @property
    def tangential_drag_length(self) -> float:
        """Reference length of the tangential drag term, m (πd or d)."""
        return math.pi * self.diameter if self.tangential_drag_reference == "pi_d" else self.diameter

    def net_weight(self, density: float, gravity: float) -> float:
        """Net weight per unit length W = (m − ρA) g in a medium of density ρ, N/m.

        The one rule of :mod:`tetherlab.loads` (``net_weight_per_length``).
        """
        from tetherlab.loads import net_weight_per_length

        return float(net_weight_per_length(self.mass_per_length, self.area, gravity, density))

    def normal_inertia(self, density: float) -> float:
        """Normal inertia per unit length μ_n = m + C_a ρ A, kg/m (``added_mass_per_length``)."""
        from tetherlab.loads import added_mass_per_length

        return self.mass_per_length + float(added_mass_per_length(self.added_mass, self.area, density))

    def flexible(self) -> "CableProperties":
        """The same cable in the flexible limit (EI = GJ = 0), for the published-variant baselines."""
        from dataclasses import replace

        return replace(self, bending_stiffness=0.0, torsional_stiffness=0.0)

    def derived(self, water_density: float, air_density: float, gravity: float) -> dict[str, float]:
        """Derived properties for reports (`tetherlab info`), SI units.

        Returns
        -------
        dict
            area, I, J, EA, EI, GJ, weight (mg), wet and dry net weights, normal inertia in
            water, axial wave speed and the bending length (EI/W_w)^(1/3).
        """
        w_wet = self.net_weight(water_density, gravity)
        return {
            "area_m2": self.area,
            "I_m4": self.second_moment,
            "J_m4": self.polar_moment,
            "EA_N": self.EA,
            "EI_Nm2": self.EI,
            "GJ_Nm2": self.GJ,
            "weight_N_per_m": self.mass_per_length * gravity,
            "wet_weight_N_per_m": w_wet,
            "dry_weight_N_per_m": self.net_weight(air_density, gravity),
            "normal_inertia_water_kg_per_m": self.normal_inertia(water_density),
            "axial_wave_speed_m_per_s": math.sqrt(self.EA / self.mass_per_length),
            "bending_length_m": (self.EI / abs(w_wet)) ** (1.0 / 3.0) if w_wet != 0 else math.inf,
        }
