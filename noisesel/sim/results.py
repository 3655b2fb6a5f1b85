"""What a run returns: :class:`SimulationResult` (one variant's time series) and :class:`Results`, and the
finiteness check that turns a blown-up state into a :class:`~noisesel.errors.DivergenceError` (both engines).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from noisesel.config.schema import Config
from noisesel.errors import DivergenceError

__all__ = ["SimulationResult", "Results", "check_finite", "MAX_LINK_AGENTS"]

#: the most agents whose per-link weights a run records (``SimulationResult.links``, n² values per sample)
MAX_LINK_AGENTS = 16


@dataclass
class SimulationResult:
    """Time series of one run (one variant).

    Arrays are sampled every ``decimation`` sensor periods: ``t (T,)``;
    ``q, qd, q_hat, qd_hat, tau, noise_level, selection, R_true`` of shape
    ``(T, n, m)``; ``q_leader, qd_leader (T, m)``.  Units: rad, rad/s, N m, rad².
    ``selection`` is diag Ω_j: the weight receivers give to agent j's joints.
    ``s`` is the controller's sliding variable (eq. 20) at each sample, NaN for a
    controller (or a co-simulated group) that does not report one, ``None`` for a
    result built without it.
    """

    variant: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_hat: np.ndarray
    qd_hat: np.ndarray
    tau: np.ndarray
    noise_level: np.ndarray
    selection: np.ndarray
    R_true: np.ndarray
    q_leader: np.ndarray
    qd_leader: np.ndarray
    config: Config
    wall_time: float
    sensor_period: float
    joint_names: tuple[str, ...] = ()
    #: the URDF's effort limit per joint ``(m,)`` (N m; inf where the URDF gives none); an excess is an
    #: :class:`~noisesel.errors.EffortWarning` at the end of the run
    effort_limit: np.ndarray = field(default_factory=lambda: np.array([]))
    #: the sliding variable s (eq. 20), ``(T, n, m)``; ``None`` when the run did not record it
    s: Optional[np.ndarray] = None
    #: the share of each sender's listeners that give its joint the weight 0, ``(T, n, m)``; ``None`` when the
    #: run did not record it
    isolated: Optional[np.ndarray] = None
    #: the weight receiver i gives sender j, averaged over the joints, where i hears j (NaN elsewhere),
    #: ``(T, n, n)``; ``None`` when the run did not record it (more than 16 agents)
    links: Optional[np.ndarray] = None
    #: the run's numerical warnings, one :class:`noisesel.sim.diagnostics.NumericalEvent` per agent and kind
    numerical_events: tuple = ()
    #: when the selection cut followers of a joint off from the leader, and when they were reached again
    #: (:class:`noisesel.model.graph.SelectionCut`, in time order)
    selection_cuts: tuple = ()
    #: the engine that ran it ("native" or "python"), and why it is not native
    engine: str = "python"
    engine_note: str = ""

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def tracking_error(self) -> np.ndarray:
        """``q_i − q_0``, shape ``(T, n, m)`` (rad)."""
        return self.q - self.q_leader[:, None, :]

    ARRAYS = ("t", "q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection", "isolated", "links", "R_true",
              "s", "q_leader", "qd_leader")

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.ARRAYS if getattr(self, k) is not None}


class Results(dict):
    """Results of every variant of a scenario: ``name -> SimulationResult``."""


def check_finite(q, v, tau, t, joints) -> None:
    """Raise a DivergenceError naming the first agent, joint and signal that is not finite at time ``t``."""
    for name, arr in (("position", q), ("velocity", v), ("torque", tau)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            a, j = bad[0]
            raise DivergenceError(f"the simulation diverged: agent {a + 1}, joint {j + 1} ({joints[j]}) {name} is "
                                  f"not finite at t = {t:.6g} s")
