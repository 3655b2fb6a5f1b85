"""``noisesel view``: a results folder as one self-contained HTML page with the arms in 3D."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from noisesel.cli.app import app, console, user_errors


def write_page(results: Path, out: Optional[Path], variant: Optional[str]) -> Path:
    """Write the page and say where, how large and how long it took; a bad folder is exit 2."""
    import time
    import warnings

    from noisesel.errors import ConfigError, Problem
    from noisesel.study.view import ViewError, write_view

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            path, size = write_view(results, out, variant)
        except ViewError as exc:
            raise ConfigError(Problem("RESULTS_DIR" if out is None or "--out" not in str(exc) else "--out",
                                      str(exc))) from None
    for w in caught:
        if issubclass(w.category, UserWarning):
            console.print(f"[yellow]warning:[/] {w.message}", highlight=False, soft_wrap=True)
    console.print(f"3D view: [bold]{path}[/] ({size / 1e6:.1f} MB, written in {time.perf_counter() - t0:.1f} s); "
                  "open it in a browser, no server needed", highlight=False, soft_wrap=True)
    return path


@app.command(epilog="Examples: noisesel view results/paper ; noisesel view results/paper --variant without-selection "
                     "--out paper.html ; noisesel run configs/paper.toml --view")
@user_errors
def view(
    results: Path = typer.Argument(..., metavar="RESULTS_DIR", help="A results folder of `noisesel run`."),
    variant: Optional[str] = typer.Option(None, "--variant", metavar="NAME", help="The variant to show (default: "
                                          "the first in the folder)."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="FILE.html", help="The page (default: "
                                       "RESULTS_DIR/view.html)."),
) -> None:
    """Write one self-contained HTML page that shows a run in 3D: the arms, the graph and the selection."""
    write_page(results, out, variant)


@app.command(epilog="Examples: noisesel report results/paper ; noisesel report docs/data/studies/faults --out "
                     "faults.html")
@user_errors
def report(
    folder: Path = typer.Argument(..., metavar="RESULTS_DIR|SWEEP_DIR", help="A results folder of `noisesel run` "
                                  "or the output folder of `noisesel sweep`."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="FILE.html", help="The page (default: "
                                       "FOLDER/report.html)."),
) -> None:
    """Write one self-contained HTML report of a run (summary, headline table, figures, 3D view) or a sweep
    (sortable tables, forest plot, plots)."""
    import time

    from noisesel.errors import ConfigError, Problem
    from noisesel.study.html_report import write_report
    from noisesel.study.view import ViewError

    t0 = time.perf_counter()
    try:
        path, size, kind = write_report(folder, out)
    except ViewError as exc:
        raise ConfigError(Problem("--out" if "--out" in str(exc) else "FOLDER", str(exc))) from None
    console.print(f"{kind} report: [bold]{path}[/] ({size / 1e6:.1f} MB, written in {time.perf_counter() - t0:.1f} s)",
                  highlight=False, soft_wrap=True)
