"""``noisesel export-fmu`` and ``noisesel export-ssp``: the follower FMUs and the scenario as an SSP."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from noisesel.cli.app import BACKEND_HELP, SET_HELP, app, console, err_console, load_with_overrides, user_errors
from noisesel.errors import ConfigError, Problem
from noisesel.files import check_fmu_out, check_folder_out, check_ssp_out


def _agent_list(spec: str, n: int) -> list[int]:
    """The followers of ``--agent``: ``all``, one number, a range ``2-4`` or a list ``1,3,4`` (1-based)."""
    text = spec.strip().lower()
    if text == "all":
        return list(range(1, n + 1))
    agents: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ConfigError(Problem("--agent", f"{spec!r} is not 'all', a follower, a range like 2-4 or a "
                                      "list like 1,3")) from None
        if not 1 <= a <= b <= n:
            raise ConfigError(Problem("--agent", f"follower(s) {part.strip()} do not exist; the scenario has "
                                      f"followers 1..{n}"))
        agents += [k for k in range(a, b + 1) if k not in agents]
    return agents


@app.command("export-fmu", epilog="Examples: noisesel export-fmu configs/paper.toml --agent 2 ; noisesel "
             "export-fmu configs/paper.toml --agent all --out fmus/ ; --agent 1-3 or --agent 1,4 export several. "
             "--set values are TOML and apply to every variant (a variant's own setting of the same key wins).")
@user_errors
def export_fmu(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    agent: str = typer.Option(..., "--agent", help="Follower (1-based) whose controller the FMU holds; 'all', "
                              "a range like 2-4 or a list like 1,3 export one FMU each (--out is then a folder)."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="PATH", help="FMU file or folder (default: noisesel_follower<I>.fmu "
                                       "in the working directory)."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Export this variant of the scenario "
                                          "(default: the first one)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
    fmi: str = typer.Option("2", "--fmi", help="FMI version: 2 (the default) or 3 (native only: array variables "
                            "whose dimensions are the structural parameters m and p)."),
) -> None:
    """Export followers' controllers as FMI co-simulation FMUs (2.0 by default, or 3.0), one per follower."""
    from fmpy.validation import validate_fmu

    from noisesel.fmu.export import choose_backend
    from noisesel.fmu.export import export_fmu as build

    from noisesel.fmu.native import fmi_version

    version = fmi_version(fmi)
    cfg = load_with_overrides(config, sets, None)
    if variant is not None:
        cfg = cfg.variant(variant)
    elif cfg.variant_names():
        cfg = cfg.variant(cfg.variant_names()[0])
    agents = _agent_list(agent, len(cfg.graph.leader))
    dest = out or Path.cwd()
    if dest.suffix == ".fmu" and len(agents) > 1:
        raise ConfigError(Problem("--out", f"{len(agents)} FMUs need a folder, not the file {dest}"))
    if dest.suffix != ".fmu":
        check_folder_out(dest, "--out")
    targets = {a: dest if dest.suffix == ".fmu" else dest / f"noisesel_follower{a}.fmu" for a in agents}
    replacing = {a: check_fmu_out(p, "--out") for a, p in targets.items()}   # every target before any write
    chosen, why = choose_backend(cfg, backend)
    if why:
        console.print(f"[yellow]info:[/] a pythonfmu FMU, because {why} (it needs Python, noisesel and "
                      "Pinocchio at the importer, and any plugin package the config uses)")
    for k, a in enumerate(agents, 1):
        count = f" ({k}/{len(agents)})" if len(agents) > 1 else ""
        with console.status(f"building the {chosen} FMU of follower {a}{count}..."):
            path = build(cfg, a, targets[a] if dest.suffix == ".fmu" else dest, chosen, fmi=version)
            problems = validate_fmu(str(path))
        if problems:
            err_console.print("[bold red]the FMU does not validate:[/]\n" + "\n".join(problems))
            raise typer.Exit(code=1)
        note = ", replacing the earlier FMU" if replacing[a] else ""
        console.print(f"wrote {path} ({chosen}, FMI {version}.0, {path.stat().st_size / 1024:.0f} KiB{note}), "
                      "validated with fmpy")


@app.command("export-ssp", epilog="Examples: noisesel export-ssp configs/paper.toml --out paper.ssp ; noisesel "
             "export-ssp configs/paper.toml --variant without-selection --set simulation.duration=5 --out dir/ ; "
             "then: noisesel cosim configs/paper.toml --engine libcosim, or docs/examples/libcosim_system.py "
             "paper.ssp (libcosimpy alone).")
@user_errors
def export_ssp(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="PATH", help="The .ssp file, or a folder (default: the working "
                                       "directory) for noisesel_<config name>[_<variant>].ssp."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Export this variant of the scenario "
                                          "(default: the first one)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
    fmi: str = typer.Option("2", "--fmi", help="FMI version of the FMUs: 2 (the default; libcosim runs it) or 3 "
                            "(array variables, connected whole; libcosim does not import FMI 3)."),
) -> None:
    """Export the whole scenario as an SSP 1.0 system: the leader, plant and follower FMUs (all native),
    their connections, parameter values and communication step, validated against the SSP schema."""
    import zipfile

    from noisesel.fmu.native import fmi_version

    from noisesel.fmu.ssp import export_ssp as build
    from noisesel.fmu.ssp import system_config

    version = fmi_version(fmi)
    cfg = load_with_overrides(config, sets, None)
    if variant is not None:
        cfg.variant(variant)
    vcfg, name = system_config(cfg, variant)
    dest = out or Path.cwd()
    if dest.suffix != ".ssp":
        check_folder_out(dest, "--out")
        dest = dest / (f"noisesel_{config.stem}_{name}.ssp" if cfg.variant_names() else f"noisesel_{config.stem}.ssp")
    replacing = check_ssp_out(dest)
    if cfg.simulation.exchange != "jacobi":
        console.print("[yellow]info:[/] a system's master exchanges values once per step, so the system "
                      "reproduces simulation.exchange = 'jacobi', which its config sets (docs/fmu.md, Systems)")
    with console.status("building the system...") as status:
        path = build(cfg, dest, variant, progress=lambda msg: status.update(f"building the system: {msg}..."),
                     fmi=version)
    with zipfile.ZipFile(path) as z:
        fmus = [i for i in z.namelist() if i.endswith(".fmu")]
    note = ", replacing the earlier file" if replacing else ""
    console.print(f"wrote {path} (variant {name!r}: {len(fmus)} FMI {version}.0 FMUs, "
                  f"{path.stat().st_size / 1e6:.1f} MB{note}), "
                  "validated against the SSP 1.0 schema")
