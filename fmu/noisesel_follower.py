"""FMI 2.0 co-simulation slave: one noisesel follower's complete controller.

This file is the FMU's source (pythonfmu).  It is a thin adapter: it owns a
``noisesel.sim.follower.FollowerController`` for one agent and calls the same
``observe`` / ``message`` / ``act`` steps as the in-process simulator.  Its
resources folder holds ``config.toml`` (the resolved scenario), the robot's
URDF and ``agent.json`` (which follower this FMU is).

It knows no component kind: the variable names come from
``noisesel.signals``, the message signals from the config's estimator, and the
tunable parameters from each component's declared fields
(``Component.fmu_parameters``).  Parameters take effect at
exitInitializationMode.

Timing, at each communication point t_k (see docs/fmu.md):

1. the master sets ``y[*]``; the message outputs then reflect the filter
   update with y_k (direct feedthrough);
2. the master sets the neighbours' messages and the leader's reference;
   ``tau[*]`` then reflects the control law at t_k (direct feedthrough);
3. ``doStep(t_k, h)`` propagates the filter to t_k+1 with tau_k held.

A master that skips the reads gets the same result: ``doStep`` computes
whatever is pending.  Inputs that are not finite make the computation fail:
``doStep`` then returns an error status and logs which inputs were bad.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

#: parameter of the core, not of a component: this agent's leader link b_i
LEADER_LINK = ("graph", "leader")


class NoiseselFollower(Fmi2Slave):
    author = "noisesel"
    description = ("noisesel follower controller: CD-UKF, online noise estimation, neighbour selection and "
                   "sliding-mode control for one follower")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from noisesel.config.build import load_robot
        from noisesel.config.loading import parse_config
        from noisesel.signals import message_signals
        from noisesel.sim.follower import build_follower

        res = Path(self.resources)
        meta = json.loads((res / "agent.json").read_text())
        self.modelName = meta["model_identifier"]
        self.agent = int(meta["agent"])            # 1-based
        self.neighbors = [int(j) for j in meta["neighbors"]]  # 1-based, every neighbour over the schedule
        self.cfg = parse_config(tomllib.loads((res / "config.toml").read_text()), source=res / "config.toml",
                                check=False)
        self.robot = load_robot(self.cfg)
        self.n = len(self.cfg.graph.leader)
        self.m = self.robot.nv
        self.h = float(self.cfg.noise.sensor_period)
        self.signals = message_signals(self.cfg)
        # the communication step must be the sensor period
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(self.cfg.simulation.duration),
                                                    step_size=self.h)
        self.units: dict[str, str] = {}
        self._arrays: dict[str, np.ndarray] = {}
        self._controller = build_follower(self.cfg, self.robot, receivers=[self.agent - 1])
        self.p = int(self._controller.estimator.p)   # measured channels
        self._declare()
        self._reset_runtime()

    # ------------------------------------------------------------ variables
    def _real(self, group: str, name: str, arr: np.ndarray, idx: int, causality, unit: str | None,
              description: str, variability=None) -> None:
        kw = dict(causality=causality, description=description,
                  getter=lambda a=arr, i=idx: float(a[i]),
                  setter=lambda v, a=arr, i=idx: a.__setitem__(i, v))
        if variability is not None:
            kw["variability"] = variability
        if causality in (Fmi2Causality.input, Fmi2Causality.parameter):
            kw["start"] = float(arr[idx])
        self.register_variable(Real(name, **kw), nested=False)
        if unit:
            self.units[name] = unit

    def _vector(self, group: str, names: list[str], causality, units, description: str) -> np.ndarray:
        arr = np.zeros(len(names))
        self._arrays[group] = arr
        for k, name in enumerate(names):
            unit = units[k] if isinstance(units, (list, tuple)) else units
            self._real(group, name, arr, k, causality, unit, f"{description}, component {k + 1}")
        return arr

    def _declare(self) -> None:
        from noisesel import signals as S

        m, p, IN, OUT = self.m, self.p, Fmi2Causality.input, Fmi2Causality.output
        self._vector("y", [S.y(k) for k in range(p)], IN, ["rad"] * m + ["rad/s"] * (p - m),
                     f"follower {self.agent}'s measurement [q; qd]")
        for sig in S.LEADER:
            self._vector(f"leader.{sig.name}", [S.leader(sig.name, k) for k in range(m)], IN, sig.unit,
                         sig.description)
        for j in self.neighbors:
            for sig in self.signals:
                self._vector(f"nbr{j}.{sig.name}", [S.neighbor(j, sig.name, k) for k in range(m)], IN, sig.unit,
                             f"neighbour {j}'s transmitted {sig.description}")
        self._vector("tau", [S.tau(k) for k in range(m)], OUT, "N.m", f"follower {self.agent}'s joint torque")
        for sig in self.signals:
            self._vector(f"msg.{sig.name}", [S.message(sig.name, k) for k in range(m)], OUT, sig.unit,
                         f"transmitted {sig.description}")
        for sig in S.ESTIMATE:
            self._vector(f"est.{sig.name}", [S.estimate(sig.name, k) for k in range(m)], OUT, sig.unit,
                         sig.description)
        for j in self.neighbors:
            self._vector(f"sel{j}", [S.selection(j, k) for k in range(m)], OUT, "1",
                         f"selection weight of neighbour {j} (eq. 16)")
        self._declare_parameters()

    def _declare_parameters(self) -> None:
        """Every component's tunable fields, plus this agent's leader link; values are this agent's."""
        from noisesel import signals as S
        from noisesel.components.registry import GROUPS

        i, n, m = self.agent - 1, self.n, self.m
        P, FIX = Fmi2Causality.parameter, Fmi2Variability.fixed
        #: (section, path) -> (tunable, array holding the agent's value(s))
        self._params: dict[tuple[str, str], tuple] = {}
        for section in GROUPS:
            comp = getattr(self.cfg, section)
            for tun in comp.fmu_parameters():
                full = comp.parameter_array(tun.path, n, m)
                arr = np.atleast_1d(np.array(full[i] if tun.per == "agent" else full, dtype=float))
                self._params[(section, tun.path)] = (tun, arr)
                names = ([S.parameter(section, tun.path, k) for k in range(m)] if tun.per == "joint"
                         else [S.parameter(section, tun.path)])
                for k, name in enumerate(names):
                    if tun.integer:
                        self.register_variable(Integer(name, causality=P, variability=FIX, start=int(arr[k]),
                                                       description=tun.description,
                                                       getter=lambda a=arr, kk=k: int(a[kk]),
                                                       setter=lambda v, a=arr, kk=k: a.__setitem__(kk, v)),
                                               nested=False)
                    else:
                        self._real("param", name, arr, k, P, tun.unit, tun.description, variability=FIX)
        self._leader_link = np.array([float(self.cfg.graph.leader[i])])
        self._real("param", S.parameter(*LEADER_LINK), self._leader_link, 0, P, "1",
                   f"leader link b_{self.agent}", variability=FIX)

    # ------------------------------------------------------------ runtime
    def _reset_runtime(self) -> None:
        self._k = 0                 # index of the current communication point
        self._base = None           # FollowerState before this point's observe (None before the first)
        self._observed = None       # after observe
        self._acted = None          # after act (filter propagated)
        self._dirty_y = True
        self._dirty_act = True
        self._error = None
        self._t = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t = float(start_time)

    def exit_initialization_mode(self):
        self._build()

    def _build(self) -> None:
        """Apply the parameters (only the agent's own entries change) and build the controller."""
        from noisesel.config.build import build_graph
        from noisesel.config.loading import parse_config
        from noisesel.sim.follower import build_follower

        i = self.agent - 1
        data = self.cfg.model_dump(mode="python")
        for section in {s for s, _ in self._params}:
            comp = getattr(self.cfg, section)
            values = {path: (arr if tun.per == "joint" else arr[0])
                      for (sec, path), (tun, arr) in self._params.items() if sec == section}
            data[section] = comp.with_parameters(values, agent=i, n=self.n, m=self.m).model_dump(mode="python")
        data["graph"]["leader"][i] = float(self._leader_link[0])
        cfg = parse_config(data, source=self.cfg.source, check=True)   # a bad value: ConfigError, fmi2Error
        self._controller = build_follower(cfg, self.robot, receivers=[i])
        self._graph = build_graph(cfg)
        self._b = np.array([float(cfg.graph.leader[i])])

    def _check_finite(self, groups) -> bool:
        bad = [g for g in groups if not np.all(np.isfinite(self._arrays[g]))]
        if bad:
            self._error = f"follower {self.agent}: inputs are not finite at t = {self._t:g} s: {', '.join(bad)}"
            return False
        return True

    def _ensure_observed(self) -> bool:
        if not self._dirty_y:
            return self._error is None
        self._dirty_y, self._dirty_act = False, True
        self._error = None
        if not self._check_finite(["y"]):
            return False
        y = self._arrays["y"][None, :].copy()
        c = self._controller
        # steps never modify the state they are given, so recomputing this point from _base is safe
        try:
            self._observed = c.start(y, self._t) if self._base is None else c.observe(self._base, y, self._t)
        except Exception as exc:  # a numerical failure must not take the host down
            self._error = f"follower {self.agent}: filter update failed at t = {self._t:g} s: {exc}"
            return False
        msg = c.message(self._observed)
        for sig in self.signals:
            self._arrays[f"msg.{sig.name}"][:] = msg.get(sig.name)[0]
        mean = self._observed.est.mean[0]
        self._arrays["est.q"][:] = mean[: self.m]
        self._arrays["est.qd"][:] = mean[self.m: 2 * self.m]
        return True

    def _ensure_acted(self) -> bool:
        if not self._ensure_observed():
            return False
        if not self._dirty_act:
            return self._error is None
        self._dirty_act = False
        groups = ["leader.q", "leader.qd", "leader.qdd"] + [f"nbr{j}.{s.name}" for j in self.neighbors
                                                            for s in self.signals]
        if not self._check_finite(groups):
            return False
        from noisesel.sim.follower import Message

        n, m, i = self.n, self.m, self.agent - 1
        c = self._controller
        inbox = Message.zeros(n, m, c.extra_signals)
        inbox.assign([i], c.message(self._observed))
        for j in self.neighbors:
            for sig in self.signals:
                inbox.get(sig.name)[j - 1] = self._arrays[f"nbr{j}.{sig.name}"]
        A = self._graph.at(self._t)
        leader = tuple(self._arrays[f"leader.{f}"].copy() for f in ("q", "qd", "qdd"))
        try:
            self._acted, tau = c.act(self._observed, inbox, A[i : i + 1], self._b, leader, self._t)
        except Exception as exc:
            self._error = f"follower {self.agent}: control step failed at t = {self._t:g} s: {exc}"
            return False
        self._arrays["tau"][:] = tau[0]
        for j in self.neighbors:
            self._arrays[f"sel{j}"][:] = self._acted.omega[0, j - 1]
        return True

    # ------------------------------------------------------------ FMI calls
    def set_real(self, vrs, values):
        from noisesel import signals as S

        super().set_real(vrs, values)
        for vr in vrs:
            name = self.vars[vr].name
            if S.is_measurement(name):
                self._dirty_y = True
                self._dirty_act = True
            elif S.is_reference(name):
                self._dirty_act = True

    def get_real(self, vrs):
        from noisesel import signals as S

        names = [self.vars[vr].name for vr in vrs]
        if self._initialized():
            if any(S.after_control(nm) for nm in names):
                self._ensure_acted()
            elif any(S.after_update(nm) for nm in names):
                self._ensure_observed()
        return super().get_real(vrs)

    def _initialized(self) -> bool:
        return getattr(self, "_graph", None) is not None

    def do_step(self, current_time, step_size):
        self._t = float(current_time)
        if not self._ensure_acted():
            self.log(self._error or "step failed", Fmi2Status.error)
            # stay at this communication point: the master may fix the inputs and retry
            self._dirty_y = self._dirty_act = True
            return False
        self._base = self._acted
        self._observed = self._acted = None
        self._k += 1
        self._t = float(current_time) + float(step_size)
        self._dirty_y = self._dirty_act = True
        return True

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        blob = {"k": self._k, "t": self._t, "base": self._base, "observed": self._observed, "acted": self._acted,
                "dirty": (self._dirty_y, self._dirty_act), "error": self._error,
                "arrays": {g: a.copy() for g, a in self._arrays.items()}}
        from noisesel import datacodec

        # data only (noisesel.datacodec): the importer hands these bytes back, and may have crafted them
        state["__noisesel__"] = datacodec.encode(blob)
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        from noisesel import datacodec

        try:
            blob = datacodec.decode(state.pop("__noisesel__"))
            if not isinstance(blob, dict) or set(blob) != {"k", "t", "base", "observed", "acted", "dirty", "error",
                                                           "arrays"} or set(blob["arrays"]) != set(self._arrays):
                raise ValueError("not this FMU's state")
            for g, a in blob["arrays"].items():
                if not isinstance(a, np.ndarray) or a.shape != self._arrays[g].shape:
                    raise ValueError(f"the state's {g} has the wrong shape")
        except (KeyError, TypeError, ValueError) as exc:
            raise RuntimeError(f"fmi2SetFMUstate: a state this FMU did not write ({exc})") from None
        for g, a in blob["arrays"].items():
            self._arrays[g][:] = a
        self._k, self._t = blob["k"], blob["t"]
        self._base, self._observed, self._acted = blob["base"], blob["observed"], blob["acted"]
        self._dirty_y, self._dirty_act = blob["dirty"]
        self._error = blob["error"]
        super()._set_fmu_state(state)
