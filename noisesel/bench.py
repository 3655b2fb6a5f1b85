"""Benchmarks (not tests): numbers, never assertions.

``noisesel bench`` runs them all and prints tables; ``--json`` writes the
same numbers machine-readably.  Every figure is the median of ``repeats``
timed runs after one warm-up run.  The machine may be shared and noisy, so
the figures of merit are ratios taken within one run, for example against
the straightforward baseline that runs the very same code once per agent
(``n`` controller groups of one agent each, as ``n`` FMUs would).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["median_time", "bench_aba", "bench_paper", "bench_scaling", "bench_components", "bench_robots",
           "bench_memory", "run_all"]

_ROOT = Path(__file__).resolve().parents[1]
PAPER = _ROOT / "configs" / "paper.toml"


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


def _paper(overrides: dict | None = None, variant: str = "with-selection"):
    from .config import load_config, with_overrides

    cfg = load_config(PAPER).variant(variant)
    return with_overrides(cfg, overrides) if overrides else cfg


def _run_time(cfg, per_agent: bool = False, repeats: int = 5) -> float:
    """Median wall time of one simulation of ``cfg`` (the Scenario is built once)."""
    from .sim import LocalGroup, Scenario, build_follower

    sc = Scenario(cfg)

    def run():
        groups = None
        if per_agent:
            groups = [LocalGroup(build_follower(cfg, sc.robot, receivers=[i])) for i in range(sc.n)]
        return sc.run(groups=groups)

    return median_time(lambda: run().wall_time, repeats=repeats)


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
                     "us_per_item_loop": 1e6 * t_loop / B, "loop_over_batched": t_loop / t_batch})
    return rows


def bench_paper(duration: float = 3.0, repeats: int = 5) -> list[dict]:
    """Real-time factor of the paper scenario (one variant, 1 ms sensor), per filter integrator.

    The baseline runs the same code once per agent.  The simulated time is
    ``duration`` (the first seconds of the 15 s scenario); the real-time
    factor does not depend on it beyond the start-up cost.
    """
    rows = []
    for integ in ("rk4", "heun", "euler"):
        cfg = _paper({"simulation.duration": duration, "estimator.ukf.integrator": integ})
        t_b = _run_time(cfg, repeats=repeats)
        t_l = _run_time(cfg, per_agent=True, repeats=repeats)
        rows.append({"integrator": integ, "simulated_s": duration, "wall_s": t_b, "rtf": duration / t_b,
                     "rtf_per_agent_loop": duration / t_l, "loop_over_batched": t_l / t_b,
                     "us_per_step": 1e6 * t_b / (duration / 1e-3)})
    return rows


def _network(n: int, topology: str, robot_name: str | None = None) -> object:
    leader = [1.0 if i in (0, n // 2) else 0.0 for i in range(n)]
    # Sparse graphs chatter with the paper's one-step-old neighbour accelerations (docs/theory.md),
    # so the timing network drops that feed-forward term; the work per step is the same.
    ov = {"graph": {"topology": topology, "n": n, "leader": leader}, "noise.schedule": [{"t": 0.0, "R": 0.01}],
          "simulation.duration": 0.2, "output.decimation": 10, "controller.neighbor_acceleration": "none"}
    if robot_name is not None:
        ov.update({"robot": {"name": robot_name, "urdf": None, "gravity": 9.81}, "leader": {"kind": "sinusoid", "offset": 0.0, "amplitude": 0.3,
                                                             "frequency": 1.0},
                   "selection.xi": 0.2, "simulation.initial_position": None})
    return _paper(ov)


def bench_scaling(ns=(4, 16, 64), topologies=("ring", "complete"), repeats: int = 5) -> list[dict]:
    """µs per agent-step of the closed loop for n agents, batched and per-agent loop."""
    rows = []
    for topo in topologies:
        for n in ns:
            cfg = _network(n, topo)
            steps = int(round(cfg.simulation.duration / cfg.noise.sensor_period)) + 1
            t_b = _run_time(cfg, repeats=repeats)
            t_l = _run_time(cfg, per_agent=True, repeats=max(1, repeats // 2) if n <= 16 else 1)
            rows.append({"topology": topo, "agents": n, "us_per_agent_step": 1e6 * t_b / (steps * n),
                         "us_per_agent_step_loop": 1e6 * t_l / (steps * n), "loop_over_batched": t_l / t_b})
    base = {r["topology"]: r["us_per_agent_step"] for r in rows if r["agents"] == ns[0]}
    for r in rows:
        r["relative_to_n4"] = r["us_per_agent_step"] / base[r["topology"]]
    return rows


def bench_components(repeats: int = 5, steps: int = 200, agents=(4, 64)) -> list[dict]:
    """µs per filter step (predict + update + noise estimate) for n agents, and, for 4 agents,
    per controller step (selection + NTSM) and per plant step."""
    from .follower import Message
    from .plant import Plant
    from .sim import Scenario

    rows = []
    for n_agents in agents:
        for integ in ("rk4", "heun", "euler"):
            cfg = _network(n_agents, "ring") if n_agents != 4 else _paper({"simulation.duration": 0.2})
            from .config import with_overrides

            cfg = with_overrides(cfg, {"estimator.ukf.integrator": integ})
            sc = Scenario(cfg)
            fol, n, m = sc.follower, sc.n, sc.m
            rng = np.random.default_rng(3)
            x = np.column_stack([np.zeros(n), np.ones(n), -1.6 * np.ones(n), np.zeros((n, m))])
            ys = x + rng.normal(size=(steps, n, 2 * m)) * 0.1
            tau = sc.robot.gravity(x[:, :m])
            est = fol.estimator
            s0 = est.init(ys[0])

            def filt():
                s = s0.copy()
                for k in range(1, steps):
                    s = est.update(est.predict(s, tau), ys[k], k * 1e-3)

            t = median_time(filt, repeats=repeats) / (steps - 1)
            rows.append({"component": "filter (predict+update+IW)", "filter_integrator": integ, "agents": n,
                         "us_per_step": 1e6 * t, "us_per_agent_step": 1e6 * t / n})
            if n_agents != 4 or integ != "heun":
                continue
            st = fol.start(ys[0])
            inbox = Message(x[:, :m].copy(), x[:, m:].copy(), np.zeros((n, m)), np.full((n, m), 0.01))
            A, b, lead = sc.graph.adjacency[0], sc.graph.b, sc.leader(0.0)

            def ctrl():
                for k in range(steps):
                    fol.selection.weights(inbox.noise_level, A, fol.receivers)
                    fol.controller.torque(_inputs(st, inbox, A, b, lead, fol))

            plant = Plant(sc.robot, "rk4")

            def plnt():
                q, v = x[:, :m].copy(), x[:, m:].copy()
                for k in range(steps):
                    q, v = plant.step(q, v, tau, 1e-3)

            for name, fn in (("controller (selection+NTSM)", ctrl), ("plant (RK4)", plnt)):
                t = median_time(fn, repeats=repeats) / steps
                rows.append({"component": name, "filter_integrator": "-", "agents": n, "us_per_step": 1e6 * t,
                             "us_per_agent_step": 1e6 * t / n})
    return rows


def _inputs(state, inbox, A, b, lead, fol):
    from .control import ControlInputs

    m = fol.ctx.m
    return ControlInputs(q=state.est.mean[:, :m].copy(), qd=state.est.mean[:, m:].copy(), qdd_var=state.est.qdd_var,
                         nbr_q=inbox.q, nbr_qd=inbox.qd, nbr_qdd=inbox.qdd_hat, weights=A[:, :, None] * state.omega,
                         adjacency=A, b=b, q0=lead[0], qd0=lead[1], qdd0=lead[2])


def bench_robots(repeats: int = 5) -> list[dict]:
    """The Omni (m = 3) against the UR5 (m = 6): µs per agent-step, 4 agents on a ring."""
    rows = []
    for name, robot in (("phantom_omni", None), ("ur5", "ur5")):
        cfg = _network(4, "ring", robot)
        steps = int(round(cfg.simulation.duration / cfg.noise.sensor_period)) + 1
        t = _run_time(cfg, repeats=repeats)
        rows.append({"robot": name, "dof": 3 if robot is None else 6, "sigma_points": 13 if robot is None else 25,
                     "us_per_agent_step": 1e6 * t / (steps * 4)})
    rows[1]["relative_to_omni"] = rows[1]["us_per_agent_step"] / rows[0]["us_per_agent_step"]
    rows[0]["relative_to_omni"] = 1.0
    return rows


_MEMORY_SCRIPT = """
import resource, sys, noisesel
from noisesel.bench import _network
from noisesel.config import with_overrides
from noisesel.sim import Scenario
cfg = with_overrides(_network(64, "ring"), {"simulation.duration": float(sys.argv[1]),
                                            "output.decimation": int(sys.argv[2])})
r = Scenario(cfg).run()
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, len(r.t))
"""


def bench_memory(duration: float = 15.0, decimation: int = 10) -> dict:
    """Peak resident memory of a 64-agent ring over ``duration`` s, in a fresh process."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(duration), str(decimation)],
                         capture_output=True, text=True, check=True).stdout.split()
    return {"agents": 64, "simulated_s": duration, "decimation": decimation, "peak_rss_mib": int(out[0]) / 1024,
            "samples": int(out[1]), "wall_s": time.perf_counter() - t0}


def run_all(repeats: int = 5, quick: bool = False, memory: bool = True, fmu: bool = True) -> dict:
    """Every benchmark; ``quick`` shortens the runs (for a smoke test, not for numbers)."""
    reps = 1 if quick else repeats
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "repeats": reps}
    res["aba"] = bench_aba(repeats=reps, batches=(1, 52) if quick else (1, 4, 52, 208, 832))
    res["paper"] = bench_paper(duration=0.3 if quick else 3.0, repeats=reps)
    res["components"] = bench_components(repeats=reps, steps=20 if quick else 200, agents=(4,) if quick else (4, 64))
    res["scaling"] = bench_scaling(ns=(4, 16) if quick else (4, 16, 64), repeats=reps)
    res["robots"] = bench_robots(repeats=reps)
    if memory:
        res["memory"] = bench_memory(duration=0.5 if quick else 15.0)
    if fmu:
        try:
            from .fmu_bench import bench_fmu
        except ImportError:
            pass
        else:
            res["fmu"] = bench_fmu(repeats=reps, steps=20 if quick else 500)
    return res


def dumps(res: dict) -> str:
    return json.dumps(res, indent=2)
