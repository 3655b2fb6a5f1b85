"""Selection safety (Assumption 2 on the selected graph) and the baseline policies."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import noisesel
from noisesel.components.selection import connectivity_preserving_weights, noise_threshold_weights
from noisesel.errors import ConfigError, DivergenceError, SelectionWarning
from noisesel.model.graph import CutLog, assumption2_problems, named_topology, unreached
from noisesel.sim.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"


def _paper(**sets):
    cfg = noisesel.load_config(PAPER).variant("with-selection")
    return noisesel.with_overrides(cfg, sets) if sets else cfg


# ---------------------------------------------------------------- the check
def test_unreached_on_a_line():
    A = named_topology("line", 4)          # 1 - 2 - 3 - 4, the leader talks to 1
    b = np.array([1.0, 0, 0, 0])
    W = np.ones((4, 4, 2))
    assert not unreached(A, b, W).any()
    W[2, 1, 0] = 0.0                       # on joint 1, 3 no longer hears 2: 3 and 4 are cut off
    W[3, 2, 1] = 0.0                       # on joint 2, 4 no longer hears 3
    cut = unreached(A, b, W)
    assert cut[0].tolist() == [False, False, True, True] and cut[1].tolist() == [False, False, False, True]


def test_the_log_records_changes_only():
    A = named_topology("line", 3)
    b = np.array([1.0, 0, 0])
    log = CutLog(b, 1)
    W = np.ones((3, 3, 1))
    log.check(0.0, 0, A, W)
    W2 = W.copy()
    W2[1, 0, 0] = 0.0
    for t in (0.1, 0.2):
        log.check(t, 0, A, W2)
    log.check(0.3, 0, A, W)
    assert [(e.t, e.joint, e.agents) for e in log.events] == [(0.1, 1, (2, 3)), (0.3, 1, ())]


def test_a_cut_is_warned_counted_and_summarised():
    """ξ = 0.02 on the paper scenario: from 6.1 s agents 2 and 3 hear only each other on joint 2."""
    from noisesel.study.report import summarize

    cfg = _paper(**{"selection.xi": 0.02, "simulation.duration": 7.0})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = noisesel.simulate(cfg)
    sel = [w.message for w in caught if isinstance(w.message, SelectionWarning)]
    assert len(sel) == 1 and sel[0].joint == 2 and sel[0].agents == (2, 3) and sel[0].t == pytest.approx(6.1)
    assert "[2, 3] of joint 2" in str(sel[0]) and "6.1 s" in str(sel[0])
    v = summarize(res).variants["base"]
    assert v.assumption2_violations == 1 and v.cut_off_s == pytest.approx(0.9, abs=1e-6)
    assert [(round(c.t, 6), c.joint, c.agents) for c in v.assumption2] == [(6.1, 2, [2, 3])]


@pytest.mark.slow
def test_runs_in_worker_processes_warn_in_the_parent_and_keep_their_engine():
    """simulate(jobs=2) runs each variant in its own process; the cut is still warned here, once."""
    cfg = noisesel.with_overrides(noisesel.load_config(PAPER), {"selection.xi": 0.02, "simulation.duration": 6.3})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = noisesel.simulate(cfg, jobs=2)
    sel = [w.message for w in caught if isinstance(w.message, SelectionWarning)]
    assert len(sel) == 1 and sel[0].joint == 2 and sel[0].agents == (2, 3) and "with-selection" in str(sel[0])
    assert {r.engine for r in res.values()} == {Scenario(res["with-selection"].config).engine()[0]}


def test_the_paper_scenario_never_cuts():
    res = noisesel.simulate(_paper(**{"simulation.duration": 9.0}))
    assert res["base"].selection_cuts == ()


@pytest.mark.slow
def test_both_engines_see_the_same_cuts_before_the_divergence():
    """The ξ = 0.02 case of the review: cut on joint 2 at 6.1 s and on joint 1 at 8.1 s, then it diverges.
    The compiled core and the Python engine log the same cuts."""
    seen = {}
    for engine in ("native", "python"):
        cfg = _paper(**{"selection.xi": 0.02, "simulation.duration": 9.0, "simulation.engine": engine})
        with pytest.raises(DivergenceError) as info, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Scenario(cfg).run()
        seen[engine] = [(e.t, e.joint, e.agents) for e in info.value.selection_cuts]
    assert seen["native"] == seen["python"]
    assert [(round(t, 9), j, a) for t, j, a in seen["native"]] == [(6.1, 2, (2, 3)), (8.1, 1, (2, 3))]


def test_the_divergence_message_names_the_cut(tmp_path):
    from typer.testing import CliRunner

    from noisesel.cli import app

    res = CliRunner().invoke(app, ["run", str(PAPER), "--set", "selection.xi=0.02", "--set",
                                   "simulation.duration=9", "--variant", "with-selection", "--out",
                                   str(tmp_path / "r"), "--no-figures"])
    assert res.exit_code == 1
    assert "the selection cut follower(s) [2, 3] of joint 2 off from the leader at t = 6.1 s" in res.output
    assert "connectivity-preserving" in res.output


# ---------------------------------------------------------------- connectivity-preserving
def test_connectivity_preserving_keeps_the_only_path():
    A = named_topology("line", 3)
    b = np.array([1.0, 0, 0])
    xi = np.array([0.2])
    nl = np.array([[0.01], [0.5], [0.01]])   # agent 2, the only path to 3, is noisy
    W = connectivity_preserving_weights(nl, xi, A, b)
    assert W[0, 1, 0] == 0.0                 # 1 drops 2: 1 hears the leader anyway
    assert W[2, 1, 0] == pytest.approx(0.8)  # 3 keeps 2 (weight 1 - xi)
    assert W[1, 0, 0] == pytest.approx(0.99) and W[1, 2, 0] == pytest.approx(0.99)  # (16) below xi


def test_connectivity_preserving_drops_the_noisiest_first():
    # 3 hears 1 and 2, both noisy; 3 has no other path: it keeps the less noisy one
    A = np.array([[0, 1, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    b = np.array([1.0, 1.0, 0])
    nl = np.array([[0.9], [0.3], [0.0]])
    W = connectivity_preserving_weights(nl, np.array([0.2]), A, b)
    assert W[2, 0, 0] == 0.0 and W[2, 1, 0] == pytest.approx(0.8)


@st.composite
def _scenarios(draw):
    n = draw(st.integers(2, 7))
    m = draw(st.integers(1, 3))
    A = np.array(draw(st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=n, max_size=n)), float)
    np.fill_diagonal(A, 0.0)
    A = np.maximum(A, A.T)                   # undirected
    b = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), float)
    nl = np.array(draw(st.lists(st.lists(st.floats(0, 0.99), min_size=m, max_size=m), min_size=n, max_size=n)))
    xi = np.array(draw(st.lists(st.floats(0.01, 0.9), min_size=m, max_size=m)))
    return A, b, nl, xi


@settings(max_examples=200, deadline=None)
@given(_scenarios())
def test_connectivity_preserving_never_cuts_and_keeps_only_what_it_must(sc):
    A, b, nl, xi = sc
    if assumption2_problems(A, b):
        return
    W = connectivity_preserving_weights(nl, xi, A, b)
    assert not unreached(A, b, W).any()
    base = noise_threshold_weights(nl, xi)
    n, m = nl.shape
    for i, j, k in zip(*np.nonzero(A[:, :, None] * np.ones(m) > 0)):
        if base[j, k] > 0:
            assert W[i, j, k] == base[j, k]  # below ξ: as (16)
        elif W[i, j, k] > 0:                 # kept above ξ: dropping it alone would cut someone off
            W2 = W.copy()
            W2[i, j, k] = 0.0
            assert unreached(A, b, W2)[k].any()


@pytest.mark.slow
def test_the_review_case_runs_to_the_end_with_connectivity_preserving():
    cfg = _paper(**{"selection": {"kind": "connectivity-preserving", "xi": 0.02}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = noisesel.simulate(cfg)["base"]
    assert res.t[-1] == pytest.approx(15.0) and res.selection_cuts == ()
    assert not [w for w in caught if isinstance(w.message, SelectionWarning)]
    assert np.isfinite(res.q).all() and np.abs(res.tracking_error[res.t > 6]).max() < 0.5


# ---------------------------------------------------------------- hysteresis and the other baselines
def test_hysteresis_keeps_a_dropped_joint_out_until_the_readmission_level():
    from noisesel.components.selection import NoiseThresholdConfig
    from noisesel.config.build import build_context, load_robot

    cfg = _paper()
    ctx = build_context(cfg, load_robot(cfg))
    pol = NoiseThresholdConfig(xi=0.2, readmit=0.1).build(ctx)
    nl = np.full((4, 3), 0.15)
    prev = np.ones((4, 4, 3))
    prev[:, 1, 0] = 0.0                      # agent 2's joint 1 was dropped
    W = pol.weights(nl, np.ones((4, 4)), range(4), previous=prev)
    assert np.all(W[:, 1, 0] == 0) and np.allclose(W[:, 0, :], 0.85) and np.allclose(W[:, 1, 1:], 0.85)
    nl[1, 0] = 0.05
    assert np.allclose(pol.weights(nl, np.ones((4, 4)), range(4), previous=prev)[:, 1, 0], 0.95)


@pytest.mark.slow
def test_hysteresis_flips_less_on_the_paper_scenario():
    """Agent 1's 0.3 rad² is only 1.5 ξ, and its estimate dips below ξ now and then."""
    from noisesel.study.report import summarize

    def flips(**sel):
        s = summarize(noisesel.simulate(_paper(**{f"selection.{k}": v for k, v in sel.items()})))
        return sum(len(c.down) + len(c.up) for c in s.variants["base"].selection_changes)

    plain, hyst = flips(), flips(readmit=0.1)
    assert hyst < plain and hyst >= 4      # the schedule's own 4 changes remain


def test_readmission_above_xi_is_refused():
    with pytest.raises(ConfigError, match="selection.readmit"):
        _paper(**{"selection.readmit": 0.3})


def test_the_oracle_selects_by_the_true_schedule():
    from noisesel.components.selection import OracleSelectionConfig
    from noisesel.config.build import build_context, load_robot

    cfg = _paper()
    ctx = build_context(cfg, load_robot(cfg))
    pol = OracleSelectionConfig(xi=0.2).build(ctx)
    nl = np.zeros((4, 3))                    # the estimates are ignored
    before = pol.weights(nl, np.ones((4, 4)), range(4), t=5.9)
    after = pol.weights(nl, np.ones((4, 4)), range(4), t=6.0)
    assert before[0, 2, 0] == pytest.approx(0.99) and after[0, 2, 0] == 0.0 and after[0, 0, 1] == 0.0


def test_inverse_variance_is_soft_and_halves_at_xi():
    from noisesel.components.selection import InverseVarianceConfig
    from noisesel.config.build import build_context, load_robot

    cfg = _paper()
    pol = InverseVarianceConfig(xi=0.2).build(build_context(cfg, load_robot(cfg)))
    nl = np.array([[0.0, 0.2, 2.0]])
    assert pol.weights(nl, np.ones((1, 1)), [0])[0, 0].tolist() == pytest.approx([1.0, 0.5, 0.2 / 2.2])
    assert not (pol.weights(np.full((1, 3), 0.9), np.ones((1, 1)), [0]) == 0).any()  # no hard cut


def test_huber_weights():
    from noisesel.components.selection import HuberConfig

    pol = HuberConfig(c=1.0).build(None)
    nl = np.array([[0.01], [0.03]])          # σ between them: 0.2
    own = np.array([[0.0]])
    mine = nl[[0]]                            # receiver 0's own ω
    w = pol.weights(nl, np.ones((1, 2)), [0], positions=np.array([[0.0], [0.1]]), own=own, own_noise_level=mine)
    assert w[0, :, 0].tolist() == [1.0, 1.0]
    w = pol.weights(nl, np.ones((1, 2)), [0], positions=np.array([[0.0], [0.8]]), own=own, own_noise_level=mine)
    assert w[0, 1, 0] == pytest.approx(0.2 / 0.8)


@pytest.mark.parametrize("sel", [{"kind": "inverse-variance", "xi": 0.2}, {"kind": "normalised-inverse-variance"},
                                 {"kind": "oracle", "xi": 0.2}, {"kind": "connectivity-preserving"}])
def test_every_new_policy_runs_in_the_python_engine_and_says_why(sel):
    cfg = _paper(**{"selection": sel, "simulation.duration": 0.5})
    res = noisesel.simulate(cfg)["base"]
    assert res.engine == "python" and "selection" in res.engine_note and np.isfinite(res.q).all()


def test_normalised_inverse_variance_weights_keep_the_degree_and_follow_one_over_omega():
    """Ω_ij ∝ 1/ω_j, scaled per receiver and joint so that Σ_j a_ij Ω_ij is the all-neighbours degree."""
    from noisesel.components.selection import NormalisedInverseVarianceConfig
    from noisesel.components.testing import check_component, reference_contexts

    check_component(NormalisedInverseVarianceConfig)
    ctx, _ = reference_contexts()
    rt = NormalisedInverseVarianceConfig().build(ctx)
    rng = np.random.default_rng(2)
    nl = rng.uniform(0.005, 1.0, (4, 3))
    A = np.array([[0, 1, 0, 1], [1, 0, 1, 1], [0, 1, 0, 0], [1, 1, 0, 0.5]], dtype=float)
    W = rt.weights(nl, A, range(4))
    assert np.allclose((A[:, :, None] * W).sum(axis=1), A.sum(axis=1)[:, None])
    # between two neighbours of one receiver the weights are in the inverse ratio of their noise levels
    assert np.allclose(W[1, 0] / W[1, 2], nl[2] / nl[0])
    assert np.all(np.isfinite(rt.weights(np.zeros((4, 3)), A, range(4))))   # a perfect sensor is no division by 0


def test_the_posterior_levels_are_where_the_inverse_gamma_posterior_crosses_1_minus_alpha():
    """At ω = the drop level, P(R > ξ) = 1 − α under IG(ε/2, Φ/2) with Φ = ω (ε + 1 + p); at the readmission
    level P(R < ξ) = 1 − α (scipy's inverse gamma, independently of the incomplete-gamma inversion)."""
    from scipy.stats import invgamma

    from noisesel.components.base import NoisePosterior
    from noisesel.components.selection import posterior_levels

    for shape, offset, alpha in ((101.0, 2.0, 0.01), (201.0, 2.0, 0.1), (26.0, 3.5, 0.05)):
        post = NoisePosterior(shape, offset, 100)
        xi = np.array([0.2, 0.05])
        drop, readmit = posterior_levels(xi, alpha, post)
        for level, tail in ((drop, "sf"), (readmit, "cdf")):
            dist = invgamma(shape / 2, scale=level * (shape + offset) / 2)
            assert np.allclose(getattr(dist, tail)(xi), 1 - alpha, rtol=0, atol=1e-9)
        assert np.all(readmit < xi) and np.all(xi < drop)


def test_the_posterior_rule_is_hysteresis_between_its_two_levels():
    from noisesel.components.selection import PosteriorThresholdConfig
    from noisesel.components.testing import check_component, reference_contexts

    check_component(PosteriorThresholdConfig)
    ctx, _ = reference_contexts()
    pol = PosteriorThresholdConfig(xi=0.2, alpha=0.01).build(ctx)
    drop, readmit = float(pol.xi[0]), float(pol.readmit[0])
    assert 0.26 < drop < 0.27 and 0.13 < readmit < 0.14       # N = 100: 1.33 ξ and 0.69 ξ
    held = np.ones((1, 2, 3))
    for level, expect_out in ((0.25, False), (0.27, True), (0.15, True), (0.135, False)):
        held = pol.weights(np.full((2, 3), level), np.ones((1, 2)), [0], previous=held)
        assert np.all((held == 0) == expect_out), level


def test_the_posterior_rule_needs_a_posterior_with_a_fixed_memory(tmp_path):
    from noisesel.errors import ConfigError

    with pytest.raises(ConfigError, match="selection.kind: posterior-threshold needs an estimator"):
        _paper(**{"selection": {"kind": "posterior-threshold"}, "estimator.kind": "inverse-wishart"})
    with pytest.raises(ConfigError, match="selection.alpha"):
        _paper(**{"selection": {"kind": "posterior-threshold", "alpha": 0.7}})
    with pytest.raises(ConfigError, match="selection.alpha: .*drop level"):
        _paper(**{"selection": {"kind": "posterior-threshold", "xi": 0.9, "alpha": 0.001},
                  "estimator.window": 10})
    cfg = _paper(**{"selection": {"kind": "posterior-threshold", "alpha": 0.1},
                    "estimator.kind": "inverse-wishart-forgetting", "estimator.forgetting": 0.99})
    assert cfg.selection.alpha == 0.1


def test_information_weights_follow_the_published_position_variance():
    """Ω_ij ∝ 1/P_qq,j with the degree kept; the filter's P_qq reaches the policy through the messages."""
    from noisesel.components.selection import InformationWeightedConfig
    from noisesel.components.testing import check_component, reference_contexts

    check_component(InformationWeightedConfig)
    ctx, _ = reference_contexts()
    pol = InformationWeightedConfig().build(ctx)
    q_var = np.array([[1e-4], [4e-4], [2e-4]])
    A = np.array([[0.0, 1.0, 1.0]])
    w = pol.weights(np.full((3, 1), 0.5), A, [0], signals={"q_var": q_var})
    assert np.allclose((A[0, :, None] * w[0]).sum(axis=0), A.sum())           # the degree is unchanged
    assert w[0, 1, 0] / w[0, 2, 0] == pytest.approx(0.5)                      # ∝ 1/P_qq
    cfg = _paper(**{"selection": {"kind": "information-weighted"}, "estimator.publish_position_variance": True,
                    "simulation.transmit": "estimate", "simulation.duration": 0.3})
    res = noisesel.simulate(cfg)["base"]
    assert res.engine == "python" and np.isfinite(res.q).all()
    assert not np.allclose(res.selection[-1], 1.0)                              # the weights did move


def test_information_weights_need_the_filtered_q_and_its_variance():
    from noisesel.errors import ConfigError

    with pytest.raises(ConfigError, match="publish_position_variance") as exc:
        _paper(**{"selection": {"kind": "information-weighted"}})
    assert "simulation.transmit" in str(exc.value)


@pytest.mark.parametrize("form", ["covariance", "square-root"])
def test_the_published_position_variance_is_the_filters_p_qq(form, omni_model):
    from noisesel.components.estimator import WindowedInverseWishartConfig
    from noisesel.components.testing import reference_contexts

    ctx, _ = reference_contexts(omni_model)
    est = WindowedInverseWishartConfig(publish_position_variance=True, ukf={"form": form}).build(ctx)
    s = est.init(np.full((4, 6), 0.1), 0.0)
    s = est.update(est.predict(s, np.zeros((4, 3))), np.full((4, 6), 0.12), 1e-3)
    P = est.ukf.covariance(s.cov)
    assert np.array_equal(est.signal(s, "q_var"), P[:, np.arange(3), np.arange(3)])
    assert [sig.name for sig in WindowedInverseWishartConfig(publish_position_variance=True).message_signals()] \
        == ["q_var"]
