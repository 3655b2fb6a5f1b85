"""Benchmarks of the in-process engine: ABA, the paper scenario, components, scaling, robots, memory.

Numbers, never assertions.  Every figure is the median of ``repeats`` timed
runs after one warm-up run; compare ratios taken within one run.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable

import numpy as np

from noisesel.benchmarks.harness import median_time, network, omni, paper, run_time

__all__ = ["bench_aba", "bench_paper", "bench_scaling", "bench_components", "bench_forms", "bench_robots",
           "bench_memory", "bench_native"]


def bench_aba(robot=None, batches=(1, 4, 52, 208, 832), repeats: int = 5) -> list[dict]:
    """µs per item of the batched ABA against a Python loop of ``pinocchio.aba``."""
    import pinocchio as pin

    robot = robot or omni()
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
        cfg = paper({"simulation.duration": duration, "estimator.ukf.integrator": integ})
        t_b = run_time(cfg, repeats=repeats)
        t_l = run_time(cfg, per_agent=True, repeats=repeats)
        rows.append({"integrator": integ, "simulated_s": duration, "wall_s": t_b, "rtf": duration / t_b,
                     "rtf_per_agent_loop": duration / t_l, "loop_over_batched": t_l / t_b,
                     "us_per_step": 1e6 * t_b / (duration / 1e-3)})
    return rows


def bench_scaling(ns=(4, 16, 64), topologies=("ring", "complete"), repeats: int = 5) -> list[dict]:
    """µs per agent-step of the closed loop for n agents, batched and per-agent loop."""
    rows = []
    for topo in topologies:
        for n in ns:
            cfg = network(n, topo)
            steps = int(round(cfg.simulation.duration / cfg.noise.sensor_period)) + 1
            t_b = run_time(cfg, repeats=repeats)
            t_l = run_time(cfg, per_agent=True, repeats=max(1, repeats // 2) if n <= 16 else 1)
            rows.append({"topology": topo, "agents": n, "us_per_agent_step": 1e6 * t_b / (steps * n),
                         "us_per_agent_step_loop": 1e6 * t_l / (steps * n), "loop_over_batched": t_l / t_b})
    base = {r["topology"]: r["us_per_agent_step"] for r in rows if r["agents"] == ns[0]}
    for r in rows:
        r["relative_to_n4"] = r["us_per_agent_step"] / base[r["topology"]]
    return rows


def bench_components(repeats: int = 5, steps: int = 200, agents=(4, 64)) -> list[dict]:
    """µs per filter step (predict + update + noise estimate) for n agents, and, for 4 agents,
    per controller step (selection + NTSM) and per plant step."""
    from noisesel.config import with_overrides
    from noisesel.model.plant import Plant
    from noisesel.sim.follower import Message
    from noisesel.sim.scenario import Scenario

    rows = []
    for n_agents in agents:
        for integ in ("rk4", "heun", "euler"):
            cfg = network(n_agents, "ring") if n_agents != 4 else paper({"simulation.duration": 0.2})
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
                s = s0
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
    from noisesel.components.control import ControlInputs

    m = fol.ctx.m
    return ControlInputs(q=state.est.mean[:, :m].copy(), qd=state.est.mean[:, m:].copy(), qdd_var=state.est.qdd_var,
                         nbr_q=inbox.q, nbr_qd=inbox.qd, nbr_qdd=inbox.qdd_hat, weights=A[:, :, None] * state.omega,
                         adjacency=A, b=b, q0=lead[0], qd0=lead[1], qdd0=lead[2])


def bench_forms(repeats: int = 5, steps: int = 200) -> list[dict]:
    """µs per agent filter step (predict + update + noise estimates, the torque held) of the covariance
    and the square-root form (``estimator.ukf.form``), in both engines, for the paper's 4 Omnis and a
    4-UR5 ring; ``sqrt_over_cov`` is the ratio of the two forms' times within the engine.

    The two forms are timed alternately, ``repeats`` times each after a warm-up, and the best time of
    each is kept, so that a disturbance of this shared machine does not land on one form only.
    """
    from noisesel.config import with_overrides
    from noisesel.sim.native import available, build_engine
    from noisesel.sim.scenario import Scenario

    forms = ("covariance", "square-root")
    rows = []
    for name, base in (("phantom_omni", paper({"simulation.duration": 0.2})), ("ur5", network(4, "ring", "ur5"))):
        runs: dict[tuple[str, str], Callable[[], None]] = {}
        n = 0
        for form in forms:
            sc = Scenario(with_overrides(base, {"estimator.ukf.form": form}))
            n, m, p = sc.n, sc.m, sc.p
            q0 = np.ascontiguousarray(sc.initial_positions())
            rng = np.random.default_rng(3)
            x = np.concatenate([q0, np.zeros((n, m))], axis=1)[:, :p]
            ys = np.ascontiguousarray(x + 0.1 * rng.normal(size=(steps, n, p)))
            est, tau, h = sc.follower.estimator, np.zeros((n, m)), sc.h

            def python(est=est, ys=ys, tau=tau, h=h):
                s = est.init(ys[0])
                for k in range(1, steps):
                    s = est.update(est.predict(s, tau), ys[k], k * h)

            runs[("python", form)] = python
            if available():
                eng = build_engine(sc)

                def native(eng=eng, q0=q0, ys=ys):
                    eng.start(q0, np.ascontiguousarray(ys[0]))
                    if eng.filter_steps(ys[1:]) != 0:
                        raise RuntimeError("the benchmark's filters failed")

                runs[("native", form)] = native
        best = {key: np.inf for key in runs}
        for fn in runs.values():
            fn()  # warm-up (numba compilation, first touches)
        for _ in range(repeats):
            for key, fn in runs.items():
                t0 = time.perf_counter()
                fn()
                best[key] = min(best[key], time.perf_counter() - t0)
        for engine in ("python", "native"):
            if (engine, forms[0]) not in best:
                continue
            cov, sq = (best[(engine, f)] / ((steps - 1) * n) for f in forms)
            rows.append({"robot": name, "engine": engine, "us_covariance": 1e6 * cov, "us_square_root": 1e6 * sq,
                         "sqrt_over_cov": sq / cov})
    return rows


def bench_robots(repeats: int = 5) -> list[dict]:
    """The Omni (m = 3) against the UR5 (m = 6): µs per agent-step, 4 agents on a ring."""
    rows = []
    for name, robot in (("phantom_omni", None), ("ur5", "ur5")):
        cfg = network(4, "ring", robot)
        steps = int(round(cfg.simulation.duration / cfg.noise.sensor_period)) + 1
        t = run_time(cfg, repeats=repeats)
        rows.append({"robot": name, "dof": 3 if robot is None else 6, "sigma_points": 13 if robot is None else 25,
                     "us_per_agent_step": 1e6 * t / (steps * 4)})
    rows[1]["relative_to_omni"] = rows[1]["us_per_agent_step"] / rows[0]["us_per_agent_step"]
    rows[0]["relative_to_omni"] = 1.0
    return rows


_MEMORY_SCRIPT = """
import resource, sys, noisesel
from noisesel.benchmarks.harness import network
from noisesel.config import with_overrides
from noisesel.sim.scenario import Scenario
cfg = with_overrides(network(64, "ring"), {"simulation.duration": float(sys.argv[1]),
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


def _native_walls(sc, threads: int = 1, repeats: int = 3, between=None) -> list[float]:
    """Wall times (s) of ``repeats`` runs of the compiled core on scenario ``sc`` after a warm-up;
    ``between()``, if given, is called before each timed run (so that another measurement alternates
    with them)."""
    from noisesel.sim.native import run_native

    run_native(sc, "bench", None, None, threads=threads)
    walls = []
    for _ in range(repeats):
        if between is not None:
            between()
        walls.append(run_native(sc, "bench", None, None, threads=threads).wall_time)
    return walls


def bench_native(duration: float = 3.0, repeats: int = 3, pairs: int = 5) -> list[dict]:
    """Both engines in one run, and the compiled core against its bound.

    The bound: the dynamics calls a step makes, timed in C++ on this machine
    (``_native.bench_dynamics``).  Per agent and filter stage: with the shared-q
    saving (``estimator.ukf.shared_q``, the default) ``2m`` ABAs, one more at
    the mean for the workspace of one ``computeMinverse``, and ``2m + 1`` RNEAs,
    else ``4m + 1`` ABAs; plus one ABA per
    plant stage and one RNEA for the torque.

    ``share_of_bound`` is the bound's time per step over the measured time per
    step.  The two are timed in pairs, the microbenchmark just before each run
    of the core, and the share is the median of the pairs' shares: a pair sees
    the same state of this shared machine, whose speed drifts by several per
    cent over seconds.  ``rtf_native`` (and ``rtf_native_2_threads``) is the
    best of the runs; ``us_aba``, ``us_rnea``, ``us_minv`` and ``rtf_bound``
    are medians, so ``rtf_native / rtf_bound`` is close to the share but not
    it.
    """
    from noisesel.config import with_overrides
    from noisesel.model.integrators import tableau
    from noisesel.native import _native
    from noisesel.sim.native import model as native_model
    from noisesel.sim.scenario import Scenario

    rows = []
    cases = [("paper, with selection", paper({"simulation.duration": duration})),
             ("6 UR5 ring", network(6, "ring", "ur5")),
             ("64 Omnis, ring", network(64, "ring")),
             ("4 Omnis, ring", network(4, "ring"))]
    pairs = max(repeats, pairs)
    for name, cfg in cases:
        if name != "paper, with selection":
            cfg = with_overrides(cfg, {"simulation.duration": min(duration, 1.0)})
        sc = Scenario(cfg)
        n, m, steps = sc.n, sc.m, sc.steps
        model = native_model(sc.robot)
        f_stages = tableau(cfg.estimator.ukf.integrator).stages * cfg.estimator.ukf.substeps
        p_stages = tableau(cfg.simulation.plant_integrator).stages * cfg.simulation.plant_substeps
        if cfg.estimator.ukf.shared_q:
            abas, rneas, minvs = n * (f_stages * (2 * m + 1) + p_stages), n * (f_stages * (2 * m + 1) + 1), n * f_stages
        else:
            abas, rneas, minvs = n * (f_stages * (4 * m + 1) + p_stages), n, 0
        calls = []  # (us_aba, us_rnea, us_minv) just before each timed run
        walls = _native_walls(sc, 1, pairs, between=lambda: calls.append(_native.bench_dynamics(model, 100_000)))
        us = np.asarray(calls)
        bounds = us @ np.array([abas, rneas, minvs], dtype=float)  # µs per step, per pair
        steps_us = 1e6 * np.asarray(walls) / (steps + 1)
        us_aba, us_rnea, us_minv = np.median(us, axis=0)
        bound_us = float(np.median(bounds))
        py = with_overrides(cfg, {"simulation.engine": "python"})
        t_py = median_time(lambda: Scenario(py).run().wall_time, repeats=1)
        rtf_py = cfg.simulation.duration / t_py
        wall1 = min(walls)
        rtf1 = cfg.simulation.duration / wall1
        rtf2 = cfg.simulation.duration / min(_native_walls(sc, 2, pairs))  # as many runs as one thread's
        step_us = 1e6 * wall1 / (steps + 1)
        shares = bounds / steps_us
        rows.append({"scenario": name, "agents": n, "dof": m, "rtf_python": rtf_py, "rtf_native": rtf1,
                     "native_over_python": rtf1 / rtf_py, "us_per_step": step_us,
                     "us_per_agent_step": step_us / n, "us_aba": us_aba, "us_rnea": us_rnea, "us_minv": us_minv,
                     "abas_per_step": abas, "rneas_per_step": rneas, "minvs_per_step": minvs,
                     "rtf_bound": 1e6 * cfg.noise.sensor_period / bound_us,
                     "share_of_bound": float(np.median(shares)), "share_min": float(shares.min()),
                     "share_max": float(shares.max()), "rtf_native_2_threads": rtf2,
                     "two_threads_over_one": rtf2 / rtf1})
    per4 = next(r["us_per_agent_step"] for r in rows if r["scenario"] == "4 Omnis, ring")
    for r in rows:  # the scaling target: the cost per agent-step at n = 64 against n = 4, same ring
        r["per_agent_relative_to_4_ring"] = r["us_per_agent_step"] / per4
    return rows
