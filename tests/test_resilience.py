"""Selection that does not trust the sender: W-MSR and the graphs' r-robustness."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import noisesel
from noisesel.components.selection import wmsr_weights
from noisesel.model.graph import named_topology, robustness

ROOT = Path(__file__).resolve().parents[1]


def _brute_robustness(A: np.ndarray) -> int:
    """The definition, pair by pair of disjoint non-empty sets."""
    n = A.shape[0]
    hears = (A > 0) & ~np.eye(n, dtype=bool)

    def reach(S):
        out = [j for j in range(n) if j not in S]
        return max(int(hears[i, out].sum()) for i in S)

    best = n
    for labels in itertools.product((0, 1, 2), repeat=n):
        S1 = [i for i in range(n) if labels[i] == 1]
        S2 = [i for i in range(n) if labels[i] == 2]
        if S1 and S2:
            best = min(best, max(reach(S1), reach(S2)))
    return best


def test_the_robustness_of_named_graphs():
    """K_n is ⌈n/2⌉-robust; rings, lines and stars are 1-robust."""
    assert [robustness(named_topology("complete", n)) for n in range(2, 9)] == [1, 2, 2, 3, 3, 4, 4]
    assert robustness(named_topology("ring", 6)) == robustness(named_topology("line", 5)) == 1
    assert robustness(named_topology("star", 5)) == 1
    assert robustness(np.zeros((4, 4))) == 0


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 6).flatmap(lambda n: st.tuples(st.just(n), st.lists(st.booleans(), min_size=n * n,
                                                                           max_size=n * n))))
def test_the_robustness_is_the_definition(case):
    n, bits = case
    A = np.array(bits, dtype=float).reshape(n, n) * (1 - np.eye(n))
    assert robustness(A) == _brute_robustness(A)


def test_wmsr_trims_the_f_extremes_on_each_side_of_the_own_value():
    own = np.array([[0.0]])
    q = np.array([[0.0], [3.0], [1.0], [-2.0], [-1.0], [3.0], [0.0]])   # sender 0 is the receiver itself
    A = np.array([[0, 1, 1, 1, 1, 1, 1]], dtype=float)
    w = wmsr_weights(own, q, A, 1)[0, :, 0]
    assert w.tolist() == [1, 0, 1, 0, 1, 1, 1]            # 3.0 (the lower index of the tie) and -2.0 trimmed
    w2 = wmsr_weights(own, q, A, 2)[0, :, 0]
    assert w2.tolist() == [1, 0, 1, 0, 0, 0, 1]           # both 3.0s, -2.0 and -1.0; 0.0 equals the own: kept
    A_few = np.array([[0, 0, 1, 0, 0, 0, 0]], dtype=float)
    assert wmsr_weights(own, q, A_few, 1)[0, 2, 0] == 0.0  # the only one above is trimmed
    assert wmsr_weights(own, q, A, 0).min() == 1.0


def _k5(**sets):
    cfg = noisesel.load_config(ROOT / "configs" / "paper.toml").variant("with-selection")
    return noisesel.with_overrides(cfg, {"graph": {"topology": "complete", "n": 5, "leader": [1, 0, 0, 1, 0]},
                                         "noise.schedule": [{"t": 0.0, "R": 0.01}], **sets})


def test_validate_warns_when_the_graph_is_not_robust_enough(tmp_path):
    from noisesel.sim.diagnostics import risks

    paper = noisesel.load_config(ROOT / "configs" / "paper.toml").variant("with-selection")
    weak = noisesel.with_overrides(paper, {"selection": {"kind": "w-msr", "F": 1}})
    notes = [a.message for a in risks(weak) if "robust" in a.message]
    assert notes and "2-robust, not 3-robust" in notes[0]
    assert not [a for a in risks(_k5(selection={"kind": "w-msr", "F": 1})) if "robust" in a.message]


def test_wmsr_ignores_a_liar_that_the_papers_rule_keeps():
    """On K5 agent 2 reports ω = 0.01 and q + 0.5 sin(10 t) on every joint from 1 s on: W-MSR (F = 1) keeps the
    honest followers' tracking near its fault-free value; the paper's rule does not."""
    lie = [{"kind": "byzantine", "agent": 2, "t": 1.0, "position": "0.5*sin(10*t)"}]
    base = {"simulation.duration": 4.0}

    def honest_rms(cfg):
        r = noisesel.simulate(cfg)["base"]
        t = np.asarray(r.t)
        e = np.asarray(r.q)[t > 2.0][:, [0, 2, 3, 4], :] - np.asarray(r.q_leader)[t > 2.0][:, None, :]
        return float(np.sqrt(np.mean(e ** 2)))

    wmsr = {"selection": {"kind": "w-msr", "F": 1}}
    clean, attacked = honest_rms(_k5(**base, **wmsr)), honest_rms(_k5(**base, **wmsr, faults=lie))
    paper_attacked = honest_rms(_k5(**base, faults=lie))
    assert attacked <= 1.5 * clean
    assert paper_attacked > 2.0 * attacked
