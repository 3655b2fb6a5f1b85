"""``noisesel cosim``: the follower FMUs in fmpy, or the scenario's SSP system in libcosim."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from noisesel.cli.app import (
    BACKEND_HELP,
    SET_HELP,
    VARIANT_HELP,
    app,
    check_results_out,
    console,
    examples,
    load_with_overrides,
    results_dir,
    user_errors,
)
from noisesel.cli.output import simulate_write_report
from noisesel.errors import ConfigError, Problem


@app.command(epilog=examples("cosim"))
@user_errors
def cosim(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML, or an SSP file (noisesel export-ssp) to run as it "
                                  "is in libcosim."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="PATH", help="Results folder (default: output.dir of the config "
                                       "with -cosim appended, else results/<config name>-cosim; for an SSP, "
                                       "results/<file name>-libcosim). It may replace "
                                       "only an earlier results folder, never other files."),
    fmu_dir: Optional[Path] = typer.Option(None, "--fmu-dir", help="Use the FMUs in this folder "
                                           "(noisesel_follower<I>.fmu) instead of exporting them."),
    seed: Optional[int] = typer.Option(None, "--seed", min=0, metavar="N", help="Override simulation.seed (a non-negative "
                                       "integer)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
    variant: list[str] = typer.Option([], "--variant", help=VARIANT_HELP, metavar="NAME"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures."),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP + " Ignored with --fmu-dir."),
    engine: str = typer.Option("fmpy", "--engine", help="fmpy: the follower FMUs with noisesel's plants, in "
                               "the paper's ordered exchange; libcosim: the whole system of native FMUs "
                               "(noisesel export-ssp) in libcosim, which runs simulation.exchange = 'jacobi'."),
    fmi: str = typer.Option("2", "--fmi", help="FMI version of the follower FMUs exported on the fly (fmpy "
                            "engine): 2 or 3. libcosim imports FMI 2 only."),
) -> None:
    """Co-simulate the follower-controller FMUs (fmpy), or the whole scenario as an SSP system (libcosim);
    writes the same artefacts as `run`."""
    from noisesel.fmu.native import fmi_version

    if engine not in ("fmpy", "libcosim"):
        raise ConfigError(Problem("--engine", f"unknown engine {engine!r}; use fmpy or libcosim"))
    version = fmi_version(fmi)
    if version == 3 and engine == "libcosim":
        raise ConfigError(Problem("--fmi", "= 3: libcosim does not import FMI 3.0 FMUs; run the FMI 3 followers "
                                  "with --engine fmpy, or the system with --fmi 2"))
    if config.suffix.lower() == ".ssp":
        given = [name for name, v in (("--set", sets), ("--seed", seed), ("--variant", variant),
                                      ("--fmu-dir", fmu_dir)) if v]
        if given:
            raise ConfigError(Problem(given[0], "an SSP file runs as it was exported; export it again with the "
                                      "change (noisesel export-ssp CONFIG --set ...)"))
        return _cosim_ssp_file(config, out, figures)
    from noisesel.fmu.export import choose_backend
    from noisesel.fmu.master import cosimulate

    cfg = load_with_overrides(config, sets, seed)
    if engine == "libcosim":
        return _cosim_libcosim(cfg, config, out, fmu_dir, variant, figures, backend)
    if fmu_dir is None:
        _, why = choose_backend(cfg, backend)
        if why:
            console.print(f"[yellow]info:[/] pythonfmu FMUs, because {why}")
    names = list(dict.fromkeys(variant))
    for v in names:
        cfg.variant(v)
    if fmu_dir is not None:
        if not fmu_dir.is_dir():
            raise ConfigError(Problem("--fmu-dir", f"{fmu_dir} is not a folder; export the FMUs there first "
                                      "(noisesel export-fmu CONFIG --agent I --out DIR)"))
        for name in names or cfg.variant_names() or [None]:
            n = len((cfg.variant(name) if name is not None else cfg).graph.leader)
            missing = [f"noisesel_follower{a}.fmu" for a in range(1, n + 1)
                       if not (fmu_dir / f"noisesel_follower{a}.fmu").is_file()]
            if missing:
                raise ConfigError(Problem("--fmu-dir", f"{fmu_dir} lacks {', '.join(missing)}; export them with "
                                          "noisesel export-fmu CONFIG --agent I --out DIR"))
    out_dir, where = results_dir(cfg, out, "-cosim")
    check_results_out(out_dir, where)
    simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: cosimulate(cfg, variants=names or None, fmu_dir=fmu_dir,
                                                     progress=report, backend=backend, fmi=version),
                           label=" (co-simulation)")


def _cosim_libcosim(cfg, config: Path, out: Optional[Path], fmu_dir, variant: list[str], figures: bool,
                    backend: str) -> None:
    """cosim --engine libcosim: every variant's SSP system, exported on the fly, run in libcosim."""
    from noisesel.fmu.ssp import _libcosim, run_libcosim, system_config, with_jacobi
    from noisesel.sim.scenario import Results

    if fmu_dir is not None:
        raise ConfigError(Problem("--fmu-dir", "libcosim runs the system that noisesel export-ssp writes, with "
                                  "FMUs exported on the fly; leave out --fmu-dir"))
    if backend not in ("auto", "native"):
        raise ConfigError(Problem("--backend", "a system is made of native FMUs; leave out --backend"))
    _libcosim()  # a clear error before anything runs when libcosimpy is missing
    names = list(dict.fromkeys(variant)) or cfg.variant_names() or ["base"]
    for v in names:
        system_config(cfg, v)  # every variant can be a system, before anything runs
    if cfg.simulation.exchange != "jacobi":
        console.print("[yellow]info:[/] a system's master exchanges values once per step, so libcosim runs "
                      "simulation.exchange = 'jacobi' (docs/fmu.md, Systems)")
        cfg = with_jacobi(cfg)  # what runs, and what the results' config.toml says
    out_dir, where = results_dir(cfg, out, "-libcosim")
    check_results_out(out_dir, where)

    def simulate(report):
        res = Results()
        for v in names:
            res[v] = run_libcosim(cfg, v, progress=lambda ts, tw, _n=v: report(_n, ts, tw))
        return res

    simulate_write_report(cfg, config, out_dir, figures, simulate)


def _joints(cfg) -> int:
    from noisesel.config.build import load_robot

    return load_robot(cfg).nv


def _cosim_ssp_file(ssp: Path, out: Optional[Path], figures: bool) -> None:
    """cosim FILE.ssp: an exported system, checked entry by entry, run in libcosim as it is.

    The scenario's sizes and the results' config.toml come from the SSP's own resources/config.toml,
    and the robot from the URDF its follower FMUs carry.
    """
    import tempfile
    import tomllib

    from noisesel.archives import check_archive, read_member
    from noisesel.config import load_config
    from noisesel.fmu.ssp import _libcosim, run_libcosim
    from noisesel.sim.scenario import Results

    _libcosim()
    check_archive(ssp, "CONFIG", "SSP")
    text = read_member(ssp, "resources/config.toml", "CONFIG").decode("utf-8", "replace")
    try:
        urdf = str(tomllib.loads(text)["robot"]["urdf"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise ConfigError(Problem("CONFIG", f"{ssp}: resources/config.toml is not the scenario noisesel "
                                  "export-ssp writes")) from None
    if Path(urdf).name != urdf:
        raise ConfigError(Problem("CONFIG", f"{ssp}: robot.urdf = {urdf!r} in resources/config.toml must be a "
                                  "file name (the follower FMUs carry the URDF)"))
    out_dir = out or Path("results") / f"{ssp.stem}-libcosim"
    check_results_out(out_dir, "--out" if out else f"--out (default {out_dir})")
    with tempfile.TemporaryDirectory(prefix="noisesel_ssp_") as tmp:
        folder = Path(tmp)
        (folder / "config.toml").write_text(text)
        member = f"resources/noisesel_follower1.fmu!resources/{urdf}"
        (folder / urdf).write_bytes(read_member(ssp, member, "CONFIG"))
        cfg = load_config(folder / "config.toml")
        from noisesel.fmu.ssp import binding_problems

        bad = binding_problems(ssp, _joints(cfg))
        if bad:  # libcosim would abort the whole process on the FMU's refusal; say it first
            raise ConfigError([Problem("CONFIG", f"{ssp.name}: a parameter binding the FMU would refuse: {b}")
                               for b in bad[:5]])
        header = f"# the scenario of {ssp.name} (its resources/config.toml; the URDF is in its follower FMUs)\n"

        def simulate(report):
            res = Results()
            res["base"] = run_libcosim(cfg, None, ssp=ssp, progress=lambda ts, tw: report("base", ts, tw))
            return res

        simulate_write_report(cfg, ssp, out_dir, figures, simulate, label=" (libcosim, the SSP as given)",
                               config_text=header + text)
