"""The compiled core against the Python engine, its reference: the same scenario gives the same numbers.

The core (noisesel/native/core.cpp) mirrors the Python engine operation by
operation: the same Cholesky and SPD solve (kernels.cholesky, spd_solve), the
same stage sums, Pinocchio's ABA in the convention abaInParallel uses, the
same sums in the same order.  The two agree bit for bit on these scenarios;
the tests allow 1e-12 rad over 2 s (and 1e-9 over the full 15 s) so that a
harmless reordering by a compiler does not fail them.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import noisesel
from noisesel.errors import ConfigError, DivergenceError, NumericalWarning
from noisesel.sim.scenario import Scenario

from .conftest import CONFIGS, shipped_configs

FIELDS = ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection", "isolated", "s")


def _both(cfg):
    out = {}
    for engine in ("python", "native"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            r = Scenario(noisesel.with_overrides(cfg, {"simulation.engine": engine})).run()
        assert r.engine == engine
        out[engine] = r
    return out["python"], out["native"]


def _assert_same(a, b, tol):
    for f in FIELDS:
        diff = np.abs(getattr(a, f) - getattr(b, f)).max()
        assert diff <= tol, f"{f}: {diff:.3g}"
    assert np.array_equal(a.selection == 0, b.selection == 0), "the selection histories differ"
    assert (a.links is None) == (b.links is None)
    if a.links is not None:                                   # NaN where i does not hear j, in both
        assert np.array_equal(np.isnan(a.links), np.isnan(b.links))
        assert np.nan_to_num(np.abs(a.links - b.links)).max() <= tol, "links"
    assert len(a.t) == len(b.t) and np.array_equal(a.t, b.t)


CONFIG_VARIANTS = [(p.stem, v) for p in shipped_configs()
                   for v in (noisesel.load_config(p).variant_names() or [None])]


#: the fast tier (-m "not slow") keeps the paper's scenario; the other configs are slow
CONFIG_PARAMS = [pytest.param(c, v, id=f"{c}-{v}", marks=() if (c, v) == ("paper", "with-selection") else
                              pytest.mark.slow) for c, v in CONFIG_VARIANTS]


@pytest.mark.parametrize("name,variant", CONFIG_PARAMS)
def test_every_shipped_config_runs_identically_over_2s(name, variant):
    cfg = noisesel.load_config(CONFIGS / f"{name}.toml")
    cfg = cfg.variant(variant) if variant else cfg
    a, b = _both(noisesel.with_overrides(cfg, {"simulation.duration": 2.0}))
    _assert_same(a, b, 1e-12)


@pytest.mark.slow
def test_a_64_agent_ring_runs_identically():
    from noisesel.benchmarks.harness import network

    a, b = _both(noisesel.with_overrides(network(64, "ring"), {"simulation.duration": 0.5}))
    _assert_same(a, b, 1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["with-selection", "without-selection"])
def test_the_full_paper_scenario_runs_identically(variant):
    a, b = _both(noisesel.load_config(CONFIGS / "paper.toml").variant(variant))
    _assert_same(a, b, 1e-9)


#: agent 3's joint 1 jumps to 1.0, falls to 0.15 (between the readmission levels and ξ = 0.2), then to 0.01:
#: a rule with hysteresis keeps the joint out until about 0.26-0.3 s, where eq. (16) alone readmits it at 0.18 s
HYSTERESIS_SCHEDULE = [{"t": t, "R": [[0.01, 0.01, 0.01], [0.01, 0.01, 0.01], [r, 0.08, 0.08], [0.03, 0.03, 0.03]]}
                       for t, r in ((0.0, 0.01), (0.03, 1.0), (0.08, 0.15), (0.25, 0.01))]

#: one scenario per option the core implements (also co-simulated in test_fmu_native.py)
OPTIONS = [
    {"estimator.ukf.integrator": "rk4", "estimator.ukf.substeps": 2, "simulation.plant_integrator": "euler",
     "simulation.plant_substeps": 3},
    {"estimator": {"kind": "inverse-wishart-forgetting", "forgetting": 0.95, "bias_correction": True}},
    {"estimator": {"kind": "inverse-wishart", "ukf": {"measure": "position"}}, "simulation.transmit": "estimate"},
    {"controller.bae": "variance", "controller.boundary_layer": 0.01, "controller.neighbor_acceleration": "none",
     "controller.alpha": ["7/5", "9/7", "7/5", "5/3"], "controller.kappa": [8.0, 6.0, 8.0, 7.0],
     # B^ae as a variance with these gains loses agent 3's filter in the first 0.05 s at some seeds (in both
     # engines alike; seeds 1 and 4 of the 8 tried): this option is compared on one where it runs
     "simulation.seed": 2},
    {"controller.bae": "zero", "controller.no_reference": "coast", "simulation.self_signal": "measurement"},
    {"noise.process": 1e-5, "estimator.process_noise.estimate": True},
    {"simulation.transmit": "measurement"},
    {"robot.model_mass_scale": 1.2},
    {"simulation.message_delay": 2, "selection.period": 0.002},
    {"estimator.ukf.form": "square-root"},
    {"estimator": {"kind": "inverse-wishart", "ukf": {"form": "square-root", "measure": "position",
                                                       "integrator": "rk4", "substeps": 2}},
     "simulation.transmit": "estimate"},
    {"simulation.exchange": "jacobi"},
    {"simulation.exchange": "jacobi", "simulation.message_delay": 2},
    {"selection.readmit": 0.1, "selection.period": 0.02, "noise.schedule": HYSTERESIS_SCHEDULE},
    {"selection": {"kind": "posterior-threshold", "alpha": 0.01, "period": 0.02}, "noise.schedule": HYSTERESIS_SCHEDULE},
    {"noise.distribution": {"kind": "student-t", "dof": 3.0}},
    {"noise.distribution": {"kind": "outliers", "fraction": 0.01, "scale": 10.0}},
    {"noise.distribution": {"kind": "ar1", "rho": 0.9}, "noise.quantum": 1e-3},
    {"controller.kappa_matching": True, "noise.schedule": HYSTERESIS_SCHEDULE},
    {"noise.schedule": [{"t": 0.0, "R": 0.01}, {"t": 0.05, "R": 0.5, "ramp": 0.3}], "selection.period": 0.02},
    {"faults": [{"kind": "bias", "agent": 3, "joints": [1], "t": 0.1, "offset": 0.3},
                {"kind": "drift", "agent": 1, "t": 0.05, "rate": 0.5},
                {"kind": "outliers", "agent": 2, "joints": [2], "t": 0.0, "fraction": 0.05, "scale": 10.0}]},
    {"faults": [{"kind": "stuck", "agent": 2, "joints": [1, 3], "t": 0.1},
                {"kind": "byzantine", "agent": 1, "joints": [1], "t": 0.1, "position": "0.5*sin(10*t)"},
                {"kind": "byzantine", "agent": 3, "t": 0.2, "value": 0.3, "noise_level": 0.001}],
     "simulation.message_delay": 1},
    {"selection": {"kind": "w-msr", "F": 1}},
    {"selection": {"kind": "w-msr", "F": 1, "period": 0.01}, "graph": {"topology": "complete", "n": 5,
                                                                          "leader": [1, 0, 0, 1, 0]},
     "noise.schedule": [{"t": 0.0, "R": 0.01}],
     "faults": [{"kind": "byzantine", "agent": 2, "t": 0.1, "position": "0.5*sin(10*t)"}]},
    {"selection": {"kind": "consistency", "window": 0.05}, "graph": {"topology": "complete", "n": 5,
                                                                     "leader": [1, 0, 0, 1, 0]},
     "noise.schedule": [{"t": 0.0, "R": 0.01}],
     "faults": [{"kind": "byzantine", "agent": 3, "t": 0.1, "position": "0.5*sin(10*t)"},
                {"kind": "stuck", "agent": 2, "joints": [2], "t": 0.2}]},
    {"selection": {"kind": "threshold-and-consistency", "window": 0.02, "xi": 0.2, "period": 0.01, "ratio": 2.0,
                   "quiet": 0.0},
     "noise.schedule": HYSTERESIS_SCHEDULE, "simulation.message_delay": 1,
     "faults": [{"kind": "outliers", "agent": 2, "t": 0.1, "fraction": 0.05, "scale": 10.0}]},
    {"selection": {"kind": "huber", "c": 1.0}, "noise.schedule": HYSTERESIS_SCHEDULE, "simulation.message_delay": 1,
     "faults": [{"kind": "byzantine", "agent": 3, "t": 0.1, "value": 0.3, "noise_level": 0.001}]},
]
OPTION_IDS = ["rk4-substeps-euler-plant", "forgetting-bias", "position-only", "ntsm-options", "coast-self-measured",
              "process-noise", "transmit-measurement", "model-mismatch", "message-delay", "square-root",
              "square-root-rk4-position", "jacobi", "jacobi-delay", "hysteresis", "posterior-threshold",
              "student-t", "outliers", "ar1-quantum", "kappa-matching",
              "noise-ramp", "sensor-faults", "stuck-and-byzantine-faults", "w-msr", "w-msr-k5-liar",
              "consistency-k5-liar-stuck", "consistency-and-threshold-delay", "huber-liar-delay"]


@pytest.mark.parametrize("overrides", OPTIONS, ids=OPTION_IDS)
def test_every_option_runs_identically(overrides):
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"),
                                  {"simulation.duration": 0.6, **overrides})
    a, b = _both(cfg)
    _assert_same(a, b, 1e-12)


def _panda(prior_scale):
    from .test_arms import ARMS, ring_config

    robot, pose = ARMS["panda"]
    cfg = ring_config(robot, pose, duration=0.1)
    # the feedforward as when the case was found: "auto" drops it on this ring, and the run then survives
    return noisesel.with_overrides(cfg, {"estimator.prior_scale": prior_scale, "controller.kappa": 3.0,
                                         "controller.neighbor_acceleration": "estimate"})


def test_a_divergence_and_its_repairs_are_reported_alike():
    """The issue-18 Panda with the old prior diverges in both engines: same error, same warnings before it."""
    errors, events = {}, {}
    for engine in ("python", "native"):
        with pytest.raises(DivergenceError) as exc:
            Scenario(noisesel.with_overrides(_panda(0.03), {"simulation.engine": engine})).run()
        errors[engine], events[engine] = str(exc.value), exc.value.events
    assert errors["python"] == errors["native"]
    assert [(e.agent, e.event, e.count, e.first_t) for e in events["python"]] == \
        [(e.agent, e.event, e.count, e.first_t) for e in events["native"]]
    assert sum(e.count for e in events["native"]) > 10


def test_a_config_the_core_cannot_run_falls_back_and_says_why(monkeypatch):
    from noisesel.components import control

    monkeypatch.setattr(control.NTSMConfig, "native_spec", lambda self, ctx: None)
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"),
                                  {"simulation.duration": 0.05})
    r = Scenario(cfg).run()
    assert r.engine == "python" and "controller kind 'ntsm' has no native implementation" in r.engine_note
    with pytest.raises(ConfigError, match="simulation.engine: 'native' is not possible"):
        Scenario(noisesel.with_overrides(cfg, {"simulation.engine": "native"})).run()


def test_threads_give_the_same_result():
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"),
                                  {"simulation.duration": 0.5})
    one = Scenario(cfg).run()
    two = Scenario(noisesel.with_overrides(cfg, {"robot.threads": 2})).run()
    assert one.engine == two.engine == "native"
    _assert_same(one, two, 0.0)


def test_the_cli_says_which_engine_ran_and_why(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from noisesel.cli import app
    from noisesel.components import control

    args = ["run", str(CONFIGS / "paper.toml"), "--variant", "with-selection", "--set", "simulation.duration=0.05",
            "--no-figures"]
    res = CliRunner().invoke(app, args + ["--out", str(tmp_path / "a")])
    assert res.exit_code == 0 and "(native engine)" in res.output, res.output
    monkeypatch.setattr(control.NTSMConfig, "native_spec", lambda self, ctx: None)
    res = CliRunner().invoke(app, args + ["--out", str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    assert "(python engine: controller kind 'ntsm' has no native implementation)" in " ".join(res.output.split())
