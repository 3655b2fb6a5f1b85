"""``noisesel bench``: the performance benchmarks, printed as tables (and written as JSON)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from noisesel.cli.app import app, console, user_errors
from noisesel.errors import ConfigError, Problem
from noisesel.files import check_json_out, write_atomic


@app.command()
@user_errors
def bench(
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the results as JSON here (a new "
                                            "file, or an earlier JSON file it replaces)."),
    repeats: int = typer.Option(5, min=1, help="Timed runs per figure (the median is reported; the best for "
                                "the forms and the engines' RTF; the native share of the bound is the "
                                "median of at least 5 paired timings)."),
    quick: bool = typer.Option(False, help="Tiny runs: checks that the harness works, numbers are meaningless."),
    memory: bool = typer.Option(True, "--memory/--no-memory", help="Measure peak memory of 64 agents over 15 s."),
    only: Optional[str] = typer.Option(None, help="Run only this benchmark: native, aba, paper, components, "
                                       "forms, scaling, robots, memory, fmu, system or sweep."),
) -> None:
    """Run the performance benchmarks and print their numbers (after a warm-up: medians, except the
    engines and the filter forms, which keep the best of the runs)."""
    from noisesel import benchmarks as b

    check_json_out(json_out)
    if only is not None and only not in b.NAMES:
        raise ConfigError(Problem("--only", f"{only!r}: give one of {', '.join(b.NAMES)}"))
    with console.status("benchmarking (a few minutes)..."):
        res = b.run_all(repeats=repeats, quick=quick, memory=memory, only=only)
    titles = {
        "native": "engines: real-time factor of the Python engine and of the compiled core, and the core's bound",
        "aba": "ABA: µs per item, batched (abaInParallel) vs a loop of pinocchio.aba",
        "paper": "paper scenario, one variant, 1 ms sensor: real-time factor per filter integrator",
        "components": "per step, 4 agents: filter, controller and plant separately",
        "forms": "filter forms: µs per agent filter step, covariance vs square-root (estimator.ukf.form)",
        "scaling": "closed loop: µs per agent-step (batched vs one group per agent)",
        "robots": "Omni (m = 3) vs UR5 (m = 6), 4 agents on a ring",
        "fmu": "FMUs, native and pythonfmu: µs per communication step of one follower, and co-simulation RTF",
        "system": "the paper's SSP system in libcosim vs the in-process native run (exchange = 'jacobi')",
        "sweep": "sweeps: paper scenario (15 s, one variant) runs per minute, bare loop vs Dask workers",
    }
    for key, title in titles.items():
        if key in res:
            _print_rows(title, res[key])
    if "memory" in res:
        mem = res["memory"]
        console.print(f"peak memory, {mem['agents']} agents, {mem['simulated_s']:g} s, decimation "
                      f"{mem['decimation']}: {mem['peak_rss_mib']:.0f} MiB")
    if json_out is not None:
        write_atomic(json_out, b.dumps(res))
        console.print(f"wrote {json_out}")


def _print_rows(title: str, rows: list[dict]) -> None:
    if len(rows[0]) > 8 and len(rows) <= 8:  # many figures per row: one column per row, figures down the side
        table = Table(title=title)
        table.add_column("", no_wrap=True)
        for i in range(len(rows)):
            table.add_column(str(i + 1), justify="right")
        for key in rows[0]:
            table.add_row(key, *(f"{r.get(key):.3g}" if isinstance(r.get(key), float) else str(r.get(key, ""))
                                 for r in rows))
        console.print(table)
        return
    table = Table(title=title)
    for key in rows[0]:
        table.add_column(key, justify="right")
    for r in rows:
        table.add_row(*(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()))
    console.print(table)
