"""The tables of docs/study.md, section 8: faulty and lying neighbours.

    python docs/examples/faults_table.py            # every table
    python docs/examples/faults_table.py --slope    # 8b only: lies and biases against the linear prediction
    python docs/examples/faults_table.py --trimmed  # measures how much W-MSR trims without a fault (32 runs,
                                                    # about 2 min), writes docs/data/studies/faults_trimmed.json

It reads the runs.csv of docs/data/studies/{faults,faults_k4,faults_slope} (the commands in the headers of
configs/studies/faults*.toml).  Every ratio is paired by seed, with a 95 % BCa bootstrap interval over the seeds
(the sweeps' own, noisesel.study.sweep.tables), the seeds in which the first-named run was strictly lower, and a
Wilcoxon p Holm-corrected within the table.  The network error is over the honest followers (every follower but
the faulty follower 3) and every joint, over 6-15 s.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from comparators_table import _num  # noqa: E402 (the sibling script's parser of a CSV number)

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data" / "studies"
FAULTS = ["bias", "stuck", "drift", "outliers", "byzantine"]
POLICIES = [("all-neighbors", "every neighbour"), ("noise-threshold", "the paper's rule"), ("w-msr", "W-MSR, F = 1")]
KEY = "grid:selection.kind"
WINDOW = "6-15s"
FAULTY = 3


def load(study: str) -> list[dict]:
    """The runs.csv of docs/data/studies/<study>, or an exit naming the sweep that makes it."""
    path = DATA / study / "runs.csv"
    if path.is_file():
        with open(path, newline="") as f:
            return list(csv.DictReader(f))
    sys.exit(f"{path} is missing: run the sweep in the header of configs/studies/{study}.toml first")


def _by(rows, variant, policy=None) -> dict[int, dict]:
    return {int(r["seed"]): r for r in rows if r["variant"] == variant and (policy is None or r[KEY] == policy)}


def _agents(rows) -> list[int]:
    n = max(int(k.split("_a")[1].split("_")[0]) for k in rows[0] if k.startswith(f"rms_{WINDOW}_a"))
    return [a for a in range(1, n + 1) if a != FAULTY]


def _agent_rms(r: dict, a: int) -> float:
    js = [k for k in r if k.startswith(f"rms_{WINDOW}_a{a}_j")]
    return math.sqrt(sum(_num(r[k]) ** 2 for k in js) / len(js))


def paired(xa: np.ndarray, xb: np.ndarray) -> dict:
    """b/a over the seeds both finished: the ratio of means with its BCa interval, a_lower, the Wilcoxon p."""
    from noisesel.study.sweep.tables import _ratio_ci, _wilcoxon

    ok = np.isfinite(xa) & np.isfinite(xb)
    a, b = xa[ok], xb[ok]
    lo, hi = _ratio_ci(a[None], b[None])
    return {"ratio": float(b.mean() / a.mean()), "lo": float(lo[0]), "hi": float(hi[0]), "n": int(ok.sum()),
            "a_lower": int((a < b).sum()), "p": _wilcoxon(a - b), "not_ok": int((~ok).sum())}


def _fmt(c: dict) -> str:
    extra = f", {c['not_ok']} not finished" if c["not_ok"] else ""
    return (f"×{c['ratio']:.2f} [{c['lo']:.2f}, {c['hi']:.2f}], {c['a_lower']}/{c['n']}, p {c['p_holm']:.2g}"
            f"{extra}")


def _holm(cells: list[dict]) -> None:
    from noisesel.study.sweep.tables import holm

    for c, p in zip(cells, holm([c["p"] for c in cells])):
        c["p_holm"] = float(p)


def faults_table(study: str) -> str:
    """Per fault and policy: the honest network error against the same policy without the fault, and in how many
    seeds every honest follower stays within 1.5 × its own fault-free error."""
    rows = load(study)
    agents = _agents(rows)
    metric = f"rms_{WINDOW}_network"
    cells, within = {}, {}
    for pol, _ in POLICIES:
        clean = _by(rows, "none", pol)
        for fault in FAULTS:
            hit = _by(rows, fault, pol)
            seeds = sorted(set(clean) & set(hit))
            xa = np.array([_num(clean[s][metric]) if clean[s]["status"] == "ok" else math.nan for s in seeds])
            xb = np.array([_num(hit[s][metric]) if hit[s]["status"] == "ok" else math.nan for s in seeds])
            cells[(fault, pol)] = paired(xa, xb)
            within[(fault, pol)] = sum(
                hit[s]["status"] == "ok" and clean[s]["status"] == "ok" and
                all(_agent_rms(hit[s], a) <= 1.5 * _agent_rms(clean[s], a) for a in agents) for s in seeds)
    _holm(list(cells.values()))
    head = "| fault of follower 3 | " + " | ".join(f"{label}: with the fault / without it" for _, label in POLICIES)
    out = [head + " |", "| --- | " + " | ".join("---" for _ in POLICIES) + " |"]
    for fault in FAULTS:
        out.append(f"| {fault} | " + " | ".join(
            f"{_fmt(cells[(fault, pol)])}; every honest follower ≤ 1.5× in {within[(fault, pol)]}/32"
            for pol, _ in POLICIES) + " |")
    return "\n".join(out)


def clean_table(study: str) -> str:
    """Without a fault: each policy against the paper's rule, the honest network error and the torque."""
    rows = load(study)
    ref = _by(rows, "none", "noise-threshold")
    cells = []
    for pol, label in POLICIES:
        if pol == "noise-threshold":
            continue
        other = _by(rows, "none", pol)
        seeds = sorted(set(ref) & set(other))
        for metric in (f"rms_{WINDOW}_network", "rms_0-6s_network", "torque_sq_int_network", "torque_max_network"):
            xa = np.array([_num(ref[s][metric]) for s in seeds])
            xb = np.array([_num(other[s][metric]) for s in seeds])
            cells.append((label, metric, paired(xa, xb)))
    _holm([c for _, _, c in cells])
    out = ["| policy, no fault (ratio to the paper's rule) | network, 6–15 s | network, 0–6 s | ∫τ² dt, every "
           "follower | peak \\|τ\\| |", "| --- | --- | --- | --- | --- |"]
    for label in dict.fromkeys(label for label, _, _ in cells):
        out.append(f"| {label} | " + " | ".join(_fmt(c) for lab, _, c in cells if lab == label) + " |")
    base = np.mean([_num(r[f"rms_{WINDOW}_network"]) for r in ref.values()])
    out.append(f"\nthe paper's rule without a fault: network error {base:.4f} rad over 6–15 s")
    return "\n".join(out)


# ---------------------------------------------------------------- 8b: against the linear prediction
def predicted_offsets(A: np.ndarray, b: np.ndarray, liar: int, w: float = 1.0) -> np.ndarray:
    """The followers' steady offsets from the leader per unit of a constant lie by follower ``liar`` (0-based):
    with every consensus error zero (the sliding surfaces reached), Σ_l a_il w (x_i − x_l − c [l = liar]) +
    b_i x_i = 0 for every follower but the liar, whose own law sees only true messages, so that
    x = c (L + B)⁻¹ r with r_i = w a_i,liar (and r_liar = 0)."""
    W = w * np.asarray(A, dtype=float)
    M = np.diag(W.sum(axis=1) + b) - W
    r = W[:, liar].copy()
    r[liar] = 0.0
    return np.linalg.solve(M, r)


def slope_table() -> str:
    from noisesel.model.graph import named_topology

    rows = load("faults_slope")
    agents = _agents(rows)
    A, b = named_topology("complete", 5), np.array([1.0, 0, 0, 1, 0])
    unit = predicted_offsets(A, b, FAULTY - 1, w=0.99)               # ω ≈ 0.01: the weight 1 − ω of eq. (17)
    out = ["| follower 3 | " + " | ".join(f"follower {a}: measured / predicted (rad)" for a in agents) + " |",
           "| --- | " + " | ".join("---" for _ in agents) + " |"]
    cases = [("lie-005", "lies +0.05 rad", 0.05, "none"), ("lie-010", "lies +0.1 rad", 0.1, "none"),
             ("lie-020", "lies +0.2 rad", 0.2, "none"), ("lie-030", "lies +0.3 rad", 0.3, "none"),
             ("bias-010", "sensor +0.1 rad", None, "none"), ("bias-030", "sensor +0.3 rad", None, "none"),
             ("bias-030-g0", "sensor +0.3 rad, no gravity", None, "none-g0")]
    for v, label, c, ref in cases:
        hit, clean = _by(rows, v), _by(rows, ref)
        if not hit or not clean:
            continue
        cells = []
        for a in agents:
            excess = []
            for s, r in hit.items():
                if r["status"] != "ok" or s not in clean or clean[s]["status"] != "ok":
                    continue
                m, m0 = _agent_rms(r, a) ** 2, _agent_rms(clean[s], a) ** 2
                excess.append(math.sqrt(max(m - m0, 0.0)))              # the part the fault adds, in quadrature
            pred = abs(unit[a - 1]) * c if c is not None else 0.0       # every joint lies by c
            cells.append(f"{np.median(excess):.4f} / {pred:.4f}")
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out)


# ---------------------------------------------------------------- what W-MSR trims without a fault
def trimmed(seeds=range(1, 33)) -> dict:
    """The mean share of its receivers that ignore an honest sender, per policy, without a fault (t > 2 s)."""
    import warnings

    import noisesel

    warnings.simplefilter("ignore")
    base = noisesel.load_config(ROOT / "configs" / "studies" / "faults.toml").variant("none")
    out = {}
    for pol in ("noise-threshold", "w-msr"):
        shares = []
        for seed in seeds:
            cfg = noisesel.with_overrides(base, {"selection": {"kind": pol}, "simulation.seed": seed})
            r = noisesel.simulate(cfg)["base"]
            t = np.asarray(r.t)
            sel = np.asarray(r.selection)[t > 2.0]                     # (T, n, m): the mean weight received
            shares.append(float(np.mean(sel == 0.0)) if pol == "noise-threshold" else float(np.mean(1.0 - sel)))
        out[pol] = {"mean": float(np.mean(shares)), "min": float(np.min(shares)), "max": float(np.max(shares)),
                    "seeds": len(shares)}
    return out


if __name__ == "__main__":
    if "--trimmed" in sys.argv:
        result = trimmed()
        dest = DATA / "faults_trimmed.json"
        dest.write_text(json.dumps({"what": "without a fault, K5 (configs/studies/faults.toml, variant none), t > 2 s: "
                                    "for the paper's rule the share of (time, sender, joint) whose weight is 0 at "
                                    "every receiver; for W-MSR the mean share of receivers that trim a sender",
                                    "command": "python docs/examples/faults_table.py --trimmed", **result}, indent=1)
                        + "\n")
        print(json.dumps(result, indent=1))
        sys.exit()
    if "--slope" in sys.argv:
        print(slope_table())
        sys.exit()
    for study, title in (("faults", "K5, 3-robust"), ("faults_k4", "K4, the paper's graph, 2-robust")):
        if (DATA / study / "runs.csv").is_file():
            print(f"\n{title} (docs/data/studies/{study})\n")
            print(faults_table(study))
            print()
            print(clean_table(study))
    if (DATA / "faults_slope" / "runs.csv").is_file():
        print("\nlies and biases (docs/data/studies/faults_slope)\n")
        print(slope_table())
