"""The second validation pass: a config against the scenario it builds.

pydantic has already checked types, ranges and unknown keys.  What is left
needs the built scenario: vector lengths against the robot's DOF, the graph
and Assumption 2, the noise schedule, and every component's own checks
(:meth:`noisesel.components.base.Component.check`), whose paths this module prefixes
with the component's section.  Nothing here knows a kind's field names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from noisesel.components.base import shape_problem
from noisesel.components.registry import GROUPS
from noisesel.config.limits import FootprintProblem, footprint_problems
from noisesel.config.schema import Config
from noisesel.errors import ConfigError, Problem

__all__ = ["check_config"]


def check_config(cfg: Config) -> list[Problem]:
    """Every problem of ``cfg`` that pydantic cannot see (empty when the config is sound).

    A variant's problems are reported under ``simulation.variants.<name> ->``,
    and only when the base scenario does not already have them.
    """
    problems = _check(cfg)
    seen = {(p.where, p.message) for p in problems}
    for name in cfg.variant_names():
        prefix = f"simulation.variants.{name}"
        try:
            v = cfg.variant(name)
        except ConfigError as exc:
            problems += exc.problems
            continue
        for p in _check(v):
            if p.where.startswith("robot") or isinstance(p, FootprintProblem) or (p.where, p.message) in seen:
                continue
            problems.append(Problem(f"{prefix} -> {p.where}", p.message))
    return problems


def _check(cfg: Config) -> list[Problem]:
    from noisesel.config.build import check_context, load_robot
    from noisesel.model.graph import adjacency_problems, graph_from_section

    problems: list[Problem] = []
    robot = None
    try:
        robot = load_robot(cfg)
    except ConfigError as exc:
        problems += [Problem(p.where if p.where.startswith("robot") else f"robot ({p.where})", p.message)
                     for p in exc.problems]
    m = robot.nv if robot is not None else None
    # graph
    g = cfg.graph
    if g.adjacency is not None:
        A, gp = adjacency_problems(g.adjacency)
        problems += gp
        n = A.shape[0] if A is not None else None
    else:
        n = g.n
        if n is not None and n < 2:
            problems.append(Problem("graph.n", "needs at least 2 followers"))
            n = None
    if n is not None and len(g.leader) != n:
        problems.append(Problem("graph.leader", f"b needs {n} values (one per follower); got {len(g.leader)}"))
    graph = None
    if n is not None and not any(p.where.startswith("graph") for p in problems):
        graph, gp = graph_from_section(g, n)
        problems += gp
        if gp:
            graph = None
    # noise schedule
    times = [ph.t for ph in cfg.noise.schedule]
    if times[0] != 0:
        problems.append(Problem("noise.schedule[0].t", "the first phase must start at t = 0"))
    for i in range(1, len(times)):
        if times[i] <= times[i - 1]:
            problems.append(Problem(f"noise.schedule[{i}].t", f"times must increase strictly; {times[i]} follows "
                                    f"{times[i - 1]}"))
    for i, ph in enumerate(cfg.noise.schedule):
        if ph.ramp and i == 0:
            problems.append(Problem("noise.schedule[0].ramp", "the first phase has no previous variances to ramp "
                                    "from; set ramp = 0"))
        elif ph.ramp and i + 1 < len(times) and times[i] + ph.ramp > times[i + 1] + 1e-12:
            problems.append(Problem(f"noise.schedule[{i}].ramp", f"= {ph.ramp:g} s ends after the next phase starts "
                                    f"(t = {times[i + 1]:g} s)"))
    noise_ok = True
    if n is not None and m is not None:
        for i, ph in enumerate(cfg.noise.schedule):
            p = shape_problem(f"noise.schedule[{i}].R", ph.R, [(), (n,), (n, m)], "R")
            if p:
                problems.append(p)
                noise_ok = False
    if m is not None:
        p = shape_problem("noise.process", cfg.noise.process, [(), (2 * m,)], "process noise")
        if p:
            problems.append(p)
    problems += _fault_problems(cfg, n, m)
    # timing and initial states
    h = cfg.noise.sensor_period
    if cfg.simulation.duration < h:
        problems.append(Problem("simulation.duration", f"must be at least one sensor period ({h} s)"))
    # size: too many steps, or a recording that would not fit in memory (noisesel.config.limits)
    if n is not None and m is not None:
        problems += footprint_problems(cfg, n, m)
    init = cfg.simulation.initial_position
    if m is not None and init is not None:
        if len(init) != m:
            problems.append(Problem("simulation.initial_position", f"needs {m} [low, high] pairs (one per "
                                    f"joint); got {len(init)}"))
        for k, (lo, hi) in enumerate(init):
            if lo > hi:
                problems.append(Problem(f"simulation.initial_position[{k}]", f"low {lo} exceeds high {hi}"))
    # every component's own checks, in the scenario as far as it could be built
    if m is not None and n is not None:
        ctx = check_context(cfg, robot, n, graph, noise_ok)
        for section in GROUPS:
            component = getattr(cfg, section)
            try:
                found = component.check(ctx)
            except Exception as exc:  # a plugin's check must not hide the other problems
                found = [Problem("", f"the check of kind {component.kind!r} failed: {exc}")]
            problems += [Problem(f"{section}.{p.where}" if p.where else section, p.message) for p in found]
    # output.focus: agents and joints that exist
    focus = cfg.output.focus
    for key, count, what in (("agents", n, "followers"), ("joints", m, "joints")):
        values = getattr(focus, key)
        if values is not None and count is not None:
            bad = [v for v in values if v > count]
            if bad:
                problems.append(Problem(f"output.focus.{key}", f"{bad} do not exist; the scenario has {what} "
                                        f"1..{count}"))
            if not values:
                problems.append(Problem(f"output.focus.{key}", "give at least one, or leave it out for the default"))
    # output.dir: a shared config must not write outside its own folder
    if cfg.output.dir is not None:
        d = Path(cfg.output.dir)
        if d.is_absolute() or ".." in d.parts:
            problems.append(Problem("output.dir", f"{cfg.output.dir!r} leaves the config's folder; a config may "
                                    "only name a folder inside its own (use --out to write elsewhere)"))
    return problems


def _fault_problems(cfg: Config, n: Optional[int], m: Optional[int]) -> list[Problem]:
    """Each fault names a follower and joints that exist, starts within the run, and a byzantine lie is finite
    over it and has one fixed value or one per faulty joint."""
    import numpy as np

    problems = []
    duration, h = float(cfg.simulation.duration), float(cfg.noise.sensor_period)
    taken: dict = {}
    for i, f in enumerate(cfg.faults):
        where = f"faults[{i}]"
        if f.kind in ("stuck", "byzantine"):
            for j in (f.joints if f.joints is not None else range(1, (m or 0) + 1)):
                other = taken.setdefault((f.kind, f.agent, j), i)
                if other != i:
                    problems.append(Problem(f"{where}.joints", f"agent {f.agent}'s joint {j} already has a {f.kind} "
                                            f"fault (faults[{other}]); one of each kind per joint"))
                    break
        if n is not None and f.agent > n:
            problems.append(Problem(f"{where}.agent", f"follower {f.agent} does not exist: the graph has {n}"))
        if m is not None and f.joints is not None:
            bad = [j for j in f.joints if j > m]
            if bad:
                problems.append(Problem(f"{where}.joints", f"joint(s) {bad} do not exist: the robot has {m}"))
        if f.joints is not None and (not f.joints or len(set(f.joints)) != len(f.joints)):
            problems.append(Problem(f"{where}.joints", "must name each joint once (leave it unset for every joint)"))
        if f.t >= duration:
            problems.append(Problem(f"{where}.t", f"= {f.t:g} s is not before the end of the run ({duration:g} s)"))
        if f.kind == "byzantine":
            count = len(f.joints) if f.joints is not None else m
            if f.value is not None and count is not None:
                v = np.atleast_1d(np.asarray(f.value, dtype=float))
                if v.size not in (1, count):
                    problems.append(Problem(f"{where}.value", f"needs 1 or {count} values (one per faulty joint); "
                                            f"got {v.size}"))
                elif not np.all(np.isfinite(v)):
                    problems.append(Problem(f"{where}.value", "must be finite"))
            elif f.value is None and duration / h <= 5e7:
                t = np.arange(int(np.floor(duration / h)) + 2) * h
                if not np.all(np.isfinite(f.lie()(t))):
                    problems.append(Problem(f"{where}.position", f"{f.position!r} is not finite at every sensor "
                                            f"sample of the run (0 to {duration:g} s)"))
    return problems
