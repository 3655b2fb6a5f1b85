"""The simulation: the scenario loop (:mod:`.scenario`), the follower, the native driver, the results, the
noise streams, and the diagnostics printed when a run goes wrong.

``simulate``, ``Scenario``, ``LocalGroup`` and the result types are available here; they are imported on first
use, so that importing a light module of this package (the diagnostics, for the CLI's help) does not load the
dynamics.
"""

_LAZY = {"LocalGroup": "scenario", "Scenario": "scenario", "simulate": "scenario", "Results": "results",
         "SimulationResult": "results"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        value = getattr(import_module(f"noisesel.sim.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'noisesel.sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
