"""The true plants: rigid-body dynamics integrated with zero-order-hold torques."""

from __future__ import annotations

import numpy as np

from noisesel.model.integrators import rk_step, tableau
from noisesel.model.robot import RobotModel

__all__ = ["Plant", "integrate_plant"]


class Plant:
    """``n`` copies of a robot integrated with an explicit Runge-Kutta scheme.

    All agents go through one batched ABA call per stage
    (:mod:`noisesel.model.integrators` forms the stages).

    Parameters
    ----------
    robot : the robots' model
    integrator : ``"euler"``, ``"heun"`` or ``"rk4"``
    substeps : integrator steps per call of :meth:`step`
    """

    def __init__(self, robot: RobotModel, integrator: str = "rk4", substeps: int = 1) -> None:
        self.robot = robot
        self.tableau = tableau(integrator)
        self.substeps = int(substeps)

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float,
             process_noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``q, v (n, m)`` over ``h`` seconds with ``tau (n, m)`` held (ZOH).

        Parameters
        ----------
        process_noise : optional (n, 2m) increment added to ``[q, v]`` at the end
            of the interval (a sampled ``∫ v dt`` of eq. 3)

        Returns
        -------
        q, v at ``t + h`` (new arrays)
        """
        fd = self.robot.forward_dynamics
        tau = np.ascontiguousarray(tau, dtype=float)

        def deriv(y, _stage):
            qs, vs = y
            return vs, fd(qs, vs, tau, out=np.empty_like(qs))

        y = (np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float))
        dt = h / self.substeps
        for _ in range(self.substeps):
            y = rk_step(deriv, y, dt, self.tableau)
        q, v = y
        if process_noise is not None:
            m = q.shape[-1]
            q = q + process_noise[..., :m]
            v = v + process_noise[..., m:]
        return q, v


def integrate_plant(robot: RobotModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float, *,
                    integrator: str = "rk4", substeps: int = 1,
                    process_noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-off :meth:`Plant.step` (see there)."""
    return Plant(robot, integrator, substeps).step(q, v, tau, h, process_noise)
