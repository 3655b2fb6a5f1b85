"""Neighbour-selection policies (section 3.2, eqs. 16-17).

The contract, shared by built-in and plugin policies: a policy is built from
its config and gives, for a batch of receivers, the weight each receiver
puts on each sender's joint signal:

    weights(noise_level, adjacency, receivers) -> Ω  of shape (r, n, m)

``noise_level (n, m)`` is every sender's transmitted ω (positions),
``adjacency (r, n)`` the receivers' rows of the current A, ``receivers`` the
0-based indices of the receiving agents.  The controller multiplies Ω by
``a_ij``, so a policy need not zero non-neighbours.  ``period`` (s) says how
often the selection is refreshed (``None``: at every sensor step); between
refreshes the last Ω is held.

A policy that needs more declares keyword-only parameters of ``weights``, and
receives exactly those (:data:`OPTIONAL_INPUTS`):

- ``t``: the time (s), e.g. to look up the topology phase in the build
  context's graph;
- ``previous``: the weights held until now, ``(r, n, m)`` (ones at the start),
  for a policy with memory such as hysteresis;
- ``positions``: every sender's transmitted q, ``(n, m)``;
- ``own``: the receivers' own q (as they use it in the law), ``(r, m)``;
- ``own_noise_level``: the receivers' own current ω, ``(r, m)``.  Read it
  rather than the receivers' rows of ``noise_level``: with a communication
  delay (``simulation.message_delay``) the inbox holds every sender's message
  as it arrives, the receiver's own included;
- ``signals``: the estimator's extra message signals, ``{name: (n, m)}`` for
  every sender (e.g. ``q_var`` with ``estimator.publish_position_variance``);
- ``memory``: what the policy remembers of the messages it has heard.  A policy that declares it also
  has ``start_memory(n, r, m)`` and ``remember(memory, inbox, sent) -> memory``, which the follower calls at
  every sensor step (a selection refresh or not) with the whole inbox and the receivers' own messages as
  they sent them (each a :class:`~noisesel.sim.follower.Message`); the memory travels in the follower's
  state, so an FMU saves and restores it.

The weights each receiver computes must follow from what it receives, so that
a follower exported alone as an FMU selects as it does in the simulator.
"""

from __future__ import annotations

from typing import Literal, Optional, Union

import numpy as np
from pydantic import PositiveFloat, field_validator

from noisesel.components.base import BuildContext, CheckContext, Component, param, value_range
from noisesel.components.protocols import SelectionPolicy
from noisesel.errors import Problem

__all__ = ["SelectionPolicy", "OPTIONAL_INPUTS", "policy_inputs", "NoiseThresholdConfig", "AllNeighborsConfig",
           "ConnectivityPreservingConfig", "OracleSelectionConfig", "InverseVarianceConfig",
           "NormalisedInverseVarianceConfig", "HuberConfig", "PosteriorThresholdConfig", "posterior_levels",
           "InformationWeightedConfig", "CusumConfig", "WMSRConfig", "wmsr_weights", "ConsistencyConfig",
           "ThresholdConsistencyConfig",
           "noise_threshold_weights", "connectivity_preserving_weights", "BUILTIN_SELECTION"]

#: the keyword-only inputs a policy's ``weights`` may declare
OPTIONAL_INPUTS = ("t", "previous", "positions", "own", "own_noise_level", "signals", "memory")


def policy_inputs(policy) -> frozenset[str]:
    """The optional inputs (:data:`OPTIONAL_INPUTS`) that ``policy.weights`` declares."""
    import inspect

    params = inspect.signature(policy.weights).parameters
    return frozenset(k for k in OPTIONAL_INPUTS if k in params)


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


def native_selection(kind: str, period: float, xi: np.ndarray, *, readmit=(), f: int = 0, window: int = 0,
                     high: float = 0.0, low: float = 0.0, c: float = 0.0) -> dict:
    """The compiled core's ``selection.*`` settings (``noisesel/native/config.hpp``), every one, in its order."""
    return {"selection.kind": kind, "selection.period": float(period), "selection.xi": np.asarray(xi, dtype=float),
            "selection.readmit": np.asarray(readmit, dtype=float), "selection.f": int(f),
            "selection.window": int(window), "selection.high": float(high), "selection.low": float(low),
            "selection.c": float(c)}


class _ThresholdPolicy:
    def __init__(self, xi: np.ndarray, period: float) -> None:
        self.xi = np.asarray(xi, dtype=float)
        self.period = float(period)

    def weights(self, noise_level, adjacency, receivers):
        om = noise_threshold_weights(noise_level, self.xi)
        return np.broadcast_to(om, (len(receivers),) + om.shape)


class _HysteresisPolicy(_ThresholdPolicy):
    """Eq. (16), except that a sender's joint once dropped stays dropped until ω < readmit (≤ ξ)."""

    def __init__(self, xi: np.ndarray, period: float, readmit: np.ndarray) -> None:
        super().__init__(xi, period)
        self.readmit = np.asarray(readmit, dtype=float)

    def weights(self, noise_level, adjacency, receivers, *, previous):
        om = np.broadcast_to(noise_threshold_weights(noise_level, self.xi), np.shape(previous))
        stay_out = (np.asarray(previous) == 0) & (noise_level >= self.readmit)[None]
        return np.where(stay_out, 0.0, om)


class _AllPolicy:
    period = None

    def weights(self, noise_level, adjacency, receivers):
        return np.ones((len(receivers),) + noise_level.shape)


def _period_problems(period: float, h: float, name: str = "") -> list[Problem]:
    """An update period must be a whole multiple of the sensor period h (the selection runs every k-th step)."""
    ratio = period / h
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        return [Problem("period", f"{name}{period} s must be a whole multiple of the sensor period {h} s")]
    return []


class _Threshold(Component):
    """What every policy with a threshold ξ and an update period T_ns shares."""

    xi: Union[float, list[float]] = param(0.2, description="ξ, the noise-level threshold per joint, in [0, 1)",
                                          unit="rad2", fmu="joint")
    period: PositiveFloat = param(0.1, description="T_ns, the time between selection updates; a multiple "
                                  "of the sensor period", unit="s", fmu="scalar", allow_inf_nan=False)

    @field_validator("xi")
    @classmethod
    def _xi_range(cls, v):
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a >= 1):
            raise ValueError("ξ must lie in [0, 1): the weight 1 − ω must stay positive below the threshold")
        return v

    def check(self, ctx: CheckContext) -> list[Problem]:
        """ξ has one value or one per joint; T_ns is a whole multiple of the sensor period."""
        return ctx.per_joint("xi", self.xi, "ξ") + _period_problems(self.period, ctx.sensor_period, "T_ns = ")

    def noise_threshold(self, m: int) -> np.ndarray:
        return np.array(np.broadcast_to(np.asarray(self.xi, dtype=float), (m,)))


class NoiseThresholdConfig(_Threshold):
    """The paper's policy: drop a neighbour's joint when its noise level exceeds ξ (optionally with hysteresis)."""

    kind: Literal["noise-threshold"] = "noise-threshold"
    readmit: Optional[Union[float, list[float]]] = param(
        None, description="hysteresis: a joint once dropped is readmitted only when its ω falls below this "
        "level (≤ ξ); unset: readmitted below ξ, as eq. (16)", unit="rad2")

    def check(self, ctx: CheckContext) -> list[Problem]:
        problems = super().check(ctx)
        if self.readmit is not None:
            problems += ctx.per_joint("readmit", self.readmit, "the readmission level")
            if not problems:
                r = np.broadcast_to(np.asarray(self.readmit, dtype=float), (ctx.m,))
                if not np.all(np.isfinite(r)) or np.any(r < 0) or np.any(r > self.noise_threshold(ctx.m)):
                    problems.append(Problem("readmit", f"must lie in [0, ξ] per joint; got {self.readmit} "
                                            f"with ξ = {self.xi}"))
        return problems

    def advice(self, ctx: CheckContext) -> list:
        """The Assumption 2 cuts the noise schedule predicts: in each noise phase a sender's joint whose
        true R exceeds ξ will be dropped (its noise level converges to R), and the followers that then have
        no path from the leader on that joint are named."""
        from noisesel.components.base import Advice

        cuts = predicted_cuts(ctx, self.noise_threshold(ctx.m))
        if not cuts:
            return []
        t, joints, agents, senders = cuts[0]
        names = ", ".join(str(ctx.robot.joint_names[k]) for k in joints[:3]) + (" ..." if len(joints) > 3 else "")
        more = f"; {len(cuts) - 1} more phase(s) cut as well" if len(cuts) > 1 else ""
        return [Advice("kind", f"the noise schedule puts follower(s) {senders} above ξ from t = {t:g} s: dropping "
                       f"them leaves follower(s) {agents} without a path from the leader on {len(joints)} joint(s) "
                       f"({names}), so those followers drift (Assumption 2 on the selected graph){more}; "
                       "kind = \"connectivity-preserving\" never drops such a link", risky=True)]

    def native_spec(self, ctx: BuildContext) -> Optional[dict]:
        readmit = () if self.readmit is None else self.readmit_levels(ctx.m)
        return native_selection(self.kind, self.period, self.noise_threshold(ctx.m), readmit=readmit)

    def readmit_levels(self, m: int) -> np.ndarray:
        return np.array(np.broadcast_to(np.asarray(self.readmit, dtype=float), (m,)))

    def build(self, ctx: BuildContext) -> _ThresholdPolicy:
        xi = self.noise_threshold(ctx.m)
        if self.readmit is None:
            return _ThresholdPolicy(xi, self.period)
        return _HysteresisPolicy(xi, self.period, self.readmit_levels(ctx.m))


def posterior_levels(xi: np.ndarray, alpha: float, post) -> tuple[np.ndarray, np.ndarray]:
    """The noise levels at which the posterior rule drops and readmits a sender's joint.

    A channel's posterior is inverse-gamma with shape a = ε/2 and scale b = Φ/2 = ω (ε + offset)/2
    (:class:`~noisesel.components.base.NoisePosterior`).  Since 1/R is then Gamma(a, rate b),
    ``P(R > ξ) = P(a, b/ξ)``, the regularised lower incomplete gamma function, so

        P(R > ξ) > 1 − α   ⇔   ω > ξ · 2 P⁻¹(a, 1 − α) / (ε + offset)   (the drop level)
        P(R < ξ) > 1 − α   ⇔   ω < ξ · 2 P⁻¹(a, α) / (ε + offset)       (the readmission level)

    Returns ``(drop (m,), readmit (m,))`` in rad².
    """
    from scipy.special import gammaincinv

    a, denom = 0.5 * post.shape, post.shape + post.offset
    return (np.asarray(xi, float) * 2.0 * gammaincinv(a, 1.0 - alpha) / denom,
            np.asarray(xi, float) * 2.0 * gammaincinv(a, alpha) / denom)


class PosteriorThresholdConfig(Component):
    """Drop a sender's joint when the posterior says its noise exceeds ξ with probability above 1 − α.

    The sender's noise level ω is the mode of an inverse-gamma posterior of R (eqs. 11-15), whose shape every
    receiver knows, since all followers run the same estimator.  A joint is dropped once
    ``P(R > ξ | window) > 1 − α`` and readmitted once ``P(R < ξ | window) > 1 − α``: in between it keeps its
    last state.  Both tests are thresholds on ω (:func:`posterior_levels`), so this is eq. (16) with hysteresis
    whose two levels come from α and the estimator's memory instead of being chosen by hand.  A joint in use
    has the weight 1 − ω of eq. (17).

    The levels assume a full memory (ε of :class:`~noisesel.components.base.NoisePosterior`): during the first
    N samples of a run the posterior is wider than they assume.
    """

    kind: Literal["posterior-threshold"] = "posterior-threshold"
    xi: Union[float, list[float]] = param(0.2, description="ξ, the noise level the posterior is tested against, "
                                          "per joint, in [0, 1)", unit="rad2")
    alpha: float = param(0.01, gt=0.0, lt=0.5, description="α: drop when P(R > ξ) > 1 − α, readmit when "
                         "P(R < ξ) > 1 − α", unit="1")
    period: PositiveFloat = param(0.1, description="T_ns, the time between selection updates; a multiple "
                                  "of the sensor period", unit="s", fmu="scalar", allow_inf_nan=False)

    _xi_range = field_validator("xi")(_Threshold._xi_range.__func__)

    def check(self, ctx: CheckContext) -> list[Problem]:
        """ξ per joint, T_ns a multiple of h, and an estimator whose ω is a posterior's mode."""
        problems = ctx.per_joint("xi", self.xi, "ξ") + _period_problems(self.period, ctx.sensor_period, "T_ns = ")
        if ctx.noise_posterior is None:
            problems.append(Problem("kind", "posterior-threshold needs an estimator whose noise level is the mode "
                                    "of a posterior with a fixed memory: estimator.kind = "
                                    "\"inverse-wishart-window\" or \"inverse-wishart-forgetting\""))
        elif not problems:
            drop, readmit = posterior_levels(self.noise_threshold(ctx.m), self.alpha, ctx.noise_posterior)
            if np.any(drop >= 1.0):
                problems.append(Problem("alpha", f"α = {self.alpha} with this estimator's memory puts the drop "
                                        f"level at {value_range(drop, 'rad²')}, at or above 1, where eq. (17)'s "
                                        "weight 1 − ω is no longer positive: lower ξ or raise α or the memory"))
        return problems

    def advice(self, ctx: CheckContext) -> list:
        """The two levels the rule works out to."""
        from noisesel.components.base import Advice

        if ctx.noise_posterior is None:
            return []
        drop, readmit = posterior_levels(self.noise_threshold(ctx.m), self.alpha, ctx.noise_posterior)
        return [Advice("alpha", f"α = {self.alpha}: a joint is dropped when ω > {value_range(drop, 'rad²')} and "
                       f"readmitted when ω < {value_range(readmit, 'rad²')} (ξ = {self.xi}, posterior shape "
                       f"ε = {ctx.noise_posterior.shape:g})")]

    def noise_threshold(self, m: int) -> np.ndarray:
        return np.array(np.broadcast_to(np.asarray(self.xi, dtype=float), (m,)))

    def levels(self, ctx) -> tuple[np.ndarray, np.ndarray]:
        if ctx.noise_posterior is None:
            raise ValueError("posterior-threshold selection needs the estimator's posterior "
                             "(BuildContext.noise_posterior)")
        return posterior_levels(self.noise_threshold(ctx.m), self.alpha, ctx.noise_posterior)

    def native_spec(self, ctx: BuildContext) -> dict:
        drop, readmit = self.levels(ctx)
        return native_selection("noise-threshold", self.period, drop, readmit=readmit)

    def build(self, ctx: BuildContext) -> _HysteresisPolicy:
        drop, readmit = self.levels(ctx)
        return _HysteresisPolicy(drop, self.period, readmit)


def predicted_cuts(ctx: CheckContext, xi: np.ndarray) -> list[tuple[float, list[int], list[int], list[int]]]:
    """Where eq. (16) will cut followers off from the leader, read from the schedule alone.

    In every noise phase (and the topology phase active at its start) a sender's joint whose true position
    variance exceeds ξ is assumed dropped by every receiver.  Returns one ``(t, joints, agents, senders)``
    per noise phase that leaves some follower unreached: 0-based joints, 1-based followers.
    """
    from noisesel.model.graph import unreached

    if ctx.graph is None or ctx.noise_times is None or ctx.noise_R is None:
        return []
    out = []
    for t, R in zip(ctx.noise_times, ctx.noise_R):
        dropped = R > xi[None, :]                                       # (n, m) per sender
        if not dropped.any():
            continue
        W = np.repeat((~dropped).astype(float)[None], ctx.n, axis=0)     # (i, j, k)
        cut = unreached(ctx.graph.at(float(t)), ctx.graph.b, W)          # (m, n)
        if cut.any():
            out.append((float(t), [int(k) for k in np.flatnonzero(cut.any(axis=1))],
                        [int(i) + 1 for i in np.flatnonzero(cut.any(axis=0))],
                        [int(j) + 1 for j in np.flatnonzero(dropped.any(axis=1))]))
    return out


def _all_reached(live: np.ndarray, b: np.ndarray) -> bool:
    """Every follower has a path from the leader in ``live (n, n)`` (i hears j where ``live[i, j]``)."""
    from noisesel.model.graph import unreached

    return not unreached(live.astype(float), b, np.ones(live.shape + (1,))).any()


def connectivity_preserving_weights(noise_level: np.ndarray, xi: np.ndarray, A: np.ndarray,
                                    b: np.ndarray) -> np.ndarray:
    """Eq. (16), except that no link is dropped whose loss would cut a follower off from the leader.

    Per joint k, the links from senders that (16) drops (weight 0: ω > ξ) are considered noisiest
    sender first (ties: the lower index), and each sender's links in the order of their receivers;
    a link is dropped when every follower is still reached from the leader without it, and is
    otherwise kept with the weight 1 − ξ_k that (16) gives just below the threshold.

    Returns ``(n, n, m)``: ``[i, j, k]`` the weight receiver i gives sender j's joint k.
    """
    n, m = noise_level.shape
    base = noise_threshold_weights(noise_level, xi)                   # (n, m) per sender
    W = np.repeat(base[None], n, axis=0)                              # (i, j, k)
    for k in range(m):
        live = A > 0
        dropped = np.flatnonzero(base[:, k] <= 0)
        for j in dropped[np.argsort(-noise_level[dropped, k], kind="stable")]:
            for i in np.flatnonzero(A[:, j] > 0):
                live[i, j] = False
                if not _all_reached(live, b):
                    live[i, j] = True
                    W[i, j, k] = 1.0 - xi[k]
    return W


class _ConnectivityPolicy(_ThresholdPolicy):
    def __init__(self, xi: np.ndarray, period: float, graph) -> None:
        super().__init__(xi, period)
        self.graph = graph

    def weights(self, noise_level, adjacency, receivers, *, t):
        W = connectivity_preserving_weights(np.asarray(noise_level, float), self.xi, self.graph.at(t), self.graph.b)
        return W[list(receivers)]


class ConnectivityPreservingConfig(_Threshold):
    """Eq. (16) that never cuts a follower off from the leader (Assumption 2 on the selected graph).

    The noisiest links above ξ are dropped first, and a link whose loss would
    break Assumption 2 on that joint is kept, with weight 1 − ξ.
    """

    kind: Literal["connectivity-preserving"] = "connectivity-preserving"

    def build(self, ctx: BuildContext) -> _ConnectivityPolicy:
        if ctx.graph is None:
            raise ValueError("connectivity-preserving selection needs the scenario's graph (BuildContext.graph)")
        return _ConnectivityPolicy(self.noise_threshold(ctx.m), self.period, ctx.graph)


class _OraclePolicy(_ThresholdPolicy):
    def __init__(self, xi: np.ndarray, period: float, schedule) -> None:
        super().__init__(xi, period)
        self.times, self.R = schedule

    def weights(self, noise_level, adjacency, receivers, *, t):
        R = self.R[int(np.searchsorted(self.times, t, side="right") - 1)][:, : self.xi.shape[0]]  # positions
        om = noise_threshold_weights(R, self.xi)
        return np.broadcast_to(om, (len(receivers),) + om.shape)


class OracleSelectionConfig(_Threshold):
    """Baseline: eq. (16) on the true R of the noise schedule instead of the estimate ω.

    The rule's effect can so be told from the estimator's errors; no real
    follower could do this.
    """

    kind: Literal["oracle"] = "oracle"

    def build(self, ctx: BuildContext) -> _OraclePolicy:
        if ctx.noise_schedule is None:
            raise ValueError("oracle selection needs the scenario's noise schedule (BuildContext.noise_schedule)")
        return _OraclePolicy(self.noise_threshold(ctx.m), self.period, ctx.noise_schedule)


class _InverseVariancePolicy(_ThresholdPolicy):
    def weights(self, noise_level, adjacency, receivers):
        om = self.xi / (self.xi + np.maximum(noise_level, 0.0))
        return np.broadcast_to(om, (len(receivers),) + om.shape)


class InverseVarianceConfig(_Threshold):
    """Baseline without a hard cut: the weight ξ / (ξ + ω).

    It is 1 for a perfect sensor, 1/2 at ω = ξ (where (16) halves it too) and
    proportional to 1/ω for ω ≫ ξ.
    """

    kind: Literal["inverse-variance"] = "inverse-variance"

    def build(self, ctx: BuildContext) -> _InverseVariancePolicy:
        return _InverseVariancePolicy(self.noise_threshold(ctx.m), self.period)


class _NormalisedInversePolicy:
    """Ω_ij,k = (1/ω_j,k) Σ_l a_il / Σ_l a_il (1/ω_l,k): weights proportional to 1/ω that keep each receiver's
    degree Σ_j a_ij Ω_ij,k at its all-neighbours value."""

    def __init__(self, period: float) -> None:
        self.period = float(period)

    def weights(self, noise_level, adjacency, receivers):
        inv = 1.0 / np.maximum(np.asarray(noise_level, dtype=float), _TINY_LEVEL)      # (n, m)
        a = np.asarray(adjacency, dtype=float)                                      # (r, n)
        total = a @ inv                                                             # (r, m): Σ_l a_il / ω_l
        degree = a.sum(axis=1)[:, None]                                             # (r, 1)
        scale = np.where(total > 0, degree / np.where(total > 0, total, 1.0), 0.0)
        return inv[None, :, :] * scale[:, None, :]                                  # (r, n, m)


#: the smallest noise level a weight 1/ω is taken of (rad²): a perfect sensor counts as this one
_TINY_LEVEL = 1e-12


class NormalisedInverseVarianceConfig(Component):
    """Baseline without a threshold: weights proportional to 1/ω, normalised per receiver and joint so
    that Σ_j a_ij Ω_ij keeps its all-neighbours value.

    The inverse-variance weighting of a fusion of the neighbours' positions.  Because the degree D of eq.
    (18) does not change, neither does the law's switching amplitude (B^ae + κ)/D: whatever it gains over
    every neighbour comes from the weighting, not from a larger effective gain.
    """

    kind: Literal["normalised-inverse-variance"] = "normalised-inverse-variance"
    period: PositiveFloat = param(0.1, description="the time between weight updates; a multiple of the sensor "
                                  "period", unit="s", fmu="scalar", allow_inf_nan=False)

    def check(self, ctx: CheckContext) -> list[Problem]:
        return _period_problems(self.period, ctx.sensor_period)

    def build(self, ctx: BuildContext) -> _NormalisedInversePolicy:
        return _NormalisedInversePolicy(self.period)


class _InformationPolicy(_NormalisedInversePolicy):
    """:class:`_NormalisedInversePolicy` on the senders' transmitted P_qq instead of their ω."""

    def weights(self, noise_level, adjacency, receivers, *, signals):
        return super().weights(signals["q_var"], adjacency, receivers)


class InformationWeightedConfig(Component):
    """Baseline without a threshold for the filtered q: weights proportional to 1/P_qq, each sender's variance.

    P_qq is the sender's own filter variance of the q it transmits; the weights are normalised per receiver and
    joint so that Σ_j a_ij Ω_ij keeps its all-neighbours value.

    The information weighting of a fusion of the neighbours' filtered positions: where ω describes the
    sensor, P_qq describes the estimate that is actually sent.  It needs ``simulation.transmit = "estimate"``
    and ``estimator.publish_position_variance = true`` (Python engine).
    """

    kind: Literal["information-weighted"] = "information-weighted"
    period: PositiveFloat = param(0.1, description="the time between weight updates; a multiple of the sensor "
                                  "period", unit="s", fmu="scalar", allow_inf_nan=False)

    def check(self, ctx: CheckContext) -> list[Problem]:
        problems = _period_problems(self.period, ctx.sensor_period)
        if ctx.simulation is not None and getattr(ctx.simulation, "transmit", "estimate") != "estimate":
            problems.append(Problem("kind", "information-weighted weighs the filtered q by its variance P_qq, so "
                                    "it needs simulation.transmit = \"estimate\"; got "
                                    f"{ctx.simulation.transmit!r}"))
        if ctx.message_signals is not None and "q_var" not in ctx.message_signals:
            problems.append(Problem("kind", "information-weighted needs the senders' P_qq in their messages: set "
                                    "estimator.publish_position_variance = true"))
        return problems

    def build(self, ctx: BuildContext) -> _InformationPolicy:
        return _InformationPolicy(self.period)


class _AlarmPolicy:
    """Eq. (17)'s weight 1 − ω for a sender's joint whose CUSUM alarm is down, 0 while it is up."""

    def __init__(self, period: float) -> None:
        self.period = float(period)

    def weights(self, noise_level, adjacency, receivers, *, signals):
        om = np.where(np.asarray(signals["noise_alarm"]) > 0.5, 0.0, np.maximum(0.0, 1.0 - noise_level))
        return np.broadcast_to(om, (len(receivers),) + om.shape)


class CusumConfig(Component):
    """Drop a sender's joint while the CUSUM the sender runs on its innovation squares raises an alarm.

    The alarm says the noise exceeds the level (``estimator.cusum``, :mod:`noisesel.model.cusum`); a joint in
    use has the weight 1 − ω of eq. (17).

    Where the paper's rule thresholds a window's mean, this accumulates evidence sample by sample: large
    steps are caught in a few samples, and a state is left only on ``h`` nats of evidence against it, which
    is hysteresis with a meaning.  Each sender runs the test, as each sender estimates its own ω, and sends the
    alarm beside ω.  It needs ``estimator.cusum`` (Python engine).
    """

    kind: Literal["cusum"] = "cusum"
    period: PositiveFloat = param(0.1, description="T_ns, the time between selection updates; a multiple "
                                  "of the sensor period", unit="s", fmu="scalar", allow_inf_nan=False)

    def check(self, ctx: CheckContext) -> list[Problem]:
        problems = _period_problems(self.period, ctx.sensor_period, "T_ns = ")
        if ctx.message_signals is not None and "noise_alarm" not in ctx.message_signals:
            problems.append(Problem("kind", "cusum selection reads each sender's CUSUM alarm: set estimator.cusum "
                                    "(e.g. estimator.cusum = { level = 0.2 }, the level playing ξ's part)"))
        return problems

    def build(self, ctx: BuildContext) -> _AlarmPolicy:
        return _AlarmPolicy(self.period)


def wmsr_weights(own: np.ndarray, positions: np.ndarray, adjacency: np.ndarray, F: int) -> np.ndarray:
    """W-MSR's weights (LeBlanc et al. 2013), per joint: of the senders each receiver hears, the F whose q lies
    furthest above the receiver's own and the F furthest below get 0 (ties: the lower index first); every other
    sender keeps 1.  The leader's link is the controller's, outside Ω, so it is never trimmed.

    own (r, m) the receivers' q, positions (n, m) the senders' transmitted q, adjacency (r, n) the receivers'
    rows of A; returns (r, n, m).
    """
    r, n = adjacency.shape
    m = own.shape[1]
    W = np.ones((r, n, m))
    for i in range(r):
        heard = np.flatnonzero(adjacency[i] > 0)
        for k in range(m):
            x, mine = positions[heard, k], own[i, k]
            above, below = heard[x > mine], heard[x < mine]
            above = above[np.argsort(-positions[above, k], kind="stable")][:F]
            below = below[np.argsort(positions[below, k], kind="stable")][:F]
            W[i, above, k] = 0.0
            W[i, below, k] = 0.0
    return W


class _WMSRPolicy:
    def __init__(self, F: int, period: Optional[float]) -> None:
        self.F, self.period = int(F), period

    def weights(self, noise_level, adjacency, receivers, *, positions, own):
        return wmsr_weights(np.asarray(own, float), np.asarray(positions, float), np.asarray(adjacency, float),
                            self.F)


class WMSRConfig(Component):
    """W-MSR: per joint, ignore the F neighbours furthest above and the F furthest below the receiver's own q.

    The weighted mean-subsequence-reduced rule of resilient consensus (LeBlanc, Zhang, Koutsoukos & Sundaram
    2013), in the leader-follower form: the leader's link is never trimmed.  It uses no noise level at all, so a
    sender cannot talk its way in with a small ω; it tolerates F faulty neighbours of every follower when the
    graph is (2F + 1)-robust (``noisesel validate`` names the robustness the graph has).  Kept neighbours have the
    weight 1.
    """

    kind: Literal["w-msr"] = "w-msr"
    F: int = param(1, ge=0, le=1000, description="the values trimmed above and below the receiver's own, per "
                   "joint: the faulty neighbours tolerated", unit="1")
    period: Optional[PositiveFloat] = param(None, description="the time between selection updates; a multiple "
                                            "of the sensor period (unset: every sensor period)", unit="s",
                                            allow_inf_nan=False)

    def check(self, ctx: CheckContext) -> list[Problem]:
        return [] if self.period is None else _period_problems(self.period, ctx.sensor_period)

    def advice(self, ctx: CheckContext) -> list:
        """The graph's robustness against the 2F + 1 that W-MSR needs to tolerate F faulty neighbours."""
        from noisesel.components.base import Advice
        from noisesel.model.graph import MAX_ROBUSTNESS_AGENTS, robustness

        if ctx.graph is None:
            return []
        if ctx.n > MAX_ROBUSTNESS_AGENTS:
            return [Advice("F", f"{ctx.n} followers: the graph's r-robustness is computed exhaustively only up to "
                           f"{MAX_ROBUSTNESS_AGENTS}; W-MSR needs it to be {2 * self.F + 1}-robust to tolerate "
                           f"F = {self.F} faulty neighbours")]
        out = []
        for s, t in enumerate(ctx.graph.times):
            r = robustness(ctx.graph.adjacency[s])
            if r < 2 * self.F + 1:
                when = f" from t = {t:g} s" if len(ctx.graph.times) > 1 else ""
                out.append(Advice("F", f"the followers' graph{when} is {r}-robust, not {2 * self.F + 1}-robust: "
                                  f"W-MSR with F = {self.F} is not guaranteed to tolerate {self.F} faulty "
                                  f"neighbour(s), and trimming 2F of each follower's neighbours may leave it "
                                  "few to follow", risky=True))
        return out

    def native_spec(self, ctx: BuildContext) -> dict:
        return native_selection(self.kind, self.period or ctx.sensor_period, np.zeros(ctx.m), f=self.F)

    def build(self, ctx: BuildContext) -> _WMSRPolicy:
        return _WMSRPolicy(self.F, self.period)


class _HuberPolicy:
    period = None

    def __init__(self, c: float) -> None:
        self.c = float(c)

    def weights(self, noise_level, adjacency, receivers, *, positions, own, own_noise_level):
        nl = np.maximum(np.asarray(noise_level, float), 0.0)
        mine = np.maximum(np.asarray(own_noise_level, float), 0.0)
        scale = np.sqrt(nl[None, :, :] + mine[:, None, :])                    # (r, n, m)
        resid = np.abs(np.asarray(positions)[None, :, :] - np.asarray(own)[:, None, :])
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(resid > self.c * scale, self.c * scale / resid, 1.0)
        return w


class HuberConfig(Component):
    """Robust consensus baseline: Huber weights of the standardised disagreement, at every step.

    Receiver i weighs sender j's joint k by ``min(1, c σ / |q_j − q_i|)`` with
    ``σ = sqrt(ω_j + ω_i)``, the disagreement's standard deviation if both were
    measurements of the same angle: an M-estimate of the consensus term that
    lets a sender far outside its own noise count as c σ rather than its full
    distance.  No threshold, no estimate of who is noisy beyond ω.
    """

    kind: Literal["huber"] = "huber"
    c: PositiveFloat = param(1.345, allow_inf_nan=False, description="Huber's constant, in standard deviations (1.345: 95 % "
                             "efficiency for Gaussian residuals)", unit="1")

    def native_spec(self, ctx: BuildContext) -> dict:
        return native_selection(self.kind, ctx.sensor_period, np.zeros(ctx.m), c=self.c)

    def build(self, ctx: BuildContext) -> _HuberPolicy:
        return _HuberPolicy(self.c)


class AllNeighborsConfig(Component):
    """The baseline without selection: Ω = I for every neighbour."""

    kind: Literal["all-neighbors"] = "all-neighbors"

    def build(self, ctx: BuildContext) -> _AllPolicy:
        return _AllPolicy()

    def native_spec(self, ctx: BuildContext) -> dict:
        return native_selection(self.kind, ctx.sensor_period, np.zeros(ctx.m))


class _ConsistencyPolicy:
    def __init__(self, window: int, high: float, low: float, h: float, xi: Optional[np.ndarray],
                 period: Optional[float]) -> None:
        self.window, self.high, self.low, self.h, self.xi, self.period = window, high, low, h, xi, period

    def start_memory(self, n: int, r: int, m: int):
        from noisesel.model.consistency import start_memory

        return start_memory(self.window, n, r, m)

    def remember(self, memory, inbox, sent):
        from noisesel.model.consistency import remember

        return remember(memory, self.h, (inbox.q, inbox.qd, inbox.qdd_hat), (sent.q, sent.qd, sent.qdd_hat))

    def weights(self, noise_level, adjacency, receivers, *, memory):
        from noisesel.model.consistency import consistent

        ok = consistent(memory, self.high, self.low)
        if self.xi is None:
            return ok
        return ok * noise_threshold_weights(np.asarray(noise_level, float), self.xi)[None]


class ConsistencyConfig(Component):
    """Use a neighbour only while its messages are consistent with their own motion, as the receiver judges.

    Each receiver predicts every sender's next q from the sender's last message (q, q̇, q̈̂), keeps the sum of
    the last W squared prediction errors, and compares it with the same sum on its own messages, an F test on
    each side (:mod:`noisesel.model.consistency`).  The sender's ω is not used, so reporting a small ω does
    not get a sender in.  A consistent neighbour has the weight 1.  It is a fault detector, not an adversarial
    guarantee: a liar that adds sensor-like noise to its lie passes it.

    What it can see: messages that jump more than the receiver's own (outliers, a lie that does not follow
    its own velocity), and messages far smoother than any sensor's (a stuck sensor, a lie computed
    from the truth).  What it cannot: a constant bias or a slow drift, whose increments are a sound sensor's.
    """

    kind: Literal["consistency"] = "consistency"
    window: PositiveFloat = param(0.01, description="the span of the innovations the test sums, a multiple of "
                                  "the sensor period of at least 2 samples", unit="s", allow_inf_nan=False)
    alpha: float = param(0.001, gt=0.0, lt=0.5, description="each side's nominal level of the F test: the "
                         "probability that an honest pair fails it if its innovations were white and of equal "
                         "variance (they are not quite: docs/theory.md)", unit="1")
    ratio: float = param(4.0, ge=1.0, le=1e6, description="how much larger than the receiver's own a sender's "
                         "innovation variance may be before the upper test applies", unit="1")
    quiet: float = param(0.25, ge=0.0, le=1.0, description="how much smaller it may be before the lower test "
                         "applies; 0: no lower test", unit="1")
    period: Optional[PositiveFloat] = param(None, description="the time between selection updates; a multiple "
                                            "of the sensor period (unset: every sensor period; the sums are "
                                            "updated every sensor period in any case)", unit="s",
                                            allow_inf_nan=False)

    def check(self, ctx: CheckContext) -> list[Problem]:
        """The window holds a whole number (2 to 100000) of sensor periods; T_ns a multiple of h."""
        problems = [Problem("window", p.message) for p in _period_problems(self.window, ctx.sensor_period,
                                                                             "the window ")]
        if not problems and not 2 <= self.samples(ctx.sensor_period) <= MAX_WINDOW_SAMPLES:
            problems.append(Problem("window", f"{self.window} s is {self.samples(ctx.sensor_period)} samples of the "
                                    f"sensor period {ctx.sensor_period} s; it must hold 2 to {MAX_WINDOW_SAMPLES}"))
        if not problems:
            high, low = self.bounds(ctx.sensor_period)
            if not (np.isfinite(high) and high > 0 and np.isfinite(low) and 0 <= low <= high):
                problems.append(Problem("alpha", f"α = {self.alpha} with ratio = {self.ratio} over "
                                        f"{self.samples(ctx.sensor_period)} samples gives the bounds {low:g} and "
                                        f"{high:g}: raise α so that both are finite"))
        if self.period is not None:
            problems += _period_problems(self.period, ctx.sensor_period)
        return problems

    def advice(self, ctx: CheckContext) -> list:
        """The two bounds the test works out to."""
        from noisesel.components.base import Advice

        if self.check(ctx):
            return []
        W = self.samples(ctx.sensor_period)
        high, low = self.bounds(ctx.sensor_period)
        lower = f"below {low:.3g} times" if self.quiet > 0 else "never for being quiet (quiet = 0)"
        return [Advice("ratio", f"over {W} samples, a neighbour's joint is dropped when its innovations' sum "
                       f"exceeds {high:.3g} times the receiver's own, and {lower}")]

    def samples(self, h: float) -> int:
        return int(round(self.window / h))

    def bounds(self, h: float) -> tuple[float, float]:
        from noisesel.model.consistency import bounds

        return bounds(self.samples(h), self.alpha, self.ratio, self.quiet)

    def native_spec(self, ctx: BuildContext) -> dict:
        high, low = self.bounds(ctx.sensor_period)
        xi = self.noise_threshold(ctx.m)
        return native_selection("consistency", self.period or ctx.sensor_period, () if xi is None else xi,
                                window=self.samples(ctx.sensor_period), high=high, low=low)

    def build(self, ctx: BuildContext) -> _ConsistencyPolicy:
        high, low = self.bounds(ctx.sensor_period)
        return _ConsistencyPolicy(self.samples(ctx.sensor_period), high, low, ctx.sensor_period,
                                  self.noise_threshold(ctx.m), self.period)


#: the longest consistency window, in sensor periods
MAX_WINDOW_SAMPLES = 100_000


class ThresholdConsistencyConfig(ConsistencyConfig):
    """The combination: the paper's threshold (eq. 16) AND the consistency test, each must keep a joint.

    A used joint has eq. (17)'s weight 1 − ω.

    The threshold drops the senders that say they are noisy, the test the ones whose messages say otherwise
    than their motion; neither sees a constant bias.
    """

    kind: Literal["threshold-and-consistency"] = "threshold-and-consistency"
    xi: Union[float, list[float]] = param(0.2, description="ξ, eq. (16)'s threshold on the sender's ω, per joint, "
                                          "in [0, 1)", unit="rad2", fmu="joint")

    _xi_range = field_validator("xi")(_Threshold._xi_range.__func__)

    def check(self, ctx: CheckContext) -> list[Problem]:
        return super().check(ctx) + ctx.per_joint("xi", self.xi, "ξ")

    def noise_threshold(self, m: int) -> np.ndarray:
        return np.array(np.broadcast_to(np.asarray(self.xi, dtype=float), (m,)))


BUILTIN_SELECTION = (NoiseThresholdConfig, AllNeighborsConfig, ConnectivityPreservingConfig, OracleSelectionConfig,
                     InverseVarianceConfig, NormalisedInverseVarianceConfig, HuberConfig, PosteriorThresholdConfig,
                     InformationWeightedConfig, CusumConfig, WMSRConfig, ConsistencyConfig,
                     ThresholdConsistencyConfig)
