"""Base class of every configurable component.

A component is an immutable, validated description (a frozen pydantic model
that rejects unknown keys).  Its ``kind`` field selects the implementation
from TOML; ``build(...)`` returns the runtime object, which never
re-validates.  Evolving quantities never live on the component: they live in
explicit state containers owned by the runtime object's caller.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict


class Component(BaseModel):
    """Frozen, ``extra="forbid"`` pydantic model with a ``kind`` discriminator."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    kind: str


class Section(BaseModel):
    """A frozen, ``extra="forbid"`` config section that is not pluggable."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)


def finite_nonnegative(v, what: str):
    """Field-validator helper: ``v`` (a number or nested lists) must be finite and >= 0."""
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite")
    if np.any(a < 0):
        raise ValueError(f"{what} must be non-negative")
    return v


class BuildContext:
    """What a component's ``build(ctx)`` may need to know about the scenario.

    Attributes
    ----------
    robot : the :class:`~noisesel.robot.RobotModel` of every follower
    n : number of followers in the scenario
    m : joints per follower (``robot.nv``)
    sensor_period : h (s)
    receivers : 0-based indices of the agents this runtime object serves
        (all agents in the simulator; one agent in an FMU)
    """

    def __init__(self, robot, n: int, sensor_period: float, receivers=None) -> None:
        self.robot = robot
        self.n = int(n)
        self.m = int(robot.nv)
        self.sensor_period = float(sensor_period)
        self.receivers = tuple(range(self.n)) if receivers is None else tuple(int(r) for r in receivers)

    @property
    def agents(self) -> tuple[int, ...]:
        """1-based agent numbers of the receivers, for messages."""
        return tuple(r + 1 for r in self.receivers)
