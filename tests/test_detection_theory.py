"""The window estimator's statistics against simulation (docs/theory.md, "Detection from the window statistics").

- the median delays of study 3 (docs/data/studies/detection, 32 seeds per cell) against the crossing of the
  window's mean, in every cell;
- the χ²_N law of ω against a direct simulation of the recursion (eqs. 11-12 over a window) on white noise.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from noisesel.model.noise import InverseWishart, window_crossing_steps, window_exceed_probability

DATA = Path(__file__).resolve().parents[1] / "docs" / "data" / "studies" / "detection" / "runs.csv"


def test_the_window_mean_predicts_every_median_delay_of_study_3_within_15_percent():
    cells: dict[tuple[int, float], list[float]] = {}
    for r in csv.DictReader(open(DATA)):
        key = (int(r["grid:estimator.window"]), float(r["grid:noise.schedule[1].R[2][0]"]))
        cells.setdefault(key, []).append(float(r["delay_a3_j1_up_4s"]))
    assert len(cells) == 20
    for (window, R), delays in cells.items():
        # the shipped estimator: ε₀ = 1, p = 1, Φ₀ = 3 × 0.01 (the first phase's variance); h = 1 ms, ξ = 0.2
        k = window_crossing_steps(0.2, 0.01, R, window=window, prior_shape=1.0, p=1.0, prior_scale=0.03)
        assert len(delays) == 32
        assert k * 1e-3 == pytest.approx(np.median(delays), rel=0.15), (window, R)


def test_the_chi2_law_of_a_full_window_matches_the_recursion():
    """P(ω > c) over 4000 independent full windows of white noise, against the formula: inside a 99.9 % band."""
    rng = np.random.default_rng(7)
    window, r, shape0, p, phi0 = 50, 0.18, 1.0, 1.0, 0.03
    est = InverseWishart(prior_shape=shape0, prior_scale=np.array([phi0]), p=p, memory="window", window=window)
    n = 4000
    state = est.init(n, 1)
    for _ in range(window):
        state = est.step(state, rng.normal(0.0, np.sqrt(r), size=(n, 1)))
    omega = est.estimate(state)[:, 0]
    for level in (0.15, 0.2, 0.25):
        pred = window_exceed_probability(level, r, window=window, prior_shape=shape0, p=p, prior_scale=phi0)
        frac = float(np.mean(omega > level))
        assert abs(frac - pred) < 3.3 * np.sqrt(pred * (1 - pred) / n) + 1e-3, (level, frac, pred)
    assert window_crossing_steps(0.01, 0.02, 0.3, window=window, prior_shape=shape0, p=p, prior_scale=phi0) == 0.0
    assert window_crossing_steps(0.5, 0.01, 0.3, window=window, prior_shape=shape0, p=p, prior_scale=phi0) == np.inf


def test_the_detection_curves_table_is_what_its_data_give():
    """docs/data/studies/detection_curves/cells.csv is recomputed from the runs it stores (runs.npz), with the
    prediction of each cell; the study's statement (70 of the 72 cells inside the 95 % interval) holds."""
    import importlib.util

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("detection_curves", root / "docs" / "examples" / "detection_curves.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rows = mod.cells()
    stored = list(csv.DictReader(open(root / "docs" / "data" / "studies" / "detection_curves" / "cells.csv")))
    assert len(rows) == len(stored) == 72
    for new, old in zip(rows, stored):
        for key in ("rate", "rate_predicted", "rate_ci95_low", "rate_ci95_high"):
            assert float(new[key]) == pytest.approx(float(old[key]), rel=1e-9, abs=1e-12), (old["window"], key)
    assert sum(r["inside_ci"] for r in rows) == 70
