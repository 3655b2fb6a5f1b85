"""What a component's ``build(ctx)`` returns, section by section: the runtime interfaces the follower drives.

These are :class:`typing.Protocol` s: a runtime class satisfies one by having the members, without deriving
from it.  :func:`noisesel.components.testing.check_component` checks a kind's runtime object against the
protocol of its section and runs one step of it.

Shapes: ``n`` agents in the scenario, ``r`` receivers served by the object (all agents in the simulator,
one in an FMU), ``m`` joints, ``p`` measured signals per agent (``m`` positions, or ``2m`` with velocities).
"""

from __future__ import annotations

from typing import Optional, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = ["EstimatorState", "Estimator", "SelectionPolicy", "Controller", "Leader", "RUNTIME"]


@runtime_checkable
class EstimatorState(Protocol):
    """An estimator's state for its ``r`` receivers; steps never modify a state, they return a new one."""

    #: (r, 2m) the filtered [q, q̇]
    mean: np.ndarray
    #: (r, m) the predicted joint acceleration over the last interval, and its variance
    qdd_hat: np.ndarray
    qdd_var: np.ndarray


@runtime_checkable
class Estimator(Protocol):
    """The ``[estimator]`` runtime: a filter of each receiver's measurements and its noise level.

    An estimator whose component declares ``message_signals()`` also has ``signal(state, name) -> (r, m)``.
    """

    #: measured signals per agent (m: positions only; 2m: positions and velocities)
    p: int

    def init(self, y0: np.ndarray, t0: float) -> EstimatorState:
        """The state from the first measurements ``y0 (r, p)`` at ``t0``."""

    def update(self, state: EstimatorState, y: np.ndarray, t: float) -> EstimatorState:
        """The posterior after the measurements ``y (r, p)`` at ``t``."""

    def predict(self, state: EstimatorState, tau: np.ndarray, h: Optional[float]) -> EstimatorState:
        """The prior one sensor period ``h`` on, under the torques ``tau (r, m)``."""

    def noise_level(self, state: EstimatorState) -> np.ndarray:
        """ω, the published noise level ``(r, m)``: positive and finite."""


@runtime_checkable
class SelectionPolicy(Protocol):
    """The ``[selection]`` runtime: the weights Ω a receiver gives each sender's joints.

    ``weights`` may also declare, by keyword, any of the optional inputs of
    :data:`noisesel.components.selection.OPTIONAL_INPUTS`; it receives exactly the ones it declares.
    """

    #: how often the weights are recomputed (s), or ``None``: every sensor period
    period: Optional[float]

    def weights(self, noise_level: np.ndarray, adjacency: np.ndarray, receivers: Sequence[int]) -> np.ndarray:
        """``(r, n, m)`` non-negative weights from every sender's noise level ``(n, m)`` and A ``(n, n)``."""


@runtime_checkable
class Controller(Protocol):
    """The ``[controller]`` runtime: the receivers' torques from a :class:`~noisesel.components.control.ControlInputs`."""

    def torque(self, inp) -> tuple[np.ndarray, dict]:
        """``(tau (r, m), diagnostics)``; the diagnostics dict may be empty (``"s"``: the sliding variable)."""


@runtime_checkable
class Leader(Protocol):
    """The ``[leader]`` runtime: the reference ``(q0, q̇0, q̈0)``, each ``(m,)`` at a time ``t`` or
    ``(K, m)`` for an array ``t`` of shape ``(K, 1)``."""

    def __call__(self, t): ...


#: the protocol of each pluggable section
RUNTIME = {"estimator": Estimator, "selection": SelectionPolicy, "controller": Controller, "leader": Leader}
