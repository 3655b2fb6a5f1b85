"""The receiver-side consistency test (noisesel/model/consistency.py, selection.kind = "consistency" and
"threshold-and-consistency"): its sums, its F bounds, and what it isolates in a run."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import f as fisher

import noisesel
from noisesel.errors import ConfigError
from noisesel.model.consistency import bounds, consistent, remember, start_memory

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
H = 1e-3


def test_the_running_sums_are_the_windowed_sums_of_the_prediction_errors():
    rng = np.random.default_rng(4)
    W, n, m, K = 7, 3, 2, 40
    q, qd, qdd = (rng.normal(size=(K, n, m)) for _ in range(3))
    mem = start_memory(W, n, 1, m)
    for k in range(K):
        mem = remember(mem, H, (q[k], qd[k], qdd[k]), (q[k, :1], qd[k, :1], qdd[k, :1]))
    nu = q[1:] - (q[:-1] + H * qd[:-1] + 0.5 * H * H * qdd[:-1])
    np.testing.assert_allclose(mem.heard.total, (nu[-W:] ** 2).sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(mem.own.total, (nu[-W:, :1] ** 2).sum(axis=0), rtol=1e-12)
    assert mem.count == K - 1


def test_every_sender_passes_until_the_window_is_full():
    W = 5
    mem = start_memory(W, 2, 1, 1)
    q = np.zeros((2, 1))
    for k in range(W):                         # W messages: W - 1 innovations
        q = q + np.array([[1.0], [0.0]]) * k   # sender 0 jumps, the receiver's own stream (row 1) is still
        mem = remember(mem, H, (q, 0 * q, 0 * q), (q[1:], 0 * q[1:], 0 * q[1:]))
    assert consistent(mem, *bounds(W, 0.01, 1.0, 1.0)).min() == 1.0
    mem = remember(mem, H, (q + 1.0, 0 * q, 0 * q), (q[1:], 0 * q[1:], 0 * q[1:]))
    assert consistent(mem, *bounds(W, 0.01, 1.0, 1.0))[0, 0, 0] == 0.0


def test_the_bounds_are_the_two_sided_f_test_on_white_innovations_of_equal_variance():
    """With ratio = quiet = 1 an honest pair fails with probability 2α (4000 independent pairs)."""
    W, n, alpha = 20, 4000, 0.01
    high, low = bounds(W, alpha, 1.0, 1.0)
    assert high == pytest.approx(fisher.ppf(1 - alpha, W, W)) and low == pytest.approx(fisher.ppf(alpha, W, W))
    rng = np.random.default_rng(11)
    mem = start_memory(W, n, n, 1)
    q, own = np.zeros((n, 1)), np.zeros((n, 1))
    zero = np.zeros((n, 1))
    for _ in range(W + 1):                     # random walks: each step's innovation is the step itself
        q, own = q + rng.normal(size=(n, 1)), own + rng.normal(size=(n, 1))
        mem = remember(mem, H, (q, zero, zero), (own, zero, zero))
    failed = 1.0 - np.diagonal(consistent(mem, high, low)[:, :, 0])   # receiver j against sender j
    sd = np.sqrt(2 * alpha * (1 - 2 * alpha) / n)
    assert abs(failed.mean() - 2 * alpha) < 4 * sd


def test_a_window_that_is_not_whole_sensor_periods_is_refused_by_name():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    with pytest.raises(ConfigError) as exc:
        noisesel.with_overrides(cfg, {"selection": {"kind": "consistency", "window": 0.0105}})
    assert "selection.window" in str(exc.value)
    with pytest.raises(ConfigError) as exc:
        noisesel.with_overrides(cfg, {"selection": {"kind": "threshold-and-consistency", "xi": 1.5}})
    assert "selection.xi" in str(exc.value)


def _faults_run(variant: str, selection: dict, duration: float = 7.0):
    from noisesel.sim.scenario import simulate
    from noisesel.study.report import summarize
    from noisesel.study.sweep.runs import metrics_of

    cfg = noisesel.load_config(CONFIGS / "studies" / "faults.toml").variant(variant)
    cfg = noisesel.with_overrides(cfg, {"selection": selection, "simulation.duration": duration,
                                        "simulation.seed": 3})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return metrics_of(summarize(simulate(cfg)))


@pytest.mark.parametrize("variant", ["stuck", "byzantine"])
def test_the_test_isolates_a_stuck_sensor_and_a_smooth_liar_that_the_papers_rule_keeps(variant):
    """Study 8's K5 with follower 3 wrong from 6 s: every sound listener drops it within 2 windows and keeps it
    out; the paper's rule never drops it (ω = 0.01 < ξ); no honest link is dropped."""
    mine = _faults_run(variant, {"kind": "consistency"})
    assert mine["isolate_delay_a3"] <= 0.02
    assert mine["isolated_share_a3"] > 0.98
    assert mine["wrongly_isolated_all"] < 0.01
    paper = _faults_run(variant, {"kind": "noise-threshold"})
    assert np.isnan(paper["isolate_delay_a3"]) and paper["isolated_share_a3"] == 0.0
    assert mine["rms_6-7s_network"] < 0.5 * paper["rms_6-7s_network"]


def test_the_combination_is_the_threshold_and_the_test():
    """Without a fault the combination drops what the threshold drops and nothing else; with a liar it drops the
    liar as the test alone does."""
    both = _faults_run("byzantine", {"kind": "threshold-and-consistency"})
    alone = _faults_run("byzantine", {"kind": "consistency"})
    assert both["isolate_delay_a3"] == alone["isolate_delay_a3"]
    assert both["wrongly_isolated_all"] < 0.01


def test_a_constant_bias_is_invisible_to_it():
    """A stream shifted by b has a sound sensor's increments: the limitation docs/theory.md states."""
    biased = _faults_run("bias", {"kind": "consistency"})
    assert np.isnan(biased["isolate_delay_a3"]) and biased["isolated_share_a3"] < 0.01
