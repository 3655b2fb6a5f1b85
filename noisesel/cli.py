"""The ``noisesel`` command line.

Every command turns a :class:`~noisesel.errors.ConfigError` into a clear
message on stderr and exit code 2, without a traceback.
"""

from __future__ import annotations

import errno
import functools
import sys
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console
from rich.table import Table

from noisesel.errors import ConfigError, Problem
from noisesel.files import write_atomic

app = typer.Typer(
    name="noisesel",
    help="Noise-estimation-based neighbour selection for networked manipulators.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # plain click help: typer's rich panels print "<bool>" after every flag with the click this installs
    rich_markup_mode=None,
)
console = Console()
err_console = Console(stderr=True)

SET_HELP = ("Override a config value: key=value, the value read as TOML (a bare word as text); repeatable. "
            "E.g. --set controller.kappa=6, --set 'selection.xi=[0.1, 0.1, 0.1]'. Applies to every variant, "
            "except where a variant sets that key itself (the variant's value wins).")


def _examples(cmd: str, extra: str = "", variant: bool = True) -> str:
    """The epilog of a command that takes --set: examples, and how overrides meet variants."""
    head = f"noisesel {cmd} configs/paper.toml{extra}"
    return (f"Examples: {head} --set controller.kappa=6 ; {head} --set 'selection.xi=[0.1,0.1,0.1]'"
            + (" --variant with-selection" if variant else "") + f" ; {head} --set simulation.duration=2 --set "
            "output.decimation=10. --set values are TOML and apply to every variant (a variant's own setting of the "
            "same key wins).")


VARIANT_HELP = ("Run only this variant of simulation.variants, e.g. --variant with-selection (repeatable; "
                "default: every variant).")
BACKEND_HELP = ("FMU backend: native (the compiled core; no Python needed at the importer), python (pythonfmu) "
                "or auto (native whenever every component of the config has a native implementation).")


def _user_errors(fn: Callable) -> Callable:
    """Map user-fixable errors to exit code 2 with a one-screen message."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except ConfigError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None
        except (PermissionError, IsADirectoryError, NotADirectoryError) as exc:
            # the file system refused (a read-only --out, say): what and where, not a traceback
            err_console.print(f"[bold red]error:[/] {exc.strerror or exc}: {exc.filename or ''}", highlight=False,
                              markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.ENAMETOOLONG):
                raise
            err_console.print(f"[bold red]error:[/] {exc.strerror}: {exc.filename or ''}", highlight=False,
                              markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None

    return wrapper


def _version(value: bool) -> None:
    if value:
        from noisesel._version import __version__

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
    from noisesel.model.omni import compare_with_closed_form
    from noisesel.model.robot import RobotModel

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
    out: Path = typer.Option(Path("results/figures"), help="Folder for the PNG files (the committed ones are "
                             "in docs/figures: pass --out docs/figures to regenerate them)."),
) -> None:
    """Regenerate the estimation figures (paper Figs. 1 and 2) as PNGs."""
    from noisesel.study.estimation_figures import make_estimation_figures

    _check_folder_out(out, "--out")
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

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(Problem("--set", f"expected key=value, got {item!r}"))
        key, raw = item.split("=", 1)
        if not key.strip() or any(not part.strip() for part in key.split(".")):
            raise ConfigError(Problem("--set", f"{item!r}: the key must be a dotted config path such as "
                                      "controller.kappa"))
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except RecursionError:
            raise ConfigError(Problem(f"--set {key.strip()}", "the value is nested too deeply")) from None
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out


def _load_with_overrides(config: Path, sets: list[str], seed: Optional[int]):
    from noisesel.config import load_config, with_overrides

    cfg = load_config(config)
    overrides = _parse_sets(sets)
    if seed is not None:
        overrides["simulation.seed"] = seed
    return with_overrides(cfg, overrides) if overrides else cfg


def _out_dir(cfg, out: Optional[Path], suffix: str = "") -> tuple[Path, str]:
    """The results folder of a run and how to name it in a message: --out, else output.dir, else results/<name>."""
    if out is not None:
        return out, "--out"
    if cfg.output.dir:
        d = cfg.base_dir / cfg.output.dir
        return d.with_name(d.name + suffix), "output.dir"
    d = Path("results") / f"{cfg.name}{suffix}"
    return d, f"--out (default {d})"


def _check_results_out(out_dir: Path, where: str) -> None:
    """Refuse an output folder that is not noisesel's to replace, before any work; announce a replacement."""
    from noisesel.study.report import check_out_dir

    if check_out_dir(out_dir, where):
        console.print(f"replacing the earlier results in [bold]{out_dir}[/]", highlight=False)


def _check_parents(path: Path, where: str) -> None:
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(Problem(where, f"{parent} is a file, so {path} cannot be created"))
            return


def _check_folder_out(path: Path, where: str) -> None:
    """``path`` is an existing folder or can be created as one."""
    if path.exists() and not path.is_dir():
        raise ConfigError(Problem(where, f"{path} is an existing file, not a folder; it was left untouched"))
    _check_parents(path, where)


def _check_json_out(path: Optional[Path], where: str = "--json") -> None:
    """``path`` can be written: new, or an earlier JSON file (never a folder or another kind of file)."""
    if path is None:
        return
    if path.is_dir():
        raise ConfigError(Problem(where, f"{path} is a folder; give a file name such as results.json"))
    if path.exists():
        import json

        try:
            json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise ConfigError(Problem(where, f"{path} exists and is not a JSON file; it was left untouched "
                                      "(--json replaces only an earlier JSON file)")) from None
    _check_parents(path, where)


def _check_archive_out(path: Path, where: str, member: str, what: str, suffix: str) -> bool:
    """An archive may be written at ``path``: new, or replacing an earlier one of its kind (a zip holding
    ``member``).  Returns True if it replaces one."""
    import zipfile

    if path.is_dir():
        raise ConfigError(Problem(where, f"{path} is a folder; name a {suffix} file or a folder without that "
                                  "suffix"))
    if path.exists():
        try:
            with zipfile.ZipFile(path) as z:
                ok = member in z.namelist()
        except (OSError, zipfile.BadZipFile):
            ok = False
        if not ok:
            raise ConfigError(Problem(where, f"{path} exists and is not {what}; it was left untouched"))
        return True
    _check_parents(path, where)
    return False


def _check_fmu_out(path: Path, where: str = "--out") -> bool:
    """An FMU may be written at ``path``: new, or replacing an earlier FMU.  Returns True if it replaces one."""
    return _check_archive_out(path, where, "modelDescription.xml", "an FMU", ".fmu")


def _headline(summary) -> Table:
    """Max / RMS tracking error per window: the focus agents (over the focus joints) and the worst
    agent-joint of the whole scenario, in 80 columns for any number of joints (summary.json has all)."""
    from noisesel.study.report import worst_joint

    joints = [j - 1 for j in summary.focus_joints]
    agents = summary.focus_agents
    table = Table(title="|q - q0| (rad), max / RMS per window")
    table.add_column("variant", no_wrap=True, min_width=min(20, max(len(n) for n in summary.variants)),
                     max_width=20, overflow="ellipsis")
    table.add_column("window", no_wrap=True)
    table.add_column("focus " + ("agent " if len(agents) == 1 else "") + ", ".join(map(str, agents)),
                     justify="right", no_wrap=True)
    table.add_column("worst agent-joint", justify="right", no_wrap=True)
    for name, v in summary.variants.items():
        for k, w in enumerate(summary.windows):
            st = v.tracking_error[w.name]
            fa, fj = worst_joint(st, [a - 1 for a in agents], joints)
            wa, wj = worst_joint(st, range(len(st.max)), range(len(st.max[0])))
            focus = f"{st.max[fa][fj]:.3f} / {st.rms[fa][fj]:.3f} " + (f"a{fa + 1} " if len(agents) > 1 else "") + f"j{fj + 1}"
            worst = f"{st.max[wa][wj]:.3f} / {st.rms[wa][wj]:.3f} a{wa + 1} j{wj + 1}"
            table.add_row(name if k == 0 else "", w.name, focus, worst, end_section=k == len(summary.windows) - 1)
    return table


def _harm_line(summary) -> Optional[str]:
    """One line on whether selection raised any agent's error against the variant without selection."""
    from noisesel.study.report import selection_harm

    found = selection_harm(summary)
    if found is None:
        return None
    ref, rows = found
    if not rows:
        return (f"[green]selection harmed no agent[/]: every agent's RMS error in every window is within 10 % "
                f"(or 1 mrad) of {ref!r} or below it")
    by_variant: dict = {}
    for r in rows:
        by_variant.setdefault(r["variant"], []).append(r)
    parts = []
    for name, rs in by_variant.items():
        agents = sorted({r["agent"] for r in rs})
        w = max(rs, key=lambda r: r["rms"] / max(r["rms_reference"], 1e-12))
        parts.append(f"{name} raised the RMS error of agent(s) {', '.join(map(str, agents))} against {ref!r} "
                     f"(worst: agent {w['agent']} over {w['window']}, {w['rms']:.3g} against "
                     f"{w['rms_reference']:.3g} rad)")
    return "[yellow]harm:[/] " + "; ".join(parts)


def _simulate_write_report(cfg, config: Path, out_dir: Path, figures: bool, simulate_fn, label: str = "",
                           config_text: Optional[str] = None) -> None:
    """Run ``simulate_fn(progress)`` with a progress bar, write the results atomically and print the headline.

    Ctrl-C and divergence leave nothing behind and exit 130 and 1.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from noisesel.errors import DivergenceError
    from noisesel.study.report import write_results

    import warnings

    from noisesel.errors import EffortWarning, NumericalWarning, SelectionWarning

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
        _print_warnings(caught)
        what = "results and figures" if figures and cfg.output.figures else "results"
        console.print(f"writing the {what} to {out_dir} ...", highlight=False)
        with console.status(f"writing the {what}..."):
            summary = write_results(results, out_dir, config_text=config_text or cfg.to_toml(relative_to=out_dir),
                                    config_path=str(config), figures=figures and cfg.output.figures)
    except KeyboardInterrupt:
        err_console.print("[bold red]interrupted:[/] no results were written")
        raise typer.Exit(code=130) from None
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
        err_console.print(_divergence_advice(cfg, exc), highlight=False, markup=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    console.print(_headline(summary))
    harm = _harm_line(summary)
    if harm:
        console.print(harm, highlight=False, soft_wrap=True)
    for name, v in summary.variants.items():
        why = f": {v.engine_note}" if v.engine_note else ""
        console.print(f"{name}: wall {v.wall_time_s:.1f} s, real-time factor {v.real_time_factor:.2f} "
                      f"({v.engine} engine{why}){label}", highlight=False)
    console.print(f"results: [bold]{out_dir}[/]")


def _print_warnings(caught) -> None:
    """One line per warning (the simulator already grouped its numerical ones), then a count; no source lines."""
    from noisesel.errors import NumericalWarning, SelectionWarning

    import re

    numerical = [w for w in caught if issubclass(w.category, NumericalWarning)]
    lines: dict[str, list[int]] = {}          # message (joint left out) -> joints, in order of arrival
    for w in caught:
        text = str(w.message)
        if issubclass(w.category, SelectionWarning):
            # the same cut on several joints is one line: "of joint(s) 1, 2, 3"
            key = re.sub(r"of joint \d+ ", "of joint(s) {} ", text, count=1)
            if key != text:
                lines.setdefault(key, []).append(w.message.joint)
                continue
        lines.setdefault(text, [])
    for text, joints in lines.items():
        if joints:
            text = (text.replace("joint(s) {}", f"joint {joints[0]}") if len(joints) == 1 else
                    text.replace("{}", ", ".join(map(str, joints))))
        err_console.print(f"[yellow]warning:[/] {text}", highlight=False, markup=True, soft_wrap=True)
    if numerical:
        total = sum(getattr(w.message, "count", 1) for w in numerical)
        err_console.print(f"[yellow]{total} numerical warning(s)[/] in {len(numerical)} group(s) "
                          "(one line per agent and kind of event above)", highlight=False)


#: settings by how often they were the cause of a divergence in the measured runs (lower: more often)
_LIKELY = {"controller.neighbor_acceleration": 0, "estimator.prior_scale": 1, "selection.kind": 2}


def _torque_hint(cfg, exc) -> Optional[str]:
    """The failing agent's joint with the largest torque against its URDF limit when the run diverged."""
    import re

    import numpy as np

    tau, hit = getattr(exc, "torque", None), re.search(r"agent (\d+)", str(exc))
    if tau is None or hit is None:
        return None
    try:
        from noisesel.config.build import load_robot

        robot = load_robot(cfg)
        a = int(hit.group(1)) - 1
        row = np.abs(np.asarray(tau, dtype=float)[a])
        lim = np.asarray(robot.limits.effort, dtype=float)
        ratio = np.where(np.isfinite(lim) & (lim > 0), row / np.where(lim > 0, lim, 1.0), 0.0)
        j = int(np.argmax(ratio)) if np.any(ratio > 0) else int(np.argmax(row))
    except Exception:  # the hint must never hide the divergence being reported
        return None
    if not np.isfinite(row[j]):
        return f"  then agent {a + 1}'s joint {j + 1} ({robot.joint_names[j]}) had a torque that is not finite"
    of = f", {ratio[j]:.2g}× its URDF limit" if ratio[j] > 0 else ""
    return (f"  then agent {a + 1}'s largest torque against its limit was joint {j + 1} ({robot.joint_names[j]}): "
            f"{row[j]:.3g} N m{of}")


def _divergence_advice(cfg, exc) -> str:
    """What happened first, and the settings that usually cause a divergence, with this config's values."""
    from noisesel.sim.diagnostics import advice

    lines = []
    events = getattr(exc, "events", ())
    if events:
        first = events[0]
        more = sum(e.count for e in events) - 1
        lines.append(f"  first symptom: {first.first()}" + (f" (then {more} more numerical warning(s))" if more else ""))
    else:
        lines.append("  first symptom: the divergence itself (no numerical warning before it)")
    cut = next((c for c in getattr(exc, "selection_cuts", ()) if c.agents), None)
    if cut is not None:
        lines.append(f"  before it, the selection cut follower(s) {list(cut.agents)} of joint {cut.joint} off from "
                     f"the leader at t = {cut.t:g} s (Assumption 2 on the selected graph); "
                     "selection.kind = \"connectivity-preserving\" never drops such a link")
    variant = getattr(exc, "variant", None)
    hint = _torque_hint(cfg.variant(variant) if variant in cfg.variant_names() else cfg, exc)
    if hint:
        lines.append(hint)
    try:
        vcfg = cfg.variant(variant) if variant in cfg.variant_names() else cfg
        # the risky ones first; among them the causes the conformance runs saw (docs/theory.md: every divergence
        # of docs/data/neighbor_acceleration.json is the feedforward on a sparse graph), then each list's order
        items = sorted(advice(vcfg), key=lambda a: (not a.risky, _LIKELY.get(a.where, len(_LIKELY))))
    except Exception:  # the advice must never hide the divergence being reported
        items = []
    if items:
        where = f"variant {variant!r}" if variant in cfg.variant_names() else "this config"
        lines.append(f"  settings that usually cause it, in {where}" + (", the risky ones first:" if any(
            a.risky for a in items) else ":"))
        lines += [f"    - {a}" + ("  <- risky" if a.risky else "") for a in items]
    lines.append("  see docs/robots.md, 'Bring your own arm', for what each setting does")
    return "\n".join(lines)


@app.command(epilog=_examples("run"))
@_user_errors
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
) -> None:
    """Run a scenario and write results, figures and a summary."""
    from noisesel.sim.scenario import simulate

    cfg = _load_with_overrides(config, sets, seed)
    for v in variant:
        cfg.variant(v)  # unknown names fail now, before any work
    out_dir, where = _out_dir(cfg, out)
    _check_results_out(out_dir, where)
    names = list(dict.fromkeys(variant)) or cfg.variant_names() or ["base"]
    _simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: simulate(cfg, variants=names, progress=report))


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
@_user_errors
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

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    from noisesel.study import sweep as sw

    if plots not in ("focus", "all", "none"):
        raise ConfigError(Problem("--plots", f"{plots!r}: give focus, all or none"))
    tls = sw.TLS(tls_ca_file, tls_cert, tls_key)
    sw.cluster.check_options(scheduler, workers, tls)
    seed_list = sw.parse_seeds(seeds)
    cfg = _load_with_overrides(config, sets, None)
    out_dir, where = _out_dir(cfg, out, suffix="-sweep")
    sw.check_sweep_dir(out_dir, where)
    plan = sw.make_plan(config, seed_list, sw.parse_grid(grid), _parse_sets(sets), variant or None)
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
        except KeyboardInterrupt:
            bar.stop()
            err_console.print(f"interrupted: the finished runs are saved in {out_dir}; run the same command again "
                              "to resume")
            raise typer.Exit(code=130) from None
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


@app.command(epilog=_examples("validate", variant=False))
@_user_errors
def validate(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    sets: list[str] = typer.Option([], "--set", help="Check with this override too. " + SET_HELP),
) -> None:
    """Check a config without running it: every problem with its TOML path; exit 0 or 2.

    Risky settings (a prior far from the scheduled noise, initial positions beyond the URDF limits, the
    neighbour-acceleration feedforward on a graph that amplifies chatter, a noise schedule that will make
    the selection cut followers off from the leader) are warned about without failing.
    """
    cfg = _load_with_overrides(config, sets, None)
    names = cfg.variant_names()
    extra = f" with variants {', '.join(names)}" if names else ""
    console.print(f"[green]ok[/]: {config} ({len(cfg.graph.leader)} followers{extra})")
    _warn_risks(cfg)


def _warn_risks(cfg) -> None:
    """One warning line per risky setting of the scenario, and of a variant where it differs."""
    from noisesel.sim.diagnostics import risks

    base = {(a.where, a.message) for a in risks(cfg)}
    lines = [f"{w}: {m}" for w, m in base]
    for name in cfg.variant_names():
        lines += [f"simulation.variants.{name} -> {a}" for a in risks(cfg.variant(name))
                  if (a.where, a.message) not in base]
    for line in dict.fromkeys(lines):
        err_console.print(f"[yellow]warning:[/] {line}", highlight=False, soft_wrap=True)


@app.command()
def schema(
    markdown: bool = typer.Option(False, "--markdown", help="Print the field reference (key, default, unit, "
                                  "FMU parameter, description) as the Markdown table of docs/config.md."),
) -> None:
    """Print the JSON Schema of the config (for editor completion; see docs/config.md)."""
    import json

    from noisesel.config import config_model

    if markdown:
        from noisesel.config.schema import field_reference

        sys.stdout.write(field_reference())
        return
    schema_doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", **config_model().model_json_schema()}
    sys.stdout.write(json.dumps(schema_doc, indent=2) + "\n")


@app.command()
@_user_errors
def robots(
    name: Optional[str] = typer.Argument(None, help="One robot (a name, or a URDF path): list every joint, "
                                         "with its limits, for robot.locked_joints and initial positions."),
    all_: bool = typer.Option(False, "--all", help="Also list robots noisesel cannot use (free-floating, "
                              "continuous joints) and aliases."),
) -> None:
    """List the example-robot-data robots that can be named in a config, with their DOF; or one robot's joints."""
    from noisesel.model.robot import example_robot_table

    if name is not None:
        _robot_joints(name)
        return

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
                      "trees; lock joints you do not want (robot.locked_joints). `noisesel robots NAME` lists "
                      "every joint of one robot.")


def _robot_joints(name: str) -> None:
    """Every joint of one robot, as noisesel would load it, with limits."""
    import pinocchio as pin

    from noisesel.model.robot import RobotModel, _quiet_stderr

    robot = RobotModel.load(name)
    with _quiet_stderr():
        full = pin.buildModelFromUrdf(str(robot.source))
    table = Table(title=f"{name}: {robot.nv} joints ({robot.source})")
    table.add_column("joint", no_wrap=True, min_width=max(len(j) for j in robot.joint_names))
    table.add_column("type", no_wrap=True)
    for col in ("lower", "upper", "effort", "velocity"):
        table.add_column(col, justify="right")
    lim = robot.limits
    for k, jn in enumerate(robot.joint_names):
        jid = full.getJointId(jn)
        table.add_row(jn, full.joints[jid].shortname().replace("JointModel", ""), f"{lim.lower[k]:.4g}", f"{lim.upper[k]:.4g}",
                      f"{lim.effort[k]:.4g}", f"{lim.velocity[k]:.4g}")
    console.print(table)
    bad = [full.names[j] for j in range(1, full.njoints) if full.joints[j].nq != 1 or full.joints[j].nv != 1]
    if bad:
        console.print(f"not usable without locking: {', '.join(bad)}")
    console.print("lock a joint with robot.locked_joints = { name = position }; limits are in rad (m), N m, rad/s")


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
@_user_errors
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
) -> None:
    """Export followers' controllers as FMI 2.0 co-simulation FMUs, one per follower."""
    from fmpy.validation import validate_fmu

    from noisesel.fmu.export import choose_backend
    from noisesel.fmu.export import export_fmu as build

    cfg = _load_with_overrides(config, sets, None)
    if variant is not None:
        cfg = cfg.variant(variant)
    elif cfg.variant_names():
        cfg = cfg.variant(cfg.variant_names()[0])
    agents = _agent_list(agent, len(cfg.graph.leader))
    dest = out or Path.cwd()
    if dest.suffix == ".fmu" and len(agents) > 1:
        raise ConfigError(Problem("--out", f"{len(agents)} FMUs need a folder, not the file {dest}"))
    if dest.suffix != ".fmu":
        _check_folder_out(dest, "--out")
    targets = {a: dest if dest.suffix == ".fmu" else dest / f"noisesel_follower{a}.fmu" for a in agents}
    replacing = {a: _check_fmu_out(p, "--out") for a, p in targets.items()}   # every target before any write
    chosen, why = choose_backend(cfg, backend)
    if why:
        console.print(f"[yellow]info:[/] a pythonfmu FMU, because {why} (it needs Python, noisesel and "
                      "Pinocchio at the importer, and any plugin package the config uses)")
    for k, a in enumerate(agents, 1):
        count = f" ({k}/{len(agents)})" if len(agents) > 1 else ""
        with console.status(f"building the {chosen} FMU of follower {a}{count}..."):
            path = build(cfg, a, targets[a] if dest.suffix == ".fmu" else dest, chosen)
            problems = validate_fmu(str(path))
        if problems:
            err_console.print("[bold red]the FMU does not validate:[/]\n" + "\n".join(problems))
            raise typer.Exit(code=1)
        note = ", replacing the earlier FMU" if replacing[a] else ""
        console.print(f"wrote {path} ({chosen}, {path.stat().st_size / 1024:.0f} KiB{note}), validated with fmpy")


@app.command(epilog=_examples("cosim"))
@_user_errors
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
) -> None:
    """Co-simulate the follower-controller FMUs (fmpy), or the whole scenario as an SSP system (libcosim);
    writes the same artefacts as `run`."""
    if engine not in ("fmpy", "libcosim"):
        raise ConfigError(Problem("--engine", f"unknown engine {engine!r}; use fmpy or libcosim"))
    if config.suffix.lower() == ".ssp":
        given = [name for name, v in (("--set", sets), ("--seed", seed), ("--variant", variant),
                                      ("--fmu-dir", fmu_dir)) if v]
        if given:
            raise ConfigError(Problem(given[0], "an SSP file runs as it was exported; export it again with the "
                                      "change (noisesel export-ssp CONFIG --set ...)"))
        return _cosim_ssp_file(config, out, figures)
    from noisesel.fmu.master import cosimulate
    from noisesel.fmu.export import choose_backend

    cfg = _load_with_overrides(config, sets, seed)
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
    out_dir, where = _out_dir(cfg, out, "-cosim")
    _check_results_out(out_dir, where)
    _simulate_write_report(cfg, config, out_dir, figures,
                           lambda report: cosimulate(cfg, variants=names or None, fmu_dir=fmu_dir,
                                                     progress=report, backend=backend), label=" (co-simulation)")


def _cosim_libcosim(cfg, config: Path, out: Optional[Path], fmu_dir, variant: list[str], figures: bool,
                    backend: str) -> None:
    """cosim --engine libcosim: every variant's SSP system, exported on the fly, run in libcosim."""
    from noisesel.sim.scenario import Results
    from noisesel.fmu.ssp import _libcosim, run_libcosim, system_config, with_jacobi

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
    out_dir, where = _out_dir(cfg, out, "-libcosim")
    _check_results_out(out_dir, where)

    def simulate(report):
        res = Results()
        for v in names:
            res[v] = run_libcosim(cfg, v, progress=lambda ts, tw, _n=v: report(_n, ts, tw))
        return res

    _simulate_write_report(cfg, config, out_dir, figures, simulate)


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
    from noisesel.sim.scenario import Results
    from noisesel.fmu.ssp import _libcosim, run_libcosim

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
    _check_results_out(out_dir, "--out" if out else f"--out (default {out_dir})")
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

        _simulate_write_report(cfg, ssp, out_dir, figures, simulate, label=" (libcosim, the SSP as given)",
                               config_text=header + text)


def _check_ssp_out(dest: Path) -> bool:
    """An SSP may be written at ``dest``: new, or replacing an earlier SSP archive.  Returns True if it replaces one."""
    return _check_archive_out(dest, "--out", "SystemStructure.ssd", "an SSP archive", ".ssp")


@app.command("export-ssp", epilog="Examples: noisesel export-ssp configs/paper.toml --out paper.ssp ; noisesel "
             "export-ssp configs/paper.toml --variant without-selection --set simulation.duration=5 --out dir/ ; "
             "then: noisesel cosim configs/paper.toml --engine libcosim, or docs/examples/libcosim_system.py "
             "paper.ssp (libcosimpy alone).")
@_user_errors
def export_ssp(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    out: Optional[Path] = typer.Option(None, "--out", metavar="PATH", help="The .ssp file, or a folder (default: the working "
                                       "directory) for noisesel_<config name>[_<variant>].ssp."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Export this variant of the scenario "
                                          "(default: the first one)."),
    sets: list[str] = typer.Option([], "--set", help=SET_HELP, metavar="KEY=VALUE"),
) -> None:
    """Export the whole scenario as an SSP 1.0 system: the leader, plant and follower FMUs (all native),
    their connections, parameter values and communication step, validated against the SSP schema."""
    import zipfile

    from noisesel.fmu.ssp import export_ssp as build
    from noisesel.fmu.ssp import system_config

    cfg = _load_with_overrides(config, sets, None)
    if variant is not None:
        cfg.variant(variant)
    vcfg, name = system_config(cfg, variant)
    dest = out or Path.cwd()
    if dest.suffix != ".ssp":
        _check_folder_out(dest, "--out")
        dest = dest / (f"noisesel_{config.stem}_{name}.ssp" if cfg.variant_names() else f"noisesel_{config.stem}.ssp")
    replacing = _check_ssp_out(dest)
    if cfg.simulation.exchange != "jacobi":
        console.print("[yellow]info:[/] a system's master exchanges values once per step, so the system "
                      "reproduces simulation.exchange = 'jacobi', which its config sets (docs/fmu.md, Systems)")
    with console.status("building the system...") as status:
        path = build(cfg, dest, variant, progress=lambda msg: status.update(f"building the system: {msg}..."))
    with zipfile.ZipFile(path) as z:
        fmus = [i for i in z.namelist() if i.endswith(".fmu")]
    note = ", replacing the earlier file" if replacing else ""
    console.print(f"wrote {path} (variant {name!r}: {len(fmus)} FMUs, {path.stat().st_size / 1e6:.1f} MB{note}), "
                  "validated against the SSP 1.0 schema")


@app.command()
@_user_errors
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

    _check_json_out(json_out)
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


def main() -> None:  # pragma: no cover - console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
