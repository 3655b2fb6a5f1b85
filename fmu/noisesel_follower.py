"""FMI 2.0 co-simulation slave: one noisesel follower's complete controller.

This file is the FMU's source (pythonfmu).  It is a thin adapter: it owns a
``noisesel.follower.FollowerController`` for one agent and calls the same
``observe`` / ``message`` / ``act`` steps as the in-process simulator.  Its
resources folder holds ``config.toml`` (the resolved scenario), the robot's
URDF and ``agent.json`` (which follower this FMU is).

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

import base64
import json
import pickle
import tomllib
from pathlib import Path

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

_UNITS_Q = ("rad", "rad/s", "rad/s2")


class NoiseselFollower(Fmi2Slave):
    author = "noisesel"
    description = ("noisesel follower controller: CD-UKF, online inverse-Wishart noise estimation, "
                   "noise-level neighbour selection and NTSM control for one follower")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from noisesel.config import load_robot, parse_config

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
        # the communication step must be the sensor period
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(self.cfg.simulation.duration),
                                                    step_size=self.h)
        self.units: dict[str, str] = {}
        self.groups: dict[str, list[int]] = {}     # group name -> value references
        self._arrays: dict[str, np.ndarray] = {}
        self._declare()
        self._controller = None
        self._reset_runtime()

    # ------------------------------------------------------------ variables
    def _real(self, group: str, name: str, arr: np.ndarray, idx: int, causality, unit: str | None,
              description: str, variability=None, start=None) -> None:
        kw = dict(causality=causality, description=description,
                  getter=lambda a=arr, i=idx: float(a[i]),
                  setter=lambda v, a=arr, i=idx: a.__setitem__(i, v))
        if variability is not None:
            kw["variability"] = variability
        if start is not None or causality in (Fmi2Causality.input, Fmi2Causality.parameter):
            kw["start"] = float(arr[idx]) if start is None else start
        var = Real(name, **kw)
        self.register_variable(var, nested=False)
        self.groups.setdefault(group, []).append(var.value_reference)
        if unit:
            self.units[name] = unit

    def _vector(self, group: str, prefix: str, size: int, causality, units, description: str) -> np.ndarray:
        arr = np.zeros(size)
        self._arrays[group] = arr
        for k in range(size):
            unit = units[k] if isinstance(units, (list, tuple)) else units
            self._real(group, f"{prefix}[{k + 1}]", arr, k, causality, unit, f"{description}, component {k + 1}")
        return arr

    def _declare(self) -> None:
        m, IN, OUT = self.m, Fmi2Causality.input, Fmi2Causality.output
        p = 2 * m if self.cfg.estimator.ukf.measure == "full" else m
        y_units = ["rad"] * m + ["rad/s"] * (p - m)
        self._vector("y", "y", p, IN, y_units, f"follower {self.agent}'s measurement [q; qd]")
        self._vector("q0", "leader.q", m, IN, "rad", "leader position q0")
        self._vector("qd0", "leader.qd", m, IN, "rad/s", "leader velocity qd0")
        self._vector("qdd0", "leader.qdd", m, IN, "rad/s2", "leader acceleration qdd0")
        for j in self.neighbors:
            for f, unit, what in (("q", "rad", "position"), ("qd", "rad/s", "velocity"),
                                  ("qdd_hat", "rad/s2", "estimated acceleration"),
                                  ("noise_level", "rad2", "noise level omega")):
                self._vector(f"nbr{j}.{f}", f"neighbor{j}.{f}", m, IN, unit,
                             f"neighbour {j}'s transmitted {what}")
        self._vector("tau", "tau", m, OUT, "N.m", f"follower {self.agent}'s joint torque")
        for f, unit, what in (("q", "rad", "position"), ("qd", "rad/s", "velocity"),
                              ("qdd_hat", "rad/s2", "estimated acceleration"),
                              ("noise_level", "rad2", "noise level omega (eq. 15)")):
            self._vector(f"msg.{f}", f"message.{f}", m, OUT, unit, f"transmitted {what}")
        self._vector("est.q", "estimate.q", m, OUT, "rad", "filter estimate of q")
        self._vector("est.qd", "estimate.qd", m, OUT, "rad/s", "filter estimate of qd")
        for j in self.neighbors:
            self._vector(f"sel{j}", f"neighbor{j}.selection", m, OUT, "1",
                         f"selection weight of neighbour {j} (eq. 16)")
        self._declare_parameters()

    def _declare_parameters(self) -> None:
        i = self.agent - 1
        ctl, sel, est = self.cfg.controller, self.cfg.selection, self.cfg.estimator
        P, FIX = Fmi2Causality.parameter, Fmi2Variability.fixed
        self._params: dict[str, tuple[str, np.ndarray]] = {}

        def param(name, key, value, unit, description):
            arr = np.array([float(value)])
            self._params[name] = (key, arr)
            self._real("param", name, arr, 0, P, unit, description, variability=FIX)

        def per_agent(v):
            a = np.asarray(v, dtype=float)
            return float(a) if a.ndim == 0 else float(a[i])

        if ctl.kind == "ntsm":
            param("alpha", "controller.alpha", ctl.alphas(self.n)[i], None, "NTSM exponent alpha = p/q (eq. 20)")
            param("beta", "controller.beta", per_agent(ctl.beta), None, "NTSM gain beta (eq. 20)")
            param("kappa", "controller.kappa", per_agent(ctl.kappa), "rad/s2", "switching gain kappa (eq. 21)")
            param("bae_scale", "controller.bae_scale", ctl.bae_scale, None, "multiplier of B^ae")
            param("boundary_layer", "controller.boundary_layer", ctl.boundary_layer, None,
                  "boundary layer phi of sat(s/phi); 0 = sgn")
        if sel.kind == "noise-threshold":
            xi = np.broadcast_to(np.asarray(sel.xi, dtype=float), (self.m,))
            for k in range(self.m):
                param(f"xi[{k + 1}]", f"selection.xi[{k}]", xi[k], "rad2", f"noise threshold xi, joint {k + 1}")
            param("T_ns", "selection.period", sel.period, "s", "selection update period T_ns")
        if hasattr(est, "p"):
            param("p", "estimator.p", est.p, None, "constant p of the inverse-Wishart mode (eq. 15)")
            param("prior_shape", "estimator.prior_shape", est.prior_shape, None, "prior shape epsilon_0 (eq. 11)")
            param("ukf.mu", "estimator.ukf.mu", est.ukf.mu, None, "UKF spread mu (eq. 5)")
            param("ukf.kappa", "estimator.ukf.kappa", est.ukf.kappa, None, "UKF varkappa (eq. 5)")
            param("ukf.varsigma", "estimator.ukf.varsigma", est.ukf.varsigma, None, "UKF varsigma (eq. 5)")
        if hasattr(est, "window"):
            self.window = int(est.window)
            self.register_variable(Integer("window", causality=P, variability=FIX, start=self.window,
                                           description="inverse-Wishart window N (samples)"), nested=False)
        self.leader_link = float(self.cfg.graph.leader[i])
        param("b", "graph.leader", self.leader_link, None, f"leader link b_{self.agent}")

    # ------------------------------------------------------------ runtime
    def _reset_runtime(self) -> None:
        self._k = 0                 # index of the current communication point
        self._base = None           # FollowerState before this point's observe (None before the first)
        self._observed = None       # after observe
        self._acted = None          # after act (filter propagated)
        self._dirty_y = True
        self._dirty_act = True
        self._error = None
        self._used_base = False
        self._t = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t = float(start_time)

    def exit_initialization_mode(self):
        self._build()

    def _build(self) -> None:
        from noisesel.config import build_graph, with_overrides
        from noisesel.sim import build_follower

        overrides = {}
        for name, (key, arr) in self._params.items():
            overrides.update(self._override(key, float(arr[0])))
        if hasattr(self, "window"):
            overrides["estimator.window"] = int(self.window)
        cfg = with_overrides(self.cfg, overrides) if overrides else self.cfg
        self._controller = build_follower(cfg, self.robot, receivers=[self.agent - 1])
        self._graph = build_graph(cfg)

    def _override(self, key: str, value: float) -> dict:
        """A dotted override that changes only this agent's entry of a per-agent value."""
        i = self.agent - 1
        if key.startswith("selection.xi["):
            k = int(key[len("selection.xi["):-1])
            xi = np.broadcast_to(np.asarray(self.cfg.selection.xi, dtype=float), (self.m,)).copy()
            if xi[k] == value:
                return {}
            xi[k] = value
            return {"selection.xi": xi.tolist()}
        current = self.cfg
        for part in key.split("."):
            current = getattr(current, part)
        if key == "controller.alpha":
            vals = list(self.cfg.controller.alphas(self.n))
            if abs(vals[i] - value) < 1e-15:
                return {}
            from fractions import Fraction

            vals = [str(Fraction(v).limit_denominator(99)) for v in vals]
            vals[i] = str(Fraction(value).limit_denominator(99))
            return {key: vals}
        if key in ("controller.beta", "controller.kappa", "graph.leader"):
            arr = np.broadcast_to(np.asarray(current, dtype=float), (self.n,)).copy()
            if arr[i] == value:
                return {}
            arr[i] = value
            return {key: arr.tolist()}
        return {} if current == value else {key: value}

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
        # the controller's steps consume their input state: recomputing this point (new inputs after a
        # read) must start again from an untouched copy of the state before the update
        base = self._base
        if base is not None and self._used_base:
            base = base.copy()
        try:
            self._observed = c.start(y, self._t) if base is None else c.observe(base, y, self._t)
            self._used_base = True
        except Exception as exc:  # a numerical failure must not take the host down
            self._error = f"follower {self.agent}: filter update failed at t = {self._t:g} s: {exc}"
            return False
        msg = c.message(self._observed)
        for f in ("q", "qd", "qdd_hat", "noise_level"):
            self._arrays[f"msg.{f}"][:] = getattr(msg, f)[0]
        mean = self._observed.est.mean[0]
        self._arrays["est.q"][:] = mean[: self.m]
        self._arrays["est.qd"][:] = mean[self.m:]
        return True

    def _ensure_acted(self) -> bool:
        if not self._ensure_observed():
            return False
        if not self._dirty_act:
            return self._error is None
        self._dirty_act = False
        groups = ["q0", "qd0", "qdd0"] + [f"nbr{j}.{f}" for j in self.neighbors
                                          for f in ("q", "qd", "qdd_hat", "noise_level")]
        if not self._check_finite(groups):
            return False
        from noisesel.follower import Message

        n, m, i = self.n, self.m, self.agent - 1
        inbox = Message.zeros(n, m)
        own = self._controller.message(self._observed)
        for f in ("q", "qd", "qdd_hat", "noise_level"):
            getattr(inbox, f)[i] = getattr(own, f)[0]
            for j in self.neighbors:
                getattr(inbox, f)[j - 1] = self._arrays[f"nbr{j}.{f}"]
        A = self._graph.at(self._t)
        b = np.array([float(self._params["b"][1][0])])
        leader = (self._arrays["q0"].copy(), self._arrays["qd0"].copy(), self._arrays["qdd0"].copy())
        try:
            self._acted, tau = self._controller.act(self._observed, inbox, A[i : i + 1], b, leader, self._t)
        except Exception as exc:
            self._error = f"follower {self.agent}: control step failed at t = {self._t:g} s: {exc}"
            return False
        self._arrays["tau"][:] = tau[0]
        for j in self.neighbors:
            self._arrays[f"sel{j}"][:] = self._acted.omega[0, j - 1]
        return True

    # ------------------------------------------------------------ FMI calls
    def set_real(self, vrs, values):
        super().set_real(vrs, values)
        for vr in vrs:
            name = self.vars[vr].name
            if name.startswith("y["):
                self._dirty_y = True
                self._dirty_act = True
            elif name.startswith(("leader.", "neighbor")):
                self._dirty_act = True

    def get_real(self, vrs):
        names = [self.vars[vr].name for vr in vrs]
        if self._controller is not None:
            if any(nm.startswith("tau[") or ".selection[" in nm for nm in names):
                self._ensure_acted()
            elif any(nm.startswith(("message.", "estimate.")) for nm in names):
                self._ensure_observed()
        return super().get_real(vrs)

    def do_step(self, current_time, step_size):
        self._t = float(current_time)
        if not self._ensure_acted():
            self.log(self._error or "step failed", Fmi2Status.error)
            # stay at this communication point: the master may fix the inputs and retry
            self._dirty_y = self._dirty_act = True
            return False
        self._base = self._acted
        self._used_base = False
        self._observed = self._acted = None
        self._k += 1
        self._t = float(current_time) + float(step_size)
        self._dirty_y = self._dirty_act = True
        return True

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        blob = {"k": self._k, "t": self._t, "base": self._base, "observed": self._observed, "acted": self._acted,
                "dirty": (self._dirty_y, self._dirty_act), "used_base": self._used_base, "error": self._error,
                "arrays": {g: a.copy() for g, a in self._arrays.items()}}
        state["__noisesel__"] = base64.b64encode(pickle.dumps(blob)).decode("ascii")
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        blob = pickle.loads(base64.b64decode(state.pop("__noisesel__")))
        for g, a in blob["arrays"].items():
            self._arrays[g][:] = a
        self._k, self._t = blob["k"], blob["t"]
        self._base, self._observed, self._acted = blob["base"], blob["observed"], blob["acted"]
        self._dirty_y, self._dirty_act = blob["dirty"]
        self._used_base = blob.get("used_base", True)
        self._error = blob["error"]
        for name, value in state.items():  # parameters (values equal to the arrays above)
            if name == "window":
                self.window = int(value)
