"""CD-UKF: identities against the exact Kalman filter, a naive reference, and SPD properties."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from noisesel.errors import DivergenceError, NumericalWarning
from noisesel.model.ukf import CDUKF, literal_weight_matrix, safe_cholesky, unscented_weights

from .ukf_reference import sigma_deviations, sigma_point_update

M = 3
L = 2 * M


# ---------------------------------------------------------------- a linear model
@pytest.fixture(scope="module")
def linear():
    rng = np.random.default_rng(7)
    A21 = rng.normal(size=(M, M))
    A22 = rng.normal(size=(M, M)) - 2 * np.eye(M)
    B = rng.normal(size=(M, M))

    def f(q, v, tau):
        return q @ A21.T + v @ A22.T + tau @ B.T

    A = np.block([[np.zeros((M, M)), np.eye(M)], [A21, A22]])
    Bfull = np.vstack([np.zeros((M, M)), B])
    return f, A, Bfull


def _spd(rng, n, scale=1e-2):
    X = rng.normal(size=(n, L, L))
    return X @ np.swapaxes(X, 1, 2) * scale + 1e-4 * np.eye(L)


def test_weights_of_the_paper():
    w = unscented_weights(L, kappa=0.0, mu=1e-3, varsigma=2.0)
    assert w.lam == pytest.approx(1e-6 * 6 - 6)
    assert w.wm[0] == pytest.approx(-999999.0, rel=1e-9)
    assert w.wm[1] == pytest.approx(1 / (2 * 6e-6), rel=1e-9)
    assert w.wc[0] == pytest.approx(w.wm[0] + 3 - 1e-6, rel=1e-12)
    assert w.wm.sum() == pytest.approx(1.0, abs=1e-9)
    assert w.c == pytest.approx(np.sqrt(6e-6))


def test_literal_eq7_loses_all_precision(linear, rng):
    """Why the mean-centred form: eq. (7) as printed has ~2e12 entries and fails."""
    f, A, _ = linear
    w = unscented_weights(L, 0.0, 1e-3, 2.0)
    W = literal_weight_matrix(w)
    assert np.abs(W).max() > 1e12
    mean = rng.normal(size=(2, L))
    P = _spd(rng, 2)
    tau = rng.normal(size=(2, M))
    chi = mean[:, None, :] + sigma_deviations(np.linalg.cholesky(P), w.c)
    F = np.concatenate([chi[..., M:], f(chi[..., :M], chi[..., M:], np.broadcast_to(tau[:, None], (2, 2 * L + 1, M)))], -1)
    lit = np.swapaxes(chi, 1, 2) @ W @ F
    lit = lit + np.swapaxes(lit, 1, 2)
    ref = A @ P + P @ A.T
    assert np.abs(lit - ref).max() / np.abs(ref).max() > 1.0
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(P + 1e-3 * lit)  # one 1 ms Euler step of the literal form


@pytest.mark.parametrize("mu", [1e-3, 1e-1, 1.0])
def test_covariance_derivative_is_exact_on_linear_model(linear, rng, mu):
    """dP/dt = A P + P Aᵀ + V to 1e-9 relative, including the paper's μ = 1e-3."""
    f, A, Bf = linear
    ukf = CDUKF(f, M, mu=mu)
    n = 3
    mean = rng.normal(size=(n, L))
    P = _spd(rng, n)
    tau = rng.normal(size=(n, M))
    V = np.abs(rng.normal(size=(n, L))) * 1e-3
    dm, dP, _, _ = ukf.moment_derivatives(mean, P, tau, V)
    ref = A @ P + P @ A.T + V[:, :, None] * np.eye(L)
    assert np.abs(dP - ref).max() / np.abs(ref).max() <= 1e-9
    ref_m = mean @ A.T + tau @ Bf.T
    assert np.abs(dm - ref_m).max() / np.abs(ref_m).max() <= 1e-8


def _exact_discretisation(A, Bf, V, h):
    """Φ, Γ and Q_d of a linear SDE over h (Van Loan's method)."""
    n = A.shape[0]
    Phi = sla.expm(A * h)
    aug = np.zeros((2 * n, 2 * n))
    aug[:n, :n] = -A
    aug[:n, n:] = np.diag(V)
    aug[n:, n:] = A.T
    E = sla.expm(aug * h)
    Qd = E[n:, n:].T @ E[:n, n:]
    augB = np.zeros((n + Bf.shape[1], n + Bf.shape[1]))
    augB[:n, :n] = A
    augB[:n, n:] = Bf
    Gamma = sla.expm(augB * h)[:n, n:]
    return Phi, Gamma, 0.5 * (Qd + Qd.T)


@pytest.mark.parametrize("measure", ["full", "position"])
def test_cd_ukf_equals_exact_discrete_kalman_filter(linear, measure):
    """On a linear-Gaussian model the CD-UKF is the Kalman filter (Kalman–Bucy prediction)."""
    f, A, Bf = linear
    rng = np.random.default_rng(11)
    h = 0.01
    ukf = CDUKF(f, M, mu=1e-3, measure=measure, integrator="rk4", substeps=20)
    p = ukf.p
    H = np.eye(L)[:p]
    V = np.full(L, 2e-3)
    R = np.full(p, 0.05)
    Phi, Gamma, Qd = _exact_discretisation(A, Bf, V, h)
    mean = rng.normal(size=(1, L))
    P = _spd(rng, 1)
    mk, Pk = mean[0].copy(), P[0].copy()
    for k in range(200):
        tau = rng.normal(size=(1, M))
        pred = ukf.predict(mean, P, tau, V[None], h, t=k * h)
        mk = Phi @ mk + Gamma @ tau[0]
        Pk = Phi @ Pk @ Phi.T + Qd
        assert np.allclose(pred.mean[0], mk, rtol=1e-9, atol=1e-9)
        assert np.allclose(pred.cov[0], Pk, rtol=1e-9, atol=1e-11)
        y = rng.normal(size=(1, p))
        upd = ukf.update(pred.mean, pred.cov, y, R[None], t=(k + 1) * h)
        S = H @ Pk @ H.T + np.diag(R)
        K = Pk @ H.T @ np.linalg.inv(S)
        mk = mk + K @ (y[0] - H @ mk)
        Pk = Pk - K @ S @ K.T
        assert np.allclose(upd.mean[0], mk, rtol=1e-9, atol=1e-9)
        assert np.allclose(upd.cov[0], Pk, rtol=1e-9, atol=1e-11)
        assert np.allclose(upd.hph[0], np.diag(H @ pred.cov[0] @ H.T), rtol=1e-9)
        mean, P = upd.mean, upd.cov


def test_closed_form_update_equals_sigma_point_sums(rng):
    """The update evaluates eq. (10)'s sums in closed form; they equal the sigma-point sums."""
    ukf = CDUKF(lambda q, v, t: q, M, mu=1e-3)
    n = 4
    mean = rng.normal(size=(n, L))
    P = _spd(rng, n)
    y = rng.normal(size=(n, L))
    R = rng.uniform(0.01, 0.1, size=(n, L))
    upd = ukf.update(mean, P, y, R)
    m_ref, P_ref = sigma_point_update(mean, P, y, R, ukf.weights, L)
    assert np.allclose(upd.mean, m_ref, rtol=1e-9, atol=1e-12)
    assert np.allclose(upd.cov, P_ref, rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------- the Omni
def _naive_predict(robot, mean, P, tau, V, h, w):
    """A deliberately plain single-agent Särkkä RK4: loops over sigma points."""
    Lx = mean.size
    m = Lx // 2

    def rhs(mv, Pv):
        S = np.linalg.cholesky(Pv)
        chi = [mv] + [mv + w.c * S[:, j] for j in range(Lx)] + [mv - w.c * S[:, j] for j in range(Lx)]
        F = [np.concatenate([x[m:], robot.forward_dynamics(x[:m], x[m:], tau)]) for x in chi]
        fbar = F[0] + sum(w.wm[i] * (F[i] - F[0]) for i in range(1, len(F)))
        dP = sum(w.wc[i] * np.outer(chi[i] - mv, F[i] - fbar) for i in range(1, len(F)))
        return fbar, dP + dP.T + np.diag(V)

    k1 = rhs(mean, P)
    k2 = rhs(mean + h / 2 * k1[0], P + h / 2 * k1[1])
    k3 = rhs(mean + h / 2 * k2[0], P + h / 2 * k2[1])
    k4 = rhs(mean + h * k3[0], P + h * k3[1])
    return (mean + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            P + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def test_batched_prediction_equals_naive_per_agent_reference(omni_model, rng):
    """Batched over agents and sigma points == a plain loop, with sigma points re-formed per stage."""
    ukf = CDUKF(omni_model.forward_dynamics, M, mu=1e-3, integrator="rk4")
    n = 4
    mean = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(0, 1.79, n), rng.uniform(-2.45, -0.25, n),
                            rng.normal(size=(n, M))])
    P = _spd(rng, n, 1e-3)
    tau = rng.normal(size=(n, M)) * 0.05
    V = np.full((n, L), 1e-4)
    pred = ukf.predict(mean, P, tau, V, 1e-3)
    for a in range(n):
        mr, Pr = _naive_predict(omni_model, mean[a], P[a], tau[a], V[a], 1e-3, ukf.weights)
        assert np.allclose(pred.mean[a], mr, rtol=1e-12, atol=1e-12)
        assert np.allclose(pred.cov[a], 0.5 * (Pr + Pr.T), rtol=1e-9, atol=1e-14)


def test_batched_filter_equals_independent_filters(omni_model, rng):
    ukf = CDUKF(omni_model.forward_dynamics, M, integrator="heun", substeps=2)
    n = 4
    mean = np.column_stack([np.zeros(n), np.ones(n), -1.6 * np.ones(n), rng.normal(size=(n, M)) * 0.1])
    P = _spd(rng, n, 1e-3)
    R = np.abs(rng.normal(size=(n, L))) * 0.01 + 1e-3
    V = np.full((n, L), 1e-5)
    means, covs = [mean[a : a + 1] for a in range(n)], [P[a : a + 1] for a in range(n)]
    for k in range(20):
        tau = rng.normal(size=(n, M)) * 0.05
        y = mean + rng.normal(size=(n, L)) * 0.05
        pb = ukf.predict(mean, P, tau, V, 1e-3)
        ub = ukf.update(pb.mean, pb.cov, y, R)
        mean, P = ub.mean, ub.cov
        for a in range(n):
            ps = ukf.predict(means[a], covs[a], tau[a : a + 1], V[a : a + 1], 1e-3)
            us = ukf.update(ps.mean, ps.cov, y[a : a + 1], R[a : a + 1])
            means[a], covs[a] = us.mean, us.cov
            assert np.allclose(ps.qdd_hat[0], pb.qdd_hat[a], rtol=1e-12, atol=1e-12)
    assert np.allclose(np.vstack(means), mean, rtol=1e-12, atol=1e-12)
    assert np.allclose(np.vstack(covs), P, rtol=1e-10, atol=1e-16)


def test_predicted_acceleration_matches_dynamics_for_tiny_covariance(omni_model, rng):
    ukf = CDUKF(omni_model.forward_dynamics, M, integrator="euler")
    mean = np.array([[0.2, 1.0, -1.6, 0.1, -0.2, 0.3]])
    P = np.eye(L)[None] * 1e-14
    tau = np.array([[0.01, 0.1, 0.05]])
    pred = ukf.predict(mean, P, tau, np.zeros((1, L)), 1e-3)
    ref = omni_model.forward_dynamics(mean[:, :M], mean[:, M:], tau)
    assert np.allclose(pred.qdd_hat, ref, rtol=1e-6)
    assert np.all(pred.qdd_var >= 0) and np.all(pred.qdd_var < 1e-8)


@settings(max_examples=15, deadline=None)
@given(
    q=st.tuples(st.floats(-1.0, 1.0), st.floats(0.0, 1.79), st.floats(-2.45, -0.25)),
    log_r=st.floats(-4.0, 0.0),
    seed=st.integers(0, 2**16),
)
def test_covariances_stay_symmetric_positive_definite(omni_model, q, log_r, seed):
    """Long-ish seeded run on the Omni: P stays SPD for random states and noise levels."""
    rng = np.random.default_rng(seed)
    ukf = CDUKF(omni_model.forward_dynamics, M, mu=1e-3, integrator="rk4")
    r = 10.0**log_r
    x = np.concatenate([q, np.zeros(M)])[None]
    mean, P = x.copy(), np.eye(L)[None] * r
    R = np.full((1, L), r)
    V = np.full((1, L), 1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumericalWarning)
        for k in range(150):
            tau = omni_model.gravity(mean[:, :M]) + rng.normal(size=(1, M)) * 0.01
            pred = ukf.predict(mean, P, tau, V, 1e-3)
            x = np.concatenate([x[:, :M] + 1e-3 * x[:, M:], x[:, M:] + 1e-3 * omni_model.forward_dynamics(
                x[:, :M], x[:, M:], tau)], axis=1)
            upd = ukf.update(pred.mean, pred.cov, x + rng.normal(size=(1, L)) * np.sqrt(r), R)
            mean, P = upd.mean, upd.cov
            assert np.array_equal(P, np.swapaxes(P, 1, 2))
            assert np.linalg.eigvalsh(P[0])[0] > 0


# ---------------------------------------------------------------- repair
def test_indefinite_covariance_is_repaired_with_a_warning():
    P = np.stack([np.eye(3), np.diag([1.0, -1e-3, 1.0])])
    with pytest.warns(NumericalWarning, match=r"agent 7: .* at t=1\.5 s"):
        S, fixed = safe_cholesky(P, t=1.5, agents=[3, 7])
    assert np.allclose(S[0], np.eye(3))
    assert np.linalg.eigvalsh(fixed[1])[0] > 0
    assert np.allclose(S[1] @ S[1].T, fixed[1])


def test_nonfinite_covariance_raises_divergence():
    P = np.stack([np.eye(3), np.full((3, 3), np.nan)])
    with pytest.raises(DivergenceError, match="agent 2: .* not finite"):
        safe_cholesky(P, t=0.1)
