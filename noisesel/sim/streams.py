"""The random streams of a run: one generator per (purpose, agent), seeded by the scenario's seed.

Both engines draw their sensor and process noise here, so a seed gives the same noise in either, adding an
agent does not change the others' noise, and a scenario's variants share their realisations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAM_INITIAL", "STREAM_MEASUREMENT", "STREAM_PROCESS", "NormalStream"]

#: purposes of the random streams (the first spawn key)
STREAM_INITIAL, STREAM_MEASUREMENT, STREAM_PROCESS = 0, 1, 2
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
