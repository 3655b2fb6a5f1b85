"""The CUSUM on the innovation squares (noisesel.model.cusum) and the selection that reads its alarm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import noisesel
from noisesel.errors import ConfigError
from noisesel.model.cusum import (
    cusum_delay_steps,
    cusum_drift,
    cusum_indifference,
    cusum_init,
    cusum_step,
)

ROOT = Path(__file__).resolve().parents[1]


def _run(R: np.ndarray, level=0.2, ratio=1.5, threshold=8.0, hph=0.0, seed=1):
    """Alarms of the CUSUM over innovations of variance ``hph + R[k]`` (one channel per column)."""
    rng = np.random.default_rng(seed)
    K, d = R.shape
    s = cusum_init(1, d)
    alarms = np.empty((K, d))
    lvl = np.full(d, level)
    for k in range(K):
        nu = rng.standard_normal((1, d)) * np.sqrt(hph + R[k])
        s = cusum_step(s, nu, np.full((1, d), hph), lvl, ratio, threshold)
        alarms[k] = s.alarm[0]
    return alarms


def test_the_drift_changes_sign_at_the_indifference_level():
    for hph in (0.0, 0.02):
        star = cusum_indifference(0.2, 1.5, hph)
        assert cusum_drift(star, 0.2, 1.5, hph) == pytest.approx(0.0, abs=1e-12)
        assert cusum_drift(0.9 * star, 0.2, 1.5, hph) < 0 < cusum_drift(1.1 * star, 0.2, 1.5, hph)
    assert cusum_indifference(0.2, 1.5) == pytest.approx(0.2 * 2 * np.log(1.5) / (1.5 - 1 / 1.5))


@pytest.mark.parametrize("ratio_to_level", [1.5, 2.0, 5.0])
def test_the_median_delay_is_walds_approximation(ratio_to_level):
    """400 channels start below the level and step above it: the median samples to the alarm lie within 15 % of
    h / E[ℓ] + 1."""
    K0, K1, d = 400, 600, 400
    R = np.concatenate([np.full((K0, d), 0.01), np.full((K1, d), 0.2 * ratio_to_level)])
    alarms = _run(R)
    assert not alarms[:K0].any()                           # no false alarm far below the level
    first = np.argmax(alarms[K0:] > 0, axis=0)
    assert alarms[K0:].any(axis=0).all()
    predicted = cusum_delay_steps(0.2 * ratio_to_level, 0.2, 1.5, 8.0)
    assert np.median(first + 1) == pytest.approx(predicted, rel=0.15)


def test_the_alarm_clears_once_the_noise_falls_back():
    d = 200
    R = np.concatenate([np.full((300, d), 1.0), np.full((700, d), 0.01)])
    alarms = _run(R)
    assert alarms[299].all() and not alarms[-1].any()      # raised during the step, cleared after it
    # a state is left only on evidence: no channel flips back and forth within the step
    assert (np.diff(alarms[:300], axis=0) >= 0).all()


def test_at_the_level_the_state_lasts_about_h_squared_over_the_variance_of_the_llr():
    """At R = R* the drift is zero and the evidence is a reflected random walk, which first exceeds h after about
    h² / Var ℓ samples: the alarm changes about once per that many samples, never per sample."""
    d, K, ratio, h, level = 100, 2000, 1.5, 8.0, 0.2
    star = cusum_indifference(level, ratio)
    changes = np.abs(np.diff(_run(np.full((K, d), star)), axis=0)).sum(axis=0)
    var_llr = 0.5 * (star * (ratio - 1 / ratio) / level) ** 2        # Var[½ ν² (1/s₀ − 1/s₁)], ν² = R* χ²₁
    predicted = K / (h * h / var_llr)
    assert 0.5 * predicted <= np.median(changes) <= 1.2 * predicted


# ---------------------------------------------------------------- the component
def _paper(**sets):
    cfg = noisesel.load_config(ROOT / "configs" / "paper.toml").variant("with-selection")
    return noisesel.with_overrides(cfg, sets)


def test_cusum_selection_needs_the_estimators_alarm():
    with pytest.raises(ConfigError, match="estimator.cusum"):
        _paper(**{"selection": {"kind": "cusum"}})
    with pytest.raises(ConfigError, match="cusum.level"):
        _paper(**{"selection": {"kind": "cusum"}, "estimator.cusum": {"level": [0.2, 0.2]}})
    with pytest.raises(ConfigError, match="ratio"):
        _paper(**{"selection": {"kind": "cusum"}, "estimator.cusum": {"ratio": 1.0}})


def test_the_alarm_policy_drops_only_alarmed_joints():
    from noisesel.components.selection import CusumConfig
    from noisesel.components.testing import reference_contexts

    ctx, _ = reference_contexts()
    pol = CusumConfig().build(ctx)
    omega = np.array([[0.1, 0.3], [0.05, 0.01]])
    alarm = np.array([[0.0, 1.0], [1.0, 0.0]])
    w = pol.weights(omega, np.ones((1, 2)), [0], signals={"noise_alarm": alarm})
    assert w[0].tolist() == [[0.9, 0.0], [0.0, 0.99]]


def test_the_paper_scenario_with_the_cusum():
    """The step of agent 3's joint 1 to 1.0 at 6 s is caught at the first selection update after it, and the joint
    is readmitted after it ends at 8 s; the run goes to the Python engine (its messages carry the alarm)."""
    cfg = _paper(**{"selection": {"kind": "cusum"}, "estimator.cusum": {"level": 0.2},
                    "noise.schedule[0].R": [[0.01] * 3] * 4,
                    "noise.schedule[1].R": [[0.01] * 3, [0.01] * 3, [1.0, 0.01, 0.01], [0.01] * 3],
                    "noise.schedule[2].R": [[0.01] * 3] * 4, "simulation.duration": 8.6})
    res = noisesel.simulate(cfg)["base"]
    assert res.engine == "python"
    t, out = np.asarray(res.t), np.asarray(res.selection)[:, 2, 0] == 0
    assert np.isclose(t[np.argmax(out)], 6.1)                       # the first update after the step
    assert not out[(t > 1.0) & (t < 6.0)].any() and not out[t >= 8.5].any()
    others = np.asarray(res.selection)[:, [0, 1, 3], :] == 0
    assert not others[t > 1.0].any()                                # no false alarm at R = ξ / 20


@pytest.mark.slow
def test_cosimulated_python_fmus_carry_the_alarm_like_the_in_process_run(tmp_path):
    """The followers exported as (Python) FMUs send the alarm beside ω; with the step made to happen at 0.3 s, the
    co-simulation selects as simulate() does, to 1e-9."""
    from noisesel.fmu.master import cosimulate, export_all

    cfg = noisesel.with_overrides(noisesel.load_config(ROOT / "configs" / "paper.toml"), {
        "selection": {"kind": "cusum", "period": 0.05}, "estimator.cusum": {"level": 0.2},
        "noise.schedule[1].t": 0.3, "noise.schedule[2].t": 0.6, "simulation.duration": 0.6})
    ref = noisesel.simulate(cfg, variants=["with-selection"])["with-selection"]
    assert (np.asarray(ref.selection)[:, 2, 0] == 0).any()                # the alarm was raised in this run
    export_all(cfg.variant("with-selection"), tmp_path, "auto")            # Python FMUs: the core has no CUSUM
    co = cosimulate(cfg, variants=["with-selection"], fmu_dir=tmp_path)["with-selection"]
    assert np.abs(co.selection - ref.selection).max() <= 1e-9
    assert np.abs(co.tau - ref.tau).max() <= 1e-9
