"""An fmpy master that co-simulates the follower-controller FMUs with the Python plants.

The master is the simulator's own loop (:meth:`noisesel.sim.scenario.Scenario.run`)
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

from noisesel import signals as S
from noisesel.config.schema import Config
from noisesel.sim.follower import Message

__all__ = ["FMUGroup", "cosimulate", "export_all"]


class FMUGroup:
    """One follower-controller FMU behind the simulator's controller-group interface."""

    def __init__(self, fmu_path: Path, agent: int, n: int, m: int, h: float, *, instance_name: str | None = None,
                 logger=None):
        from fmpy import extract, read_model_description

        self.path = Path(fmu_path)
        self.agent, self.n, self.m, self.h = agent, n, m, h
        self.receivers = (agent - 1,)
        self.md = read_model_description(str(self.path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.unzipdir = extract(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave as Slave
        else:
            from fmpy.fmi2 import FMU2Slave as Slave
        self.fmu = Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                         modelIdentifier=self.md.coSimulation.modelIdentifier,
                         instanceName=instance_name or f"follower{agent}")
        names = {S.unindexed(name) for name in self.vr}
        self.neighbors = sorted({S.neighbor_of(name) for name in names if S.neighbor_of(name) is not None})
        #: message signals: the paper's four, then the estimator's own (from the FMU's variables)
        self.signals = tuple(sig.name for sig in S.MESSAGE) + tuple(sorted(
            {name.split(".")[1] for name in names if name.startswith("message.")} - {sig.name for sig in S.MESSAGE}))
        p = sum(1 for k in range(2 * m) if S.y(k) in self.vr) if not self.fmi3 else \
            next(int(v.start) for v in self.md.modelVariables if v.name == "p")

        def refs(scalar_names: list[str]) -> tuple[list[int], int]:
            """Value references of these scalars: FMI 2's one each; FMI 3's one per array, in the same order."""
            if not self.fmi3:
                return [self.vr[x] for x in scalar_names], len(scalar_names)
            arrays = list(dict.fromkeys(S.unindexed(x) for x in scalar_names))
            return [self.vr[a] for a in arrays], len(scalar_names)

        self._x_y = _Exchange(*refs([S.y(k) for k in range(p)]), self.fmi3)
        self._x_msg = _Exchange(*refs([S.message(f, k) for f in self.signals for k in range(m)]), self.fmi3)
        self._x_est = _Exchange(*refs([S.estimate(sig.name, k) for sig in S.ESTIMATE for k in range(m)]), self.fmi3)
        self._x_in = _Exchange(*refs([S.leader(sig.name, k) for sig in S.LEADER for k in range(m)] +
                                     [S.neighbor(j, f, k) for j in self.neighbors for f in self.signals
                                      for k in range(m)]), self.fmi3)
        self._x_out = _Exchange(*refs([S.tau(k) for k in range(m)] +
                                      [S.selection(j, k) for j in self.neighbors for k in range(m)]), self.fmi3)
        self._rows = np.array(self.neighbors, dtype=int) - 1
        self.t = 0.0
        heard: list[str] = []

        def keep(status, message):  # the FMU's errors at instantiate, for the message below
            if status in ("ERROR", "FATAL") and len(heard) < 8:
                heard.append(message)
            if logger is not None:
                logger(status, message)

        try:
            if self.fmi3:
                self._callbacks = _log3(keep)
                self.fmu.instantiate(loggingOn=logger is not None, logMessage=self._callbacks)
            else:
                self._callbacks = _callbacks(keep)
                self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logger is not None)
        except Exception:  # fmpy's bare Exception("Failed to instantiate model")
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            from noisesel.errors import ConfigError, Problem

            why = "; ".join(heard[:2]) or "it logged no reason"
            raise ConfigError(Problem("--fmu-dir", f"{self.path.name} cannot be instantiated: {why}")) from None

    # -- the controller-group interface used by Scenario.run
    def start(self, y0: np.ndarray, t0: float) -> None:
        self.t = t0
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=t0)
        else:
            self.fmu.setupExperiment(startTime=t0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.observe(y0, t0)

    def observe(self, y: np.ndarray, t: float) -> None:
        """Set the measurement ``y (1, p)`` of communication point ``t``."""
        self.t = t
        self._x_y.values[:] = y[0]
        self._x_y.set(self.fmu)

    def message(self) -> Message:
        """The agent's message at the current point (after the update with its measurement)."""
        v = self._x_msg.get(self.fmu).reshape(len(self.signals), 1, self.m)
        base = len(S.MESSAGE)
        return Message(*v[:base], extra=dict(zip(self.signals[base:], v[base:])))

    def estimate(self) -> np.ndarray:
        return self._x_est.get(self.fmu)[None, :]

    def set_inputs(self, inbox: Message, leader) -> None:
        """Set the neighbours' messages (rows of ``inbox``) and the leader's ``(q0, q̇0, q̈0)``."""
        vals, m3 = self._x_in.values, 3 * self.m
        vals[:m3] = np.concatenate(leader)
        if self.neighbors:  # (neighbour, signal, joint), the order of the neighbour variables
            vals[m3:] = np.stack([inbox.get(f)[self._rows] for f in self.signals], axis=1).ravel()
        self._x_in.set(self.fmu)

    def torque(self) -> np.ndarray:
        """τ ``(1, m)`` at the current point, and the selection weights it used (kept for :meth:`selection`)."""
        out = self._x_out.get(self.fmu)
        self._last_sel = out[self.m:].reshape(len(self.neighbors), self.m)
        return out[: self.m][None, :]

    def step(self, t: float) -> None:
        """doStep from communication point ``t`` over one sensor period."""
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=self.h)

    def act(self, inbox: Message, adjacency, b, leader, t: float) -> np.ndarray:
        self.set_inputs(inbox, leader)
        tau = self.torque()
        self.step(t)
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


class _Exchange:
    """One get/set exchange of Float64 values: its value references (FMI 2: one per scalar; FMI 3: one per
    array) and a value buffer, as ctypes arrays made once."""

    def __init__(self, vrs: list[int], nvalues: int, fmi3: bool = False) -> None:
        import ctypes

        self.n, self.nvalues, self.fmi3 = len(vrs), nvalues, fmi3
        self.vrs = (ctypes.c_uint * self.n)(*vrs)
        self.values = np.zeros(nvalues)
        self._ptr = self.values.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def set(self, fmu) -> None:
        if self.fmi3:
            fmu.fmi3SetFloat64(fmu.component, self.vrs, self.n, self._ptr, self.nvalues)
        else:
            fmu.fmi2SetReal(fmu.component, self.vrs, self.n, self._ptr)

    def get(self, fmu) -> np.ndarray:
        if self.fmi3:
            fmu.fmi3GetFloat64(fmu.component, self.vrs, self.n, self._ptr, self.nvalues)
        else:
            fmu.fmi2GetReal(fmu.component, self.vrs, self.n, self._ptr)
        return self.values.copy()


def _log3(logger):
    """An FMI 3 logMessage callback that passes every message to ``logger(status_name, message)``."""
    labels = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL"]

    def log(env, status, category, message):
        logger(labels[status] if 0 <= status < len(labels) else str(status), message.decode("utf-8", "replace"))

    return log


def _callbacks(logger):
    """fmpy callbacks that pass every FMU log message to ``logger(status_name, message)``."""
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    labels = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

    def log(component, instance, status, category, message):
        logger(labels[status], message.decode("utf-8", "replace"))

    # No fmpy.logging.addLoggerProxy here: that proxy keeps one process-wide logger, so a second
    # group's logger would receive the first one's messages, and a closed group's would dangle
    # (a crash at the next message of any FMU).  Both noisesel FMUs pass their messages
    # pre-formatted, with no variadic arguments.
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb


def export_all(cfg: Config, folder: Path, backend: str = "auto", fmi: int = 2) -> dict[int, Path]:
    """Export the FMU of every follower of ``cfg`` into ``folder`` (``backend`` and ``fmi`` as in ``export_fmu``)."""
    from noisesel.fmu.export import export_fmu

    return {a: export_fmu(cfg, a, folder, backend, fmi) for a in range(1, len(cfg.graph.leader) + 1)}


#: config keys the master alone uses: an FMU exported without them still serves a run that sets them
_MASTER_KEYS = ("robot.urdf", "robot.name", "simulation.duration", "simulation.seed", "simulation.initial_position",
                "simulation.plant_integrator", "simulation.plant_substeps", "simulation.variants",
                "simulation.engine", "simulation.exchange", "simulation.message_delay", "noise.process", "output")


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _check_exported(path: Path, cfg: Config, variant: str, agent: int) -> None:
    """Refuse an FMU of ``--fmu-dir`` that is unsafe to unpack, that holds another follower than
    ``agent``, or that was exported from other settings than this run's (its ``resources/config.toml``),
    naming the keys that differ: it would run its own settings under this run's name and config."""
    import json
    import tomllib
    import zipfile

    from noisesel.archives import check_archive
    from noisesel.errors import ConfigError, Problem

    check_archive(path, "--fmu-dir", "FMU")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            theirs = tomllib.loads(z.read("resources/config.toml").decode())
            native = z.read("resources/follower.txt").decode() if "resources/follower.txt" in names else ""
            meta = json.loads(z.read("resources/agent.json")) if "resources/agent.json" in names else {}
    except (OSError, KeyError, zipfile.BadZipFile, tomllib.TOMLDecodeError, UnicodeDecodeError,
            json.JSONDecodeError) as exc:
        raise ConfigError(Problem("--fmu-dir", f"{path} is not a noisesel follower FMU (no readable "
                                               f"resources/config.toml: {exc})")) from None
    try:
        from fmpy import read_model_description

        read_model_description(str(path), validate=False)
    except Exception as exc:  # lxml's and fmpy's errors alike: the importer must not see them as a traceback
        raise ConfigError(Problem("--fmu-dir", f"{path.name}: its modelDescription.xml cannot be read "
                                               f"({type(exc).__name__}: {str(exc)[:200]})")) from None
    lines = [ln.split() for ln in native.splitlines() if ln.startswith("agent ")]
    holds = lines[0][1] if lines and len(lines[0]) > 1 else meta.get("agent") if isinstance(meta, dict) else None
    if str(holds) != str(agent):
        raise ConfigError(Problem("--fmu-dir", f"{path.name} holds follower {holds}'s controller, not follower "
                                               f"{agent}'s; export it again with --agent {agent}"))
    feedthrough = [ln.split()[1:] for ln in native.splitlines() if ln.startswith("io.feedthrough ")]
    if feedthrough and float(feedthrough[0][0]) == 0.0:
        raise ConfigError(Problem("--fmu-dir", f"{path.name} was exported for an SSP system (noisesel export-ssp): "
                                               "its outputs come one step late, which this master's ordered "
                                               "exchange does not expect; export it with noisesel export-fmu"))

    def relevant(d: dict) -> dict:
        return {k: v for k, v in _flat(d).items()
                if not any(k == m or k.startswith(m + ".") for m in _MASTER_KEYS)}

    ours = relevant(cfg.model_dump(mode="json", exclude_none=True))
    theirs = relevant(theirs)
    differ = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
    if differ:
        shown = "; ".join(f"{k} = {theirs.get(k, '(unset)')!r} in the FMU, {ours.get(k, '(unset)')!r} here"
                          for k in differ[:3])
        more = f" (and {len(differ) - 3} more)" if len(differ) > 3 else ""
        raise ConfigError(Problem("--fmu-dir", f"{path.name} was exported from other settings than variant "
                                               f"{variant!r} of this run: {shown}{more}; export the FMUs again "
                                               "from this config (and variant), or leave out --fmu-dir"))


def cosimulate(cfg: Config, *, variants: Optional[list[str]] = None, fmu_dir: Optional[Path] = None,
               progress=None, backend: str = "auto", fmi: int = 2):
    """Co-simulate every variant: n FMUs (exported on the fly unless ``fmu_dir`` holds them) + Python plants.

    ``backend``: the FMUs exported on the fly are native (``"auto"`` when the config allows it,
    ``"native"``) or pythonfmu (``"python"``); ``fmi``: their FMI version, 2 or 3 (given FMUs are read
    as they are, either version).
    Returns a :class:`noisesel.sim.scenario.Results`, like :func:`noisesel.simulate`.
    """
    from noisesel.sim.scenario import Results, Scenario, _variant_config

    names = variants or cfg.variant_names() or ["base"]
    if fmu_dir is not None:  # every variant against the given FMUs, before anything runs
        for name in names:
            vcfg = _variant_config(cfg, name)
            for a in range(1, len(vcfg.graph.leader) + 1):
                path = Path(fmu_dir) / f"noisesel_follower{a}.fmu"
                if path.is_file():
                    _check_exported(path, vcfg, name, a)
    out = Results()
    for name in names:
        vcfg = _variant_config(cfg, name)
        with tempfile.TemporaryDirectory(prefix="noisesel_cosim_") as tmp:
            folder = Path(fmu_dir) if fmu_dir is not None else Path(tmp)
            n = len(vcfg.graph.leader)
            paths = {a: folder / f"noisesel_follower{a}.fmu" for a in range(1, n + 1)}
            if fmu_dir is None:
                paths = export_all(vcfg, folder, backend, fmi)
            missing = [str(p) for p in paths.values() if not p.is_file()]
            if missing:
                from noisesel.errors import ConfigError, Problem

                raise ConfigError(Problem("--fmu-dir", f"missing FMU(s): {', '.join(missing)}"))
            sc = Scenario(vcfg)
            groups: list = []
            try:
                for a in range(1, n + 1):   # one by one: an FMU that fails leaves the earlier ones closed
                    groups.append(FMUGroup(paths[a], a, sc.n, sc.m, sc.h, instance_name=f"{name}-follower{a}"))
                cb = (lambda ts, tw, _n=name: progress(_n, ts, tw)) if progress is not None else None
                out[name] = sc.run(variant=name, progress=cb, groups=groups)
            finally:
                for g in groups:
                    g.close()
    return out
