"""The scenario schema: the pydantic models of a config file.

A scenario has the sections ``robot``, ``graph``, ``leader``, ``noise``,
``estimator``, ``selection``, ``controller``, ``simulation`` and ``output``.
The pluggable sections (``leader``, ``estimator``, ``selection``,
``controller``) pick their implementation with ``kind``; plugins add kinds
through entry points (:mod:`noisesel.components.registry`).  This module only declares
the shapes; :mod:`noisesel.config.loading` reads and overrides configs,
:mod:`noisesel.config.checks` checks them against the built scenario and
:mod:`noisesel.config.build` builds the runtime objects.
"""

from __future__ import annotations

import difflib
import functools
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import (
    BaseModel,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    PrivateAttr,
    create_model,
    field_validator,
    model_validator,
)

from noisesel.components import registry
from noisesel.components.base import Section, finite_nonnegative, param
from noisesel.components.registry import kinds
from noisesel.errors import ConfigError, Problem
from noisesel.expr import Number, NumberOrList, parse_time_function

__all__ = [
    "RobotSection", "GraphSection", "GraphEvent", "NoisePhase", "NoiseSection", "SimulationSection",
    "OutputSection", "Focus", "config_model", "DEFAULT_KINDS", "Config", "toml_safe", "FAULTS", "Fault",
]

#: kind used when a pluggable section omits ``kind``
DEFAULT_KINDS = {"estimator": "inverse-wishart-window", "selection": "noise-threshold", "controller": "ntsm",
                 "leader": "sinusoid"}

MatrixLike = Union[float, list[float], list[list[float]]]


# ---------------------------------------------------------------- sections
class RobotSection(Section):
    """The followers' robot: a URDF file or an example-robot-data name."""

    urdf: Optional[str] = param(None, description="URDF path, relative to the config file")
    name: Optional[str] = param(None, description="example-robot-data robot name (`noisesel robots`)")
    locked_joints: dict[str, Number] = param(default_factory=dict, description="joint name -> locked position "
                                             "(rad, or m for a prismatic joint)")
    gravity: Union[Number, list[Number]] = param(9.81, description="magnitude along −z, or a 3-vector in the "
                                                 "base frame", unit="m/s2")
    threads: Optional[PositiveInt] = param(None, description="threads for the batched ABA (default 1; more "
                                           "only helps on an idle machine, see docs/performance.md)")
    model_mass_scale: PositiveFloat = param(
        1.0, le=100.0, description="model mismatch: the followers' own model of their robot (filter and "
        "controller) has every link's inertia, mass and rotational inertia alike, times this factor; the "
        "plants keep the URDF's (1.2 = a model 20 % too heavy)", unit="1")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.urdf is None) == (self.name is None):
            raise ValueError("give exactly one of 'urdf' and 'name'")
        return self


class GraphEvent(Section):
    """A change of topology at time ``t``: links removed or (re)added."""

    t: Number = param(..., gt=0, description="time of the change", unit="s")
    remove: list[tuple[int, int]] = param(default_factory=list, description="links [i, j] (1-based) to drop")
    add: list[tuple[int, int]] = param(default_factory=list, description="links [i, j] (1-based) to add")
    directed: bool = param(False, description="change only a_ij, not a_ji")


class GraphSection(Section):
    """Section 2.1: adjacency A among followers and leader links b."""

    topology: Optional[Literal["complete", "ring", "line", "star"]] = param(
        None, description="a named topology on n followers (or give 'adjacency')")
    n: Optional[PositiveInt] = param(None, description="number of followers, with 'topology'")
    adjacency: Optional[list[list[float]]] = param(None, description="A: a_ij > 0 if i receives j", unit="1")
    leader: list[float] = param(..., description="b: b_i > 0 if follower i receives the leader", unit="1")
    events: list[GraphEvent] = param(default_factory=list, description="time-varying topology")

    @model_validator(mode="after")
    def _one_topology(self):
        if (self.topology is None) == (self.adjacency is None):
            raise ValueError("give exactly one of 'topology' (with 'n') and 'adjacency'")
        if self.topology is not None and self.n is None:
            raise ValueError("'topology' needs 'n', the number of followers")
        return self

    @field_validator("leader")
    @classmethod
    def _b(cls, v):
        return finite_nonnegative(v, "b")


class NoisePhase(Section):
    """Measurement-noise variances from time ``t`` on (section 4's piecewise R)."""

    t: Number = param(..., ge=0, description="start of the phase", unit="s")
    R: MatrixLike = param(..., description="position-noise variance: one value, one per agent, or an n×m "
                          "matrix (rows = agents; the paper prints its transpose)", unit="rad2")
    ramp: NonNegativeFloat = param(0.0, description="the time over which the variances move linearly from the "
                                   "previous phase's to R, starting at t (0: a step, the paper's); the ramp must "
                                   "end by the next phase", unit="s", allow_inf_nan=False)

    @field_validator("R")
    @classmethod
    def _R(cls, v):
        return finite_nonnegative(v, "R")


class GaussianNoise(Section):
    """White Gaussian sensor noise (the paper's)."""

    kind: Literal["gaussian"] = "gaussian"


class StudentTNoise(Section):
    """White Student-t sensor noise with ν degrees of freedom, scaled to the scheduled variance R."""

    kind: Literal["student-t"] = "student-t"
    dof: float = param(3.0, gt=2.0, le=1e6, description="ν, the degrees of freedom (> 2, so that the variance "
                       "exists; the heavier tails the lower)", unit="1", allow_inf_nan=False)


class OutlierNoise(Section):
    """Gaussian sensor noise in which a fraction of the samples is replaced by large errors.

    A sample is an outlier with probability ``fraction``, independently; an outlier is Gaussian with
    ``scale`` times the scheduled standard deviation.  The variance is so (1 − f + f·scale²) R: 1.99 R for
    1 % at 10σ.
    """

    kind: Literal["outliers"] = "outliers"
    fraction: float = param(0.01, ge=0.0, le=1.0, description="the probability that a sample is an outlier",
                            unit="1", allow_inf_nan=False)
    scale: PositiveFloat = param(10.0, description="an outlier's standard deviation, in scheduled standard "
                                 "deviations", unit="1", allow_inf_nan=False)


class AR1Noise(Section):
    """Coloured sensor noise: a stationary AR(1) process of unit variance times the scheduled standard deviation.

    ``e_k = ρ e_(k−1) + √(1 − ρ²) z_k`` with white Gaussian z, started in its stationary law (e_0 = z_0).
    """

    kind: Literal["ar1"] = "ar1"
    rho: float = param(0.9, ge=-0.999999, le=0.999999, description="ρ, the correlation of successive samples",
                       unit="1", allow_inf_nan=False)


NoiseDistribution = Annotated[Union[GaussianNoise, StudentTNoise, OutlierNoise, AR1Noise], Field(discriminator="kind")]


class NoiseSection(Section):
    """Sensors: sampling and the true noise levels."""

    sensor_period: PositiveFloat = param(1e-3, description="h, the sensor sampling period", unit="s")
    velocity_factor: NonNegativeFloat = param(
        1.0, description="velocity-noise variance = factor × position-noise variance", unit="1/s2")
    schedule: list[NoisePhase] = param(default_factory=lambda: [NoisePhase(t=0.0, R=0.0)], min_length=1,
                                       description="the noise phases, in time order")
    process: Union[NonNegativeFloat, list[NonNegativeFloat]] = param(
        0.0, description="true process-noise density on the plants, per state channel [q..., qd...]: 0 = none",
        unit="state2/s")
    distribution: NoiseDistribution = param(
        default_factory=GaussianNoise, description="the law of the sensor noise: kind = \"gaussian\" (the "
        "paper's), \"student-t\" (dof), \"outliers\" (fraction, scale) or \"ar1\" (rho); the schedule's R "
        "sets its scale (docs/theory.md, \"Sensor noise beyond the paper\")")
    quantum: NonNegativeFloat = param(
        0.0, description="the position sensors' resolution: each measured position is rounded to a whole "
        "multiple of it (an encoder's quantisation); 0 = none", unit="rad", allow_inf_nan=False)


class _Fault(Section):
    """What every fault shares: whose sensor or messages, which joints, and from when."""

    agent: PositiveInt = param(..., description="the faulty follower (1-based)")
    joints: Optional[list[PositiveInt]] = param(None, description="its faulty joints (1-based; default: every "
                                                "joint)")
    t: Number = param(..., ge=0, description="when the fault starts: at the first sensor sample at or after t",
                      unit="s")


class BiasFault(_Fault):
    """The position reading is off by a constant from t on; the noise is unchanged."""

    kind: Literal["bias"] = "bias"
    offset: Number = param(0.3, description="the offset added to the position reading", unit="rad")


class DriftFault(_Fault):
    """The position reading drifts away from t on: an offset that grows linearly."""

    kind: Literal["drift"] = "drift"
    rate: Number = param(0.05, description="the offset's growth", unit="rad/s")


class StuckFault(_Fault):
    """The position reading freezes at its value of the start sample."""

    kind: Literal["stuck"] = "stuck"


class OutlierFault(_Fault):
    """From t on, a fraction of the position readings carry a large error instead of the sensor's noise."""

    kind: Literal["outliers"] = "outliers"
    fraction: float = param(0.01, gt=0.0, le=1.0, description="the probability that a sample is an outlier",
                            unit="1")
    scale: PositiveFloat = param(10.0, le=1e6, description="an outlier's standard deviation, in the joint's "
                                 "scheduled noise standard deviations", unit="1", allow_inf_nan=False)


class ByzantineFault(_Fault):
    """From t on, the agent sends a lie in place of its estimate, with a fixed noise level.

    The lie is the true q plus a function of t, or a fixed position.  Its own control and sensing are untouched.
    """

    kind: Literal["byzantine"] = "byzantine"
    noise_level: float = param(0.01, ge=0.0, lt=1.0, description="the ω it reports for its faulty joints",
                               unit="rad2")
    position: str = param("0", description="a function of t (s) added to the true q it reports, e.g. "
                          "\"0.5*sin(10*t)\"; its reported q̇ is the true q̇ plus the function's central "
                          "difference over one sensor period", unit="rad")
    value: Optional[NumberOrList] = param(None, description="instead: a fixed position it reports (one value or "
                                          "one per faulty joint), with q̇ = 0", unit="rad")

    @field_validator("position")
    @classmethod
    def _position(cls, v):
        parse_time_function(v)
        return v

    def lie(self):
        """The function of time of ``position``."""
        return parse_time_function(self.position)


#: the fault kinds of the ``faults`` list
FAULTS = (BiasFault, DriftFault, StuckFault, OutlierFault, ByzantineFault)
Fault = Annotated[Union[FAULTS], Field(discriminator="kind")]


class SimulationSection(Section):
    """Run length, seed, initial states, plant integration and signal routing."""

    duration: PositiveFloat = param(..., description="simulated time", unit="s")
    seed: int = param(0, ge=0, le=2**53 - 1, description="seed of the initial states and of every noise stream")
    initial_position: Optional[list[tuple[Number, Number]]] = param(
        None, description="per joint [low, high] of the uniform initial positions (default: the leader's "
        "initial position ± 0.2 rad, within the URDF limits)",
        unit="rad")
    plant_integrator: Literal["euler", "heun", "rk4"] = param("rk4", description="explicit Runge-Kutta scheme "
                                                              "of the true plants")
    plant_substeps: PositiveInt = param(1, le=10_000, description="integrator steps per sensor period for the plants")
    transmit: Literal["estimate", "measurement", "measured-position"] = param(
        "estimate", description="q, q̇ in each message: the filter 'estimate', the raw 'measurement', or "
        "'measured-position' (the measured q with the filter's q̇)")
    self_signal: Literal["estimate", "measurement"] = param(
        "estimate", description="q, q̇ an agent uses for itself in the control law")
    message_delay: int = param(
        0, ge=0, le=10_000, description="communication delay in sensor periods: the neighbours use a message "
        "this many steps after it is sent (the first message until then); 0 = the paper's same-instant "
        "exchange", unit=None)
    exchange: Literal["ordered", "jacobi"] = param(
        "ordered", description="'ordered': the paper's loop, measurement -> message -> torque within one "
        "instant; 'jacobi': as a generic fixed-step co-simulation master, every link between the parts "
        "carries the previous communication point's values (messages one step later, the torque applied "
        "one step later; what the SSP systems of noisesel export-ssp run; docs/fmu.md)")
    variants: dict[str, dict[str, Any]] = param(
        default_factory=dict, description="named variants: overrides applied to this scenario, sharing its noise; "
        "a name is 1-64 letters, digits, '-', '_' or '.' (it becomes part of file names)")
    engine: Literal["auto", "native", "python"] = param(
        "auto", description="'native': the compiled core; 'python': the reference engine; 'auto': native "
        "whenever every component has a native implementation (equal results within rounding)")


    @field_validator("variants")
    @classmethod
    def _variant_names(cls, v):
        import re

        for name in v:
            if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", name) or ".." in name:
                shown = name if len(name) <= 40 else name[:37] + "..."
                raise ValueError(f"variant name {shown!r}: use 1-64 letters, digits, '-', '_' or '.', starting "
                                 "with a letter or digit (the name becomes part of file names)")
        return v


class Focus(Section):
    """Which agents and joints the figures and the headline table show (1-based)."""

    agents: Optional[list[PositiveInt]] = param(
        None, description="agents to show (default: the one most exposed to its neighbours' noise steps)")
    joints: Optional[list[PositiveInt]] = param(None, description="joints to show (default: every joint)")


class OutputSection(Section):
    """What a run writes."""

    focus: Focus = param(default_factory=Focus, description="the agents and joints the figures and the "
                         "headline show")
    dir: Optional[str] = param(None, description="results folder, relative to the config's folder and inside it "
                               "(default: results/<config name> in the working directory)")
    decimation: PositiveInt = param(1, description="store every k-th sensor sample")
    figures: bool = param(True, description="write the PNG figures")
    layout: Literal["ring", "line", "grid"] = param("ring", description="where `noisesel view` stands the "
                                                    "followers: on a ring around the leader, in a line, or on a "
                                                    "square grid, spaced by the robot's reach")


# ---------------------------------------------------------------- the model
class _ConfigBase(BaseModel):
    model_config = Section.model_config
    _source: Optional[Path] = PrivateAttr(default=None)

    @model_validator(mode="before")
    @classmethod
    def _default_kinds(cls, data):
        if isinstance(data, dict):
            data = dict(data)
            for sec, k in DEFAULT_KINDS.items():
                if isinstance(data.get(sec), dict) and "kind" not in data[sec]:
                    data[sec] = {"kind": k, **data[sec]}
                elif sec not in data and sec != "leader":
                    data[sec] = {"kind": k}
        return data

    # ------------------------------------------------------------ helpers
    @property
    def source(self) -> Optional[Path]:
        """The TOML file this config was loaded from (None if built in Python)."""
        return self._source

    @property
    def base_dir(self) -> Path:
        """Folder against which relative paths (the URDF) are resolved."""
        return self._source.parent if self._source is not None else Path.cwd()

    @property
    def name(self) -> str:
        return self._source.stem if self._source is not None else "scenario"

    def variant_names(self) -> list[str]:
        return list(self.simulation.variants)

    def variant(self, name: str) -> "_ConfigBase":
        """This scenario with variant ``name``'s overrides applied (and no variants)."""
        if name not in self.simulation.variants:
            close = difflib.get_close_matches(name, self.variant_names(), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(Problem("simulation.variants", f"no variant {name!r}{hint}"), source=self._src())
        return _VARIANT[0](self, name)

    def _src(self) -> Optional[str]:
        return str(self._source) if self._source else None

    def to_toml(self, relative_to: Optional[Path] = None) -> str:
        """The config as TOML text (defaults filled in), readable by :func:`load_config`.

        With ``relative_to`` (the folder the text will be saved in), a relative
        URDF path is rewritten so that it still points at the same file.
        """
        import os

        import tomli_w

        data = self.model_dump(mode="json", exclude_none=True)
        urdf = data["robot"].get("urdf")
        if relative_to is not None and urdf is not None and not Path(urdf).is_absolute():
            target = (self.base_dir / urdf).resolve()
            data["robot"]["urdf"] = Path(os.path.relpath(target, Path(relative_to).resolve())).as_posix()
        return tomli_w.dumps(toml_safe(data))


def _union(section: str):
    classes = tuple(kinds(section).values())
    if len(classes) == 1:
        return Annotated[classes[0], Field(discriminator="kind")]
    return Annotated[Union[classes], Field(discriminator="kind")]


@functools.lru_cache(maxsize=1)
def config_model() -> type[_ConfigBase]:
    """The Config model, with a discriminated union of every known kind per pluggable section."""
    est, sel, ctl, lead = (_union(s) for s in ("estimator", "selection", "controller", "leader"))
    return create_model(
        "Config",
        __base__=_ConfigBase,
        robot=(RobotSection, ...),
        graph=(GraphSection, ...),
        leader=(lead, ...),
        noise=(NoiseSection, Field(default_factory=NoiseSection)),
        estimator=(est, ...),
        selection=(sel, ...),
        controller=(ctl, ...),
        simulation=(SimulationSection, ...),
        output=(OutputSection, Field(default_factory=OutputSection)),
        faults=(list[Fault], Field(default_factory=list, description="sensor and agent faults: what a follower "
                                   "senses or sends goes wrong (never the truth the errors are measured on)")),
    )


#: for type hints; the runtime class is ``config_model()``
Config = _ConfigBase

registry.on_clear(config_model.cache_clear)  # a plugin installed at run time adds kinds to the model


def _no_loader(cfg, name):  # pragma: no cover - noisesel.config imports loading, which replaces this
    raise RuntimeError("Config.variant needs noisesel.config.loading (import noisesel.config)")


#: how a variant is made: applying its overrides and validating again is the loading module's job, one
#: layer step up within the config package; it installs itself here (``loading.variant_of``)
_VARIANT = [_no_loader]


def toml_safe(obj):
    """tomli-w cannot write None or tuples; drop the former, list the latter."""
    if isinstance(obj, dict):
        return {k: toml_safe(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [toml_safe(v) for v in obj]
    return obj


# ---------------------------------------------------------------- the field reference
def _type_name(annotation) -> str:
    text = getattr(annotation, "__name__", None) or str(annotation)
    for old, new in (("typing.", ""), ("Annotated[float, BeforeValidator(func=<function parse_number at ", ""),
                     ("NoneType", "none")):
        text = text.replace(old, new)
    return text


def field_reference(include_plugins: bool = True) -> str:
    """A Markdown table of every field of every section and kind: TOML path, default, unit, description.

    ``docs/config.md`` embeds it; ``noisesel schema --markdown`` prints it, and a
    test keeps the two equal.  Units are those declared with
    :func:`noisesel.components.base.param` (FMI notation; ``rad2`` is rad²).
    """
    rows = ["| key | default | unit | FMU | description |", "| --- | --- | --- | --- | --- |"]

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, f in model.model_fields.items():
            if name == "kind":
                continue
            extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
            ann = f.annotation
            nested = [a for a in (ann, *getattr(ann, "__args__", ())) if isinstance(a, type)
                      and issubclass(a, BaseModel)]
            if nested and not name == "schedule" and not name == "events":
                walk(nested[0], f"{prefix}{name}.")
                continue
            if (prefix + name, f.description) in listed:
                continue
            listed.add((prefix + name, f.description))
            if f.is_required():
                default = "required"
            elif f.default_factory is not None:
                value = f.default_factory()
                default = "one phase, R = 0" if name == "schedule" else f"`{value}`"
            else:
                default = "unset" if f.default is None else f"`{f.default}`"
            unit = extra.get("unit", "")
            fmu = extra.get("fmu", "")
            desc = (f.description or "").replace("|", "\\|")
            rows.append(f"| `{prefix}{name}` | {default} | {unit} | {fmu} | {desc} |")
            if name in ("schedule", "events"):
                walk(nested[0], f"{prefix}{name}[].")

    listed: set = set()
    sections = {"robot": RobotSection, "graph": GraphSection, "noise": NoiseSection,
                "simulation": SimulationSection, "output": OutputSection}
    for sec, model in sections.items():
        walk(model, f"{sec}.")
    for i, cls in enumerate(FAULTS):                               # the ``faults`` list, one row per kind
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        more = "; plus the fields of the kinds above that it shares" if i else ""
        rows.append(f"| **`faults[].kind = \"{cls.model_fields['kind'].default}\"`** | | | | {doc.rstrip('.')}{more} |")
        walk(cls, "faults[].")
    for sec in ("leader", "estimator", "selection", "controller"):
        found = kinds(sec) if include_plugins else registry.builtin_kinds(sec)
        for i, (kind, cls) in enumerate(found.items()):
            doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
            more = "; plus the fields of the kinds above that it shares" if i else ""
            rows.append(f"| **`{sec}.kind = \"{kind}\"`** | | | | {doc.rstrip('.')}{more} |")
            walk(cls, f"{sec}.")
    return "\n".join(rows) + "\n"
