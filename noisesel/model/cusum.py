"""A two-sided CUSUM on the innovation squares: is a channel's measurement noise above a level?

Each follower tests its own position channels.  With the innovation ν of a channel (eq. 14) and ``c = diag(H P⁻
Hᵀ)``, the part of ν's variance that is not noise, ν is N(0, c + R) for the true R.  The test weighs two
simple hypotheses straddling the reference level ``r`` (rad²),

    H₀: R = r / γ        against        H₁: R = r γ        (γ > 1, the ``ratio``),

by the log-likelihood ratio of one sample, with ``s₀ = c + r/γ`` and ``s₁ = c + r γ``,

    ℓ = ½ ln(s₀ / s₁) + ½ ν² (1/s₀ − 1/s₁).

Its mean ``½ ln(s₀/s₁) + ½ (c + R)(1/s₀ − 1/s₁)`` is negative below and positive above the level

    R* = ln(s₁/s₀) / (1/s₀ − 1/s₁) − c,

the logarithmic mean of s₀ and s₁ less c.  For c ≪ r that is ``r · 2 ln γ / (γ − 1/γ)``: 2.7 % below r
at γ = 1.5, 7.6 % below at γ = 2 (:func:`cusum_indifference`).  Page's recursion accumulates
the evidence one way at a time:

- while the channel is **in use**, ``g⁺ ← max(0, g⁺ + ℓ)``; when ``g⁺ > h`` the alarm is raised and ``g⁺`` is
  reset;
- while it is **out of use**, ``g⁻ ← max(0, g⁻ − ℓ)``; when ``g⁻ > h`` the alarm is cleared and ``g⁻`` is reset.

So the detector has hysteresis of its own: it leaves a state only on evidence ``h`` (nats) against it.  For R
beyond the level, Wald's approximation gives the delay in samples, ``h / E[ℓ]`` plus an overshoot of about one
sample's ℓ (:func:`cusum_delay_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CusumState", "cusum_init", "cusum_step", "cusum_drift", "cusum_indifference", "cusum_delay_steps"]


@dataclass(frozen=True)
class CusumState:
    """Per agent and channel ``(n, d)``: the evidence for H₁ while in use (``up``), for H₀ while out (``down``),
    and the alarm (1.0: the noise is judged above the level, 0.0: below)."""

    up: np.ndarray
    down: np.ndarray
    alarm: np.ndarray


def cusum_init(n: int, d: int) -> CusumState:
    """No evidence and no alarm, for ``n`` agents and ``d`` channels."""
    return CusumState(np.zeros((n, d)), np.zeros((n, d)), np.zeros((n, d)))


def _variances(hph: np.ndarray, level: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    c = np.maximum(np.asarray(hph, dtype=float), 0.0)
    return c + level / ratio, c + level * ratio


def cusum_step(state: CusumState, innovation: np.ndarray, hph: np.ndarray, level: np.ndarray, ratio: float,
               threshold: float) -> CusumState:
    """One sample per channel: ``innovation, hph (n, d)``, ``level (d,)`` in rad²; a new state."""
    s0, s1 = _variances(hph, level, ratio)
    llr = 0.5 * np.log(s0 / s1) + 0.5 * np.asarray(innovation, dtype=float) ** 2 * (1.0 / s0 - 1.0 / s1)
    out = state.alarm > 0.5
    up = np.where(out, 0.0, np.maximum(0.0, state.up + llr))
    down = np.where(out, np.maximum(0.0, state.down - llr), 0.0)
    raise_ = ~out & (up > threshold)
    clear = out & (down > threshold)
    alarm = np.where(raise_, 1.0, np.where(clear, 0.0, state.alarm))
    return CusumState(np.where(raise_, 0.0, up), np.where(clear, 0.0, down), alarm)


def cusum_drift(R: float, level: float, ratio: float, hph: float = 0.0) -> float:
    """E[ℓ] per sample when the true variance is ``R`` (nats)."""
    s0, s1 = _variances(np.asarray(hph), np.asarray(level), ratio)
    return float(0.5 * np.log(s0 / s1) + 0.5 * (hph + R) * (1.0 / s0 - 1.0 / s1))


def cusum_indifference(level: float, ratio: float, hph: float = 0.0) -> float:
    """R*, the true variance at which ℓ has mean zero (rad²)."""
    s0, s1 = _variances(np.asarray(hph), np.asarray(level), ratio)
    return float(np.log(s1 / s0) / (1.0 / s0 - 1.0 / s1) - hph)


def cusum_delay_steps(R: float, level: float, ratio: float, threshold: float, hph: float = 0.0) -> float:
    """Wald's approximation of the samples to an alarm once the true variance is ``R`` > R*: the threshold over the
    drift, plus one sample for the overshoot.  ``inf`` where the drift is not positive."""
    mu = cusum_drift(R, level, ratio, hph)
    return threshold / mu + 1.0 if mu > 0 else float("inf")
