"""The leader's reference trajectory q0(t), with analytic q̇0 and q̈0."""

from __future__ import annotations

from typing import Literal

import numpy as np

from noisesel.components.base import BuildContext, CheckContext, Component, param
from noisesel.errors import Problem
from noisesel.expr import NumberOrList

__all__ = ["SinusoidLeaderConfig", "ConstantLeaderConfig", "BUILTIN_LEADERS"]


def _per_joint(v, m: int) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return np.full(m, float(a)) if a.ndim == 0 else a


class _Sinusoid:
    def __init__(self, offset, amplitude, frequency, phase) -> None:
        self.offset, self.amplitude, self.frequency, self.phase = offset, amplitude, frequency, phase

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q0, q̇0, q̈0 at ``t``, each ``(m,)``."""
        arg = self.frequency * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        a, w = self.amplitude, self.frequency
        return self.offset + a * s, a * w * c, -a * w * w * s


class SinusoidLeaderConfig(Component):
    """Per joint ``q0 = offset + amplitude sin(frequency t + phase)``.

    The paper's leader (section 4) is ``q0 = [−π/5 sin(f t), 1.0, −1.6]``
    with ``f = π/3``: amplitude ``["-pi/5", 0, 0]``, frequency ``"pi/3"``,
    offset ``[0, 1.0, -1.6]``.
    """

    kind: Literal["sinusoid"] = "sinusoid"
    offset: NumberOrList = param(0.0, description="centre of the motion: one value or one per joint", unit="rad")
    amplitude: NumberOrList = param(0.0, description="one value or one per joint", unit="rad")
    frequency: NumberOrList = param(1.0, description="angular frequency ω = 2π f (not Hz): one value or one "
                                    "per joint", unit="rad/s")
    phase: NumberOrList = param(0.0, description="one value or one per joint", unit="rad")

    def check(self, ctx: CheckContext) -> list[Problem]:
        return [p for k in ("offset", "amplitude", "frequency", "phase")
                for p in ctx.per_joint(k, getattr(self, k), f"leader.{k}")]

    def build(self, ctx: BuildContext) -> _Sinusoid:
        m = ctx.m
        return _Sinusoid(*(_per_joint(getattr(self, k), m) for k in ("offset", "amplitude", "frequency", "phase")))


class ConstantLeaderConfig(Component):
    """A constant set point ``q0``."""

    kind: Literal["constant"] = "constant"
    position: NumberOrList = param(0.0, description="one value or one per joint", unit="rad")

    def check(self, ctx: CheckContext) -> list[Problem]:
        return ctx.per_joint("position", self.position, "leader.position")

    def build(self, ctx: BuildContext) -> _Sinusoid:
        zero = np.zeros(ctx.m)
        return _Sinusoid(_per_joint(self.position, ctx.m), zero, zero, zero)


BUILTIN_LEADERS = (SinusoidLeaderConfig, ConstantLeaderConfig)
