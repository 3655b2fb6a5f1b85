"""The random streams of a run: one generator per (purpose, agent), seeded by the scenario's seed.

Both engines draw their sensor and process noise here, so a seed gives the same noise in either, adding an
agent does not change the others' noise, and a scenario's variants share their realisations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAM_INITIAL", "STREAM_MEASUREMENT", "STREAM_PROCESS", "STREAM_SHAPE", "STREAM_FAULTS",
           "NormalStream", "MeasurementNoise"]

#: purposes of the random streams (the first spawn key); STREAM_SHAPE: the extra draws of a non-Gaussian
#: sensor noise, so that its Gaussian part is the same stream as the Gaussian noise's (paired by seed);
#: STREAM_FAULTS: a fault's own draws (the second spawn key is the fault's index, noisesel.sim.faults)
STREAM_INITIAL, STREAM_MEASUREMENT, STREAM_PROCESS, STREAM_SHAPE, STREAM_FAULTS = 0, 1, 2, 3, 4
CHUNK = 1024


class NormalStream:
    """Standard normals of shape ``(n, d)`` per step, one independent generator per agent."""

    def __init__(self, seed: int, purpose: int, n: int, d: int) -> None:
        self.gens = [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(purpose, a))) for a in range(n)]
        self.d = d
        self.buf = np.empty((0, n, d))
        self.i = 0

    def next(self) -> np.ndarray:
        if self.i >= len(self.buf):
            self.buf = np.stack([g.standard_normal((CHUNK, self.d)) for g in self.gens], axis=1)
            self.i = 0
        self.i += 1
        return self.buf[self.i - 1]


class MeasurementNoise:
    """Unit-variance sensor noise of shape ``(n, d)`` per step, in the law of ``noise.distribution``.

    The Gaussian part is the ``STREAM_MEASUREMENT`` stream whatever the law, so runs that differ only in the
    law share it; the scheduled standard deviations scale these samples (both engines: the Python loop and
    :func:`noisesel.sim.native.scenario_inputs` call :meth:`next` in the same order).

    - ``gaussian``: z;
    - ``student-t``: z √((ν − 2) / V), V ~ χ²_ν, a Student-t of unit variance;
    - ``outliers``: z, or with probability f an independent Gaussian of standard deviation ``scale``;
    - ``ar1``: e_k = ρ e_(k−1) + √(1 − ρ²) z_k, e_0 = z_0.
    """

    def __init__(self, seed: int, n: int, d: int, distribution) -> None:
        self.normal = NormalStream(seed, STREAM_MEASUREMENT, n, d)
        self.kind = distribution.kind
        self.law = distribution
        self.n, self.d = n, d
        self.gens = ([np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STREAM_SHAPE, a)))
                      for a in range(n)] if self.kind in ("student-t", "outliers") else [])
        self.aux: tuple = ()
        self.i = CHUNK
        self.last = None

    def _aux(self) -> tuple:
        """The extra draws of the next step: (V,) or (outlier?, outlier value), refilled per CHUNK steps."""
        if self.i >= CHUNK:
            if self.kind == "student-t":
                self.aux = (np.stack([g.chisquare(self.law.dof, (CHUNK, self.d)) for g in self.gens], axis=1),)
            else:
                draws = [(g.random((CHUNK, self.d)), g.standard_normal((CHUNK, self.d))) for g in self.gens]
                self.aux = (np.stack([u for u, _ in draws], axis=1), np.stack([v for _, v in draws], axis=1))
            self.i = 0
        self.i += 1
        return tuple(a[self.i - 1] for a in self.aux)

    def next(self) -> np.ndarray:
        z = self.normal.next()
        if self.kind == "gaussian":
            return z
        if self.kind == "student-t":
            (v,) = self._aux()
            return z * np.sqrt((self.law.dof - 2.0) / v)
        if self.kind == "outliers":
            u, big = self._aux()
            return np.where(u < self.law.fraction, self.law.scale * big, z)
        rho = self.law.rho                                                   # ar1
        self.last = z.copy() if self.last is None else rho * self.last + np.sqrt(1.0 - rho * rho) * z
        return self.last
