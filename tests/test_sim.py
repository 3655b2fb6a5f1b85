"""The closed-loop simulator and the Python API."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import noisesel
from noisesel.config import load_config, parse_config, with_overrides
from noisesel.errors import DivergenceError, NumericalWarning
from noisesel.sim.scenario import Scenario
from noisesel.sim.streams import noise_source

from .conftest import CONFIGS


@pytest.fixture(scope="module")
def paper():
    return load_config(CONFIGS / "paper.toml")


def _short(cfg, duration=0.2, **more):
    return with_overrides(cfg, {"simulation.duration": duration, **more})


def test_api_runs_both_selection_modes(paper):
    res = noisesel.simulate(_short(paper))
    assert list(res) == ["with-selection", "without-selection"]
    r = res["with-selection"]
    T = len(r.t)
    assert T == 201 and r.t[-1] == pytest.approx(0.2)
    for name in ("q", "qd", "q_hat", "tau", "noise_level", "selection"):
        assert getattr(r, name).shape == (T, 4, 3), name
    assert r.q_leader.shape == (T, 3)
    assert r.wall_time > 0 and r.config.selection.kind == "noise-threshold"
    assert res["without-selection"].config.selection.kind == "all-neighbors"
    assert np.all(res["without-selection"].selection == 1.0)


def test_variants_share_noise_and_initial_state(paper):
    res = noisesel.simulate(_short(paper, 0.05))
    a, b = res["with-selection"], res["without-selection"]
    assert np.array_equal(a.q[0], b.q[0])
    assert np.array_equal(a.q_hat[0], b.q_hat[0])  # the first estimate is the first measurement


def test_same_seed_gives_identical_arrays(paper):
    cfg = _short(paper.variant("with-selection"), 0.1)
    r1, r2 = Scenario(cfg).run(), Scenario(cfg).run()
    for k in r1.ARRAYS:
        assert np.array_equal(getattr(r1, k), getattr(r2, k), equal_nan=True), k
    r3 = Scenario(with_overrides(cfg, {"simulation.seed": 2})).run()
    assert not np.array_equal(r1.q, r3.q)


def test_adding_an_agent_keeps_the_others_noise():
    s4, s5 = noise_source(3, 4, 6), noise_source(3, 5, 6)
    assert np.array_equal(s4.table(0, 2000), s5.table(0, 2000)[:, :4])


def test_initial_positions_are_within_the_ranges(paper):
    sc = Scenario(_short(paper.variant("with-selection")))
    q0 = sc.initial_positions()
    lo, hi = np.array([[-np.pi / 3, np.pi / 3], [0, 1.79], [-2.45, -0.25]]).T
    assert np.all(q0 >= lo) and np.all(q0 <= hi)


def test_noise_schedule_is_applied(paper):
    sc = Scenario(paper.variant("with-selection"))
    assert sc.variances_at(5.999)[2, 0] == 0.01 and sc.variances_at(6.0)[2, 0] == 1.0
    assert sc.variances_at(8.0)[0, 0] == 0.3 and sc.variances_at(8.0)[2, 0] == 0.01
    assert sc.variances_at(7.0)[2, 3] == 1.0  # velocity noise = velocity_factor x R


def test_decimation(paper):
    cfg = _short(paper.variant("with-selection"), 0.1, **{"output.decimation": 10})
    r = Scenario(cfg).run()
    assert len(r.t) == 11 and np.allclose(np.diff(r.t), 0.01)


@pytest.mark.filterwarnings("ignore::noisesel.errors.NumericalWarning")
def test_divergence_names_agent_joint_and_time(paper):
    cfg = _short(paper.variant("with-selection"), 0.5, **{"controller.kappa": 1e308,
                                                           "noise.schedule": [{"t": 0.0, "R": 0.0}]})
    with pytest.raises(DivergenceError, match=r"agent \d.* not finite at t ?= ?\d"):
        Scenario(cfg).run()


@pytest.mark.slow
def test_noise_free_paper_setup_converges(paper):
    """Noise off: every follower is within 1e-2 rad of the leader after 8 s (we measure < 2e-3)."""
    cfg = with_overrides(paper.variant("with-selection"), {"simulation.duration": 9.0,
                                                           "noise.schedule": [{"t": 0.0, "R": 0.0}],
                                                           "output.decimation": 10})
    r = Scenario(cfg).run()
    late = r.t >= 8.0
    assert np.abs(r.tracking_error[late]).max() < 1e-2


def test_plant_divergence_names_agent_joint_and_time():
    from noisesel.sim.results import check_finite

    q = np.zeros((2, 3))
    q[1, 2] = np.nan
    with pytest.raises(DivergenceError, match=r"agent 2, joint 3 \(c\) position is not finite at t = 1\.5 s"):
        check_finite(q, np.zeros((2, 3)), np.zeros((2, 3)), 1.5, ("a", "b", "c"))


def _ring_config(robot: dict, offset: list, **estimator):
    return parse_config({
        "robot": robot, "graph": {"topology": "ring", "n": 5, "leader": [1, 0, 0, 0, 0]},
        "leader": {"kind": "sinusoid", "offset": offset, "amplitude": 0.2, "frequency": 0.8},
        "noise": {"velocity_factor": 2.0, "schedule": [{"t": 0.0, "R": [1e-4, 1e-4, 4e-4, 1e-4, 1e-4]},
                                                       {"t": 1.5, "R": [1e-4, 1e-4, 0.05, 1e-4, 1e-4]}]},
        "estimator": {"kind": "inverse-wishart", **estimator},
        "selection": {"kind": "noise-threshold", "xi": 0.01},
        "controller": {"kind": "ntsm", "kappa": 3.0},
        "simulation": {"duration": 0.05, "seed": 1,
                       "initial_position": [[o - 0.2, o + 0.2] for o in offset]},
        "output": {"figures": False}})


PANDA = {"name": "panda", "locked_joints": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}}
PANDA_READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


def test_default_prior_starts_at_the_first_noise_phase():
    """Issue #18: with prior_scale unset, R-hat (and so P0) starts at each agent's declared noise."""
    sc = Scenario(_ring_config(PANDA, PANDA_READY))
    est = sc.follower.estimator.init(np.zeros((5, 14)))
    expected = np.array([1e-4, 1e-4, 4e-4, 1e-4, 1e-4])[:, None] * np.r_[np.ones(7), 2.0 * np.ones(7)]
    assert np.allclose(est.R, expected, rtol=1e-12)
    assert np.allclose(np.diagonal(est.cov, axis1=1, axis2=2), expected, rtol=1e-12)
    explicit = Scenario(_ring_config(PANDA, PANDA_READY, prior_scale=0.03))
    assert np.allclose(explicit.follower.estimator.init(np.zeros((5, 14))).R, 0.01)


def test_panda_ring_on_estimator_defaults_needs_no_repair():
    """Issue #18: the old default (R-hat_0 = P0 = 0.01 rad² against a true 1e-4) inflated B^ae to
    ~35 rad/s² at the first step, and the Panda's torques ran away: PD repairs from 6 ms, NaN at 24 ms."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumericalWarning)
        r = Scenario(_ring_config(PANDA, PANDA_READY)).run()
    assert np.abs(r.tau).max() < 87.0
