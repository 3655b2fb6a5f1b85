"""What ``run`` and ``cosim`` print around a simulation: the progress bars, the warnings, the
headline table, and the divergence report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from noisesel.cli.app import console, err_console, interrupt_exit


def headline(summary) -> Table:
    """Max / RMS tracking error per window: the focus agents (over the focus joints) and the worst
    agent-joint of the whole scenario, in 80 columns for any number of joints (summary.json has all)."""
    from noisesel.study.report import is_placebo, worst_joint

    joints = [j - 1 for j in summary.focus_joints]
    agents = summary.focus_agents
    table = Table(title="|q - q0| (rad), max / RMS per window")
    table.add_column("variant", no_wrap=True, min_width=min(20, max(len(n) for n in summary.variants)),
                     max_width=20, overflow="ellipsis")
    table.add_column("window", no_wrap=True)
    table.add_column("focus " + ("agent " if len(agents) == 1 else "") + ", ".join(map(str, agents)),
                     justify="right", no_wrap=True)
    table.add_column("worst agent-joint", justify="right", no_wrap=True)
    shown = [w for w in summary.windows if not is_placebo(w.name)]
    for name, v in summary.variants.items():
        for k, w in enumerate(shown):
            st = v.tracking_error[w.name]
            fa, fj = worst_joint(st, [a - 1 for a in agents], joints)
            wa, wj = worst_joint(st, range(len(st.max)), range(len(st.max[0])))
            focus = f"{st.max[fa][fj]:.3f} / {st.rms[fa][fj]:.3f} " + (f"a{fa + 1} " if len(agents) > 1 else "") + f"j{fj + 1}"
            worst = f"{st.max[wa][wj]:.3f} / {st.rms[wa][wj]:.3f} a{wa + 1} j{wj + 1}"
            table.add_row(name if k == 0 else "", w.name, focus, worst, end_section=k == len(shown) - 1)
    return table


def simulate_write_report(cfg, config: Path, out_dir: Path, figures: bool, simulate_fn, label: str = "",
                           config_text: Optional[str] = None) -> None:
    """Run ``simulate_fn(progress)`` with a progress bar, write the results atomically and print the headline.

    Ctrl-C and divergence leave nothing behind and exit 130 and 1.
    """
    import warnings

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from noisesel.errors import DivergenceError, EffortWarning, NumericalWarning, SelectionWarning
    from noisesel.sim.diagnostics import divergence_advice
    from noisesel.study.report import harm_line, write_results

    T = cfg.simulation.duration
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", NumericalWarning)
            warnings.simplefilter("always", SelectionWarning)
            warnings.simplefilter("always", EffortWarning)
            with Progress(TextColumn("[bold]{task.description:>20}"), BarColumn(),
                          TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console) as bar:
                tasks: dict = {}

                def report(name, ts, tw):
                    if name not in tasks:
                        tasks[name] = bar.add_task(name, total=T, info="")
                    bar.update(tasks[name], completed=ts,
                               info=f"t = {ts:6.2f} / {T:g} s   RTF {ts / max(tw, 1e-9):5.2f}")

                results = simulate_fn(report)
        print_warnings(caught)
        what = "results and figures" if figures and cfg.output.figures else "results"
        console.print(f"writing the {what} to {out_dir} ...", highlight=False)
        with console.status(f"writing the {what}..."):
            summary = write_results(results, out_dir, config_text=config_text or cfg.to_toml(relative_to=out_dir),
                                    config_path=str(config), figures=figures and cfg.output.figures)
    except KeyboardInterrupt as exc:
        what, code = interrupt_exit(exc)
        err_console.print(f"[bold red]{what}:[/] no results were written")
        raise typer.Exit(code=code) from None
    except OSError as exc:  # a read-only folder, a full disk: the earlier results stay as they were
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        err_console.print(f"[bold red]error:[/] cannot write the results to {out_dir}: {exc.strerror or exc}{where}; "
                          "nothing was replaced", highlight=False, soft_wrap=True)
        raise typer.Exit(code=2) from None
    except DivergenceError as exc:
        variant = getattr(exc, "variant", None)
        which = f"variant {variant!r}, " if variant in cfg.variant_names() else ""
        err_console.print(f"[bold red]diverged:[/] {which}{exc}; no results were written", highlight=False,
                          soft_wrap=True)
        err_console.print(divergence_advice(cfg, exc), highlight=False, markup=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    console.print(headline(summary))
    harm = harm_line(summary)
    if harm:
        head, _, rest = harm.partition(": ")
        colour = "yellow" if head == "harm" else "green"
        console.print(f"[{colour}]{head}[/]: {rest}", highlight=False, soft_wrap=True)
    for name, v in summary.variants.items():
        why = f": {v.engine_note}" if v.engine_note else ""
        console.print(f"{name}: wall {v.wall_time_s:.1f} s, real-time factor {v.real_time_factor:.2f} "
                      f"({v.engine} engine{why}){label}", highlight=False)
    console.print(f"results: [bold]{out_dir}[/]")


def print_warnings(caught) -> None:
    """One line per warning (the simulator already grouped its numerical ones), then a count; no source lines."""
    from noisesel.sim.diagnostics import warning_lines

    lines, total, groups = warning_lines([w.message for w in caught])
    for text in lines:
        err_console.print(f"[yellow]warning:[/] {text}", highlight=False, markup=True, soft_wrap=True)
    if groups:
        err_console.print(f"[yellow]{total} numerical warning(s)[/] in {groups} group(s) "
                          "(one line per agent and kind of event above)", highlight=False)
