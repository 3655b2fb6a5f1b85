"""Benchmarks (not tests): numbers, never assertions.

Every figure is the median of ``repeats`` timed runs after one warm-up run.
Run them with ``noisesel bench``; ``--json`` writes the machine-readable
result.  Because the machine may be noisy, compare ratios measured in the
same run rather than absolute times across runs.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["median_time", "bench_aba", "bench_filter"]

_ROOT = Path(__file__).resolve().parents[1]


def median_time(fn: Callable[[], object], *, repeats: int = 5, inner: int = 1) -> float:
    """Median wall time (s) of ``inner`` calls of ``fn``, over ``repeats`` runs, after a warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def _omni():
    from .robot import RobotModel

    return RobotModel.from_urdf(_ROOT / "urdf" / "phantom_omni.urdf", gravity=9.8)


def bench_aba(robot=None, batches=(1, 4, 52, 208, 832), repeats: int = 5) -> list[dict]:
    """µs per item of the batched ABA against a Python loop of ``pinocchio.aba``."""
    import pinocchio as pin

    robot = robot or _omni()
    rng = np.random.default_rng(0)
    data = robot.model.createData()
    rows = []
    for B in batches:
        q, v, tau = (rng.normal(size=(B, robot.nv)) for _ in range(3))
        out = np.empty_like(q)
        inner = max(1, 2000 // B)
        t_batch = median_time(lambda: robot.forward_dynamics(q, v, tau, out=out), repeats=repeats, inner=inner)
        t_loop = median_time(lambda: [pin.aba(robot.model, data, q[i], v[i], tau[i]) for i in range(B)],
                             repeats=repeats, inner=inner)
        rows.append({"batch": B, "threads": robot.threads, "us_per_item_batched": 1e6 * t_batch / B,
                     "us_per_item_loop": 1e6 * t_loop / B, "speedup": t_loop / t_batch})
    return rows


def bench_filter(robot=None, agents=(4, 64), repeats: int = 5, steps: int = 50) -> list[dict]:
    """µs per CD-UKF step (predict + update + noise estimate) for n agents on the Omni."""
    from .estimator import WindowedInverseWishartConfig

    robot = robot or _omni()
    rows = []
    for integrator in ("rk4", "heun", "euler"):
        for n in agents:
            est = WindowedInverseWishartConfig(window=100, ukf={"integrator": integrator}).build_for(
                robot.forward_dynamics, robot.nv, 1e-3)
            rng = np.random.default_rng(1)
            x = np.column_stack([np.zeros(n), np.ones(n), -1.6 * np.ones(n), np.zeros((n, 3))])
            ys = x + rng.normal(size=(steps, n, 6)) * 0.1
            tau = robot.gravity(x[:, :3])
            state0 = est.init(ys[0])

            def run():
                s = state0.copy()
                for k in range(1, steps):
                    s = est.predict(s, tau)
                    s = est.update(s, ys[k], k * 1e-3)

            t = median_time(run, repeats=repeats) / (steps - 1)
            rows.append({"integrator": integrator, "agents": n, "us_per_step": 1e6 * t,
                         "us_per_agent_step": 1e6 * t / n})
    return rows
