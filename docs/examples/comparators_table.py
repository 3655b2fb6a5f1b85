"""The tables of docs/study.md, section 0, from the comparator sweeps' comparisons.csv.

    python docs/examples/comparators_table.py            # prints every table, per study
    python docs/examples/comparators_table.py --doc      # the three tables of docs/study.md, section 0
    python docs/examples/comparators_table.py --weighting  # section 0's table of the normalised 1/ω weights
    python docs/examples/comparators_table.py --matching   # section 0's table of the κ/D-matched law
    python docs/examples/comparators_table.py --information  # section 0's table of the 1/P_qq weights
    python docs/examples/comparators_table.py --bias     # section 0's table under a bias fault

It reads docs/data/studies/comparators_{mismatch,kappa,process,delay,bias}/comparisons.csv (made by the
commands in configs/studies/comparators.toml and comparators_bias.toml) and prints, per regime:
- the errors: each variant against "filtered q, every neighbour" (filtered-all), as paired ratios with
  their 95 % CI, the seeds where the variant was lower, and the Holm-corrected Wilcoxon p;
- the control cost of selection (with-selection against without-selection): peak |τ|, ∫τ² dt, torque
  reversals per second and effort-limit exceedances, as paired ratios.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data" / "studies"
STUDIES = {"mismatch": "robot.model_mass_scale", "kappa": "controller.kappa", "process": "noise.process",
           "delay": "simulation.message_delay", "bias": "faults[0].offset"}
ERRORS = [("rms_6-8s_a2_j1", "agent 2, j1, 6–8 s"), ("rms_8-15s_a2_j2", "agent 2, j2, 8–15 s"),
          ("rms_6-8s_network", "network, 6–8 s"), ("rms_8-15s_network", "network, 8–15 s"),
          ("rms_8-15s_worst", "worst agent-joint, 8–15 s")]
COST = [("torque_max_a2_j2", "peak abs(τ), agent 2 j2"), ("torque_sq_int_network", "∫τ² dt, network"),
        ("reversals_per_s_network", "reversals/s, network"), ("effort_exceeded", "effort exceedances")]


def load(study: str) -> list[dict]:
    path = DATA / f"comparators_{study}" / "comparisons.csv"
    if not path.is_file():
        sys.exit(f"{path} is missing: run the sweep in configs/studies/comparators.toml's header first")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(x: str) -> float:
    try:
        return float(x)
    except ValueError:
        return math.nan


def cell(rows: list[dict], key: str, value: str, a: str, b: str, metric: str) -> dict:
    """The comparison of variants (a, b) for a metric in one cell, oriented so that the ratio is b/a."""
    for r in rows:
        if r[f"grid:{key}"] == value and r["metric"] == metric and {r["a"], r["b"]} == {a, b}:
            if r["a"] == a:
                return r
            return {**r, "a": a, "b": b, "mean_a": r["mean_b"], "mean_b": r["mean_a"],
                    "ratio_b_over_a": 1 / _num(r["ratio_b_over_a"]),
                    "ratio_ci95_low": 1 / _num(r["ratio_ci95_high"]), "ratio_ci95_high": 1 / _num(r["ratio_ci95_low"])}
    raise KeyError((key, value, a, b, metric))


def seeds(study: str, key, value: str, x: str, y: str, metric: str, folder: str = "") -> tuple[int, int]:
    """``(seeds where x < y, seeds where both finished)``, from runs.csv (ties count for neither): of
    ``comparators_<study>``, or of ``folder`` (a sweep without a grid when ``key`` is None)."""
    with open(DATA / (folder or f"comparators_{study}") / "runs.csv", newline="") as f:
        runs = [r for r in csv.DictReader(f) if (key is None or r[f"grid:{key}"] == value) and r["status"] == "ok"]
    by = {(r["variant"], r["seed"]): _num(r[metric]) for r in runs}
    pairs = [(by[(x, s)], by[(y, s)]) for (v, s) in by if v == x and (y, s) in by]
    return sum(a < b for a, b in pairs), len(pairs)


def fmt(ratio: float, lo: float, hi: float, lower: tuple[int, int], p: float = math.nan, word: str = "") -> str:
    ci = "" if math.isnan(lo) else f" [{lo:.2f}, {hi:.2f}]"
    ptxt = "" if math.isnan(p) else f", p = {p:.2g}"
    return f"×{ratio:.2f}{ci}, {word}{lower[0]}/{lower[1]}{ptxt}"


def error_table(study: str) -> str:
    rows = load(study)
    key = STUDIES[study]
    values = list(dict.fromkeys(r[f"grid:{key}"] for r in rows))
    head = ["`" + key + "`", "error", "filtered-all (rad)", "with-selection", "without-selection",
            "filtered-selection"]
    out = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---:", "---"] + ["---:"] * 4) + " |"]
    for v in values:
        for metric, label in ERRORS:
            parts = [v, label, f"{_num(cell(rows, key, v, 'filtered-all', 'with-selection', metric)['mean_a']):.4f}"]
            for other in ("with-selection", "without-selection", "filtered-selection"):
                r = cell(rows, key, v, "filtered-all", other, metric)      # other / filtered-all
                parts.append(fmt(_num(r["ratio_b_over_a"]), _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]),
                                 seeds(study, key, v, other, "filtered-all", metric), _num(r["wilcoxon_p_holm"])))
            out.append("| " + " | ".join(parts) + " |")
    return "\n".join(out)


def cost_table(study: str) -> str:
    rows = load(study)
    key = STUDIES[study]
    values = list(dict.fromkeys(r[f"grid:{key}"] for r in rows))
    head = ["`" + key + "`", "cost", "without selection", "with selection / without", "filtered-all / without"]
    out = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---:", "---", "---:", "---:", "---:"]) + " |"]
    for v in values:
        for metric, label in COST:
            parts = [v, label, f"{_num(cell(rows, key, v, 'without-selection', 'with-selection', metric)['mean_a']):.3g}"]
            for other in ("with-selection", "filtered-all"):
                r = cell(rows, key, v, "without-selection", other, metric)
                ratio = _num(r["ratio_b_over_a"])
                higher = seeds(study, key, v, "without-selection", other, metric)
                parts.append("—" if math.isnan(ratio) else
                             fmt(ratio, _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]), higher,
                                 word="higher in "))
            out.append("| " + " | ".join(parts) + " |")
    return "\n".join(out)


def gain_table() -> str:
    """Selection at the paper's κ = 8 against no selection at every κ of the grid, paired by seed: a
    larger κ without selection raises (B + κ)/D as dropping a neighbour does (D: 3 -> 2 for agent 2)."""
    from scipy.stats import wilcoxon

    with open(DATA / "comparators_kappa" / "runs.csv", newline="") as f:
        runs = [r for r in csv.DictReader(f) if r["status"] == "ok"]
    by = {(r["grid:controller.kappa"], r["variant"], r["seed"]): r for r in runs}
    kappas = list(dict.fromkeys(r["grid:controller.kappa"] for r in runs))
    out = ["| without selection at κ | error | without (rad) | with selection at κ = 8 (rad) | with / without, seeds lower, Wilcoxon p |",
           "| ---: | --- | ---: | ---: | ---: |"]
    for k in kappas:
        for metric, label in ERRORS[:2]:
            pairs = [(_num(by[(k, "without-selection", s)][metric]), _num(by[("8", "with-selection", s)][metric]))
                     for (kk, v, s) in by if kk == k and v == "without-selection" and ("8", "with-selection", s) in by]
            a = [x for x, _ in pairs]
            b = [y for _, y in pairs]
            ratio = (sum(b) / len(b)) / (sum(a) / len(a))
            lower = sum(y < x for x, y in pairs)
            p = wilcoxon([y - x for x, y in pairs]).pvalue
            out.append(f"| {k} | {label} | {sum(a) / len(a):.4f} | {sum(b) / len(b):.4f} | ×{ratio:.2f}, "
                       f"{lower}/{len(pairs)}, p = {p:.2g} |")
    return "\n".join(out)


#: the paper's regime in each study (c = 1, κ = 8, no process noise, no delay)
PAPER_CELL = {"mismatch": "1.0", "kappa": "8", "process": "0.0", "delay": "0"}


def _row(study: str, value: str, metric: str, other: str) -> str:
    rows = load(study)
    r = cell(rows, STUDIES[study], value, "filtered-all", other, metric)
    return fmt(_num(r["ratio_b_over_a"]), _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]),
               seeds(study, STUDIES[study], value, other, "filtered-all", metric), _num(r["wilcoxon_p_holm"]))


def regimes_table() -> str:
    """Measured q + selection, and filtered q + selection, against filtered q with every neighbour, in every
    regime the sweeps ran (the paper's regime once)."""
    out = ["| regime | error | filtered-all (rad) | measured + selection / filtered-all | filtered + selection / filtered-all |",
           "| --- | --- | ---: | ---: | ---: |"]
    seen_paper = False
    for study, key in STUDIES.items():
        rows = load(study)
        for v in dict.fromkeys(r[f"grid:{key}"] for r in rows):
            paper = v == PAPER_CELL[study]
            if paper and seen_paper:
                continue
            seen_paper |= paper
            name = "the paper (c = 1, κ = 8)" if paper else f"`{key} = {v}`"
            for metric, label in (ERRORS[1], ERRORS[3], ERRORS[0]):
                base = cell(rows, key, v, "filtered-all", "with-selection", metric)["mean_a"]
                out.append(f"| {name} | {label} | {_num(base):.4f} | {_row(study, v, metric, 'with-selection')} | "
                           f"{_row(study, v, metric, 'filtered-selection')} |")
    return "\n".join(out)


def paper_cost_table() -> str:
    rows = load("mismatch")
    out = ["| cost | without selection | with selection / without | filtered-all / without |",
           "| --- | ---: | ---: | ---: |"]
    for metric, label in COST:
        parts = [label, f"{_num(cell(rows, 'robot.model_mass_scale', '1.0', 'without-selection', 'with-selection', metric)['mean_a']):.3g}"]
        for other in ("with-selection", "filtered-all"):
            r = cell(rows, "robot.model_mass_scale", "1.0", "without-selection", other, metric)
            parts.append(fmt(_num(r["ratio_b_over_a"]), _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]),
                             seeds("mismatch", "robot.model_mass_scale", "1.0", "without-selection", other, metric),
                             word="higher in "))
        out.append("| " + " | ".join(parts) + " |")
    return "\n".join(out)


def weighting_table() -> str:
    """docs/data/studies/weighting: every variant against filtered-all (a hard cut and the normalised 1/ω
    weights, with the measured or the filtered q), on the errors and on ∫τ² dt."""
    folder = DATA / "weighting"
    with open(folder / "comparisons.csv", newline="") as f:
        rows = [dict(r, **{"grid:none": ""}) for r in csv.DictReader(f)]

    def lower(x: str, y: str, metric: str) -> tuple[int, int]:
        return seeds("", None, "", x, y, metric, folder="weighting")

    variants = ["with-selection", "inverse-variance", "filtered-inverse-variance", "without-selection"]
    out = ["| error | filtered-all (rad) | " + " | ".join(f"{v} / filtered-all" for v in variants) + " |",
           "| --- | ---: | " + " | ".join("---:" for _ in variants) + " |"]
    for metric, label in ERRORS[:4] + [("torque_sq_int_network", "∫τ² dt, network (N² m² s)")]:
        base = cell(rows, "none", "", "filtered-all", variants[0], metric)["mean_a"]
        parts = [label, f"{_num(base):.4g}"]
        for v in variants:
            r = cell(rows, "none", "", "filtered-all", v, metric)
            parts.append(fmt(_num(r["ratio_b_over_a"]), _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]),
                             lower(v, "filtered-all", metric), _num(r["wilcoxon_p_holm"])))
        out.append("| " + " | ".join(parts) + " |")
    return "\n".join(out)


def matching_table() -> str:
    """docs/data/studies/kappa_matching: the κ/D-matched law with selection against the paper's law with
    selection and against no selection, on the endpoints, the placebo window and the control cost."""
    folder = DATA / "kappa_matching"
    with open(folder / "comparisons.csv", newline="") as f:
        rows = [dict(r, **{"grid:none": ""}) for r in csv.DictReader(f)]

    def lower(x: str, y: str, metric: str) -> tuple[int, int]:
        return seeds("", None, "", x, y, metric, folder="kappa_matching")

    metrics = ERRORS + [("rms_placebo5-6s_network", "network, placebo 5–6 s")] + COST[:3]
    out = ["| metric | matched (rad, or its unit) | matched / paper's law with selection, seeds matched lower, "
           "TOST p (±5 %) | matched / no selection, seeds matched lower, Holm p |",
           "| --- | ---: | --- | --- |"]
    for metric, label in metrics:
        a = cell(rows, "none", "", "with-selection", "with-selection-matched", metric)
        b = cell(rows, "none", "", "without-selection", "with-selection-matched", metric)
        out.append(f"| {label} | {_num(a['mean_b']):.4g} | "
                   + fmt(_num(a["ratio_b_over_a"]), _num(a["ratio_ci95_low"]), _num(a["ratio_ci95_high"]),
                         lower("with-selection-matched", "with-selection", metric), _num(a["equivalence_p"]),
                         "").replace(", p = ", ", TOST p = ") + " | "
                   + fmt(_num(b["ratio_b_over_a"]), _num(b["ratio_ci95_low"]), _num(b["ratio_ci95_high"]),
                         lower("with-selection-matched", "without-selection", metric), _num(b["wilcoxon_p_holm"]))
                   + " |")
    return "\n".join(out)


def information_table() -> str:
    """docs/data/studies/information: 1/P_qq weights (degree kept) against every neighbour and against the cut,
    all with the filtered q, on the errors and on ∫τ² dt."""
    with open(DATA / "information" / "comparisons.csv", newline="") as f:
        rows = [dict(r, **{"grid:none": ""}) for r in csv.DictReader(f)]

    def lower(x: str, y: str, metric: str) -> tuple[int, int]:
        return seeds("", None, "", x, y, metric, folder="information")

    out = ["| error | information-weighted (rad) | information-weighted / filtered-all | "
           "information-weighted / filtered-selection |", "| --- | ---: | ---: | ---: |"]
    for metric, label in ERRORS + [("torque_sq_int_network", "∫τ² dt, network (N² m² s)")]:
        parts = [label]
        for k, ref in enumerate(("filtered-all", "filtered-selection")):
            r = cell(rows, "none", "", ref, "filtered-information", metric)
            if k == 0:
                parts.append(f"{_num(r['mean_b']):.4g}")
            parts.append(fmt(_num(r["ratio_b_over_a"]), _num(r["ratio_ci95_low"]), _num(r["ratio_ci95_high"]),
                             lower("filtered-information", ref, metric), _num(r["wilcoxon_p_holm"])))
        out.append("| " + " | ".join(parts) + " |")
    return "\n".join(out)


def main() -> None:
    if "--information" in sys.argv:
        print(information_table())
        return
    if "--bias" in sys.argv:
        print(error_table("bias"))
        return
    if "--weighting" in sys.argv:
        print(weighting_table())
        return
    if "--matching" in sys.argv:
        print(matching_table())
        return
    if "--doc" in sys.argv:
        print("#### Against the strongest simple alternative, in every regime\n")
        print(regimes_table())
        print("\n#### Selection at κ = 8 against no selection at a larger κ\n")
        print(gain_table())
        print("\n#### The control cost of selection, the paper's regime\n")
        print(paper_cost_table())
        return
    _all()


def _all() -> None:
    for study in STUDIES:
        print(f"### {study}: errors, each variant / filtered-all (lower is better)\n")
        print(error_table(study))
        print(f"\n### {study}: control cost\n")
        print(cost_table(study))
        print()
        if study == "kappa":
            print("### kappa: selection at κ = 8 against no selection at a larger κ\n")
            print(gain_table())
            print()


if __name__ == "__main__":
    main()
