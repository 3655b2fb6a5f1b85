"""The true plants: rigid-body dynamics integrated with zero-order-hold torques."""

from __future__ import annotations

import numpy as np

from . import kernels
from .robot import RobotModel
from .ukf import BUTCHER

__all__ = ["Plant", "integrate_plant"]


class Plant:
    """``n`` copies of a robot integrated with an explicit Runge-Kutta scheme.

    All agents go through one batched ABA call per stage.  Scratch arrays
    are allocated once per batch size.

    Parameters
    ----------
    robot : the robots' model
    integrator : ``"euler"``, ``"heun"`` or ``"rk4"``
    substeps : integrator steps per call of :meth:`step`
    """

    def __init__(self, robot: RobotModel, integrator: str = "rk4", substeps: int = 1) -> None:
        self.robot = robot
        a_tab, b_tab = BUTCHER[integrator]
        S = len(b_tab)
        self.S = S
        # row s: the coefficients of stage s (padded); row S: the quadrature weights b
        self.coeffs = np.zeros((S + 1, S))
        for s in range(1, S):
            self.coeffs[s, : len(a_tab[s - 1])] = a_tab[s - 1]
        self.coeffs[S] = b_tab
        self.substeps = int(substeps)
        self._ws: dict[tuple, tuple] = {}

    def _buffers(self, shape):
        ws = self._ws.get(shape)
        if ws is None:
            ws = self._ws[shape] = (np.empty((self.S,) + shape), np.empty((self.S,) + shape), np.empty(shape))
        return ws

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
        q = np.ascontiguousarray(q, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        tau = np.ascontiguousarray(tau, dtype=float)
        KQ, KV, QS = self._buffers(q.shape)
        dt = h / self.substeps
        for _ in range(self.substeps):
            for s in range(self.S):
                if s == 0:
                    KQ[0] = v
                    fd(q, v, tau, out=KV[0])
                else:
                    # stage state: QS and KQ[s] (the stage velocity is the q-derivative)
                    kernels.rk_combine(q, v, KQ, KV, self.coeffs[s], s, dt, QS, KQ[s])
                    fd(QS, KQ[s], tau, out=KV[s])
            q_new, v_new = np.empty_like(q), np.empty_like(v)
            kernels.rk_combine(q, v, KQ, KV, self.coeffs[self.S], self.S, dt, q_new, v_new)
            q, v = q_new, v_new
        if process_noise is not None:
            m = q.shape[-1]
            q += process_noise[..., :m]
            v += process_noise[..., m:]
        return q, v


def integrate_plant(robot: RobotModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float, *,
                    integrator: str = "rk4", substeps: int = 1,
                    process_noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-off :meth:`Plant.step` (see there)."""
    q = np.array(q, dtype=float)
    v = np.array(v, dtype=float)
    return Plant(robot, integrator, substeps).step(q, v, tau, h, process_noise)
