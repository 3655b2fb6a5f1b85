"""The receiver-side consistency test of a neighbour's messages (``selection.kind = "consistency"``).

A receiver does not take a sender's word for its noise.  From sender j's message at step k − 1 it predicts
j's next position with the constant-acceleration model the message itself describes,

    q̂_j(k) = q_j(k−1) + h q̇_j(k−1) + (h²/2) q̈̂_j(k−1),     ν_j(k) = q_j(k) − q̂_j(k),

and keeps the sum of the last W squared innovations, ``S_j = Σ ν_j²``, per joint.  The receiver computes the
same sum on the messages it sends itself, ``S_i`` (as it sends them: before any delay on the way, and not
what a faulty channel may make of them): that is the variance it estimates itself, and the sender's ω is
not used.  If both streams were white Gaussian innovations of equal variance, ``S_j / S_i`` would follow
Fisher's F(W, W).  Sender j's joint is *consistent* when

    low · S_i  ≤  S_j  ≤  high · S_i,
    high = ratio · F⁻¹(1 − α; W, W),   low = quiet · F⁻¹(α; W, W).

The upper test catches a sender whose messages jump more than the receiver's own (outliers, a lie that
does not follow its own velocity); the lower one catches a sender whose messages are far smoother than any
sensor can make them (a stuck sensor, a lie computed from the truth).  Neither can see a constant bias or
a slow drift: a stream shifted by b has the same increments.

The sums are kept for every sender of the network as heard (the innovations depend only on what arrived,
so every receiver's sums are the same) and for each receiver's own messages, each in a ring of the last W
squares and a running total updated as ``(total − oldest) + newest``.  The compiled core's twin is ``law.hpp`` ``Consistency``; both update the
same numbers in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Innovations", "ConsistencyMemory", "start_memory", "remember", "bounds", "consistent"]


@dataclass(frozen=True)
class Innovations:
    """The windowed squared innovations of ``k`` message streams.

    last : (3, k, m) the previous message's q, q̇, q̈̂
    ring : (W, k, m) the last W squared innovations (slot ``count % W`` is the next to be replaced)
    total : (k, m) their sum
    """

    last: np.ndarray
    ring: np.ndarray
    total: np.ndarray

    @classmethod
    def zeros(cls, window: int, k: int, m: int) -> "Innovations":
        return cls(np.zeros((3, k, m)), np.zeros((window, k, m)), np.zeros((k, m)))

    def push(self, count: int, h: float, q, qd, qdd) -> "Innovations":
        """After the messages ``q, qd, qdd (k, m)``, the ``count``-th (0: the first, which has no innovation)."""
        last = np.stack([q, qd, qdd]).astype(float)
        if count == 0:
            return Innovations(last, self.ring, self.total)
        pred = self.last[0] + h * self.last[1] + (0.5 * h * h) * self.last[2]
        nu = np.asarray(q, dtype=float) - pred
        sq = nu * nu
        slot = (count - 1) % self.ring.shape[0]
        ring = self.ring.copy()
        total = (self.total - ring[slot]) + sq
        ring[slot] = sq
        return Innovations(last, ring, total)


@dataclass(frozen=True)
class ConsistencyMemory:
    """What the test remembers: every sender's heard stream, each receiver's own, and how many innovations
    each holds (``count``, −1 before the first message)."""

    heard: Innovations
    own: Innovations
    count: int


def start_memory(window: int, n: int, r: int, m: int) -> ConsistencyMemory:
    """The memory of ``r`` receivers in a network of ``n`` before any message."""
    return ConsistencyMemory(Innovations.zeros(window, n, m), Innovations.zeros(window, r, m), -1)


def remember(mem: ConsistencyMemory, h: float, heard, own) -> ConsistencyMemory:
    """The memory after this step's messages: ``heard`` and ``own``, each ``(q, qd, qdd)`` of shape ``(n, m)``
    and ``(r, m)`` (a new memory; ``mem`` is not changed)."""
    k = mem.count + 1
    return ConsistencyMemory(mem.heard.push(k, h, *heard), mem.own.push(k, h, *own), k)


def bounds(window: int, alpha: float, ratio: float, quiet: float) -> tuple[float, float]:
    """``(high, low)``: the test's bounds on ``S_j / S_i`` (see the module's docstring)."""
    from scipy.stats import f

    return float(ratio * f.ppf(1.0 - alpha, window, window)), float(quiet * f.ppf(alpha, window, window))


def consistent(mem: ConsistencyMemory, high: float, low: float) -> np.ndarray:
    """``(r, n, m)``: 1 where receiver r finds sender j's joint consistent, else 0.

    Until the window is full every sender passes.
    """
    (r, m), n = mem.own.total.shape, mem.heard.total.shape[0]
    if mem.count < mem.heard.ring.shape[0]:
        return np.ones((r, n, m))
    own = mem.own.total[:, None, :]                                   # (r, 1, m)
    tot = mem.heard.total[None, :, :]                                 # (1, n, m)
    return ((tot <= high * own) & (tot >= low * own)).astype(float)
