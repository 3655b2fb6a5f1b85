"""What both FMU backends and the SSP system read the same way: an agent's neighbours over every topology
phase (the FMU's ``neighbor<j>`` inputs).  The FMI units of a component's unit strings are
:mod:`noisesel.units`."""

from __future__ import annotations

from noisesel.config.build import build_graph
from noisesel.config.schema import Config

__all__ = ["neighbors_of"]


def neighbors_of(cfg: Config, agent: int) -> list[int]:
    """1-based neighbours of ``agent`` over every phase of the topology."""
    g = build_graph(cfg)
    return [j + 1 for j in range(g.n) if (g.adjacency[:, agent - 1, j] > 0).any()]
