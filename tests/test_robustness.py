"""The robustness options of the study (docs/study.md, section 5): model mismatch, a communication
delay, and the sliding variable recorded for the chattering count.

Each is held to a known answer here; tests/test_native.py holds the compiled core to the Python
engine on each of them (OPTIONS "model-mismatch" and "message-delay", and the field ``s``).
"""

from __future__ import annotations

import numpy as np
import pytest

import noisesel
from noisesel.errors import ConfigError
from noisesel.sim.scenario import LocalGroup, Scenario
from noisesel.study.report import _reversals

from .conftest import CONFIGS


def _paper(**overrides):
    cfg = noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection")
    return noisesel.with_overrides(cfg, {"simulation.duration": 0.05, "simulation.engine": "python", **overrides})


# ---------------------------------------------------------------- model mismatch
def test_scaled_inertias_scale_mass_matrix_and_gravity_but_not_the_accelerations(omni_model, rng):
    heavy = omni_model.with_scaled_inertias(1.2)
    q, v, tau = (rng.normal(size=(5, 3)) for _ in range(3))
    np.testing.assert_allclose(heavy.mass_matrix(q), 1.2 * omni_model.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(heavy.gravity(q), 1.2 * omni_model.gravity(q), rtol=1e-12)
    np.testing.assert_allclose(heavy.nonlinear_effects(q, v), 1.2 * omni_model.nonlinear_effects(q, v), rtol=1e-12)
    # uniform density: the same motion for 1.2 times the torque
    np.testing.assert_allclose(heavy.forward_dynamics(q, v, 1.2 * tau), omni_model.forward_dynamics(q, v, tau),
                               rtol=1e-10, atol=1e-12)
    assert omni_model.with_scaled_inertias(1.0) is omni_model
    # the original is untouched
    assert omni_model.model.inertias[1].mass != heavy.model.inertias[1].mass


def test_with_mismatch_the_plants_keep_the_urdf_and_the_followers_use_the_heavier_model():
    sc = Scenario(_paper(**{"robot.model_mass_scale": 1.2}))
    plant_mass = sum(i.mass for i in sc.robot.model.inertias)
    model_mass = sum(i.mass for i in sc.follower.ctx.robot.model.inertias)
    assert model_mass == pytest.approx(1.2 * plant_mass, rel=1e-12)
    same = Scenario(_paper())
    assert same.follower.ctx.robot is same.robot


def test_a_mismatched_model_changes_the_run_and_a_unit_scale_does_not():
    base = Scenario(_paper()).run()
    unit = Scenario(_paper(**{"robot.model_mass_scale": 1.0})).run()
    heavy = Scenario(_paper(**{"robot.model_mass_scale": 1.2})).run()
    assert np.array_equal(base.q, unit.q)
    assert np.abs(heavy.q - base.q).max() > 1e-6


@pytest.mark.parametrize("field,value", [("robot.model_mass_scale", 0.0), ("robot.model_mass_scale", -1.0),
                                         ("simulation.message_delay", -1), ("simulation.message_delay", 0.5)])
def test_bad_robustness_settings_are_errors_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        _paper(**{field: value})


# ---------------------------------------------------------------- communication delay
class _Recording(LocalGroup):
    """A LocalGroup that keeps every message it sends and every inbox it acts on."""

    def __init__(self, controller):
        super().__init__(controller)
        self.sent, self.heard = [], []

    def message(self):
        msg = super().message()
        self.sent.append(msg.copy())
        return msg

    def act(self, inbox, adjacency, b, leader, t):
        self.heard.append(inbox.copy())
        return super().act(inbox, adjacency, b, leader, t)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_the_neighbours_act_on_the_message_of_delay_steps_before(delay):
    sc = Scenario(_paper(**{"simulation.message_delay": delay, "simulation.duration": 0.02}))
    group = _Recording(sc.follower)
    sc.run(groups=[group])
    assert len(group.sent) == len(group.heard) == sc.steps + 1
    for k, heard in enumerate(group.heard):
        sent = group.sent[max(k - delay, 0)]
        for name in heard.names():
            np.testing.assert_array_equal(heard.get(name), sent.get(name), err_msg=f"step {k}, {name}")
    if delay:  # and not the fresh one once the messages change
        assert not np.array_equal(group.heard[-1].q, group.sent[-1].q)


def test_a_delay_changes_nothing_for_a_follower_that_hears_only_the_leader():
    """A directed chain leader -> 1 -> 2 -> 3 -> 4: agent 1 gets no message, the others do."""
    chain = {"graph": {"adjacency": [[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                       "leader": [1, 0, 0, 0], "topology": None, "n": None}}
    a = Scenario(_paper(**chain)).run()
    b = Scenario(_paper(**chain, **{"simulation.message_delay": 3})).run()
    assert np.array_equal(a.q[:, 0], b.q[:, 0]) and np.array_equal(a.tau[:, 0], b.tau[:, 0])
    assert all(np.abs(a.q[:, i] - b.q[:, i]).max() > 0 for i in (1, 2, 3))


# ---------------------------------------------------------------- the sliding variable
def test_the_recorded_s_is_eq_20_of_the_controllers_inputs():
    """s = e + β sgn(ė)|ė|^α, recomputed from the consensus errors the controller reports."""
    sc = Scenario(_paper())
    group = LocalGroup(sc.follower)
    r = sc.run(groups=[group])
    d = group.state.diagnostics
    alpha, beta = sc.follower.controller.alpha, sc.follower.controller.beta
    expect = d["e"] + beta[:, None] * np.sign(d["ed"]) * np.abs(d["ed"]) ** alpha[:, None]
    np.testing.assert_allclose(r.s[-1], expect, rtol=1e-12, atol=1e-15)
    assert np.isfinite(r.s).all()


def test_sign_flips_of_s_are_counted_per_second():
    r = Scenario(_paper(**{"simulation.duration": 0.2})).run()
    flips = _reversals(r, "s")
    span = r.t[-1] - r.t[0]
    for a in range(r.s.shape[1]):
        for j in range(r.s.shape[2]):
            sg = np.sign(r.s[:, a, j])
            sg = sg[sg != 0]
            assert flips[a, j] == pytest.approx(np.count_nonzero(sg[1:] != sg[:-1]) / span)
    summary = noisesel.study.report.summarize(noisesel.sim.scenario.Results({"x": r}))
    assert np.array(summary.variants["x"].s_sign_flips_per_s) == pytest.approx(flips)


def test_a_policy_reads_its_own_noise_level_fresh_whatever_the_inbox_holds():
    """huber scales by the receiver's own ω; under a delay the inbox's own row is late, the policy's input is not."""
    from noisesel.sim.follower import build_follower

    sc = Scenario(_paper(**{"selection": {"kind": "huber"}}))
    everyone = sc.follower
    two = build_follower(sc.cfg, sc.robot, receivers=[1])  # agent 2 alone, as in an FMU
    y0 = np.tile([0.0, 1.0, -1.6, 0.0, 0.0, 0.0], (sc.n, 1)) + 0.01 * np.arange(sc.n)[:, None]
    inbox = everyone.message(everyone.start(y0, 0.0))
    inbox.q[[0, 2, 3]] += 1.0  # neighbours that disagree: Huber weights below 1, set by the noise scale
    state = two.start(y0[[1]], 0.0)
    A, b, lead = sc.graph.adjacency[0], sc.graph.b, sc.leader(0.0)
    fresh = two.act(state, inbox, A[[1]], b[[1]], lead, 0.0)[0].omega
    assert (fresh[0, [0, 2, 3]] < 1).all()
    late = inbox.copy()
    late.noise_level[1] = 50.0  # agent 2's own row, as a delayed copy of its message would hold it
    stale_own = two.act(state, late, A[[1]], b[[1]], lead, 0.0)[0].omega
    np.testing.assert_array_equal(fresh, stale_own)
    late.noise_level[0] = 50.0  # a neighbour's row does matter
    assert not np.array_equal(fresh, two.act(state, late, A[[1]], b[[1]], lead, 0.0)[0].omega)
