"""The optimised implementation reproduces the plain one (stored reference, paper config)."""

from __future__ import annotations

import numpy as np
import pytest

import noisesel
from noisesel.sim import Scenario

from .conftest import CONFIGS, ROOT

REF = ROOT / "tests" / "data" / "paper_reference_2s.npz"


@pytest.mark.parametrize("variant", ["with-selection", "without-selection"])
def test_paper_run_matches_the_pre_optimisation_reference(variant):
    """Same config, same seed: q and tau agree to 1e-9 over 2 s (the rearranged sums differ by rounding)."""
    ref = np.load(REF)
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml"),
                                  {"simulation.duration": 2.0, "output.decimation": 10})
    r = Scenario(cfg.variant(variant)).run()
    assert np.allclose(r.t, ref[f"{variant}/t"], rtol=0, atol=1e-12)
    assert np.abs(r.q - ref[f"{variant}/q"]).max() <= 1e-9
    assert np.abs(r.tau - ref[f"{variant}/tau"]).max() <= 1e-9
    assert np.abs(r.noise_level - ref[f"{variant}/noise_level"]).max() <= 1e-9
