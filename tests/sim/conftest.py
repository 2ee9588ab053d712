"""Shared fixtures of the simulation tests."""

from __future__ import annotations

import pytest

from toolkit.robots import Robot, load_robot


@pytest.fixture(scope="session")
def solo12() -> Robot:
    return load_robot("solo12")
