"""Shared fixtures.  Every random test draws from a fixed seed.

The compiled core must import: a build whose extension does not load fails the whole run here,
instead of skipping the native tests (set ``NOISESEL_ALLOW_NO_NATIVE=1`` to run the Python-only
tests of a source tree that was never built).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
OMNI_URDF = ROOT / "urdf" / "phantom_omni.urdf"
CONFIGS = ROOT / "configs"
#: the scenario files shipped in configs/ (a glob that finds fewer means a broken checkout)
SHIPPED_CONFIGS = 7


def pytest_configure(config):
    from noisesel.sim import native as engine

    if not engine.available() and os.environ.get("NOISESEL_ALLOW_NO_NATIVE") != "1":
        raise pytest.UsageError(f"the compiled core does not import ({engine._IMPORT_ERROR}); reinstall noisesel "
                                "(pip install -e .), or set NOISESEL_ALLOW_NO_NATIVE=1 to run without it")


def shipped_configs() -> list[Path]:
    """configs/*.toml, checked to be all there (so that a parametrisation over them cannot be empty)."""
    found = sorted(CONFIGS.glob("*.toml"))
    assert len(found) == SHIPPED_CONFIGS, f"configs/ holds {len(found)} scenario files, expected {SHIPPED_CONFIGS}"
    return found


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def omni_model():
    from noisesel.model.robot import RobotModel

    return RobotModel.from_urdf(OMNI_URDF, gravity=9.8)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240613)
