"""Scenario configuration: the public face of the config modules.

The work is split by job; this module re-exports the names that users and
plugins import from ``noisesel.config``:

* :mod:`noisesel.config.schema`: the pydantic models (sections, the Config model);
* :mod:`noisesel.config.loading`: reading TOML, error translation, overrides;
* :mod:`noisesel.config.checks`: the second validation pass;
* :mod:`noisesel.config.build`: the robot, graph, noise schedule and contexts of a config;
* :mod:`noisesel.config.limits`: the size and memory limits of a run.
"""

from __future__ import annotations

from noisesel.config.build import build_graph, check_context, load_robot, noise_variances
from noisesel.config.checks import check_config
from noisesel.config.loading import apply_overrides, load_config, parse_config, validate, with_overrides
from noisesel.config.schema import (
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
    "DEFAULT_KINDS", "Config", "load_robot", "build_graph", "noise_variances", "check_context",
    "apply_overrides", "validate", "toml_safe",
]
