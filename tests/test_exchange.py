"""``simulation.exchange = "jacobi"``: the loop as a generic fixed-step co-simulation master runs it.

Such a master steps every part on the values the others reported at the last communication point.
So a follower acts on its neighbours' messages of the previous step, and the torque it computes at
step k drives its plant over [t_k+1, t_k+2] (zero over the first interval).  Its own measurement y_k
is the plant's output at t_k and arrives at once, as in the ordered loop.  Each property is checked
against a reconstruction.  The engines agree bit for bit (tests/test_native.py, options "jacobi" and
"jacobi-delay"), and so does the co-simulation of the FMUs (tests/test_fmu_native.py).
"""

from __future__ import annotations

import numpy as np
import pytest

import noisesel
from noisesel.errors import ConfigError
from noisesel.model.plant import Plant
from noisesel.sim.scenario import Scenario

from .conftest import CONFIGS
from .test_robustness import _paper, _Recording


@pytest.mark.parametrize("delay", [0, 2])
def test_jacobi_neighbours_hear_the_message_of_the_previous_step(delay):
    sc = Scenario(_paper(**{"simulation.exchange": "jacobi", "simulation.message_delay": delay,
                            "simulation.duration": 0.02}))
    group = _Recording(sc.follower)
    sc.run(groups=[group])
    for k, heard in enumerate(group.heard):
        sent = group.sent[max(k - delay - 1, 0)]
        for name in heard.names():
            np.testing.assert_array_equal(heard.get(name), sent.get(name), err_msg=f"step {k}, {name}")


def test_jacobi_plants_apply_the_torque_of_the_previous_step():
    """The recorded q equals the plants integrated from the start under [0, τ_0, τ_1, ...]."""
    cfg = _paper(**{"simulation.exchange": "jacobi", "simulation.duration": 0.05})
    sc = Scenario(cfg)
    r = sc.run()
    plant = Plant(sc.robot, cfg.simulation.plant_integrator, cfg.simulation.plant_substeps)
    q, v = sc.initial_positions(), np.zeros((sc.n, sc.m))
    applied = np.zeros((sc.n, sc.m))
    for k in range(sc.steps):
        np.testing.assert_array_equal(r.q[k], q, err_msg=f"step {k}")
        q, v = plant.step(q, v, applied, sc.h)
        applied = r.tau[k]
    assert np.abs(r.tau[0]).max() > 0  # the first torque is computed, and applied one step later


def test_the_exchange_changes_the_closed_loop_but_not_the_first_step():
    base = _paper(**{"simulation.duration": 0.05})
    a = Scenario(base).run()
    b = Scenario(noisesel.with_overrides(base, {"simulation.exchange": "jacobi"})).run()
    assert np.array_equal(a.q[0], b.q[0]) and np.array_equal(a.tau[0], b.tau[0])
    assert np.abs(a.q[-1] - b.q[-1]).max() > 0


def test_the_exchange_is_a_validated_choice():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    with pytest.raises(ConfigError, match="simulation.exchange"):
        noisesel.with_overrides(cfg, {"simulation.exchange": "gauss-seidel"})
