"""The ``noisesel`` command line.

Every command turns a :class:`~noisesel.errors.ConfigError` into a clear
message on stderr and exit code 2, without a traceback.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console
from rich.table import Table

from .errors import ConfigError

app = typer.Typer(
    name="noisesel",
    help="Noise-estimation-based neighbour selection for networked manipulators.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
console = Console()
err_console = Console(stderr=True)


def _user_errors(fn: Callable) -> Callable:
    """Map user-fixable errors to exit code 2 with a one-screen message."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except ConfigError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None

    return wrapper


def _not_implemented(what: str) -> None:
    err_console.print(f"[bold yellow]{what}: not implemented yet[/]")
    raise typer.Exit(code=3)


@app.command("check-model")
@_user_errors
def check_model(
    urdf: Path = typer.Argument(..., help="URDF of a 3-joint Phantom Omni."),
    samples: int = typer.Option(1000, min=1, help="Random states to compare."),
    seed: int = typer.Option(0, help="Seed of the random states."),
    tol: float = typer.Option(1e-9, help="Largest absolute error that passes."),
    gravity: float = typer.Option(9.8, help="Gravity (m/s^2); the paper uses 9.8."),
) -> None:
    """Compare Pinocchio's M, C and g against the paper's closed form."""
    from .omni import compare_with_closed_form
    from .robot import RobotModel

    robot = RobotModel.from_urdf(urdf, gravity=gravity)
    res = compare_with_closed_form(robot, samples=samples, seed=seed)
    table = Table(title=f"{urdf}: Pinocchio vs closed form ({res['samples']} states, seed {seed})")
    table.add_column("quantity")
    table.add_column("max |error|", justify="right")
    table.add_column("result")
    ok = True
    for key, label in (("M", "M(q)"), ("C", "C(q, qd)"), ("g", "g(q)")):
        passed = res[key] <= tol
        ok &= passed
        table.add_row(label, f"{res[key]:.3e}", "[green]pass[/]" if passed else "[red]FAIL[/]")
    table.add_row("C as printed (cos 2q2+q3)", f"{res['C_as_printed']:.3e}",
                  "[yellow]erratum, see docs/errata.md[/]")
    console.print(table)
    if not ok:
        raise typer.Exit(code=1)


@app.command()
@_user_errors
def figures(
    out: Path = typer.Option(Path("docs/figures"), help="Folder for the PNG files."),
) -> None:
    """Regenerate the estimation figures (paper Figs. 1 and 2) as PNGs."""
    from .estimation_figures import make_estimation_figures

    with console.status("running the Fig. 2 noise step (8 s simulated)..."):
        res = make_estimation_figures(out)
    table = Table(title="Fig. 2: delay until the estimate passes the midpoint 0.055 rad² after the step at 4 s")
    table.add_column("estimator")
    table.add_column("delay (s)", justify="right")
    for name, d in res["fig2_midpoint_delay_s"].items():
        table.add_row(name, f"{d:.3f}")
    console.print(table)
    console.print("Fig. 1 modes: " + ", ".join(f"{k} samples -> {v:.2e}" for k, v in res["fig1_modes"].items()))
    console.print(f"wrote {out / 'fig1_iw_density.png'} and {out / 'fig2_variance_step.png'}")


@app.command()
@_user_errors
def run(
    config: Path = typer.Argument(..., help="Scenario TOML, e.g. configs/paper.toml."),
) -> None:
    """Run a scenario and write results, figures and a summary."""
    _not_implemented("noisesel run")


@app.command()
@_user_errors
def validate(config: Path = typer.Argument(..., help="Scenario TOML.")) -> None:
    """Check a config without running it."""
    _not_implemented("noisesel validate")


@app.command()
def schema() -> None:
    """Print the JSON Schema of the config."""
    _not_implemented("noisesel schema")


@app.command()
def robots() -> None:
    """List the example-robot-data robots that can be named in a config."""
    _not_implemented("noisesel robots")


@app.command("export-fmu")
@_user_errors
def export_fmu(config: Path = typer.Argument(..., help="Scenario TOML.")) -> None:
    """Export one follower's controller as an FMI 2.0 co-simulation FMU."""
    _not_implemented("noisesel export-fmu")


@app.command()
@_user_errors
def cosim(config: Path = typer.Argument(..., help="Scenario TOML.")) -> None:
    """Co-simulate the controller FMUs with fmpy."""
    _not_implemented("noisesel cosim")


@app.command()
def bench(
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the results as JSON here."),
    repeats: int = typer.Option(5, min=1, help="Timed runs per figure (the median is reported)."),
) -> None:
    """Run the performance benchmarks and print their numbers (medians after a warm-up)."""
    import json

    from . import bench as b

    results: dict = {}
    with console.status("batched ABA..."):
        results["aba"] = b.bench_aba(repeats=repeats)
    _print_rows("ABA: µs per item, batched (abaInParallel) vs a loop of pinocchio.aba", results["aba"])
    with console.status("CD-UKF step..."):
        results["filter"] = b.bench_filter(repeats=repeats)
    _print_rows("CD-UKF step (predict + update + noise estimate), Omni", results["filter"])
    if json_out is not None:
        json_out.write_text(json.dumps(results, indent=2))
        console.print(f"wrote {json_out}")


def _print_rows(title: str, rows: list[dict]) -> None:
    table = Table(title=title)
    for key in rows[0]:
        table.add_column(key, justify="right")
    for r in rows:
        table.add_row(*(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()))
    console.print(table)


def main() -> None:  # pragma: no cover - console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
