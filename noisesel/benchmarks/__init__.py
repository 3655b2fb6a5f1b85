"""``noisesel bench``: benchmarks that report numbers (never tests, never assertions).

* :mod:`.harness`: timing and the timed scenarios, from the configs shipped in the package;
* :mod:`.core`: the in-process engine (ABA, paper scenario, components, scaling, robots, memory);
* :mod:`.fmu`: the follower FMU and the co-simulation;
* :mod:`.sweep`: sweep throughput on Dask workers against a bare loop.
"""

from __future__ import annotations

import json
import os
import sys

from noisesel.benchmarks.core import (
    bench_aba,
    bench_components,
    bench_forms,
    bench_memory,
    bench_native,
    bench_paper,
    bench_robots,
    bench_scaling,
)
from noisesel.benchmarks.harness import median_time

__all__ = ["NAMES", "median_time", "bench_aba", "bench_paper", "bench_scaling", "bench_components", "bench_forms", "bench_robots",
           "bench_memory", "run_all", "dumps"]


#: the benchmarks, in the order they run and print
NAMES = ("native", "aba", "paper", "components", "forms", "scaling", "robots", "memory", "fmu", "system",
         "sweep")


def run_all(repeats: int = 5, quick: bool = False, memory: bool = True, fmu: bool = True,
            sweep: bool = True, only: str | None = None) -> dict:
    """Every benchmark (or ``only`` one); ``quick`` shortens the runs (for a smoke test, not for numbers)."""
    reps = 1 if quick else repeats
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "repeats": reps}
    from noisesel.sim.native import available

    def fmu_bench():
        from noisesel.benchmarks.fmu import bench_fmu

        return bench_fmu(repeats=reps, steps=20 if quick else 500)

    def system_bench():
        from noisesel.benchmarks.fmu import bench_system

        return bench_system(duration=0.3 if quick else 3.0, repeats=1 if quick else 3)

    def sweep_bench():
        from noisesel.benchmarks.sweep import bench_sweep

        return bench_sweep(runs=2, duration=0.2, workers=(1,)) if quick else bench_sweep()

    jobs = {
        "native": (available(), lambda: bench_native(duration=0.3 if quick else 3.0, repeats=reps,
                                                             pairs=2 if quick else 5)),
        "aba": (True, lambda: bench_aba(repeats=reps, batches=(1, 52) if quick else (1, 4, 52, 208, 832))),
        "paper": (True, lambda: bench_paper(duration=0.3 if quick else 3.0, repeats=reps)),
        "components": (True, lambda: bench_components(repeats=reps, steps=20 if quick else 200,
                                                      agents=(4,) if quick else (4, 64))),
        "forms": (True, lambda: bench_forms(repeats=reps, steps=20 if quick else 200)),
        "scaling": (True, lambda: bench_scaling(ns=(4, 16) if quick else (4, 16, 64), repeats=reps)),
        "robots": (True, lambda: bench_robots(repeats=reps)),
        "memory": (memory, lambda: bench_memory(duration=0.5 if quick else 15.0)),
        "fmu": (fmu, fmu_bench),
        "system": (fmu and available() and _has_libcosim(), system_bench),
        "sweep": (sweep, sweep_bench),
    }
    for name in NAMES:
        wanted, fn = jobs[name]
        if (only is None and wanted) or only == name:
            res[name] = fn()
    return res


def _has_libcosim() -> bool:
    import importlib.util

    return importlib.util.find_spec("libcosimpy") is not None


def dumps(res: dict) -> str:
    return json.dumps(res, indent=2)
