"""The headline under the counter-based noise streams against the numpy streams it was first measured on.

    python docs/examples/streams_check.py

reads every sweep of ``docs/data/sweeps/`` under the two generators: ``docs/data/sweeps/<name>/runs.csv``
(the numpy generators, before the streams changed: the runs docs/reproduction.md reads) and
``docs/data/sweeps/counter_streams/<name>/runs.csv`` (``sh docs/data/sweeps/make.sh``, today's streams),
and writes ``docs/data/streams_check.json``.

For agent 2's joint 1 over 6-8 s (the headline) and joint 2 over 8-15 s it gives, under each generator, the paired
without/with ratio (ratio of the seed means, with a BCa bootstrap CI over seeds) and the seeds where
selection is lower; then the change: the per-seed log ratio under the new streams minus the one under the
old, paired by seed, with its mean's 95 % CI (as a factor), and a Mann-Whitney test of the two per-seed
ratio samples (the seeds' realisations differ between generators, so the pairing is by label only).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
SWEEPS = ROOT / "docs" / "data" / "sweeps"
OUT = ROOT / "docs" / "data" / "streams_check.json"
METRICS = {"j1, 6-8 s": "rms_6-8s_a2_j1", "j2, 8-15 s": "rms_8-15s_a2_j2"}


def per_seed(path: Path, metric: str) -> dict[int, tuple[float, float]]:
    """seed -> (with selection, without selection) of one metric."""
    rows: dict[int, dict[str, float]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "ok":
                rows.setdefault(int(row["seed"]), {})[row["variant"]] = float(row[metric])
    return {s: (v["with-selection"], v["without-selection"]) for s, v in rows.items()
            if {"with-selection", "without-selection"} <= v.keys()}


def summary(pairs: dict[int, tuple[float, float]]) -> dict:
    w, wo = (np.array([pairs[s][i] for s in sorted(pairs)]) for i in (0, 1))
    ci = stats.bootstrap((w, wo), lambda a, b: np.mean(b) / np.mean(a), paired=True, vectorized=False,
                         confidence_level=0.95, method="BCa", rng=np.random.default_rng(20261222)).confidence_interval
    return {"with_selection": float(w.mean()), "without_selection": float(wo.mean()),
            "ratio": float(wo.mean() / w.mean()), "ratio_ci95": [float(ci.low), float(ci.high)],
            "selection_lower": f"{int(np.sum(w < wo))}/{len(w)}"}


def check(old_path: Path, new_path: Path) -> dict:
    out = {}
    for window, metric in METRICS.items():
        old, new = per_seed(old_path, metric), per_seed(new_path, metric)
        seeds = sorted(old.keys() & new.keys())
        lr_old = np.array([np.log(old[s][1] / old[s][0]) for s in seeds])
        lr_new = np.array([np.log(new[s][1] / new[s][0]) for s in seeds])
        d = lr_new - lr_old
        half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
        out[window] = {
            "metric": metric, "seeds": len(seeds), "numpy_streams": summary(old), "counter_streams": summary(new),
            "change_of_the_per_seed_ratio": {"factor": float(np.exp(d.mean())),
                                             "ci95": [float(np.exp(d.mean() - half)), float(np.exp(d.mean() + half))]},
            "mann_whitney_p": float(stats.mannwhitneyu(lr_old, lr_new).pvalue)}
    return out


def main() -> None:
    names = sorted(p.name for p in (SWEEPS / "counter_streams").iterdir()
                   if (p / "runs.csv").is_file() and (SWEEPS / p.name / "runs.csv").is_file())
    out = {"old": "docs/data/sweeps/<name>/runs.csv", "new": "docs/data/sweeps/counter_streams/<name>/runs.csv",
           "sweeps": {name: check(SWEEPS / name / "runs.csv", SWEEPS / "counter_streams" / name / "runs.csv")
                      for name in names}}
    OUT.write_text(json.dumps(out, indent=2) + "\n")
    print("| sweep | window | numpy streams | counter streams | per-seed ratio, new / old | Mann-Whitney p |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for name, windows in out["sweeps"].items():
        for window, r in windows.items():
            o, n, c = r["numpy_streams"], r["counter_streams"], r["change_of_the_per_seed_ratio"]
            print(f"| `{name}` | {window} | x{o['ratio']:.2f} [{o['ratio_ci95'][0]:.2f}, {o['ratio_ci95'][1]:.2f}] "
                  f"({o['selection_lower']}) | x{n['ratio']:.2f} [{n['ratio_ci95'][0]:.2f}, {n['ratio_ci95'][1]:.2f}] "
                  f"({n['selection_lower']}) | x{c['factor']:.2f} [{c['ci95'][0]:.2f}, {c['ci95'][1]:.2f}] | "
                  f"{r['mann_whitney_p']:.2f} |")


if __name__ == "__main__":
    main()
