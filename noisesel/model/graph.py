"""Communication graphs (section 2.1) and Assumption 2.

``A[i, j] > 0`` means follower ``i`` receives follower ``j``'s message;
``b[i] > 0`` means follower ``i`` receives the leader.  Agents are numbered
from 1 in every message, as in the paper; arrays are indexed from 0.

A topology may change at given times (links dropping out and coming back).
Assumption 2 is checked on every interval of the schedule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import breadth_first_order, connected_components

__all__ = ["named_topology", "assumption2_problems", "unreached", "chatter_gain", "Graph", "SelectionCut", "CutLog"]


#: the most agents whose r-robustness :func:`robustness` computes (it visits every subset: 2^n of them)
MAX_ROBUSTNESS_AGENTS = 16


def robustness(A: np.ndarray) -> int:
    """The largest r for which the graph ``A`` (i hears j where A[i, j] > 0) is r-robust, exactly.

    A graph is r-robust when of every two disjoint non-empty sets of agents S₁, S₂ at least one holds an agent
    that hears at least r agents outside its set (LeBlanc et al. 2013).  With δ(S) = max over i ∈ S of the
    agents outside S that i hears, the robustness is the minimum, over such pairs, of max(δ(S₁), δ(S₂)).  Every
    subset is visited (2ⁿ), and the best S₂ inside each complement comes from a sum over subsets (n 2ⁿ), so this
    is exact and fast up to :data:`MAX_ROBUSTNESS_AGENTS` agents.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if n > MAX_ROBUSTNESS_AGENTS:
        raise ValueError(f"robustness is computed for at most {MAX_ROBUSTNESS_AGENTS} agents, not {n}")
    if n < 2:
        return 0
    hears = (A > 0) & ~np.eye(n, dtype=bool)
    full = (1 << n) - 1
    masks = np.arange(1 << n)
    member = ((masks[:, None] >> np.arange(n)[None, :]) & 1).astype(bool)          # (2^n, n)
    outside = (~member).astype(np.int64) @ hears.T.astype(np.int64)                  # (2^n, n): heard outside S
    delta = np.where(member, outside, -1).max(axis=1)                                # δ(S); -1 for the empty set
    big = n + 1
    best = np.where(masks == 0, big, delta)                                          # min over non-empty subsets
    for b in range(n):                                                               # sum over subsets, by bit
        has = (masks >> b) & 1 == 1
        best[has] = np.minimum(best[has], best[masks[has] ^ (1 << b)])
    s1 = masks[(masks != 0) & (masks != full)]
    return int(np.min(np.maximum(delta[s1], best[full ^ s1])))


def named_topology(name: str, n: int) -> np.ndarray:
    """Adjacency of a named undirected topology on ``n`` followers.

    ``complete``: 1 − I; ``ring``: i ~ i±1 (mod n); ``line``: i ~ i±1;
    ``star``: follower 1 is the hub.
    """
    A = np.zeros((n, n))
    idx = np.arange(n)
    if name == "complete":
        A[:] = 1.0
        np.fill_diagonal(A, 0.0)
    elif name == "ring":
        if n >= 2:
            A[idx, (idx + 1) % n] = 1.0
            A[(idx + 1) % n, idx] = 1.0
            np.fill_diagonal(A, 0.0)
    elif name == "line":
        A[idx[:-1], idx[1:]] = 1.0
        A[idx[1:], idx[:-1]] = 1.0
    elif name == "star":
        A[0, 1:] = 1.0
        A[1:, 0] = 1.0
    else:
        raise ValueError(f"unknown topology {name!r}")
    return A


def assumption2_problems(A: np.ndarray, b: np.ndarray) -> list[str]:
    """Why ``(A, b)`` violates Assumption 2, or an empty list.

    The follower graph must be connected (weakly, for a directed ``A``), and
    every follower must receive the leader's information, directly or
    through neighbours (the leader is the root of a spanning tree).
    """
    n = A.shape[0]
    out: list[str] = []
    if not np.any(b > 0):
        out.append("no follower receives the leader (b is all zero)")
    sym = (A > 0) | (A > 0).T
    ncomp, labels = connected_components(sym.astype(float), directed=False)
    if ncomp > 1:
        groups = [sorted(int(i) + 1 for i in np.flatnonzero(labels == c)) for c in range(ncomp)]
        out.append(f"the follower graph is disconnected: components {groups}")
    if not out:
        # information flows j -> i when A[i, j] > 0; add the leader as node n
        flow = np.zeros((n + 1, n + 1))
        flow[:n, :n] = (A > 0).T
        flow[n, :n] = b > 0
        reached = breadth_first_order(flow, n, directed=True, return_predecessors=False)
        missing = sorted(set(range(1, n + 1)) - {int(i) + 1 for i in reached if i < n})
        if missing:
            out.append(f"follower(s) {missing} cannot receive the leader's information through the graph")
    return out


def unreached(A: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Assumption 2 on the graph a selection leaves: ``(m, n)``, True where follower i's joint k
    receives no information from the leader.

    On joint k, information flows j -> i when ``A[i, j] * weights[i, j, k] > 0`` and leader -> i when
    ``b[i] > 0``; a follower is reached when some path leads to it from the leader.
    """
    n, m = A.shape[0], weights.shape[2]
    out = np.zeros((m, n), dtype=bool)
    live = (A[:, :, None] * weights) > 0                       # (i, j, k): i hears j on joint k
    for k in range(m):
        flow = np.zeros((n + 1, n + 1))
        flow[:n, :n] = live[:, :, k].T
        flow[n, :n] = b > 0
        reached = breadth_first_order(flow, n, directed=True, return_predecessors=False)
        out[k] = True
        out[k, reached[reached < n]] = False
    return out


def chatter_gain(graph: "Graph") -> float:
    """How much the neighbour-acceleration term of eq. (21) amplifies an alternating torque: the largest
    ``1 / |1 + λ|`` over the eigenvalues λ of ``D⁻¹A``, ``D = diag(Σ_j a_ij + b_i)``, over every topology phase.

    With the term, each step an agent feeds forward ``D⁻¹ A`` times its neighbours' last accelerations,
    and those contain the neighbours' switching terms, which alternate in sign from step to step.  A
    disturbance alternating at half the sampling rate settles at ``(I + D⁻¹A)⁻¹`` times itself; an
    eigenvalue near −1 (a sparse bipartite graph with few leader links: lines, even rings) makes that
    large.  The paper's complete graph of four with ``b = [1 0 0 1]`` gives 1.5, a line of four 13, a
    line of 64 about 2000 (docs/theory.md, docs/data/neighbor_acceleration.json).  Rows with
    ``D_i = 0`` (an agent that hears no one) feed nothing forward and are left out.
    """
    b = np.asarray(graph.b, dtype=float)
    worst = 1.0
    for A in np.asarray(graph.adjacency, dtype=float):
        d = A.sum(axis=1) + b
        live = d > 0
        if not live.any():
            continue
        M = A[np.ix_(live, live)] / d[live, None]
        lam = np.linalg.eigvals(M)
        gap = np.abs(1.0 + lam).min()
        worst = max(worst, float("inf") if gap == 0.0 else 1.0 / gap)
    return worst


@dataclass(frozen=True)
class SelectionCut:
    """From ``t`` (s) on, the selection leaves followers ``agents`` (1-based) of ``joint`` (1-based)
    without a path from the leader; an empty ``agents`` means every follower is reached again."""

    t: float
    joint: int
    agents: tuple[int, ...]


class CutLog:
    """The changes of :func:`unreached` over a run, checked whenever the selection or the topology changes."""

    def __init__(self, b: np.ndarray, m: int) -> None:
        self.b = np.asarray(b, dtype=float)
        self.events: list[SelectionCut] = []
        self._last = np.zeros((m, self.b.shape[0]), dtype=bool)
        self._key: tuple | None = None

    def add(self, t: float, joint: int, agents: tuple[int, ...]) -> None:
        """Log a change found elsewhere (the compiled core runs the same check)."""
        self.events.append(SelectionCut(float(t), int(joint), tuple(int(a) for a in agents)))

    def check(self, t: float, phase: int, A: np.ndarray, weights: np.ndarray) -> None:
        """At time ``t``, topology ``phase`` with adjacency ``A``, the held weights ``(n, n, m)``."""
        # reachability depends only on which links carry weight: a soft policy that reweighs every step
        # (huber, all-neighbors) costs a comparison, not a search per step
        key = (phase, (weights > 0).tobytes())
        if key == self._key:
            return
        self._key = key
        cut = unreached(A, self.b, weights)
        for k in np.flatnonzero((cut != self._last).any(axis=1)):
            self.events.append(SelectionCut(float(t), int(k) + 1, tuple(int(i) + 1 for i in np.flatnonzero(cut[k]))))
        self._last = cut


@dataclass(frozen=True)
class Graph:
    """A possibly time-varying leader-follower graph.

    Attributes
    ----------
    times : (S,) start times of the topology phases, ``times[0] == 0``
    adjacency : (S, n, n) A on each phase
    b : (n,) leader links
    """

    times: np.ndarray
    adjacency: np.ndarray
    b: np.ndarray

    @property
    def n(self) -> int:
        return int(self.b.shape[0])

    def phase(self, t: float) -> int:
        """Index of the topology phase active at time ``t``."""
        return int(np.searchsorted(self.times, t, side="right") - 1)

    def at(self, t: float) -> np.ndarray:
        """A at time ``t``, shape ``(n, n)``."""
        return self.adjacency[self.phase(t)]


# ---------------------------------------------------------------- from a config
def adjacency_problems(adjacency) -> tuple[np.ndarray | None, list]:
    """``(A, problems)`` for a user-given adjacency matrix: square, finite, non-negative, no self-loops."""
    from noisesel.errors import Problem

    try:
        A = np.asarray(adjacency, dtype=float)
    except ValueError:
        return None, [Problem("graph.adjacency", "rows have different lengths")]
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        return None, [Problem("graph.adjacency", f"must be a square matrix; got shape {A.shape}")]
    if not np.all(np.isfinite(A)) or np.any(A < 0):
        return None, [Problem("graph.adjacency", "entries must be finite and non-negative")]
    if np.any(np.diag(A) != 0):
        return None, [Problem("graph.adjacency", "the diagonal must be zero (no self-loops)")]
    return A, []


def graph_from_section(g, n: int) -> tuple[Graph, list]:
    """The :class:`Graph` of a ``[graph]`` section on ``n`` followers, and the problems of its schedule.

    Events that name non-existent links are reported and skipped;
    Assumption 2 is checked on every phase of the schedule.
    """
    from noisesel.errors import Problem

    A0 = named_topology(g.topology, n) if g.topology is not None else np.asarray(g.adjacency, dtype=float)
    b = np.asarray(g.leader, dtype=float)
    problems: list = []
    times, mats = [0.0], [A0]
    A = A0.copy()
    last = 0.0
    for i, ev in enumerate(g.events):
        if ev.t <= last:
            problems.append(Problem(f"graph.events[{i}].t", f"times must increase strictly; {ev.t} follows {last}"))
        last = ev.t
        A = A.copy()
        for key, val in (("remove", 0.0), ("add", 1.0)):
            for k, (a_i, a_j) in enumerate(getattr(ev, key)):
                if not (1 <= a_i <= n and 1 <= a_j <= n) or a_i == a_j:
                    problems.append(Problem(f"graph.events[{i}].{key}[{k}]",
                                            f"[{a_i}, {a_j}] is not a link between two followers 1..{n}"))
                    continue
                A[a_i - 1, a_j - 1] = val
                if not ev.directed:
                    A[a_j - 1, a_i - 1] = val
        times.append(float(ev.t))
        mats.append(A)
    for k, Ak in enumerate(mats):
        for msg in assumption2_problems(Ak, b):
            where = "graph" if k == 0 else f"graph.events[{k - 1}]"
            when = "" if k == 0 else f" from t = {times[k]} s"
            problems.append(Problem(where, f"Assumption 2 is violated{when}: {msg}"))
    return Graph(np.array(times), np.array(mats), b), problems
