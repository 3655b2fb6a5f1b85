"""Detection delay against false alarms: simulated, with the window statistics' prediction beside it.

The scenario is study 3's (configs/studies/detection.toml): the paper's four Omnis, ξ = 0.2, agent 3's joint 1
observed.  Two kinds of cell, each over seeds 1-32 and windows N = 100, 200, 400:

- **false-alarm cells**, R/ξ = 0.5, 0.75, 0.9: agent 3's joint 1 has that variance from t = 0 on (15 s);
- **delay cells**, R/ξ = 1.1, 1.25, 1.5, 2, 5: it steps from 0.01 to that variance at 4 s (8 s).

Each run records the noise level ω of that joint at every step.  Two rules are read off the same trace:
the paper's (eq. 16: out while ω > ξ) and the posterior rule (``posterior-threshold``, α = 0.01 and 0.1: out
from ω > drop level until ω < readmission level).  The rules are applied to the trace at the selection
updates (every T_ns = 0.1 s, after the start-up t < 2 s) rather than run in closed loop, so one run serves
every rule; ω itself does not depend on which rule the receivers apply.

The prediction (docs/theory.md, "Detection from the window statistics"): with the window full of samples of
variance R_eff, ``ω (ε₀ + N + 1 + p) − Φ₀`` is R_eff times a χ²_N variable, so the probability that one
update finds ω above a level c is ``chi2.sf((c (ε₀ + N + 1 + p) − Φ₀) / R_eff, N)``.  R_eff is R plus the
filter's prior position variance, which is measured in the same run as the mean squared error of q̂ (it is
not fitted to ω).  The windows of updates ``ceil(N h / T_ns)`` apart do not overlap, so those updates are
independent draws: for the paper's memoryless rule, the simulated rate and its 95 % Wilson interval are taken
over them.  The posterior rule has memory, so its states are correlated in time: its interval is over the 32
runs (Wilson with n = 32, conservative for the mean of per-run fractions), and its prediction is the two-state
chain over each run's updates, in use when the window first holds only the current variance.  The median delay
is predicted by the step k at which the window's mean crosses the level,

    k* = (c (ε₀ + N + 1 + p) − Φ₀ − N R_old) / (R_new − R_old),

where the chain drops with p_drop = P(ω > drop level) and readmits with p_readmit = P(ω < readmission level)
at each update.

    python docs/examples/detection_curves.py            # runs what is missing, then writes the data and figure
    python docs/examples/detection_curves.py --table    # every cell, from the data
    python docs/examples/detection_curves.py --doc      # the table of docs/study.md, section 3b

Writes docs/data/studies/detection_curves/{runs.npz,cells.csv} and docs/figures/detection_curves.png.
About 12 minutes on two cores.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "data" / "studies" / "detection_curves"
FIGURE = ROOT / "docs" / "figures" / "detection_curves.png"
XI = 0.2
FALSE_ALARM_RATIOS = (0.5, 0.75, 0.9)
DELAY_RATIOS = (1.1, 1.25, 1.5, 2.0, 5.0)
WINDOWS = (100, 200, 400)
ALPHAS = (0.01, 0.1)
RULES = (None,) + ALPHAS  # None: the paper's rule
SEEDS = range(1, 33)
STEP_T = 4.0
START_UP = 2.0
AGENT, JOINT = 2, 0  # 0-based: agent 3, joint 1


def _schedule(ratio: float) -> list[dict]:
    base = [[0.01, 0.01, 0.01], [0.01, 0.01, 0.01], [0.01, 0.08, 0.08], [0.03, 0.03, 0.03]]
    stepped = [row[:] for row in base]
    stepped[AGENT][JOINT] = ratio * XI
    if ratio < 1:
        return [{"t": 0.0, "R": stepped}]
    return [{"t": 0.0, "R": base}, {"t": STEP_T, "R": stepped}]


def _config(ratio: float, window: int, seed: int):
    import noisesel

    cfg = noisesel.load_config(ROOT / "configs" / "studies" / "detection.toml").variant("with-selection")
    return noisesel.with_overrides(cfg, {"noise.schedule": _schedule(ratio), "estimator.window": window,
                                         "simulation.duration": 15.0 if ratio < 1 else 8.0,
                                         "simulation.seed": seed, "simulation.engine": "native",
                                         "output.decimation": 1})


EVERY = 100  # steps between selection updates (T_ns = 0.1 s, h = 1 ms)


def _one(job: tuple[float, int, int]) -> tuple[tuple[float, int, int], np.ndarray, np.ndarray, float]:
    """For one run: ω of the observed joint at the selection updates; the steps after the change at which ω
    first exceeds each rule's drop level (``RULES`` order, -1: never); and the mean squared error of its q̂
    where its variance is R (the filter's share of the innovations)."""
    from noisesel.sim.scenario import Scenario

    ratio, window, seed = job
    warnings.simplefilter("ignore")
    r = Scenario(_config(ratio, window, seed)).run()
    t = np.asarray(r.t)
    omega = np.asarray(r.noise_level)[:, AGENT, JOINT]
    after = t >= (START_UP if ratio < 1 else STEP_T + window * 1e-3)
    err = np.asarray(r.q_hat)[:, AGENT, JOINT] - np.asarray(r.q)[:, AGENT, JOINT]
    k0 = 0 if ratio < 1 else int(round(STEP_T / 1e-3))
    crossings = []
    for alpha in RULES:
        above = np.flatnonzero(omega[k0:] > rule_levels(window, alpha)[0])
        crossings.append(int(above[0]) if above.size else -1)
    return job, omega[::EVERY].copy(), np.array(crossings), float(np.mean(err[after] ** 2))


def simulate(workers: int) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "runs.npz"
    have = dict(np.load(path)) if path.exists() else {}
    jobs = [(r, n, s) for r in FALSE_ALARM_RATIOS + DELAY_RATIOS for n in WINDOWS for s in SEEDS
            if f"omega_{r}_{n}_{s}" not in have]
    print(f"{len(jobs)} runs to do ({len(have) // 3} in {path.relative_to(ROOT)})", file=sys.stderr)
    done = 0
    with ProcessPoolExecutor(workers) as pool:
        for (r, n, s), omega, crossings, mse in pool.map(_one, jobs, chunksize=4):
            have[f"omega_{r}_{n}_{s}"], have[f"cross_{r}_{n}_{s}"] = omega, crossings
            have[f"mse_{r}_{n}_{s}"] = np.float64(mse)
            done += 1
            if done % 24 == 0 or done == len(jobs):
                print(f"  {done}/{len(jobs)}", file=sys.stderr)
                np.savez_compressed(path, **have)


# ---------------------------------------------------------------- the prediction
def _estimator(window: int) -> dict:
    """ε₀, p and Φ₀ of the observed channel for the shipped estimator with window N."""
    est = _config(1.5, window, 1).estimator
    return {"window": window, "prior_shape": est.prior_shape, "p": est.p,
            "prior_scale": 0.01 * (est.prior_shape + 1.0 + est.p)}


def exceed_probability(level: float, r_eff: float, window: int) -> float:
    from noisesel.model.noise import window_exceed_probability

    return window_exceed_probability(level, r_eff, **_estimator(window))


def median_delay_steps(level: float, r_old: float, r_new: float, window: int) -> float:
    from noisesel.model.noise import window_crossing_steps

    return window_crossing_steps(level, r_old, r_new, **_estimator(window))


def rule_levels(window: int, alpha: float | None) -> tuple[float, float]:
    """(drop, readmit) levels of the paper's rule (α None) or of the posterior rule."""
    if alpha is None:
        return XI, XI
    from noisesel.components.selection import posterior_levels

    post = _config(1.5, window, 1).estimator.noise_posterior()
    drop, readmit = posterior_levels(np.array([XI]), alpha, post)
    return float(drop[0]), float(readmit[0])


# ---------------------------------------------------------------- the measurement
def wilson(k: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, c - h), min(1.0, c + h)


def out_states(omega_at_updates: np.ndarray, drop: float, readmit: float) -> np.ndarray:
    """Whether the joint is out of use after each update (hysteresis between the two levels; eq. 16 when equal)."""
    out = np.zeros(len(omega_at_updates), dtype=bool)
    state = False
    for i, w in enumerate(omega_at_updates):
        if drop == readmit:
            state = w > drop
        elif state:
            state = not (w < readmit)
        else:
            state = w > drop
        out[i] = state
    return out


def chain_out(p_d: float, p_r: float, first: int, observed: np.ndarray) -> float:
    """The mean P(out of use) over the updates ``observed`` of the two-state chain that is in use at update
    ``first`` and, at each later update, drops with probability p_d and is readmitted with p_r."""
    p_out, k, acc = 0.0, first, 0.0
    for u in observed:
        while k < u:
            p_out = p_out * (1.0 - p_r) + (1.0 - p_out) * p_d
            k += 1
        acc += p_out
    return acc / len(observed)


def cells() -> list[dict]:
    data = dict(np.load(OUT / "runs.npz"))
    h = 1e-3
    rows = []
    for n in WINDOWS:
        thin = max(1, math.ceil(n / EVERY))
        for ri, alpha in enumerate(RULES):
            drop, readmit = rule_levels(n, alpha)
            rule = "paper" if alpha is None else f"posterior α={alpha:g}"
            for ratio in FALSE_ALARM_RATIOS + DELAY_RATIOS:
                R = ratio * XI
                kept, delays, drops, flips, mses = [], [], [], [], []
                for s in SEEDS:
                    omega = data[f"omega_{ratio}_{n}_{s}"]
                    mses.append(float(data[f"mse_{ratio}_{n}_{s}"]))
                    t = np.arange(len(omega)) * EVERY * h
                    state = out_states(omega, drop, readmit)
                    if ratio < 1:
                        sel = t >= START_UP
                    else:
                        sel = t >= STEP_T + n * h + 0.2
                        cross = int(data[f"cross_{ratio}_{n}_{s}"][ri])
                        delays.append(cross * h if cross >= 0 else math.inf)
                        after = state[t >= STEP_T]
                        flips.append(max(0, int(np.sum(after[1:] != after[:-1])) - 1))
                        out_at = np.flatnonzero(after)
                        drops.append(out_at[0] * EVERY * h if out_at.size else math.inf)
                    kept.append(state[sel][::thin])
                    observed = np.flatnonzero(sel)[::thin]
                r_eff = R + float(np.mean(mses))
                pts = np.concatenate(kept)
                target = pts if ratio < 1 else ~pts                 # false alarms: out; flicker: back in
                k, m = int(target.sum()), int(target.size)
                p_d = exceed_probability(drop, r_eff, n)
                if alpha is None:
                    # memoryless: every observed update is an independent draw of P(ω > ξ)
                    lo, hi = wilson(k, m)
                    pred = p_d if ratio < 1 else 1.0 - p_d
                else:
                    # a rule with memory: its states are correlated in time, so the interval is over the runs
                    # (Wilson with n = 32 runs: conservative for a mean of per-run fractions in [0, 1]), and
                    # the prediction is the two-state chain over the run's own updates, started in use once
                    # the window holds only the current variance
                    per_run = [float(np.mean(x if ratio < 1 else ~x)) for x in kept]
                    lo, hi = wilson(sum(per_run), len(per_run))
                    p_r = 1.0 - exceed_probability(readmit, r_eff, n)
                    start = (0.0 if ratio < 1 else STEP_T) + n * h
                    out = chain_out(p_d, p_r, int(math.ceil(start / (EVERY * h) - 1e-9)), observed)
                    pred = out if ratio < 1 else 1.0 - out
                row = {"window": n, "rule": rule, "drop_level": drop, "readmit_level": readmit, "R_over_xi": ratio,
                       "R_eff": r_eff, "updates": m, "events": k, "rate": k / m, "rate_ci95_low": lo,
                       "rate_ci95_high": hi, "rate_predicted": pred, "inside_ci": bool(lo <= pred <= hi)}
                if ratio > 1:
                    d = np.array(delays)
                    k_star = median_delay_steps(drop, 0.01, r_eff, n)
                    dd = np.array(drops)
                    row.update({"median_delay_s": float(np.median(d)), "slowest_delay_s": float(np.max(d)),
                                "missed": int(np.sum(~np.isfinite(d))), "median_delay_predicted_s": k_star * h,
                                "median_drop_s": float(np.median(dd)), "never_dropped": int(np.sum(~np.isfinite(dd))),
                                "extra_flips_per_run": float(np.mean(flips))})
                rows.append(row)
    return rows


def write(rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(OUT / "cells.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    colours = {"paper": "C0", "posterior α=0.01": "C3", "posterior α=0.1": "C1"}
    markers = dict(zip(WINDOWS, "os^"))
    for ax, ratios in ((axes[0], FALSE_ALARM_RATIOS), (axes[1], DELAY_RATIOS)):
        for n, marker in markers.items():
            for shift, (rule, c) in zip((-0.006, 0.0, 0.006), colours.items()):
                sel = [r for r in rows if r["window"] == n and r["rule"] == rule and r["R_over_xi"] in ratios]
                x = np.array([r["R_over_xi"] for r in sel])
                if ratios is FALSE_ALARM_RATIOS:
                    y = np.array([r["rate"] for r in sel])
                    if rule == "paper":                      # the posterior's intervals are over runs: see cells.csv
                        err = [y - [r["rate_ci95_low"] for r in sel], [r["rate_ci95_high"] for r in sel] - y]
                        ax.errorbar(x + shift, y, yerr=err, fmt=marker, color=c, ms=4, capsize=2, lw=0.8)
                    else:
                        ax.plot(x + shift, y, marker, color=c, ms=4)
                    ax.plot(x, [r["rate_predicted"] for r in sel], "-", color=c, lw=0.8, alpha=0.7)
                else:
                    ax.plot(x, [r["median_delay_s"] for r in sel], marker, color=c, ms=4)
                    ax.plot(x, [r["median_delay_predicted_s"] for r in sel], "-", color=c, lw=0.8, alpha=0.7)
        ax.set_xlabel("R / ξ")
    axes[0].set_title("false alarms: fraction of updates with the joint out of use", fontsize=9)
    axes[1].set_title("median delay (s) until ω first exceeds the drop level", fontsize=9)
    axes[0].set_yscale("symlog", linthresh=1e-3)
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    handles = ([Line2D([], [], color=c, lw=1.5, label=rule) for rule, c in colours.items()]
               + [Line2D([], [], color="0.3", marker=mk, ls="", label=f"N = {n}") for n, mk in markers.items()])
    axes[0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.text(0.5, 0.005, "markers: simulated, 32 seeds (the paper's rule with its 95 % Wilson interval); lines: the "
             "χ²_N prediction (delay: the window mean's crossing; missing where a full window stays below the level)",
             ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=130)


def table() -> None:
    rows = list(csv.DictReader(open(OUT / "cells.csv")))
    print("| N | rule | levels (drop / readmit) | R/ξ | rate (95 % CI) | predicted | median delay (pred.) | flips |")
    print("| ---: | --- | --- | ---: | --- | ---: | --- | ---: |")
    for r in rows:
        delay = (f"{float(r['median_delay_s']):.3f} ({float(r['median_delay_predicted_s']):.3f})"
                 if r.get("median_delay_s") else "")
        flips = f"{float(r['extra_flips_per_run']):.2f}" if r.get("extra_flips_per_run") else ""
        print(f"| {r['window']} | {r['rule']} | {float(r['drop_level']):.3f} / {float(r['readmit_level']):.3f} | "
              f"{float(r['R_over_xi']):g} | {float(r['rate']):.4f} ({float(r['rate_ci95_low']):.4f}–"
              f"{float(r['rate_ci95_high']):.4f}) | {float(r['rate_predicted']):.4f} | {delay} | {flips} |")


def doc_table() -> None:
    """The table of docs/study.md, section 3b: per window and rule, the false alarms at 0.9 ξ, and the delay,
    the time back in use and the extra changes after a step to 1.25 ξ."""
    rows = list(csv.DictReader(open(OUT / "cells.csv")))
    at = {(int(r["window"]), r["rule"], float(r["R_over_xi"])): r for r in rows}
    print("| N | rule (drop / readmit level) | 0.9 ξ: updates out of use, simulated [95 % CI] / predicted | "
          "1.25 ξ: median delay (s) of ω above the drop level, simulated / predicted | 1.25 ξ: median delay (s) "
          "of the drop (runs never dropped) | 1.25 ξ: updates back in use, simulated / predicted | "
          "1.25 ξ: extra changes per run |")
    print("| ---: | --- | --- | --- | --- | --- | ---: |")
    for n in WINDOWS:
        for rule in ("paper", "posterior α=0.01", "posterior α=0.1"):
            a, b = at[(n, rule, 0.9)], at[(n, rule, 1.25)]
            pred = float(b["median_delay_predicted_s"])
            print(f"| {n} | {rule} ({float(a['drop_level']):.3f} / {float(a['readmit_level']):.3f}) | "
                  f"{float(a['rate']):.3f} [{float(a['rate_ci95_low']):.3f}, {float(a['rate_ci95_high']):.3f}] / "
                  f"{float(a['rate_predicted']):.3f} | {float(b['median_delay_s']):.3f} / "
                  f"{'never' if math.isinf(pred) else f'{pred:.3f}'} | {float(b['median_drop_s']):.1f} "
                  f"({b['never_dropped']}) | {float(b['rate']):.3f} / "
                  f"{float(b['rate_predicted']):.3f} | {float(b['extra_flips_per_run']):.2f} |")
    inside = sum(r["inside_ci"] == "True" for r in rows)
    print(f"\n{inside} of {len(rows)} cells have the predicted rate inside the simulated 95 % interval.")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", action="store_true", help="print every cell from the data and stop")
    ap.add_argument("--doc", action="store_true", help="print the table of docs/study.md from the data and stop")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.doc:
        doc_table()
    elif args.table:
        table()
    else:
        simulate(args.workers)
        write(cells())
        print(f"wrote {(OUT / 'cells.csv').relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}", file=sys.stderr)
