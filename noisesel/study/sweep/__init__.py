"""Sweeps: a grid of config values × seeds × variants, run on Dask, resumable, with statistics.

::

    plan = make_plan("configs/paper.toml", parse_seeds("1-32"), parse_grid(["selection.xi=[0.1,0.1,0.1],[0.2,0.2,0.2]"]))
    with open_client("local", workers=2) as client:
        run_plan(plan, "results/paper-sweep", client)
    tables = write_tables("results/paper-sweep")

Layout of the output folder:

- ``sweep.json``: the plan (config, seeds, grid, ``--set`` values, variants, every run's key);
- ``runs/<key>.toml`` and ``runs/<key>.json``: each run's resolved config and its record,
  written atomically as the run finishes; a rerun skips the keys it finds;
- ``runs.csv``, ``cells.csv``, ``comparisons.csv`` (:mod:`noisesel.study.sweep.tables`);
- ``plots/``: PNGs (:mod:`noisesel.study.sweep.figures`).
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from noisesel.errors import ConfigError, Problem
from noisesel.files import write_atomic
from noisesel.study.sweep.cluster import TLS, open_client
from noisesel.study.sweep.plan import (
    MAX_RUNS,
    MAX_SEEDS,
    Plan,
    Run,
    cell_honest,
    cell_label,
    make_plan,
    parse_grid,
    parse_seeds,
)
from noisesel.study.sweep.runs import RunStore, execute, metrics_of
from noisesel.study.sweep.tables import (
    RUN_COLUMNS,
    cell_stats,
    comparisons,
    focus_metrics,
    network_over,
    run_rows,
    write_csv,
)

__all__ = ["MAX_RUNS", "MAX_SEEDS", "Plan", "Run", "TLS", "Outcome", "Tables", "cell_label", "check_sweep_dir",
           "execute", "make_plan", "metrics_of", "open_client", "parse_grid", "parse_seeds", "run_plan",
           "write_tables", "refresh_tables"]

MANIFEST = "sweep.json"


def check_sweep_dir(out_dir: Path, where: str = "--out") -> None:
    """Refuse a file, or a non-empty folder that is not a sweep's (it would be mixed into)."""
    p = Path(out_dir)
    if p.exists() and not p.is_dir():
        raise ConfigError(Problem(where, f"{p} is a file; give a folder for the sweep's tables"))
    if p.is_dir() and any(p.iterdir()) and not (p / MANIFEST).is_file():
        raise ConfigError(Problem(where, f"{p} is a non-empty folder that holds no sweep ({MANIFEST}); "
                                  "give a new folder or an earlier sweep's"))
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError(Problem(where, f"{parent} is a file, so {p} cannot be made"))


@dataclass
class Outcome:
    runs: int                 #: distinct runs in the plan
    skipped: int              #: found finished in the folder
    finished: int = 0         #: finished now (any status)
    lost: dict[str, str] = field(default_factory=dict)  #: key -> why (a worker died too often), not saved


def run_plan(plan: Plan, out_dir: str | Path, client, *,
             on_start: Optional[Callable[[int, int], None]] = None,
             on_done: Optional[Callable[[str, Optional[dict]], None]] = None) -> Outcome:
    """Run the plan's missing runs on ``client`` and save each record as it arrives.

    ``on_start(todo, total)`` is called once, ``on_done(key, record)`` per run
    (``record`` None: lost).  An exception or Ctrl-C cancels the runs in flight;
    every finished run is already on disk.
    """
    from distributed import as_completed

    out_dir = Path(out_dir)
    store = RunStore(out_dir)
    write_atomic(out_dir / MANIFEST, json.dumps(plan.manifest(), indent=1))
    unique = plan.unique()
    for key, run in unique.items():
        store.save_config(key, run.toml)
    todo = [r for k, r in unique.items() if not store.done(k)]
    outcome = Outcome(runs=len(unique), skipped=len(unique) - len(todo))
    if on_start:
        on_start(len(todo), len(unique))
    if not todo:
        return outcome
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(execute, r.toml, r.source, key=f"noisesel-run-{r.key}-{token}"): r.key for r in todo}
    try:
        for fut in as_completed(futures):
            key = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the scheduler gave up on it
                outcome.lost[key] = f"{type(exc).__name__}: {exc}"
                rec = None
            else:
                store.save(key, rec)
                outcome.finished += 1
            if on_done:
                on_done(key, rec)
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
    return outcome


@dataclass
class Tables:
    runs: list[dict]
    cells: list[dict]
    comparisons: list[dict]
    metrics: list[str]
    focus: list[str]          #: the metrics that were plotted and that the CLI shows
    plots: list[Path]


SWEEP_README = """A noisesel sweep (noisesel sweep; docs/sweeps.md).  Rerunning the same command resumes it.

sweep.json        the plan: the config, the grid, the seeds, the variants and every run's key
runs/             per finished run, named by its key: its record (.json) and its resolved config (.toml)
runs.csv          one row per planned run, in plan order: the grid values, seed, variant, status
                  (ok, diverged, error, missing) and every metric
cells.csv         per grid cell, variant and metric: n (finished runs), mean, std and a 95 % BCa
                  bootstrap interval of the mean (ci95_low, ci95_high)
comparisons.csv   per grid cell, pair of variants (a, b) and metric, over the seeds both finished:
                  the mean paired difference a - b (diff_mean) with its bootstrap interval, the ratio
                  of means b / a, a_lower (seeds where a was below b), and the two-sided Wilcoxon
                  signed-rank p-value (wilcoxon_p; not corrected for the many metrics)
plots/            each focus metric against each grid key, mean with its interval, a line per variant

Metrics (units): rms_<window>_a<i>_j<j> and max_<window>_a<i>_j<j>, |q_i - q_0| (rad) per noise-phase
window; torque_max_a<i>_j<j> (N m); effort_exceeded (agent-joints past the URDF limit);
reversals_per_s_* and s_flips_per_s_* (1/s, chattering); selection_flips, flips_a<i> (count);
first_drop_*, delay_* and cut_off_s (s); missed_detections, false_alarms, assumption2_violations (count).

{seeds} seed(s).  {note}
"""


def small_sample_note(seeds: int) -> str:
    """What a small number of seeds means for the tables' p-values and intervals ('' from 10 seeds on)."""
    if seeds >= 10:
        return ""
    p_min = 2.0 ** (1 - seeds) if seeds > 0 else 1.0
    reach = ", so no comparison can reach p < 0.05" if p_min >= 0.05 else ""
    return (f"With {seeds} seed(s) the smallest two-sided Wilcoxon p attainable is 2 / 2^{seeds} = {p_min:.3g}"
            f"{reach}; BCa bootstrap intervals are unreliable below about 10 seeds (often too narrow): read the "
            "per-seed values in runs.csv.")


def write_tables(out_dir: str | Path, *, plots: str = "focus") -> Tables:
    """Build ``runs.csv``, ``cells.csv``, ``comparisons.csv`` and the plots from what the folder holds.

    ``plots``: ``"focus"`` (the focus agents' RMS errors, the flips and the missed
    detections), ``"all"`` (every metric) or ``"none"``.
    """
    from noisesel.study.sweep.figures import plot_cells

    out_dir = Path(out_dir)
    manifest = json.loads((out_dir / MANIFEST).read_text())
    store = RunStore(out_dir)
    records = {k: store.load(k) for k in dict.fromkeys(r["key"] for r in manifest["runs"]) if store.has(k)}
    rows, cols, metrics = run_rows(manifest, records)
    write_atomic(out_dir / "runs.csv", write_csv(rows, cols))
    stats, scols = cell_stats(manifest, rows, metrics)
    write_atomic(out_dir / "cells.csv", write_csv(stats, scols))
    comps, ccols = comparisons(manifest, rows, metrics)
    write_atomic(out_dir / "comparisons.csv", write_csv(comps, ccols))
    write_atomic(out_dir / "README.txt", SWEEP_README.format(seeds=len(manifest["seeds"]),
                                                            note=small_sample_note(len(manifest["seeds"])) or
                                                            "With this many seeds the tests have their usual power."))
    ok = next((r for r in records.values() if r["status"] == "ok"), None)
    focus = focus_metrics(metrics, ok["focus_agents"], ok["focus_joints"]) if ok else []
    chosen = {"focus": focus, "all": metrics, "none": []}[plots]
    written = plot_cells(manifest, stats, chosen, out_dir) if chosen else []
    return Tables(runs=rows, cells=stats, comparisons=comps, metrics=metrics, focus=focus, plots=written)


def refresh_tables(out_dir: str | Path) -> Tables:
    """Rebuild a sweep's tables from its ``runs.csv`` alone, where the run records are not at hand (the committed
    studies keep only the tables): the cells' honest agents are found again from the config (as the planner finds
    them), every run's network endpoints are recomputed over them from its per agent-joint errors, and
    ``runs.csv``, ``cells.csv`` and ``comparisons.csv`` are written again.  The plots are left as they are.
    """
    import csv

    out_dir = Path(out_dir)
    manifest = json.loads((out_dir / MANIFEST).read_text())
    with open(out_dir / "runs.csv", newline="") as f:
        reader = csv.DictReader(f)
        columns, raw = list(reader.fieldnames or []), list(reader)
    if len(raw) != len(manifest["runs"]):
        raise ValueError(f"{out_dir / 'runs.csv'} has {len(raw)} rows for the {len(manifest['runs'])} runs of "
                         f"{MANIFEST}")
    honest = cell_honest(manifest["config"], manifest.get("sets", {}), [r["cell"] for r in manifest["runs"]])
    text = {"key", "variant", "status", "error", "engine"}
    rows, metrics = [], [c for c in columns if c not in RUN_COLUMNS and not c.startswith("grid:")]
    for run, r in zip(manifest["runs"], raw):
        row = {"key": r["key"], **{f"grid:{k}": run["cell"][k] for k in manifest["grid"]}, "seed": run["seed"]}
        for c in columns:
            if c in row:
                continue
            v = r[c]
            row[c] = v if c in text else (None if v == "" else float(v))
        run["honest"] = list(honest[json.dumps(run["cell"], sort_keys=True)])
        network_over(row, run["honest"])
        rows.append(row)
    write_atomic(out_dir / "runs.csv", write_csv(rows, columns))
    stats, scols = cell_stats(manifest, rows, metrics)
    write_atomic(out_dir / "cells.csv", write_csv(stats, scols))
    comps, ccols = comparisons(manifest, rows, metrics)
    write_atomic(out_dir / "comparisons.csv", write_csv(comps, ccols))
    write_atomic(out_dir / MANIFEST, json.dumps(manifest, indent=1))
    return Tables(runs=rows, cells=stats, comparisons=comps, metrics=metrics, focus=[], plots=[])
