"""Baseline estimators of the measurement noise R, behind the same estimator interface.

Each is the paper's estimator, kind ``inverse-wishart-window`` (the CD-UKF,
and V̂ from the correction samples of eq. (13) over the window when
``process_noise.estimate``), with another estimate of R.  So a comparison
isolates how R is estimated.  The transmitted noise level ω is R̂ of the
positions, as for the inverse-Wishart kinds.

- ``fixed``: R̂ = R₀, constant (the UKF with a known, fixed R);
- ``oracle``: R̂(t) = the true R of the noise schedule (no real follower can do this);
- ``sage-husa``: R̂_k = (1 − d_k) R̂_{k−1} + d_k (ν_k² − diag(H P⁻ Hᵀ)),
  d_k = (1 − b)/(1 − b^{k+1}) (Sage & Husa 1969), with the guard below;
- ``variational-bayes``: the adaptive filter of Särkkä & Nummenmaa (2009) for
  a diagonal R, each channel an inverse-gamma IG(α, β), forgotten by ρ per
  sample, with a few fixed-point iterations per update.

The equations and the tests against known answers are in docs/theory.md.
None has a native twin: these kinds run in the Python engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np
from pydantic import PositiveInt

from noisesel.components.base import BuildContext, CheckContext, param, shape_problem
from noisesel.components.estimator import (
    EstimatorState,
    FollowerEstimator,
    ScalarOrList,
    WindowedInverseWishartConfig,
    _channels,
)
from noisesel.errors import Problem

__all__ = ["FixedNoise", "SageHusa", "VariationalBayes", "VBState", "FixedNoiseConfig", "OracleNoiseConfig",
           "SageHusaConfig", "VariationalBayesConfig", "BASELINE_ESTIMATORS"]


# ---------------------------------------------------------------- noise estimators (init / step / estimate)
class FixedNoise:
    """R̂ = R₀ for ever; the state is R̂ itself, ``(n, d)``."""

    def __init__(self, R0: np.ndarray) -> None:
        self.R0 = np.asarray(R0, dtype=float)

    def init(self, n: int, d: int) -> np.ndarray:
        return np.array(np.broadcast_to(self.R0, (n, d)), dtype=float)

    def step(self, state: np.ndarray, sample: np.ndarray, bias: Optional[np.ndarray] = None) -> np.ndarray:
        return state

    def estimate(self, state: np.ndarray) -> np.ndarray:
        return state


@dataclass(frozen=True)
class SHState:
    k: int             #: samples absorbed
    R: np.ndarray      #: (n, d) R̂


class SageHusa:
    """Sage–Husa's fading-memory estimate of a diagonal R from the innovations.

    With the innovation ν and the predicted measurement covariance without
    noise, diag(H P⁻ Hᵀ) (``bias``), each sample is ν² − diag(H P⁻ Hᵀ), an
    unbiased sample of R, weighed by d_k = (1 − b)/(1 − b^{k+1}) (d_0 = 1,
    d_k → 1 − b: a memory of about 1/(1 − b) samples).

    The guard: that sample is negative whenever the filter's P⁻ exceeds
    what the innovation shows, and the recursion then loses positive
    definiteness (the well-known failure of Sage–Husa).  Where the update
    would take R̂ below ``floor``, the biased sample ν² is used instead
    (an over-estimate, never a negative variance), and R̂ ≥ floor always.
    """

    def __init__(self, R0: np.ndarray, fading: float, floor: float) -> None:
        self.R0, self.b, self.floor = np.asarray(R0, dtype=float), float(fading), float(floor)

    def init(self, n: int, d: int) -> SHState:
        return SHState(0, np.array(np.broadcast_to(self.R0, (n, d)), dtype=float))

    def step(self, state: SHState, sample: np.ndarray, bias: Optional[np.ndarray] = None) -> SHState:
        d = (1.0 - self.b) / (1.0 - self.b ** (state.k + 1))
        s2 = np.asarray(sample, dtype=float) ** 2
        unbiased = (1.0 - d) * state.R + d * (s2 - (0.0 if bias is None else bias))
        guarded = np.where(unbiased > self.floor, unbiased, (1.0 - d) * state.R + d * s2)
        return SHState(state.k + 1, np.maximum(guarded, self.floor))

    def estimate(self, state: SHState) -> np.ndarray:
        return state.R


@dataclass(frozen=True)
class VBState:
    alpha: np.ndarray  #: (n, d) shape of each channel's inverse-gamma posterior
    beta: np.ndarray   #: (n, d) its scale


class VariationalBayes:
    """The inverse-gamma posteriors IG(α, β) of a diagonal R (Särkkä & Nummenmaa 2009).

    Prediction (before each update): α⁻ = ρ α, β⁻ = ρ β.  Update:
    α = α⁻ + 1/2 and, iterated with the filter's update under R̂ = β/α,
    β = β⁻ + ½ (y − H m⁺)² + ½ diag(H P⁺ Hᵀ).  The estimate is β/α.
    The prior is α₀ = 1, β₀ = R₀; in steady state α → 1/(2(1 − ρ)), so that
    ρ = 0.99 remembers about 100 samples, like the window N = 100.
    """

    def __init__(self, R0: np.ndarray, rho: float, iterations: int, floor: float) -> None:
        self.R0, self.rho, self.iterations, self.floor = np.asarray(R0, float), float(rho), int(iterations), floor

    def init(self, n: int, d: int) -> VBState:
        return VBState(np.ones((n, d)), np.array(np.broadcast_to(self.R0, (n, d)), dtype=float))

    def estimate(self, state: VBState) -> np.ndarray:
        return np.maximum(state.beta / state.alpha, self.floor)


# ---------------------------------------------------------------- runtime estimators that need more than a sample
class VBFollowerEstimator(FollowerEstimator):
    """The CD-UKF whose measurement update is the variational-Bayes fixed point of (m⁺, P⁺) and R̂."""

    def update(self, state: EstimatorState, y: np.ndarray, t: float) -> EstimatorState:
        vb: VariationalBayes = self.noise_R
        p = self.ukf.p
        alpha = vb.rho * state.noise_R.alpha + 0.5
        beta_pred = vb.rho * state.noise_R.beta
        R = np.maximum(beta_pred / (alpha - 0.5), vb.floor)   # β⁻/α⁻: the first iterate
        beta = beta_pred
        for _ in range(vb.iterations):
            upd = self.ukf.update(state.mean, state.cov, y, R, t=t, agents=self.agents)
            resid = y - upd.mean[:, :p]
            hph = np.diagonal(self.ukf.covariance(upd.cov)[:, :p, :p], axis1=1, axis2=2)  # diag(H P⁺ Hᵀ)
            beta = beta_pred + 0.5 * resid**2 + 0.5 * hph
            R = np.maximum(beta / alpha, vb.floor)
        nV, V = self._process_noise(state, upd)
        return EstimatorState(t, upd.mean, upd.cov, state.qdd_hat, state.qdd_var, R, V, VBState(alpha, beta), nV,
                              self._detect(state, upd))


class OracleFollowerEstimator(FollowerEstimator):
    """The CD-UKF updated with the true R(t) of the schedule; ω = R(t) too."""

    schedule: tuple[np.ndarray, np.ndarray] = (np.zeros(1), np.zeros((1, 0, 0)))

    def _true_R(self, t: float) -> np.ndarray:
        times, var = self.schedule
        rows = [a - 1 for a in self.agents] if self.agents is not None else slice(None)
        return var[int(np.searchsorted(times, t, side="right") - 1)][rows][:, : self.ukf.p]

    def update(self, state: EstimatorState, y: np.ndarray, t: float) -> EstimatorState:
        R = self._true_R(t)
        upd = self.ukf.update(state.mean, state.cov, y, R, t=t, agents=self.agents)
        nV, V = self._process_noise(state, upd)
        return EstimatorState(t, upd.mean, upd.cov, state.qdd_hat, state.qdd_var, R, V, R, nV,
                              self._detect(state, upd))


# ---------------------------------------------------------------- components
class _Baseline(WindowedInverseWishartConfig):
    """Everything as ``inverse-wishart-window`` (the filter, V̂ over the window, the prior R̂₀) but how R is
    estimated."""

    def native_spec(self, ctx: BuildContext) -> None:
        return None  # the baselines run in the Python engine


class FixedNoiseConfig(_Baseline):
    """Baseline: the CD-UKF with a constant R̂ (unset: each agent's true R in the first noise phase)."""

    kind: Literal["fixed"] = "fixed"
    R: Optional[ScalarOrList] = param(
        None, description="the constant R̂ of the measured channels, a scalar or one value per channel; unset: "
        "each agent's variance in the first noise phase", unit="rad2")

    def check(self, ctx: CheckContext) -> list[Problem]:
        problems = super().check(ctx)
        if self.R is not None:
            pdim = 2 * ctx.m if self.ukf.measure == "full" else ctx.m
            bad = shape_problem("R", self.R, [(), (pdim,)], "R")
            if bad:
                problems.append(bad)
            elif np.any(np.asarray(self.R, dtype=float) <= 0) or not np.all(np.isfinite(self.R)):
                problems.append(Problem("R", "variances must be positive and finite"))
        return problems

    def _noise_R(self, p: int, nominal_noise, common: dict) -> FixedNoise:
        return FixedNoise(_channels(self.R, p, "R") if self.R is not None else self.initial_R(p, nominal_noise))


class OracleNoiseConfig(_Baseline):
    """Baseline: the CD-UKF updated with the true R(t) of the noise schedule, which it also transmits as ω."""

    kind: Literal["oracle"] = "oracle"

    def _noise_R(self, p: int, nominal_noise, common: dict) -> FixedNoise:
        return FixedNoise(self.initial_R(p, nominal_noise))

    def _runtime(self) -> type:
        return OracleFollowerEstimator

    def build(self, ctx: BuildContext) -> OracleFollowerEstimator:
        if ctx.noise_schedule is None:
            raise ValueError("the oracle estimator needs the scenario's noise schedule (BuildContext.noise_schedule)")
        est = super().build(ctx)
        est.schedule = ctx.noise_schedule
        return est

    def initial_R(self, p: int, nominal_noise=None) -> np.ndarray:
        return np.maximum(np.asarray(nominal_noise, dtype=float)[:, :p], self.floor)


class SageHusaConfig(_Baseline):
    """Baseline: Sage–Husa's fading-memory estimate of R from the innovations, with a positivity guard."""

    kind: Literal["sage-husa"] = "sage-husa"
    fading: float = param(0.99, gt=0.0, lt=1.0, description="b, the fading factor: a memory of about 1/(1 − b) "
                          "samples", unit="1", fmu="scalar")

    def _noise_R(self, p: int, nominal_noise, common: dict) -> SageHusa:
        return SageHusa(self.initial_R(p, nominal_noise), self.fading, self.floor)


class VariationalBayesConfig(_Baseline):
    """Baseline: the variational-Bayes adaptive filter (Särkkä & Nummenmaa 2009) on the CD-UKF's update."""

    kind: Literal["variational-bayes"] = "variational-bayes"
    rho: float = param(0.99, gt=0.0, le=1.0, description="ρ, the forgetting of the inverse-gamma parameters per "
                       "sample (1: no forgetting; 0.99 remembers about 100 samples)", unit="1", fmu="scalar")
    iterations: PositiveInt = param(3, description="fixed-point iterations of the update per measurement", unit="1")

    def _noise_R(self, p: int, nominal_noise, common: dict) -> VariationalBayes:
        return VariationalBayes(self.initial_R(p, nominal_noise), self.rho, self.iterations, self.floor)

    def _runtime(self) -> type:
        return VBFollowerEstimator


BASELINE_ESTIMATORS = (FixedNoiseConfig, OracleNoiseConfig, SageHusaConfig, VariationalBayesConfig)
