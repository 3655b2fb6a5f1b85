"""Topologies and Assumption 2."""

from __future__ import annotations

import numpy as np
import pytest

from noisesel.model.graph import assumption2_problems, named_topology


@pytest.mark.parametrize("name,degrees", [("complete", [3, 3, 3, 3]), ("ring", [2, 2, 2, 2]),
                                          ("line", [1, 2, 2, 1]), ("star", [3, 1, 1, 1])])
def test_named_topologies(name, degrees):
    A = named_topology(name, 4)
    assert np.array_equal(A, A.T) and np.all(np.diag(A) == 0)
    assert A.sum(axis=1).tolist() == degrees


def test_paper_graph_satisfies_assumption2():
    assert assumption2_problems(named_topology("complete", 4), np.array([1, 0, 0, 1.0])) == []


def test_no_leader_link():
    assert any("no follower receives the leader" in p
               for p in assumption2_problems(named_topology("ring", 4), np.zeros(4)))


def test_disconnected_graph_names_components():
    A = np.zeros((4, 4))
    A[0, 1] = A[1, 0] = A[2, 3] = A[3, 2] = 1
    probs = assumption2_problems(A, np.array([1.0, 0, 0, 0]))
    assert probs == ["the follower graph is disconnected: components [[1, 2], [3, 4]]"]


def test_directed_graph_where_leader_information_cannot_reach():
    # 1 hears the leader; 2 listens to 1; 3 listens to 2; but 1 listens to nobody and 4 only talks
    A = np.zeros((4, 4))
    A[1, 0] = A[2, 1] = A[2, 3] = 1
    probs = assumption2_problems(A, np.array([1.0, 0, 0, 0]))
    assert probs == ["follower(s) [4] cannot receive the leader's information through the graph"]
