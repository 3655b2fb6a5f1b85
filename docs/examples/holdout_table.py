"""The holdout replication of docs/reproduction.md: the headline, and study 0's paper regime, on seeds 33-96
beside seeds 1-32.

    python docs/examples/holdout_table.py

Inputs (each made by the command in its make.sh): docs/data/sweeps/baseline and holdout_baseline (the
paper scenario, seeds 1-32 and 33-96), docs/data/studies/comparators_mismatch (its c = 1 cell, seeds 1-32)
and comparators_holdout (seeds 33-96).  Each cell: the mean of a, the mean of b, the ratio a/b (how many
times lower b is), and the seeds where b was lower.
"""

from __future__ import annotations

import csv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data"
METRICS = [("rms_6-8s_a2_j1", "agent 2, j1, 6–8 s"), ("rms_8-15s_a2_j2", "agent 2, j2, 8–15 s")]


def _runs(folder: str, cell: dict) -> dict:
    with open(DATA / folder / "runs.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "ok"
                and all(r.get(f"grid:{k}") == v for k, v in cell.items())]
    return {(r["variant"], int(r["seed"])): r for r in rows}


def _pair(runs: dict, a: str, b: str, metric: str) -> str:
    seeds = sorted(s for (v, s) in runs if v == a and (b, s) in runs)
    xa = [float(runs[(a, s)][metric]) for s in seeds]
    xb = [float(runs[(b, s)][metric]) for s in seeds]
    ma, mb = sum(xa) / len(xa), sum(xb) / len(xb)
    lower = sum(y < x for x, y in zip(xa, xb))
    return f"{ma:.4f} / {mb:.4f} (×{ma / mb:.2f}, {lower}/{len(seeds)})"


def main() -> None:
    sets = [("the headline: without / with selection", "without-selection", "with-selection",
             ("sweeps/baseline", {}), ("sweeps/holdout_baseline", {})),
            ("study 0: measured q + selection / filtered q, every neighbour", "with-selection", "filtered-all",
             ("studies/comparators_mismatch", {"robot.model_mass_scale": "1.0"}), ("studies/comparators_holdout", {})),
            ("study 0: filtered q, every neighbour / filtered q + selection", "filtered-all", "filtered-selection",
             ("studies/comparators_mismatch", {"robot.model_mass_scale": "1.0"}), ("studies/comparators_holdout", {}))]
    print("| comparison (a / b) | error | seeds 1–32 | seeds 33–96 (holdout) |")
    print("| --- | --- | ---: | ---: |")
    for title, a, b, first, hold in sets:
        r1, r2 = _runs(*first), _runs(*hold)
        for metric, label in METRICS:
            print(f"| {title} | {label} | {_pair(r1, a, b, metric)} | {_pair(r2, a, b, metric)} |")


if __name__ == "__main__":
    main()
