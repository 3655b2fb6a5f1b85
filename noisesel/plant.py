"""The true plants: rigid-body dynamics integrated with zero-order-hold torques."""

from __future__ import annotations

import numpy as np

from .robot import RobotModel
from .ukf import explicit_rk_step

__all__ = ["integrate_plant"]


def integrate_plant(robot: RobotModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float, *,
                    integrator: str = "rk4", substeps: int = 1,
                    process_noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``q, v (n, m)`` over ``h`` seconds with ``tau (n, m)`` held (ZOH).

    All agents go through one batched ABA call per stage.

    Parameters
    ----------
    process_noise : optional (n, 2m) increment added to ``[q, v]`` at the end
        of the interval (a sampled ``∫ v dt`` of eq. 3)

    Returns
    -------
    q, v at ``t + h``
    """
    dt = h / substeps
    for _ in range(substeps):
        (q, v), _ = explicit_rk_step(lambda y: ((y[1], robot.forward_dynamics(y[0], y[1], tau)), None),
                                     (q, v), dt, integrator)
    if process_noise is not None:
        m = q.shape[-1]
        q = q + process_noise[..., :m]
        v = v + process_noise[..., m:]
    return q, v
