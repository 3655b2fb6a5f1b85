"""FollowerEstimator: the CD-UKF with online noise estimates fed back, on the Omni."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from noisesel.components.estimator import (
    ForgettingInverseWishartConfig,
    InverseWishartConfig,
    WindowedInverseWishartConfig,
)
from noisesel.model.plant import integrate_plant

H = 1e-3


def _run(robot, cfg, R_true, steps=1500, seed=3, n=3, V_true=0.0):
    rng = np.random.default_rng(seed)
    est = cfg.build_for(robot.forward_dynamics, 3, H, agents=range(1, n + 1))
    p = est.ukf.p
    q = np.tile([0.1, 1.0, -1.6], (n, 1))
    v = np.zeros((n, 3))

    def measure():
        x = np.hstack([q, v])[:, :p]
        return x + rng.normal(size=x.shape) * np.sqrt(R_true[:, :p])

    s = est.init(measure(), 0.0)
    errs, Rs = [], []
    for k in range(1, steps + 1):
        t = k * H
        tau = robot.gravity(s.mean[:, :3]) + 0.02 * np.sin(3 * t)
        s = est.predict(s, tau)
        w = rng.normal(size=(n, 6)) * np.sqrt(V_true * H) if V_true else None
        q, v = integrate_plant(robot, q, v, tau, H, process_noise=w)
        s = est.update(s, measure(), t)
        errs.append(s.mean - np.hstack([q, v]))
        Rs.append(s.R.copy())
    return est, s, np.array(errs), np.array(Rs)


def test_windowed_estimate_converges_to_true_variance(omni_model):
    R_true = np.array([[0.01] * 6, [0.08] * 6, [0.03] * 6])
    est, s, errs, Rs = _run(omni_model, WindowedInverseWishartConfig(window=500), R_true)
    mean_R = Rs[500:].mean(axis=0)
    # innovations carry R + H P H^T; P is small next to R once converged
    assert np.allclose(mean_R, R_true, rtol=0.15)
    assert est.noise_level(s).shape == (3, 3)
    assert np.array_equal(est.noise_level(s), s.R[:, :3])
    # the filter beats the raw measurement by a wide margin
    assert np.sqrt((errs[500:, :, :3] ** 2).mean()) < 0.3 * np.sqrt(R_true[:, :3].mean())


def test_bias_correction_brings_the_estimate_closer(omni_model):
    R_true = np.full((3, 6), 0.02)
    # a consistent filter with large process noise, so that H P H^T is a sizeable part of
    # the innovation variance
    kw = dict(window=400, process_noise={"density": 0.5})
    _, _, _, raw = _run(omni_model, WindowedInverseWishartConfig(**kw), R_true, V_true=0.5)
    _, _, _, cor = _run(omni_model, WindowedInverseWishartConfig(bias_correction=True, **kw), R_true,
                        V_true=0.5)
    e_raw = abs(raw[600:].mean() / 0.02 - 1)
    e_cor = abs(cor[600:].mean() / 0.02 - 1)
    assert e_cor < e_raw


def test_process_noise_estimation_feeds_back(omni_model):
    R_true = np.full((3, 6), 0.01)
    cfg = ForgettingInverseWishartConfig(forgetting=0.995, process_noise={"estimate": True, "density": 1e-6})
    est, s, errs, _ = _run(omni_model, cfg, R_true, steps=300)
    assert np.all(np.isfinite(s.V)) and not np.allclose(s.V, 1e-6)
    assert np.all(np.isfinite(errs))


def test_position_only_measurement(omni_model):
    R_true = np.full((3, 6), 0.01)
    cfg = InverseWishartConfig(ukf={"measure": "position"})
    est, s, errs, Rs = _run(omni_model, cfg, R_true, steps=400)
    assert est.ukf.p == 3 and s.R.shape == (3, 3)
    assert np.all(np.isfinite(errs))
    assert np.sqrt((errs[200:, :, 3:] ** 2).mean()) < 0.5  # velocities inferred from positions


@pytest.mark.parametrize("cfg", [WindowedInverseWishartConfig(window=3),
                                 ForgettingInverseWishartConfig(process_noise={"estimate": True}),
                                 InverseWishartConfig(bias_correction=True)], ids=["window", "forgetting", "cumulative"])
def test_steps_never_modify_the_state_they_are_given(omni_model, cfg):
    """predict/update return new states: the old one stays valid, so replaying a step gives the same result."""
    import copy

    R_true = np.full((3, 6), 0.01)
    est, s, _, _ = _run(omni_model, cfg, R_true, steps=5)
    snapshot = copy.deepcopy(s)
    y = np.full((3, 6), 0.05)
    first = est.update(est.predict(s, np.zeros((3, 3))), y, 1.0)
    again = est.update(est.predict(s, np.zeros((3, 3))), y, 1.0)   # the same step from the same state
    for name in ("mean", "cov", "R", "V"):
        assert np.array_equal(getattr(s, name), getattr(snapshot, name)), name
        assert np.array_equal(getattr(first, name), getattr(again, name)), name
    for a, b in ((s.noise_R, snapshot.noise_R), (s.noise_V, snapshot.noise_V)):
        if a is not None:
            assert a.count == b.count and np.array_equal(a.scale, b.scale) and np.array_equal(a.shape, b.shape)
            if a.ring is not None:
                assert np.array_equal(a.ring, b.ring) and a.head == b.head
    assert first.noise_R.count == s.noise_R.count + 1


@pytest.mark.parametrize("bad", [{"mu": 0}, {"integrator": "rk5"}, {"substeps": 0}, {"measure": "all"}])
def test_bad_ukf_settings_are_rejected(bad):
    with pytest.raises(ValidationError):
        InverseWishartConfig(ukf=bad)


@pytest.mark.parametrize("bad", [{"prior_scale": -1.0}, {"prior_shape": -1}, {"p": 0},
                                 {"process_noise": {"density": float("nan")}}, {"unknown": 1}])
def test_bad_estimator_settings_are_rejected(bad):
    with pytest.raises(ValidationError):
        WindowedInverseWishartConfig(**bad)


@pytest.mark.slow
def test_estimation_figures_are_written(tmp_path):
    """`noisesel figures`: Figs. 1-2 as PNG; the adaptive kinds detect the 4 s step quickly."""
    from noisesel.study.estimation_figures import make_estimation_figures

    res = make_estimation_figures(tmp_path)
    for name in ("fig1_iw_density.png", "fig2_variance_step.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    delays = res["fig2_midpoint_delay_s"]
    assert delays["window"] < 0.5
    assert delays["forgetting"] < 0.5
    assert delays["cumulative"] > 1.0
    modes = list(res["fig1_modes"].values())
    assert modes == sorted(modes) and modes[-1] < 1e-3  # the mode approaches the truth from below
