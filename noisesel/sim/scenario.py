"""The in-process multi-agent simulator.

One run couples ``n`` true plants (Pinocchio dynamics, zero-order-hold
torques), their sensors (Gaussian noise on a piecewise-constant schedule),
the leader and one :class:`~noisesel.sim.follower.FollowerController` batched
over all followers.  See :mod:`noisesel.sim.follower` for the order of events
at each sensor instant.

Randomness: every random quantity comes from its own stream, seeded by the
scenario's seed and keyed by (purpose, agent).  So the same seed gives
bit-identical results, adding an agent does not change the others' noise,
and the variants of a scenario share their noise realisations.
"""

from __future__ import annotations

import builtins
import collections
import time
import warnings
from typing import Callable, Iterable, Optional

import numpy as np

from noisesel.components.base import BuildContext
from noisesel.config.build import build_graph, load_robot, noise_variances
from noisesel.config.schema import Config
from noisesel.errors import DivergenceError, EffortWarning, NumericalWarning, SelectionWarning
from noisesel.model.graph import CutLog
from noisesel.model.plant import Plant
from noisesel.sim.follower import FollowerController, Message, build_follower
from noisesel.sim.results import MAX_LINK_AGENTS, Results, SimulationResult, check_finite
from noisesel.sim.streams import Inputs, initial_uniforms

__all__ = ["SimulationResult", "Results", "Scenario", "LocalGroup", "build_follower", "simulate", "noise_variances",
           "MAX_LINK_AGENTS"]

#: default half-width (rad) of the initial positions around the leader's start
DEFAULT_SPREAD = 0.2


class LocalGroup:
    """An in-process :class:`~noisesel.sim.follower.FollowerController` with its state.

    This is the interface the simulation loop drives; the co-simulation
    provides the same methods backed by an FMU.
    """

    def __init__(self, controller: FollowerController) -> None:
        self.controller = controller
        self.receivers = controller.receivers
        self.state = None

    def start(self, y0: np.ndarray, t0: float) -> None:
        self.state = self.controller.start(y0, t0)

    def observe(self, y: np.ndarray, t: float) -> None:
        self.state = self.controller.observe(self.state, y, t)

    def message(self):
        return self.controller.message(self.state)

    def estimate(self) -> np.ndarray:
        """The receivers' current filter mean ``(r, L)``."""
        return self.state.est.mean

    def act(self, inbox, adjacency, b, leader, t) -> np.ndarray:
        self.state, tau = self.controller.act(self.state, inbox, adjacency, b, leader, t)
        return tau

    def selection(self) -> np.ndarray:
        """The selection weights Ω held by the receivers, ``(r, n, m)``."""
        return self.state.omega

    def sliding(self) -> Optional[np.ndarray]:
        """The receivers' sliding variable s of the last control step ``(r, m)``, if the controller reports it."""
        return self.state.diagnostics.get("s")


class Scenario:
    """Everything one run needs, built once from a validated config."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.robot = load_robot(cfg)
        self.graph = build_graph(cfg)
        self.n, self.m = self.graph.n, self.robot.nv
        self.h = cfg.noise.sensor_period
        self.follower = build_follower(cfg, self.robot)
        ctx = BuildContext(self.robot, self.n, self.h)
        self.leader = cfg.leader.build(ctx)
        self.noise_times, self.noise_R = noise_variances(cfg, self.n, self.m)
        #: per noise phase, the variances of [q, q̇] (the velocity's scaled by velocity_factor)
        self.var_phase = [np.concatenate([R, cfg.noise.velocity_factor * R], axis=1) for R in self.noise_R]
        proc = np.asarray(cfg.noise.process, dtype=float)
        self.process_density = np.broadcast_to(proc, (2 * self.m,)).copy()
        self.p = self.follower.estimator.p
        self.steps = int(round(cfg.simulation.duration / self.h))

    def faults(self, extra: int = 0):
        """The run's :class:`~noisesel.sim.faults.Faults` over its steps (and ``extra`` more)."""
        from noisesel.sim.faults import Faults

        return Faults(self.cfg.faults, self.n, self.m, self.h, self.cfg.simulation.seed, self.steps + extra)

    def engine(self) -> tuple[str, str]:
        """``(engine, why)``: the engine this scenario runs on (``simulation.engine``), and why, if not native."""
        from noisesel.errors import ConfigError, Problem
        from noisesel.sim.native import unsupported

        choice = self.cfg.simulation.engine
        if choice == "python":
            return "python", "simulation.engine = 'python'"
        reason = unsupported(self)
        if reason is None:
            return "native", ""
        if choice == "native":
            raise ConfigError(Problem("simulation.engine", f"'native' is not possible: {reason}"))
        return "python", reason

    def initial_positions(self) -> np.ndarray:
        """Uniform initial positions in the configured ranges, one stream per agent, ``(n, m)``.

        Unset ranges default to the leader's initial position ± :data:`DEFAULT_SPREAD`
        rad per joint, within the URDF limits: the followers start near the task,
        whatever the robot.
        """
        rng_ranges = self.cfg.simulation.initial_position
        if rng_ranges is None:
            q0 = np.asarray(self.leader(0.0)[0], dtype=float)
            lower = np.nan_to_num(self.robot.limits.lower, neginf=-np.inf)
            upper = np.nan_to_num(self.robot.limits.upper, posinf=np.inf)
            lo = np.clip(q0 - DEFAULT_SPREAD, lower, upper)
            hi = np.clip(q0 + DEFAULT_SPREAD, lower, upper)
        else:
            lo, hi = np.array(rng_ranges, dtype=float).T
        u = initial_uniforms(self.cfg.simulation.seed, self.n, self.m)   # the STREAM_INITIAL stream, step 0
        return lo + (hi - lo) * u

    def variances_at(self, t: float) -> np.ndarray:
        """True measurement-noise variances of ``[q, q̇]`` at ``t``, ``(n, 2m)``."""
        return self.var_phase[int(np.searchsorted(self.noise_times, t, side="right") - 1)]

    def run(self, variant: str = "base", progress: Optional[Callable[[float, float], None]] = None,
            decimation: Optional[int] = None, groups: Optional[list] = None) -> SimulationResult:
        """Simulate the scenario (see :meth:`_run`), grouping its numerical warnings.

        Every :class:`~noisesel.errors.NumericalWarning` of the run is recorded and
        re-issued at its end as one warning per agent and kind of event; the groups
        are also the result's ``numerical_events``.  A :class:`DivergenceError`
        carries the groups recorded until it (``events``), earliest first.
        """
        from noisesel.sim.diagnostics import capture_numerical

        cap = capture_numerical()
        engine, reason = self.engine() if groups is None else ("python", "external controller groups")
        cuts = CutLog(self.graph.b, self.m)
        try:
            with cap:
                if engine == "native":
                    from noisesel.sim.native import run_native

                    res = run_native(self, variant, progress, decimation, threads=self.robot.threads, cuts=cuts)
                else:
                    res = self._run(variant, progress, decimation, groups, cuts=cuts)
        except DivergenceError as exc:
            exc.events = cap.events
            exc.selection_cuts = tuple(cuts.events)
            exc.variant = variant
            _warn_cuts(variant, cuts.events)
            raise
        res.numerical_events = cap.events
        res.selection_cuts = tuple(cuts.events)
        res.engine, res.engine_note = engine, reason
        _warn_run(variant, res.selection_cuts, res.numerical_events, res)
        return res

    def _run(self, variant: str = "base", progress: Optional[Callable[[float, float], None]] = None,
             decimation: Optional[int] = None, groups: Optional[list] = None,
             cuts: Optional[CutLog] = None) -> SimulationResult:
        """Simulate the scenario.

        Parameters
        ----------
        progress : ``progress(t_sim, t_wall)``, called about every 50 ms of wall time
        decimation : store every k-th sample (default: ``output.decimation``)
        groups : the controllers, as objects with the :class:`LocalGroup` interface
            (default: one in-process group serving every follower).  The
            co-simulation passes one FMU-backed group per follower; the
            benchmark's baseline passes one in-process group per follower.
        cuts : where to log the selected graph's Assumption 2 (:class:`~noisesel.model.graph.CutLog`)
        """
        cfg, n, m, h = self.cfg, self.n, self.m, self.h
        dec = decimation or cfg.output.decimation
        K = self.steps
        T = K // dec + 1
        rec = {k: np.empty((T, n, m)) for k in ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection",
                                                 "isolated", "R_true", "s")}
        links = np.empty((T, n, n)) if n <= MAX_LINK_AGENTS else None
        t_rec = np.empty(T)
        ql, qdl = np.empty((T, m)), np.empty((T, m))
        inputs = Inputs(self)                    # the readings' errors e_k (law, schedule, sensor faults), w_k
        process = bool(np.any(self.process_density > 0))
        b = self.graph.b
        groups = groups if groups is not None else [LocalGroup(self.follower)]
        single = len(groups) == 1 and tuple(groups[0].receivers) == tuple(range(n))
        rows = [np.asarray(g.receivers) for g in groups]
        plant = Plant(self.robot, cfg.simulation.plant_integrator, cfg.simulation.plant_substeps)
        q = self.initial_positions()
        v = np.zeros((n, m))
        # everything that depends only on time is computed once, vectorised
        t_all = np.arange(K + 1) * h
        Q0, QD0, QDD0 = (np.ascontiguousarray(x) for x in self.leader(t_all[:, None]))
        noise_phase = np.searchsorted(self.noise_times, t_all, side="right") - 1
        graph_phase = np.searchsorted(self.graph.times, t_all, side="right") - 1
        p = self.p

        quantum = float(cfg.noise.quantum)
        faults = self.faults()
        faulty_agents = faults.agents

        def measure(k):
            e = inputs.noise.sample(k)            # with the bias, drift and outlier faults (native: the same zs)
            y = np.concatenate([q, v], axis=1)[:, :p] + e
            if quantum > 0:                       # the positions' resolution (native: plant.hpp measure)
                y[:, :m] = np.rint(y[:, :m] / quantum) * quantum
            if faults:
                faults.hold(k, y)
            return y

        inbox = Message.zeros(n, m, self.follower.extra_signals)
        tau = np.zeros((n, m))
        posterior = np.zeros((n, 2 * m))
        omega = np.ones((n, n, m))
        y = measure(0)
        for g, rw in zip(groups, rows):
            g.start(y[rw], 0.0)
        wall0 = time.perf_counter()
        last_report = wall0
        r = 0
        last_omega, last_phase, sel = None, -1, None
        every = self.follower.selection_every
        cuts = cuts if cuts is not None else CutLog(b, m)
        # a communication delay of d steps: the neighbours act on the message of step max(k - d, 0)
        # the Jacobi exchange (simulation.exchange) of a fixed-step co-simulation master: every part steps
        # on the values the others reported at the last communication point, so each message is heard one
        # step later and each torque drives the plant over the next interval (zero over the first)
        jacobi = cfg.simulation.exchange == "jacobi"
        delay = cfg.simulation.message_delay + int(jacobi)
        sent = collections.deque(maxlen=delay + 1)
        applied = np.zeros((n, m))
        try:
            for k in range(K + 1):
                t = t_all[k]
                # 1-2: every agent updates its filter with y_k and publishes its message
                if single:
                    g = groups[0]
                    if k > 0:
                        g.observe(y, t)
                    inbox = g.message()
                    posterior = g.estimate()
                else:
                    for g, rw in zip(groups, rows):
                        if k > 0:
                            g.observe(y[rw], t)
                        inbox.assign(rw, g.message())
                        posterior[rw] = g.estimate()
                # 3: every agent acts on its neighbours' messages of the same instant (or of `delay` steps ago)
                heard = inbox
                if faults.byzantine:                # what the byzantine agents send instead
                    heard = inbox.copy()
                    faults.lie(k, q, v, heard.q, heard.qd, heard.noise_level)
                if delay:
                    sent.append(heard.copy() if heard is inbox else heard)
                    heard = sent[0]
                A = self.graph.adjacency[graph_phase[k]]
                lead = (Q0[k], QD0[k], QDD0[k])
                if single:
                    tau = groups[0].act(heard, A, b, lead, t)
                else:
                    for g, rw in zip(groups, rows):
                        tau[rw] = g.act(heard, A[rw], b[rw], lead, t)
                if k % every == 0 or graph_phase[k] != graph_phase[k - 1]:  # Assumption 2 on the selected graph
                    if single:
                        held = groups[0].selection()
                    else:
                        held = np.empty((n, n, m))
                        for g, rw in zip(groups, rows):
                            held[rw] = g.selection()
                    cuts.check(t, int(graph_phase[k]), A, held)
                if k % dec == 0:
                    t_rec[r] = t
                    rec["q"][r], rec["qd"][r] = q, v
                    rec["q_hat"][r], rec["qd_hat"][r] = posterior[:, :m], posterior[:, m:]
                    rec["tau"][r] = tau
                    rec["noise_level"][r] = inbox.noise_level
                    for g, rw in zip(groups, rows):
                        sl = getattr(g, "sliding", lambda: None)()
                        rec["s"][r, rw] = sl if sl is not None else np.nan
                    om = groups[0].selection() if single else None
                    if om is None:
                        for g, rw in zip(groups, rows):
                            omega[rw] = g.selection()
                        om = omega
                    if om is not last_omega or not single or graph_phase[k] != last_phase:
                        last_omega, last_phase = om, graph_phase[k]
                        sel, iso = received_selection(A, om, faulty_agents)
                    rec["selection"][r] = sel
                    rec["isolated"][r] = iso
                    if links is not None:
                        links[r] = link_weights(A, om)
                    rec["R_true"][r] = self.noise_R[noise_phase[k]]
                    ql[r], qdl[r] = Q0[k], QD0[k]
                    r += 1
                if k == K:
                    break
                w = inputs.process(k, 1)[0] if process else None
                q, v = plant.step(q, v, applied if jacobi else tau, h, w)
                if jacobi:
                    applied = tau.copy()
                if not np.isfinite(q.sum() + v.sum() + tau.sum()):
                    check_finite(q, v, tau, t + h, self.robot.joint_names)
                y = measure(k + 1)
                if progress is not None and not k % 64:
                    now = time.perf_counter()
                    if now - last_report > 0.05:
                        progress(t + h, now - wall0)
                        last_report = now
        except DivergenceError as exc:  # what the torques were when it happened (the CLI's advice names it)
            exc.torque = np.array(tau, dtype=float)
            raise
        wall = time.perf_counter() - wall0
        if progress is not None:
            progress(K * h, wall)
        return SimulationResult(variant=variant, t=t_rec[:r], **{k: a[:r] for k, a in rec.items()},
                                links=None if links is None else links[:r],
                                q_leader=ql[:r], qd_leader=qdl[:r], config=cfg, wall_time=wall,
                                sensor_period=h, joint_names=self.robot.joint_names,
                                effort_limit=self.robot.limits.effort.copy())


def link_weights(A: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``(n, n)``: the weight receiver i gives sender j, averaged over the joints (summed in joint order), where
    i hears j (``A_ij > 0``); NaN elsewhere."""
    m = omega.shape[2]
    total = omega[:, :, 0].copy()
    for k in range(1, m):
        total = total + omega[:, :, k]
    return np.where(A > 0, total / m, np.nan)


def received_selection(A: np.ndarray, omega: np.ndarray, faulty=frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """What each sender's joints receive from the weights ``omega (n, n, m)`` held under ``A (n, n)``:
    ``(selection, isolated)``, each ``(n, m)``.

    selection: ``Σ_i A_ij Ω_ij / Σ_i A_ij``, 1 where nobody listens; isolated: the share of j's sound
    listeners (``A_ij > 0``, i not among the 0-based ``faulty``) that give its joint the weight 0, 0 where
    none listens.
    """
    deg = A.sum(axis=0)
    sel = np.where(deg[:, None] > 0, np.einsum("ij,ijk->jk", A, omega) / np.maximum(deg, 1e-300)[:, None], 1.0)
    heard = (A > 0).astype(float)
    if faulty:
        heard[sorted(faulty)] = 0.0
    listeners = heard.sum(axis=0)
    zero = np.einsum("ij,ijk->jk", heard, (omega == 0).astype(float))
    iso = np.where(listeners[:, None] > 0, zero / np.maximum(listeners, 1.0)[:, None], 0.0)
    return sel, iso


def _warn_run(variant: str, cuts, numerical, res: Optional[SimulationResult] = None) -> None:
    """The warnings of a finished run: its selection's Assumption 2 cuts, its numerical events, then a
    torque beyond the URDF's effort limit (attributed to the caller of ``Scenario.run`` or ``simulate``,
    whichever called this)."""
    _warn_cuts(variant, cuts, stacklevel=4)
    for ev in numerical:
        warnings.warn(NumericalWarning(f"{variant}: {ev.line()}", agent=ev.agent, event=ev.event,
                                       t=ev.first_t, count=ev.count), stacklevel=3)
    if res is not None and res.effort_limit.size:
        peak = np.abs(res.tau).max(axis=0)                                  # (n, m)
        over = [(int(a) + 1, res.joint_names[j], float(peak[a, j]), float(res.effort_limit[j]))
                for a, j in np.argwhere(peak > res.effort_limit[None, :])]
        if over:
            listed = ", ".join(f"agent {a} {jn} ({tm:.3g} N m)" for a, jn, tm, _ in over[:6])
            warnings.warn(EffortWarning(f"{variant}: torque beyond the URDF effort limit: {listed}"
                                        + (f" and {len(over) - 6} more" if len(over) > 6 else ""),
                                        variant=variant, over=over), stacklevel=3)


def _warn_cuts(variant: str, events, stacklevel: int = 3) -> None:
    """One :class:`SelectionWarning` per joint on which the selection broke Assumption 2."""
    for joint in sorted({e.joint for e in events}):
        mine = [e for e in events if e.joint == joint]
        onsets = [e for e in mine if e.agents]
        if not onsets:
            continue
        first = onsets[0]
        again = next((e.t for e in mine if e.t > first.t and not e.agents), None)
        until = f", reached again at {again:g} s" if again is not None else ", never reached again"
        warnings.warn(SelectionWarning(
            f"{variant}: the selection cut follower(s) {list(first.agents)} of joint {joint} off from the leader "
            f"at t = {first.t:g} s{until} (Assumption 2 on the selected graph; {len(onsets)} time(s) in the run)",
            joint=joint, t=first.t, agents=first.agents, count=len(onsets)), stacklevel=stacklevel)


def _variant_config(config: Config, name: str) -> Config:
    return config if name == "base" and not config.variant_names() else config.variant(name)


def _worker(toml_text: str, source: Optional[str], name: str, queue) -> dict:
    """Run one variant in a worker process; return plain data (configs do not pickle)."""
    import tomllib

    from noisesel.config.loading import parse_config, with_overrides

    cfg = parse_config(tomllib.loads(toml_text), source=source, check=False)
    # one ABA thread per process: the processes already use the cores (results are bit-identical)
    vcfg = with_overrides(_variant_config(cfg, name), {"robot.threads": 1})
    cb = (lambda ts, tw: queue.put((name, ts, tw))) if queue is not None else None
    with warnings.catch_warnings(record=True) as caught:  # the parent issues them (simulate), not this stderr
        warnings.simplefilter("always")
        res = Scenario(vcfg).run(variant=name, progress=cb)
    # numerical and selection warnings travel as events; any other is passed on as (category, text)
    others = [(w.category.__name__, str(w.message)) for w in caught
              if not issubclass(w.category, (NumericalWarning, SelectionWarning, EffortWarning))]
    return {f: getattr(res, f) for f in SimulationResult.ARRAYS} | {"other_warnings": others} | {
        "wall_time": res.wall_time, "sensor_period": res.sensor_period, "joint_names": res.joint_names,
        "effort_limit": res.effort_limit, "numerical_events": res.numerical_events,
        "selection_cuts": res.selection_cuts, "engine": res.engine, "engine_note": res.engine_note}


def simulate(config: Config, *, variants: Optional[Iterable[str]] = None, jobs: int = 1,
             progress: Optional[Callable[[str, float, float], None]] = None) -> Results:
    """Run a scenario: every declared variant (or just ``variants``), sharing noise realisations.

    A config without variants runs once, under the name ``"base"``.

    Parameters
    ----------
    config : a validated config (:func:`noisesel.load_config`)
    variants : names of the variants to run (default: all)
    jobs : run up to this many variants at once in separate processes (same results)
    progress : optional ``progress(variant, t_sim, t_wall)`` callback

    Returns
    -------
    Results: ``variant name -> SimulationResult``
    """
    names = list(variants) if variants is not None else (config.variant_names() or ["base"])
    vcfgs = {name: _variant_config(config, name) for name in names}
    out = Results()
    if jobs <= 1 or len(names) <= 1:
        for name in names:
            cb = (lambda ts, tw, _n=name: progress(_n, ts, tw)) if progress is not None else None
            out[name] = Scenario(vcfgs[name]).run(variant=name, progress=cb)
        return out
    import multiprocessing as mp
    import queue as _queue
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")  # no fork: Pinocchio's thread pool and numba do not survive it safely
    toml_text = config.to_toml()
    source = str(config.source) if config.source else None
    with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=min(jobs, len(names)), mp_context=ctx) as pool:
        q = manager.Queue() if progress is not None else None
        futs = {name: pool.submit(_worker, toml_text, source, name, q) for name in names}
        while not all(f.done() for f in futs.values()):
            try:
                name, ts, tw = q.get(timeout=0.1) if q is not None else (None, 0, 0)
                if name is not None:
                    progress(name, ts, tw)
            except _queue.Empty:
                pass
            if q is None:
                for f in futs.values():
                    f.exception()
        for name, f in futs.items():
            data = f.result()
            others = data.pop("other_warnings")
            out[name] = res = SimulationResult(variant=name, config=vcfgs[name], **data)
            _warn_run(name, res.selection_cuts, res.numerical_events, res)
            for category, text in others:
                cat = getattr(builtins, category, None)
                warnings.warn(text, cat if isinstance(cat, type) and issubclass(cat, Warning) else UserWarning,
                              stacklevel=2)
        while q is not None:
            try:
                progress(*q.get_nowait())
            except _queue.Empty:
                break
    return out
