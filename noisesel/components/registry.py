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
import typing
import warnings

from noisesel.components.base import Component

__all__ = ["GROUPS", "kinds", "builtin_kinds", "kind_of", "clear_cache"]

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
            if not (isinstance(cls, type) and issubclass(cls, Component)):
                raise TypeError("it is not a noisesel.components.base.Component subclass")
            if not callable(getattr(cls, "build", None)):
                raise TypeError("it has no build(ctx) method")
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
