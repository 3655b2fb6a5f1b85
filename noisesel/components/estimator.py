"""Each follower's estimator: the CD-UKF driven by online noise estimation.

The component (a frozen config) builds a :class:`FollowerEstimator`, the
runtime object, for ``n`` agents at once.  The evolving quantities live in
an :class:`EstimatorState`.  The three steps are

* ``init(y0, t0)``: the posterior at the first measurement;
* ``update(state, y, t)``: the discrete update with the current R̂, then one
  noise sample each for R (innovation, eq. 14) and V (correction, eq. 13);
* ``predict(state, tau, h)``: the moment ODEs (8)-(9) over one interval.

``R̂`` and ``V̂`` feed back into the filter, as section 3.2 prescribes.

Units: the process-noise ``V`` is a spectral density (state² per second):
``dP/dt = … + V``.  The correction sample of eq. (13) is a one-interval
quantity, so its variance estimates ``V h``; ``V̂`` is that estimate over ``h``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional, Sequence, Union

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat, PositiveInt, field_validator

from noisesel.components.base import (
    BuildContext,
    CheckContext,
    Component,
    NoisePosterior,
    Section,
    finite_nonnegative,
    param,
    shape_problem,
)
from noisesel.errors import Problem
from noisesel.model.cusum import CusumState, cusum_init, cusum_step
from noisesel.model.noise import InverseWishart, IWState
from noisesel.model.ukf import CDUKF

__all__ = [
    "UKFSettings",
    "ProcessNoise",
    "CusumSettings",
    "InverseWishartConfig",
    "WindowedInverseWishartConfig",
    "ForgettingInverseWishartConfig",
    "BUILTIN_ESTIMATORS",
    "EstimatorState",
    "FollowerEstimator",
]

ScalarOrList = Union[float, list[float]]

#: Diag(Φ₀) when ``prior_scale`` is unset and no scenario is known (``build_for`` without
#: ``nominal_noise``): an initial estimate of 0.01 per channel, the paper's Omni noise level
FALLBACK_PRIOR_SCALE = 0.03


# ---------------------------------------------------------------- config
class UKFSettings(Section):
    """Settings of the CD-UKF (section 3.1)."""

    kappa: float = param(0.0, description="ϰ of eq. (5)", unit="1", fmu="scalar", allow_inf_nan=False)
    mu: PositiveFloat = param(1e-3, description="μ of eq. (5)", unit="1", fmu="scalar", allow_inf_nan=False)
    varsigma: float = param(2.0, description="ς of eq. (5)", unit="1", fmu="scalar", allow_inf_nan=False)
    integrator: Literal["euler", "heun", "rk4"] = param(
        "rk4", description="explicit Runge-Kutta scheme for the moment ODEs (8)-(9)")
    substeps: PositiveInt = param(1, le=10_000, description="integrator steps per sensor interval", unit="1")
    measure: Literal["full", "position"] = param(
        "full", description="'full': Y = X + r (eq. 4); 'position': only q is measured")
    initial_velocity_variance: PositiveFloat = param(
        1.0, description="P0 of the unmeasured velocities when measure = 'position'", unit="rad2/s2")
    shared_q: bool = param(
        True, description="compute the accelerations of the sigma points that share the mean's q with one "
        "M⁻¹(q) and an RNEA each instead of an ABA each (exact; rounds differently; docs/theory.md)")
    form: Literal["covariance", "square-root"] = param(
        "covariance", description="propagate P itself (eq. 9), or its lower factor S (P = S Sᵀ): the kinematics "
        "and V stepped exactly, Särkkä's square-root rate for the acceleration, an orthogonal update; P = S Sᵀ "
        "cannot become indefinite, and no repair is needed.  Second order in the step whatever the integrator "
        "(its splitting; pair it with heun; docs/theory.md)")


class ProcessNoise(Section):
    """The process noise V of eq. (3)."""

    density: ScalarOrList = param(
        1e-6, description="diagonal spectral density of V: a scalar, or one value per state channel "
        "[q..., qd...] (rad²/s for positions, rad²/s³ for velocities); with estimate = true, the prior guess",
        unit="state2/s")
    estimate: bool = param(False, description="estimate V online from the correction samples of eq. (13) "
                           "(off by default: see docs/theory.md for why)")

    @field_validator("density")
    @classmethod
    def _check_density(cls, v):
        return finite_nonnegative(v, "process_noise.density")


class CusumSettings(Section):
    """A two-sided CUSUM on each position channel's innovation squares (:mod:`noisesel.model.cusum`), whose alarm
    every message carries (the signal noise_alarm) for ``selection.kind = "cusum"``."""

    level: ScalarOrList = param(0.2, description="r, the noise level tested: H₀ R = r/γ against H₁ R = r γ; a "
                                "scalar or one value per joint (ξ of the paper's rule)", unit="rad2")
    ratio: float = param(1.5, gt=1.0, le=100.0, description="γ: the hypotheses lie a factor γ below and above r",
                         unit="1", allow_inf_nan=False)
    threshold: PositiveFloat = param(8.0, le=1e6, description="h, the evidence (log-likelihood ratio) that "
                                     "raises or clears the alarm", unit="1", allow_inf_nan=False)

    @field_validator("level")
    @classmethod
    def _check_level(cls, v):
        finite_nonnegative(v, "cusum.level")
        if np.any(np.atleast_1d(v) <= 0):
            raise ValueError("cusum.level must be positive")
        return v


class _InverseWishartBase(Component):
    """Shared fields of the inverse-Wishart estimator kinds (section 3.2)."""

    p: PositiveFloat = param(1.0, description="the constant p of the mode, eq. (15)", unit="1", fmu="scalar",
                             allow_inf_nan=False)
    prior_shape: NonNegativeFloat = param(1.0, description="ε₀, the prior shape of eq. (11)", unit="1",
                                          fmu="scalar", allow_inf_nan=False)
    prior_scale: Optional[ScalarOrList] = param(
        None, description="Diag(Φ₀), the prior scale of eq. (12), for the measured channels: a scalar or "
        "one value per channel (rad² for positions, (rad/s)² for velocities); the initial estimate is "
        "Φ₀/(ε₀ + 1 + p).  Default: placed so that the initial estimate is each agent's variance in the "
        "first noise phase (velocities × noise.velocity_factor)", unit="rad2")
    bias_correction: bool = param(
        False, description="subtract diag(H P⁻ Hᵀ) from the innovation samples (Sage–Husa style)")
    floor: PositiveFloat = param(1e-12, description="smallest variance an estimate may take", unit="rad2",
                                 allow_inf_nan=False)
    ukf: UKFSettings = param(default_factory=UKFSettings, description="the CD-UKF (section 3.1)")
    process_noise: ProcessNoise = param(default_factory=ProcessNoise, description="V of eq. (3)")
    publish_position_variance: bool = param(
        False, description="add the filter's position variance diag(P_qq) after the update to every message "
        "(the signal q_var), for the information-weighted selection; a message with it runs on the Python "
        "engine")
    cusum: Optional[CusumSettings] = param(
        None, description="a CUSUM test of each position channel's noise against a level, whose alarm every "
        "message carries (the signal noise_alarm), for selection.kind = \"cusum\"; a message with it runs on the "
        "Python engine")

    def message_signals(self) -> tuple:
        from noisesel.signals import Signal

        out = (Signal("q_var", "rad2", "the filter's position variance after the update"),) \
            if self.publish_position_variance else ()
        if self.cusum is not None:
            out += (Signal("noise_alarm", "1", "1 while the sender's CUSUM judges its noise above the level"),)
        return out

    @field_validator("prior_scale")
    @classmethod
    def _check_prior_scale(cls, v):
        if v is None:
            return v
        finite_nonnegative(v, "prior_scale")
        if np.any(np.atleast_1d(v) <= 0):
            raise ValueError("prior_scale must be positive")
        return v

    def check(self, ctx: CheckContext) -> list[Problem]:
        """Vector lengths against the robot's DOF, and measured channels against the transmitted signals."""
        m = ctx.m
        pdim = 2 * m if self.ukf.measure == "full" else m
        scale = self.prior_scale if self.prior_scale is not None else 1.0
        problems = [p for p in (shape_problem("prior_scale", scale, [(), (pdim,)], "the prior scale"),
                                shape_problem("process_noise.density", self.process_noise.density, [(), (2 * m,)],
                                              "the process-noise density")) if p]
        if self.cusum is not None:
            problems += ctx.per_joint("cusum.level", self.cusum.level, "the CUSUM's level")
        L = 2 * m  # the filter's state [q, qd]
        spread = self.ukf.mu**2 * (L + self.ukf.kappa)  # L + λ of eq. (5)
        if L + self.ukf.kappa <= 0:
            problems.append(Problem("ukf.kappa", f"L + ϰ = {L + self.ukf.kappa:g} (L = {L}, the filter's state "
                                    "size) must be positive"))
        elif not (L + (spread - L) > 0):  # as the weights compute it, λ = μ²(L + ϰ) − L, in double precision
            problems.append(Problem("ukf.mu", f"μ²(L + ϰ) = {spread:.3g} (L = {L}, ϰ = {self.ukf.kappa:g}) leaves "
                                    "no spread for the sigma points in double precision; it must be positive "
                                    "and not below about 1e-14 L (e.g. μ = 1e-3, ϰ = 0)"))
        sim = ctx.simulation
        if self.ukf.measure == "position" and "measurement" in (sim.transmit, sim.self_signal):
            problems.append(Problem("ukf.measure", "raw velocity measurements do not exist when only positions "
                                    "are measured; set simulation.transmit and simulation.self_signal to "
                                    "'estimate'"))
        return problems

    def advice(self, ctx: CheckContext) -> list:
        """The initial estimate R̂₀ (and so P₀) against the first noise phase's R."""
        from noisesel.components.base import PRIOR_RISK_RATIO, Advice, value_range

        m = ctx.m
        form = [] if self.ukf.form == "covariance" else [Advice(
            "ukf.form", "square-root: it cannot repair a singular factor (a zero on the diagonal of S, e.g. from "
            f"a tiny ukf.initial_velocity_variance, now {self.ukf.initial_velocity_variance:g}, with no process "
            "noise), where the covariance form floors an eigenvalue; try form = \"covariance\"")]
        if ctx.noise_R is None:
            return form
        R0 = ctx.noise_R[0]                                   # (n, m) first phase, positions
        pdim = 2 * m if self.ukf.measure == "full" else m
        if self.prior_scale is None:
            return form + [Advice("prior_scale", f"unset: R̂₀ and P₀ start at the first noise phase's R "
                                  f"({value_range(R0, 'rad²')})")]
        est0 = self.prior_scale_for(pdim)[:m] / (self.prior_shape + 1.0 + self.p)   # (m,) R̂₀ of the positions
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = est0[None, :] / R0
        ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
        if ratio.size == 0:
            return form
        worst = float(ratio.max() if ratio.max() >= 1 / ratio.min() else ratio.min())
        risky = max(worst, 1 / worst) >= PRIOR_RISK_RATIO * (1 - 1e-9)
        factor = f"{worst:.3g}×" if worst >= 1 else f"1/{1 / worst:.3g} of"
        return form + [Advice("prior_scale", f"{self.prior_scale} gives R̂₀ = P₀ = {value_range(est0, 'rad²')}, {factor} "
                       f"the first noise phase's R ({value_range(R0, 'rad²')})"
                       + ("; leave prior_scale unset to start at R: a prior far above the sensors' noise inflates "
                          "the filter's acceleration spread, which B^ae adds to κ" if risky else ""), risky=risky)]

    def native_spec(self, ctx: BuildContext) -> dict:
        """The filter and the inverse-Wishart estimators as the compiled core runs them: the
        ``estimator.*`` keys of its ``EngineConfig`` (``noisesel/native/config.hpp``).

        The core derives what follows from these (the weights of eqs. 5-6, Φ₀ when ``prior_scale``
        is unset, V's prior), as :meth:`build_for` does here.
        """
        from noisesel.model.integrators import tableau

        m, L = ctx.m, 2 * ctx.m
        p = 2 * m if self.ukf.measure == "full" else m
        n = len(ctx.receivers)
        nominal = None if ctx.nominal_noise is None else ctx.nominal_noise[list(ctx.receivers)][:, :p]
        if self.prior_scale is not None or nominal is None:
            prior, nominal_R = np.broadcast_to(self.prior_scale_for(p), (n, p)), np.zeros((0,))
        else:
            prior, nominal_R = np.zeros((0,)), nominal
        a, b = tableau(self.ukf.integrator).dense()
        return {"estimator.ukf.kappa": self.ukf.kappa, "estimator.ukf.mu": self.ukf.mu,
                "estimator.ukf.varsigma": self.ukf.varsigma, "estimator.ukf.form": self.ukf.form,
                "estimator.ukf.measure": self.ukf.measure, "estimator.ukf.shared_q": self.ukf.shared_q,
                "estimator.ukf.a": a, "estimator.ukf.b": b, "estimator.ukf.substeps": self.ukf.substeps,
                "estimator.ukf.initial_velocity_variance": self.ukf.initial_velocity_variance,
                "estimator.process_noise.density": _channels(self.process_noise.density, L, "process_noise.density"),
                "estimator.process_noise.estimate": self.process_noise.estimate,
                "estimator.kind": self.kind, "estimator.p": self.p, "estimator.prior_shape": self.prior_shape,
                "estimator.floor": self.floor, "estimator.window": int(getattr(self, "window", 1)),
                "estimator.forgetting": float(getattr(self, "forgetting", 0.99)),
                "estimator.bias_correction": self.bias_correction, "estimator.prior_scale": prior,
                "estimator.nominal_R": nominal_R}

    # memory of the kind: overridden by subclasses
    def _memory(self) -> dict:
        return {"memory": "cumulative"}

    def build(self, ctx: BuildContext) -> "FollowerEstimator":
        """The runtime estimator for the receivers of ``ctx``."""
        nominal = None if ctx.nominal_noise is None else ctx.nominal_noise[list(ctx.receivers)]
        return self.build_for(ctx.robot.forward_dynamics, ctx.m, ctx.sensor_period, agents=ctx.agents,
                              nominal_noise=nominal, robot=ctx.robot if self.ukf.shared_q else None)

    def prior_scale_for(self, p: int, nominal_noise: np.ndarray | None = None) -> np.ndarray:
        """Diag(Φ₀) for ``p`` measured channels: ``(p,)``, or ``(r, p)`` when derived per agent.

        With ``prior_scale`` unset, Φ₀ = (ε₀ + 1 + p) R₀, so that the mode (15), R̂,
        and with it the initial covariance P₀ = R̂, start at each agent's noise
        ``nominal_noise (r, 2m)`` (floored at ``floor``).  A prior far above the
        real noise inflates the filter's predicted acceleration spread, which the
        controller's B^ae adds to κ; on arms with light wrists that runs away
        (docs/robots.md).
        """
        if self.prior_scale is not None:
            return _channels(self.prior_scale, p, "prior_scale")
        if nominal_noise is None:
            return np.full(p, FALLBACK_PRIOR_SCALE)
        nominal = np.asarray(nominal_noise, dtype=float)[:, :p]
        return np.maximum(nominal, self.floor) * (self.prior_shape + 1.0 + self.p)

    def build_for(self, dynamics, m: int, sensor_period: float, agents: Sequence[int] | None = None,
                  nominal_noise: np.ndarray | None = None, robot=None) -> "FollowerEstimator":
        """The runtime estimator for any batched acceleration model with ``m`` joints.

        ``nominal_noise (r, 2m)``: the receivers' noise variances of ``[q, q̇]`` in the
        first noise phase, from which an unset ``prior_scale`` is derived
        (:meth:`prior_scale_for`).
        """
        ukf = CDUKF(dynamics, m, kappa=self.ukf.kappa, mu=self.ukf.mu, varsigma=self.ukf.varsigma,
                    measure=self.ukf.measure, integrator=self.ukf.integrator, substeps=self.ukf.substeps,
                    robot=robot, form=self.ukf.form)
        common = dict(p=self.p, prior_shape=self.prior_shape, floor=self.floor, **self._memory())
        noise_R = self._noise_R(ukf.p, nominal_noise, common)
        V0 = _channels(self.process_noise.density, ukf.L, "process_noise.density")
        noise_V = None
        if self.process_noise.estimate:
            # prior mode = V0 h, so that V̂ starts at V0
            scale_V = np.maximum(V0 * sensor_period, self.floor) * (self.prior_shape + 1.0 + self.p)
            noise_V = InverseWishart(prior_scale=scale_V, **common)
        detector = None
        if self.cusum is not None:
            detector = (_channels(self.cusum.level, m, "cusum.level"), self.cusum.ratio, self.cusum.threshold)
        return self._runtime()(ukf, noise_R, noise_V, V0, sensor_period,
                               initial_velocity_variance=self.ukf.initial_velocity_variance, agents=agents,
                               cusum=detector)

    def initial_R(self, p: int, nominal_noise: np.ndarray | None = None) -> np.ndarray:
        """R̂₀, the mode (15) of the prior: ``(p,)`` or ``(r, p)``."""
        return np.maximum(self.prior_scale_for(p, nominal_noise) / (self.prior_shape + 1.0 + self.p), self.floor)

    # how R is estimated, and the runtime class: overridden by the baseline estimators (noisesel.components.baselines)
    def _noise_R(self, p: int, nominal_noise, common: dict):
        return InverseWishart(prior_scale=self.prior_scale_for(p, nominal_noise),
                              bias_correction=self.bias_correction, **common)

    def _runtime(self) -> type:
        return FollowerEstimator


def _channels(v: ScalarOrList, d: int, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return np.full(d, float(a))
    if a.shape != (d,):
        raise ValueError(f"{what} needs 1 or {d} values, got {a.size}")
    return a.copy()


class InverseWishartConfig(_InverseWishartBase):
    """The paper's recursion (11)-(12) as printed: every sample counts forever."""

    kind: Literal["inverse-wishart"] = "inverse-wishart"


class WindowedInverseWishartConfig(_InverseWishartBase):
    """Eqs. (11)-(12) over a sliding window of the last ``window`` samples."""

    kind: Literal["inverse-wishart-window"] = "inverse-wishart-window"
    window: PositiveInt = param(100, le=1_000_000, description="N, the number of samples remembered", unit="1",
                                fmu="scalar")

    def _memory(self) -> dict:
        return {"memory": "window", "window": self.window}

    def noise_posterior(self) -> NoisePosterior:
        """ε = ε₀ + N once the window is full, after N samples."""
        return NoisePosterior(self.prior_shape + self.window, 1.0 + self.p, self.window)


class ForgettingInverseWishartConfig(_InverseWishartBase):
    """Eqs. (11)-(12) with exponential forgetting λ: memory ≈ 1/(1−λ) samples."""

    kind: Literal["inverse-wishart-forgetting"] = "inverse-wishart-forgetting"
    forgetting: float = param(0.99, gt=0.0, lt=1.0, description="λ, the discount per sample", unit="1",
                              fmu="scalar")

    def _memory(self) -> dict:
        return {"memory": "forgetting", "forgetting": self.forgetting}

    def noise_posterior(self) -> NoisePosterior:
        """ε → 1/(1 − λ) (ε ← λε + 1), within 1 % of it after log(0.01)/log(λ) samples."""
        lam = self.forgetting
        return NoisePosterior(1.0 / (1.0 - lam), 1.0 + self.p, int(np.ceil(np.log(0.01) / np.log(lam))))


BUILTIN_ESTIMATORS = (InverseWishartConfig, WindowedInverseWishartConfig, ForgettingInverseWishartConfig)


# ---------------------------------------------------------------- runtime
@dataclass(frozen=True)
class EstimatorState:
    """Evolving estimator quantities for ``n`` agents.

    mean (n, L), cov (n, L, L): filter moments (posterior after ``update``,
    prior after ``predict``); in the square-root form ``cov`` is the lower
    factor S of P = S Sᵀ (``CDUKF.covariance`` gives P).  qdd_hat, qdd_var (n, m): predicted acceleration
    and its variance over the last interval.  R (n, p): R̂ used by the next
    update.  V (n, L): V̂ density used by the next prediction.

    Steps never modify a state they are given; they return a new one.
    """

    t: float
    mean: np.ndarray
    cov: np.ndarray
    qdd_hat: np.ndarray
    qdd_var: np.ndarray
    R: np.ndarray
    V: np.ndarray
    noise_R: IWState
    noise_V: IWState | None
    cusum: CusumState | None = None


class FollowerEstimator:
    """CD-UKF + online inverse-Wishart noise estimation for ``n`` followers.

    Parameters
    ----------
    ukf : the filter
    noise_R : estimator of the measurement noise (p channels)
    noise_V : estimator of the process noise (L channels), or None to keep V fixed
    V0 : (L,) process-noise density used when not estimated, and V̂'s prior
    sensor_period : h (s)
    initial_velocity_variance : P0 of unmeasured velocities
    agents : 1-based agent numbers, for messages
    cusum : ``(level (m,), ratio, threshold)`` of a CUSUM on the position channels' innovations, or None
    """

    def __init__(self, ukf: CDUKF, noise_R: InverseWishart, noise_V: InverseWishart | None,
                 V0: np.ndarray, sensor_period: float, *, initial_velocity_variance: float = 1.0,
                 agents: Sequence[int] | None = None,
                 cusum: tuple[np.ndarray, float, float] | None = None) -> None:
        self.ukf = ukf
        self.cusum = cusum
        self.noise_R = noise_R
        self.noise_V = noise_V
        self.V0 = np.asarray(V0, dtype=float)
        self.h = float(sensor_period)
        self.initial_velocity_variance = float(initial_velocity_variance)
        self.agents = tuple(agents) if agents is not None else None

    @property
    def m(self) -> int:
        """Joints per agent."""
        return self.ukf.m

    @property
    def p(self) -> int:
        """Measured channels per agent (2m, or m when only positions are measured)."""
        return self.ukf.p

    def init(self, y0: np.ndarray, t0: float = 0.0) -> EstimatorState:
        """The posterior at the first measurement ``y0 (n, p)``.

        The mean is the measurement (unmeasured velocities start at 0); the
        covariance is the prior R̂ on measured channels.
        """
        n = y0.shape[0]
        L, p, m = self.ukf.L, self.ukf.p, self.ukf.m
        nR = self.noise_R.init(n, p)
        R = self.noise_R.estimate(nR)
        mean = np.zeros((n, L))
        mean[:, :p] = y0
        var = np.full((n, L), self.initial_velocity_variance)
        var[:, :p] = R
        cov = self.ukf.initial(var)
        nV = self.noise_V.init(n, L) if self.noise_V is not None else None
        V = self.noise_V.estimate(nV) / self.h if nV is not None else np.broadcast_to(self.V0, (n, L)).copy()
        detector = cusum_init(n, m) if self.cusum is not None else None
        return EstimatorState(t0, mean, cov, np.zeros((n, m)), np.zeros((n, m)), R, V, nR, nV, detector)

    def update(self, state: EstimatorState, y: np.ndarray, t: float) -> EstimatorState:
        """Measurement update at ``t`` with ``y (n, p)``, then the noise estimates (a new state)."""
        upd = self.ukf.update(state.mean, state.cov, y, state.R, t=t, agents=self.agents)
        nR = self.noise_R.step(state.noise_R, upd.innovation, upd.hph)      # eq. (14)
        R = self.noise_R.estimate(nR)
        nV, V = self._process_noise(state, upd)
        return EstimatorState(t, upd.mean, upd.cov, state.qdd_hat, state.qdd_var, R, V, nR, nV,
                              self._detect(state, upd))

    def _detect(self, state: EstimatorState, upd) -> CusumState | None:
        """The CUSUM after the innovations of ``upd`` (positions only), or None without one."""
        if self.cusum is None:
            return None
        level, ratio, threshold = self.cusum
        m = self.m
        return cusum_step(state.cusum, upd.innovation[:, :m], upd.hph[:, :m], level, ratio, threshold)

    def _process_noise(self, state: EstimatorState, upd) -> tuple:
        """V̂ after an update: eq. (13)'s correction sample absorbed, over h (a density); unchanged when fixed."""
        if self.noise_V is None:
            return state.noise_V, state.V
        # eq. (13): X+ - F(X+ prev) = K * innovation.  No bias correction here: the
        # Sage-Husa correction of this sample (subtract P- - P+ - V h) diverged in our
        # trials on the Omni (docs/theory.md), so bias_correction applies to R only.
        nV = self.noise_V.step(state.noise_V, upd.correction)
        return nV, self.noise_V.estimate(nV) / self.h

    def predict(self, state: EstimatorState, tau: np.ndarray, h: float | None = None) -> EstimatorState:
        """Propagate over one interval with ``tau (n, m)`` held (eqs. 8-9)."""
        h = self.h if h is None else h
        pred = self.ukf.predict(state.mean, state.cov, tau, state.V, h, t=state.t, agents=self.agents)
        return EstimatorState(state.t + h, pred.mean, pred.cov, pred.qdd_hat, pred.qdd_var,
                              state.R, state.V, state.noise_R, state.noise_V, state.cusum)

    def noise_level(self, state: EstimatorState) -> np.ndarray:
        """ω of eq. (15) for the joint positions, ``(n, m)``: what is transmitted."""
        return state.R[:, : self.m]

    def signal(self, state: EstimatorState, name: str) -> np.ndarray:
        """An extra message signal, ``(n, m)``: ``q_var``, the diagonal of P_qq (the filter's position variance), or
        ``noise_alarm``, the CUSUM's alarm (1.0 or 0.0)."""
        if name == "noise_alarm" and state.cusum is not None:
            return state.cusum.alarm.copy()
        if name != "q_var":
            raise KeyError(f"the inverse-Wishart estimators publish no signal {name!r}")
        P = self.ukf.covariance(state.cov)
        m = self.m
        return np.ascontiguousarray(P[:, np.arange(m), np.arange(m)])
