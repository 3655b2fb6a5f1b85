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


def _version(value: bool) -> None:
    if value:
        from . import __version__

        console.print(f"noisesel {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Noise-estimation-based neighbour selection for networked manipulators."""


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


def _parse_sets(items: list[str]) -> dict:
    """``key=value`` pairs; values are read as TOML (so 4, 0.1, true, [1, 2], "x"), else as text."""
    import tomllib

    from .errors import Problem

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(Problem("--set", f"expected key=value, got {item!r}"))
        key, raw = item.split("=", 1)
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out


def _load_with_overrides(config: Path, sets: list[str], seed: Optional[int]):
    from .config import load_config, with_overrides

    cfg = load_config(config)
    overrides = _parse_sets(sets)
    if seed is not None:
        overrides["simulation.seed"] = seed
    return with_overrides(cfg, overrides) if overrides else cfg


def _headline(summary) -> Table:
    focus = summary.focus_agent - 1
    joints = list(range(len(summary.joints)))
    table = Table(title=f"agent {summary.focus_agent}: |q - q0| (rad), max / RMS per window and joint")
    wide = len(joints) > 3  # on 80 columns, show only the max; summary.json has the RMS too
    if wide:
        table.title = f"agent {summary.focus_agent}: max |q - q0| (rad) per window and joint"
    table.add_column("variant", no_wrap=True, min_width=max(len(n) for n in summary.variants))
    table.add_column("window", no_wrap=True)
    for j in joints:
        table.add_column(f"j{j + 1}" if wide else f"joint {j + 1}", justify="right", no_wrap=True)
    fmt = (lambda a, b: f"{a:.3f}") if wide else (lambda a, b: f"{a:.3f} / {b:.3f}")
    for name, v in summary.variants.items():
        for k, w in enumerate(summary.windows):
            st = v.tracking_error[w.name]
            cells = [fmt(st.max[focus][j], st.rms[focus][j]) for j in joints]
            table.add_row(name if k == 0 else "", w.name, *cells, end_section=k == len(summary.windows) - 1)
    return table


def _simulate_write_report(cfg, config: Path, out_dir: Path, figures: bool, simulate_fn, label: str = "") -> None:
    """Run ``simulate_fn(progress)`` with a progress bar, write the results atomically and print the headline.

    Ctrl-C and divergence leave nothing behind and exit 130 and 1.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .errors import DivergenceError
    from .report import write_results

    T = cfg.simulation.duration
    try:
        with Progress(TextColumn("[bold]{task.description:>20}"), BarColumn(), TextColumn("{task.fields[info]}"),
                      TimeElapsedColumn(), console=console) as bar:
            tasks: dict = {}

            def report(name, ts, tw):
                if name not in tasks:
                    tasks[name] = bar.add_task(name, total=T, info="")
                bar.update(tasks[name], completed=ts, info=f"t = {ts:6.2f} / {T:g} s   RTF {ts / max(tw, 1e-9):5.2f}")

            results = simulate_fn(report)
        with console.status("writing results and figures..."):
            summary = write_results(results, out_dir, config_text=cfg.to_toml(relative_to=out_dir),
                                    config_path=str(config), figures=figures and cfg.output.figures)
    except KeyboardInterrupt:
        err_console.print("[bold red]interrupted:[/] no results were written")
        raise typer.Exit(code=130) from None
    except DivergenceError as exc:
        err_console.print(f"[bold red]diverged:[/] {exc}; no results were written")
        raise typer.Exit(code=1) from None
    console.print(_headline(summary))
    for name, v in summary.variants.items():
        console.print(f"{name}: wall {v.wall_time_s:.1f} s, real-time factor {v.real_time_factor:.2f}{label}")
        over = [(a + 1, summary.joints[j], v.torque_max[a][j]) for a, row in enumerate(v.effort_exceeded)
                for j, x in enumerate(row) if x]
        if over:
            listed = ", ".join(f"agent {a} {jn} ({tm:.3g} N m)" for a, jn, tm in over[:6])
            console.print(f"[yellow]warning:[/] {name}: torque beyond the URDF effort limit: {listed}"
                          + (" ..." if len(over) > 6 else ""))
    console.print(f"results: [bold]{out_dir}[/]")


@app.command()
@_user_errors
def run(
    config: Path = typer.Argument(..., help="Scenario TOML, e.g. configs/paper.toml."),
    out: Optional[Path] = typer.Option(None, "--out", help="Results folder (default results/<config name>)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override simulation.seed."),
    sets: list[str] = typer.Option([], "--set", help="Override a config value: key=value (repeatable)."),
    variant: list[str] = typer.Option([], "--variant", help="Run only this variant (repeatable)."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures."),
) -> None:
    """Run a scenario and write results, figures and a summary."""
    from .sim import simulate

    cfg = _load_with_overrides(config, sets, seed)
    for v in variant:
        cfg.variant(v)  # unknown names fail now, before any work
    out_dir = out or (cfg.base_dir / cfg.output.dir if cfg.output.dir else Path("results") / cfg.name)
    names = list(variant) or cfg.variant_names() or ["base"]
    _simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: simulate(cfg, variants=names, progress=report))


def _sweep_table(agg: dict, seeds: str) -> Table:
    table = Table(title=f"agent {agg['focus_agent']}: |q - q0| (rad) over seeds {seeds}: mean (min-max)")
    table.add_column("window", no_wrap=True)
    table.add_column("joint")
    names = list(agg["variants"])
    for v in names:
        table.add_column(f"{v} max", justify="right")
        table.add_column(f"{v} RMS", justify="right")
    keys = list(agg["variants"][names[0]]["errors"])
    rows = sorted({(k.split("|")[0], k.split("|")[2]) for k in keys}, key=lambda r: (keys.index(
        f"{r[0]}|max|{r[1]}"),))
    fmt = lambda d: f"{d['mean']:.3f} ({d['min']:.3f}-{d['max']:.3f})"  # noqa: E731
    for window, joint in rows:
        cells = []
        for v in names:
            e = agg["variants"][v]["errors"]
            cells += [fmt(e[f"{window}|max|{joint}"]), fmt(e[f"{window}|rms|{joint}"])]
        table.add_row(window, joint, *cells)
    return table


@app.command()
@_user_errors
def sweep(
    config: Path = typer.Argument(..., help="Scenario TOML."),
    seeds: str = typer.Option("1-5", help="Seeds: '1-5', '1,3,7' or '2-4,9'."),
    sets: list[str] = typer.Option([], "--set", help="Override a config value: key=value (repeatable)."),
    jobs: int = typer.Option(2, min=1, help="Parallel processes."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the per-seed summaries and the "
                                            "aggregate here."),
) -> None:
    """Run a scenario over several seeds and aggregate errors and detection delays (no files unless --json)."""
    import json

    from .study import aggregate, parse_seeds
    from .study import sweep as run_sweep

    seed_list = parse_seeds(seeds)
    cfg = _load_with_overrides(config, sets, None)  # validate before forking
    overrides = _parse_sets(sets)
    with console.status(f"{len(seed_list)} seeds x {len(cfg.variant_names() or ['base'])} variants...") as st:
        done = []

        def tick(s):
            done.append(s)
            st.update(f"{len(done)}/{len(seed_list)} seeds done")

        summaries = run_sweep(config, seed_list, overrides, jobs=jobs, on_done=tick)
    agg = aggregate(summaries)
    console.print(_sweep_table(agg, seeds))
    first = next(iter(agg["variants"].values()))
    det = Table(title="noise-step detection delay (s): max over seeds (missed)")
    det.add_column("step")
    det.add_column("max delay", justify="right")
    for key, d in first["detection_delay_s"].items():
        det.add_row(key, "never" if d["max"] is None else f"{d['max']:.3f}" + (f" ({d['missed']})" if d["missed"]
                                                                                 else ""))
    if first["detection_delay_s"]:
        console.print(det)
    if json_out is not None:
        json_out.write_text(json.dumps({"overrides": overrides, "aggregate": agg, "summaries": summaries}, indent=1))
        console.print(f"wrote {json_out}")


@app.command()
@_user_errors
def validate(
    config: Path = typer.Argument(..., help="Scenario TOML."),
    sets: list[str] = typer.Option([], "--set", help="Check with this override too: key=value (repeatable)."),
) -> None:
    """Check a config without running it: every problem with its TOML path; exit 0 or 2."""
    cfg = _load_with_overrides(config, sets, None)
    names = cfg.variant_names()
    extra = f" with variants {', '.join(names)}" if names else ""
    console.print(f"[green]ok[/]: {config} ({len(cfg.graph.leader)} followers{extra})")


@app.command()
def schema() -> None:
    """Print the JSON Schema of the config (for editor completion; see docs/config.md)."""
    import json

    from .config import config_model

    sys.stdout.write(json.dumps(config_model().model_json_schema(), indent=2) + "\n")


@app.command()
def robots(
    all_: bool = typer.Option(False, "--all", help="Also list robots noisesel cannot use (free-floating, "
                              "continuous joints) and aliases."),
) -> None:
    """List the example-robot-data robots that can be named in a config, with their DOF."""
    from .robot import example_robot_table

    with console.status("reading example-robot-data..."):
        rows = example_robot_table()
    if not rows:
        err_console.print("no example-robot-data installation found (pip install example-robot-data)")
        raise typer.Exit(code=1)
    shown = rows if all_ else [r for r in rows if r["dof"] is not None and not r["note"]]
    table = Table(title='robot = { name = "..." } accepts these' + ("" if all_ else " (--all lists every file)"))
    table.add_column("name", no_wrap=True)
    table.add_column("DOF", justify="right")
    table.add_column("joints" if not all_ else "note / joints")
    for r in shown:
        joints = ", ".join(r["joints"][:3]) + (f", ... ({len(r['joints'])})" if len(r["joints"]) > 3 else "")
        table.add_row(r["name"], "" if r["dof"] is None else str(r["dof"]),
                      (r["note"] + "; " if r["note"] else "") + joints if all_ else joints)
    console.print(table)
    if not all_:
        console.print(f"{len(shown)} of {len(rows)} files shown. Legged robots and humanoids load as fixed-base "
                      "trees; lock joints you do not want (robot.locked_joints).")


@app.command("export-fmu")
@_user_errors
def export_fmu(
    config: Path = typer.Argument(..., help="Scenario TOML."),
    agent: int = typer.Option(..., "--agent", help="Follower (1-based) whose controller the FMU holds."),
    out: Optional[Path] = typer.Option(None, "--out", help="FMU file or folder (default: noisesel_follower<I>.fmu "
                                       "in the working directory)."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Export this variant of the scenario."),
    sets: list[str] = typer.Option([], "--set", help="Override a config value: key=value (repeatable)."),
) -> None:
    """Export one follower's controller as an FMI 2.0 co-simulation FMU."""
    from fmpy.validation import validate_fmu

    from .fmu_export import export_fmu as build

    cfg = _load_with_overrides(config, sets, None)
    if variant is not None:
        cfg = cfg.variant(variant)
    elif cfg.variant_names():
        cfg = cfg.variant(cfg.variant_names()[0])
    with console.status(f"building the FMU of follower {agent}..."):
        path = build(cfg, agent, out or Path.cwd())
        problems = validate_fmu(str(path))
    if problems:
        err_console.print("[bold red]the FMU does not validate:[/]\n" + "\n".join(problems))
        raise typer.Exit(code=1)
    console.print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB), validated with fmpy")


@app.command()
@_user_errors
def cosim(
    config: Path = typer.Argument(..., help="Scenario TOML."),
    out: Optional[Path] = typer.Option(None, "--out", help="Results folder (default results/<config name>-cosim)."),
    fmu_dir: Optional[Path] = typer.Option(None, "--fmu-dir", help="Use the FMUs in this folder "
                                           "(noisesel_follower<I>.fmu) instead of exporting them."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override simulation.seed."),
    sets: list[str] = typer.Option([], "--set", help="Override a config value: key=value (repeatable)."),
    variant: list[str] = typer.Option([], "--variant", help="Run only this variant (repeatable)."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures."),
) -> None:
    """Co-simulate the follower-controller FMUs with fmpy; writes the same artefacts as `run`."""
    from .cosim import cosimulate

    cfg = _load_with_overrides(config, sets, seed)
    for v in variant:
        cfg.variant(v)
    out_dir = out or Path("results") / f"{cfg.name}-cosim"
    _simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: cosimulate(cfg, variants=list(variant) or None, fmu_dir=fmu_dir,
                                                     progress=report), label=" (co-simulation)")


@app.command()
@_user_errors
def bench(
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the results as JSON here."),
    repeats: int = typer.Option(5, min=1, help="Timed runs per figure (the median is reported)."),
    quick: bool = typer.Option(False, help="Tiny runs: checks that the harness works, numbers are meaningless."),
    memory: bool = typer.Option(True, "--memory/--no-memory", help="Measure peak memory of 64 agents over 15 s."),
) -> None:
    """Run the performance benchmarks and print their numbers (medians after a warm-up)."""
    from . import benchmarks as b

    with console.status("benchmarking (a few minutes)..."):
        res = b.run_all(repeats=repeats, quick=quick, memory=memory)
    titles = {
        "aba": "ABA: µs per item, batched (abaInParallel) vs a loop of pinocchio.aba",
        "paper": "paper scenario, one variant, 1 ms sensor: real-time factor per filter integrator",
        "components": "per step, 4 agents: filter, controller and plant separately",
        "scaling": "closed loop: µs per agent-step (batched vs one group per agent)",
        "robots": "Omni (m = 3) vs UR5 (m = 6), 4 agents on a ring",
        "fmu": "FMU: µs per doStep",
    }
    for key, title in titles.items():
        if key in res:
            _print_rows(title, res[key])
    if "memory" in res:
        mem = res["memory"]
        console.print(f"peak memory, {mem['agents']} agents, {mem['simulated_s']:g} s, decimation "
                      f"{mem['decimation']}: {mem['peak_rss_mib']:.0f} MiB")
    if json_out is not None:
        json_out.write_text(b.dumps(res))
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
