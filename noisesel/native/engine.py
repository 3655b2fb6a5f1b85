"""The native engine: :meth:`noisesel.sim.Scenario.run` with every step in the compiled core.

The Python engine (``Scenario._run`` and the modules it calls) is the
reference; this module hands the same scenario to ``_native.Engine``
(``core.cpp``), which mirrors it function by function.  Everything that
depends only on time is computed here, exactly as the Python engine computes
it, and passed in: the leader's reference, the topology phase of every step,
the measurement noise (the same streams, scaled by the scheduled standard
deviations) and the process-noise increments.  The core crosses the boundary
once per chunk of :data:`CHUNK` steps, so that the progress bar moves.

Arrays handed to the core (C order, float64): ``zs (K+1, n, p)``,
``w (K, n, 2m)`` (or empty), ``lead (K+1, 3, m)``, ``gphase (K+1,)`` int64,
``adj (S, n, n)``, ``t_all (K+1,)``; recorded ``(T, n, m)`` arrays (q, q̇,
their estimates, τ, ω, diag Ω, s) are written in place.

A component says whether it has a native twin through
:meth:`noisesel.base.Component.native_spec`; :func:`unsupported` gives the
reason a config must run in Python.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..errors import DivergenceError, NumericalWarning

__all__ = ["available", "unsupported", "unsupported_config", "run_native", "scenario_inputs", "ScenarioInputs",
           "CHUNK"]

#: steps per call into the core (a progress report after each)
CHUNK = 500

try:  # the extension is built by the package's install; a source tree without a build has none
    from . import _native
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
    from ..signals import MESSAGE, message_signals

    if _native is None:
        return f"the compiled core is not built ({_IMPORT_ERROR})"
    for section in ("estimator", "selection", "controller"):
        comp = getattr(cfg, section)
        if comp.native_spec(ctx) is None:
            return f"{section} kind {comp.kind!r} has no native implementation"
    if len(message_signals(cfg)) != len(MESSAGE):
        return "the estimator adds message signals, which the compiled core does not carry"
    return None


def unsupported(sc) -> Optional[str]:
    """Why the scenario ``sc`` cannot run natively, or ``None`` when it can."""
    return unsupported_config(sc.cfg, sc.follower.ctx)


def transmitted_measurements(transmit: str) -> tuple[bool, bool]:
    """Whether the message carries the measured q, and the measured q̇ (else the filter's), for a
    ``simulation.transmit`` reading."""
    return {"estimate": (False, False), "measurement": (True, True), "measured-position": (True, False)}[transmit]


def _tableau(tab) -> tuple[list[list[float]], list[float]]:
    """Row ``s`` of ``a`` holds the coefficients of stages ``0 .. s-1``; ``b`` the weights (integrators.Tableau)."""
    return [list(row) for row in tab.a], list(tab.b)


def build_engine(sc, threads: int = 1):
    """A ``_native.Engine`` configured for scenario ``sc`` (its filter, estimators, policy, controller, plants)."""
    from ..integrators import tableau

    cfg, n, m = sc.cfg, sc.n, sc.m
    ctx = sc.follower.ctx
    est, sel, ctl = (getattr(cfg, s).native_spec(ctx) for s in ("estimator", "selection", "controller"))
    eng = _native.Engine(ctx.robot.model.saveToString(), n, m, est["p"], threads)  # the followers' model
    if ctx.robot is not sc.robot:  # model mismatch (robot.model_mass_scale): the plants keep the URDF's
        eng.set_plant_model(sc.robot.model.saveToString())
    eng.shared_q = bool(est["shared_q"])
    eng.sqrt_form = est["form"] == "square-root"
    jacobi = cfg.simulation.exchange == "jacobi"  # messages one step later, the torque applied one step later
    eng.message_delay = int(cfg.simulation.message_delay) + int(jacobi)
    eng.torque_delay = jacobi
    a, b = _tableau(est["tableau"])
    eng.set_filter(est["c"], est["w"], est["wc0"], a, b, est["substeps"], est["h"], est["ivv"], _own(est["V0"]))
    for which, spec in ((False, est["R"]), (True, est["V"])):
        if spec is None:
            continue
        eng.set_noise(which, spec["memory"], spec["lam"], spec["p"], spec["floor"], spec["bias_correction"],
                      spec["window"], _own(spec["prior"]))
        eng.set_prior_shape(which, spec["prior_shape"])
    eng.set_selection(sel["kind"], sel["every"], _own(sel["xi"]))
    eng.set_controller(*(_own(ctl[k]) for k in ("alpha", "beta", "kappa")),
                       ctl["bae_mode"], ctl["bae_scale"], ctl["phi"], ctl["fallback_all"], ctl["ff_gain"])
    pa, pb = _tableau(tableau(cfg.simulation.plant_integrator))
    tq, tqd = transmitted_measurements(cfg.simulation.transmit)
    eng.set_plant(pa, pb, cfg.simulation.plant_substeps, tq, tqd, cfg.simulation.self_signal == "measurement",
                  _own(sc.graph.b))
    return eng


def _own(a) -> np.ndarray:
    """A writable, C-ordered float64 copy (the core's arguments are plain arrays)."""
    return np.array(a, dtype=float, order="C", copy=True)


def _raise(sc, eng, status: int) -> None:
    """The DivergenceError the Python engine raises for the same failure."""
    from ..sim import _divergence

    kind, agent, t, _ = eng.events()[-1]
    if status == 4:
        q, v, tau = (np.empty((sc.n, sc.m)) for _ in range(3))
        eng.state(q, v, tau)
        _divergence(q, v, tau, t, sc.robot.joint_names)
    what = {1: "filter covariance is not finite", 2: "innovation covariance is singular",
            3: "filter prior covariance is not finite"}[status]
    raise DivergenceError(f"agent {agent + 1}: {what} at t={t:.6g} s")


@dataclass
class ScenarioInputs:
    """Everything of a scenario that depends only on time and the seed, as the Python engine computes it.

    The native engine hands it to the core; ``noisesel export-ssp`` tabulates it into the plant and
    leader FMUs, so that a system run draws exactly the same numbers.
    """

    t_all: np.ndarray        # (K+1,) the communication points
    lead: np.ndarray         # (K+1, 3, m) the leader's q0, q̇0, q̈0
    q0_leader: np.ndarray    # (K+1, m)
    qd0_leader: np.ndarray   # (K+1, m)
    noise_phase: np.ndarray  # (K+1,) the noise schedule's phase of every point
    gphase: np.ndarray       # (K+1,) int64, the topology's phase of every point
    adj: np.ndarray          # (S, n, n) the adjacency of every phase
    zs: np.ndarray           # (K+1, n, p) the measurement noise, scaled by the scheduled standard deviations
    w: np.ndarray            # (K, n, 2m) the process-noise increments, or empty
    q0: np.ndarray           # (n, m) the plants' start (at rest)
    y0: np.ndarray           # (n, p) the first measurement


def scenario_inputs(sc, extra: int = 0) -> ScenarioInputs:
    """The time-driven inputs of scenario ``sc``: the same streams as the Python engine, drawn in the
    same order, scaled the same way.  ``extra``: points beyond the duration (the streams are drawn
    step by step, so the first K + 1 points do not change)."""
    from ..sim import STREAM_MEASUREMENT, STREAM_PROCESS, _Stream

    cfg, n, m, h, p, K = sc.cfg, sc.n, sc.m, sc.h, sc.p, sc.steps + extra
    t_all = np.arange(K + 1) * h
    Q0, QD0, QDD0 = (np.ascontiguousarray(x) for x in sc.leader(t_all[:, None]))
    lead = np.ascontiguousarray(np.stack([Q0, QD0, QDD0], axis=1))
    noise_phase = np.searchsorted(sc.noise_times, t_all, side="right") - 1
    gphase = np.ascontiguousarray(np.searchsorted(sc.graph.times, t_all, side="right") - 1, dtype=np.int64)
    adj = np.ascontiguousarray(sc.graph.adjacency, dtype=float)
    meas = _Stream(cfg.simulation.seed, STREAM_MEASUREMENT, n, 2 * m)
    std_phase = np.stack([np.sqrt(vp)[:, :p] for vp in sc.var_phase])
    z = np.stack([meas.next()[:, :p] for _ in range(K + 1)])
    zs = np.ascontiguousarray(z * std_phase[noise_phase])
    if np.any(sc.process_density > 0):
        proc = _Stream(cfg.simulation.seed, STREAM_PROCESS, n, 2 * m)
        proc_std = np.sqrt(sc.process_density * h)
        w = np.ascontiguousarray(np.stack([proc.next() * proc_std for _ in range(K)]))
    else:
        w = np.zeros((0,))
    q0 = np.ascontiguousarray(sc.initial_positions())
    y0 = np.ascontiguousarray(np.concatenate([q0, np.zeros((n, m))], axis=1)[:, :p] + zs[0])
    return ScenarioInputs(t_all, lead, Q0, QD0, noise_phase, gphase, adj, zs, w, q0, y0)


def run_native(sc, variant: str, progress: Optional[Callable[[float, float], None]], decimation: Optional[int],
               threads: int = 1, shared_q: bool = False, cuts=None):
    """Simulate scenario ``sc`` in the compiled core; the same :class:`SimulationResult` as the Python engine.

    ``shared_q``: compute the accelerations of the sigma points that share the mean's q (the central one
    and those along the velocity columns of the factor) with one M⁻¹(q) and an RNEA each, instead of an
    ABA each.  Exact in arithmetic, cheaper, but rounded differently from the Python engine, so off by
    default (``docs/performance.md`` gives the measured gain and deviation).
    ``cuts``: a :class:`~noisesel.graph.CutLog` that receives the core's Assumption 2 changes.
    """
    from ..sim import SimulationResult

    cfg, n, m, h = sc.cfg, sc.n, sc.m, sc.h
    dec = decimation or cfg.output.decimation
    K = sc.steps
    T = K // dec + 1
    inp = scenario_inputs(sc)
    t_all, Q0, QD0, zs, w, noise_phase = inp.t_all, inp.q0_leader, inp.qd0_leader, inp.zs, inp.w, inp.noise_phase
    lead, gphase, adj = inp.lead, inp.gphase, inp.adj
    rec = {k: np.zeros((T, n, m)) for k in ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection", "s")}
    eng = build_engine(sc, threads)
    eng.shared_q = bool(shared_q) or eng.shared_q
    eng.start(np.ascontiguousarray(inp.q0), inp.y0)
    wall0 = time.perf_counter()
    k = 0
    while k <= K:
        k1 = min(k + CHUNK - 1, K)
        status, _ = eng.run(k1, k1 == K, dec, zs, w, lead, gphase, adj, t_all, rec["q"], rec["qd"], rec["q_hat"],
                            rec["qd_hat"], rec["tau"], rec["noise_level"], rec["selection"], rec["s"])
        _warn(eng, status)
        for step, joint, agents in eng.cuts():
            if cuts is not None:
                cuts.add(float(t_all[step]), joint, tuple(agents))
        if status:
            _raise(sc, eng, status)
        k = k1 + 1
        if progress is not None:
            progress(min(k, K) * h, time.perf_counter() - wall0)
    wall = time.perf_counter() - wall0
    rows = np.arange(T) * dec
    return SimulationResult(variant=variant, t=t_all[rows], **rec, R_true=sc.noise_R[noise_phase[rows]],
                            q_leader=Q0[rows], qd_leader=QD0[rows], config=cfg, wall_time=wall, sensor_period=h,
                            joint_names=sc.robot.joint_names, effort_limit=sc.robot.limits.effort.copy())


def _warn(eng, status: int) -> None:
    """Issue the core's covariance repairs as the Python engine's NumericalWarnings (then forget them)."""
    for kind, agent, t, value in eng.events():
        if kind == 0:
            warnings.warn(NumericalWarning(
                f"agent {agent + 1}: filter covariance lost positive-definiteness at t={t:.6g} s "
                f"(smallest eigenvalue {value:.3g}); repaired by eigenvalue flooring",
                agent=agent + 1, event="filter covariance lost positive definiteness (repaired)", t=t),
                stacklevel=3)
    if not status:
        eng.clear_events()
