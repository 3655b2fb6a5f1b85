"""The square-root CD-UKF (``estimator.ukf.form = "square-root"``) against the covariance form.

The two forms integrate the same continuous-time filter (eqs. 8-9) but are different discretisations
of it: the square-root form steps the linear part (dq/dt = q̇ with the process noise) exactly, and
integrates the acceleration's part as Särkkä's rate of the factor.  So they agree to the integrator's
order, not to rounding; these tests hold each piece to its exact identity, and the whole to the
convergence and the agreement measured in docs/theory.md.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla

import noisesel
from noisesel.errors import ConfigError, NumericalWarning
from noisesel.model import kernels
from noisesel.model.ukf import CDUKF
from noisesel.sim.scenario import LocalGroup, Scenario

from .conftest import CONFIGS
from .test_ukf import _exact_discretisation, _spd, linear  # noqa: F401  (linear is a fixture)

M = 3
L = 2 * M


def _lower(rng, n, scale=0.1):
    return np.linalg.cholesky(_spd(rng, n, scale))


def test_triangularisation_keeps_the_product_and_a_positive_diagonal(rng):
    for r, c in ((6, 12), (9, 9), (3, 12)):
        G = rng.normal(size=(r, c))
        P = G @ G.T
        T = G.copy()
        kernels._tria(T, np.empty(c))
        assert np.all(np.triu(T[:, :r], 1) == 0.0) and np.all(T[:, r:] == 0.0)
        assert np.all(np.diag(T) > 0.0)
        assert np.allclose(T @ T.T, P, rtol=1e-13, atol=1e-13 * np.abs(P).max())


def test_linear_flow_is_the_exact_step_of_the_kinematics_and_the_noise(rng):
    """``linear_flow`` against the matrix exponential (Van Loan) of dq/dt = q̇ with the noise V."""
    S = _lower(rng, 2)
    mean = rng.normal(size=(2, L))
    V = rng.uniform(0.0, 2.0, size=(2, L))
    V[1, :M] = 0.0  # no noise on q: the velocity's noise alone
    tau = 3e-3
    A = np.block([[np.zeros((M, M)), np.eye(M)], [np.zeros((M, M)), np.zeros((M, M))]])
    mo, So = np.empty_like(mean), np.empty_like(S)
    kernels.linear_flow(mean, S, V, tau, mo, So)
    for a in range(2):
        Phi, _, Qd = _exact_discretisation(A, np.zeros((L, 1)), V[a], tau)
        P = Phi @ S[a] @ S[a].T @ Phi.T + Qd
        assert np.allclose(So[a] @ So[a].T, P, rtol=1e-12, atol=1e-15)
        assert np.allclose(mo[a], Phi @ mean[a], rtol=1e-15, atol=1e-15)
        assert np.all(np.triu(So[a], 1) == 0.0) and np.all(np.diag(So[a]) > 0)


@pytest.mark.parametrize("p", [L, M])
def test_array_update_equals_the_covariance_update(rng, p):
    n = 3
    P = _spd(rng, n, 0.05)
    S = np.linalg.cholesky(P)
    mean, y = rng.normal(size=(n, L)), rng.normal(size=(n, p))
    R = rng.uniform(1e-4, 1e-1, size=(n, p))
    outs = {}
    for name, fn, cov in (("cov", kernels.linear_update, P), ("sqrt", kernels.sqrt_update, S)):
        out = [np.empty((n, L)), np.empty((n, L, L)), np.empty((n, p)), np.empty((n, L)), np.empty((n, p)),
               np.empty((n, L))]
        assert fn(mean, cov, y, R, *out) == -1
        outs[name] = out
    (m1, P1, i1, c1, h1, d1), (m2, S2, i2, c2, h2, d2) = outs["cov"], outs["sqrt"]
    assert np.allclose(m2, m1, rtol=1e-12, atol=1e-13)
    assert np.allclose(S2 @ np.swapaxes(S2, 1, 2), P1, rtol=1e-11, atol=1e-14)
    assert np.all(np.triu(S2, 1) == 0.0)
    for a, b in ((i2, i1), (c2, c1), (h2, h1), (d2, d1)):
        assert np.allclose(a, b, rtol=1e-11, atol=1e-14)


def test_square_root_rate_reproduces_the_covariance_rate(omni_model, rng):
    """At P = S Sᵀ, ``dS Sᵀ + S dSᵀ`` is the covariance form's Ṗ (eq. 9), and dS is lower triangular."""
    kw = dict(mu=1e-3, integrator="heun", robot=omni_model)
    cov_form = CDUKF(omni_model.forward_dynamics, M, **kw)
    sqrt_form = CDUKF(omni_model.forward_dynamics, M, form="square-root", **kw)
    n = 4
    mean = np.column_stack([rng.normal(0, 0.3, n), 1 + rng.normal(0, 0.3, n), -1.6 + rng.normal(0, 0.3, n),
                            rng.normal(0, 0.5, (n, M))])
    P = _spd(rng, n, 1e-3)
    S = np.linalg.cholesky(P)
    tau, V = rng.normal(0, 0.1, (n, M)), rng.uniform(0, 1e-2, (n, L))
    dm1, dP, am1, av1 = cov_form.moment_derivatives(mean, P, tau, V)
    dm2, dS, am2, av2 = sqrt_form.moment_derivatives(mean, S, tau, V)
    assert np.all(np.triu(dS, 1) == 0.0)
    rebuilt = dS @ np.swapaxes(S, 1, 2) + S @ np.swapaxes(dS, 1, 2)
    assert np.allclose(rebuilt, dP, rtol=1e-9, atol=1e-9 * np.abs(dP).max())
    for a, b in ((dm2, dm1), (am2, am1), (av2, av1)):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


def test_the_split_rate_and_the_linear_part_make_up_the_whole_rate(rng):
    """``accel_moments`` without the kinematics (the part the square-root form integrates between its
    exact linear steps) plus the kinematic block ``P[:, q̇] + P[q̇, :]``, V and ``dq/dt = q̇`` is the full rate."""
    n, N = 3, 2 * L + 1
    mean, P = rng.normal(size=(n, L)), _spd(rng, n)
    S, A, V = np.linalg.cholesky(P), rng.normal(size=(n, N, M)), rng.uniform(0, 1, (n, L))
    c, w, wc0 = 0.5, 2.0, -3.0
    full = [np.empty((n, L)), np.empty((n, L, L)), np.empty((n, M)), np.empty((n, M))]
    part = [np.empty((n, L)), np.empty((n, L, L)), np.empty((n, M)), np.empty((n, M))]
    kernels.accel_moments(mean, P, S, A, c, w, wc0, V, *full)
    kernels.accel_moments(mean, S, S, A, c, w, wc0, np.zeros_like(V), *part, False)
    kin = np.zeros((n, L, L))
    kin[:, :, :M] += P[:, :, M:]
    kin[:, :M, :] += P[:, M:, :]
    assert np.allclose(part[1] + kin + V[:, :, None] * np.eye(L), full[1], rtol=1e-14, atol=1e-14)
    assert np.all(part[0][:, :M] == 0.0) and np.array_equal(part[0][:, M:], full[0][:, M:])
    assert np.array_equal(part[2], full[2]) and np.array_equal(part[3], full[3])


def test_square_root_filter_converges_to_the_exact_kalman_filter_at_second_order(linear):  # noqa: F811
    """On a linear-Gaussian model the exact filter is known; the square-root form's error falls by
    about 4 per halving of the step: its Strang splitting makes it second order even with RK4
    (docs/theory.md states the price), and the error is small."""
    f, A, Bf = linear
    h, K = 0.01, 40
    V, R = np.full(L, 2e-3), np.full(L, 0.05)
    Phi, Gamma, Qd = _exact_discretisation(A, Bf, V, h)
    rng = np.random.default_rng(11)
    mean0, P0 = rng.normal(size=(1, L)), _spd(rng, 1)
    taus, ys = rng.normal(size=(K, 1, M)), rng.normal(size=(K, 1, L))
    mk, Pk, exact = mean0[0].copy(), P0[0].copy(), []
    for k in range(K):
        mk, Pk = Phi @ mk + Gamma @ taus[k, 0], Phi @ Pk @ Phi.T + Qd
        G = Pk @ np.linalg.inv(Pk + np.diag(R))
        mk, Pk = mk + G @ (ys[k, 0] - mk), Pk - G @ Pk
        exact.append((mk.copy(), Pk.copy()))
    errors = []
    for substeps in (2, 4, 8):
        ukf = CDUKF(f, M, mu=1e-3, integrator="rk4", substeps=substeps, form="square-root")
        mean, S = mean0, np.linalg.cholesky(P0)
        err = 0.0
        for k in range(K):
            pred = ukf.predict(mean, S, taus[k], V[None], h, t=k * h)
            upd = ukf.update(pred.mean, pred.cov, ys[k], R[None], t=(k + 1) * h)
            mean, S = upd.mean, upd.cov
            err = max(err, np.abs(mean[0] - exact[k][0]).max(), np.abs(S[0] @ S[0].T - exact[k][1]).max())
        errors.append(err)
    assert errors[-1] < 1e-5
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5, errors


class _Shadow(LocalGroup):
    """The closed loop's own group, with a second estimator fed the same measurements and torques."""

    def __init__(self, controller, shadow):
        super().__init__(controller)
        self.shadow, self.dq, self.dqd = shadow, 0.0, 0.0

    def start(self, y0, t0):
        super().start(y0, t0)
        self.s = self.shadow.init(np.asarray(y0, float), t0)

    def observe(self, y, t):
        super().observe(y, t)
        self.s = self.shadow.update(self.s, np.asarray(y, float), t)
        d = np.abs(self.state.est.mean - self.s.mean)
        self.dq, self.dqd = max(self.dq, d[:, :M].max()), max(self.dqd, d[:, M:].max())

    def act(self, inbox, A, b, lead, t):
        tau = super().act(inbox, A, b, lead, t)
        self.s = self.shadow.predict(self.s, tau)
        return tau


def _shadow_run(substeps: int, duration: float = 2.0) -> tuple[float, float]:
    from noisesel.sim.follower import build_follower

    cfg = noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection")
    base = {"simulation.duration": duration, "simulation.engine": "python", "estimator.ukf.substeps": substeps}
    sc = Scenario(noisesel.with_overrides(cfg, base))
    shadow = build_follower(noisesel.with_overrides(cfg, {**base, "estimator.ukf.form": "square-root"}),
                            sc.robot).estimator
    g = _Shadow(sc.follower, shadow)
    sc._run(groups=[g])
    return g.dq, g.dqd


@pytest.mark.slow
def test_on_the_paper_scenario_the_forms_agree_and_converge_together():
    """The square-root filter shadows the covariance filter of the paper's closed loop on the same y
    and τ for 2 s: they agree to 6.8e-5 rad in q̂ and 2.5e-4 rad/s in q̂̇ at the paper's 1 ms (1.6e-5 rad
    on the numpy streams' realisation; the filter's own error is ~1.7e-2 rad), and 4 times closer with two
    substeps (second order: the two forms' schemes differ by O(h²) and share their limit)."""
    dq1, dqd1 = _shadow_run(1)
    dq2, dqd2 = _shadow_run(2)
    assert dq1 < 1e-4 and dqd1 < 4e-4, (dq1, dqd1)
    assert dq1 / dq2 > 3.5 and dqd1 / dqd2 > 3.5, (dq1, dq2, dqd1, dqd2)


@pytest.mark.slow
def test_closed_loop_over_15s_selects_the_same_and_tracks_alike():
    """The full paper scenario in each form (native engine when built): the same selection history in
    both variants, and agent 2's errors within 3 %.  The trajectories themselves drift apart by
    ~7e-3 rad: the sliding-mode sign turns any difference, even a rounding one, into chattering of
    its own (docs/theory.md)."""
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    for variant in cfg.variant_names():
        r = {form: Scenario(noisesel.with_overrides(cfg.variant(variant), {"estimator.ukf.form": form})).run()
             for form in ("covariance", "square-root")}
        a, b = r["covariance"], r["square-root"]
        assert np.array_equal(a.selection == 0, b.selection == 0)
        late = a.t >= 8.0
        for res in (a, b):
            res.rms = np.sqrt(np.mean(res.tracking_error[late, 1, :] ** 2))
        assert abs(b.rms / a.rms - 1) < 0.03, (variant, a.rms, b.rms)


def _ill_conditioned(form: str, omni_model, seconds: float = 1.0):
    """One Omni driven open loop, position measured with R = 1e-8 rad², a vague velocity prior (1e4)
    and V = 1e-8: the update's P⁺ = P⁻ − K H P⁻ subtracts two nearly equal numbers of order 1e4."""
    h, K = 1e-3, int(round(seconds / 1e-3))
    Rv, ivv, Vd = 1e-8, 1e4, 1e-8
    rng = np.random.default_rng(1)
    q, v = np.array([[0.0, 1.0, -1.6]]), np.zeros((1, M))
    truth, ys, taus = [], [], []
    for k in range(K):  # the plant: RK4 under a smooth torque
        tau = np.array([[0.02 * np.sin(3 * k * h), 0.05 * np.cos(2 * k * h), 0.03 * np.sin(5 * k * h)]])

        def f(x):
            return np.concatenate([x[:, M:], omni_model.forward_dynamics(x[:, :M], x[:, M:], tau)], axis=1)

        x = np.concatenate([q, v], axis=1)
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, v = x[:, :M], x[:, M:]
        truth.append(x[0]); taus.append(tau); ys.append(q + np.sqrt(Rv) * rng.standard_normal((1, M)))
    ukf = CDUKF(omni_model.forward_dynamics, M, measure="position", integrator="heun", robot=omni_model, form=form)
    mean = np.array([[0.0, 1.0, -1.6, 0.0, 0.0, 0.0]])
    cov = ukf.initial(np.array([[Rv] * M + [ivv] * M]))
    est, lowest = [], np.inf
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        for k in range(K):
            pred = ukf.predict(mean, cov, taus[k], np.full((1, L), Vd), h, t=k * h)
            upd = ukf.update(pred.mean, pred.cov, ys[k], np.full((1, M), Rv), t=(k + 1) * h)
            mean, cov = upd.mean, upd.cov
            est.append(mean[0])
            lowest = min(lowest, np.linalg.eigvalsh(ukf.covariance(cov)[0]).min())
    err = np.array(est) - np.array(truth)
    repairs = sum(1 for w in caught if issubclass(w.category, NumericalWarning))
    late = slice(K // 2, None)
    return repairs, np.sqrt(np.mean(err[late, :M] ** 2)), np.sqrt(np.mean(err[late, M:] ** 2)), lowest


def test_an_ill_conditioned_filter_needs_repairs_only_in_the_covariance_form(omni_model):
    """The case of docs/theory.md: the covariance form repairs P at nearly every stage (1999 times in
    1000 steps) and loses accuracy.  The square-root form has no repair path; what shows it copes is
    that its posterior P = S Sᵀ stays positive definite after every update (its smallest eigenvalue,
    checked independently) and that its estimate is far more accurate (the docs' table: 180 × in q)."""
    cov_repairs, cov_q, cov_v, _ = _ill_conditioned("covariance", omni_model)
    sqrt_repairs, sqrt_q, sqrt_v, sqrt_lowest = _ill_conditioned("square-root", omni_model)
    assert cov_repairs > 500
    assert sqrt_repairs == 0 and sqrt_lowest > 0.0
    assert 10 * sqrt_q <= cov_q and 10 * sqrt_v <= cov_v, (sqrt_q, cov_q, sqrt_v, cov_v)


def test_the_form_is_a_validated_choice():
    cfg = noisesel.load_config(CONFIGS / "paper.toml")
    with pytest.raises(ConfigError, match="estimator.ukf.form"):
        noisesel.with_overrides(cfg, {"estimator.ukf.form": "cholesky"})


def test_in_the_closed_loop_only_the_covariance_form_repairs():
    """The paper scenario with positions measured and a vague velocity prior (1e4): the covariance
    form repairs P at the start, in both engines alike.  The square-root form (which has no repair
    path) runs through in both engines, with estimates as accurate as the covariance form's."""
    cfg = noisesel.with_overrides(noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection"),
                                  {"simulation.duration": 0.3, "estimator.ukf.measure": "position",
                                   "estimator.ukf.initial_velocity_variance": 1e4})
    from noisesel.sim.native import available

    for engine in ("python", "native") if available() else ("python",):
        err = {}
        for form, expect_repairs in (("covariance", True), ("square-root", False)):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", NumericalWarning)
                r = Scenario(noisesel.with_overrides(cfg, {"simulation.engine": engine,
                                                           "estimator.ukf.form": form})).run()
            assert r.engine == engine
            repairs = [w for w in caught if issubclass(w.category, NumericalWarning)]
            assert bool(repairs) == expect_repairs, (engine, form, [str(w.message) for w in repairs])
            err[form] = np.sqrt(np.mean((r.q_hat - r.q) ** 2))
        assert err["square-root"] <= 1.05 * err["covariance"], err
