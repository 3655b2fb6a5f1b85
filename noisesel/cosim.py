"""An fmpy master that co-simulates the follower-controller FMUs with the Python plants.

The master is the simulator's own loop (:meth:`noisesel.sim.Scenario.run`)
with one :class:`FMUGroup` per follower in place of the in-process
controller.  The plants, sensors, leader and recording are the same code,
so a co-simulation and an in-process run differ only in where the
controller runs.

Order of exchange at each communication point t_k (the sensor period):

1. for every FMU: set ``y[*]`` (its measurement at t_k), read its message
   outputs (``message.*``), which already reflect the update with y_k;
2. for every FMU: set its neighbours' messages of step 1 and the leader's
   q0, q̇0, q̈0 at t_k, read ``tau[*]``;
3. for every FMU: ``doStep(t_k, h)``; then the master integrates the plants
   over [t_k, t_k+1] with the torques of step 2.

Messages therefore travel without delay, exactly as in the in-process
simulator (Assumption 1).  A master that instead exchanged outputs only after
``doStep`` would add one sensor period of delay.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Optional

import numpy as np

from .config import Config
from .follower import MESSAGE_FIELDS, Message

__all__ = ["FMUGroup", "cosimulate", "export_all"]


class FMUGroup:
    """One follower-controller FMU behind the simulator's controller-group interface."""

    def __init__(self, fmu_path: Path, agent: int, n: int, m: int, h: float, *, instance_name: str | None = None,
                 logger=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(fmu_path)
        self.agent, self.n, self.m, self.h = agent, n, m, h
        self.receivers = (agent - 1,)
        self.md = read_model_description(str(self.path))
        self.unzipdir = extract(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name or f"follower{agent}")
        self.neighbors = sorted({int(name[len("neighbor"):].split(".")[0]) for name in self.vr
                                 if name.startswith("neighbor")})
        p = sum(1 for name in self.vr if name.startswith("y["))
        self._y = [self.vr[f"y[{k + 1}]"] for k in range(p)]
        self._lead = [self.vr[f"leader.{f}[{k + 1}]"] for f in ("q", "qd", "qdd") for k in range(m)]
        self._nbr = [self.vr[f"neighbor{j}.{f}[{k + 1}]"] for j in self.neighbors for f in MESSAGE_FIELDS
                     for k in range(m)]
        self._msg = [self.vr[f"message.{f}[{k + 1}]"] for f in MESSAGE_FIELDS for k in range(m)]
        self._est = [self.vr[f"estimate.{f}[{k + 1}]"] for f in ("q", "qd") for k in range(m)]
        self._tau = [self.vr[f"tau[{k + 1}]"] for k in range(m)]
        self._sel = [self.vr[f"neighbor{j}.selection[{k + 1}]"] for j in self.neighbors for k in range(m)]
        self.t = 0.0
        self._callbacks = _callbacks(logger) if logger is not None else None
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logger is not None)

    # -- the controller-group interface used by Scenario.run
    def start(self, y0: np.ndarray, t0: float) -> None:
        self.t = t0
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.observe(y0, t0)

    def observe(self, y: np.ndarray, t: float) -> None:
        self.t = t
        self.fmu.setReal(self._y, list(map(float, y[0])))

    def message(self) -> Message:
        v = np.array(self.fmu.getReal(self._msg)).reshape(len(MESSAGE_FIELDS), 1, self.m)
        return Message(*v)

    def estimate(self) -> np.ndarray:
        return np.array(self.fmu.getReal(self._est))[None, :]

    def act(self, inbox: Message, adjacency, b, leader, t: float) -> np.ndarray:
        vals = list(np.concatenate(leader))
        for j in self.neighbors:
            for f in MESSAGE_FIELDS:
                vals += list(getattr(inbox, f)[j - 1])
        self.fmu.setReal(self._lead + self._nbr, vals)
        out = np.array(self.fmu.getReal(self._tau + self._sel))  # tau_k and the selection it used
        tau = out[: self.m][None, :]
        self._last_sel = out[self.m:].reshape(len(self.neighbors), self.m)
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=self.h)
        return tau

    def selection(self) -> np.ndarray:
        """The selection weights read with the last torque (reading after doStep would recompute)."""
        out = np.ones((1, self.n, self.m))
        for r, j in enumerate(self.neighbors):
            out[0, j - 1] = self._last_sel[r]
        return out

    def close(self) -> None:
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
            shutil.rmtree(self.unzipdir, ignore_errors=True)


def _callbacks(logger):
    """fmpy callbacks that pass every FMU log message to ``logger(status_name, message)``."""
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.fmi1 import calloc, free

    labels = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

    def log(component, instance, status, category, message):
        logger(labels[status], message.decode("utf-8", "replace"))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy
        from ctypes import byref

        addLoggerProxy(byref(cb))
    except Exception:  # pragma: no cover - formatting proxy is optional
        pass
    return cb


def export_all(cfg: Config, folder: Path) -> dict[int, Path]:
    """Export the FMU of every follower of ``cfg`` into ``folder``."""
    from .fmu_export import export_fmu

    return {a: export_fmu(cfg, a, folder) for a in range(1, len(cfg.graph.leader) + 1)}


def cosimulate(cfg: Config, *, variants: Optional[list[str]] = None, fmu_dir: Optional[Path] = None,
               progress=None):
    """Co-simulate every variant: n FMUs (exported on the fly unless ``fmu_dir`` holds them) + Python plants.

    Returns a :class:`noisesel.sim.Results`, like :func:`noisesel.simulate`.
    """
    from .sim import Results, Scenario, _variant_config

    names = variants or cfg.variant_names() or ["base"]
    out = Results()
    for name in names:
        vcfg = _variant_config(cfg, name)
        with tempfile.TemporaryDirectory(prefix="noisesel_cosim_") as tmp:
            folder = Path(fmu_dir) if fmu_dir is not None else Path(tmp)
            n = len(vcfg.graph.leader)
            paths = {a: folder / f"noisesel_follower{a}.fmu" for a in range(1, n + 1)}
            if fmu_dir is None:
                paths = export_all(vcfg, folder)
            missing = [str(p) for p in paths.values() if not p.is_file()]
            if missing:
                from .errors import ConfigError, Problem

                raise ConfigError(Problem("--fmu-dir", f"missing FMU(s): {', '.join(missing)}"))
            sc = Scenario(vcfg)
            groups = [FMUGroup(paths[a], a, sc.n, sc.m, sc.h, instance_name=f"{name}-follower{a}")
                      for a in range(1, n + 1)]
            try:
                cb = (lambda ts, tw, _n=name: progress(_n, ts, tw)) if progress is not None else None
                out[name] = sc.run(variant=name, progress=cb, groups=groups)
            finally:
                for g in groups:
                    g.close()
    return out
