"""noisesel: noise-estimation-based neighbour selection for networked manipulators.

Reproduces and generalises Shen, Pan & Bauer, *Online Noise-Estimation-based
Neighbor Selection for Multi-Manipulator Systems*.

The Python API is small::

    import noisesel
    cfg = noisesel.load_config("configs/paper.toml")
    cfg = noisesel.with_overrides(cfg, {"simulation.duration": 5.0})
    results = noisesel.simulate(cfg)          # variant name -> SimulationResult
    r = results["with-selection"]
    r.t, r.q, r.tau, r.noise_level, r.selection, r.q_leader
"""

from noisesel import _moved
from noisesel._version import __version__

_moved.install()  # the flat layout's module paths, for one release (noisesel/_moved.py)

#: the public names and the modules that define them; imported on first use, so that ``import noisesel``
#: (and with it ``noisesel --help``) does not load Pinocchio, scipy and numba
_LAZY = {"ConfigError": "errors", "DivergenceError": "errors", "RobotModel": "model.robot", "Results": "sim",
         "SimulationResult": "sim", "simulate": "sim", "load_config": "config", "with_overrides": "config",
         "write_results": "study.report"}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'noisesel' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
