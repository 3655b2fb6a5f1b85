"""Refuse runs that cannot finish: too many sensor steps, or a recording that would not fit in memory.

A run of ``simulation.duration / noise.sensor_period`` steps keeps, per
variant, ``T = steps // output.decimation + 1`` samples of eight ``(n, m)``
float64 arrays (q, q̇, q̂, q̂̇, τ, ω, selection weights, true R) plus the time
and the leader's ``(T, m)`` position and velocity.  Every variant's recording
stays in memory until the results are written.  While a variant runs, the
simulator also holds per-step arrays of length ``steps + 1``: the time, the
leader's position, velocity and acceleration ``(steps + 1, m)`` and two phase
indices.

:func:`footprint_problems` estimates these bytes before anything runs and
compares them against :func:`memory_budget`, half of this machine's physical
memory.  It also refuses more than :data:`MAX_STEPS` steps per variant, which
would take many hours even when decimated.  :func:`noisesel.config.check_config`
calls it, so ``load_config``, ``with_overrides`` and every CLI command refuse
such a run with a :class:`~noisesel.errors.ConfigError`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Optional

from noisesel.errors import Problem

__all__ = ["MAX_STEPS", "FootprintProblem", "memory_budget", "run_bytes", "footprint_problems"]

#: most sensor steps one variant may take (at ~70 µs per agent-step, 4 agents need ~8 h for 1e8)
MAX_STEPS = 100_000_000
#: used when the physical memory cannot be read (e.g. on a platform without sysconf)
FALLBACK_BUDGET = 8 * 2**30
#: rough cost of one agent-step (s), for the wall-time estimate in messages (docs/performance.md)
_AGENT_STEP_S = 70e-6
_GIB = 2**30
#: rough cost of one plant substep of one agent (s): an RK4 step is four ABAs
_PLANT_SUBSTEP_S = 4e-6
#: a run estimated to take longer than this many hours is refused (the progress bar shows shorter ones)
MAX_HOURS = 24


@dataclass(frozen=True)
class FootprintProblem(Problem):
    """A :class:`~noisesel.errors.Problem` about the size of the whole run (reported once, not per variant)."""


def memory_budget() -> int:
    """Bytes a run may use for its recording: half of the physical memory (8 GiB if it cannot be read)."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return FALLBACK_BUDGET
    return total // 2 if total > 0 else FALLBACK_BUDGET


def _steps(cfg) -> int:
    return int(round(cfg.simulation.duration / cfg.noise.sensor_period))


def run_bytes(steps: int, n: int, m: int, decimation: int) -> tuple[int, int]:
    """``(recorded, per_step)``: bytes of one variant's recording and of its per-step time arrays."""
    T = steps // decimation + 1
    recorded = 8 * T * (8 * n * m + 1 + 2 * m)
    per_step = 8 * (steps + 1) * (1 + 3 * m + 2)
    return recorded, per_step


def _gib(b: float) -> str:
    g = b / _GIB
    return f"{g:,.0f} GiB" if g >= 100 else f"{g:.3g} GiB"


def footprint_problems(cfg, n: int, m: int, budget: Optional[int] = None) -> list[Problem]:
    """Problems with the size of running ``cfg`` (all its variants, or the base) for ``n`` agents of ``m`` joints."""
    from noisesel.errors import ConfigError

    budget = memory_budget() if budget is None else budget
    runs = []
    for name in cfg.variant_names() or [None]:
        try:
            runs.append((name, cfg.variant(name) if name is not None else cfg))
        except ConfigError:
            continue  # check_config reports the variant's own problems
    if not runs:
        return []
    problems: list[Problem] = []
    seen = set()
    for name, v in runs:
        steps = _steps(v)
        own = (v.simulation.duration, v.noise.sensor_period) == (cfg.simulation.duration, cfg.noise.sensor_period)
        where = "simulation.duration / noise.sensor_period"
        if name is not None and not own:
            where = f"simulation.variants.{name} -> {where}"
        if steps > MAX_STEPS and where not in seen:
            seen.add(where)
            hours = steps * n * _AGENT_STEP_S / 3600
            problems.append(FootprintProblem(where, (
                f"{v.simulation.duration:g} s / {v.noise.sensor_period:g} s = {steps:.3g} sensor steps, more than the "
                f"limit of {MAX_STEPS:.0e} (it would take roughly {hours:,.0f} hours); shorten simulation.duration or "
                "lengthen noise.sensor_period")))
    for name, v in runs:  # the work of the filter's and the plants' substeps, which the step count does not show
        ukf_sub = int(getattr(getattr(v.estimator, "ukf", None), "substeps", 1) or 1)
        plant_sub = int(v.simulation.plant_substeps)
        hours = _steps(v) * n * (_AGENT_STEP_S * ukf_sub + _PLANT_SUBSTEP_S * plant_sub) / 3600
        where = "estimator.ukf.substeps / simulation.plant_substeps"
        if hours > MAX_HOURS and where not in seen:
            seen.add(where)
            problems.append(FootprintProblem(where, (
                f"{_steps(v):.3g} sensor steps x {n} agents at {ukf_sub} filter and {plant_sub} plant substep(s) "
                f"would take roughly {hours:,.0f} hours (more than {MAX_HOURS}); use fewer substeps or a shorter "
                "simulation.duration")))
    sizes = [(v, _steps(v)) for _, v in runs]
    recorded = sum(run_bytes(s, n, m, v.output.decimation)[0] for v, s in sizes)
    # the windowed estimator keeps its last N innovations of [q, q̇] per agent, while a variant runs
    window = max(int(getattr(v.estimator, "window", 0) or 0) for v, _ in sizes)
    per_step = max(run_bytes(s, n, m, 1)[1] for _, s in sizes) + 8 * window * n * 2 * m
    total = recorded + per_step
    if total <= budget:
        return problems
    decs = sorted({v.output.decimation for v, _ in sizes})
    dec_text = f"output.decimation = {decs[0]}" if len(decs) == 1 else "output.decimation " + "/".join(map(str, decs))
    what = (f"{len(runs)} variants" if len(runs) > 1 else "the run") + f" of {n} agents x {m} joints"
    steps_text = "/".join(sorted({f"{s:.3g}" for _, s in sizes}))
    head = (f"recording {what} over {steps_text} sensor steps (simulation.duration / noise.sensor_period) at "
            f"{dec_text} needs about {_gib(total)} of memory, more than the {_gib(budget)} allowed "
            f"({_budget_text(budget)})")
    fit = _fitting_decimation(sizes, n, m, budget - per_step)
    if fit is None:
        msg = (f"{head}; the per-step arrays (time, leader reference) alone need {_gib(per_step)}, so no "
               "output.decimation is enough: shorten simulation.duration or lengthen noise.sensor_period")
    else:
        msg = f"{head}; output.decimation = {fit} would fit (or shorten simulation.duration)"
    problems.append(FootprintProblem("output.decimation", msg))
    return problems


def _budget_text(budget: int) -> str:
    if budget == memory_budget() and budget != FALLBACK_BUDGET:
        return f"half of this machine's {_gib(2 * budget)}"
    return "the memory budget"


def _fitting_decimation(sizes, n: int, m: int, room: int) -> Optional[int]:
    """The smallest decimation, applied to every variant, whose recordings fit in ``room`` bytes."""
    if room <= 0:
        return None
    per_sample = 8 * (8 * n * m + 1 + 2 * m)
    fixed = per_sample * len(sizes)  # the "+ 1" sample of each variant
    if fixed >= room:
        return None
    dec = max(1, math.ceil(sum(s for _, s in sizes) * per_sample / (room - fixed)))
    while sum(run_bytes(s, n, m, dec)[0] for _, s in sizes) > room:
        dec += 1
    return dec
