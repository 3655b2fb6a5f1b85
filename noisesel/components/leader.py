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
    """The sinusoid's q0, q̇0 = a ω cos(ω t + φ), q̈0 = −a ω² sin(ω t + φ), computed by the compiled core
    (``noisesel/native/inputs.hpp`` ``sinusoid``), which the leader FMU runs too: every engine plays the same
    numbers (numpy's own sin may round differently from the C library's)."""

    def __init__(self, offset, amplitude, frequency, phase) -> None:
        self.offset, self.amplitude, self.frequency, self.phase = (np.ascontiguousarray(x, dtype=float)
                                                                   for x in (offset, amplitude, frequency, phase))

    def native_settings(self) -> dict:
        """The core's ``leader.*`` settings."""
        return {"leader.offset": self.offset, "leader.amplitude": self.amplitude, "leader.frequency": self.frequency,
                "leader.phase": self.phase}

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q0, q̇0, q̈0 at ``t``, each ``(m,)``; ``(K, m)`` for times of shape ``(K, 1)`` or ``(K,)``."""
        from noisesel.native import _native

        tt = np.asarray(t, dtype=float)
        out = _native.streams.sinusoid(self.offset, self.amplitude, self.frequency, self.phase,
                                       np.ascontiguousarray(tt.reshape(-1)))
        if tt.ndim == 0:
            return out[0, 0], out[0, 1], out[0, 2]
        return out[:, 0], out[:, 1], out[:, 2]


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

    def native_spec(self, ctx: BuildContext) -> dict:
        """The core's ``leader.*`` settings: the leader FMU plays this sinusoid at any time."""
        return self.build(ctx).native_settings()


class ConstantLeaderConfig(Component):
    """A constant set point ``q0``."""

    kind: Literal["constant"] = "constant"
    position: NumberOrList = param(0.0, description="one value or one per joint", unit="rad")

    def check(self, ctx: CheckContext) -> list[Problem]:
        return ctx.per_joint("position", self.position, "leader.position")

    def build(self, ctx: BuildContext) -> _Sinusoid:
        zero = np.zeros(ctx.m)
        return _Sinusoid(_per_joint(self.position, ctx.m), zero, zero, zero)

    def native_spec(self, ctx: BuildContext) -> dict:
        """The core's ``leader.*`` settings: a sinusoid of amplitude 0."""
        return self.build(ctx).native_settings()


BUILTIN_LEADERS = (SinusoidLeaderConfig, ConstantLeaderConfig)
