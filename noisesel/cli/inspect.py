"""The commands that look without running: ``validate``, ``schema``, ``robots``, ``check-model`` and
``figures``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from noisesel.cli.app import SET_HELP, app, console, err_console, examples, load_with_overrides, user_errors
from noisesel.files import check_folder_out


@app.command("check-model")
@user_errors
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
@user_errors
def figures(
    out: Path = typer.Option(Path("results/figures"), help="Folder for the PNG files (the committed ones are "
                             "in docs/figures: pass --out docs/figures to regenerate them)."),
) -> None:
    """Regenerate the estimation figures (paper Figs. 1 and 2) as PNGs."""
    from noisesel.study.estimation_figures import make_estimation_figures

    check_folder_out(out, "--out")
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


@app.command(epilog=examples("validate", variant=False))
@user_errors
def validate(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Scenario TOML."),
    sets: list[str] = typer.Option([], "--set", help="Check with this override too. " + SET_HELP),
) -> None:
    """Check a config without running it: every problem with its TOML path; exit 0 or 2.

    Risky settings (a prior far from the scheduled noise, initial positions beyond the URDF limits, the
    neighbour-acceleration feedforward on a graph that amplifies chatter, a noise schedule that will make
    the selection cut followers off from the leader) are warned about without failing.
    """
    cfg = load_with_overrides(config, sets, None)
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
@user_errors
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
