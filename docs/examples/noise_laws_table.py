"""The tables of docs/study.md, sections 5b (sensor-noise laws) and 5c (the equations as printed).

    python docs/examples/noise_laws_table.py            # both
    python docs/examples/noise_laws_table.py --laws     # 5b only
    python docs/examples/noise_laws_table.py --printed  # 5c only

Reads the comparisons.csv and runs.csv of docs/data/studies/{heavy_tails,heavy_tails_t5,heavy_tails_quantum} and
docs/data/studies/as_printed (the commands in the headers of configs/studies/heavy_tails.toml and
as_printed.toml).  Each cell is a paired ratio over seeds 1-32 with its 95 % BCa interval, the seeds in which
the row's variant was strictly lower, and the Holm-corrected Wilcoxon p.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from comparators_table import _num  # noqa: E402 (the sibling scripts' CSV number and oriented comparison)
from hysteresis_table import pair  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "data" / "studies"
LAWS = [("heavy_tails", {"noise.distribution.kind": "gaussian"}, "Gaussian (the paper's)"),
        ("heavy_tails", {"noise.distribution.kind": "student-t"}, "Student-t, ν = 3"),
        ("heavy_tails_t5", None, "Student-t, ν = 5"),
        ("heavy_tails", {"noise.distribution.kind": "outliers"}, "1 % outliers at 10σ"),
        ("heavy_tails", {"noise.distribution.kind": "ar1"}, "AR(1), ρ = 0.9"),
        ("heavy_tails_quantum", None, "Gaussian, quantum 1e-3 rad")]


def _load(study: str) -> list[dict]:
    path = DATA / study / "comparisons.csv"
    if not path.is_file():
        sys.exit(f"{path} is missing: run the sweeps in configs/studies/heavy_tails.toml's and as_printed.toml's "
                 "headers first")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _cell_match(rows: list[dict], cell: dict | None) -> list[dict]:
    if not cell:
        return rows
    return [r for r in rows if all(r.get(f"grid:{k}") == v for k, v in cell.items())]


def _ratio(r: dict) -> str:
    lower = int(r["b_lower"])
    return (f"×{_num(r['ratio_b_over_a']):.2f} [{_num(r['ratio_ci95_low']):.2f}, {_num(r['ratio_ci95_high']):.2f}], "
            f"{lower}/{r['n']}, p = {_num(r['wilcoxon_p_holm']):.2g}")


POLICIES = [("with-selection", "eq. (16)"), ("readmit-75", "readmit 0.75 ξ"), ("posterior-1pc", "posterior, α = 0.01"),
            ("huber", "Huber")]


def _runs(study: str, cell: dict | None) -> list[dict]:
    rows = list(csv.DictReader(open(DATA / study / "runs.csv", newline="")))
    return _cell_match(rows, cell)


def _p_or_dash(x: str) -> str:
    """A worst-rank p-value, or a dash where every run finished (the ordinary test then applies)."""
    v = _num(x)
    return "—" if math.isnan(v) else f"{v:.2g}"


def laws_table() -> str:
    """Per law and policy, against no selection: the runs that finished, agent 2's joint 1 over 6-8 s and the
    network over 8-15 s as paired ratios over the seeds both finished, the selection changes per run, and the
    worst-rank p that counts a diverged run as the worst."""
    out = ["| sensor noise | policy | runs finished | agent 2, j1, 6–8 s: policy / none | network, 8–15 s: policy / "
           "none | worst-rank p (network) | selection changes per run |",
           "| --- | --- | ---: | --- | --- | ---: | ---: |"]
    for study, cell, label in LAWS:
        rows = _cell_match(_load(study), cell)
        runs = _runs(study, cell)
        for k, (v, name) in enumerate(POLICIES):
            mine = [r for r in runs if r["variant"] == v]
            if not mine:
                continue
            ok = sum(r["status"] == "ok" for r in mine)
            a = pair(rows, "without-selection", v, "rms_6-8s_a2_j1")
            b = pair(rows, "without-selection", v, "rms_8-15s_network")
            flips = [_num(r["selection_flips"]) for r in mine if r["status"] == "ok"]
            out.append(f"| {label if k == 0 else ''} | {name} | {ok}/{len(mine)} | {_ratio(a)} | {_ratio(b)} | "
                       f"{_p_or_dash(b['wilcoxon_p_worst_rank'])} | "
                       f"{sum(flips) / len(flips) if flips else math.nan:.1f} |")
    return "\n".join(out)


def printed_table() -> str:
    rows = _load("as_printed")
    runs = list(csv.DictReader(open(DATA / "as_printed" / "runs.csv", newline="")))
    out = ["| variant | runs finished | agent 2, j1, 6–8 s | agent 2, j2, 8–15 s | network, 8–15 s | "
           "against the shipped design with selection: network, 8–15 s, over the runs both finished | "
           "worst-rank p |", "| --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    for v, label in (("with-selection", "shipped, with selection"), ("without-selection", "shipped, no selection"),
                     ("printed-law", "E1 and E4 as printed"), ("printed-bae", "B^ae as a variance"),
                     ("as-printed", "everything as printed (E1, E4, B^ae², cumulative memory)")):
        mine = [r for r in runs if r["variant"] == v]
        ok = [r for r in mine if r["status"] == "ok"]
        means = [sum(_num(r[m]) for r in ok) / len(ok) if ok else math.nan
                 for m in ("rms_6-8s_a2_j1", "rms_8-15s_a2_j2", "rms_8-15s_network")]
        cmp, worst = "reference", "—"
        if v != "with-selection":
            r = pair(rows, "with-selection", v, "rms_8-15s_network")
            cmp = _ratio(r) if int(r["n"]) else "—"
            worst = _p_or_dash(r["wilcoxon_p_worst_rank"])
        cols = " | ".join("—" if math.isnan(x) else f"{x:.4f}" for x in means)
        out.append(f"| {label} | {len(ok)}/{len(mine)} | {cols} | {cmp} | {worst} |")
    return "\n".join(out)


if __name__ == "__main__":
    if "--printed" not in sys.argv:
        print(laws_table())
    if "--laws" not in sys.argv:
        print()
        print(printed_table())
