"""Shared pieces of the benchmarks: timing, and the scenarios they time (from the shipped configs)."""

from __future__ import annotations

import statistics
import time
from typing import Callable

__all__ = ["median_time", "omni", "paper", "run_time", "network"]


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


def omni():
    """The Phantom Omni model of the paper (g = 9.8)."""
    from noisesel.model.robot import RobotModel
    from noisesel.resources import omni_urdf

    return RobotModel.from_urdf(omni_urdf(), gravity=9.8)


def paper(overrides: dict | None = None, variant: str = "with-selection"):
    """One variant of the shipped ``configs/paper.toml``, with optional overrides."""
    from noisesel.config import load_config, with_overrides
    from noisesel.resources import shipped_config

    cfg = load_config(shipped_config("paper")).variant(variant)
    return with_overrides(cfg, overrides) if overrides else cfg


def run_time(cfg, per_agent: bool = False, repeats: int = 5) -> float:
    """Median wall time of one simulation of ``cfg`` (the Scenario is built once)."""
    from noisesel.sim.follower import build_follower
    from noisesel.sim.scenario import LocalGroup, Scenario

    sc = Scenario(cfg)

    def run():
        groups = None
        if per_agent:
            groups = [LocalGroup(build_follower(cfg, sc.robot, receivers=[i])) for i in range(sc.n)]
        return sc.run(groups=groups)

    return median_time(lambda: run().wall_time, repeats=repeats)


def network(n: int, topology: str, robot_name: str | None = None) -> object:
    leader = [1.0 if i in (0, n // 2) else 0.0 for i in range(n)]
    # Sparse graphs chatter with the paper's one-step-old neighbour accelerations (docs/theory.md),
    # so the timing network drops that feed-forward term; the work per step is the same.
    ov = {"graph": {"topology": topology, "n": n, "leader": leader}, "noise.schedule": [{"t": 0.0, "R": 0.01}],
          "simulation.duration": 0.2, "output.decimation": 10, "controller.neighbor_acceleration": "none"}
    if robot_name is not None:
        ov.update({"robot": {"name": robot_name, "urdf": None, "gravity": 9.81}, "leader": {"kind": "sinusoid", "offset": 0.0, "amplitude": 0.3,
                                                             "frequency": 1.0},
                   "selection.xi": 0.2, "simulation.initial_position": None})
    return paper(ov)
