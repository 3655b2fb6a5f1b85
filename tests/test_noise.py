"""Inverse-Wishart noise estimation: exact recursions, convergence, step tracking."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from noisesel.model.noise import InverseWishart

D = 3


def _iw(memory="cumulative", **kw):
    kw.setdefault("prior_shape", 2.0)
    kw.setdefault("prior_scale", np.full(D, 0.05))
    return InverseWishart(memory=memory, **kw)


def test_mode_is_eq15_after_k_samples(rng):
    est = _iw(p=1.0)
    s = est.init(2, D)
    xs = rng.normal(size=(50, 2, D)) * 0.1
    for x in xs:
        s = est.step(s, x)
    ref = (0.05 + (xs**2).sum(0)) / (2.0 + 50 + 1 + 1.0)
    assert np.allclose(est.estimate(s), ref, rtol=1e-14)
    assert np.all(s.shape == 52.0)


def test_scalar_mode_matches_scipy_inverse_wishart():
    """For one channel and p = 1, eq. (15) is the mode of scipy's invwishart(df=ε, scale=Φ)."""
    shape, scale = 17.0, 0.3
    grid = np.linspace(1e-4, 0.1, 200001)
    pdf = stats.invwishart(df=shape, scale=scale).pdf(grid)
    est = InverseWishart(prior_shape=shape, prior_scale=[scale], p=1.0)
    assert grid[np.argmax(pdf)] == pytest.approx(est.estimate(est.init(1, 1))[0, 0], rel=1e-3)


def test_cumulative_converges_within_statistical_bounds(rng):
    true = np.array([0.01, 0.05, 0.3])
    est = _iw()
    s = est.init(4, D)
    N = 20000
    for x in rng.normal(size=(N, 4, D)) * np.sqrt(true):
        s = est.step(s, x)
    rel = est.estimate(s) / true - 1.0
    # sample variance of N Gaussians: relative std sqrt(2/N) ~ 1%; the prior and p shift by ~4/N
    assert np.all(np.abs(rel) < 4 * np.sqrt(2 / N))


def test_window_equals_brute_force_over_last_samples(rng):
    N = 37
    est = _iw("window", window=N, bias_correction=True)
    s = est.init(2, D)
    xs = rng.normal(size=(200, 2, D))
    bs = rng.uniform(0, 0.1, size=(200, 2, D))
    for k, (x, b) in enumerate(zip(xs, bs), start=1):
        s = est.step(s, x, b)
        lo = max(0, k - N)
        num = 0.05 + (xs[lo:k] ** 2).sum(0) - bs[lo:k].sum(0)
        ref = np.maximum(num / (2.0 + (k - lo) + 1 + 1), est.floor)
        assert np.allclose(est.estimate(s), ref, rtol=1e-12, atol=1e-15), k


def test_forgetting_equals_discounted_sums(rng):
    lam = 0.9
    est = _iw("forgetting", forgetting=lam)
    s = est.init(1, D)
    xs = rng.normal(size=(60, 1, D))
    for x in xs:
        s = est.step(s, x)
    k = len(xs)
    w = lam ** np.arange(k - 1, -1, -1)
    shape = lam**k * 2.0 + w.sum()
    scale = lam**k * 0.05 + np.einsum("k,kad->ad", w, xs**2)
    assert np.allclose(est.estimate(s), scale / (shape + 2.0), rtol=1e-12)


def _step_delay(est, rng, n_before=2000, n_after=1000, lo=0.01, hi=0.1, agents=200):
    """Samples after a lo->hi step until the estimate first exceeds the midpoint (median over agents)."""
    s = est.init(agents, 1)
    for x in rng.normal(size=(n_before, agents, 1)) * np.sqrt(lo):
        s = est.step(s, x)
    crossed = np.full(agents, -1)
    trace = []
    for k, x in enumerate(rng.normal(size=(n_after, agents, 1)) * np.sqrt(hi), start=1):
        s = est.step(s, x)
        w = est.estimate(s)[:, 0]
        trace.append(w)
        crossed[(crossed < 0) & (w > (lo + hi) / 2)] = k
    return crossed, np.array(trace)


@pytest.mark.parametrize("kind,kw,max_delay", [
    ("window", {"window": 100}, 60),
    ("forgetting", {"forgetting": 0.99}, 80),
])
def test_adaptive_estimators_track_a_step(rng, kind, kw, max_delay):
    """Fig. 2's step 0.01 -> 0.1: the estimate passes the midpoint within the stated samples.

    Window N: the midpoint is crossed after about N/2 samples; forgetting λ after about
    ln(2)/(1-λ) ~ 69.  After 3 memory lengths the estimate stays within 15% of the new level.
    """
    est = InverseWishart(prior_shape=1.0, prior_scale=[0.03], p=1.0, memory=kind, **kw)
    crossed, trace = _step_delay(est, rng)
    assert np.all(crossed > 0)
    assert np.median(crossed) <= max_delay
    settled = trace[300:].mean()
    assert abs(settled / 0.1 - 1) < 0.15


def test_cumulative_estimator_cannot_follow_a_late_step(rng):
    """The printed recursion after 2000 samples needs ~2000 more to reach the midpoint."""
    est = InverseWishart(prior_shape=1.0, prior_scale=[0.03], p=1.0)
    crossed, _ = _step_delay(est, rng, n_after=1000)
    assert np.all(crossed < 0)


def test_bias_correction_removes_prior_variance(rng):
    """Innovations with variance R + HPH: the corrected estimate recovers R."""
    R, hph = 0.02, 0.01
    raw = InverseWishart(prior_shape=1.0, prior_scale=[0.03], memory="window", window=500)
    cor = InverseWishart(prior_shape=1.0, prior_scale=[0.03], memory="window", window=500,
                         bias_correction=True)
    s1, s2 = raw.init(100, 1), cor.init(100, 1)
    for x in rng.normal(size=(2000, 100, 1)) * np.sqrt(R + hph):
        s1 = raw.step(s1, x, np.full_like(x, hph))
        s2 = cor.step(s2, x, np.full_like(x, hph))
    assert raw.estimate(s1).mean() == pytest.approx(R + hph, rel=0.05)
    assert cor.estimate(s2).mean() == pytest.approx(R, rel=0.05)


def test_floor_keeps_estimates_positive():
    est = InverseWishart(prior_shape=1.0, prior_scale=[1e-6], memory="window", window=5,
                         bias_correction=True, floor=1e-9)
    s = est.init(1, 1)
    for _ in range(10):
        s = est.step(s, np.zeros((1, 1)), np.ones((1, 1)))
    assert est.estimate(s)[0, 0] == 1e-9


def test_state_copy_is_deep(rng):
    est = _iw("window", window=4)
    s = est.init(1, D)
    s = est.step(s, rng.normal(size=(1, D)))
    c = s.copy()
    s = est.step(s, rng.normal(size=(1, D)))
    assert c.filled == 1 and s.filled == 2
    assert not np.shares_memory(c.ring, s.ring)


@pytest.mark.parametrize("bad", [{"memory": "window"}, {"memory": "window", "window": 0},
                                 {"memory": "forgetting", "forgetting": 1.0}])
def test_bad_memory_settings(bad):
    with pytest.raises(ValueError):
        InverseWishart(prior_shape=1.0, prior_scale=[1.0], **bad)
