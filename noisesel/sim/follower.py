"""One follower's complete controller: estimator, selection policy and control law.

:class:`FollowerController` is the *single* implementation that both the
in-process simulator and the FMU call.  It serves a batch of receiving
agents (all ``n`` in the simulator, one in an FMU), and its steps are
pure in the sense of convention 2: they take a :class:`FollowerState` and
return a new one.

At every sensor instant ``t_k`` the order is

1. ``observe``: the filter update with the measurement ``y_k`` (and the
   noise estimates), giving the posterior at ``t_k``;
2. ``message``: what the agent transmits at ``t_k`` (q, q̇, q̈̂, ω);
3. ``act``: with the messages of its neighbours at ``t_k`` and the leader's
   reference, refresh the selection if due, compute ``τ_k`` and propagate
   the filter to ``t_{k+1}`` with ``τ_k`` held.

Messages are exchanged between 2 and 3 without delay (Assumption 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Literal, Optional, Sequence

import numpy as np

from noisesel.components.base import BuildContext
from noisesel.components.control import ControlInputs
from noisesel.components.estimator import EstimatorState
from noisesel.config.build import build_context, follower_model
from noisesel.config.schema import Config
from noisesel.signals import MESSAGE, message_signals

__all__ = ["Message", "MESSAGE_FIELDS", "FollowerState", "FollowerController", "build_follower"]

Signal = Literal["estimate", "measurement"]


@dataclass(slots=True)
class Message:
    """What each agent transmits to its neighbours (named signals, convention 5).

    q (rad), qd (rad/s), qdd_hat (rad/s²), noise_level (ω, rad²): arrays of
    shape ``(k, m)`` for ``k`` agents; ``extra``: the estimator's own signals
    (:meth:`noisesel.components.base.Component.message_signals`), by name, same shape.
    The names come from :mod:`noisesel.signals`.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd_hat: np.ndarray
    noise_level: np.ndarray
    extra: dict = field(default_factory=dict)

    @classmethod
    def zeros(cls, n: int, m: int, extra: Sequence[str] = ()) -> "Message":
        return cls(*(np.zeros((n, m)) for _ in MESSAGE_FIELDS), extra={name: np.zeros((n, m)) for name in extra})

    def names(self) -> tuple[str, ...]:
        """Every signal of this message, the paper's four first."""
        return MESSAGE_FIELDS + tuple(self.extra)

    def get(self, name: str) -> np.ndarray:
        return getattr(self, name) if name in MESSAGE_FIELDS else self.extra[name]

    def copy(self) -> "Message":
        """A copy that later changes of this message's arrays do not reach."""
        return Message(*(np.array(getattr(self, f)) for f in MESSAGE_FIELDS),
                       extra={k: np.array(v) for k, v in self.extra.items()})

    def assign(self, rows, other: "Message") -> None:
        """Write ``other``'s signals into rows ``rows`` of this (inbox) message, in place."""
        for name in self.names():
            self.get(name)[rows] = other.get(name)


#: the paper's four signals of a :class:`Message`, in order (:data:`noisesel.signals.MESSAGE`)
MESSAGE_FIELDS = tuple(s.name for s in MESSAGE)


@dataclass(frozen=True)
class FollowerState:
    """Evolving quantities of a :class:`FollowerController`.

    est : the estimator state (filter moments, noise posteriors)
    omega : (r, n, m) the selection weights Ω_ij currently held
    k : sensor steps taken (the index of the current instant)
    tau : (r, m) the torque applied since the last instant (N m)
    y : (r, p) the last measurement
    diagnostics : (r, m) arrays from the last control step (e, ed, s, bae)
    memory : what the selection policy remembers of the messages heard (a policy with ``remember``), or None
    """

    est: EstimatorState
    omega: np.ndarray
    k: int
    tau: np.ndarray
    y: np.ndarray
    diagnostics: dict
    memory: object = None


class FollowerController:
    """Estimator + selection + control for the receivers of ``ctx``.

    Parameters
    ----------
    estimator : runtime estimator (``FollowerEstimator`` or a plugin with the same methods)
    selection : runtime selection policy
    controller : runtime controller
    ctx : the build context (robot, n, sensor period, receivers)
    transmit : send the filter ``estimate`` of q, q̇, the raw ``measurement``, or ``measured-position``
        (the measured q with the filter's q̇)
    self_signal : which q, q̇ the agent uses for itself in (18)-(21)
    extra_signals : names of the estimator's own message signals; the runtime
        estimator provides each as ``signal(state, name) -> (r, m)``
    """

    def __init__(self, estimator, selection, controller, ctx: BuildContext, *,
                 transmit: str = "estimate", self_signal: Signal = "estimate",
                 extra_signals: Sequence[str] = ()) -> None:
        self.estimator = estimator
        self.selection = selection
        self.controller = controller
        self.ctx = ctx
        self.transmit = transmit
        self.self_signal = self_signal
        self.extra_signals = tuple(extra_signals)
        h = ctx.sensor_period
        period = getattr(selection, "period", None)
        self.selection_every = 1 if period is None else max(1, int(round(period / h)))
        from noisesel.components.selection import policy_inputs

        self._selection_inputs = policy_inputs(selection)
        self._remembers = "memory" in self._selection_inputs

    @property
    def receivers(self) -> tuple[int, ...]:
        return self.ctx.receivers

    def start(self, y0: np.ndarray, t0: float = 0.0) -> FollowerState:
        """The state at the first measurement ``y0 (r, p)``."""
        r, n, m = len(self.receivers), self.ctx.n, self.ctx.m
        est = self.estimator.init(np.asarray(y0, dtype=float), t0)
        memory = self.selection.start_memory(n, r, m) if self._remembers else None
        return FollowerState(est, np.ones((r, n, m)), 0, np.zeros((r, m)), np.array(y0, dtype=float), {}, memory)

    def observe(self, state: FollowerState, y: np.ndarray, t: float) -> FollowerState:
        """Measurement update at ``t`` with ``y (r, p)`` (step 1)."""
        y = np.array(y, dtype=float)
        est = self.estimator.update(state.est, y, t)
        return FollowerState(est, state.omega, state.k + 1, state.tau, y, state.diagnostics, state.memory)

    def _own(self, state: FollowerState, signal: Signal) -> tuple[np.ndarray, np.ndarray]:
        """Own q and q̇ (contiguous copies, shape (r, m))."""
        m = self.ctx.m
        src = state.y if signal == "measurement" else state.est.mean
        return np.ascontiguousarray(src[:, :m]), np.ascontiguousarray(src[:, m : 2 * m])

    def message(self, state: FollowerState) -> Message:
        """What the receivers transmit at the current instant (step 2), shape ``(r, m)`` each."""
        if self.transmit == "measured-position":  # the encoder's q, the filter's q̇
            q, qd = self._own(state, "measurement")[0], self._own(state, "estimate")[1]
        else:
            q, qd = self._own(state, self.transmit)
        extra = {name: np.array(self.estimator.signal(state.est, name), dtype=float) for name in self.extra_signals}
        return Message(q, qd, state.est.qdd_hat.copy(), self.estimator.noise_level(state.est).copy(), extra)

    def act(self, state: FollowerState, inbox: Message, adjacency: np.ndarray, b: np.ndarray,
            leader: tuple[np.ndarray, np.ndarray, np.ndarray], t: float) -> tuple[FollowerState, np.ndarray]:
        """Selection, control law and filter prediction (step 3).

        Parameters
        ----------
        inbox : every sender's message, ``(n, m)`` arrays (rows of non-neighbours are ignored)
        adjacency : (r, n) the receivers' rows of A at ``t``
        b : (r,) the receivers' leader links
        leader : q0, q̇0, q̈0 at ``t``, each ``(m,)``

        Returns
        -------
        the new state (filter propagated to ``t + h``) and ``tau (r, m)`` (N m)
        """
        omega, memory = state.omega, state.memory
        q, qd = self._own(state, self.self_signal)
        if self._remembers:                      # every step, whether the selection is refreshed or not
            memory = self.selection.remember(memory, inbox, self.message(state))
        if state.k % self.selection_every == 0:
            offered = {"t": t, "previous": state.omega, "positions": inbox.q, "own": q,
                       "own_noise_level": self.estimator.noise_level(state.est), "signals": inbox.extra,
                       "memory": memory}
            extra = {k: offered[k] for k in self._selection_inputs}
            omega = np.array(self.selection.weights(inbox.noise_level, adjacency, self.receivers, **extra),
                             dtype=float)
        q0, qd0, qdd0 = leader
        inp = ControlInputs(q=q, qd=qd, qdd_var=state.est.qdd_var, nbr_q=inbox.q, nbr_qd=inbox.qd,
                            nbr_qdd=inbox.qdd_hat, weights=adjacency[:, :, None] * omega,
                            adjacency=adjacency, b=b, q0=q0, qd0=qd0, qdd0=qdd0)
        tau, diag = self.controller.torque(inp)
        est = self.estimator.predict(state.est, tau, self.ctx.sensor_period)
        return FollowerState(est, omega, state.k, tau, state.y, diag, memory), tau


def build_follower(cfg: Config, robot, receivers: Optional[Iterable[int]] = None):
    """The :class:`FollowerController` of a config for the given receivers (default: all).

    ``robot`` is the plants' model; the follower's filter and controller use :func:`~noisesel.config.build.follower_model` of it.
    """
    ctx = build_context(cfg, follower_model(cfg, robot), receivers)
    extra = tuple(s.name for s in message_signals(cfg)[len(MESSAGE):])
    return FollowerController(cfg.estimator.build(ctx), cfg.selection.build(ctx), cfg.controller.build(ctx), ctx,
                              transmit=cfg.simulation.transmit, self_signal=cfg.simulation.self_signal,
                              extra_signals=extra)
