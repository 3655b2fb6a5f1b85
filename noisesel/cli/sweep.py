"""``noisesel sweep``: a grid of values and seeds on Dask, with its tables and headline."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from noisesel.cli.app import (
    SET_HELP,
    VARIANT_HELP,
    app,
    console,
    err_console,
    interrupt_exit,
    load_with_overrides,
    parse_sets,
    results_dir,
    user_errors,
)
from noisesel.errors import ConfigError, Problem

SWEEP_EPILOG = (
    "Examples: noisesel sweep configs/paper.toml --seeds 1-32 ; noisesel sweep configs/paper.toml --seeds 1-32 "
    "--grid 'selection.xi=[0.1,0.1,0.1],[0.2,0.2,0.2],[0.4,0.4,0.4]' --out results/xi ; noisesel sweep "
    "configs/paper.toml --scheduler tcp://10.0.0.5:8786. The runs are the cartesian product of every --grid, the "
    "seeds and the config's variants (a variant's own setting of a key wins over --grid and --set). Rerunning "
    "the same command skips the runs already in --out. See docs/sweeps.md.")


def _sweep_headline(tables, manifest: dict) -> Table:
    """The focus agents' RMS errors per cell: each variant's mean [95 % CI] and, for the first two variants,
    the paired comparison (ratio of means, seeds where the first is lower, Wilcoxon p)."""
    grid = list(manifest["grid"])
    variants = manifest["variants"]
    shown = [m for m in tables.focus if m.startswith("rms_")]
    t = Table(title=f"|q - q0| RMS (rad) over the seeds {_seed_text(manifest['seeds'])}: mean [95 % CI]")
    for k in grid:
        t.add_column(k)
    t.add_column("window, agent, joint")
    for v in variants:
        t.add_column(v, justify="right")
    pair = variants[:2] if len(variants) > 1 else None
    if pair:
        t.add_column(f"{pair[1]} / {pair[0]}", justify="right")
        t.add_column(f"{pair[0]} lower", justify="right")
        t.add_column("Wilcoxon p", justify="right")
    cells = {}
    for s in tables.cells:
        cells.setdefault(tuple(s[f"grid:{k}"] for k in grid), {})[(s["variant"], s["metric"])] = s
    comps = {(tuple(c[f"grid:{k}"] for k in grid), c["metric"]): c for c in tables.comparisons
             if pair and (c["a"], c["b"]) == tuple(pair)}
    for cell, st in cells.items():
        for m in shown:
            row = [*map(str, cell), m.removeprefix("rms_").replace("_", " ")]
            for v in variants:
                s = st.get((v, m))
                row.append(f"{s['mean']:.4f} [{s['ci95_low']:.4f}, {s['ci95_high']:.4f}]" if s and s["n"] else "-")
            c = comps.get((cell, m))
            if pair:
                row += ([f"{c['ratio_b_over_a']:.2f}", f"{c['a_lower']}/{c['n']}", f"{c['wilcoxon_p']:.2g}"]
                        if c and c["n"] else ["-"] * 3)
            t.add_row(*row)
    return t


def _seed_text(seeds: list[int]) -> str:
    return f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ",".join(map(str, seeds))


@app.command(epilog=SWEEP_EPILOG)
@user_errors
def sweep(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    seeds: str = typer.Option("1-32", help="Seeds: '1-32', '1,3,7' or '2-4,9' (non-negative integers, each once)."),
    grid: list[str] = typer.Option([], "--grid", help="KEY=V1,V2,...: run every value of this config key "
                                   "(values are TOML, e.g. 'controller.kappa=4,8' or "
                                   "'selection.xi=[0.1,0.1,0.1],[0.2,0.2,0.2]'; repeatable: the cartesian product)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
    variant: list[str] = typer.Option([], "--variant", help=VARIANT_HELP, metavar="NAME"),
    scheduler: str = typer.Option("local", help="'local' (a Dask cluster of --workers processes on 127.0.0.1) or "
                                  "the address of a running Dask scheduler, tcp://HOST:PORT or tls://HOST:PORT."),
    workers: Optional[int] = typer.Option(None, min=1, help="Worker processes of the local cluster "
                                          "(default: one per core)."),
    out: Optional[Path] = typer.Option(None, help="Folder for the runs, tables and plots (default "
                                       "results/<name>-sweep); an earlier sweep's folder is resumed."),
    plots: str = typer.Option("focus", help="Plots: focus (the focus agents' errors, flips, missed detections), "
                              "all (every metric) or none."),
    tls_ca_file: Optional[Path] = typer.Option(None, help="TLS: the CA certificate of a remote cluster."),
    tls_cert: Optional[Path] = typer.Option(None, help="TLS: this client's certificate."),
    tls_key: Optional[Path] = typer.Option(None, help="TLS: this client's private key."),
    connect_timeout: float = typer.Option(5.0, min=0.1, max=600, help="Seconds to reach a remote scheduler and "
                                          "find a worker."),
) -> None:
    """Run a scenario over a grid of values and seeds on Dask; write per-run and per-cell tables with CIs."""
    import time

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from noisesel.study import sweep as sw

    if plots not in ("focus", "all", "none"):
        raise ConfigError(Problem("--plots", f"{plots!r}: give focus, all or none"))
    tls = sw.TLS(tls_ca_file, tls_cert, tls_key)
    sw.cluster.check_options(scheduler, workers, tls)
    seed_list = sw.parse_seeds(seeds)
    cfg = load_with_overrides(config, sets, None)
    out_dir, where = results_dir(cfg, out, suffix="-sweep")
    sw.check_sweep_dir(out_dir, where)
    plan = sw.make_plan(config, seed_list, sw.parse_grid(grid), parse_sets(sets), variant or None)
    n_cells = len(plan.runs) // (len(seed_list) * len(plan.variants))
    console.print(f"{len(plan.runs)} runs: {n_cells} grid cell(s) x {len(seed_list)} seeds x "
                  f"{len(plan.variants)} variant(s) ({len(plan.unique())} distinct) -> {out_dir}", highlight=False)
    failed: list[tuple[str, str]] = []
    t0 = time.perf_counter()
    with sw.open_client(scheduler, workers, tls, timeout=connect_timeout) as client, Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            TextColumn("left"), TimeRemainingColumn(), console=console, transient=False) as bar:
        task = bar.add_task("runs", total=None)

        def start(todo: int, total: int) -> None:
            if todo < total:
                console.print(f"resuming: {total - todo} of {total} runs are already in {out_dir}", highlight=False)
            bar.update(task, total=todo)

        def done(key: str, rec) -> None:
            if rec is not None and rec["status"] != "ok":
                failed.append((key, rec["error"]))
            bar.advance(task)

        try:
            outcome = sw.run_plan(plan, out_dir, client, on_start=start, on_done=done)
        except KeyboardInterrupt as exc:
            bar.stop()
            what, code = interrupt_exit(exc)
            err_console.print(f"{what}: the finished runs are saved in {out_dir}; run the same command again "
                              "to resume")
            raise typer.Exit(code=code) from None
    tables = sw.write_tables(out_dir, plots=plots)
    console.print(_sweep_headline(tables, plan.manifest()))
    note = sw.small_sample_note(len(plan.manifest()["seeds"]))
    if note:
        console.print(f"[yellow]note:[/] {note}", highlight=False, soft_wrap=True)
    if failed:
        console.print(f"[yellow]{len(failed)} run(s) failed or diverged[/] (rows with status != ok in runs.csv), "
                      f"e.g. {failed[0][0]}: {failed[0][1]}", highlight=False)
    console.print(f"{outcome.finished} new run(s) ({outcome.skipped} found done) in {time.perf_counter() - t0:.1f} s; wrote {out_dir}/runs.csv, "
                  f"cells.csv, comparisons.csv and {len(tables.plots)} plot(s) under plots/", highlight=False)
    if outcome.lost:
        key, why = next(iter(outcome.lost.items()))
        err_console.print(f"{len(outcome.lost)} run(s) were lost ({key}: {why}); they are not saved, and the "
                          "same command runs them again")
        raise typer.Exit(code=1)
