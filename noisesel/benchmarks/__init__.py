"""``noisesel bench``: benchmarks that report numbers (never tests, never assertions).

* :mod:`.harness`: timing and the timed scenarios, from the configs shipped in the package;
* :mod:`.core`: the in-process engine (ABA, paper scenario, components, scaling, robots, memory);
* :mod:`.fmu`: the follower FMU and the co-simulation.
"""

from __future__ import annotations

import json
import os
import sys

from .core import bench_aba, bench_components, bench_memory, bench_native, bench_paper, bench_robots, bench_scaling
from .harness import median_time

__all__ = ["median_time", "bench_aba", "bench_paper", "bench_scaling", "bench_components", "bench_robots",
           "bench_memory", "run_all", "dumps"]


def run_all(repeats: int = 5, quick: bool = False, memory: bool = True, fmu: bool = True) -> dict:
    """Every benchmark; ``quick`` shortens the runs (for a smoke test, not for numbers)."""
    reps = 1 if quick else repeats
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "repeats": reps}
    from ..native.engine import available

    if available():
        res["native"] = bench_native(duration=0.3 if quick else 3.0, repeats=1 if quick else 3)
    res["aba"] = bench_aba(repeats=reps, batches=(1, 52) if quick else (1, 4, 52, 208, 832))
    res["paper"] = bench_paper(duration=0.3 if quick else 3.0, repeats=reps)
    res["components"] = bench_components(repeats=reps, steps=20 if quick else 200, agents=(4,) if quick else (4, 64))
    res["scaling"] = bench_scaling(ns=(4, 16) if quick else (4, 16, 64), repeats=reps)
    res["robots"] = bench_robots(repeats=reps)
    if memory:
        res["memory"] = bench_memory(duration=0.5 if quick else 15.0)
    if fmu:
        try:
            from .fmu import bench_fmu
        except ImportError:
            pass
        else:
            res["fmu"] = bench_fmu(repeats=reps, steps=20 if quick else 500)
    return res


def dumps(res: dict) -> str:
    return json.dumps(res, indent=2)
