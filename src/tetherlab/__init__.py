"""tetherlab: an ROV tether partly in water and partly in air, simulated by four methods side by side.

The one flow is ``Scenario`` (TOML) -> solver -> ``Result``; see ``docs/`` and the README.
"""

from tetherlab import _numba_cache

_numba_cache.install()  # before any kernel is decorated: an edit of a module a kernel calls recompiles it

from tetherlab.cable import CableProperties  # noqa: E402
from tetherlab.environment import Environment  # noqa: E402
from tetherlab.result import Result, load_result  # noqa: E402
from tetherlab.scenario import Scenario, ScenarioError, load_scenario  # noqa: E402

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
