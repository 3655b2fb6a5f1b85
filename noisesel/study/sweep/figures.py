"""A sweep's plots: each metric against each grid key, mean with its 95 % CI band, a line per variant.

With more than one grid key, each line also holds the other keys fixed (the
legend says at what).  Without a grid, ``variants.png`` shows each plotted
metric's mean and CI per variant.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

__all__ = ["plot_cells"]


def _numeric(values: list) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _label(v) -> str:
    import json

    return v if isinstance(v, str) else json.dumps(v)


def metric_unit(metric: str) -> str:
    """The unit of a sweep metric (noisesel.study.sweep.runs.metrics_of names them), as an axis label suffix."""
    if metric.startswith(("rms_", "max_")):
        return " (rad)"
    if metric.startswith("torque_max"):
        return " (N m)"
    if metric.startswith(("reversals_per_s", "s_flips_per_s")):
        return " (1/s)"
    if metric.startswith(("delay_", "first_drop_")) or metric == "cut_off_s":
        return " (s)"
    return " (count)"


def plot_cells(manifest: dict, stats: list[dict], metrics: list[str], out_dir: Path) -> list[Path]:
    """Write the PNGs of ``metrics`` under ``out_dir/plots``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from noisesel.study.sweep.tables import _fmt

    grid: dict[str, list] = manifest["grid"]
    variants: list[str] = manifest["variants"]
    by = {(tuple(s[f"grid:{k}"] for k in grid), s["variant"], s["metric"]): s for s in stats}
    plots = out_dir / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    written = []
    if not any(len(v) > 1 for v in grid.values()):
        cell = tuple(_fmt(v[0]) for v in grid.values())
        cols = min(3, len(metrics)) or 1
        rows = -(-len(metrics) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
        for ax, m in zip(axes.flat, metrics):
            for i, v in enumerate(variants):
                s = by.get((cell, v, m))
                if s is None or s["n"] == 0:
                    continue
                lo, hi = s["mean"] - s["ci95_low"], s["ci95_high"] - s["mean"]
                ax.errorbar([i], [s["mean"]], yerr=[[max(lo, 0)], [max(hi, 0)]], fmt="o", capsize=4)
            ax.set_xticks(range(len(variants)), variants, fontsize=7)
            ax.set_title(m + metric_unit(m), fontsize=8)
        for ax in list(axes.flat)[len(metrics):]:
            ax.axis("off")
        fig.suptitle(f"mean and 95 % CI over {len(manifest['seeds'])} seeds", fontsize=9)
        fig.tight_layout()
        p = plots / "variants.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        return [p]
    for key, values in grid.items():
        if len(values) < 2:
            continue
        others = [k for k in grid if k != key]
        numeric = _numeric(values)
        x = list(values) if numeric else list(range(len(values)))
        sub = plots / re.sub(r"[^A-Za-z0-9_.-]+", "_", key).strip("_")  # noise.schedule[1].R[2][0] -> noise.schedule_1_.R_2_0
        sub.mkdir(exist_ok=True)
        for m in metrics:
            fig, ax = plt.subplots(figsize=(5.5, 3.6))
            for v, combo in itertools.product(variants, itertools.product(*(grid[k] for k in others))):
                fixed = dict(zip(others, combo))
                pts = []
                for xv, val in zip(x, values):
                    cell = tuple(_fmt(val if k == key else fixed[k]) for k in grid)
                    s = by.get((cell, v, m))
                    if s is not None and s["n"] > 0:
                        pts.append((xv, s["mean"], s["ci95_low"], s["ci95_high"]))
                if not pts:
                    continue
                xs, mean, lo, hi = zip(*pts)
                label = v + "".join(f", {k}={_label(fixed[k])}" for k in others)
                (line,) = ax.plot(xs, mean, "o-", label=label, ms=3)
                ax.fill_between(xs, lo, hi, alpha=0.2, color=line.get_color())
            if not numeric:
                ax.set_xticks(x, [_label(v) for v in values], fontsize=7)
            ax.set_xlabel(key)
            ax.set_ylabel(m + metric_unit(m))
            ax.set_title(f"{m}: mean and 95 % CI over {len(manifest['seeds'])} seeds", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
            fig.tight_layout()
            p = sub / f"{m}.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            written.append(p)
    return written
