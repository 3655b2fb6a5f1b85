"""The counter-based random streams (noisesel/native/streams.hpp) and the time-driven inputs (inputs.hpp).

Philox4x64-10 is checked against numpy's own Philox, the transforms against their laws (fixed seeds, so each
test either always passes or always fails), and every draw against the claim that it is a function of its
step: drawn from any start, in any order, it is the same number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

import noisesel
from noisesel.config.schema import AR1Noise, OutlierNoise, StudentTNoise
from noisesel.errors import ConfigError
from noisesel.native import _native
from noisesel.sim.scenario import Scenario
from noisesel.sim.streams import STREAM_MEASUREMENT, STREAM_SHAPE, Inputs, input_settings, noise_source, phase_starts

from .conftest import CONFIGS

ST = _native.streams


@pytest.mark.parametrize("seed, stream, agent, step, index", [
    (0, 0, 0, 0, 1), (1, 1, 3, 14999, 1), (20261222, 3, 7, 2**40 + 5, (5 << 8) | 3),
    (2**53 - 1, 4, 2**32 - 1, 0, 2**20)])
def test_philox_is_numpys_philox4x64(seed, stream, agent, step, index):
    """Block (index, step, agent, 0) under key (seed, stream) is numpy's Philox output after that counter - 1
    (numpy increments its counter before it draws)."""
    ref = np.random.Philox(key=np.array([seed, stream], dtype=np.uint64),
                           counter=np.array([index - 1, step, agent, 0], dtype=np.uint64))
    assert ST.block(seed, stream, agent, step, index) == tuple(int(x) for x in ref.random_raw(4))


def test_a_draw_is_a_function_of_its_step_alone():
    whole = ST.normals(7, STREAM_MEASUREMENT, [0, 1, 2], 0, 3000, 6)
    assert np.array_equal(ST.normals(7, STREAM_MEASUREMENT, [1], 2500, 500, 6)[:, 0], whole[2500:, 1])
    assert np.array_equal(ST.normals(7, STREAM_MEASUREMENT, [0, 1, 2], 0, 3000, 5), whole[..., :5])
    far = ST.normals(7, STREAM_MEASUREMENT, [2], 10**9, 2, 6)            # a step a 1 kHz run reaches after 11 days
    assert np.isfinite(far).all() and not np.array_equal(far[0], far[1])


def test_the_normals_uniforms_and_gammas_follow_their_laws():
    z = ST.normals(11, STREAM_MEASUREMENT, list(range(4)), 0, 25_000, 6).ravel()
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 0.005 and abs(z.std() - 1) < 0.005
    pairs = ST.normals(11, STREAM_MEASUREMENT, [0], 0, 50_000, 2)[:, 0]  # the two halves of one Box-Muller pair
    assert abs(np.corrcoef(pairs.T)[0, 1]) < 0.02
    u = ST.uniforms(5, STREAM_SHAPE, [0, 1], 0, 50_000, 4).ravel()
    assert 0.0 < u.min() and u.max() < 1.0 and stats.kstest(u, "uniform").pvalue > 1e-3
    for shape in (1.0, 1.75, 250.0):
        g = ST.gamma(shape, 3, STREAM_SHAPE, 0, 0, 20_000, 3).ravel()
        assert stats.kstest(g, "gamma", args=(shape,)).pvalue > 1e-3, shape


def test_agents_and_streams_are_independent():
    a = ST.normals(2, STREAM_MEASUREMENT, [0, 1], 0, 20_000, 1)[:, :, 0]
    b = ST.normals(2, STREAM_MEASUREMENT + 1, [0], 0, 20_000, 1)[:, 0, 0]
    assert abs(np.corrcoef(a.T)[0, 1]) < 0.03 and abs(np.corrcoef(a[:, 0], b)[0, 1]) < 0.03


@pytest.mark.parametrize("law", [None, StudentTNoise(dof=3.5), OutlierNoise(fraction=0.05), AR1Noise(rho=0.8)],
                         ids=["gaussian", "student-t", "outliers", "ar1"])
def test_the_sensor_noise_of_any_step_in_any_order(law):
    """sample(k) is the table's row k whatever was asked before it (an AR(1) replays its recursion)."""
    src = noise_source(4, 3, 6, law, std=0.1)
    table = src.table(0, 400)
    for k in (399, 17, 18, 0, 250):
        assert np.array_equal(noise_source(4, 3, 6, law, std=0.1).sample(k), table[k])
        assert np.array_equal(src.sample(k), table[k])
    assert np.array_equal(src.table(300, 100), table[300:])


def test_a_scenarios_inputs_for_one_agent_are_its_rows_of_all():
    """A plant FMU's inputs (one local agent) are the simulation's rows for it, faults and process noise too."""
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"), {
        "simulation.duration": 0.5, "noise.process": 1e-5, "noise.distribution": {"kind": "outliers"},
        "faults": [{"kind": "outliers", "agent": 3, "t": 0.1, "fraction": 0.3},
                   {"kind": "drift", "agent": 3, "t": 0.2, "rate": 0.1, "joints": [2]}]})
    sc = Scenario(cfg)
    every, one = Inputs(sc), Inputs(sc, [2])
    assert np.array_equal(one.noise.table(0, 501)[:, 0], every.noise.table(0, 501)[:, 2])
    assert np.array_equal(one.process(0, 500)[:, 0], every.process(0, 500)[:, 2])
    assert not np.array_equal(every.noise.table(0, 501)[:, 2], Inputs(Scenario(
        noisesel.with_overrides(cfg, {"faults": []}))).noise.table(0, 501)[:, 2])


def test_the_phases_start_where_the_engines_time_reaches_them():
    h = 1e-3
    t = np.arange(9000) * h
    times = np.array([0.0, 0.0105, 6.0, 8.0002, 8.0004])      # the last two start at the same step
    starts, keep = phase_starts(times, h)
    assert list(keep) == [0, 1, 2, 4] and list(starts) == [0, 11, 6000, 8001]
    ref = np.searchsorted(times, t, side="right") - 1                 # the phase of each point, as recorded
    assert np.array_equal(keep[np.searchsorted(starts, np.arange(9000), side="right") - 1], ref)


def test_the_core_plays_the_leader_as_the_c_library_computes_it():
    off, amp, w, ph = np.array([0.0, 1.0]), np.array([-math.pi / 5, 0.2]), np.array([math.pi / 3, 2.0]), np.zeros(2)
    t = np.arange(20001) * 1e-3
    out = ST.sinusoid(off, amp, w, ph, t)
    for k in (0, 1234, 20000):
        for j in range(2):
            arg = w[j] * t[k] + ph[j]
            assert out[k, 0, j] == off[j] + amp[j] * math.sin(arg)
            assert out[k, 1, j] == amp[j] * w[j] * math.cos(arg)
            assert out[k, 2, j] == -amp[j] * w[j] * w[j] * math.sin(arg)


def test_a_seed_the_streams_cannot_take_names_the_field():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    with pytest.raises(ConfigError, match=r"simulation\.seed"):
        noisesel.with_overrides(cfg, {"simulation.seed": 2**53})
    settings = input_settings(Scenario(noisesel.with_overrides(cfg.variant("with-selection"),
                                                               {"simulation.duration": 0.01})))
    bad = _native.EngineConfig.partial({**settings, "n": 4, "n_net": 4, "simulation.seed": 0.5})
    assert any(k == "simulation.seed" for k, _ in bad.problems(3))
    with pytest.raises(ValueError, match=r"noise\.std"):
        ST.SensorNoise(_native.EngineConfig.partial({**settings, "n": 4, "n_net": 4, "noise.std": np.ones(5)}), 3)
    # dimensions or a period the draws cannot take are problems, before any array is read
    for over, key in (({"noise.sensor_period": 0.0}, "noise.sensor_period"), ({"n_net": 2}, "n"),
                      ({"faults.sensor": [0, 9, 0, 0, 0.1, 0, 0, 0]}, "faults.sensor")):
        with pytest.raises(ValueError, match=key.replace(".", r"\.")):
            ST.SensorNoise(_native.EngineConfig.partial({**settings, "n": 4, "n_net": 4, **over}), 3)


def test_an_ar1_replay_is_bounded_and_says_so():
    """The AR(1) law is a recursion: a step far from the last one asked is an error, never minutes of replay."""
    src = noise_source(4, 1, 2, AR1Noise(rho=0.5))
    with pytest.raises(ValueError, match="ar1 sensor noise replays"):
        src.sample(20_000_001)
    assert np.isfinite(src.sample(10)).all()
