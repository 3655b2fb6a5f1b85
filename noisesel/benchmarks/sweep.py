"""Sweep throughput: runs per minute of the paper scenario in a bare loop and on 1, 2, ... Dask workers.

The workers are started and warmed (noisesel imported, one run each)
before the clock starts, so the figures are the steady state of a long
sweep; the cluster's start-up is reported on its own.  The scheduler's
overhead per run is (1-worker time - bare-loop time) / runs, both from this
one call.
"""

from __future__ import annotations

import os
import tempfile
import time

__all__ = ["bench_sweep"]


def _warm(_: int) -> None:
    from noisesel.sim.scenario import simulate  # noqa: F401 - imports noisesel and Pinocchio in the worker


def bench_sweep(runs: int = 8, duration: float | None = None, workers: tuple[int, ...] | None = None) -> list[dict]:
    """Rows ``{setup, workers, runs, wall_s, runs_per_min, s_per_run, overhead_ms_per_run, startup_s}``.

    ``duration`` shortens the scenario (default: the paper's 15 s); ``workers``
    defaults to 1, 2 and the number of cores.
    """
    from noisesel.resources import shipped_config
    from noisesel.study.sweep import make_plan, open_client, run_plan
    from noisesel.study.sweep.runs import execute

    sets = {} if duration is None else {"simulation.duration": duration}
    ncpu = os.cpu_count() or 1
    workers = workers or tuple(sorted({1, 2, ncpu}))
    plan = make_plan(shipped_config("paper"), list(range(1, runs + 1)), None, sets, ["with-selection"])
    warm = make_plan(shipped_config("paper"), [0], None, {"simulation.duration": 0.05}, ["with-selection"]).runs[0]
    execute(warm.toml, warm.source)
    t0 = time.perf_counter()
    for r in plan.runs:
        execute(r.toml, r.source)
    loop = time.perf_counter() - t0
    rows = [{"setup": "bare loop (this process)", "workers": 1, "runs": runs, "wall_s": round(loop, 3),
             "runs_per_min": round(60 * runs / loop, 1), "s_per_run": round(loop / runs, 3),
             "overhead_ms_per_run": 0.0, "startup_s": 0.0}]
    for w in workers:
        t_start = time.perf_counter()
        with open_client("local", workers=w) as client, tempfile.TemporaryDirectory() as d:
            client.run(_warm, 0)  # on every worker
            client.run(execute, warm.toml, warm.source)
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            run_plan(plan, d, client)
            wall = time.perf_counter() - t0
        rows.append({"setup": f"Dask LocalCluster, {w} worker(s)", "workers": w, "runs": runs,
                     "wall_s": round(wall, 3), "runs_per_min": round(60 * runs / wall, 1),
                     "s_per_run": round(wall / runs, 3),
                     "overhead_ms_per_run": round(1e3 * (wall - loop) / runs, 1) if w == 1 else None,
                     "startup_s": round(startup, 2)})
    return rows
