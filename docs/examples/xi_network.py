"""Study 1 (the threshold ξ) read network-wide: docs/study.md, section 1, "Network-wide".

    python docs/examples/xi_network.py

Reads docs/data/studies/xi/runs.csv (configs/studies/xi.toml) and prints, per policy and ξ, the mean over the
32 seeds of the network RMS error (the honest agents 2 and 4, every joint; runs.csv predates the sweep's own
network columns, so it is formed here from the per-agent-joint RMS) over 6–8 and 8–15 s, and agent 2's joints 1
and 2 over 8–15 s; then connectivity-preserving at ξ = 0.02 against ξ = 0.05, paired by seed.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "docs" / "data" / "studies" / "xi" / "runs.csv"
HONEST = (2, 4)


def network(r: dict, window: str) -> float:
    return float(np.sqrt(np.mean([float(r[f"rms_{window}_a{a}_j{j}"]) ** 2 for a in HONEST for j in (1, 2, 3)])))


def main() -> None:
    rows = [r for r in csv.DictReader(open(DATA)) if r["variant"] == "with-selection"]
    cells: dict[tuple[str, str], dict[str, dict]] = {}
    for r in rows:
        cells.setdefault((r["grid:selection.kind"], r["grid:selection.xi"]), {})[r["seed"]] = r
    print("| policy | ξ | finished | network, 6–8 s | network, 8–15 s | agent 2, j1, 8–15 s | agent 2, j2, 8–15 s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for (kind, xi), runs in sorted(cells.items(), key=lambda kv: (kv[0][0], float(kv[0][1]))):
        ok = [r for r in runs.values() if r["status"] == "ok"]
        if not ok:
            print(f"| `{kind}` | {xi} | 0/{len(runs)} | — | — | — | — |")
            continue
        cols = [np.mean([network(r, "6-8s") for r in ok]), np.mean([network(r, "8-15s") for r in ok]),
                np.mean([float(r["rms_8-15s_a2_j1"]) for r in ok]), np.mean([float(r["rms_8-15s_a2_j2"]) for r in ok])]
        print(f"| `{kind}` | {xi} | {len(ok)}/{len(runs)} | " + " | ".join(f"{c:.4f}" for c in cols) + " |")
    a, b = cells[("connectivity-preserving", "0.02")], cells[("connectivity-preserving", "0.05")]
    print("\nconnectivity-preserving, ξ = 0.02 against ξ = 0.05 (seeds where 0.02 was higher):")
    for label, f in (("network, 8–15 s", lambda r: network(r, "8-15s")),
                     ("agent 2, j1, 8–15 s", lambda r: float(r["rms_8-15s_a2_j1"])),
                     ("agent 2, j2, 8–15 s", lambda r: float(r["rms_8-15s_a2_j2"]))):
        x = np.array([f(a[s]) for s in a]); y = np.array([f(b[s]) for s in a])
        print(f"  {label}: {x.mean():.4f} against {y.mean():.4f}, ×{x.mean() / y.mean():.2f}, {(x > y).sum()}/{len(x)}")


if __name__ == "__main__":
    main()
