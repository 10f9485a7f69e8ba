"""Fixtures shared by the robot tests: one compiled scene per test session."""

from __future__ import annotations

import mujoco
import pytest

from server.robot.scene import SceneLayout, compile_scene


@pytest.fixture(scope="session")
def layout() -> SceneLayout:
    return SceneLayout()


@pytest.fixture(scope="session")
def scene(layout: SceneLayout) -> mujoco.MjModel:
    """The game scene, compiled once (without the on-disk cache)."""
    return compile_scene(layout)
