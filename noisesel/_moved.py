"""The module paths of noisesel 0.1's flat layout, kept importable for one release.

``import noisesel.base`` (or ``noisesel.control``, ``noisesel.graph``, ``noisesel.fmu_export``, ...) still
works: it warns with a :class:`DeprecationWarning` that names the new path, and gives a module whose names
are those of the new module(s), the same objects.  Nothing inside noisesel imports an old path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

#: old path -> the module(s) that now hold its names (searched in order)
MOVED: dict[str, tuple[str, ...]] = {
    "noisesel.robot": ("noisesel.model.robot",), "noisesel.omni": ("noisesel.model.omni",),
    "noisesel.plant": ("noisesel.model.plant",), "noisesel.integrators": ("noisesel.model.integrators",),
    "noisesel.graph": ("noisesel.model.graph",), "noisesel.ukf": ("noisesel.model.ukf",),
    "noisesel.noise": ("noisesel.model.noise",), "noisesel.kernels": ("noisesel.model.kernels",),
    "noisesel.base": ("noisesel.components.base",), "noisesel.registry": ("noisesel.components.registry",),
    "noisesel.estimator": ("noisesel.components.estimator",),
    "noisesel.baselines": ("noisesel.components.baselines",),
    "noisesel.selection": ("noisesel.components.selection",), "noisesel.control": ("noisesel.components.control",),
    "noisesel.leader": ("noisesel.components.leader",),
    "noisesel.schema": ("noisesel.config.schema",), "noisesel.loading": ("noisesel.config.loading",),
    "noisesel.checks": ("noisesel.config.checks",), "noisesel.limits": ("noisesel.config.limits",),
    "noisesel.build": ("noisesel.config.build", "noisesel.sim.follower"),
    "noisesel.follower": ("noisesel.sim.follower",), "noisesel.diagnostics": ("noisesel.sim.diagnostics",),
    "noisesel.native.engine": ("noisesel.sim.native",),
    "noisesel.fmu_export": ("noisesel.fmu.export", "noisesel.fmu.units", "noisesel.units"),
    "noisesel.fmu_native": ("noisesel.fmu.native",), "noisesel.cosim": ("noisesel.fmu.master",),
    "noisesel.ssp": ("noisesel.fmu.ssp",),
    "noisesel.report": ("noisesel.study.report",), "noisesel.plots": ("noisesel.study.plots",),
    "noisesel.estimation_figures": ("noisesel.study.estimation_figures",),
    "noisesel.sweep": ("noisesel.study.sweep",),
}

#: the release that drops the old paths
REMOVED_IN = "0.3"


def _importer() -> tuple[str, int, str]:
    """The file, line and module of the import statement that reached the old path (not importlib's frames)."""
    f = sys._getframe(1)
    while f is not None and (f.f_code.co_filename.startswith("<frozen")
                             or f.f_globals.get("__name__", "").split(".")[0] == "importlib"
                             or f.f_globals.get("__name__") == __name__):
        f = f.f_back
    if f is None:  # pragma: no cover - an import always has a caller
        return "<unknown>", 0, "<unknown>"
    return f.f_code.co_filename, f.f_lineno, f.f_globals.get("__name__", "<unknown>")


class _Loader(importlib.abc.Loader):
    def create_module(self, spec):
        return types.ModuleType(spec.name)

    def exec_module(self, module) -> None:
        targets = [importlib.import_module(t) for t in MOVED[module.__name__]]
        filename, lineno, who = _importer()
        new = " and ".join(t.__name__ for t in targets)
        warnings.warn_explicit(f"{module.__name__} moved to {new}; the old path goes away in noisesel "
                               f"{REMOVED_IN}", DeprecationWarning, filename, lineno, module=who)
        for t in reversed(targets):  # the first target wins a name both define
            module.__dict__.update({k: v for k, v in vars(t).items() if not k.startswith("__")})
        module.__doc__ = f"Moved to {new} (this path warns and goes away in noisesel {REMOVED_IN})."
        module.__all__ = sorted({n for t in targets for n in getattr(t, "__all__", ())})


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.machinery.ModuleSpec(fullname, _Loader())
        return None


def install() -> None:
    """Make the old paths importable (once per process; called by ``noisesel/__init__``)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
