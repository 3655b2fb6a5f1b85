"""Reading configs: TOML files, pydantic's errors in the user's words, and overrides.

Validation happens in two passes, and *all* problems of both are reported
together as one :class:`~noisesel.errors.ConfigError`, each with its TOML path:

1. pydantic checks types, ranges and unknown keys (:mod:`noisesel.config.schema`);
2. :func:`noisesel.config.checks.check_config` checks what needs the built scenario:
   the robot's DOF, the graph (Assumption 2), the noise schedule, and each
   component's own checks.
"""

from __future__ import annotations

import copy
import difflib
import tomllib
import typing
from pathlib import Path
from typing import Any, Optional

from pydantic import BaseModel, ValidationError

from noisesel.components.registry import GROUPS, kinds
from noisesel.config import schema
from noisesel.config.checks import check_config
from noisesel.config.schema import Config, config_model
from noisesel.errors import ConfigError, Problem

__all__ = ["validate", "parse_config", "load_config", "apply_overrides", "with_overrides"]

# ---------------------------------------------------------------- errors
def _loc_str(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _clean_loc(loc: tuple, data: Any) -> tuple:
    """Drop the discriminator tags pydantic inserts after a tagged section (the pluggable sections,
    ``noise.distribution``): the tag is the next part of the path when it is that section's ``kind``."""
    loc = list(loc)
    out = []
    node = data
    i = 0
    while i < len(loc):
        part = loc[i]
        out.append(part)
        child = None
        if isinstance(node, dict) and isinstance(part, str):
            child = node.get(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            child = node[part]
        if isinstance(child, dict) and i + 1 < len(loc) and isinstance(child.get("kind"), str) \
                and loc[i + 1] == child["kind"]:
            i += 1
        node = child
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


def _paths_of(key: str, data: Any, model=None, node: Any = None, prefix: str = "", depth: int = 0) -> list[str]:
    """Every dotted path of the config (its chosen kinds' fields included) whose last key is ``key``."""
    if depth > 4:
        return []
    if model is None:
        model, node = config_model(), data
    out = []
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        if name == key:
            out.append(path)
        sub = node.get(name) if isinstance(node, dict) else None
        if name in GROUPS and depth == 0:
            kind = sub.get("kind") if isinstance(sub, dict) else None
            child = kinds(name).get(kind) if kind is not None else None
            candidates = [child] if child is not None else []
        else:
            candidates = [a for a in _flatten_types(field.annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
        for child in candidates[:1]:
            out += _paths_of(key, data, child, sub, path + ".", depth + 1)
    return out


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
            known = (sorted(kinds(section)) if section in GROUPS
                     else [k.strip(" '") for k in str(err.get("ctx", {}).get("expected_tags", "")).split(",") if k.strip()])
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
            here = _loc_str(loc)
            elsewhere = [q for q in _paths_of(key, data) if q != here]
            hint = (f"; did you mean {elsewhere[0]!r}?" if elsewhere
                    else f"; did you mean {close[0]!r}?" if close else "")
            msg = f"unknown key{hint}"
        elif etype == "missing":
            msg = "required key is missing"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if prefix:
            where = f"{prefix} -> {where}" if where else prefix
        problems.append(Problem(where, msg))
    return problems


def validate(data: dict, *, source: Optional[Path], prefix: str = "") -> Config:
    try:
        cfg = config_model().model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_problems_from_pydantic(exc, data, prefix), source=str(source) if source else None) from None
    cfg._source = source
    return cfg


# ---------------------------------------------------------------- loading
def parse_config(data: dict, *, source: str | Path | None = None, check: bool = True) -> Config:
    """Validate a config given as a dict (as TOML would give it).

    With ``check`` the second validation pass (:func:`check_config`) runs
    too; problems of both passes are reported together.
    """
    src = Path(source).resolve() if source is not None else None
    shape = shape_problem(data)
    if shape:
        raise ConfigError(shape, source=str(src) if src else None)
    try:
        cfg = validate(data, source=src)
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

    Invalid keys are removed, so that defaults apply.  Where that leaves a
    required key missing inside a list item, the whole list goes (its default
    applies): deleting only the item would renumber the ones after it and
    produce false problems about them (``schedule[0].t``, say).
    """
    trimmed = copy.deepcopy(data)
    for _ in range(6):
        try:
            cfg = config_model().model_validate(trimmed)
        except ValidationError as exc:
            for err in exc.errors():
                loc = _clean_loc(tuple(err["loc"]), trimmed)
                if err["type"] == "missing":
                    loc = loc[:-1]
                    ints = [i for i, part in enumerate(loc) if isinstance(part, int)]
                    if ints:
                        loc = loc[: ints[0]]
                _delete(trimmed, loc)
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


def load_config(path: str | Path, *, check: bool = True) -> Config:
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
    return parse_config(_with_base(_read_toml(p), p), source=p, check=check)


#: a config is a small file: at most this many bytes, tables and arrays nested this deep, and this many
#: values in all (the paper's config: 4 kB, depth 4, about 120 values)
MAX_CONFIG_BYTES = 4 * 1024 ** 2
MAX_DEPTH = 32
MAX_VALUES = 1_000_000


def shape_problem(data, where: str = "") -> Optional[Problem]:
    """Why ``data`` (a parsed config or override) is too deep or too large to be a config, or ``None``.

    Walks the structure without recursion, so that no input reaches Python's recursion limit.
    """
    stack = [(data, 0, where)]
    count = 0
    while stack:
        node, depth, path = stack.pop()
        count += 1
        if count > MAX_VALUES:
            return Problem(where, f"holds more than {MAX_VALUES} values; a config is a small file")
        if depth > MAX_DEPTH:
            return Problem(path.split("[")[0][:120], f"tables or arrays nested more than {MAX_DEPTH} deep")
        if isinstance(node, dict):
            stack += [(v, depth + 1, f"{path}.{k}" if path else str(k)) for k, v in node.items()]
        elif isinstance(node, (list, tuple)):
            stack += [(v, depth + 1, f"{path}[{i}]") for i, v in enumerate(node)]
    return None


def _read_toml(p: Path) -> dict:
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(Problem(str(p), f"is {size / 1024 ** 2:.0f} MB; a config is at most "
                                      f"{MAX_CONFIG_BYTES // 1024 ** 2} MB"))
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(Problem(str(p), f"malformed TOML: {exc}")) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(Problem(str(p), f"not a UTF-8 text file ({exc})")) from None
    except RecursionError:
        raise ConfigError(Problem(str(p), "tables or arrays nested too deeply to be a config")) from None
    except OSError as exc:
        raise ConfigError(Problem(str(p), f"cannot be read ({exc.strerror or exc})")) from None
    shape = shape_problem(data)
    if shape:
        raise ConfigError(shape, source=str(p))
    return data


def _with_base(data: dict, p: Path, seen: tuple = ()) -> dict:
    """``extends = "../paper.toml"``: the base scenario (itself possibly extending another) with this
    file's tables merged over it, as ``--set`` would merge them.  The base's relative URDF path is
    rewritten so that it still points at the same file."""
    import os

    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(Problem(f"{p}: extends", "must be the path of a scenario TOML, relative to this file"))
    bp = (p.parent / base).resolve()
    if bp == p.resolve() or bp in seen:
        raise ConfigError(Problem(f"{p}: extends", f"{base!r} leads back to this file (a cycle)"))
    if not bp.is_file():
        raise ConfigError(Problem(f"{p}: extends", f"{base!r}: no such file (relative to {p.parent})"))
    merged = _with_base(_read_toml(bp), bp, seen + (p.resolve(),))
    urdf = merged.get("robot", {}).get("urdf") if isinstance(merged.get("robot"), dict) else None
    if isinstance(urdf, str) and not Path(urdf).is_absolute():
        merged["robot"]["urdf"] = Path(os.path.relpath(bp.parent / urdf, p.parent.resolve())).as_posix()
    apply_overrides(merged, data, f"{p.name} over {bp.name}")
    return merged


# ---------------------------------------------------------------- overrides
def apply_overrides(data: dict, overrides: dict, where: str) -> None:
    """Apply dotted-key or nested overrides to ``data`` in place.

    A table that changes the ``kind`` of a pluggable section replaces that
    section; anything else is merged key by key.
    """
    for key, value in overrides.items():
        parts = key.split(".")
        if any("[" in part for part in parts):
            _set_indexed(data, key, value, where)
            continue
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
                apply_overrides(node[last], value, f"{where}.{key}")
        elif len(parts) == 2 and parts[0] in GROUPS and last == "kind" and value != node.get("kind"):
            data[parts[0]] = {"kind": value}
        else:
            node[last] = copy.deepcopy(value)


def _set_indexed(data: dict, key: str, value: Any, where: str) -> None:
    """``noise.schedule[1].R = value``: a key whose parts may index an existing array (0-based)."""
    import re

    node: Any = data
    steps: list = []
    for part in key.split("."):
        m = re.fullmatch(r"([^\[\]]+)((?:\[\d+\])*)", part)
        if m is None:
            raise ConfigError(Problem(f"{where}.{key}", f"{part!r}: write an array index as name[0]"))
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        shown = key if last else "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in steps[:i + 1])[1:]
        if isinstance(step, int):
            if not isinstance(node, list):
                raise ConfigError(Problem(f"{where}.{key}", f"'{shown}' indexes something that is not an array"))
            if step >= len(node):
                raise ConfigError(Problem(f"{where}.{key}", f"index {step} is out of range: the array has "
                                          f"{len(node)} item(s) (indices start at 0)"))
        elif not isinstance(node, dict):
            raise ConfigError(Problem(f"{where}.{key}", f"'{shown}' is inside something that is not a table"))
        if last:
            node[step] = copy.deepcopy(value)
        else:
            node = node[step] if isinstance(step, int) else node.setdefault(step, {})


def with_overrides(config: Config, overrides: dict[str, Any]) -> Config:
    """A new validated config with dotted-key overrides, e.g. ``{"controller.kappa": 4}``.

    Problems are attributed to "<file> with overrides", since the file itself may be fine.
    """
    shape = shape_problem(overrides, "--set")
    if shape:
        raise ConfigError(shape)
    data = config.model_dump(mode="python")
    apply_overrides(data, overrides, "--set")
    label = f"{config._src() or 'config'} with overrides {', '.join(sorted(overrides))}"[:300]
    try:
        cfg = validate(data, source=config.source)
    except ConfigError as exc:
        raise exc.with_source(label) from None
    problems = check_config(cfg)
    if problems:
        raise ConfigError(problems, source=label)
    return cfg


def variant_of(cfg: Config, name: str) -> Config:
    """``cfg`` with variant ``name``'s overrides applied and validated again (``Config.variant``'s work)."""
    data = cfg.model_dump(mode="python")
    data["simulation"]["variants"] = {}
    apply_overrides(data, cfg.simulation.variants[name], f"simulation.variants.{name}")
    return validate(data, source=cfg._source, prefix=f"simulation.variants.{name}")


schema._VARIANT[0] = variant_of
