"""Every "no effect" claim of docs/study.md and docs/reproduction.md, tested as a claim of no effect.

    python docs/examples/equivalence.py          # writes docs/data/studies/equivalence.json, prints a table

Each claim compares two sets of runs of the same seeds: two cells of one study (a one-step delay against
none), two variants of one cell (selection below the threshold against none), or two sweeps of
docs/data/sweeps/ (an ablation against the baseline).  On the endpoints the claim is about (agent 2's RMS
error on joint 1 over 6–8 s and on joint 2 over 8–15 s), for the variant it is about, it reports

- the ratio of means b/a over the seeds both finished, and the seeds where b was lower;
- the two-sided Wilcoxon signed-rank p (an effect), Holm-corrected over every row of the table;
- the TOST p that b/a lies within [1/1.05, 1.05] (two one-sided t-tests on the seeds' log ratios;
  noisesel.study.sweep.tables.tost_ratio), Holm-corrected over every row;
- the verdict: "equivalent" (TOST p < 0.05 after correction), "different" (Wilcoxon p < 0.05 after
  correction, and not equivalent), or "inconclusive".

The inputs are the committed runs.csv files; nothing is simulated.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from noisesel.study.sweep.tables import EQUIVALENCE_MARGIN, holm, tost_ratio

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data"
ENDPOINTS = ("rms_6-8s_a2_j1", "rms_8-15s_a2_j2")

#: (claim, where it is made, (folder, grid key or None, value, variant) for a, the same for b[, metrics])
CLAIMS = [
    ("a one-step message delay changes nothing measurable", "study.md, message delay",
     ("studies/message_delay", "simulation.message_delay", "0", "with-selection"),
     ("studies/message_delay", "simulation.message_delay", "1", "with-selection")),
    ("true process noise up to 1e-5 state²/s changes nothing", "study.md, process noise",
     ("studies/process_noise", "noise.process", "0.0", "with-selection"),
     ("studies/process_noise", "noise.process", "1e-05", "with-selection")),
    ("the jacobi exchange changes little", "study.md, the exchange",
     ("studies/exchange", "simulation.exchange", "ordered", "with-selection"),
     ("studies/exchange", "simulation.exchange", "jacobi", "with-selection")),
    ("the square-root filter gives the covariance filter's errors", "study.md, the filter's form",
     ("studies/filter_form", "estimator.ukf.form", "covariance", "with-selection"),
     ("studies/filter_form", "estimator.ukf.form", "square-root", "with-selection")),
    ("B^ae = 0 changes little", "reproduction.md, ablations",
     ("sweeps/baseline", None, None, "with-selection"), ("sweeps/bae_zero", None, None, "with-selection")),
    ("RK4 in the filter changes little", "reproduction.md, ablations",
     ("sweeps/baseline", None, None, "with-selection"), ("sweeps/rk4", None, None, "with-selection")),
    ("the window IW tracks the oracle filter", "study.md, estimators",
     ("studies/estimators", "estimator.kind", "oracle", "with-selection"),
     ("studies/estimators", "estimator.kind", "inverse-wishart-window", "with-selection")),
    ("below the threshold (R = 0.5 ξ) selection does nothing", "study.md, the noise ratio",
     ("studies/noise_ratio", "noise.schedule[1].R[2][0]", "0.1", "without-selection"),
     ("studies/noise_ratio", "noise.schedule[1].R[2][0]", "0.1", "with-selection"), ("rms_6-12s_a2_j1",)),
]


def _runs(folder: str, key, value, variant) -> dict[int, dict]:
    with open(DATA / folder / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for r in rows:
        if r["variant"] != variant or (key is not None and r[f"grid:{key}"] != value):
            continue
        out[int(r["seed"])] = r
    if not out:
        raise SystemExit(f"{folder}: no runs of variant {variant!r} with {key} = {value!r}")
    return out


def _column(r: dict, metric: str) -> str:
    """``metric``, or the same window cut short by a shorter study (8-15s -> 8-10s in a 10 s sweep)."""
    if metric in r:
        return metric
    m = re.fullmatch(r"rms_(\d+)-\d+s_(a\d+_j\d+)", metric)
    found = [c for c in r if m and re.fullmatch(rf"rms_{m.group(1)}-\d+s_{m.group(2)}", c)]
    return found[0] if found else metric


def _value(r: dict, metric: str) -> float:
    if r["status"] != "ok":
        return math.nan
    try:
        return float(r[_column(r, metric)])
    except (KeyError, ValueError):
        return math.nan


def rows() -> list[dict]:
    out = []
    for claim, where, a, b, *own in CLAIMS:
        ra, rb = _runs(*a), _runs(*b)
        seeds = sorted(set(ra) & set(rb))
        for metric in (own[0] if own else ENDPOINTS):
            xa = np.array([_value(ra[s], metric) for s in seeds])
            xb = np.array([_value(rb[s], metric) for s in seeds])
            ok = np.isfinite(xa) & np.isfinite(xb)
            xa, xb = xa[ok], xb[ok]
            d = xb - xa
            p = float(wilcoxon(d).pvalue) if np.any(d != 0) else math.nan
            out.append({"claim": claim, "where": where, "a": " ".join(str(x) for x in a if x is not None),
                        "b": " ".join(str(x) for x in b if x is not None),
                        "metric": _column(next(iter(ra.values())), metric), "n": int(ok.sum()),
                        "not_finished": int(len(seeds) - ok.sum()), "mean_a": float(xa.mean()),
                        "mean_b": float(xb.mean()), "ratio_b_over_a": float(xb.mean() / xa.mean()),
                        "b_lower": int((d < 0).sum()), "wilcoxon_p": p, "tost_p": tost_ratio(xa, xb)})
    for name in ("wilcoxon_p", "tost_p"):
        for r, q in zip(out, holm([r[name] for r in out])):
            r[f"{name}_holm"] = float(q)
    for r in out:
        r["verdict"] = ("equivalent" if r["tost_p_holm"] < 0.05 else
                        "different" if r["wilcoxon_p_holm"] < 0.05 else "inconclusive")
    return out


def main() -> None:
    table = rows()
    doc = {"margin": EQUIVALENCE_MARGIN, "endpoints": list(ENDPOINTS), "rows": table,
           "command": "python docs/examples/equivalence.py"}
    dest = DATA / "studies" / "equivalence.json"
    dest.write_text(json.dumps(doc, indent=1) + "\n")
    print("| claim | endpoint | b / a | b lower | Wilcoxon p (Holm) | TOST p, ±5 % (Holm) | verdict |")
    print("| --- | --- | ---: | ---: | ---: | ---: | --- |")
    for r in table:
        print(f"| {r['claim']} | {r['metric'].removeprefix('rms_').replace('_', ' ')} | ×{r['ratio_b_over_a']:.3f} | "
              f"{r['b_lower']}/{r['n']} | {r['wilcoxon_p_holm']:.2g} | {r['tost_p_holm']:.2g} | {r['verdict']} |")
    print(f"\nwrote {dest.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
