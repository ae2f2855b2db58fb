"""tetherlab: an ROV tether partly in water and partly in air, simulated by four methods side by side.

The one flow is ``Scenario`` (TOML) -> solver -> ``Result``; see ``docs/`` and the README.
"""

from tetherlab.cable import CableProperties
from tetherlab.environment import Environment
from tetherlab.result import Result, load_result
from tetherlab.scenario import Scenario, ScenarioError, load_scenario

__all__ = [
    "CableProperties",
    "Environment",
    "Result",
    "Scenario",
    "ScenarioError",
    "load_result",
    "load_scenario",
]
__version__ = "0.1.0"
