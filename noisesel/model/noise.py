"""Online noise-covariance estimation with an inverse-Wishart posterior (section 3.2).

One :class:`InverseWishart` runtime object implements eqs. (11), (12) and
(15), for a batch of agents and channels at once.  Three ways of
remembering samples give the three estimator kinds:

* ``cumulative``: the paper's recursion as printed: every sample counts
  forever (ε grows without bound).
* ``window``: only the last ``N`` samples count (plus the prior).
* ``forgetting``: each old sample is discounted by λ per step, an effective
  memory of 1/(1−λ) samples.

Only ``Diag(Φ)`` enters the point estimate (15), so the state holds the
diagonal of Φ: the estimates are exactly the paper's, at a fraction of the
cost.

With ``bias_correction`` the estimate subtracts, with the same memory, the
part of each sample's expected square that is not noise.  For innovations
(14) that is ``diag(H P⁻ Hᵀ)``, since ``E[ν νᵀ] = H P⁻ Hᵀ + R``.  This is the
Sage–Husa idea.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from noisesel.model import kernels

__all__ = ["IWState", "InverseWishart", "Memory"]

Memory = Literal["cumulative", "window", "forgetting"]


@dataclass(frozen=True)
class IWState:
    """Evolving posterior of :class:`InverseWishart` for ``n`` agents, ``d`` channels.

    Attributes
    ----------
    shape : (n,) ε, eq. (11)
    scale : (n, d) Diag(Φ), eq. (12)
    bias : (n, d) the remembered sum of sample biases (bias correction)
    ring, ring_bias : (N, n, d) the last N samples (window memory only)
    head : next ring slot to overwrite
    filled : samples currently in the ring
    count : samples seen in total
    """

    shape: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    ring: np.ndarray | None = None
    ring_bias: np.ndarray | None = None
    head: int = 0
    filled: int = 0
    count: int = 0

    def copy(self) -> "IWState":
        """A deep copy: new arrays with the same values."""
        return IWState(self.shape.copy(), self.scale.copy(), self.bias.copy(),
                       None if self.ring is None else self.ring.copy(),
                       None if self.ring_bias is None else self.ring_bias.copy(),
                       self.head, self.filled, self.count)


class InverseWishart:
    """Inverse-Wishart noise estimator, eqs. (11), (12), (15).

    Parameters
    ----------
    prior_shape : ε₀ ≥ 0
    prior_scale : Diag(Φ₀), shape ``(d,)`` or ``(n, d)``; the initial
        estimate is Φ₀ / (ε₀ + 1 + p)
    p : the positive constant of eq. (15)
    memory : ``"cumulative"``, ``"window"`` or ``"forgetting"``
    window : N, for ``memory="window"``
    forgetting : λ ∈ (0, 1), for ``memory="forgetting"``
    bias_correction : subtract the expected non-noise part of each sample
    floor : smallest variance the estimate may take (keeps R̂, V̂ positive)
    """

    def __init__(self, *, prior_shape: float, prior_scale: np.ndarray, p: float = 1.0,
                 memory: Memory = "cumulative", window: int | None = None,
                 forgetting: float | None = None, bias_correction: bool = False,
                 floor: float = 1e-12) -> None:
        if memory == "window" and (window is None or window < 1):
            raise ValueError("window memory needs window >= 1")
        if memory == "forgetting" and (forgetting is None or not 0.0 < forgetting < 1.0):
            raise ValueError("forgetting memory needs 0 < forgetting < 1")
        self.prior_shape = float(prior_shape)
        self.prior_scale = np.asarray(prior_scale, dtype=float)
        self.p = float(p)
        self.memory = memory
        self.window = int(window) if window is not None else None
        self.forgetting = float(forgetting) if forgetting is not None else None
        self.bias_correction = bool(bias_correction)
        self.floor = float(floor)
        self._memory_code = {"cumulative": 0, "window": 1, "forgetting": 2}[memory]
        self._no_ring = np.zeros((1, 1, 1))
        self._cache: dict = {}

    def init(self, n: int, d: int) -> IWState:
        """The prior for ``n`` agents and ``d`` channels."""
        scale = np.array(np.broadcast_to(self.prior_scale, (n, d)), dtype=float)
        ring = ring_bias = None
        if self.memory == "window":
            ring, ring_bias = np.zeros((self.window, n, d)), np.zeros((self.window, n, d))
        return IWState(np.full(n, self.prior_shape), scale, np.zeros((n, d)), ring, ring_bias)

    def step(self, state: IWState, sample: np.ndarray, bias: np.ndarray | None = None) -> IWState:
        """Absorb one noise sample per agent: eqs. (11)-(12), diagonal part.

        The arithmetic runs in :func:`noisesel.model.kernels.iw_step`.

        The kernel works in place, so it is given a copy: ``state`` itself is
        never changed, and an earlier state stays valid (FMU rollback, replays).

        Parameters
        ----------
        state : the posterior before the sample (not modified)
        sample : (n, d) ΔS of eq. (13) or (14)
        bias : (n, d) expected non-noise part of ``sample²`` (bias correction)

        Returns
        -------
        the posterior after the sample (a new :class:`IWState`)
        """
        n, d = state.scale.shape
        b = self._zeros(n, d) if bias is None else np.ascontiguousarray(bias, dtype=float)
        new = state.copy()
        ring = new.ring if new.ring is not None else self._no_ring
        ring_bias = new.ring_bias if new.ring_bias is not None else self._no_ring
        head, filled = kernels.iw_step(
            self._memory_code, self.forgetting or 0.0, new.shape, new.scale, new.bias, ring, ring_bias,
            new.head, new.filled, np.ascontiguousarray(sample, dtype=float), b, self._prior(n, d))
        return IWState(new.shape, new.scale, new.bias, new.ring, new.ring_bias, head, filled, state.count + 1)

    def _zeros(self, n: int, d: int) -> np.ndarray:
        z = self._cache.get(("z", n, d))
        if z is None:
            z = self._cache[("z", n, d)] = np.zeros((n, d))
        return z

    def _prior(self, n: int, d: int) -> np.ndarray:
        p = self._cache.get(("p", n, d))
        if p is None:
            p = self._cache[("p", n, d)] = np.array(np.broadcast_to(self.prior_scale, (n, d)), dtype=float)
        return p

    def estimate(self, state: IWState) -> np.ndarray:
        """The mode of the posterior, eq. (15): ``Diag(Φ) / (ε + 1 + p)``, shape ``(n, d)``."""
        num = state.scale - state.bias if self.bias_correction else state.scale
        out = np.empty(num.shape)  # C order: a broadcast ufunc may otherwise choose another layout
        np.divide(num, (state.shape + 1.0 + self.p)[:, None], out=out)
        return np.maximum(out, self.floor, out=out)


# ---------------------------------------------------------------- the window's statistics (docs/theory.md)
def window_exceed_probability(level: float, r: float, *, window: int, prior_shape: float, p: float,
                              prior_scale: float) -> float:
    """P(ω > level) for the window estimator once its N samples all have variance ``r``.

    ``ω (ε₀ + N + 1 + p) − Φ₀`` is then ``r`` times a χ² variable with N degrees of freedom (samples taken
    as independent), so the probability is ``chi2.sf((level (ε₀ + N + 1 + p) − Φ₀) / r, N)``.
    """
    from scipy.stats import chi2

    return float(chi2.sf((level * (prior_shape + window + 1.0 + p) - prior_scale) / r, window))


def window_crossing_steps(level: float, r_old: float, r_new: float, *, window: int, prior_shape: float,
                          p: float, prior_scale: float) -> float:
    """The samples after a change of variance from ``r_old`` to ``r_new`` at which the window's mean ω reaches
    ``level``: ``(level (ε₀ + N + 1 + p) − Φ₀ − N r_old) / (r_new − r_old)``.

    A predictor of the median detection delay (docs/theory.md).  0 when ω starts above the level, ``inf`` when
    a full window of ``r_new`` stays below it.
    """
    k = (level * (prior_shape + window + 1.0 + p) - prior_scale - window * r_old) / (r_new - r_old)
    if k < 0:
        return 0.0
    return float(k) if k <= window else float("inf")
