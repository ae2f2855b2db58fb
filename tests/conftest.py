"""Shared test fixtures: the scenario directory and a loader by name."""

from __future__ import annotations

import os

# headless rendering for every test process (xdist workers import mujoco in any order)
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Callable

import pytest

from tetherlab.scenario import Scenario, load_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"


def scenario_path(name: str) -> Path:
    """Path of ``comparisons/scenarios/<name>.toml`` (``name`` with or without ``.toml``)."""
    return SCENARIO_DIR / (name if name.endswith(".toml") else f"{name}.toml")


@pytest.fixture(scope="session")
def scenario_dir() -> Path:
    """The directory of the committed scenario files."""
    return SCENARIO_DIR


@pytest.fixture(scope="session")
def load_named() -> Callable[[str], Scenario]:
    """``load_named("paper_acceleration")`` loads a committed scenario by name."""
    return lambda name: load_scenario(scenario_path(name))
