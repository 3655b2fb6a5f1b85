"""The tables of docs/study.md, section 8: faulty and lying neighbours.

    python docs/examples/faults_table.py            # every table
    python docs/examples/faults_table.py --slope    # 8b only: lies and biases against the linear prediction
    python docs/examples/faults_table.py --trimmed  # measures how much W-MSR trims without a fault (32 runs,
                                                    # about 2 min), writes docs/data/studies/faults_trimmed.json
    python docs/examples/faults_table.py --paper    # the paper's scenario under the combination policy (96 runs,
                                                    # about 4 min), writes docs/data/studies/consistency_paper.json
    python docs/examples/faults_table.py --noisy-liar  # a lie with sensor-like increments against the test (96 runs,
                                                       # about 3 min), writes docs/data/studies/faults_noisy_liar.json
    python docs/examples/faults_table.py --rtf      # the native engine's real-time factor per policy on the paper
                                                    # scenario (5 rounds), writes docs/data/studies/policies_rtf.json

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
POLICIES = [("all-neighbors", "every neighbour"), ("noise-threshold", "the paper's rule"), ("huber", "Huber"),
            ("w-msr", "W-MSR, F = 1"), ("consistency", "the consistency test"),
            ("threshold-and-consistency", "the paper's rule AND the test")]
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


def _policies(rows) -> list[tuple[str, str]]:
    """The policies of :data:`POLICIES` that the study ran, in that order."""
    ran = {r[KEY] for r in rows}
    return [(p, label) for p, label in POLICIES if p in ran]


def faults_table(study: str) -> str:
    """Per fault and policy: the honest network error against the same policy without the fault, and in how many
    seeds every honest follower stays within 1.5 × its own fault-free error."""
    rows = load(study)
    agents = _agents(rows)
    metric = f"rms_{WINDOW}_network"
    cells, torque, within = {}, {}, {}
    policies = _policies(rows)
    for pol, _ in policies:
        clean = _by(rows, "none", pol)
        for fault in FAULTS:
            hit = _by(rows, fault, pol)
            seeds = sorted(set(clean) & set(hit))
            for out, key in ((cells, metric), (torque, "torque_sq_int_network")):
                xa = np.array([_num(clean[s][key]) if clean[s]["status"] == "ok" else math.nan for s in seeds])
                xb = np.array([_num(hit[s][key]) if hit[s]["status"] == "ok" else math.nan for s in seeds])
                out[(fault, pol)] = paired(xa, xb)
            within[(fault, pol)] = sum(
                hit[s]["status"] == "ok" and clean[s]["status"] == "ok" and
                all(_agent_rms(hit[s], a) <= 1.5 * _agent_rms(clean[s], a) for a in agents) for s in seeds)
    _holm(list(cells.values()) + list(torque.values()))
    out = ["| fault of follower 3 | policy | honest network, with the fault / without it | every honest follower "
           "≤ 1.5× its fault-free error | ∫τ² dt, every follower, with the fault / without it |",
           "| --- | --- | --- | --- | --- |"]
    for fault in FAULTS:
        for pol, label in policies:
            out.append(f"| {fault} | {label} | {_fmt(cells[(fault, pol)])} | {within[(fault, pol)]}/32 | "
                       f"{_fmt(torque[(fault, pol)])} |")
    return "\n".join(out)


def _median(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.median(xs)) if xs else math.nan


def isolation_table(study: str) -> str:
    """Per fault and policy: how fast and how long follower 3 is isolated, and how many honest links are dropped,
    with the fault and without it (the sweeps' isolate_delay_a3, isolated_share_a3, wrongly_isolated_6-15s)."""
    rows = load(study)
    if f"wrongly_isolated_{WINDOW}" not in rows[0]:
        return f"(docs/data/studies/{study} has no isolation columns: it was swept before they existed)"
    out = ["| fault of follower 3 | policy | isolated by every sound listener (seeds) | time to isolate, median "
           "(s) | share of 6–15 s isolated, median | honest links dropped, 6–15 s, mean: with the fault / without |",
           "| --- | --- | --- | --- | --- | --- |"]
    for fault in FAULTS:
        for pol, label in _policies(rows):
            hit, clean = _by(rows, fault, pol), _by(rows, "none", pol)
            ok = [r for r in hit.values() if r["status"] == "ok"]
            delays = [_num(r[f"isolate_delay_a{FAULTY}"]) for r in ok]
            shares = [_num(r[f"isolated_share_a{FAULTY}"]) for r in ok]
            wrong = np.mean([_num(r[f"wrongly_isolated_{WINDOW}"]) for r in ok])
            wrong0 = np.mean([_num(r[f"wrongly_isolated_{WINDOW}"]) for r in clean.values() if r["status"] == "ok"])
            found = sum(math.isfinite(d) for d in delays)
            out.append(f"| {fault} | {label} | {found}/{len(ok)} | {_median(delays):.3f} | {_median(shares):.3f} | "
                       f"{100 * wrong:.2f} % / {100 * wrong0:.2f} % |")
    return "\n".join(out)


def clean_table(study: str) -> str:
    """Without a fault: each policy against the paper's rule, the honest network error and the torque."""
    rows = load(study)
    ref = _by(rows, "none", "noise-threshold")
    cells = []
    for pol, label in _policies(rows):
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


# ---------------------------------------------------------------- the paper's scenario under the combination
def paper_scenario(seeds=range(1, 33)) -> dict:
    """Figs. 3-4 under the combination: agent 2's joint-1 RMS error over 8-15 s for the paper's rule, the
    combination and no selection, per seed, and the share of the honest agents' (2, 4) links dropped."""
    import warnings

    import noisesel

    warnings.simplefilter("ignore")
    base = noisesel.load_config(ROOT / "configs" / "paper.toml").variant("with-selection")
    policies = {"noise-threshold": None, "threshold-and-consistency": {"kind": "threshold-and-consistency"},
                "all-neighbors": {"kind": "all-neighbors"}}
    runs = {p: {"rms_a2_j1_8-15s": [], "honest_links_dropped": []} for p in policies}
    for seed in seeds:
        for pol, sel in policies.items():
            cfg = base if sel is None else noisesel.with_overrides(base, {"selection": sel})
            r = noisesel.simulate(noisesel.with_overrides(cfg, {"simulation.seed": seed}))["base"]
            t = np.asarray(r.t)
            e = np.asarray(r.tracking_error)[t >= 8.0]
            runs[pol]["rms_a2_j1_8-15s"].append(float(np.sqrt(np.mean(e[:, 1, 0] ** 2))))
            runs[pol]["honest_links_dropped"].append(float(np.asarray(r.isolated)[t >= 1.0][:, [1, 3]].mean()))
    ref = np.array(runs["noise-threshold"]["rms_a2_j1_8-15s"])
    comb = np.array(runs["threshold-and-consistency"]["rms_a2_j1_8-15s"])
    none = np.array(runs["all-neighbors"]["rms_a2_j1_8-15s"])
    return {"seeds": list(seeds), "runs": runs,
            "combination / paper's rule": paired(ref, comb), "no selection / combination": paired(comb, none),
            "no selection / paper's rule": paired(ref, none)}


# ---------------------------------------------------------------- a liar that knows the test
NOISY_LIE = "0.5*sin(10*t) + 0.2*sin(1000*t)"


def noisy_liar(seeds=range(1, 33)) -> dict:
    """Study 8's K5 with follower 3 sending the true q plus NOISY_LIE from 6 s (ω = 0.01): its increments look
    like a sensor's.  Per policy and seed, the honest network error over 6-15 s and follower 3's isolation,
    against the same policy without the fault."""
    import warnings

    import noisesel
    from noisesel.study.report import summarize
    from noisesel.study.sweep.runs import metrics_of

    warnings.simplefilter("ignore")
    cfg = noisesel.load_config(ROOT / "configs" / "studies" / "faults.toml")
    lie = [{"kind": "byzantine", "agent": FAULTY, "t": 6.0, "noise_level": 0.01, "position": NOISY_LIE}]
    out = {}
    for pol in ("noise-threshold", "consistency"):
        rows = {"clean": [], "lie": [], "isolated_share": []}
        for seed in seeds:
            for case in ("clean", "lie"):
                c = noisesel.with_overrides(cfg.variant("none"), {"selection": {"kind": pol}, "simulation.seed": seed,
                                                                  **({"faults": lie} if case == "lie" else {})})
                m = metrics_of(summarize(noisesel.simulate(c)))
                rows[case].append(m[f"rms_{WINDOW}_network"])
                if case == "lie":
                    rows["isolated_share"].append(m[f"isolated_share_a{FAULTY}"])
        out[pol] = {**rows, "lie / clean": paired(np.array(rows["clean"]), np.array(rows["lie"])),
                    "isolated_share_median": float(np.median(rows["isolated_share"]))}
    return out


# ---------------------------------------------------------------- what each policy costs the native engine
def policy_rtf(rounds: int = 5) -> dict:
    """The native engine's real-time factor on the paper scenario (with-selection, 15 s, one thread) per policy,
    the policies interleaved round by round, and each policy's median over the rounds against the paper's rule's
    (a ratio from the same rounds: this machine is noisy)."""
    import warnings

    import noisesel
    from noisesel.sim.scenario import Scenario

    warnings.simplefilter("ignore")
    base = noisesel.with_overrides(noisesel.load_config(ROOT / "configs" / "paper.toml").variant("with-selection"),
                                   {"simulation.engine": "native", "robot.threads": 1, "output.figures": False})
    kinds = ["noise-threshold", "all-neighbors", "huber", "w-msr", "consistency", "threshold-and-consistency"]
    rtf = {k: [] for k in kinds}
    for _ in range(rounds):
        for k in kinds:
            cfg = base if k == "noise-threshold" else noisesel.with_overrides(base, {"selection": {"kind": k}})
            rtf[k].append(Scenario(cfg).run().real_time_factor)
    ref = float(np.median(rtf["noise-threshold"]))
    return {"rounds": rounds, "rtf": rtf,
            "median_ratio_to_the_papers_rule": {k: float(np.median(v)) / ref for k, v in rtf.items()}}


def write_data(name: str, what: str, flag: str, result: dict) -> None:
    """docs/data/studies/<name>: what it is, the command that rebuilds it, and the result."""
    (DATA / name).write_text(json.dumps({"what": what, "command": f"python docs/examples/faults_table.py {flag}",
                                         **result}, indent=1) + "\n")


if __name__ == "__main__":
    if "--noisy-liar" in sys.argv:
        result = noisy_liar()
        write_data("faults_noisy_liar.json", "configs/studies/faults.toml, K5, follower 3 byzantine from 6 s with "
                                    f"position = {NOISY_LIE!r} and omega = 0.01; honest network RMS over 6-15 s "
                   "per seed with and without the lie, paired b/a with a BCa 95 % interval "
                   "(a_lower: seeds where the clean run was lower; Wilcoxon p uncorrected), and "
                   "the share of 6-15 s that follower 3 was isolated",
                   "--noisy-liar", result)
        for pol, r in result.items():
            print(pol, {k: v for k, v in r["lie / clean"].items()}, "isolated share median",
                  r["isolated_share_median"])
        sys.exit()
    if "--rtf" in sys.argv:
        result = policy_rtf()
        write_data("policies_rtf.json", "native engine, configs/paper.toml variant with-selection, 15 s, one "
                   "thread: real-time factor per selection policy, interleaved rounds",
                   "--rtf", result)
        print(json.dumps(result["median_ratio_to_the_papers_rule"], indent=1))
        sys.exit()
    if "--paper" in sys.argv:
        result = paper_scenario()
        write_data("consistency_paper.json", "configs/paper.toml, variant with-selection, 32 seeds: agent 2's joint-1 "
                   "RMS error over 8-15 s under the paper's rule, the combination "
                   "threshold-and-consistency and no selection (paired ratios b/a with BCa 95 % "
                   "intervals, a_lower: seeds where a was lower, Wilcoxon p uncorrected), and the "
                   "share of agents 2 and 4's links their listeners dropped after 1 s",
                   "--paper", result)
        print(json.dumps({k: v for k, v in result.items() if k not in ("runs", "seeds")}, indent=1))
        for pol, r in result["runs"].items():
            print(pol, "honest links dropped, mean over seeds:", np.mean(r["honest_links_dropped"]))
        sys.exit()
    if "--trimmed" in sys.argv:
        result = trimmed()
        write_data("faults_trimmed.json", "without a fault, K5 (configs/studies/faults.toml, variant none), t > 2 s: "
                   "for the paper's rule the share of (time, sender, joint) whose weight is 0 at "
                   "every receiver; for W-MSR the mean share of receivers that trim a sender",
                   "--trimmed", result)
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
            print(isolation_table(study))
            print()
            print(clean_table(study))
    if (DATA / "faults_slope" / "runs.csv").is_file():
        print("\nlies and biases (docs/data/studies/faults_slope)\n")
        print(slope_table())
