"""Where component kinds come from: the built-ins and third-party entry points.

Each pluggable section of a config has an entry-point group:

========================  ==========================
config section            entry-point group
========================  ==========================
``[estimator]``           ``noisesel.estimators``
``[selection]``           ``noisesel.selection``
``[controller]``          ``noisesel.controllers``
``[leader]``              ``noisesel.leaders``
========================  ==========================

An entry point names a :class:`~noisesel.components.base.Component` subclass whose
``kind`` field is a one-value ``Literal``.  ``docs/plugins.md`` shows how.
"""

from __future__ import annotations

import functools
import importlib.metadata
import inspect
import keyword
import re
import typing
import warnings

from pydantic import BaseModel, TypeAdapter, ValidationError

from noisesel.components.base import Component, Section
from noisesel.errors import ConfigError
from noisesel.units import base_units

__all__ = ["GROUPS", "kinds", "builtin_kinds", "kind_of", "contract_problems", "clear_cache", "on_clear"]

#: config section -> entry-point group
GROUPS = {
    "estimator": "noisesel.estimators",
    "selection": "noisesel.selection",
    "controller": "noisesel.controllers",
    "leader": "noisesel.leaders",
}


def kind_of(cls: type) -> str:
    """The single ``kind`` value of a component class."""
    field = getattr(cls, "model_fields", {}).get("kind")
    if field is None:
        raise TypeError(f"{cls.__name__} has no 'kind' field")
    args = typing.get_args(field.annotation)
    if typing.get_origin(field.annotation) is not typing.Literal or len(args) != 1:
        raise TypeError(f"{cls.__name__}.kind must be a Literal with exactly one value")
    return str(args[0])


#: a kind's name: lower-case words joined by '-' (a TOML string, a CLI value, an FMU identifier part)
_KIND = re.compile(r"[a-z][a-z0-9]*(-[a-z0-9]+)*")
#: a field's name: a TOML bare key that is also a Python identifier
_FIELD = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: the contract's methods, and the arguments each takes after self
_METHODS = {"build": ("ctx",), "check": ("ctx",), "advice": ("ctx",), "native_spec": ("ctx",)}


def contract_problems(cls) -> list[str]:
    """What keeps ``cls`` from being a kind, each as one sentence; empty when it conforms.

    Checked when a plugin registers (a kind with problems is skipped with a warning that lists them) and
    by :func:`noisesel.components.testing.check_component`:

    * a :class:`~noisesel.components.base.Component` subclass with a one-value ``kind`` Literal whose value
      is lower-case words joined by ``-``;
    * that defines ``build(self, ctx)``, and whose overridden contract methods keep the argument name
      ``ctx``;
    * whose field names are TOML bare keys, neither Python keywords nor names of the contract's methods;
    * whose defaults validate, and whose declared units FMI can express;
    * whose nested sections are :class:`~noisesel.components.base.Section` s (a plain pydantic model
      would be mutable, would accept unknown keys, and its ``param(fmu=...)`` fields would not become FMU
      parameters).
    """
    if not (isinstance(cls, type) and issubclass(cls, Component)):
        return [f"{cls!r} is not a noisesel.components.base.Component subclass"]
    name = cls.__name__
    out = []
    try:
        kind = kind_of(cls)
        if not _KIND.fullmatch(kind):
            out.append(f"{name}: kind {kind!r} must be lower-case words joined by '-' (e.g. 'inverse-variance')")
    except TypeError as exc:
        out.append(str(exc))
    if cls.build is Component.build:
        out.append(f"{name} does not define build(self, ctx)")
    for meth, args in _METHODS.items():
        fn = getattr(cls, meth, None)
        if fn is None or fn is getattr(Component, meth):
            continue
        params = list(inspect.signature(fn).parameters)[1:]
        if tuple(params) != args:
            out.append(f"{name}.{meth} takes ({', '.join(params)}); the contract calls it as {meth}(ctx)")
    reserved = {m for m in dir(Component) if not m.startswith("_")} - set(Component.model_fields)
    for field, info in cls.model_fields.items():
        if not _FIELD.fullmatch(field) or keyword.iskeyword(field):
            out.append(f"{name}.{field}: a field name must be letters, digits and '_', starting with a letter, "
                       "and not a Python keyword (it is a TOML key)")
        elif field in reserved:
            out.append(f"{name}.{field}: the field shadows the contract's {field}; rename it")
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        if extra.get("unit"):
            try:
                base_units(extra["unit"])
            except ConfigError:
                out.append(f"{name}.{field}: unit {extra['unit']!r} is not one FMI can express (symbols kg, m, "
                           "s, A, K, mol, cd, rad, N and 1, joined by '.', one '/', integer powers)")
        out += [f"{name}.{field}: {why}" for why in _nested_problems(info.annotation)]
        if not info.is_required():
            default = info.get_default(call_default_factory=True)
            hint = typing.Annotated[(info.annotation, *info.metadata)] if info.metadata else info.annotation
            try:
                TypeAdapter(hint).validate_python(default)
            except ValidationError as exc:
                out.append(f"{name}.{field}: its default {default!r} does not validate ({_first(exc)})")
    if not out and not any(f.is_required() for f in cls.model_fields.values()):
        try:  # the model's own validators too, on every default together
            cls()
        except ValidationError as exc:
            out.append(f"{name}: its defaults do not validate together ({_first(exc)})")
    return out


def _first(exc: ValidationError) -> str:
    errs = exc.errors()
    if not errs:
        return str(exc)
    where = ".".join(str(x) for x in errs[0]["loc"])
    return f"{where}: {errs[0]['msg']}" if where else errs[0]["msg"]


def _nested_problems(annotation) -> list[str]:
    """A nested pydantic model that is not a Section, anywhere in a field's type."""
    found = []
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        if not issubclass(annotation, (Section, Component)):
            found.append(f"the nested section {annotation.__name__} must derive from "
                         "noisesel.components.base.Section (frozen, no unknown keys, FMU parameters kept)")
    for arg in typing.get_args(annotation):
        found += _nested_problems(arg)
    return found


def _builtins(section: str) -> tuple[type[Component], ...]:
    if section == "estimator":
        from noisesel.components.baselines import BASELINE_ESTIMATORS
        from noisesel.components.estimator import BUILTIN_ESTIMATORS

        b = BUILTIN_ESTIMATORS + BASELINE_ESTIMATORS
    elif section == "selection":
        from noisesel.components.selection import BUILTIN_SELECTION as b
    elif section == "controller":
        from noisesel.components.control import BUILTIN_CONTROLLERS as b
    elif section == "leader":
        from noisesel.components.leader import BUILTIN_LEADERS as b
    else:
        raise KeyError(section)
    return b


def builtin_kinds(section: str) -> dict[str, type[Component]]:
    """The kinds noisesel itself provides for ``section`` (no plugins)."""
    return {kind_of(c): c for c in _builtins(section)}


@functools.lru_cache(maxsize=None)
def kinds(section: str) -> dict[str, type[Component]]:
    """All kinds available for ``section``: built-ins first, then entry-point plugins.

    A plugin that fails to load, or that is not a proper component, is
    skipped with a warning naming it; it never breaks the built-ins.
    """
    out: dict[str, type[Component]] = {kind_of(c): c for c in _builtins(section)}
    for ep in importlib.metadata.entry_points(group=GROUPS[section]):
        try:
            cls = ep.load()
            bad = contract_problems(cls)
            if bad:
                raise TypeError("; ".join(bad))
            k = kind_of(cls)
        except Exception as exc:  # a broken plugin must not break the built-ins
            warnings.warn(f"skipping plugin {ep.name!r} of group {GROUPS[section]!r} ({ep.value}): {exc}",
                          RuntimeWarning, stacklevel=2)
            continue
        if k in out and out[k] is not cls:
            warnings.warn(f"plugin {ep.value} redefines kind {k!r} of [{section}]; keeping the first",
                          RuntimeWarning, stacklevel=2)
            continue
        out[k] = cls
    return out


#: what else caches the kinds (the config layer's pydantic model): called by :func:`clear_cache`
_ON_CLEAR: list = []


def on_clear(fn) -> None:
    """Have ``fn()`` called whenever the discovered kinds are forgotten (a layer above that caches them)."""
    _ON_CLEAR.append(fn)


def clear_cache() -> None:
    """Forget discovered plugins (after installing one in a running process)."""
    kinds.cache_clear()
    for fn in _ON_CLEAR:
        fn()
