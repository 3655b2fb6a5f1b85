"""Scenario configuration: pydantic models loaded from TOML.

A scenario has the sections ``robot``, ``graph``, ``leader``, ``noise``,
``estimator``, ``selection``, ``controller``, ``simulation`` and ``output``.
The pluggable sections (``leader``, ``estimator``, ``selection``,
``controller``) pick their implementation with ``kind``; plugins add kinds
through entry points (:mod:`noisesel.registry`).

Validation happens in two passes, and *all* problems of both are reported
together as one :class:`~noisesel.errors.ConfigError`, each with its TOML path:

1. pydantic checks types, ranges and unknown keys;
2. :func:`check_config` checks what needs the robot (vector lengths equal to
   its DOF), the graph (Assumption 2), the noise schedule and timing
   (T_ns a multiple of the sensor period).
"""

from __future__ import annotations

import copy
import difflib
import functools
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
from pydantic import (
    BaseModel,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    PrivateAttr,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from .base import Section, finite_nonnegative
from .errors import ConfigError, Problem
from .expr import Number
from .limits import FootprintProblem
from .registry import GROUPS, kinds

__all__ = [
    "RobotSection", "GraphSection", "GraphEvent", "NoisePhase", "NoiseSection", "SimulationSection",
    "OutputSection", "config_model", "load_config", "parse_config", "check_config", "with_overrides",
    "DEFAULT_KINDS", "Config",
]

#: kind used when a pluggable section omits ``kind``
DEFAULT_KINDS = {"estimator": "inverse-wishart-window", "selection": "noise-threshold", "controller": "ntsm",
                 "leader": "sinusoid"}

MatrixLike = Union[float, list[float], list[list[float]]]


# ---------------------------------------------------------------- sections
class RobotSection(Section):
    """The followers' robot: a URDF file or an example-robot-data name."""

    urdf: Optional[str] = Field(None, description="URDF path, relative to the config file")
    name: Optional[str] = Field(None, description="example-robot-data robot name (`noisesel robots`)")
    locked_joints: dict[str, Number] = Field(default_factory=dict, description="joint -> locked position")
    gravity: Union[Number, list[Number]] = Field(9.81, description="m/s² along −z, or a 3-vector")
    threads: Optional[PositiveInt] = Field(None, description="threads for the batched ABA (default 1; more "
                                           "only helps on an idle machine, see docs/performance.md)")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.urdf is None) == (self.name is None):
            raise ValueError("give exactly one of 'urdf' and 'name'")
        return self


class GraphEvent(Section):
    """A change of topology at time ``t``: links removed or (re)added."""

    t: Number = Field(..., gt=0, description="time of the change (s)")
    remove: list[tuple[int, int]] = Field(default_factory=list, description="links [i, j] (1-based) to drop")
    add: list[tuple[int, int]] = Field(default_factory=list, description="links [i, j] (1-based) to add")
    directed: bool = Field(False, description="change only a_ij, not a_ji")


class GraphSection(Section):
    """Section 2.1: adjacency A among followers and leader links b."""

    topology: Optional[Literal["complete", "ring", "line", "star"]] = Field(
        None, description="a named topology on n followers (or give 'adjacency')")
    n: Optional[PositiveInt] = Field(None, description="number of followers, with 'topology'")
    adjacency: Optional[list[list[float]]] = Field(None, description="A: a_ij > 0 if i receives j")
    leader: list[float] = Field(..., description="b: b_i > 0 if follower i receives the leader")
    events: list[GraphEvent] = Field(default_factory=list, description="time-varying topology")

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

    t: Number = Field(..., ge=0, description="start of the phase (s)")
    R: MatrixLike = Field(..., description="position-noise variance (rad²): one value, one per agent, "
                          "or an n×m matrix (rows = agents; the paper prints its transpose)")

    @field_validator("R")
    @classmethod
    def _R(cls, v):
        return finite_nonnegative(v, "R")


class NoiseSection(Section):
    """Sensors: sampling and the true noise levels."""

    sensor_period: PositiveFloat = Field(1e-3, description="h, the sensor sampling period (s)")
    velocity_factor: NonNegativeFloat = Field(
        1.0, description="velocity-noise variance = factor × position-noise variance ((rad/s)² per rad²)")
    schedule: list[NoisePhase] = Field(default_factory=lambda: [NoisePhase(t=0.0, R=0.0)], min_length=1)
    process: Union[NonNegativeFloat, list[NonNegativeFloat]] = Field(
        0.0, description="true process-noise density on the plants (state²/s): 0 = none")


class SimulationSection(Section):
    """Run length, seed, initial states, plant integration and signal routing."""

    duration: PositiveFloat = Field(..., description="simulated time (s)")
    seed: int = Field(0, ge=0, description="seed of the initial states and of every noise stream (a "
                      "non-negative integer, as numpy's SeedSequence needs)")
    initial_position: Optional[list[tuple[Number, Number]]] = Field(
        None, description="per joint [low, high] (rad) of the uniform initial positions (default: URDF limits)")
    plant_integrator: Literal["euler", "heun", "rk4"] = "rk4"
    plant_substeps: PositiveInt = Field(1, description="integrator steps per sensor period for the plants")
    transmit: Literal["estimate", "measurement"] = Field(
        "estimate", description="q, q̇ in each message: the filter estimate or the raw measurement")
    self_signal: Literal["estimate", "measurement"] = Field(
        "estimate", description="q, q̇ an agent uses for itself in the control law")
    variants: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="named variants: overrides applied to this scenario, sharing its noise")


class OutputSection(Section):
    """What a run writes."""

    dir: Optional[str] = Field(None, description="results folder, relative to the config's folder and inside it "
                               "(default: results/<config name> in the working directory)")
    decimation: PositiveInt = Field(1, description="store every k-th sensor sample")
    figures: bool = Field(True, description="write the PNG figures")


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
        data = self.model_dump(mode="python")
        data["simulation"]["variants"] = {}
        _apply_overrides(data, self.simulation.variants[name], f"simulation.variants.{name}")
        return _validate(data, source=self._source, prefix=f"simulation.variants.{name}")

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
        return tomli_w.dumps(_toml_safe(data))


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
    )


#: for type hints; the runtime class is ``config_model()``
Config = _ConfigBase


# ---------------------------------------------------------------- errors
def _loc_str(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _clean_loc(loc: tuple, data: Any) -> tuple:
    """Drop the discriminator tags pydantic inserts after pluggable sections."""
    loc = list(loc)
    out = []
    i = 0
    while i < len(loc):
        out.append(loc[i])
        if isinstance(loc[i], str) and loc[i] in GROUPS and len(out) == 1 and i + 1 < len(loc):
            tag = data.get(loc[i], {}).get("kind") if isinstance(data, dict) else None
            if isinstance(tag, str) and loc[i + 1] == tag:
                i += 1
        i += 1
    return tuple(out)


def _model_at(loc: tuple, data: Any):
    """Best effort: the pydantic model class that owns the field at ``loc``."""
    model = config_model()
    node = data
    for part in loc:
        if isinstance(part, int):
            node = node[part] if isinstance(node, list) and part < len(node) else None
            continue
        field = model.model_fields.get(part) if model is not None else None
        node = node.get(part) if isinstance(node, dict) else None
        if field is None:
            return None
        ann = field.annotation
        candidates = [a for a in _flatten_types(ann) if isinstance(a, type) and issubclass(a, BaseModel)]
        if part in GROUPS and isinstance(node, dict):
            model = kinds(part).get(node.get("kind"))
        elif candidates:
            model = candidates[0]
        else:
            return None
    return model


def _flatten_types(ann) -> list:
    args = typing.get_args(ann)
    if not args:
        return [ann]
    out = []
    for a in args:
        out += _flatten_types(a)
    return out


def _problems_from_pydantic(exc: ValidationError, data: Any, prefix: str = "") -> list[Problem]:
    problems = []
    for err in exc.errors():
        loc = _clean_loc(tuple(err["loc"]), data)
        where = _loc_str(loc)
        msg = err["msg"]
        etype = err["type"]
        if etype == "union_tag_invalid":
            section = str(loc[0]) if loc else ""
            known = sorted(kinds(section)) if section in GROUPS else []
            tag = err.get("ctx", {}).get("tag", "?")
            close = difflib.get_close_matches(str(tag), known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            where = _loc_str(loc + ("kind",))
            msg = f"unknown kind {tag!r}{hint} Known kinds: {', '.join(known)}"
        elif etype == "extra_forbidden":
            parent = _model_at(loc[:-1], data)
            key = str(loc[-1])
            names = list(parent.model_fields) if parent is not None else []
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            msg = f"unknown key{hint}"
        elif etype == "missing":
            msg = "required key is missing"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if prefix:
            where = f"{prefix} -> {where}" if where else prefix
        problems.append(Problem(where, msg))
    return problems


def _validate(data: dict, *, source: Optional[Path], prefix: str = "") -> _ConfigBase:
    try:
        cfg = config_model().model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_problems_from_pydantic(exc, data, prefix), source=str(source) if source else None) from None
    cfg._source = source
    return cfg


# ---------------------------------------------------------------- loading
def parse_config(data: dict, *, source: str | Path | None = None, check: bool = True) -> _ConfigBase:
    """Validate a config given as a dict (as TOML would give it).

    With ``check`` the second validation pass (:func:`check_config`) runs
    too; problems of both passes are reported together.
    """
    src = Path(source).resolve() if source is not None else None
    try:
        cfg = _validate(data, source=src)
    except ConfigError as exc:
        if not check:
            raise
        # Report the second pass too, as far as it can run: drop the offending keys
        # (falling back to defaults) and check what remains.
        problems = list(exc.problems)
        seen = {p.where for p in problems}
        rest = _second_pass_on_remainder(data, src)
        problems += [p for p in rest if not any(p.where.startswith(w) for w in seen if w)]
        raise ConfigError(problems, source=exc.source) from None
    if check:
        problems = check_config(cfg)
        if problems:
            raise ConfigError(problems, source=str(src) if src else None)
    return cfg


def _second_pass_on_remainder(data: dict, src) -> list[Problem]:
    """Run :func:`check_config` on ``data`` with its invalid parts cut away (best effort).

    Invalid keys are removed (so that defaults apply); where that leaves a
    required key missing, the enclosing table or list item goes too.
    """
    trimmed = copy.deepcopy(data)
    for _ in range(6):
        try:
            cfg = config_model().model_validate(trimmed)
        except ValidationError as exc:
            for err in exc.errors():
                loc = _clean_loc(tuple(err["loc"]), trimmed)
                _delete(trimmed, loc[:-1] if err["type"] == "missing" else loc)
            continue
        cfg._source = src
        try:
            return check_config(cfg)
        except ConfigError:
            return []
    return []


def _delete(node, loc: tuple) -> None:
    for part in loc[:-1]:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return
    if not loc:
        return
    try:
        del node[loc[-1]]
    except (KeyError, IndexError, TypeError):
        pass


def load_config(path: str | Path, *, check: bool = True) -> _ConfigBase:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ConfigError
        For a missing or malformed file and for every invalid value, each
        named by its TOML path.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(Problem(str(p), "is a folder; give a scenario .toml file (e.g. configs/paper.toml)"))
    if not p.is_file():
        raise ConfigError(Problem(str(p), "config file not found"))
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(Problem(str(p), f"malformed TOML: {exc}")) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(Problem(str(p), f"not a UTF-8 text file ({exc})")) from None
    return parse_config(data, source=p, check=check)


# ---------------------------------------------------------------- overrides
def _apply_overrides(data: dict, overrides: dict, where: str) -> None:
    """Apply dotted-key or nested overrides to ``data`` in place.

    A table that changes the ``kind`` of a pluggable section replaces that
    section; anything else is merged key by key.
    """
    for key, value in overrides.items():
        parts = key.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict):
                raise ConfigError(Problem(f"{where}.{key}", f"'{'.'.join(parts[:i])}' is not a table"))
            node = node.setdefault(part, {})
        last = parts[-1]
        if not isinstance(node, dict):
            raise ConfigError(Problem(f"{where}.{key}", f"'{'.'.join(parts[:-1])}' is not a table"))
        if isinstance(value, dict) and isinstance(node.get(last), dict):
            if len(parts) == 1 and last in GROUPS and "kind" in value and value["kind"] != node[last].get("kind"):
                node[last] = copy.deepcopy(value)
            else:
                _apply_overrides(node[last], value, f"{where}.{key}")
        elif len(parts) == 2 and parts[0] in GROUPS and last == "kind" and value != node.get("kind"):
            data[parts[0]] = {"kind": value}
        else:
            node[last] = copy.deepcopy(value)


def with_overrides(config: _ConfigBase, overrides: dict[str, Any]) -> _ConfigBase:
    """A new validated config with dotted-key overrides, e.g. ``{"controller.kappa": 4}``.

    Problems are attributed to "<file> with overrides", since the file itself may be fine.
    """
    data = config.model_dump(mode="python")
    _apply_overrides(data, overrides, "--set")
    label = f"{config._src() or 'config'} with overrides {', '.join(sorted(overrides))}"
    try:
        cfg = _validate(data, source=config.source)
    except ConfigError as exc:
        raise exc.with_source(label) from None
    problems = check_config(cfg)
    if problems:
        raise ConfigError(problems, source=label)
    return cfg


def _toml_safe(obj):
    """tomli-w cannot write None or tuples; drop the former, list the latter."""
    if isinstance(obj, dict):
        return {k: _toml_safe(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_toml_safe(v) for v in obj]
    return obj


# ---------------------------------------------------------------- second pass
def _shape_problem(where: str, value, allowed: list[tuple], what: str) -> Optional[Problem]:
    shape = np.shape(np.asarray(value, dtype=float)) if value is not None else None
    if shape in allowed:
        return None
    desc = " or ".join("a number" if s == () else f"{s[0]} values" if len(s) == 1 else f"a {s[0]}×{s[1]} matrix"
                       for s in allowed)
    return Problem(where, f"{what} needs {desc}; got shape {shape}")


def check_config(cfg: _ConfigBase) -> list[Problem]:
    """The second validation pass: everything that needs the robot, the graph or timing.

    Returns every problem found (empty when the config is sound).
    """

    problems: list[Problem] = []
    # robot
    robot = None
    try:
        robot = load_robot(cfg)
    except ConfigError as exc:
        problems += [Problem(p.where if p.where.startswith("robot") else f"robot ({p.where})", p.message)
                     for p in exc.problems]
    m = robot.nv if robot is not None else None
    # graph
    g = cfg.graph
    n = None
    if g.adjacency is not None:
        try:
            A = np.asarray(g.adjacency, dtype=float)
        except ValueError:
            A = None
            problems.append(Problem("graph.adjacency", "rows have different lengths"))
        if A is not None:
            if A.ndim != 2 or A.shape[0] != A.shape[1]:
                problems.append(Problem("graph.adjacency", f"must be a square matrix; got shape {A.shape}"))
                A = None
            elif not np.all(np.isfinite(A)) or np.any(A < 0):
                problems.append(Problem("graph.adjacency", "entries must be finite and non-negative"))
                A = None
            elif np.any(np.diag(A) != 0):
                problems.append(Problem("graph.adjacency", "the diagonal must be zero (no self-loops)"))
                A = None
        n = A.shape[0] if A is not None else None
    else:
        n = g.n
        if n is not None and n < 2:
            problems.append(Problem("graph.n", "needs at least 2 followers"))
            n = None
    if n is not None and len(g.leader) != n:
        problems.append(Problem("graph.leader", f"b needs {n} values (one per follower); got {len(g.leader)}"))
    graph = None
    if n is not None and len(g.leader) == n and not any(p.where.startswith("graph") for p in problems):
        graph, gp = _build_graph(cfg, n)
        problems += gp
    # noise schedule
    times = [ph.t for ph in cfg.noise.schedule]
    if times[0] != 0:
        problems.append(Problem("noise.schedule[0].t", "the first phase must start at t = 0"))
    for i in range(1, len(times)):
        if times[i] <= times[i - 1]:
            problems.append(Problem(f"noise.schedule[{i}].t", f"times must increase strictly; {times[i]} follows "
                                    f"{times[i - 1]}"))
    if n is not None and m is not None:
        for i, ph in enumerate(cfg.noise.schedule):
            p = _shape_problem(f"noise.schedule[{i}].R", ph.R, [(), (n,), (n, m)], "R")
            if p:
                problems.append(p)
    if m is not None:
        p = _shape_problem("noise.process", cfg.noise.process, [(), (2 * m,)], "process noise")
        if p:
            problems.append(p)
    # timing
    h = cfg.noise.sensor_period
    period = getattr(cfg.selection, "period", None)
    if period is not None:
        ratio = period / h
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            problems.append(Problem("selection.period", f"T_ns = {period} s must be a whole multiple of the "
                                    f"sensor period {h} s"))
    if cfg.simulation.duration < h:
        problems.append(Problem("simulation.duration", f"must be at least one sensor period ({h} s)"))
    # size: too many steps, or a recording that would not fit in memory (noisesel.limits)
    if n is not None and m is not None:
        from .limits import footprint_problems

        problems += footprint_problems(cfg, n, m)
    # per-joint and per-agent vectors
    if m is not None:
        xi = getattr(cfg.selection, "xi", None)
        if xi is not None:
            p = _shape_problem("selection.xi", xi, [(), (m,)], "ξ")
            if p:
                problems.append(p)
        for key in ("offset", "amplitude", "frequency", "phase", "position"):
            if hasattr(cfg.leader, key):
                p = _shape_problem(f"leader.{key}", getattr(cfg.leader, key), [(), (m,)], f"leader.{key}")
                if p:
                    problems.append(p)
        init = cfg.simulation.initial_position
        if init is not None:
            if len(init) != m:
                problems.append(Problem("simulation.initial_position", f"needs {m} [low, high] pairs (one per "
                                        f"joint); got {len(init)}"))
            for k, (lo, hi) in enumerate(init):
                if lo > hi:
                    problems.append(Problem(f"simulation.initial_position[{k}]", f"low {lo} exceeds high {hi}"))
        est = cfg.estimator
        ukf = getattr(est, "ukf", None)
        if ukf is not None:
            pdim = 2 * m if ukf.measure == "full" else m
            p = _shape_problem("estimator.prior_scale", getattr(est, "prior_scale", 0.0), [(), (pdim,)],
                               "the prior scale")
            if p:
                problems.append(p)
            p = _shape_problem("estimator.process_noise.density", est.process_noise.density, [(), (2 * m,)],
                               "the process-noise density")
            if p:
                problems.append(p)
            if ukf.measure == "position" and "measurement" in (cfg.simulation.transmit, cfg.simulation.self_signal):
                problems.append(Problem("simulation.transmit", "raw velocity measurements do not exist when "
                                        "estimator.ukf.measure = 'position'; use 'estimate'"))
    if n is not None:
        ctl = cfg.controller
        for key in ("beta", "kappa"):
            if hasattr(ctl, key):
                p = _shape_problem(f"controller.{key}", getattr(ctl, key), [(), (n,)], key)
                if p:
                    problems.append(p)
        if hasattr(ctl, "alphas"):
            try:
                a = ctl.alphas(n)
                if a.shape != (n,):
                    problems.append(Problem("controller.alpha", f"needs 1 or {n} values; got {a.size}"))
            except ValueError as exc:
                problems.append(Problem("controller.alpha", str(exc)))
    # output.dir: a shared config must not write outside its own folder
    if cfg.output.dir is not None:
        d = Path(cfg.output.dir)
        if d.is_absolute() or ".." in d.parts:
            problems.append(Problem("output.dir", f"{cfg.output.dir!r} leaves the config's folder; a config may "
                                    "only name a folder inside its own (use --out to write elsewhere)"))
    # variants: each must validate on its own
    for name in cfg.variant_names():
        try:
            v = cfg.variant(name)
            problems += [Problem(f"simulation.variants.{name} -> {p.where}", p.message) for p in check_config(v)
                         if not p.where.startswith("robot") and not isinstance(p, FootprintProblem)]
        except ConfigError as exc:
            problems += exc.problems
    return problems


def load_robot(cfg: _ConfigBase):
    """The RobotModel a config names (relative URDF paths from the config's folder)."""
    from .robot import RobotModel

    r = cfg.robot
    kw = dict(locked_joints=r.locked_joints, gravity=r.gravity, threads=r.threads)
    if r.urdf is not None:
        p = Path(r.urdf)
        if not p.is_absolute():
            p = (cfg.base_dir / p).resolve()
        try:
            return RobotModel.from_urdf(p, **kw)
        except ConfigError as exc:
            raise ConfigError([Problem(pr.where if pr.where.startswith("robot.") else
                                       (f"robot.urdf ({pr.where})" if pr.where else "robot.urdf"), pr.message)
                               for pr in exc.problems]) from None
    return RobotModel.from_example(r.name, **kw)


def _build_graph(cfg: _ConfigBase, n: int):
    """The Graph of a config, and the problems of its schedule (Assumption 2 per phase)."""
    from .graph import Graph, assumption2_problems, named_topology

    g = cfg.graph
    A0 = named_topology(g.topology, n) if g.topology is not None else np.asarray(g.adjacency, dtype=float)
    b = np.asarray(g.leader, dtype=float)
    problems: list[Problem] = []
    times, mats = [0.0], [A0]
    A = A0.copy()
    last = 0.0
    for i, ev in enumerate(g.events):
        if ev.t <= last:
            problems.append(Problem(f"graph.events[{i}].t", f"times must increase strictly; {ev.t} follows {last}"))
        last = ev.t
        A = A.copy()
        for key, val in (("remove", 0.0), ("add", 1.0)):
            for k, (a_i, a_j) in enumerate(getattr(ev, key)):
                if not (1 <= a_i <= n and 1 <= a_j <= n) or a_i == a_j:
                    problems.append(Problem(f"graph.events[{i}].{key}[{k}]",
                                            f"[{a_i}, {a_j}] is not a link between two followers 1..{n}"))
                    continue
                A[a_i - 1, a_j - 1] = val
                if not ev.directed:
                    A[a_j - 1, a_i - 1] = val
        times.append(float(ev.t))
        mats.append(A)
    for k, Ak in enumerate(mats):
        for msg in assumption2_problems(Ak, b):
            where = "graph" if k == 0 else f"graph.events[{k - 1}]"
            when = "" if k == 0 else f" from t = {times[k]} s"
            problems.append(Problem(where, f"Assumption 2 is violated{when}: {msg}"))
    return Graph(np.array(times), np.array(mats), b), problems


def build_graph(cfg: _ConfigBase):
    """The :class:`~noisesel.graph.Graph` of a valid config."""
    n = len(cfg.graph.leader)
    graph, problems = _build_graph(cfg, n)
    if problems:
        raise ConfigError(problems, source=cfg._src())
    return graph
