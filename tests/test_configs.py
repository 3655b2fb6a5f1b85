"""Every example config runs, and converges when the noise is switched off."""

from __future__ import annotations

import numpy as np
import pytest

from noisesel.config import load_config, with_overrides
from noisesel.sim.scenario import Scenario

from .conftest import CONFIGS

EXAMPLES = ["paper", "ur5_ring", "z1_gripper", "omni_line", "omni_switching"]

# (config, simulated seconds, settle time): noise-free, every follower must stay within
# 1e-2 rad of the leader from the settle time on.  Measured maxima after settling:
# paper 2e-4 (8 s), ur5_ring 3e-4 (4 s), z1_gripper 3e-4 (5 s), omni_line 5e-3 (5 s),
# omni_switching 9e-3 (4 s, including the link changes at 4, 6, 7 and 9 s).
#: (config, duration, settle time): the switching graph's followers settle from their drawn initial positions
#: in 4-5 s (seeds 1-5 all below 0.005 rad from 5 s, 0.012-0.038 rad still at 4 s)
CONVERGENCE = [("paper", 10.0, 8.0), ("ur5_ring", 6.0, 4.0), ("z1_gripper", 7.0, 5.0), ("omni_line", 8.0, 5.0),
               ("omni_switching", 10.0, 5.0)]
BOUND = 1e-2


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_runs_with_noise(name):
    cfg = load_config(CONFIGS / f"{name}.toml")
    cfg = with_overrides(cfg, {"simulation.duration": 0.1})
    for v in cfg.variant_names() or ["base"]:
        r = Scenario(cfg.variant(v) if v != "base" else cfg).run()
        assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau))


@pytest.mark.slow
@pytest.mark.parametrize("name,duration,settle", CONVERGENCE, ids=[c[0] for c in CONVERGENCE])
def test_example_converges_without_noise(name, duration, settle):
    cfg = load_config(CONFIGS / f"{name}.toml")
    first = cfg.variant_names()[0] if cfg.variant_names() else None
    cfg = cfg.variant(first) if first else cfg
    cfg = with_overrides(cfg, {"simulation.duration": duration, "noise.schedule": [{"t": 0.0, "R": 0.0}],
                               "output.decimation": 10})
    r = Scenario(cfg).run()
    late = r.t >= settle
    assert np.abs(r.tracking_error[late]).max() < BOUND
    assert np.all(np.abs(r.tau).max(axis=(0, 1)) <= r.effort_limit)  # torques stay within the URDF limits


@pytest.mark.parametrize("path", sorted((CONFIGS / "studies").glob("*.toml")), ids=lambda p: p.stem)
def test_every_study_config_validates_and_names_its_sweep(path):
    """`noisesel validate` accepts it, and its header gives the `noisesel sweep` command that uses it."""
    from typer.testing import CliRunner

    from noisesel.cli import app

    res = CliRunner().invoke(app, ["validate", str(path)])
    assert res.exit_code == 0, res.output
    assert f"noisesel sweep configs/studies/{path.name}" in path.read_text()
