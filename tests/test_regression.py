"""The optimised implementation reproduces the plain one (stored reference, paper config).

The reference is the pre-optimisation engine's run on the counter-based noise streams (regenerated with them by
``tests/data/make_paper_reference.py`` when the streams changed; ``tests/data/README.md``).
"""

from __future__ import annotations

import numpy as np
import pytest

import noisesel
from noisesel.sim.scenario import LocalGroup, Scenario

from .conftest import CONFIGS, ROOT

REF = ROOT / "tests" / "data" / "paper_reference_2s.npz"


@pytest.mark.parametrize("variant", ["with-selection", "without-selection"])
def test_paper_run_matches_the_pre_optimisation_reference(variant):
    """Same config, same seed: q and tau agree to 1e-9 over 2 s (the rearranged sums differ by rounding)."""
    ref = np.load(REF)
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml"),
                                  {"simulation.duration": 2.0, "output.decimation": 10,
                                   # the reference was computed with RK4 and a fixed V
                                   "estimator.ukf.integrator": "rk4", "estimator.process_noise.estimate": False,
                                   # and with the raw measured q and q̇ transmitted
                                   "simulation.transmit": "measurement"})
    r = Scenario(cfg.variant(variant)).run()
    assert np.allclose(r.t, ref[f"{variant}/t"], rtol=0, atol=1e-12)
    assert np.abs(r.q - ref[f"{variant}/q"]).max() <= 1e-9
    assert np.abs(r.tau - ref[f"{variant}/tau"]).max() <= 1e-9
    assert np.abs(r.noise_level - ref[f"{variant}/noise_level"]).max() <= 1e-9


class _Recorder(LocalGroup):
    def __init__(self, controller):
        super().__init__(controller)
        self.ys, self.taus = [], []

    def start(self, y0, t0):
        self.ys.append(y0.copy())
        super().start(y0, t0)

    def observe(self, y, t):
        self.ys.append(y.copy())
        super().observe(y, t)

    def act(self, *a):
        tau = super().act(*a)
        self.taus.append(tau.copy())
        return tau


@pytest.mark.slow
def test_heun_filter_stays_within_the_documented_tolerance_of_rk4():
    """configs/paper.toml integrates (8)-(9) with Heun: on the same measurements and torques,
    its estimates stay within 1e-5 rad of RK4's (we measure ~1e-6; the filter's error is ~5e-3)."""
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"),
                                  {"simulation.duration": 2.0, "estimator.ukf.integrator": "rk4",
                                   "estimator.process_noise.estimate": False})
    sc = Scenario(cfg)
    rec = _Recorder(sc.follower)
    truth = sc.run(groups=[rec])
    estimates = {}
    for integ in ("rk4", "heun"):
        est = cfg.estimator.model_copy(update={"ukf": cfg.estimator.ukf.model_copy(update={"integrator": integ})})
        f = est.build_for(sc.robot.forward_dynamics, 3, 1e-3)
        s = f.init(rec.ys[0], 0.0)
        out = []
        for k in range(1, len(rec.ys)):
            s = f.update(f.predict(s, rec.taus[k - 1]), rec.ys[k], k * 1e-3)
            out.append((s.mean.copy(), f.noise_level(s).copy()))
        estimates[integ] = out
    dq = max(np.abs(a[0] - b[0]).max() for a, b in zip(estimates["rk4"], estimates["heun"]))
    dw = max(np.abs(a[1] / b[1] - 1).max() for a, b in zip(estimates["rk4"], estimates["heun"]))
    assert dq <= 1e-5 and dw <= 1e-4
    err = np.abs(np.array([e[0][:, :3] for e in estimates["rk4"]]) - truth.q[1:]).mean()
    assert dq < 0.01 * err
