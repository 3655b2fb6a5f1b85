"""Two noisesel plugins: a selection policy and a controller.

Each plugin is a frozen pydantic config (a ``noisesel.base.Component`` with a
one-value ``kind``) whose ``build(ctx)`` returns the runtime object.  The
runtime object implements the same small interface as the built-ins.  Fields
declared with ``param`` carry their unit and, with ``fmu=...``, become tunable
parameters of an exported FMU; ``check`` tests values against the scenario.
Nothing outside this package names these kinds or their fields.
"""

from typing import Literal

import numpy as np
from pydantic import PositiveFloat, PositiveInt

from noisesel.base import BuildContext, CheckContext, Component, param
from noisesel.control import ControlInputs
from noisesel.errors import Problem


# ---------------------------------------------------------------- selection
class KLeastNoisy:
    """Keep, per joint, the k neighbours with the lowest transmitted noise level."""

    def __init__(self, k: int, period: float) -> None:
        self.k = k
        self.period = period  # seconds between refreshes; None would mean every step

    def weights(self, noise_level, adjacency, receivers):
        # noise_level (n, m), adjacency (r, n) -> weights (r, n, m)
        r, n = adjacency.shape
        out = np.zeros((r, n, noise_level.shape[1]))
        for i in range(r):
            nbrs = np.flatnonzero(adjacency[i] > 0)
            # rank the neighbours per joint by their noise level, keep the k quietest
            order = np.argsort(noise_level[nbrs], axis=0, kind="stable")[: self.k]
            for k_joint in range(noise_level.shape[1]):
                out[i, nbrs[order[:, k_joint]], k_joint] = 1.0
        return out


class KLeastNoisyConfig(Component):
    """Selection plugin: the k least noisy neighbours, per joint."""

    kind: Literal["k-least-noisy"] = "k-least-noisy"
    k: PositiveInt = param(1, description="neighbours kept per joint", unit="1", fmu="scalar")
    period: PositiveFloat = param(0.1, description="time between selection updates", unit="s")

    def check(self, ctx: CheckContext) -> list[Problem]:
        # k may not exceed the smallest neighbourhood of the graph (over every phase)
        if ctx.graph is None:
            return []
        fewest = int((ctx.graph.adjacency > 0).sum(axis=2).min())
        if self.k > fewest:
            return [Problem("k", f"k = {self.k} exceeds the {fewest} neighbour(s) of the least connected follower")]
        return []

    def build(self, ctx: BuildContext) -> KLeastNoisy:
        return KLeastNoisy(self.k, self.period)


# ---------------------------------------------------------------- controller
class ComputedTorquePD:
    """tau = M(q) (qdd0 - Kd ed - Kp e) + C qd + g, with the consensus errors of eqs. (18)-(19)."""

    def __init__(self, robot, kp: float, kd: float) -> None:
        self.robot, self.kp, self.kd = robot, kp, kd

    def torque(self, inp: ControlInputs):
        W, b = inp.weights, inp.b[:, None]
        D = W.sum(axis=1) + b
        e = D * inp.q - np.einsum("rnk,nk->rk", W, inp.nbr_q) - b * inp.q0
        ed = D * inp.qd - np.einsum("rnk,nk->rk", W, inp.nbr_qd) - b * inp.qd0
        acc = inp.qdd0 - (self.kd * ed + self.kp * e) / np.maximum(D, 1e-12)
        tau = self.robot.inverse_dynamics(inp.q, inp.qd, acc)
        return tau, {"e": e, "ed": ed}


class ComputedTorquePDConfig(Component):
    """Controller plugin: a computed-torque PD baseline on the consensus errors."""

    kind: Literal["computed-torque-pd"] = "computed-torque-pd"
    kp: PositiveFloat = param(25.0, description="proportional gain", unit="1/s2", fmu="scalar")
    kd: PositiveFloat = param(10.0, description="derivative gain", unit="1/s", fmu="scalar")

    def build(self, ctx: BuildContext) -> ComputedTorquePD:
        return ComputedTorquePD(ctx.robot, self.kp, self.kd)
