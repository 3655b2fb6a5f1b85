"""``noisesel run``: a scenario in process, its results folder and headline."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from noisesel.cli.app import (
    SET_HELP,
    VARIANT_HELP,
    app,
    check_results_out,
    examples,
    load_with_overrides,
    results_dir,
    user_errors,
)
from noisesel.cli.output import simulate_write_report


@app.command(epilog=examples("run"))
@user_errors
def run(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML, e.g. configs/paper.toml."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="PATH", help="Results folder (default: output.dir of the config, "
                                       "else results/<config name>). It may replace only an earlier results "
                                       "folder, never other files."),
    seed: Optional[int] = typer.Option(None, "--seed", min=0, metavar="N", help="Override simulation.seed (a non-negative "
                                       "integer)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
    variant: list[str] = typer.Option([], "--variant", help=VARIANT_HELP, metavar="NAME"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures."),
    view: bool = typer.Option(False, "--view", help="Also write RESULTS/view.html, the run in 3D (noisesel view)."),
) -> None:
    """Run a scenario and write results, figures and a summary."""
    from noisesel.sim.scenario import simulate

    cfg = load_with_overrides(config, sets, seed)
    for v in variant:
        cfg.variant(v)  # unknown names fail now, before any work
    out_dir, where = results_dir(cfg, out)
    check_results_out(out_dir, where)
    names = list(dict.fromkeys(variant)) or cfg.variant_names() or ["base"]
    simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: simulate(cfg, variants=names, progress=report))
    if view:
        from noisesel.cli.view import write_page

        write_page(out_dir, None, None)
