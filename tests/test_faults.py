"""Sensor and agent faults (the ``faults`` list, noisesel.sim.faults): validation, what each kind does, and the
two engines on the same numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import noisesel
from noisesel.errors import ConfigError
from noisesel.sim.faults import Faults, first_sample
from noisesel.sim.streams import noise_source

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"


def _paper(faults, **sets):
    cfg = noisesel.load_config(PAPER).variant("with-selection")
    return noisesel.with_overrides(cfg, {"faults": faults, "simulation.duration": 0.4, **sets})


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("fault, where", [
    ({"kind": "bias", "agent": 5, "t": 0.1}, "faults[0].agent"),
    ({"kind": "bias", "agent": 0, "t": 0.1}, "faults[0].agent"),
    ({"kind": "drift", "agent": 2, "joints": [4], "t": 0.1}, "faults[0].joints"),
    ({"kind": "drift", "agent": 2, "joints": [1, 1], "t": 0.1}, "faults[0].joints"),
    ({"kind": "stuck", "agent": 2, "t": 0.4}, "faults[0].t"),
    ({"kind": "stuck", "agent": 2, "t": -1}, "faults[0].t"),
    ({"kind": "outliers", "agent": 2, "t": 0.1, "fraction": 0.0}, "faults[0].fraction"),
    ({"kind": "byzantine", "agent": 2, "t": 0.1, "position": "__import__('os').system('true')"},
     "faults[0].position"),
    ({"kind": "byzantine", "agent": 2, "t": 0.1, "position": "1/(t-0.2)"}, "faults[0].position"),
    ({"kind": "byzantine", "agent": 2, "t": 0.1, "position": "exp(" * 30 + "t" + ")" * 30}, "faults[0].position"),
    ({"kind": "byzantine", "agent": 2, "t": 0.1, "value": [0.1, 0.2]}, "faults[0].value"),
    ({"kind": "byzantine", "agent": 2, "t": 0.1, "noise_level": 1.0}, "faults[0].noise_level"),
    ({"kind": "sticky", "agent": 2, "t": 0.1}, "faults[0]"),
])
def test_a_bad_fault_is_an_error_naming_its_field(fault, where):
    with pytest.raises(ConfigError) as exc:
        _paper([fault])
    assert any(p.where.startswith(where) for p in exc.value.problems), exc.value.problems


def test_validate_exits_2_and_names_the_fault(tmp_path):
    from typer.testing import CliRunner

    from noisesel.cli import app

    path = tmp_path / "bad.toml"
    path.write_text(f'extends = "{PAPER.as_posix()}"\n[[faults]]\nkind = "bias"\nagent = 7\nt = 1.0\n')
    res = CliRunner().invoke(app, ["validate", str(path)])
    assert res.exit_code == 2 and "faults[0].agent" in res.output and "Traceback" not in res.output


# ---------------------------------------------------------------- what each kind does
class _F:
    def __init__(self, **kw):
        self.joints, self.value, self.position = None, None, "0"
        self.__dict__.update(kw)

    def lie(self):
        from noisesel.expr import parse_time_function

        return parse_time_function(self.position)


def test_bias_and_drift_add_to_the_position_error_from_the_first_sample_on():
    h = 1e-3
    f = Faults([_F(kind="bias", agent=2, joints=[1], t=0.0105, offset=0.3),
                _F(kind="drift", agent=1, joints=[2, 3], t=0.0, rate=0.05)], n=3, m=3, h=h, seed=1, K=100)
    assert first_sample(0.0105, h) == 11 and first_sample(0.011, h) == 11
    noise = noise_source(1, 3, 6, std=0.0, sensor_rows=f.sensor_rows(range(3)), h=h)  # the faults alone
    for k in (10, 11, 50):
        e = noise.sample(k)
        assert e[1, 0] == (0.3 if k >= 11 else 0.0)
        assert np.allclose(e[0, 1:3], 0.05 * k * h) and not e[0, [0, 3, 4, 5]].any() and not e[2].any()


def test_outliers_replace_the_given_fraction_at_the_given_scale():
    f = Faults([_F(kind="outliers", agent=1, joints=[1], t=0.0, fraction=0.2, scale=10.0)], n=1, m=1, h=1e-3,
               seed=3, K=20000)
    e = noise_source(3, 1, 2, std=0.1, sensor_rows=f.sensor_rows([0])).table(0, 20000)[:, 0]
    sound = noise_source(3, 1, 2, std=0.1).table(0, 20000)[:, 0]
    hit = e[:, 0] != sound[:, 0]
    assert abs(hit.mean() - 0.2) < 0.01 and np.array_equal(e[:, 1], sound[:, 1])  # positions only
    assert np.std(e[hit, 0]) == pytest.approx(1.0, rel=0.05)                # 10 σ with σ = 0.1


def test_stuck_holds_the_reading_of_the_start_sample():
    f = Faults([_F(kind="stuck", agent=1, joints=[2], t=0.002)], n=2, m=2, h=1e-3, seed=1, K=10)
    ys = []
    for k in range(6):
        y = np.full((2, 4), float(k))
        f.hold(k, y)
        ys.append(y)
    assert [y[0, 1] for y in ys] == [0, 1, 2, 2, 2, 2] and [y[0, 0] for y in ys] == [0, 1, 2, 3, 4, 5]
    assert [y[1, 1] for y in ys] == [0, 1, 2, 3, 4, 5]


def test_a_byzantine_agent_sends_the_truth_plus_its_lie_or_a_fixed_value():
    h = 1e-3
    f = Faults([_F(kind="byzantine", agent=1, joints=[1], t=0.0, noise_level=0.01, position="0.5*sin(10*t)"),
                _F(kind="byzantine", agent=2, t=0.005, noise_level=0.02, value=0.7)], n=3, m=2, h=h, seed=1, K=10)
    q, v = np.full((3, 2), 0.1), np.full((3, 2), -0.2)
    for k in (3, 6):
        out = [np.zeros((3, 2)), np.zeros((3, 2)), np.full((3, 2), 0.005)]
        f.lie(k, q, v, *out)
        t = k * h
        assert out[0][0, 0] == pytest.approx(0.1 + 0.5 * np.sin(10 * t))
        assert out[1][0, 0] == pytest.approx(-0.2 + 5 * np.cos(10 * t), rel=1e-4)   # a central difference
        assert out[2][0].tolist() == [0.01, 0.005] and out[0][0, 1] == 0.0           # joint 2 honest
        assert out[0][1].tolist() == ([0.7, 0.7] if k >= 5 else [0.0, 0.0])
        assert out[2][1].tolist() == ([0.02, 0.02] if k >= 5 else [0.005, 0.005])
        assert not out[0][2].any()


# ---------------------------------------------------------------- in the engines
EVERY_FAULT = {
    "bias": [{"kind": "bias", "agent": 3, "joints": [1], "t": 0.1, "offset": 0.3}],
    "drift": [{"kind": "drift", "agent": 1, "t": 0.05, "rate": 0.5}],
    "outliers": [{"kind": "outliers", "agent": 2, "joints": [2], "t": 0.0, "fraction": 0.05, "scale": 10.0}],
    "stuck": [{"kind": "stuck", "agent": 2, "joints": [1, 3], "t": 0.1}],
    "stuck-at-0": [{"kind": "stuck", "agent": 4, "t": 0.0}],
    "byzantine": [{"kind": "byzantine", "agent": 1, "joints": [1], "t": 0.1, "position": "0.5*sin(10*t)"}],
    "byzantine-fixed": [{"kind": "byzantine", "agent": 3, "t": 0.2, "value": [0.3, 1.0, -1.5],
                         "noise_level": 0.001}],
    "all": [{"kind": "bias", "agent": 3, "joints": [1], "t": 0.1, "offset": 0.3},
            {"kind": "stuck", "agent": 3, "joints": [2], "t": 0.15},
            {"kind": "byzantine", "agent": 2, "joints": [3], "t": 0.12, "position": "0.1*t"}],
}


CASES = [(name, {}) for name in EVERY_FAULT] + [(name, {"simulation.message_delay": 3}) for name in ("byzantine", "all")]


@pytest.mark.parametrize("name, extra", CASES, ids=[n + ("-delay-3" if e else "") for n, e in CASES])
def test_every_fault_runs_bit_for_bit_in_both_engines(name, extra):
    from noisesel.sim.native import available

    if not available():
        pytest.skip("the compiled core is not built")
    cfg = _paper(EVERY_FAULT[name], **extra)
    py = noisesel.simulate(noisesel.with_overrides(cfg, {"simulation.engine": "python"}))["base"]
    nat = noisesel.simulate(noisesel.with_overrides(cfg, {"simulation.engine": "native"}))["base"]
    clean = noisesel.simulate(_paper([], **{"simulation.engine": "native", **extra}))["base"]
    assert py.engine == "python" and nat.engine == "native"
    for signal in ("q", "qd", "q_hat", "tau", "noise_level", "selection"):
        assert np.array_equal(getattr(py, signal), getattr(nat, signal)), signal
    assert not np.array_equal(nat.tau, clean.tau)                          # the fault did act


def test_a_biased_sensor_moves_the_estimate_not_the_noise_level_or_the_truth():
    """Agent 3's joint 1 reads 0.3 rad high from 0.1 s on: its filter follows the reading, its ω stays that of its
    noise, and the recorded truth is the plant's."""
    cfg = _paper([{"kind": "bias", "agent": 3, "joints": [1], "t": 0.1, "offset": 0.3}],
                 **{"simulation.duration": 1.0})
    res = noisesel.simulate(cfg)["base"]
    clean = noisesel.simulate(_paper([], **{"simulation.duration": 1.0}))["base"]
    t = np.asarray(res.t)
    late = t > 0.6
    gap = (np.asarray(res.q_hat) - np.asarray(res.q))[late, 2, 0]
    assert np.median(gap) == pytest.approx(0.3, abs=0.05)                 # the estimate follows the bias
    ratio = np.asarray(res.noise_level)[late, 2, 0] / np.asarray(clean.noise_level)[late, 2, 0]
    assert 0.5 < np.median(ratio) < 2.0                                    # ω does not see it


def test_the_system_refuses_the_faults_its_fmus_do_not_model(tmp_path):
    from noisesel.fmu.ssp import system_config

    with pytest.raises(ConfigError, match="faults\\[0\\].kind"):
        system_config(_paper(EVERY_FAULT["stuck"]))
    vcfg, _ = system_config(_paper(EVERY_FAULT["bias"]))                   # the sensor faults are in its tables
    assert vcfg.faults[0].kind == "bias"


def test_a_liar_with_a_low_noise_level_is_kept_by_the_papers_rule_and_pulls_its_neighbours():
    """Agent 1 reports ω = 0.01 and q + 0.5 sin(10 t) on joint 1 from 0.5 s: eq. (16) keeps it, and agent 2's
    error on that joint grows against the honest run, while agent 1's own tracking is as before."""
    lie = [{"kind": "byzantine", "agent": 1, "joints": [1], "t": 0.5, "noise_level": 0.01,
            "position": "0.5*sin(10*t)"}]
    sets = {"simulation.duration": 2.0}
    res = noisesel.simulate(_paper(lie, **sets))["base"]
    clean = noisesel.simulate(_paper([], **sets))["base"]
    t = np.asarray(res.t)
    late = t > 1.0
    assert (np.asarray(res.selection)[late, 0, 0] > 0).all()               # never dropped
    err = lambda r, a: np.sqrt(np.mean((np.asarray(r.q)[late, a, 0] - np.asarray(r.q_leader)[late, 0]) ** 2))
    assert err(res, 1) > 2.0 * err(clean, 1)
