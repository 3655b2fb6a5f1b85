"""The native engine: :meth:`noisesel.sim.scenario.Scenario.run` with every step in the compiled core.

The Python engine (``Scenario._run`` and the modules it calls) is the
reference; this module hands the same scenario to ``_native.Engine``
(``core.cpp``), which mirrors it function by function.

The settings cross once, as the core's ``EngineConfig`` (``config.hpp``): a
dict whose keys are the visitor's (:func:`engine_config`; the components give
their parts through :meth:`noisesel.components.base.Component.native_spec`).  The native
FMU reads the same configuration from its ``resources/engine.txt``, written by
the core itself (``EngineConfig.to_text``).

Everything that depends only on time and the seed is computed here, exactly
as the Python engine computes it, and passed in: the leader's reference, the
measurement noise (the same streams, scaled by the scheduled standard
deviations) and the process-noise increments.  The core crosses the boundary
once per chunk of :data:`CHUNK` steps, so that the progress bar moves.

Arrays handed to the core (C order, float64): ``zs (K+1, n, p)``,
``w (K, n, 2m)`` (or empty), ``lead (K+1, 3, m)``; recorded ``(T, n, m)``
arrays (q, q̇, their estimates, τ, ω, diag Ω, s) are written in place.

:func:`unsupported` gives the reason a config must run in Python.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from noisesel.errors import DivergenceError, NumericalWarning

__all__ = ["available", "unsupported", "unsupported_config", "engine_config", "build_engine", "model", "run_native",
           "scenario_inputs", "ScenarioInputs", "CHUNK"]

#: steps per call into the core (a progress report after each)
CHUNK = 500

try:  # the extension is built by the package's install; a source tree without a build has none
    from noisesel.native import _native
except ImportError as _exc:  # pragma: no cover - only without a build
    _native = None
    _IMPORT_ERROR = str(_exc)
else:
    _IMPORT_ERROR = ""


def available() -> bool:
    """Whether the compiled core is importable."""
    return _native is not None


def unsupported_config(cfg, ctx) -> Optional[str]:
    """Why the components of ``cfg`` (built in ``ctx``) have no native twin, or ``None`` when they all do.

    The one rule for both the native engine and the native FMU.
    """
    from noisesel.signals import MESSAGE, message_signals

    if _native is None:
        return f"the compiled core is not built ({_IMPORT_ERROR})"
    for section in ("estimator", "selection", "controller"):
        comp = getattr(cfg, section)
        if comp.native_spec(ctx) is None:
            return f"{section} kind {comp.kind!r} has no native implementation"
    if len(message_signals(cfg)) != len(MESSAGE):
        return "the estimator adds message signals, which the compiled core does not carry"
    return None


#: the fault kinds that act on the state inside the loop: the engines model them, the system's FMUs do not
STATE_FAULTS = ("stuck", "byzantine")


def unsupported(sc) -> Optional[str]:
    """Why the scenario ``sc`` cannot run natively, or ``None`` when it can."""
    return unsupported_config(sc.cfg, sc.follower.ctx)


def engine_config(cfg, ctx, graph, threads: int = 1) -> dict:
    """The core's ``EngineConfig`` for the receivers of ``ctx`` (a :class:`~noisesel.components.base.BuildContext`)
    in ``graph``: a dict with exactly the keys of ``_native.EngineConfig.keys()``.

    The same dict makes the simulation's engine (every agent a receiver) and a native follower
    FMU's ``resources/engine.txt`` (one receiver).
    """
    from noisesel.model.integrators import tableau
    from noisesel.sim.faults import no_native_faults
    from noisesel.sim.streams import input_defaults

    rec = list(ctx.receivers)
    sim = cfg.simulation
    out = {"n": len(rec), "n_net": int(graph.n), "noise.sensor_period": float(ctx.sensor_period),
           "robot.threads": int(threads), "noise.quantum": float(cfg.noise.quantum)}
    for section in ("estimator", "selection", "controller"):
        spec = getattr(cfg, section).native_spec(ctx)
        if spec is None:
            raise ValueError(f"{section} kind {getattr(cfg, section).kind!r} has no native implementation")
        out.update(spec)
    a, b = tableau(sim.plant_integrator).dense()
    out.update({"simulation.transmit": sim.transmit, "simulation.self_signal": sim.self_signal,
                "simulation.message_delay": int(sim.message_delay), "simulation.exchange": sim.exchange,
                "plant.a": a, "plant.b": b, "simulation.plant_substeps": int(sim.plant_substeps),
                # the faults are the simulation's (build_engine sets them); an FMU's master applies them
                **no_native_faults(),
                # the inputs section is the plants' and the leader's (Scenario draws them, a plant FMU sets them)
                **input_defaults(),
                "graph.leader": np.asarray(graph.b, dtype=float)[rec],
                "graph.times": np.asarray(graph.times, dtype=float),
                "graph.adjacency": np.ascontiguousarray(np.asarray(graph.adjacency, dtype=float)[:, rec, :])})
    return out


def model(robot):
    """The core's model of a :class:`~noisesel.model.robot.RobotModel` (its text serialization), made once per robot."""
    cached = getattr(robot, "_native_model", None)
    if cached is None:
        cached = _native.Model.from_text(robot.model.saveToString())
        try:
            robot._native_model = cached
        except AttributeError:  # pragma: no cover - a robot type without a __dict__
            pass
    return cached


def build_engine(sc, threads: int = 1, shared_q: bool = False, faults=None):
    """A ``_native.Engine`` for scenario ``sc``: the followers' model, the plants' when it differs
    (``robot.model_mass_scale``), and the configuration of :func:`engine_config` with the stuck and byzantine
    ``faults`` (a :class:`~noisesel.sim.faults.Faults`) of the run."""
    ctx = sc.follower.ctx
    settings = engine_config(sc.cfg, ctx, sc.graph, threads)
    if faults is not None:
        settings.update(faults.native_settings())
    if shared_q:
        settings["estimator.ukf.shared_q"] = True
    plant = model(sc.robot) if ctx.robot is not sc.robot else None
    return _native.Engine(model(ctx.robot), _native.EngineConfig(settings), plant)


def _own(a) -> np.ndarray:
    """A writable, C-ordered float64 copy (the core's arguments are plain arrays)."""
    return np.array(a, dtype=float, order="C", copy=True)


#: the core's failures (config.hpp EventKind), as the Python engine words them
_FAILURES = {"covariance-not-finite": "filter covariance is not finite",
             "innovation-singular": "innovation covariance is singular",
             "prior-not-finite": "filter prior covariance is not finite"}


def _raise(sc, eng) -> None:
    """The DivergenceError the Python engine raises for the same failure (the core's last event)."""
    from noisesel.sim.results import check_finite

    kind, agent, t, _ = eng.events()[-1]
    m = sc.m
    q, v, tau = (eng.get(name).reshape(sc.n, m) for name in ("q", "v", "tau"))
    try:
        if kind == "plant-not-finite":
            check_finite(q, v, tau, t, sc.robot.joint_names)
        raise DivergenceError(f"agent {agent + 1}: {_FAILURES[kind]} at t={t:.6g} s")
    except DivergenceError as exc:  # the torques then, as the Python engine attaches them
        exc.torque = np.array(tau, dtype=float)
        raise


@dataclass
class ScenarioInputs:
    """Everything of a scenario that depends only on time and the seed, as the Python engine computes it.

    The native engine hands it to the core; ``noisesel export-ssp`` takes the start values of the plant and
    leader FMUs from its first point (they compute the rest themselves, from the same functions).
    """

    t_all: np.ndarray        # (K+1,) the communication points
    lead: np.ndarray         # (K+1, 3, m) the leader's q0, q̇0, q̈0
    q0_leader: np.ndarray    # (K+1, m)
    qd0_leader: np.ndarray   # (K+1, m)
    noise_phase: np.ndarray  # (K+1,) the noise schedule's phase of every point
    zs: np.ndarray           # (K+1, n, p) the measurement noise, scaled by the scheduled standard deviations
    w: np.ndarray            # (K, n, 2m) the process-noise increments, or empty
    q0: np.ndarray           # (n, m) the plants' start (at rest)
    y0: np.ndarray           # (n, p) the first measurement


def scenario_inputs(sc, extra: int = 0, steps: Optional[int] = None) -> ScenarioInputs:
    """The time-driven inputs of scenario ``sc`` over its steps and ``extra`` more (or over ``steps`` steps), as
    the Python engine draws them (:class:`noisesel.sim.streams.Inputs`: every number a function of its step)."""
    from noisesel.sim.streams import Inputs

    cfg, n, m, h, p = sc.cfg, sc.n, sc.m, sc.h, sc.p
    K = sc.steps + extra if steps is None else int(steps)
    t_all = np.arange(K + 1) * h
    Q0, QD0, QDD0 = (np.ascontiguousarray(x) for x in sc.leader(t_all[:, None]))
    lead = np.ascontiguousarray(np.stack([Q0, QD0, QDD0], axis=1))
    noise_phase = np.searchsorted(sc.noise_times, t_all, side="right") - 1
    inputs = Inputs(sc)
    zs = np.ascontiguousarray(inputs.noise.table(0, K + 1))
    w = np.ascontiguousarray(inputs.process(0, K)) if np.any(sc.process_density > 0) else np.zeros((0,))
    q0 = np.ascontiguousarray(sc.initial_positions())
    y0 = np.concatenate([q0, np.zeros((n, m))], axis=1)[:, :p] + zs[0]
    quantum = float(cfg.noise.quantum)
    if quantum > 0:                               # as Scenario._run's measure (the core: plant.hpp measure)
        y0[:, :m] = np.rint(y0[:, :m] / quantum) * quantum
    y0 = np.ascontiguousarray(y0)
    return ScenarioInputs(t_all, lead, Q0, QD0, noise_phase, zs, w, q0, y0)


def run_native(sc, variant: str, progress: Optional[Callable[[float, float], None]], decimation: Optional[int],
               threads: int = 1, shared_q: bool = False, cuts=None):
    """Simulate scenario ``sc`` in the compiled core; the same :class:`SimulationResult` as the Python engine.

    ``shared_q``: compute the accelerations of the sigma points that share the mean's q (the central one
    and those along the velocity columns of the factor) with one M⁻¹(q) and an RNEA each, instead of an
    ABA each.  Exact in arithmetic, cheaper, but rounded differently from the Python engine, so off by
    default (``docs/performance.md`` gives the measured gain and deviation).
    ``cuts``: a :class:`~noisesel.model.graph.CutLog` that receives the core's Assumption 2 changes.
    """
    from noisesel.sim.results import SimulationResult

    cfg, n, m, h = sc.cfg, sc.n, sc.m, sc.h
    dec = decimation or cfg.output.decimation
    K = sc.steps
    T = K // dec + 1
    inp = scenario_inputs(sc)
    t_all, Q0, QD0, zs, w, noise_phase = inp.t_all, inp.q0_leader, inp.qd0_leader, inp.zs, inp.w, inp.noise_phase
    lead = inp.lead
    from noisesel.sim.results import MAX_LINK_AGENTS

    rec = {k: np.zeros((T, n, m)) for k in ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection",
                                            "isolated", "s")}
    links = np.zeros((T, n, n)) if n <= MAX_LINK_AGENTS else np.zeros((0, 0, 0))
    faults = sc.faults()
    lies = faults.native_lies()
    eng = build_engine(sc, threads, shared_q=shared_q, faults=faults)
    eng.start(np.ascontiguousarray(inp.q0), inp.y0)
    wall0 = time.perf_counter()
    k = 0
    while k <= K:
        k1 = min(k + CHUNK - 1, K)
        status, _ = eng.run(k1, k1 == K, dec, zs, w, lead, rec["q"], rec["qd"], rec["q_hat"],
                            rec["qd_hat"], rec["tau"], rec["noise_level"], rec["selection"], rec["isolated"],
                            rec["s"], lies, links)
        _warn(eng, status)
        for step, joint, agents in eng.cuts():
            if cuts is not None:
                cuts.add(float(t_all[step]), joint, tuple(agents))
        if status:
            _raise(sc, eng)
        k = k1 + 1
        if progress is not None:
            progress(min(k, K) * h, time.perf_counter() - wall0)
    wall = time.perf_counter() - wall0
    rows = np.arange(T) * dec
    return SimulationResult(variant=variant, t=t_all[rows], **rec, links=links if links.size else None,
                            R_true=sc.noise_R[noise_phase[rows]],
                            q_leader=Q0[rows], qd_leader=QD0[rows], config=cfg, wall_time=wall, sensor_period=h,
                            joint_names=sc.robot.joint_names, effort_limit=sc.robot.limits.effort.copy())


def _warn(eng, status: int) -> None:
    """Issue the core's covariance repairs as the Python engine's NumericalWarnings (then forget them)."""
    for kind, agent, t, value in eng.events():
        if kind == "covariance-repaired":
            warnings.warn(NumericalWarning(
                f"agent {agent + 1}: filter covariance lost positive-definiteness at t={t:.6g} s "
                f"(smallest eigenvalue {value:.3g}); repaired by eigenvalue flooring",
                agent=agent + 1, event="filter covariance lost positive definiteness (repaired)", t=t),
                stacklevel=3)
    if not status:
        eng.clear_events()
