"""Shared fixtures: the shipped missions, planned once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from planning.mission import load_mission

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
SHIPPED = ["bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps"]


@pytest.fixture(scope="session")
def mission_path():
    return lambda name: MISSIONS / f"{name}.yaml"


@pytest.fixture(scope="session")
def planned():
    """name -> MissionPlan for the shipped missions (planned lazily, once)."""
    from gcs.mission_plan import plan_mission

    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = plan_mission(load_mission(MISSIONS / f"{name}.yaml"))
        return cache[name]

    return get
