"""The sensor-noise laws of noise.distribution and the position quantum noise.quantum.

Their native twins are in tests/test_native.py (OPTIONS "student-t", "outliers", "ar1-quantum") and, through the
plant FMU, tests/test_fmu_native.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import noisesel
from noisesel.config.schema import AR1Noise, GaussianNoise, OutlierNoise, StudentTNoise
from noisesel.errors import ConfigError
from noisesel.native import _native
from noisesel.sim.streams import STREAM_MEASUREMENT, noise_source

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
N_STEPS = 40_000


def _draw(law, steps: int = N_STEPS, n: int = 2, d: int = 3) -> np.ndarray:
    return noise_source(11, n, d, law).table(0, steps)


def test_the_gaussian_law_is_the_measurement_stream_bit_for_bit():
    ref = _native.streams.normals(11, STREAM_MEASUREMENT, [0, 1], 0, 3000, 3)
    assert np.array_equal(_draw(GaussianNoise(), 3000), ref)


@pytest.mark.parametrize("dof", [3.0, 5.0])
def test_student_t_has_unit_variance_heavy_tails_and_the_gaussian_signs(dof):
    x = _draw(StudentTNoise(dof=dof))
    z = _draw(GaussianNoise())
    assert np.all(np.sign(x) == np.sign(z))                         # the Gaussian part is the shared stream
    var = x.var()
    assert var == pytest.approx(1.0, rel=0.15 if dof == 3 else 0.05)  # ν = 3: the variance's estimate converges slowly
    kurt = np.mean(x**4) / var**2
    assert kurt > 4.0                                               # Gaussian: 3; t_5: 9; t_3: infinite
    q = np.quantile(np.abs(x), 0.999) / np.quantile(np.abs(z), 0.999)
    assert q > 1.15


def test_outliers_replace_the_given_fraction_at_the_given_scale():
    x, z = _draw(OutlierNoise(fraction=0.01, scale=10.0)), _draw(GaussianNoise())
    replaced = x != z
    assert replaced.mean() == pytest.approx(0.01, rel=0.1)
    assert x[replaced].std() == pytest.approx(10.0, rel=0.05)
    assert x.var() == pytest.approx(1.99, rel=0.1)


def test_ar1_is_stationary_with_the_given_correlation():
    x = _draw(AR1Noise(rho=0.9))
    lag1 = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert lag1 == pytest.approx(0.9, abs=0.01)
    assert x.var() == pytest.approx(1.0, rel=0.1)
    assert np.array_equal(x[0], _draw(GaussianNoise(), 1)[0])      # started in its stationary law: e_0 = z_0


def test_bad_laws_name_the_field():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    for over, where in (({"kind": "student-t", "dof": 2.0}, "noise.distribution.dof"),
                        ({"kind": "outliers", "fraction": 1.5}, "noise.distribution.fraction"),
                        ({"kind": "ar1", "rho": 1.0}, "noise.distribution.rho"),
                        ({"kind": "gaussian", "dof": 3}, "noise.distribution.dof"),
                        ({"kind": "cauchy"}, "noise.distribution.kind")):
        with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
            noisesel.with_overrides(cfg, {"noise.distribution": over})
    with pytest.raises(ConfigError, match=r"noise\.quantum"):
        noisesel.with_overrides(cfg, {"noise.quantum": -1e-3})


@pytest.mark.parametrize("engine", ["python", "native"])
def test_the_quantum_rounds_every_measured_position(engine):
    """With (almost) no noise the filter starts at the first measurement, which is a multiple of the quantum."""
    cfg = noisesel.load_config(CONFIGS / "paper.toml").variant("without-selection")
    cfg = noisesel.with_overrides(cfg, {"simulation.duration": 0.01, "noise.quantum": 0.05,
                                        "noise.schedule": [{"t": 0.0, "R": 1e-14}], "simulation.engine": engine})
    r = noisesel.simulate(cfg)["base"]
    k = r.q_hat[0] / 0.05
    assert np.allclose(k, np.rint(k), atol=1e-6) and not np.allclose(r.q[0] / 0.05, np.rint(r.q[0] / 0.05), atol=1e-3)


# ---------------------------------------------------------------- ramps of the schedule
RAMP = [{"t": 0.0, "R": 0.01}, {"t": 0.1, "R": [[0.01, 0.01, 0.01], [0.01, 0.01, 0.01], [0.6, 0.01, 0.01],
                                                 [0.01, 0.01, 0.01]], "ramp": 0.2}]


def test_a_ramp_is_linear_pieces_of_one_sensor_period():
    from noisesel.config.build import noise_variances

    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml"), {"noise.schedule": RAMP})
    times, R = noise_variances(cfg, 4, 3)
    assert len(times) == 1 + 200 + 1 and times[1] == 0.1 and times[-1] == pytest.approx(0.3)
    mid = R[1:-1, 2, 0]
    assert np.allclose(np.diff(mid), (0.6 - 0.01) / 200) and mid[0] == pytest.approx(0.01 + 0.59 / 400)
    assert np.allclose(R[1:, 0], 0.01) and R[-1, 2, 0] == 0.6


def test_a_ramp_is_detected_from_where_it_crosses_xi():
    cfg = noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection")
    cfg = noisesel.with_overrides(cfg, {"noise.schedule": RAMP, "simulation.duration": 0.5})
    r = noisesel.simulate(cfg)["base"]
    from noisesel.study.report import detection_delays

    (d,) = [d for d in detection_delays(r, [0.2, 0.2, 0.2]) if (d.agent, d.joint) == (3, 1)]
    crossing = 0.1 + 0.2 * (0.2 - 0.01) / 0.59                         # where the true variance passes ξ
    assert d.direction == "up" and d.t_step == pytest.approx(crossing, abs=1.5e-3) and d.delay is not None
    k = np.searchsorted(r.t, 0.2)
    assert 0.01 < r.R_true[k, 2, 0] < 0.6                               # recorded mid-ramp


def test_bad_ramps_name_the_phase():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    with pytest.raises(ConfigError, match=r"noise\.schedule\[0\]\.ramp"):
        noisesel.with_overrides(cfg, {"noise.schedule": [{"t": 0.0, "R": 0.01, "ramp": 1.0}]})
    with pytest.raises(ConfigError, match=r"noise\.schedule\[1\]\.ramp: = 3 s ends after the next phase"):
        noisesel.with_overrides(cfg, {"noise.schedule[1].ramp": 3.0})
    with pytest.raises(ConfigError, match=r"noise\.schedule\[1\]\.ramp"):
        noisesel.with_overrides(cfg, {"noise.schedule[1].ramp": -1.0})
