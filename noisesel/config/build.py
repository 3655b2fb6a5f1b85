"""From a validated config to the runtime objects: robot, graph, noise schedule, controllers.

Every function here takes a config that passed :mod:`noisesel.config.loading`; the
runtime objects never re-validate.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from noisesel.components.base import BuildContext, CheckContext
from noisesel.config.schema import Config
from noisesel.errors import ConfigError, Problem

__all__ = ["load_robot", "follower_model", "build_graph", "build_context", "noise_variances", "check_context"]


#: the robots this thread has loaded, by what they were loaded from (see :func:`load_robot`)
_ROBOTS = threading.local()


def load_robot(cfg: Config):
    """The RobotModel a config names (relative URDF paths from the config's folder).

    Loaded once per thread for the same file (path, size and modification time) and settings: a
    RobotModel holds a Pinocchio workspace, so threads never share one.
    """
    from noisesel.model.robot import RobotModel

    r = cfg.robot
    # more threads than cores only oversubscribe the machine (noisesel validate warns about it)
    threads = None if r.threads is None else min(r.threads, os.cpu_count() or 1)
    kw = dict(locked_joints=r.locked_joints, gravity=r.gravity, threads=threads)
    p = None
    if r.urdf is not None:
        p = Path(r.urdf)
        if not p.is_absolute():
            p = (cfg.base_dir / p).resolve()
    try:
        st = (p.stat().st_size, p.stat().st_mtime_ns) if p is not None else None
    except OSError:
        st = None
    key = (str(p) if p is not None else r.name, st, tuple(sorted(dict(r.locked_joints).items()))
           if isinstance(r.locked_joints, dict) else tuple(r.locked_joints), repr(r.gravity), threads)
    cache = getattr(_ROBOTS, "models", None)
    if cache is None:
        cache = _ROBOTS.models = {}
    if (p is None or st is not None) and key in cache:
        return cache[key]
    if p is not None:
        try:
            robot = RobotModel.from_urdf(p, **kw)
        except ConfigError as exc:
            raise ConfigError([Problem(pr.where if pr.where.startswith("robot.") else
                                       (f"robot.urdf ({pr.where})" if pr.where else "robot.urdf"), pr.message)
                               for pr in exc.problems]) from None
    else:
        robot = RobotModel.from_example(r.name, **kw)
    if len(cache) > 32:  # a sweep over many robots: keep the memory bounded
        cache.clear()
    cache[key] = robot
    return robot


def build_graph(cfg: Config):
    """The :class:`~noisesel.model.graph.Graph` of a valid config."""
    from noisesel.model.graph import graph_from_section

    graph, problems = graph_from_section(cfg.graph, len(cfg.graph.leader))
    if problems:
        raise ConfigError(problems, source=cfg._src())
    return graph


#: the most constant pieces a ramp of the noise schedule is sampled into
RAMP_PIECES = 2000


def noise_variances(cfg: Config, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The measurement-noise schedule: phase start times ``(P,)`` and position variances ``(P, n, m)``.

    A phase with ``ramp > 0`` becomes constant pieces: from ``t`` on, the variances move linearly from the
    previous phase's to its own over ``ramp`` seconds, one piece per sensor period (at most
    :data:`RAMP_PIECES` per ramp, each a whole number of periods), each at the variance of its midpoint.
    Both engines, the FMUs and the oracle baselines read the schedule here, so they all see the same pieces.
    """
    h = float(cfg.noise.sensor_period)
    times: list[float] = []
    values: list[np.ndarray] = []
    for ph in cfg.noise.schedule:
        a = np.asarray(ph.R, dtype=float)
        R = a if a.ndim == 2 else (a[:, None] if a.ndim == 1 else a) * np.ones((n, m))
        if ph.ramp > 0 and values:
            base = values[-1]
            steps = max(1, int(round(ph.ramp / h)))
            per = int(np.ceil(steps / RAMP_PIECES))
            for k0 in range(0, steps, per):
                frac = 0.5 * (k0 + min(k0 + per, steps)) / steps       # the piece's midpoint
                times.append(float(ph.t) + k0 * h)
                values.append((1.0 - frac) * base + frac * R)
            times.append(float(ph.t) + steps * h)
        else:
            times.append(float(ph.t))
        values.append(R)
    return np.array(times, dtype=float), np.array(values)


def check_context(cfg: Config, robot, n: int, graph, noise_ok: bool = True) -> CheckContext:
    """The :class:`~noisesel.components.base.CheckContext` the components' checks see (``n`` followers)."""
    m = robot.nv
    times, R = noise_variances(cfg, n, m) if noise_ok else (None, None)
    return CheckContext(robot=robot, m=m, n=n, sensor_period=cfg.noise.sensor_period, graph=graph,
                        noise_times=times, noise_R=R, simulation=cfg.simulation,
                        noise_posterior=cfg.estimator.noise_posterior(),
                        message_signals=tuple(sig.name for sig in cfg.estimator.message_signals()))


def build_context(cfg: Config, robot, receivers: Optional[Iterable[int]] = None) -> BuildContext:
    """The :class:`~noisesel.components.base.BuildContext` of a config: every agent's first-phase noise of [q, q̇],
    the graph and the noise schedule."""
    n = len(cfg.graph.leader)
    times, R = noise_variances(cfg, n, robot.nv)
    var = np.concatenate([R, cfg.noise.velocity_factor * R], axis=2)   # every phase, [q, q̇]
    return BuildContext(robot, n, cfg.noise.sensor_period, receivers, nominal_noise=var[0],
                        graph=build_graph(cfg), noise_schedule=(times, var),
                        noise_posterior=cfg.estimator.noise_posterior())


def follower_model(cfg: Config, robot):
    """The followers' own model of ``robot`` (the plants'): its inertias times ``robot.model_mass_scale``
    (made once per robot and factor)."""
    factor = float(cfg.robot.model_mass_scale)
    twins = robot.__dict__.setdefault("_scaled_twins", {})
    if factor not in twins:
        twins[factor] = robot.with_scaled_inertias(factor)
    return twins[factor]
