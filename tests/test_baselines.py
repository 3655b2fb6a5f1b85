"""Baseline estimators of R: known answers on a linear Gaussian model, the guard, the oracle."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import noisesel
from noisesel.components.baselines import FixedNoiseConfig, SageHusa, SageHusaConfig, VariationalBayesConfig

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"

H = 1e-3
R_TRUE = np.array([[0.04, 0.09], [0.01, 0.25]])    # two agents, [q, q̇] of one joint
V_TRUE = np.array([1e-3, 1e-1])                    # process-noise density of [q, q̇]


def _linear_run(component, steps: int = 30000, seed: int = 3) -> np.ndarray:
    """R̂ (steps, n, p) of ``component`` on qdd = -4 q - 2 qd + w, y = x + r, with the true V given."""
    A = np.array([[0.0, 1.0], [-4.0, -2.0]])

    def f(q, v, tau):
        return -4.0 * q - 2.0 * v + tau

    est = component.build_for(f, 1, H, agents=[1, 2])
    rng = np.random.default_rng(seed)
    Phi = sla.expm(A * H)
    # the exact discrete process noise of density V over h (Van Loan)
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:], M[2:, 2:] = -A, np.diag(V_TRUE), A.T
    E = sla.expm(M * H)
    Qd = E[2:, 2:].T @ E[:2, 2:]
    Lq = np.linalg.cholesky(0.5 * (Qd + Qd.T))
    x = np.array([[0.3, 0.0], [-0.2, 0.1]])
    y = x + rng.normal(size=x.shape) * np.sqrt(R_TRUE)
    st = est.init(y)
    tau = np.zeros((2, 1))
    out = np.empty((steps, 2, 2))
    for k in range(steps):
        st = est.predict(st, tau, H)
        x = x @ Phi.T + rng.normal(size=x.shape) @ Lq.T
        y = x + rng.normal(size=x.shape) * np.sqrt(R_TRUE)
        st = est.update(st, y, (k + 1) * H)
        out[k] = st.R
    return out


PROCESS = {"process_noise": {"density": V_TRUE.tolist(), "estimate": False}, "prior_scale": 0.3}


@pytest.mark.slow
@pytest.mark.parametrize("component", [
    SageHusaConfig(fading=0.999, **PROCESS),
    VariationalBayesConfig(rho=0.999, **PROCESS),
], ids=["sage-husa", "variational-bayes"])
def test_the_estimate_converges_to_the_true_R_on_a_linear_gaussian_model(component):
    """From a prior 0.1 rad² (2.5-10 x off), the mean estimate over the last 10 000 samples is within 5 %
    of the true R on every channel of both agents; the memory (about 1000 samples) leaves a relative
    scatter of about 4.5 % per sample, averaged down over the window."""
    Rhat = _linear_run(component)
    late = Rhat[-10000:].mean(axis=0)
    assert np.allclose(late, R_TRUE, rtol=0.05), late / R_TRUE
    assert np.all(Rhat > 0)


def test_fixed_keeps_its_R():
    Rhat = _linear_run(FixedNoiseConfig(R=[0.5, 0.7], **PROCESS), steps=200)
    assert np.all(Rhat == np.array([0.5, 0.7]))


def test_the_sage_husa_guard_never_lets_R_go_below_the_floor():
    sh = SageHusa(np.array([0.01]), fading=0.9, floor=1e-12)
    st = sh.init(1, 1)
    for _ in range(50):  # innovations much smaller than the filter expects: the unbiased sample is negative
        st = sh.step(st, np.array([[1e-4]]), bias=np.array([[0.5]]))
        assert st.R.min() >= 1e-12
    # the guard uses the biased sample ν² instead: R̂ tends to ν², not to a negative number or the floor
    assert st.R[0, 0] == pytest.approx(1e-8, rel=0.1)


@pytest.mark.slow
def test_the_oracle_transmits_the_true_R():
    cfg = noisesel.load_config(PAPER).variant("with-selection")
    cfg = noisesel.with_overrides(cfg, {"estimator.kind": "oracle", "simulation.duration": 6.5})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = noisesel.simulate(cfg)["base"]
    assert r.engine == "python" and np.array_equal(r.noise_level, r.R_true)


@pytest.mark.parametrize("kind", ["fixed", "sage-husa", "variational-bayes"])
def test_every_baseline_runs_the_paper_scenario(kind):
    cfg = noisesel.load_config(PAPER).variant("with-selection")
    cfg = noisesel.with_overrides(cfg, {"estimator.kind": kind, "simulation.duration": 0.5})
    r = noisesel.simulate(cfg)["base"]
    assert r.engine == "python" and "estimator" in r.engine_note and np.isfinite(r.q_hat).all()


def test_a_fixed_R_of_the_wrong_length_is_refused():
    from noisesel.errors import ConfigError

    with pytest.raises(ConfigError, match="estimator.R"):
        noisesel.with_overrides(noisesel.load_config(PAPER), {"estimator": {"kind": "fixed", "R": [0.1, 0.2]}})
