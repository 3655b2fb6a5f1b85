"""Selection (16)-(17) and the NTSM law (18)-(21), including the proof's identity (22)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from noisesel.components.base import BuildContext
from noisesel.components.control import NTSM, ControlInputs, NTSMConfig, parse_odd_ratio, spow
from noisesel.components.selection import AllNeighborsConfig, NoiseThresholdConfig, noise_threshold_weights

M = 3


# ---------------------------------------------------------------- selection
def test_selection_weights_equal_eq16_on_hand_made_levels():
    xi = np.array([0.2, 0.2, 0.2])
    omega = np.array([[0.01, 0.19, 0.21],
                      [0.2, 1.0, 1.5],
                      [0.0, 0.3, 0.1999999]])
    expected = np.array([[0.99, 0.81, 0.0],
                         [0.4, 0.0, 0.0],       # ω = ξ exactly: sgn(0) = 0 gives (1 − ξ)/2
                         [1.0, 0.0, 0.8000001]])
    assert np.allclose(noise_threshold_weights(omega, xi), expected, rtol=0, atol=1e-15)


def test_weight_is_never_negative_for_large_noise():
    omega = np.linspace(0, 5, 101)[:, None] * np.ones((1, M))
    w = noise_threshold_weights(omega, np.full(M, 0.2))
    assert np.all(w >= 0) and np.all(w[omega >= 1] == 0)


def test_policies_through_their_configs(omni_model):
    ctx = BuildContext(omni_model, 4, 1e-3)
    om = np.array([[0.01] * 3, [0.5] * 3, [0.2] * 3, [0.1] * 3])
    A = 1 - np.eye(4)
    w = NoiseThresholdConfig(xi=0.2, period=0.1).build(ctx).weights(om, A, ctx.receivers)
    assert w.shape == (4, 4, 3)
    assert np.allclose(w[0], noise_threshold_weights(om, np.full(3, 0.2)))
    assert np.all(AllNeighborsConfig().build(ctx).weights(om, A, ctx.receivers) == 1.0)


@pytest.mark.parametrize("xi", [1.0, -0.1, [0.2, 1.2, 0.1]])
def test_xi_outside_unit_interval_is_rejected(xi):
    with pytest.raises(ValidationError, match=r"\[0, 1\)"):
        NoiseThresholdConfig(xi=xi)


# ---------------------------------------------------------------- helpers
def test_spow_is_sign_preserving():
    x = np.array([-8.0, -1.0, 0.0, 1.0, 8.0])
    assert np.allclose(spow(x, 1 / 3), [-2, -1, 0, 1, 2])
    assert np.allclose(spow(x, 7 / 5), np.sign(x) * np.abs(x) ** 1.4)


@pytest.mark.parametrize("v,ok", [("7/5", True), ([9, 7], True), (1.4, True), ("5/3", True),
                                  ("3/2", False), ("6/5", False), ("1/3", False), ("7/3", False), (1.41, False)])
def test_alpha_must_be_odd_ratio_in_1_2(v, ok):
    if ok:
        assert 1 < parse_odd_ratio(v) < 2
    else:
        with pytest.raises(ValueError):
            parse_odd_ratio(v)


def consensus_errors(inp, W=None):
    """Eqs. (18)-(19) written out with loops: the test's reference."""
    W = inp.weights if W is None else W
    r, n = W.shape[:2]
    e, ed, D = (np.zeros((r, M)) for _ in range(3))
    for i in range(r):
        for j in range(n):
            e[i] += W[i, j] * (inp.q[i] - inp.nbr_q[j])
            ed[i] += W[i, j] * (inp.qd[i] - inp.nbr_qd[j])
            D[i] += W[i, j]
        e[i] += inp.b[i] * (inp.q[i] - inp.q0)
        ed[i] += inp.b[i] * (inp.qd[i] - inp.qd0)
        D[i] += inp.b[i]
    return e, ed, D


def _inputs(rng, robot, r=4, n=4, b=None, omega=None, adjacency=None):
    A = (1 - np.eye(n)) if adjacency is None else adjacency
    om = rng.uniform(0, 1, size=(r, n, M)) if omega is None else omega
    q = np.column_stack([rng.uniform(-1, 1, r), rng.uniform(0.2, 1.6, r), rng.uniform(-2.3, -0.4, r)])
    return ControlInputs(
        q=q, qd=rng.normal(size=(r, M)) * 0.3, qdd_var=rng.uniform(0, 0.01, size=(r, M)),
        nbr_q=q[rng.permutation(r)][:n] + rng.normal(size=(n, M)) * 0.1 if n == r else rng.normal(size=(n, M)),
        nbr_qd=rng.normal(size=(n, M)) * 0.3, nbr_qdd=rng.normal(size=(n, M)),
        weights=A[:r, :, None] * om, adjacency=A[:r], b=np.array([1.0, 0, 0, 1])[:r] if b is None else b,
        q0=np.array([0.2, 1.0, -1.6]), qd0=np.array([0.3, 0, 0]), qdd0=np.array([-0.1, 0, 0]))


# ---------------------------------------------------------------- the law
def test_kernel_errors_are_eqs_18_19(rng, omni_model):
    ctl = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.full(4, 1.0), kappa=np.full(4, 8.0))
    inp = _inputs(rng, omni_model)
    _, diag = ctl.desired_acceleration(inp)
    e, ed, _ = consensus_errors(inp)
    assert np.allclose(diag["e"], e, rtol=1e-13, atol=1e-14) and np.allclose(diag["ed"], ed, rtol=1e-13, atol=1e-14)
    assert np.allclose(diag["s"], e + spow(ed, 1.4))


@pytest.mark.parametrize("bae", ["std", "variance", "zero"])
def test_closed_loop_error_dynamics_equal_eq22(rng, omni_model, bae):
    """With exact neighbour accelerations, D q̈ − Σ w q̈_j − b q̈0 equals the right-hand side of (22)."""
    ctl = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.full(4, 1.0), kappa=np.full(4, 8.0), bae=bae)
    for _ in range(20):
        inp = _inputs(rng, omni_model)
        tau, diag = ctl.torque(inp)
        qdd = omni_model.forward_dynamics(inp.q, inp.qd, tau)  # the plant's response, eq. (1)
        e, ed, D = consensus_errors(inp)
        lhs = D * qdd - np.einsum("rnk,nk->rk", inp.weights, inp.nbr_qdd) - inp.b[:, None] * inp.qdd0
        rhs = -spow(ed, 2 - 1.4) / 1.4 - (diag["bae"][:, None] + 8.0) * np.sign(diag["s"])
        assert np.allclose(lhs, rhs, rtol=1e-9, atol=1e-9)


def test_printed_order_of_eq21_breaks_eq22(rng, omni_model):
    """Erratum E4: D⁻¹ M (as printed) instead of M D⁻¹ does not give (22)."""
    ctl = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.full(4, 1.0), kappa=np.full(4, 8.0))
    inp = _inputs(rng, omni_model)
    acc, _ = ctl.desired_acceleration(inp)
    D = consensus_errors(inp)[2]
    u = D * acc
    Mq = omni_model.mass_matrix(inp.q)
    tau_printed = omni_model.nonlinear_effects(inp.q, inp.qd) + np.einsum("rij,rj->ri", Mq, u) / D
    qdd = omni_model.forward_dynamics(inp.q, inp.qd, tau_printed)
    lhs = D * qdd - np.einsum("rnk,nk->rk", inp.weights, inp.nbr_qdd) - inp.b[:, None] * inp.qdd0
    assert np.abs(lhs - u).max() > 1e-3


def test_no_selected_neighbour_and_no_leader(rng, omni_model):
    """Agent 2 (b = 0) with every neighbour deselected on joint 1: finite torque, documented fallback."""
    om = np.ones((4, 4, M))
    om[1, :, 0] = 0.0
    inp = _inputs(rng, omni_model, omega=om)
    assert consensus_errors(inp)[2][1, 0] == 0.0  # D singular on that joint
    fallback = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0))
    tau, _ = fallback.torque(inp)
    assert np.all(np.isfinite(tau))
    om_all = om.copy()
    om_all[1, :, 0] = 1.0
    tau_all, _ = fallback.torque(_replace(inp, weights=inp.adjacency[:, :, None] * om_all))
    assert np.allclose(tau[1], tau_all[1])  # the joint uses all neighbours unweighted
    coast = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0), no_reference="coast")
    tau_c, _ = coast.torque(inp)
    qdd = omni_model.forward_dynamics(inp.q, inp.qd, tau_c)
    assert np.isclose(qdd[1, 0], 0.0, atol=1e-9)  # joint 1 of agent 2 coasts: tau = C qd + g there
    assert np.all(np.isfinite(tau_c))


def _replace(inp, **kw):
    from dataclasses import replace

    return replace(inp, **kw)


def test_boundary_layer_saturates(rng, omni_model):
    ctl = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0), boundary_layer=0.5)
    s = np.array([-2.0, -0.25, 0.0, 0.1, 3.0])
    assert np.allclose(ctl.switching(s), [-1, -0.5, 0, 0.2, 1])


def test_bae_uses_own_acceleration_std(rng, omni_model):
    inp = _inputs(rng, omni_model)
    ctl = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0), bae="std", bae_scale=3.0)
    _, diag = ctl.desired_acceleration(inp)
    W = inp.weights.sum(axis=1)
    assert np.allclose(diag["bae"], 3.0 * (W * np.sqrt(inp.qdd_var)).sum(axis=1))
    var = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0), bae="variance")
    assert np.allclose(var.desired_acceleration(inp)[1]["bae"], (W * inp.qdd_var).sum(axis=1))


def test_boundary_layer_changes_the_law(rng, omni_model):
    inp = _inputs(rng, omni_model)
    base = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0))
    soft = NTSM(omni_model, alpha=np.full(4, 1.4), beta=np.ones(4), kappa=np.full(4, 8.0), boundary_layer=1e6)
    a0, d = base.desired_acceleration(inp)
    a1, _ = soft.desired_acceleration(inp)
    D = consensus_errors(inp)[2]
    # with a huge layer, sat(s/φ) ~ 0: the switching term (B + κ) sgn(s) / D disappears
    assert np.allclose(a0 - a1, -(d["bae"][:, None] + 8.0) * np.sign(d["s"]) / D, rtol=1e-5, atol=1e-5)


def test_ntsm_config_per_agent_gains(omni_model):
    cfg = NTSMConfig(alpha=["7/5", "9/7", [5, 3], 1.4], beta=[1, 2, 3, 4], kappa=8)
    ctl = cfg.build(BuildContext(omni_model, 4, 1e-3, receivers=[2]))
    assert np.allclose(ctl.alpha, [5 / 3]) and np.allclose(ctl.beta, [3]) and ctl.kappa[0] == 8
    with pytest.raises(ValidationError, match="odd"):
        NTSMConfig(alpha="6/5")
    with pytest.raises(ValidationError, match="positive"):
        NTSMConfig(kappa=[1, -2])
