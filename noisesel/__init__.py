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

from .config import load_config, with_overrides
from .errors import ConfigError, DivergenceError
from .robot import RobotModel
from .sim import Results, SimulationResult, simulate

__version__ = "0.1.0"

__all__ = ["ConfigError", "DivergenceError", "RobotModel", "Results", "SimulationResult", "load_config",
           "simulate", "with_overrides", "__version__"]
