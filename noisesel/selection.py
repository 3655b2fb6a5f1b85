"""Neighbour-selection policies (section 3.2, eqs. 16-17).

The contract, shared by built-in and plugin policies: a policy is built from
its config and gives, for a batch of receivers, the weight each receiver
puts on each sender's joint signal:

    weights(noise_level, adjacency, receivers) -> Ω  of shape (r, n, m)

``noise_level (n, m)`` is every sender's transmitted ω (positions),
``adjacency (n, n)`` the current A, ``receivers`` the 0-based indices of the
receiving agents.  The controller multiplies Ω by ``a_ij``, so a policy
need not zero non-neighbours.  ``period`` (s) says how often the selection is
refreshed (``None``: at every sensor step); between refreshes the last Ω is
held.
"""

from __future__ import annotations

from typing import Literal, Protocol, Sequence, Union

import numpy as np
from pydantic import PositiveFloat, field_validator

from .base import BuildContext, CheckContext, Component, param
from .errors import Problem

__all__ = ["SelectionPolicy", "NoiseThresholdConfig", "AllNeighborsConfig", "noise_threshold_weights",
           "BUILTIN_SELECTION"]


class SelectionPolicy(Protocol):
    """Runtime interface of a selection policy."""

    period: float | None

    def weights(self, noise_level: np.ndarray, adjacency: np.ndarray,
                receivers: Sequence[int]) -> np.ndarray:  # pragma: no cover - protocol
        ...


def noise_threshold_weights(noise_level: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Eqs. (16)-(17): ``Ω_j = diag((1 − ω_j) ⊙ (sgn(ξ − ω_j) + 1) / 2)``.

    Parameters
    ----------
    noise_level : (n, m) transmitted ω of each sender (rad²)
    xi : (m,) threshold ξ, in [0, 1)

    Returns
    -------
    (n, m) the diagonal of Ω_j for every sender.

    Notes
    -----
    At ``ω = ξ`` exactly, sgn(0) = 0 and the weight is ``(1 − ξ)/2``: half
    the weight it would have just below the threshold, as printed.  For
    ``ω ≥ 1`` the factor ``1 − ω`` would be ≤ 0, but since ξ < 1 such a
    sender is already above the threshold and its weight is 0.
    """
    return (1.0 - noise_level) * (np.sign(xi - noise_level) + 1.0) / 2.0


class _ThresholdPolicy:
    def __init__(self, xi: np.ndarray, period: float) -> None:
        self.xi = np.asarray(xi, dtype=float)
        self.period = float(period)

    def weights(self, noise_level, adjacency, receivers):
        om = noise_threshold_weights(noise_level, self.xi)
        return np.broadcast_to(om, (len(receivers),) + om.shape)


class _AllPolicy:
    period = None

    def weights(self, noise_level, adjacency, receivers):
        return np.ones((len(receivers),) + noise_level.shape)


class NoiseThresholdConfig(Component):
    """The paper's policy: drop a neighbour's joint when its noise level exceeds ξ."""

    kind: Literal["noise-threshold"] = "noise-threshold"
    xi: Union[float, list[float]] = param(0.2, description="ξ, the noise-level threshold per joint, in [0, 1)",
                                          unit="rad2", fmu="joint")
    period: PositiveFloat = param(0.1, description="T_ns, the time between selection updates; a multiple "
                                  "of the sensor period", unit="s", fmu="scalar")

    @field_validator("xi")
    @classmethod
    def _xi_range(cls, v):
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a >= 1):
            raise ValueError("ξ must lie in [0, 1): the weight 1 − ω must stay positive below the threshold")
        return v

    def check(self, ctx: CheckContext) -> list[Problem]:
        """ξ has one value or one per joint; T_ns is a whole multiple of the sensor period."""
        problems = ctx.per_joint("xi", self.xi, "ξ")
        h = ctx.sensor_period
        ratio = self.period / h
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            problems.append(Problem("period", f"T_ns = {self.period} s must be a whole multiple of the sensor "
                                    f"period {h} s"))
        return problems

    def noise_threshold(self, m: int) -> np.ndarray:
        return np.array(np.broadcast_to(np.asarray(self.xi, dtype=float), (m,)))

    def native_spec(self, ctx: BuildContext) -> dict:
        return {"kind": 1, "every": max(1, int(round(self.period / ctx.sensor_period))),
                "xi": self.noise_threshold(ctx.m)}

    def build(self, ctx: BuildContext) -> _ThresholdPolicy:
        return _ThresholdPolicy(self.noise_threshold(ctx.m), self.period)


class AllNeighborsConfig(Component):
    """The baseline without selection: Ω = I for every neighbour."""

    kind: Literal["all-neighbors"] = "all-neighbors"

    def build(self, ctx: BuildContext) -> _AllPolicy:
        return _AllPolicy()

    def native_spec(self, ctx: BuildContext) -> dict:
        return {"kind": 0, "every": 1, "xi": np.zeros(ctx.m)}


BUILTIN_SELECTION = (NoiseThresholdConfig, AllNeighborsConfig)
