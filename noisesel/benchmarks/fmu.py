"""FMU benchmarks: µs per communication step of one follower FMU, and co-simulation vs in-process."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from noisesel.benchmarks.harness import median_time, paper

__all__ = ["bench_fmu"]


def bench_fmu(repeats: int = 5, steps: int = 500, cosim_duration: float = 1.0,
              backends: tuple[str, ...] = ("native", "python")) -> list[dict]:
    """Per backend: µs per FMU exchange (set y, read message, set inputs, read tau, doStep), of doStep
    alone within it (the work happens at the reads), of set-inputs-and-doStep without reads, and the
    co-simulation RTF against the in-process run, all in the same run."""
    from noisesel.fmu.export import export_fmu
    from noisesel.fmu.master import FMUGroup, cosimulate
    from noisesel.sim.follower import Message
    from noisesel.sim.scenario import Scenario

    cfg = paper({"simulation.duration": cosim_duration})
    rows = []
    sc = Scenario(cfg)
    sc.run(decimation=1000)  # warm-up (compilation, caches)
    r_in = sc.run()
    rtf = {}
    for backend in backends:
        with tempfile.TemporaryDirectory() as tmp:
            path = export_fmu(cfg, 2, Path(tmp), backend)
            size = path.stat().st_size / 1024
            g = FMUGroup(path, 2, 4, 3, 1e-3, instance_name="bench")
            rng = np.random.default_rng(0)
            x = np.array([0.1, 1.0, -1.6, 0.0, 0.0, 0.0])
            ys = x + rng.normal(size=(steps + 1, 6)) * 0.05
            inbox = Message(*(np.tile(v, (4, 1)) for v in (x[:3], x[3:], np.zeros(3), np.full(3, 0.02))))
            lead = (x[:3], np.zeros(3), np.zeros(3))
            g.start(ys[:1], 0.0)
            state = g.fmu.getFMUstate()
            t_do = []

            def exchange():
                g.fmu.setFMUstate(state)
                g.t = 0.0
                t_step = 0.0
                for k in range(steps):
                    if k:
                        g.observe(ys[k : k + 1], k * 1e-3)
                    g.message()
                    g.set_inputs(inbox, lead)
                    g.torque()
                    t0 = time.perf_counter()
                    g.step(k * 1e-3)
                    t_step += time.perf_counter() - t0
                t_do.append(t_step)

            total = median_time(exchange, repeats=repeats) / steps
            do_step = float(np.median(t_do[1:])) / steps

            def blind():
                # a master that sets every input and steps without reading in between: doStep does it all
                g.fmu.setFMUstate(state)
                for k in range(steps):
                    if k:
                        g.observe(ys[k : k + 1], k * 1e-3)
                    g.set_inputs(inbox, lead)
                    g.step(k * 1e-3)

            blind_step = median_time(blind, repeats=repeats) / steps
            g.fmu.freeFMUstate(state)
            g.close()
            t0 = time.perf_counter()
            co = cosimulate(cfg.model_copy(), backend=backend)  # the single variant of this config
            t_co = time.perf_counter() - t0
        r_co = next(iter(co.values()))
        rtf[backend] = r_co.real_time_factor
        rows.append({"what": f"{backend} FMU: one follower, per communication step", "us_total": 1e6 * total,
                     "us_doStep": 1e6 * do_step, "us_doStep_without_reads": 1e6 * blind_step,
                     "fmu_size_kib": size})
        rows.append({"what": f"{backend} FMUs: paper scenario, {cosim_duration:g} s, co-simulation vs in-process",
                     "rtf_cosim": r_co.real_time_factor, "rtf_in_process": r_in.real_time_factor,
                     "cosim_over_in_process": r_co.wall_time / r_in.wall_time,
                     "export_and_load_s": t_co - r_co.wall_time})
    if {"native", "python"} <= set(rtf):
        rows.append({"what": "co-simulation: native FMUs over pythonfmu FMUs (RTF ratio)",
                     "ratio": rtf["native"] / rtf["python"]})
    return rows


def bench_system(duration: float = 3.0, repeats: int = 3) -> list[dict]:
    """The paper's system (``noisesel export-ssp``) in libcosim against the in-process native run with
    ``exchange = "jacobi"``, which it equals: real-time factors of the two, timed alternately in the same
    run, best of ``repeats`` (the export is timed once, and is not part of the libcosim figure)."""
    from noisesel.fmu import ssp
    from noisesel.sim.scenario import Scenario

    cfg = paper({"simulation.duration": duration})
    vcfg, name = ssp.system_config(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = ssp.export_ssp(cfg, Path(tmp) / "paper.ssp")
        export_s = time.perf_counter() - t0
        size = path.stat().st_size / 1e6
        best = {"in-process (native)": float("inf"), "libcosim (SSP)": float("inf")}
        for _ in range(repeats):
            best["in-process (native)"] = min(best["in-process (native)"], Scenario(vcfg).run(variant=name).wall_time)
            best["libcosim (SSP)"] = min(best["libcosim (SSP)"], ssp.run_libcosim(cfg, ssp=path).wall_time)
    base = best["in-process (native)"]
    return [{"engine": k, "wall_s": w, "rtf": duration / w, "slower_than_in_process": w / base,
             "ssp_mb": size, "export_s": export_s} for k, w in best.items()]
