"""The conformance check for a component kind, shipped for plugin authors.

In the plugin's own tests::

    from noisesel.components.testing import check_component
    from my_plugin import MyPolicyConfig

    def test_conforms():
        check_component(MyPolicyConfig)            # the section is found from the entry point

:func:`check_component` is what noisesel's own suite runs over every registered kind.  It raises an
``AssertionError`` that lists every way the kind falls short of the contract (``docs/plugins.md``):

1. the registration checks (:func:`~noisesel.components.registry.contract_problems`);
2. the component builds for a reference scenario, and its runtime object has the members of its section's
   protocol (:mod:`noisesel.components.protocols`);
3. one step of that object gives finite outputs of the documented shapes (an estimator's init, predict and
   update; a policy's weights, offered the inputs it declares and no others; a controller's torque; a
   leader at a time and over an array of times);
4. the component survives a TOML round trip, its defaults pass its own ``check`` on the scenario, its
   advice is a list of :class:`~noisesel.components.base.Advice`, and each of its FMU parameters reads back
   and writes back unchanged.

The reference scenario is four Phantom Omnis on a complete graph, leader links to agents 1 and 4, h = 1 ms,
a nominal noise of 1e-4 rad² that rises a hundredfold on agent 3 at t = 5 s, and the posterior of the default
estimator (``inverse-wishart-window``, N = 100).  Pass ``build_ctx`` and
``check_ctx`` to check against another one.
"""

from __future__ import annotations

import inspect
import tomllib
from dataclasses import dataclass
from typing import Optional

import numpy as np
import tomli_w

from noisesel.components import registry
from noisesel.components.base import Advice, BuildContext, CheckContext, Component
from noisesel.components.control import ControlInputs
from noisesel.components.estimator import WindowedInverseWishartConfig
from noisesel.components.protocols import RUNTIME
from noisesel.components.selection import OPTIONAL_INPUTS, policy_inputs
from noisesel.errors import Problem
from noisesel.signals import Signal
from noisesel.units import base_units

__all__ = ["check_component", "reference_contexts"]


@dataclass(frozen=True)
class _Simulation:
    """The ``[simulation]`` values a component's check may read, at their defaults."""

    duration: float = 15.0
    seed: int = 0
    initial_position: Optional[list] = None
    transmit: str = "estimate"
    self_signal: str = "estimate"
    message_delay: int = 0
    exchange: str = "ordered"


def reference_contexts(robot=None, n: int = 4) -> tuple[BuildContext, CheckContext]:
    """The build and check contexts of the reference scenario (the module docstring), for ``robot`` (default:
    the Phantom Omni of Table 1)."""
    from noisesel.model.graph import Graph
    from noisesel.model.robot import RobotModel
    from noisesel.resources import omni_urdf

    robot = robot if robot is not None else RobotModel.from_urdf(omni_urdf())
    m, h = robot.nv, 1e-3
    b = np.zeros(n)
    b[[0, n - 1]] = 1.0
    graph = Graph(np.array([0.0]), (1.0 - np.eye(n))[None], b)
    times = np.array([0.0, 5.0])
    R = np.full((2, n, m), 1e-4)
    R[1, min(2, n - 1)] *= 100.0
    var = np.concatenate([R, R], axis=2)                                   # [q, q̇], velocity factor 1
    posterior = WindowedInverseWishartConfig().noise_posterior()            # the default estimator's
    build = BuildContext(robot, n, h, nominal_noise=var[0], graph=graph, noise_schedule=(times, var),
                         noise_posterior=posterior)
    check = CheckContext(robot=robot, m=m, n=n, sensor_period=h, graph=graph, noise_times=times, noise_R=R,
                         simulation=_Simulation(), noise_posterior=posterior)
    return build, check


def _section_of(cls) -> Optional[str]:
    for section in registry.GROUPS:
        if cls in registry.kinds(section).values():
            return section
    return None


def check_component(component, section: Optional[str] = None, *, build_ctx: Optional[BuildContext] = None,
                    check_ctx: Optional[CheckContext] = None) -> None:
    """Check a kind (a component class, or an instance for a kind with required fields) against the contract.

    ``section``: ``"estimator"``, ``"selection"``, ``"controller"`` or ``"leader"``; found from the registry
    when the kind is registered (a built-in, or an installed plugin's entry point).
    """
    cls = component if isinstance(component, type) else type(component)
    failures = list(registry.contract_problems(cls))
    if failures:
        raise AssertionError(_report(cls, failures))
    section = section or _section_of(cls)
    if section not in RUNTIME:
        raise ValueError(f"{cls.__name__}: give section= (one of {', '.join(RUNTIME)}); the kind is not "
                         "registered under any entry-point group")
    comp = component() if isinstance(component, type) else component
    if build_ctx is None or check_ctx is None:
        ref_build, ref_check = reference_contexts()
        build_ctx, check_ctx = build_ctx or ref_build, check_ctx or ref_check
    rt = comp.build(build_ctx)
    protocol = RUNTIME[section]
    if not isinstance(rt, protocol):
        members = set(getattr(protocol, "__annotations__", {})) | {
            k for k, v in vars(protocol).items() if callable(v) and (not k.startswith("_") or k == "__call__")}
        missing = sorted(k for k in members if not hasattr(rt, k))
        failures.append(f"build(ctx) returned a {type(rt).__name__}, which lacks {', '.join(missing)} of "
                        f"noisesel.components.protocols.{protocol.__name__}")
    else:
        failures += _step(section, comp, rt, build_ctx)
    failures += _declarations(comp, check_ctx, build_ctx.n, build_ctx.m)
    if failures:
        raise AssertionError(_report(cls, failures))


def _report(cls, failures: list[str]) -> str:
    return f"{cls.__name__} does not conform to the component contract:\n" + "\n".join(f"  - {f}" for f in failures)


def _finite(a) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, dtype=float))))


def _step(section: str, comp: Component, rt, ctx: BuildContext) -> list[str]:
    """One step of the runtime object on the reference inputs: what is wrong with its outputs."""
    n, m = ctx.n, ctx.m
    r = len(ctx.receivers)
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, (n, m))
    out = []
    try:
        if section == "estimator":
            if rt.p not in (m, 2 * m):
                return [f"p = {rt.p}; it must be m = {m} (positions) or 2m = {2 * m} (positions and velocities)"]
            y = np.hstack([q, np.zeros((n, m))])[:, : rt.p]
            s = rt.update(rt.predict(rt.init(y, 0.0), np.zeros((r, m)), ctx.sensor_period), y + 0.01,
                          ctx.sensor_period)
            for name, shape in (("mean", (r, 2 * m)), ("qdd_hat", (r, m)), ("qdd_var", (r, m))):
                a = getattr(s, name, None)
                if a is None or np.shape(a) != shape or not _finite(a):
                    out.append(f"the state's {name} after one step is {None if a is None else np.shape(a)}, "
                               f"not finite of shape {shape}")
            w = np.asarray(rt.noise_level(s))
            if w.shape != (r, m) or not _finite(w) or np.any(w <= 0):
                out.append(f"noise_level(state) must be positive and finite, shape {(r, m)}; got {w.shape}")
            for sig in comp.message_signals():
                if not callable(getattr(rt, "signal", None)):
                    out.append(f"the component declares the message signal {sig.name!r} but the runtime "
                               "object has no signal(state, name)")
                    break
                v = np.asarray(rt.signal(s, sig.name))
                if v.shape != (r, m) or not _finite(v):
                    out.append(f"signal(state, {sig.name!r}) must be finite of shape {(r, m)}; got {v.shape}")
        elif section == "selection":
            params = inspect.signature(rt.weights).parameters
            unknown = [k for k in list(params)[3:] if k not in OPTIONAL_INPUTS
                       and params[k].kind is not inspect.Parameter.VAR_KEYWORD]
            if unknown:
                out.append(f"weights() declares {unknown}, which noisesel never passes; the optional inputs "
                           f"are {', '.join(OPTIONAL_INPUTS)}")
            nl = rng.uniform(0.0, 0.5, (n, m))
            offered = {"t": 0.3, "previous": np.ones((r, n, m)), "positions": q, "own": q[list(ctx.receivers)],
                       "own_noise_level": nl[list(ctx.receivers)],
                       # the shipped estimators' extra signals: P_qq and the CUSUM's alarm
                       "signals": {"q_var": nl * 0.1, "noise_alarm": (nl > 0.25).astype(float)}}
            if "memory" in policy_inputs(rt):
                if not (callable(getattr(rt, "start_memory", None)) and callable(getattr(rt, "remember", None))):
                    out.append("weights() declares memory, but the runtime object has no start_memory(n, r, m) "
                               "and remember(memory, inbox, sent)")
                    return out
                from types import SimpleNamespace

                rows = list(ctx.receivers)
                memory = rt.start_memory(n, r, m)
                for step in range(3):                      # what the follower hands remember: the inbox, its own
                    inbox = SimpleNamespace(q=q + 0.01 * step, qd=np.full((n, m), 0.01), qdd_hat=np.zeros((n, m)),
                                            noise_level=nl, extra=offered["signals"])
                    sent = SimpleNamespace(q=inbox.q[rows], qd=inbox.qd[rows], qdd_hat=inbox.qdd_hat[rows],
                                           noise_level=nl[rows], extra={})
                    memory = rt.remember(memory, inbox, sent)
                offered["memory"] = memory
            W = np.asarray(rt.weights(nl, ctx.graph.at(0.3), ctx.receivers,
                                      **{k: offered[k] for k in policy_inputs(rt)}))
            if W.shape != (r, n, m) or not _finite(W) or np.any(W < 0):
                out.append(f"weights() must be finite and non-negative, shape {(r, n, m)}; got {W.shape}")
            if rt.period is not None and not rt.period > 0:
                out.append(f"period = {rt.period!r}; it must be None or a positive time (s)")
        elif section == "controller":
            A = ctx.graph.at(0.0)
            rows = list(ctx.receivers)
            inp = ControlInputs(q=q[rows], qd=np.zeros((r, m)), qdd_var=np.full((r, m), 1e-4),
                                nbr_q=q[::-1].copy(), nbr_qd=np.zeros((n, m)), nbr_qdd=np.zeros((n, m)),
                                weights=A[rows][:, :, None] * np.ones(m), adjacency=A[rows], b=ctx.graph.b[rows],
                                q0=np.zeros(m), qd0=np.zeros(m), qdd0=np.zeros(m))
            tau, diag = rt.torque(inp)
            if np.shape(tau) != (r, m) or not _finite(tau):
                out.append(f"torque() must return finite torques of shape {(r, m)}; got {np.shape(tau)}")
            if not isinstance(diag, dict):
                out.append(f"torque() must return (tau, dict); the second item is a {type(diag).__name__}")
        elif section == "leader":
            one = rt(0.3)
            many = rt(np.linspace(0.0, 1.0, 5)[:, None])
            if len(one) != 3 or any(np.shape(x) != (m,) or not _finite(x) for x in one):
                out.append(f"leader(t) must return (q0, q̇0, q̈0), each finite of shape {(m,)}")
            elif len(many) != 3 or any(np.shape(x) != (5, m) for x in many) or \
                    not np.allclose(many[0][0], rt(0.0)[0]):
                out.append(f"leader(t) for t of shape (5, 1) must return three arrays of shape {(5, m)} that "
                           "agree with the scalar calls")
    except Exception as exc:  # a conformance report, not a traceback in the author's test
        out.append(f"one step raised {type(exc).__name__}: {exc}")
    return out


def _declarations(comp: Component, check_ctx: CheckContext, n: int, m: int) -> list[str]:
    """The TOML round trip, the check, the advice, the FMU parameters and the message signals."""
    out = []
    cls = type(comp)
    text = tomli_w.dumps({k: v for k, v in comp.model_dump(mode="json").items() if v is not None})
    if cls.model_validate(tomllib.loads(text)) != comp:
        out.append("it does not survive a TOML round trip (model_dump(mode='json') -> TOML -> model_validate)")
    problems = comp.check(check_ctx)
    if not (isinstance(problems, list) and all(isinstance(p, Problem) for p in problems)):
        out.append(f"check(ctx) must return a list of noisesel.errors.Problem; got {problems!r}")
    elif problems:
        out.append(f"its defaults fail its own check on the scenario: {'; '.join(map(str, problems))}")
    advice = comp.advice(check_ctx)
    if not (isinstance(advice, list) and all(isinstance(a, Advice) for a in advice)):
        out.append("advice(ctx) must return a list of noisesel.components.base.Advice")
    for tun in comp.fmu_parameters():
        full = comp.parameter_array(tun.path, n, m)
        want = {"scalar": (), "agent": (n,), "joint": (m,)}[tun.per]
        if full.shape != want:
            out.append(f"FMU parameter {tun.path}: parameter_array gives shape {full.shape}, not {want}")
            continue
        if tun.unit is not None:
            base_units(tun.unit)
        own = full[1] if tun.per == "agent" else full
        if comp.with_parameters({tun.path: own}, agent=1, n=n, m=m) != comp:
            out.append(f"FMU parameter {tun.path}: writing back its own value changes the component")
    for sig in comp.message_signals():
        if not (isinstance(sig, Signal) and sig.name and sig.unit and sig.description):
            out.append(f"message signal {sig!r}: a noisesel.signals.Signal with a name, a unit and a description")
    return out
