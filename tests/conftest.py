"""Shared fixtures.  Every random test draws from a fixed seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
OMNI_URDF = ROOT / "urdf" / "phantom_omni.urdf"
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def omni_model():
    from noisesel.robot import RobotModel

    return RobotModel.from_urdf(OMNI_URDF, gravity=9.8)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240613)
