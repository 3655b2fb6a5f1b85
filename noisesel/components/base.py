"""The component contract: what every configurable kind declares about itself.

A component is an immutable, validated description (a frozen pydantic model
that rejects unknown keys).  Its ``kind`` field selects the implementation
from TOML; ``build(ctx)`` returns the runtime object, which never
re-validates.  Evolving quantities never live on the component: they live in
explicit state containers owned by the runtime object's caller.

Everything the core needs to know about a kind comes from the kind itself,
through this contract (``docs/plugins.md``):

* **fields**, declared with :func:`param`: a description, a unit and,
  optionally, ``fmu="scalar" | "agent" | "joint"`` to make the field a tunable
  parameter of the exported FMU;
* :meth:`Component.check`: checks against the built scenario
  (:class:`CheckContext`: robot DOF, graph, sensor period, noise schedule),
  returning :class:`~noisesel.errors.Problem` objects whose paths are relative
  to the component (the core prefixes the section, e.g. ``selection.``);
* :meth:`Component.advice`: the settings that matter when a run diverges,
  with their values, flagged when they look risky;
* :meth:`Component.message_signals`: signals an estimator adds to each
  agent's message (its runtime object then provides ``signal(state, name)``);
* :meth:`Component.noise_threshold`: the level a selection policy compares
  noise levels with, if it has one (reports and figures draw it).

The core modules (checks, FMU slave and exporter, report, plots) read only
this contract; none of them knows a kind's field names.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Any, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from noisesel.errors import Problem

__all__ = ["Component", "Section", "BuildContext", "CheckContext", "Tunable", "param", "finite_nonnegative",
           "shape_problem", "field_unit", "Advice", "value_range", "PRIOR_RISK_RATIO"]

#: an initial estimate this many times away from the scheduled noise is flagged
PRIOR_RISK_RATIO = 100.0


def value_range(a, unit: str = "") -> str:
    """``"1e-4 rad²"`` or ``"1e-4 … 4e-4 rad²"`` for the values of an array."""
    a = np.asarray(a, dtype=float)
    lo, hi = float(a.min()), float(a.max())
    text = f"{lo:.3g}" if lo == hi else f"{lo:.3g} … {hi:.3g}"
    return f"{text} {unit}".rstrip()


@dataclass(frozen=True)
class Advice:
    """A setting that matters for numerical robustness: its TOML path, what it is, and whether it looks risky."""

    where: str
    message: str
    risky: bool = False

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


Per = Literal["scalar", "agent", "joint"]


def param(default: Any = ..., *, description: str, unit: Optional[str] = None, fmu: Optional[Per] = None,
          **kwargs) -> Any:
    """A pydantic ``Field`` with the contract's metadata.

    Parameters
    ----------
    default : the default value (``...``: required)
    description : one line for the schema, the docs and the FMU
    unit : the value's unit in FMI notation (``"rad"``, ``"rad/s2"``, ``"s"``, ``"1"``);
        ``None`` for values that have none (names, switches)
    fmu : make the field a tunable FMU parameter: ``"scalar"`` (one value),
        ``"agent"`` (one value per agent; the FMU holds its agent's), or
        ``"joint"`` (one value per joint: one FMU variable per joint)
    kwargs : passed on to ``pydantic.Field`` (``gt``, ``ge``, ``default_factory``, ...)
    """
    extra: dict[str, Any] = {}
    if unit is not None:
        extra["unit"] = unit
    if fmu is not None:
        extra["fmu"] = fmu
    if default is ... and "default_factory" in kwargs:
        return Field(description=description, json_schema_extra=extra or None, **kwargs)
    return Field(default, description=description, json_schema_extra=extra or None, **kwargs)


def field_unit(model: type[BaseModel], name: str) -> Optional[str]:
    """The unit declared with :func:`param` for field ``name`` of ``model`` (``None``: none declared)."""
    extra = model.model_fields[name].json_schema_extra
    return extra.get("unit") if isinstance(extra, dict) else None


@dataclass(frozen=True)
class Tunable:
    """One tunable FMU parameter declared by a component field.

    path : dotted field path inside the component (``"kappa"``, ``"ukf.mu"``)
    unit : FMI unit, or ``None`` for a value without a simple unit
    description : from the field
    per : ``"scalar"``, ``"agent"`` or ``"joint"``
    integer : an Integer FMU variable (the field is an ``int``)
    """

    path: str
    unit: Optional[str]
    description: str
    per: Per
    integer: bool


def _is_int(annotation) -> bool:
    if annotation is int:
        return True
    return any(a is int for a in typing.get_args(annotation)) and not any(a is float for a in
                                                                          typing.get_args(annotation))


class Section(BaseModel):
    """A frozen, ``extra="forbid"`` config section that is not pluggable."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)


class Component(BaseModel):
    """Frozen, ``extra="forbid"`` pydantic model with a ``kind`` discriminator; see the module docstring."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    kind: str

    # ------------------------------------------------------------ the runtime object
    def build(self, ctx: "BuildContext") -> Any:
        """The runtime object of this kind for ``ctx.receivers``: an
        :class:`~noisesel.components.protocols.Estimator`, a
        :class:`~noisesel.components.protocols.SelectionPolicy`, a
        :class:`~noisesel.components.protocols.Controller` or a
        :class:`~noisesel.components.protocols.Leader`, by section.  Every kind defines it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not define build(ctx)")

    # ------------------------------------------------------------ checks
    def check(self, ctx: "CheckContext") -> list[Problem]:
        """Problems of this component in the built scenario; paths relative to the component."""
        return []

    def advice(self, ctx: "CheckContext") -> list:
        """Settings of this component that matter for numerical robustness, with their values.

        A list of :class:`Advice` (paths relative to the
        component); ``risky=True`` ones are warned about by ``noisesel
        validate``, and all are listed when a run diverges.
        """
        return []

    def native_spec(self, ctx: "BuildContext") -> Optional[dict]:
        """This kind's part of the compiled core's configuration, or ``None`` if it has no native twin.

        Built-in kinds return a dict keyed by the core's ``EngineConfig`` keys (their TOML paths,
        ``noisesel/native/config.hpp``), which ``noisesel.sim.native.engine_config`` joins
        with the scenario's; a config with a kind that returns ``None`` runs on the Python engine.
        """
        return None

    # ------------------------------------------------------------ signals
    def message_signals(self) -> tuple:
        """Extra :class:`~noisesel.signals.Signal` s this component adds to every message (estimators only)."""
        return ()

    def noise_threshold(self, m: int) -> Optional[np.ndarray]:
        """The threshold ``(m,)`` that noise levels are compared with, or ``None`` (selection policies)."""
        return None

    def noise_posterior(self) -> Optional["NoisePosterior"]:
        """What a receiver knows of the posterior behind a sender's noise level ω, or ``None`` (estimators
        whose ω is no posterior's mode)."""
        return None

    # ------------------------------------------------------------ FMU parameters
    def fmu_parameters(self) -> list[Tunable]:
        """The fields declared with ``param(..., fmu=...)``, nested sections included."""
        return _tunables(self, "")

    def parameter_array(self, path: str, n: int, m: int) -> np.ndarray:
        """The full value of a tunable field: ``(n,)`` per agent, ``(m,)`` per joint, ``()`` scalar.

        Override for a field whose TOML form is not a number (e.g. α = "7/5").
        """
        tun = {t.path: t for t in self.fmu_parameters()}[path]
        raw = np.asarray(_get(self, path), dtype=float)
        shape = {"scalar": (), "agent": (n,), "joint": (m,)}[tun.per]
        return np.array(np.broadcast_to(raw, shape), dtype=float)

    def encode_parameter(self, path: str, value: np.ndarray) -> Any:
        """The TOML value of a tunable field from its full value (the inverse of :meth:`parameter_array`)."""
        tun = {t.path: t for t in self.fmu_parameters()}[path]
        v = np.asarray(value)
        conv = int if tun.integer else float
        return conv(v) if v.ndim == 0 else [conv(x) for x in v]

    def with_parameters(self, values: dict[str, np.ndarray], *, agent: int, n: int, m: int) -> "Component":
        """A new component with tunable values of one agent (0-based) replaced; re-validated.

        ``values`` maps a path to the agent's value: shape ``()`` for scalar and
        per-agent fields, ``(m,)`` for per-joint ones.  Raises pydantic's
        ``ValidationError`` for a value the field rejects.
        """
        tuns = {t.path: t for t in self.fmu_parameters()}
        data = self.model_dump(mode="python")
        changed = False
        for path, value in values.items():
            tun = tuns[path]
            full = self.parameter_array(path, n, m)
            new = full.copy()
            if tun.per == "agent":
                new[agent] = float(np.asarray(value).reshape(()))
            else:
                new[...] = value
            if np.array_equal(new, full):
                continue
            changed = True
            node = data
            parts = path.split(".")
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = self.encode_parameter(path, new)
        return type(self).model_validate(data) if changed else self


def _get(model: BaseModel, path: str):
    for part in path.split("."):
        model = getattr(model, part)
    return model


def _tunables(model: BaseModel, prefix: str) -> list[Tunable]:
    out: list[Tunable] = []
    for name, f in type(model).model_fields.items():
        extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
        value = getattr(model, name)
        if "fmu" in extra:
            out.append(Tunable(prefix + name, extra.get("unit"), f.description or name, extra["fmu"],
                               _is_int(f.annotation)))
        elif isinstance(value, Section):
            out += _tunables(value, prefix + name + ".")
    return out


def finite_nonnegative(v, what: str):
    """Field-validator helper: ``v`` (a number or nested lists) must be finite and >= 0."""
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite")
    if np.any(a < 0):
        raise ValueError(f"{what} must be non-negative")
    return v


def shape_problem(where: str, value, allowed: list[tuple], what: str) -> Optional[Problem]:
    """A problem if ``value``'s array shape is not one of ``allowed`` (e.g. ``[(), (m,)]``), else None."""
    try:
        shape = np.shape(np.asarray(value, dtype=float)) if value is not None else None
    except ValueError:
        shape = "ragged"
    if shape in allowed:
        return None
    desc = " or ".join("a number" if s == () else f"{s[0]} values" if len(s) == 1 else f"a {s[0]}×{s[1]} matrix"
                       for s in allowed)
    return Problem(where, f"{what} needs {desc}; got shape {shape}")


@dataclass(frozen=True)
class NoisePosterior:
    """The per-channel posterior of R behind a transmitted noise level, as every receiver can rebuild it.

    Each channel's posterior is inverse-gamma, shape ε/2 and scale Φ/2 (the one-dimensional inverse-Wishart
    of eqs. 11-12), and the transmitted level is ``ω = Φ / (ε + offset)`` (eq. 15, ``offset = 1 + p``).  Since
    every follower runs the same estimator, a receiver knows ε and so recovers ``Φ = ω (ε + offset)``.

    Attributes
    ----------
    shape : ε once the memory is full (ε₀ + N for a window, 1/(1 − λ) under forgetting)
    offset : 1 + p
    settles : the samples after which ε has that value (N; under forgetting, where ε is within 1 % of it)
    """

    shape: float
    offset: float
    settles: int


class BuildContext:
    """What a component's ``build(ctx)`` may need to know about the scenario.

    Attributes
    ----------
    robot : the :class:`~noisesel.model.robot.RobotModel` of every follower
    n : number of followers in the scenario
    m : joints per follower (``robot.nv``)
    sensor_period : h (s)
    receivers : 0-based indices of the agents this runtime object serves
        (all agents in the simulator; one agent in an FMU)
    nominal_noise : (n, 2m) every agent's measurement-noise variances of ``[q, q̇]``
        in the first noise phase (rad², (rad/s)²), or ``None`` when no scenario is
        known; components derive defaults the config leaves unset from it
    graph : the scenario's :class:`~noisesel.model.graph.Graph` (every topology phase and
        the leader links), or ``None`` when no scenario is known
    noise_schedule : ``(times (P,), variances (P, n, 2m))``, the true measurement-noise
        variances of ``[q, q̇]`` in every phase, or ``None``; only oracles (baselines)
        may look at it
    noise_posterior : the estimator's :class:`NoisePosterior`, or ``None``
    """

    def __init__(self, robot, n: int, sensor_period: float, receivers=None, nominal_noise=None,
                 graph=None, noise_schedule=None, noise_posterior: Optional[NoisePosterior] = None) -> None:
        self.robot = robot
        self.n = int(n)
        self.m = int(robot.nv)
        self.sensor_period = float(sensor_period)
        self.receivers = tuple(range(self.n)) if receivers is None else tuple(int(r) for r in receivers)
        self.nominal_noise = None if nominal_noise is None else np.asarray(nominal_noise, dtype=float)
        self.graph = graph
        self.noise_schedule = noise_schedule
        self.noise_posterior = noise_posterior

    @property
    def agents(self) -> tuple[int, ...]:
        """1-based agent numbers of the receivers, for messages."""
        return tuple(r + 1 for r in self.receivers)


@dataclass(frozen=True)
class CheckContext:
    """What :meth:`Component.check` may look at: the scenario as far as it could be built.

    Attributes
    ----------
    robot : the followers' :class:`~noisesel.model.robot.RobotModel`
    m : joints per follower
    n : number of followers
    sensor_period : h (s)
    graph : the :class:`~noisesel.model.graph.Graph`, or ``None`` when the graph itself has problems
    noise_times : (P,) start times of the noise phases (s), or ``None`` when the schedule has problems
    noise_R : (P, n, m) true position-noise variances per phase (rad²), or ``None``
    simulation : the ``[simulation]`` section (signals transmitted, initial positions, ...)
    noise_posterior : the estimator's :class:`NoisePosterior`, or ``None``
    message_signals : the names of the estimator's extra message signals, or ``None`` when not known
    """

    robot: Any
    m: int
    n: int
    sensor_period: float
    graph: Any
    noise_times: Optional[np.ndarray]
    noise_R: Optional[np.ndarray]
    simulation: Any
    noise_posterior: Optional[NoisePosterior] = None
    message_signals: Optional[tuple] = None

    def per_joint(self, where: str, value, what: Optional[str] = None) -> list[Problem]:
        """A problem list for a value that must be one number or one per joint."""
        p = shape_problem(where, value, [(), (self.m,)], what or where)
        return [p] if p else []

    def per_agent(self, where: str, value, what: Optional[str] = None) -> list[Problem]:
        """A problem list for a value that must be one number or one per agent."""
        p = shape_problem(where, value, [(), (self.n,)], what or where)
        return [p] if p else []
