"""The tables of docs/study.md, section 3b: hysteresis, the posterior rule, T_ns and a fine R grid.

    python docs/examples/hysteresis_table.py            # every table
    python docs/examples/hysteresis_table.py --ramps    # the ramps only
    python docs/examples/hysteresis_table.py --holdout  # the paper's scenario on seeds 33-96
    python docs/examples/hysteresis_table.py --cusum    # the CUSUM in the paper's scenario (section 3e)

It reads the comparisons.csv of docs/data/studies/{hysteresis,period,fine_ratio} (made by the commands in the
headers of configs/studies/hysteresis.toml and fine_ratio.toml) and prints three tables of paired ratios
(95 % CI; the seeds where the reference, the first variant named, was strictly lower, so that ties count
for neither; the Holm-corrected Wilcoxon p, or the TOST p of equivalence within ±5 % where the text calls a
difference absent).
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from comparators_table import _num  # noqa: E402 (the sibling script's parser of a CSV number)

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data" / "studies"
RULES = [("with-selection", "eq. (16), the paper's rule"), ("readmit-50", "readmit below 0.5 ξ"),
         ("readmit-75", "readmit below 0.75 ξ"), ("readmit-90", "readmit below 0.9 ξ"),
         ("posterior-1pc", "posterior rule, α = 0.01"), ("posterior-10pc", "posterior rule, α = 0.1")]
#: the rules of the holdout (seeds 33-96) and of the CUSUM's study (3e)
HOLDOUT_RULES = [RULES[0], RULES[2], RULES[4]]
CUSUM_RULES = HOLDOUT_RULES + [("cusum", "CUSUM, h = 8"), ("cusum-16", "CUSUM, h = 16")]


def load(study: str) -> list[dict]:
    path = DATA / study / "comparisons.csv"
    if not path.is_file():
        sys.exit(f"{path} is missing: run the sweep in configs/studies/hysteresis.toml's header first")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _inv(x) -> float:
    x = _num(x) if isinstance(x, str) else x
    return 1 / x if x and not math.isnan(x) else math.nan


def pair(rows: list[dict], a: str, b: str, metric: str, cell: dict | None = None) -> dict:
    """The comparison of a (the reference) with b for one metric, ratio b/a, in the cell given by grid values."""
    for r in rows:
        if r["metric"] != metric or {r["a"], r["b"]} != {a, b}:
            continue
        if cell and any(_num(r[f"grid:{k}"]) != v for k, v in cell.items()):
            continue
        if r["a"] == a:
            return r
        return {**r, "a": a, "b": b, "mean_a": r["mean_b"], "mean_b": r["mean_a"],
                "ratio_b_over_a": _inv(r["ratio_b_over_a"]), "a_lower": r["b_lower"], "b_lower": r["a_lower"],
                "a_not_ok": r["b_not_ok"], "b_not_ok": r["a_not_ok"],
                "ratio_ci95_low": _inv(r["ratio_ci95_high"]), "ratio_ci95_high": _inv(r["ratio_ci95_low"])}
    raise KeyError((a, b, metric, cell))


def ratio(r: dict, test: str = "holm") -> str:
    """b/a [CI], the seeds where the reference a was strictly lower, and a p-value."""
    lower = int(r["a_lower"])
    ps = {"holm": f"p {_num(r['wilcoxon_p_holm']):.2g}", "tost": f"TOST p {_num(r['equivalence_p']):.2g}"}
    p = ps[test] if test in ps else f"{ps['holm']}, {ps['tost']}"
    return (f"×{_num(r['ratio_b_over_a']):.3f} [{_num(r['ratio_ci95_low']):.3f}, {_num(r['ratio_ci95_high']):.3f}], "
            f"{lower}/{r['n']}, {p}")


def paper_table(study: str = "hysteresis", rules=RULES) -> str:
    """The rules of ``rules`` against eq. (16) in the paper's scenario (``study``'s comparisons)."""
    rows = load(study)
    out = ["| rule | selection changes per run | agent 2, j1, 6–8 s | agent 2, j2, 8–15 s | network, 8–15 s | ∫τ² dt, network |",
           "| --- | ---: | --- | --- | --- | --- |"]
    for v, label in rules:
        if v == "with-selection":
            r = pair(rows, "with-selection", "without-selection", "selection_flips")
            out.append(f"| {label} | {_num(r['mean_a']):.2f} | reference | reference | reference | reference |")
            continue
        flips = pair(rows, "with-selection", v, "selection_flips")
        cells = [ratio(pair(rows, "with-selection", v, m), "tost") for m in
                 ("rms_6-8s_a2_j1", "rms_8-15s_a2_j2", "rms_8-15s_network", "torque_sq_int_network")]
        out.append(f"| {label} | {_num(flips['mean_b']):.2f} | " + " | ".join(cells) + " |")
    r = pair(rows, "with-selection", "without-selection", "rms_6-8s_a2_j1")
    out.append(f"| no selection | 0 | {ratio(r)} | {ratio(pair(rows, 'with-selection', 'without-selection', 'rms_8-15s_a2_j2'))} "
               f"| {ratio(pair(rows, 'with-selection', 'without-selection', 'rms_8-15s_network'))} "
               f"| {ratio(pair(rows, 'with-selection', 'without-selection', 'torque_sq_int_network'))} |")
    return "\n".join(out)


def fine_table() -> str:
    rows = load("fine_ratio")
    key = "noise.schedule[1].R[2][0]"
    out = ["| R/ξ | changes per run: (16) / readmit 0.75 ξ / posterior | (16) against no selection, agent 2, j1, 6–12 s "
           "| readmit 0.75 ξ against (16) | posterior against (16) |", "| ---: | --- | --- | --- | --- |"]
    for R in (0.16, 0.18, 0.2, 0.22, 0.25):
        cell = {key: R}
        flips = [_num(pair(rows, "without-selection", v, "selection_flips", cell)["mean_b"])
                 for v in ("with-selection", "readmit-75", "posterior-1pc")]
        base = pair(rows, "without-selection", "with-selection", "rms_6-12s_a2_j1", cell)
        hyst = pair(rows, "with-selection", "readmit-75", "rms_6-12s_a2_j1", cell)
        post = pair(rows, "with-selection", "posterior-1pc", "rms_6-12s_a2_j1", cell)
        out.append(f"| {R / 0.2:g} | {' / '.join(f'{x:.1f}' for x in flips)} | {ratio(base)} | {ratio(hyst)} | "
                   f"{ratio(post, 'both')} |")
    return "\n".join(out)


def cusum_fine_table() -> str:
    """docs/data/studies/cusum_fine: the CUSUM (h = 8) on the fine R grid, beside the rules of ``fine_table``."""
    rows = load("cusum_fine")
    key = "noise.schedule[1].R[2][0]"
    out = ["| R/ξ | changes per run: (16) / readmit 0.75 ξ / posterior / CUSUM | CUSUM against (16), agent 2, j1, "
           "6–12 s | CUSUM against readmit 0.75 ξ | CUSUM against no selection |", "| ---: | --- | --- | --- | --- |"]
    for R in (0.16, 0.18, 0.2, 0.22, 0.25):
        cell = {key: R}
        flips = [_num(pair(rows, "without-selection", v, "selection_flips", cell)["mean_b"])
                 for v in ("with-selection", "readmit-75", "posterior-1pc", "cusum")]
        paper = pair(rows, "with-selection", "cusum", "rms_6-12s_a2_j1", cell)
        hyst = pair(rows, "readmit-75", "cusum", "rms_6-12s_a2_j1", cell)
        none = pair(rows, "without-selection", "cusum", "rms_6-12s_a2_j1", cell)
        out.append(f"| {R / 0.2:g} | {' / '.join(f'{x:.1f}' for x in flips)} | {ratio(paper, 'both')} | "
                   f"{ratio(hyst, 'both')} | {ratio(none)} |")
    return "\n".join(out)


def period_table() -> str:
    rows = load("period")
    key = "selection.period"
    out = ["| T_ns (s) | changes per run: (16) / readmit 0.75 ξ | (16) against no selection, agent 2, j1, 6–8 s "
           "| readmit 0.75 ξ against (16), same | ∫τ² dt, (16) against no selection |",
           "| ---: | --- | --- | --- | --- |"]
    for T in (0.001, 0.01, 0.1, 0.5):
        cell = {key: T}
        flips = [_num(pair(rows, "without-selection", v, "selection_flips", cell)["mean_b"])
                 for v in ("with-selection", "readmit-75")]
        base = pair(rows, "without-selection", "with-selection", "rms_6-8s_a2_j1", cell)
        hyst = pair(rows, "with-selection", "readmit-75", "rms_6-8s_a2_j1", cell)
        cost = pair(rows, "without-selection", "with-selection", "torque_sq_int_network", cell)
        out.append(f"| {T:g} | {' / '.join(f'{x:.1f}' for x in flips)} | {ratio(base)} | {ratio(hyst, 'both')} | "
                   f"{ratio(cost)} |")
    return "\n".join(out)


def ramps_table() -> str:
    """docs/data/studies/ramps: agent 3's joint 1 ramps from 0.5 ξ to 3 ξ from 6 s on."""
    rows = load("ramps")
    runs = list(csv.DictReader(open(DATA / "ramps" / "runs.csv", newline="")))
    key = "noise.schedule[1].ramp"
    out = ["| ramp (s) | changes per run: (16) / readmit 0.75 ξ / posterior | first drop after R passes ξ (s, "
           "median): (16) / readmit 0.75 ξ / posterior | (16) against no selection, agent 2, j1, 6–18 s | "
           "readmit 0.75 ξ against (16) | posterior against (16) |", "| ---: | --- | --- | --- | --- | --- |"]
    for T in (2.0, 5.0, 10.0):
        cell = {key: T}
        crossing = 6.0 + T * (0.2 - 0.1) / (0.6 - 0.1)                 # where the true variance passes ξ
        flips, drops = [], []
        for v in ("with-selection", "readmit-75", "posterior-1pc"):
            mine = [r for r in runs if _num(r[f"grid:{key}"]) == T and r["variant"] == v and r["status"] == "ok"]
            flips.append(sum(_num(r["selection_flips"]) for r in mine) / len(mine))
            d = sorted(_num(r["first_drop_a3_j1"]) - crossing for r in mine if not math.isnan(_num(r["first_drop_a3_j1"])))
            drops.append(d[len(d) // 2] if d else math.nan)
        base = pair(rows, "without-selection", "with-selection", "rms_6-18s_a2_j1", cell)
        hyst = pair(rows, "with-selection", "readmit-75", "rms_6-18s_a2_j1", cell)
        post = pair(rows, "with-selection", "posterior-1pc", "rms_6-18s_a2_j1", cell)
        out.append(f"| {T:g} | {' / '.join(f'{x:.1f}' for x in flips)} | {' / '.join(f'{x:.2f}' for x in drops)} | "
                   f"{ratio(base)} | {ratio(hyst, 'both')} | {ratio(post, 'both')} |")
    return "\n".join(out)


if __name__ == "__main__":
    if "--ramps" in sys.argv:
        print(ramps_table())
        sys.exit()
    if "--cusum" in sys.argv:
        print(paper_table("cusum", CUSUM_RULES))
        print()
        print(cusum_fine_table())
        sys.exit()
    if "--holdout" in sys.argv:
        print(paper_table("hysteresis_holdout", HOLDOUT_RULES))
        sys.exit()
    for title, make in (("paper scenario (docs/data/studies/hysteresis)", paper_table),
                        ("fine R grid (docs/data/studies/fine_ratio)", fine_table),
                        ("update period (docs/data/studies/period)", period_table),
                        ("noise ramps (docs/data/studies/ramps)", ramps_table)):
        print(f"\n{title}\n")
        print(make())
