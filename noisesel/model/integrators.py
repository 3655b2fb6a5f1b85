"""Explicit Runge–Kutta schemes: the one place where tableaus and stage sums live.

Both the filter's moment ODEs (8)-(9) (:mod:`noisesel.model.ukf`) and the true
plants (:mod:`noisesel.model.plant`) integrate with these tableaus through
:func:`rk_step`.  A state is a tuple of arrays (``(mean, cov)`` for the filter,
``(q, v)`` for the plant); the derivative function returns a tuple of the same
shapes.  The stage sums are formed by :func:`combine`, always as
``y + dt · Σ_s c_s k_s`` with the stages in order and zero coefficients
skipped, so the two users round identically.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

__all__ = ["Tableau", "TABLEAUS", "Integrator", "tableau", "combine", "rk_step"]

Integrator = Literal["euler", "heun", "rk4"]


@dataclass(frozen=True)
class Tableau:
    """An explicit Butcher tableau.

    Attributes
    ----------
    name : the config name (``"euler"``, ``"heun"``, ``"rk4"``)
    a : row ``s`` holds the coefficients of the earlier stages that form stage ``s``
        (row 0 is empty)
    b : the quadrature weights, one per stage
    """

    name: str
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]

    @property
    def stages(self) -> int:
        return len(self.b)

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """``(a (s, s), b (s,))``: ``a`` as a strictly lower-triangular matrix (the compiled core's form)."""
        s = self.stages
        a = np.zeros((s, s))
        for r, row in enumerate(self.a):
            a[r, :len(row)] = row
        return a, np.array(self.b, dtype=float)


#: the explicit schemes a config may name
TABLEAUS: dict[str, Tableau] = {
    "euler": Tableau("euler", ((),), (1.0,)),
    "heun": Tableau("heun", ((), (1.0,)), (0.5, 0.5)),
    "rk4": Tableau("rk4", ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6)),
}


def tableau(name: str) -> Tableau:
    """The tableau called ``name``; a ``ValueError`` lists the known ones."""
    try:
        return TABLEAUS[name]
    except KeyError:
        raise ValueError(f"unknown integrator {name!r}; choose from {sorted(TABLEAUS)}") from None


def combine(y: tuple[np.ndarray, ...], dt: float, coeffs: Sequence[float],
            ks: Sequence[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
    """``y + dt Σ_s coeffs[s] ks[s]``, component by component (new arrays; ``y`` is not changed)."""
    out = []
    for i, yi in enumerate(y):
        acc = None
        for c, k in zip(coeffs, ks):
            if c:
                acc = k[i] * c if acc is None else acc + k[i] * c
        out.append(yi + dt * acc if acc is not None else yi.copy())
    return tuple(out)


Derivative = Callable[[tuple[np.ndarray, ...], int], tuple[np.ndarray, ...]]


def rk_step(f: Derivative, y: tuple[np.ndarray, ...], dt: float, tab: Tableau) -> tuple[np.ndarray, ...]:
    """One explicit Runge–Kutta step of ``dy/dt = f(y)``.

    Parameters
    ----------
    f : ``f(y_stage, s) -> dy/dt`` at stage ``s`` (the stage index lets a caller
        record stage outputs, e.g. the filter's acceleration moments)
    y : the state at the start of the step, a tuple of arrays
    dt : step length (s)
    tab : the scheme

    Returns
    -------
    the state at the end of the step (new arrays)
    """
    ks: list[tuple[np.ndarray, ...]] = []
    for s in range(tab.stages):
        ys = y if s == 0 else combine(y, dt, tab.a[s], ks)
        ks.append(f(ys, s))
    return combine(y, dt, tab.b, ks)
