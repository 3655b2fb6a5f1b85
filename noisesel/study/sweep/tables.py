"""A sweep's tables: one row per run, statistics per grid cell, paired comparisons of variants.

- ``runs.csv``: the plan's runs in plan order (not completion order), with
  their grid values, seed, variant, status and every metric;
- ``cells.csv`` (long form): per cell, variant and metric, the number of
  finished runs, mean, standard deviation and a 95 % BCa bootstrap confidence
  interval of the mean (scipy.stats.bootstrap, a fixed seed, so the same
  records give the same table);
- ``comparisons.csv`` (long form): per cell, pair of variants (a, b) and
  metric, over the seeds both finished:
  - the mean paired difference a - b with its bootstrap CI;
  - the ratio of means b/a with its paired BCa bootstrap CI (seeds resampled
    in pairs);
  - how many seeds had a below b (``a_lower``) and b below a (``b_lower``); the rest are ties;
  - the two-sided Wilcoxon signed-rank p-value (scipy.stats.wilcoxon), and
    the same Holm-corrected within its family: for one pair of variants, the
    study's fixed endpoints over every cell (``endpoint``), or every other
    metric (``secondary``);
  - ``equivalence_p``: the TOST p-value that b/a lies within
    [1/(1 + margin), 1 + margin] (:data:`EQUIVALENCE_MARGIN`; two one-sided
    t-tests on the seeds' log ratios), for metrics that are positive in every
    seed. Below 0.05 is a "no effect" at that margin; a large p-value with a
    small Wilcoxon p is an effect, and a large one with both large is a study
    too small to tell;
  - runs that did not finish (diverged, failed) are kept: ``a_not_ok`` and
    ``b_not_ok`` count them, and ``wilcoxon_p_worst_rank`` pairs every seed
    with such a run ranked worst (an error metric's run that diverged is
    worse than any that finished).
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import warnings
from typing import Iterable

import numpy as np

from noisesel.study.sweep.runs import WALL_COLUMNS

__all__ = ["RUN_COLUMNS", "run_rows", "cell_stats", "comparisons", "write_csv", "N_RESAMPLES", "EQUIVALENCE_MARGIN",
           "holm", "tost_ratio", "is_endpoint", "network_over"]

RUN_COLUMNS = ("key", "seed", "variant", "status", "error", "engine") + WALL_COLUMNS
#: bootstrap resamples per confidence interval
N_RESAMPLES = 4999
#: the equivalence margin of ``equivalence_p``: a ratio within [1/1.05, 1.05] is "no effect"
EQUIVALENCE_MARGIN = 0.05


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        import json

        return json.dumps(v)
    return str(v)


def write_csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def run_rows(manifest: dict, records: dict[str, dict]) -> tuple[list[dict], list[str], list[str]]:
    """``(rows, columns, metric names)`` of ``runs.csv``; a run without a record is ``status = missing``."""
    grid = list(manifest["grid"])
    metrics: dict[str, None] = {}
    for r in records.values():
        metrics.update(dict.fromkeys(r.get("metrics", {})))
    rows = []
    for run in manifest["runs"]:
        rec = records.get(run["key"], {"status": "missing", "error": "not run (interrupted, or its worker died)"})
        row = {"key": run["key"], **{f"grid:{k}": run["cell"][k] for k in grid}, "seed": run["seed"],
               "variant": run["variant"]}
        row.update({c: rec.get(c) for c in RUN_COLUMNS[3:]})
        row.update(rec.get("metrics", {}))
        if run.get("honest"):
            network_over(row, run["honest"])
        rows.append(row)
    cols = ["key", *[f"grid:{k}" for k in grid], *RUN_COLUMNS[1:], *metrics]
    return rows, cols, list(metrics)


def network_over(row: dict, honest: list[int]) -> None:
    """Set the row's ``rms_<window>_network`` to the RMS over the agents ``honest`` (1-based) and every joint, from
    its per agent-joint RMS errors, as ``metrics_of`` computes it: the cell's honest agents, the same for every
    variant, in place of the run's own."""
    for name in [k for k in row if k.startswith("rms_") and k.endswith("_network")]:
        w = name[len("rms_"):-len("_network")]
        table = []
        for a in honest:
            per, j = [], 1
            while f"rms_{w}_a{a}_j{j}" in row:
                per.append(row[f"rms_{w}_a{a}_j{j}"])
                j += 1
            table.append(per)
        values = np.asarray(table, dtype=float)
        if values.size and row.get("status") == "ok":
            row[name] = float(np.sqrt(np.mean(values ** 2)))


def _groups(rows: list[dict], grid: list[str]):
    """``(cell values tuple, variant) -> rows`` in first-seen order."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault((tuple(_fmt(r[f"grid:{k}"]) for k in grid), r["variant"]), []).append(r)
    return out


def _bootstrap_ci(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """95 % BCa intervals of the mean of each row of ``x (metrics, samples)`` (all finite)."""
    from scipy.stats import bootstrap

    lo = np.full(x.shape[0], math.nan)
    hi = lo.copy()
    if x.shape[1] < 2:
        return lo, hi
    flat = np.ptp(x, axis=1) == 0
    lo[flat] = hi[flat] = x[flat, 0]
    live = ~flat
    if live.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = bootstrap((x[live],), np.mean, axis=-1, vectorized=True, n_resamples=N_RESAMPLES,
                            confidence_level=0.95, method="BCa", rng=np.random.default_rng(20261215))
        lo[live], hi[live] = res.confidence_interval
    return lo, hi


def _stats_rows(values: np.ndarray) -> list[dict]:
    """Per row of ``values (metrics, samples)`` (NaN: no value): n, mean, std, CI."""
    ok = np.isfinite(values)
    out: list[dict] = [{} for _ in range(values.shape[0])]
    # rows with the same pattern of finite samples share one vectorised bootstrap
    patterns: dict[bytes, list[int]] = {}
    for i in range(values.shape[0]):
        patterns.setdefault(ok[i].tobytes(), []).append(i)
    for idx in patterns.values():
        x = values[np.ix_(idx, np.flatnonzero(ok[idx[0]]))]
        n = x.shape[1]
        mean = x.mean(axis=1) if n else np.full(len(idx), math.nan)
        std = x.std(axis=1, ddof=1) if n > 1 else np.full(len(idx), math.nan)
        lo, hi = _bootstrap_ci(x) if n else (mean, mean)
        for k, i in enumerate(idx):
            out[i] = {"n": n, "mean": float(mean[k]), "std": float(std[k]), "ci95_low": float(lo[k]),
                      "ci95_high": float(hi[k])}
    return out


def _matrix(rows: list[dict], metrics: list[str]) -> np.ndarray:
    v = np.full((len(metrics), len(rows)), math.nan)
    for j, r in enumerate(rows):
        if r.get("status") == "ok":
            for i, m in enumerate(metrics):
                x = r.get(m)
                if isinstance(x, (int, float)):
                    v[i, j] = x
    return v


def cell_stats(manifest: dict, rows: list[dict], metrics: list[str]) -> tuple[list[dict], list[str]]:
    grid = list(manifest["grid"])
    metrics = [*metrics, *WALL_COLUMNS]
    out = []
    for (cell, variant), group in _groups(rows, grid).items():
        failed = sum(r["status"] not in ("ok",) for r in group)
        for m, st in zip(metrics, _stats_rows(_matrix(group, metrics))):
            out.append({**{f"grid:{k}": v for k, v in zip(grid, cell)}, "variant": variant, "metric": m,
                        "runs": len(group), "not_ok": failed, **st})
    cols = [*[f"grid:{k}" for k in grid], "variant", "metric", "runs", "not_ok", "n", "mean", "std",
            "ci95_low", "ci95_high"]
    return out, cols


def _wilcoxon(d: np.ndarray) -> float:
    from scipy.stats import wilcoxon

    if d.size == 0 or not np.any(d != 0):
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return float(wilcoxon(d).pvalue)
        except ValueError:
            return math.nan


def holm(p) -> np.ndarray:
    """Holm's step-down adjustment of the p-values ``p`` (NaN: not tested, left NaN)."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, math.nan)
    live = np.flatnonzero(np.isfinite(p))
    if live.size:
        order = live[np.argsort(p[live], kind="stable")]
        k = live.size
        adj = np.minimum(1.0, np.maximum.accumulate(p[order] * (k - np.arange(k))))
        out[order] = adj
    return out


def tost_ratio(a: np.ndarray, b: np.ndarray, margin: float = EQUIVALENCE_MARGIN) -> float:
    """The TOST p-value that b/a is within [1/(1 + margin), 1 + margin], from paired positive samples."""
    from scipy.stats import ttest_1samp

    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    if ok.sum() < 3 or ok.sum() < a.size:
        return math.nan
    d = np.log(b[ok]) - np.log(a[ok])
    bound = math.log1p(margin)
    if np.ptp(d) <= 1e-12 * max(1.0, float(np.abs(d).max())):  # the same ratio in every seed
        return 0.0 if abs(d[0]) < bound else 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lower = ttest_1samp(d, -bound, alternative="greater").pvalue
        upper = ttest_1samp(d, bound, alternative="less").pvalue
    return float(max(lower, upper))


def is_endpoint(metric: str) -> bool:
    """The study's fixed endpoints (docs/study.md): the network and worst-agent-joint RMS of every window."""
    return metric.startswith("rms_") and metric.endswith(("_network", "_worst"))


def _ratio_ci(xa: np.ndarray, xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """95 % paired BCa intervals of mean(b)/mean(a), per row of ``xa, xb (metrics, seeds)`` (all finite)."""
    from scipy.stats import bootstrap

    lo = np.full(xa.shape[0], math.nan)
    hi = lo.copy()
    if xa.shape[1] < 2:
        return lo, hi
    ma = xa.mean(axis=1)
    live = (ma != 0) & ((np.ptp(xa, axis=1) > 0) | (np.ptp(xb, axis=1) > 0))
    flat = (ma != 0) & ~live
    lo[flat] = hi[flat] = xb[flat].mean(axis=1) / ma[flat]
    if live.any():
        def ratio(a, b, axis=-1):
            with np.errstate(divide="ignore", invalid="ignore"):
                return b.mean(axis=axis) / a.mean(axis=axis)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = bootstrap((xa[live], xb[live]), ratio, paired=True, axis=-1, vectorized=True,
                            n_resamples=N_RESAMPLES, confidence_level=0.95, method="BCa",
                            rng=np.random.default_rng(20261222))
        lo[live], hi[live] = res.confidence_interval
    return lo, hi


def _worst_rank_p(xa: np.ndarray, xb: np.ndarray, a_bad: np.ndarray, b_bad: np.ndarray) -> float:
    """Wilcoxon over every seed, a run that did not finish ranked worse than any that did."""
    if not (a_bad.any() or b_bad.any()):
        return math.nan
    finite = np.concatenate([xa[np.isfinite(xa)], xb[np.isfinite(xb)]])
    worst = (np.abs(finite).max() if finite.size else 1.0) * 10.0 + 1.0
    a = np.where(a_bad, worst, xa)
    b = np.where(b_bad, worst, xb)
    keep = np.isfinite(a) & np.isfinite(b)
    return _wilcoxon(a[keep] - b[keep])


def comparisons(manifest: dict, rows: list[dict], metrics: list[str]) -> tuple[list[dict], list[str]]:
    """Paired (same cell, same seed) differences between every two variants, in the plan's variant order."""
    grid = list(manifest["grid"])
    groups = _groups(rows, grid)
    cells = list(dict.fromkeys(c for c, _ in groups))
    out = []
    for cell in cells:
        for a, b in itertools.combinations(manifest["variants"], 2):
            ra = {r["seed"]: r for r in groups.get((cell, a), [])}
            rb = {r["seed"]: r for r in groups.get((cell, b), [])}
            seeds = [s for s in ra if s in rb]
            xa = _matrix([ra[s] for s in seeds], metrics)
            xb = _matrix([rb[s] for s in seeds], metrics)
            a_bad = np.array([ra[s].get("status") != "ok" for s in seeds], dtype=bool)
            b_bad = np.array([rb[s].get("status") != "ok" for s in seeds], dtype=bool)
            d = xa - xb
            st = _stats_rows(d)
            both = np.isfinite(d)
            ratio_lo, ratio_hi = np.full(len(metrics), math.nan), np.full(len(metrics), math.nan)
            patterns: dict[bytes, list[int]] = {}
            for i in range(len(metrics)):
                patterns.setdefault(both[i].tobytes(), []).append(i)
            for idx in patterns.values():
                cols = np.flatnonzero(both[idx[0]])
                if cols.size:
                    ratio_lo[idx], ratio_hi[idx] = _ratio_ci(xa[np.ix_(idx, cols)], xb[np.ix_(idx, cols)])
            for i, m in enumerate(metrics):
                ok = both[i]
                ma, mb = (float(x[i, ok].mean()) if ok.any() else math.nan for x in (xa, xb))
                out.append({**{f"grid:{k}": v for k, v in zip(grid, cell)}, "a": a, "b": b, "metric": m,
                            "n": int(ok.sum()), "a_not_ok": int(a_bad.sum()), "b_not_ok": int(b_bad.sum()),
                            "mean_a": ma, "mean_b": mb, "mean_diff": st[i]["mean"],
                            "diff_ci95_low": st[i]["ci95_low"], "diff_ci95_high": st[i]["ci95_high"],
                            "ratio_b_over_a": mb / ma if ma else math.nan,
                            "ratio_ci95_low": float(ratio_lo[i]), "ratio_ci95_high": float(ratio_hi[i]),
                            "a_lower": int((d[i, ok] < 0).sum()), "b_lower": int((d[i, ok] > 0).sum()),
                            "wilcoxon_p": _wilcoxon(d[i, ok]),
                            "equivalence_p": tost_ratio(xa[i, ok], xb[i, ok]) if ok.any() else math.nan,
                            "wilcoxon_p_worst_rank": _worst_rank_p(xa[i], xb[i], a_bad, b_bad),
                            "family": "endpoint" if is_endpoint(m) else "secondary"})
    # Holm within each family: one pair of variants, its endpoints over every cell, or its other metrics
    fam: dict[tuple, list[int]] = {}
    for k, r in enumerate(out):
        fam.setdefault((r["a"], r["b"], r["family"]), []).append(k)
    for idx in fam.values():
        for k, p in zip(idx, holm([out[k]["wilcoxon_p"] for k in idx])):
            out[k]["wilcoxon_p_holm"] = float(p)
    cols = [*[f"grid:{k}" for k in grid], "a", "b", "metric", "family", "n", "a_not_ok", "b_not_ok", "mean_a",
            "mean_b", "mean_diff", "diff_ci95_low", "diff_ci95_high", "ratio_b_over_a", "ratio_ci95_low",
            "ratio_ci95_high", "a_lower", "b_lower", "wilcoxon_p", "wilcoxon_p_holm", "equivalence_p",
            "wilcoxon_p_worst_rank"]
    return out, cols


def focus_metrics(metrics: Iterable[str], agents: list[int], joints: list[int]) -> list[str]:
    """The RMS errors of the focus agents and joints in every window, then the selection flips."""
    want = {f"_a{a}_j{j}" for a in agents for j in joints}
    out = [m for m in metrics if m.startswith("rms_") and any(m.endswith(w) for w in want)]
    return out + [m for m in ("selection_flips", "missed_detections", "false_alarms", "assumption2_violations") if m in metrics]
