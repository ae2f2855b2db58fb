"""Options and time-step rule of the MuJoCo method (private to :mod:`tetherlab.solvers.mujoco.method`).

Time step. MuJoCo's ``integrator="discrete"`` (Newton) is stable at any step here, but its
accuracy is that of backward Euler: mujoco.md §1 measured ROV position errors of 0.04–0.05 m
after 5 s at dt = 0.005 s, 0.2 m at 0.02 s and ≈ 1 m at 0.1 s, and the edge strain grows with
dt. So M4 never steps coarser than its option ``dt`` (0.005 s by default, where the end
tensions agree with M1 within 1.2–1.6 % on paper_acceleration): the scenario's
``[simulation] dt`` is split into n = ⌈dt_scenario / dt_option⌉ equal substeps of
dt_scenario / n. A scenario dt at or below the option is honoured as it is. (The option is
called ``dt``, like lumped's own step, so that a time-step study scales it.)
"""

from __future__ import annotations

import math
from typing import Any

from tetherlab.scenario import Scenario
from tetherlab.solvers import Option

#: the method's name (``--method`` key, errors)
NAME = "mujoco"

#: the options schema (``[methods.mujoco]`` or ``--options``), checked by solvers.validate_options
OPTIONS: tuple[Option, ...] = (
    Option("vertices", int, None, "-", "rod vertices N (default: [simulation] segments + 1)", low=3, high=2001),
    Option("dt", float, 0.005, "s",
           "largest MuJoCo step: [simulation] dt is split into equal substeps no longer than this "
           "(backward-Euler accuracy; 0.005 s keeps end tensions within 1.6 % of M1)", low=1e-5, high=0.05),
    Option("edge_solref", float, 1e-4, "s",
           "time constant of the edge equality (its compliance adds length: 5e-4 s gave −3 % tension)",
           low=1e-6, high=0.02),
    Option("edge_dampratio", float, 1.0, "-", "damping ratio of the edge equality", low=0.01, high=10.0),
    Option("weld_solref", float, 0.01, "s", "time constant of the ROV–target weld", low=1e-4, high=1.0),
    Option("rod_damping", float, 0.0, "s", "Rayleigh damping coefficient of the rod elasticity", low=0.0, high=10.0),
    Option("vertex_damping", float, 0.0, "N s/m",
           "numerical damping −c·v on every vertex (0: physical damping only)", low=0.0, high=1e4),
    Option("settle_damping", float, 2.0, "1/s",
           "mass-proportional damping rate on the vertices while settling only", low=0.0, high=100.0),
    Option("settle", float, 5.0, "s",
           "settling time with the ends held before t_start (1 s left −27 % at t = 0 on paper_acceleration)",
           low=0.0, high=600.0),
    Option("max_strain", float, 2e-3, "-", "numerical edge strain that aborts the run", low=0.0, high=1.0),
    Option("max_path_error", float, 0.05, "m", "ROV distance from its prescribed path that aborts the run",
           low=0.0, high=10.0),
    Option("stub_fraction", float, 0.1, "-", "clamped end stub length / nominal edge length", low=0.01, high=1.0),
    Option("axial_elasticity", bool, True, "-", "rest lengths l0 (1 + T/EA) from the filtered tension"),
    Option("added_mass", bool, True, "-", "lump C_a ρ A (isotropically) into the vertex masses"),
    Option("elastic_tau", float, 5.0, "s",
           "low-pass time constant of the tension used for l0 (1 + T/EA) (1 s made a soft cable unstable)",
           low=1e-3, high=1e3),
)


def substeps(scenario_dt: float, max_dt: float) -> tuple[float, int]:
    """The MuJoCo step and the number of substeps per scenario step.

    Parameters
    ----------
    scenario_dt : float
        ``[simulation] dt``, s.
    max_dt : float
        Largest MuJoCo step, s.

    Returns
    -------
    dt : float
        scenario_dt / n, s.
    n : int
        n = ⌈scenario_dt / max_dt⌉ ≥ 1 (a ratio within 1e-9 of an integer counts as that integer).
    """
    n = max(1, math.ceil(scenario_dt / max_dt - 1e-9))
    return scenario_dt / n, n


def time_step(scenario: Scenario, variant: str, options: dict[str, Any]) -> tuple[float, str]:
    """(MuJoCo step used in s, how it was chosen), before solving.

    Parameters
    ----------
    scenario : Scenario
    variant : str
        ``"default"`` (the only one).
    options : dict
        Validated options (``dt``, the largest MuJoCo step, is read).
    """
    dt_sc = float(scenario.simulation.dt)
    max_dt = float(options["dt"])
    dt, n = substeps(dt_sc, max_dt)
    if n == 1:
        return dt, f"scenario [simulation] dt = {dt_sc:g} s (≤ option dt = {max_dt:g} s)"
    return dt, (f"scenario dt {dt_sc:g} s in {n} substeps of {dt:g} s "
                f"(option dt = {max_dt:g} s: backward-Euler accuracy of MuJoCo's discrete integrator)")
