"""The in-process multi-agent simulator.

One run couples ``n`` true plants (Pinocchio dynamics, zero-order-hold
torques), their sensors (Gaussian noise on a piecewise-constant schedule),
the leader and one :class:`~noisesel.follower.FollowerController` batched
over all followers.  See :mod:`noisesel.follower` for the order of events
at each sensor instant.

Randomness: every random quantity comes from its own stream, seeded by the
scenario's seed and keyed by (purpose, agent).  So the same seed gives
bit-identical results, adding an agent does not change the others' noise,
and the variants of a scenario share their noise realisations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional

import numpy as np

from .base import BuildContext
from .config import Config, build_graph, load_robot
from .errors import DivergenceError
from .follower import FollowerController
from .plant import integrate_plant
from .registry import kinds

__all__ = ["SimulationResult", "Results", "Scenario", "build_follower", "simulate", "noise_variances"]

#: purposes of the random streams (the first spawn key)
STREAM_INITIAL, STREAM_MEASUREMENT, STREAM_PROCESS = 0, 1, 2
_CHUNK = 1024


def build_follower(cfg: Config, robot, receivers: Optional[Iterable[int]] = None) -> FollowerController:
    """The FollowerController of a config for the given receivers (default: all followers)."""
    n = len(cfg.graph.leader)
    ctx = BuildContext(robot, n, cfg.noise.sensor_period, receivers)
    return FollowerController(cfg.estimator.build(ctx), cfg.selection.build(ctx), cfg.controller.build(ctx), ctx,
                              transmit=cfg.simulation.transmit, self_signal=cfg.simulation.self_signal)


def noise_variances(cfg: Config, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The measurement-noise schedule: phase start times ``(P,)`` and position variances ``(P, n, m)``."""
    times = np.array([ph.t for ph in cfg.noise.schedule], dtype=float)
    R = np.empty((len(times), n, m))
    for i, ph in enumerate(cfg.noise.schedule):
        a = np.asarray(ph.R, dtype=float)
        R[i] = a if a.ndim == 2 else (a[:, None] if a.ndim == 1 else a) * np.ones((n, m))
    return times, R


class _Stream:
    """Standard normals of shape ``(n, d)`` per step, one independent generator per agent."""

    def __init__(self, seed: int, purpose: int, n: int, d: int) -> None:
        self.gens = [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(purpose, a))) for a in range(n)]
        self.d = d
        self.buf = np.empty((0, n, d))
        self.i = 0

    def next(self) -> np.ndarray:
        if self.i >= len(self.buf):
            self.buf = np.stack([g.standard_normal((_CHUNK, self.d)) for g in self.gens], axis=1)
            self.i = 0
        self.i += 1
        return self.buf[self.i - 1]


@dataclass
class SimulationResult:
    """Time series of one run (one variant).

    Arrays are sampled every ``decimation`` sensor periods: ``t (T,)``;
    ``q, qd, q_hat, qd_hat, tau, noise_level, selection, R_true`` of shape
    ``(T, n, m)``; ``q_leader, qd_leader (T, m)``.  Units: rad, rad/s, N m, rad².
    ``selection`` is diag Ω_j: the weight receivers give to agent j's joints.
    """

    variant: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_hat: np.ndarray
    qd_hat: np.ndarray
    tau: np.ndarray
    noise_level: np.ndarray
    selection: np.ndarray
    R_true: np.ndarray
    q_leader: np.ndarray
    qd_leader: np.ndarray
    config: Config
    wall_time: float
    sensor_period: float
    joint_names: tuple[str, ...] = ()
    effort_limit: np.ndarray = field(default_factory=lambda: np.array([]))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def tracking_error(self) -> np.ndarray:
        """``q_i − q_0``, shape ``(T, n, m)`` (rad)."""
        return self.q - self.q_leader[:, None, :]

    ARRAYS = ("t", "q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection", "R_true", "q_leader",
              "qd_leader")

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.ARRAYS}


class Results(dict):
    """Results of every variant of a scenario: ``name -> SimulationResult``."""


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
        proc = np.asarray(cfg.noise.process, dtype=float)
        self.process_density = np.broadcast_to(proc, (2 * self.m,)).copy()
        self.p = self.follower.estimator.p
        self.steps = int(round(cfg.simulation.duration / self.h))

    def initial_positions(self) -> np.ndarray:
        """Uniform initial positions in the configured ranges, one stream per agent, ``(n, m)``."""
        rng_ranges = self.cfg.simulation.initial_position
        if rng_ranges is None:
            lo = np.nan_to_num(self.robot.limits.lower, neginf=-np.pi).clip(-np.pi, np.pi)
            hi = np.nan_to_num(self.robot.limits.upper, posinf=np.pi).clip(-np.pi, np.pi)
        else:
            lo, hi = np.array(rng_ranges, dtype=float).T
        seed = self.cfg.simulation.seed
        return np.stack([
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STREAM_INITIAL, a))).uniform(lo, hi)
            for a in range(self.n)])

    def variances_at(self, t: float) -> np.ndarray:
        """True measurement-noise variances of ``[q, q̇]`` at ``t``, ``(n, 2m)``."""
        R = self.noise_R[int(np.searchsorted(self.noise_times, t, side="right") - 1)]
        return np.concatenate([R, self.cfg.noise.velocity_factor * R], axis=1)

    def run(self, variant: str = "base", progress: Optional[Callable[[float, float], None]] = None,
            decimation: Optional[int] = None) -> SimulationResult:
        """Simulate the scenario; ``progress(t_sim, t_wall)`` is called about every 50 ms of wall time."""
        cfg, n, m, h = self.cfg, self.n, self.m, self.h
        dec = decimation or cfg.output.decimation
        K = self.steps
        T = K // dec + 1
        rec = {k: np.empty((T, n, m)) for k in ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection",
                                                 "R_true")}
        t_rec = np.empty(T)
        ql, qdl = np.empty((T, m)), np.empty((T, m))
        meas = _Stream(cfg.simulation.seed, STREAM_MEASUREMENT, n, 2 * m)
        proc = _Stream(cfg.simulation.seed, STREAM_PROCESS, n, 2 * m) if np.any(self.process_density > 0) else None
        proc_std = np.sqrt(self.process_density * h)
        fol, b = self.follower, self.graph.b
        q = self.initial_positions()
        v = np.zeros((n, m))

        def measure(t):
            var = self.variances_at(t)
            y = np.concatenate([q, v], axis=1) + meas.next() * np.sqrt(var)
            return y[:, : self.p], var

        y, var = measure(0.0)
        state = fol.start(y, 0.0)
        wall0 = time.perf_counter()
        last_report = wall0
        r = 0
        for k in range(K + 1):
            t = k * h
            if k > 0:
                state = fol.observe(state, y, t)
            msg = fol.message(state)
            posterior = state.est.mean
            A = self.graph.at(t)
            lead = self.leader(t)
            state, tau = fol.act(state, msg, A, b, lead, t)
            if k % dec == 0:
                t_rec[r] = t
                rec["q"][r], rec["qd"][r] = q, v
                rec["q_hat"][r], rec["qd_hat"][r] = posterior[:, :m], posterior[:, m:]
                rec["tau"][r] = tau
                rec["noise_level"][r] = msg.noise_level
                deg = A.sum(axis=0)
                rec["selection"][r] = np.where(deg[:, None] > 0, np.einsum("ij,ijk->jk", A, state.omega)
                                               / np.maximum(deg, 1e-300)[:, None], 1.0)
                rec["R_true"][r] = var[:, :m]
                ql[r], qdl[r] = lead[0], lead[1]
                r += 1
            if k == K:
                break
            w = proc.next() * proc_std if proc is not None else None
            q, v = integrate_plant(self.robot, q, v, tau, h, integrator=cfg.simulation.plant_integrator,
                                   substeps=cfg.simulation.plant_substeps, process_noise=w)
            if not (np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(tau).all()):
                _divergence(q, v, tau, t + h, self.robot.joint_names)
            y, var = measure(t + h)
            if progress is not None:
                now = time.perf_counter()
                if now - last_report > 0.05:
                    progress(t + h, now - wall0)
                    last_report = now
        wall = time.perf_counter() - wall0
        if progress is not None:
            progress(K * h, wall)
        return SimulationResult(variant=variant, t=t_rec[:r], **{k: a[:r] for k, a in rec.items()},
                                q_leader=ql[:r], qd_leader=qdl[:r], config=cfg, wall_time=wall,
                                sensor_period=h, joint_names=self.robot.joint_names,
                                effort_limit=self.robot.limits.effort.copy())


def _divergence(q, v, tau, t, joints) -> None:
    for name, arr in (("position", q), ("velocity", v), ("torque", tau)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            a, j = bad[0]
            raise DivergenceError(f"the simulation diverged: agent {a + 1}, joint {j + 1} ({joints[j]}) {name} is "
                                  f"not finite at t = {t:.6g} s")


def simulate(config: Config, *, variants: Optional[Iterable[str]] = None,
             progress: Optional[Callable[[str, float, float], None]] = None) -> Results:
    """Run a scenario: every declared variant (or just ``variants``), sharing noise realisations.

    A config without variants runs once, under the name ``"base"``.

    Parameters
    ----------
    config : a validated config (:func:`noisesel.load_config`)
    variants : names of the variants to run (default: all)
    progress : optional ``progress(variant, t_sim, t_wall)`` callback

    Returns
    -------
    Results: ``variant name -> SimulationResult``
    """
    names = list(variants) if variants is not None else (config.variant_names() or ["base"])
    out = Results()
    for name in names:
        cfg = config if name == "base" and not config.variant_names() else config.variant(name)
        cb = (lambda ts, tw, _n=name: progress(_n, ts, tw)) if progress is not None else None
        out[name] = Scenario(cfg).run(variant=name, progress=cb)
    return out
