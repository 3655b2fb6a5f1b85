"""Scenario configuration: the public face of the config modules.

The work is split by job; this module re-exports the names that users and
plugins import from ``noisesel.config``:

* :mod:`noisesel.schema`: the pydantic models (sections, the Config model);
* :mod:`noisesel.loading`: reading TOML, error translation, overrides;
* :mod:`noisesel.checks`: the second validation pass;
* :mod:`noisesel.build`: the robot, graph, noise schedule and controllers of a config;
* :mod:`noisesel.graph`: graph construction and Assumption 2.
"""

from __future__ import annotations

from .build import build_follower, build_graph, check_context, load_robot, noise_variances
from .checks import check_config
from .loading import apply_overrides, load_config, parse_config, validate, with_overrides
from .schema import (
    DEFAULT_KINDS,
    Config,
    GraphEvent,
    GraphSection,
    NoisePhase,
    NoiseSection,
    OutputSection,
    RobotSection,
    SimulationSection,
    config_model,
    toml_safe,
)

__all__ = [
    "RobotSection", "GraphSection", "GraphEvent", "NoisePhase", "NoiseSection", "SimulationSection",
    "OutputSection", "config_model", "load_config", "parse_config", "check_config", "with_overrides",
    "DEFAULT_KINDS", "Config", "load_robot", "build_graph", "build_follower", "noise_variances", "check_context",
    "apply_overrides", "validate", "toml_safe",
]
