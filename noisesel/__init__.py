"""noisesel: noise-estimation-based neighbour selection for networked manipulators.

Reproduces and generalises Shen, Pan & Bauer, *Online Noise-Estimation-based
Neighbor Selection for Multi-Manipulator Systems*.
"""

from .errors import ConfigError
from .robot import RobotModel

__version__ = "0.1.0"

__all__ = ["ConfigError", "RobotModel", "__version__"]
