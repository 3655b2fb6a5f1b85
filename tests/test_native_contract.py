"""The compiled core's configuration contract and its kernels, one by one, against the Python engine.

* ``EngineConfig`` (``noisesel/native/config.hpp``) is the one list of the core's settings: the
  Python side produces exactly its visitor's keys, the native FMU reads the same ones, and the
  core's validation states the same rules as the pydantic models on sample values.
* Each kernel the extension exposes (``_native.kernels``) equals its Python twin in
  ``noisesel/model/kernels.py`` / ``ukf.py`` / ``noise.py`` / ``plant.py`` bit for bit on random inputs, so
  that a failing scenario identity (tests/test_native.py) can be narrowed to one kernel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import noisesel
from noisesel.config.build import build_context, build_graph, load_robot
from noisesel.errors import ConfigError
from noisesel.sim.native import _native, engine_config, model

from .conftest import CONFIGS, shipped_configs


@pytest.fixture(scope="module")
def paper():
    return noisesel.load_config(CONFIGS / "paper.toml").variant("with-selection")


def _engine_dict(cfg, receivers=None):
    robot = load_robot(cfg)
    graph = build_graph(cfg)
    ctx = build_context(cfg, robot, receivers=receivers)
    return engine_config(cfg, ctx, graph), robot


# ---------------------------------------------------------------- the contract
@pytest.mark.parametrize("receivers", [None, [1]], ids=["simulation", "one-fmu-agent"])
def test_the_python_side_produces_exactly_the_visitors_keys(paper, receivers):
    d, _ = _engine_dict(paper, receivers)
    assert list(d) == list(_native.EngineConfig.keys())


def test_every_shipped_config_makes_a_valid_engine_config():
    for path in shipped_configs():
        cfg = noisesel.load_config(path)
        for v in cfg.variant_names() or [None]:
            c = cfg.variant(v) if v else cfg
            try:
                d, robot = _engine_dict(c)
            except ValueError:  # a kind without a native twin (its engine is Python)
                continue
            assert _native.EngineConfig(d).problems(robot.nv) == [], (path.name, v)


def test_an_unknown_a_missing_or_a_mistyped_key_is_refused_naming_it(paper):
    d, _ = _engine_dict(paper)
    with pytest.raises(ValueError, match="estimator.ukf.muu: is not a setting"):
        _native.EngineConfig({**d, "estimator.ukf.muu": 1.0})
    with pytest.raises(ValueError, match="selection.xi: missing"):
        _native.EngineConfig({k: v for k, v in d.items() if k != "selection.xi"})
    with pytest.raises(ValueError, match="controller.bae: must be one of 'zero', 'std', 'variance'"):
        _native.EngineConfig({**d, "controller.bae": "sigma"})


def test_the_text_form_round_trips_every_value(paper):
    d, _ = _engine_dict(paper)
    c = _native.EngineConfig(d)
    back = _native.EngineConfig.from_text(c.to_text()).to_dict()
    for k, v in c.to_dict().items():
        assert np.array_equal(np.asarray(back[k]), np.asarray(v)), k
    with pytest.raises(ValueError, match="names a key the engine does not have"):
        _native.EngineConfig.from_text(c.to_text() + "bogus.key 1\n")
    with pytest.raises(ValueError, match="estimator.p: engine settings has no entry"):
        _native.EngineConfig.from_text("\n".join(ln for ln in c.to_text().splitlines()
                                                 if not ln.startswith("estimator.p ")))


def test_the_engine_refuses_a_config_with_every_problem_named(paper):
    d, robot = _engine_dict(paper)
    bad = {**d, "estimator.ukf.mu": -1.0, "selection.xi": np.array([0.2, 1.5, 0.2]), "robot.threads": 0}
    with pytest.raises(ValueError) as exc:
        _native.Engine(model(robot), _native.EngineConfig(bad))
    text = str(exc.value)
    for key in ("estimator.ukf.mu", "selection.xi", "robot.threads"):
        assert key in text


#: (TOML path, value as the config spells it, the engine's value or a callable of the old one) per rule
#: of the fields a user tunes; each is tried in both validators
RULES = [
    ("controller.kappa", v, v) for v in (8.0, 1e-9, 0.0, -1.0, math.inf, math.nan)
] + [
    ("controller.beta", v, v) for v in (1.0, 0.0, -2.0)
] + [
    ("controller.alpha", s, x) for s, x in (("7/5", 1.4), ("5/3", 5 / 3), ("3/2", 1.5), ("1/1", 1.0), ("9/5", 1.8),
                                            ("11/5", 2.2), (1.4, 1.4), (1.41, 1.41))
] + [
    ("controller.bae_scale", v, v) for v in (0.0, 3.0, -1.0, math.inf)
] + [
    ("controller.boundary_layer", v, v) for v in (0.0, 0.01, -0.01, math.nan)
] + [
    ("selection.xi", v, v) for v in (0.0, 0.2, 0.999, 1.0, -0.1, math.nan)
] + [
    ("selection.period", v, v) for v in (0.1, 0.001, 0.0015, 0.0, -0.1, math.inf)
] + [
    ("estimator.window", v, v) for v in (1, 100, 1_000_000, 1_000_001, 0)
] + [
    ("estimator.p", v, v) for v in (1.0, 0.0, -1.0, math.inf)
] + [
    ("estimator.prior_shape", v, v) for v in (0.0, 2.0, -1.0, math.inf)
] + [
    ("estimator.ukf.mu", v, v) for v in (1e-3, 1.0, 0.0, -1.0, math.inf)
] + [
    ("estimator.ukf.kappa", v, v) for v in (0.0, 3.0, -5.0, -6.0, -7.0, math.inf)
] + [
    ("estimator.ukf.varsigma", v, v) for v in (2.0, -3.0, math.nan)
] + [
    ("estimator.ukf.substeps", v, v) for v in (1, 10_000, 10_001, 0)
] + [
    ("simulation.plant_substeps", v, v) for v in (1, 10_000, 10_001, 0)
] + [
    ("simulation.message_delay", v, v) for v in (0, 3, 10_000, 10_001, -1)
]


def _pydantic_accepts(cfg, path, value) -> bool:
    try:
        noisesel.with_overrides(cfg, {path: value})
    except ConfigError:
        return False
    return True


def _core_accepts(d, m, path, value) -> bool:
    current = d[path]
    new = np.full_like(np.asarray(current, dtype=float), value) if np.ndim(current) else value
    problems = _native.EngineConfig({**d, path: new}).problems(m)
    return not any(key == path for key, _ in problems)


@pytest.mark.parametrize("path, spelled, value", RULES, ids=[f"{p}={s}" for p, s, _ in RULES])
def test_the_core_states_the_same_rule_as_the_config(paper, path, spelled, value):
    """The FMU's parameter checks and the Python validation are one rule (the core's, the pydantic model's)."""
    d, robot = _engine_dict(paper)
    assert _pydantic_accepts(paper, path, spelled) == _core_accepts(d, robot.nv, path, value)


# ---------------------------------------------------------------- the kernels
@pytest.fixture
def spd(rng):
    def make(L):
        A = rng.normal(size=(L, L))
        return A @ A.T + L * np.eye(L)
    return make


@pytest.mark.parametrize("L", [2, 6, 12, 14])
def test_cholesky_and_spd_solve_are_the_reference_bit_for_bit(spd, rng, L):
    from noisesel.model import kernels

    P = spd(L)
    S = np.zeros((L, L))
    assert kernels.cholesky(P, S)
    ok, S_core = _native.kernels.cholesky(P)
    assert ok and np.array_equal(S, S_core)
    p = L // 2
    A, B = spd(p), rng.normal(size=(p, L))
    X, G = np.zeros((p, L)), np.zeros((p, p))
    assert kernels.spd_solve(A, B, G, X)
    ok, X_core = _native.kernels.spd_solve(A, B)
    assert ok and np.array_equal(X, X_core)
    assert not _native.kernels.cholesky(-P)[0]


@pytest.mark.parametrize("L", [6, 12])
def test_the_square_root_kernels_are_the_reference_bit_for_bit(spd, rng, L):
    from noisesel.model import kernels

    S = np.linalg.cholesky(spd(L))
    G = rng.normal(size=(L, 2 * L))
    G_py = G.copy()
    kernels._tria(G_py, np.zeros(2 * L))
    assert np.array_equal(G_py, _native.kernels.tria(G))
    mean, Vd, tau = rng.normal(size=L), np.abs(rng.normal(size=L)), 0.0005
    mo, so = np.zeros((1, L)), np.zeros((1, L, L))
    kernels.linear_flow(mean[None], S[None], Vd[None], tau, mo, so)
    m_core, s_core = _native.kernels.linear_flow(mean, S, Vd, tau)
    assert np.array_equal(mo[0], m_core) and np.array_equal(so[0], s_core)
    dP = spd(L)
    dS = np.zeros((1, L, L))
    kernels.sqrt_rate(S[None], dP[None], dS)
    assert np.array_equal(dS[0], _native.kernels.sqrt_rate(S, dP))


def test_unscented_weights_are_eqs_5_and_6_as_the_reference_computes_them():
    from noisesel.model.ukf import unscented_weights

    for L, kappa, mu, varsigma in ((6, 0.0, 1e-3, 2.0), (12, 3.0, 0.5, 1.0), (14, -2.0, 1.0, 0.0)):
        w = unscented_weights(L, kappa, mu, varsigma)
        lam, c, wi, wc0 = _native.unscented_weights(L, kappa, mu, varsigma)
        assert (lam, c, wi, wc0) == (w.lam, w.c, float(w.wm[1]), float(w.wc[0]))


def test_selection_weights_are_eq_16_bit_for_bit(rng):
    from noisesel.components.selection import noise_threshold_weights

    m, n = 3, 5
    xi = np.array([0.2, 0.05, 0.3])
    nl = np.abs(rng.normal(size=(n, m))) * 0.2
    nl[1, 0] = xi[0]  # on the threshold: sgn(0) = 0, half a weight
    cols = [0, 1, 3]
    out = _native.kernels.select_weights("noise-threshold", xi, nl, cols, np.full((n, m), 7.0))
    ref = noise_threshold_weights(nl, xi)
    assert np.array_equal(out[cols], ref[cols]) and np.all(out[[2, 4]] == 7.0)
    assert np.all(_native.kernels.select_weights("all-neighbors", xi, nl, cols, np.zeros((n, m)))[cols] == 1.0)


def test_hysteresis_weights_are_the_reference_bit_for_bit(rng):
    """A dropped joint stays out while ω ≥ readmit; one in use, or one below readmit, follows eq. (16)."""
    from noisesel.components.selection import _HysteresisPolicy

    m, n = 3, 6
    xi, readmit = np.array([0.2, 0.05, 0.3]), np.array([0.1, 0.05, 0.15])
    nl = rng.uniform(0.0, 0.4, size=(n, m))
    nl[2, 0] = readmit[0]                                   # on the readmission level: stays out
    held = np.where(rng.random((n, m)) < 0.5, 0.0, 0.7)
    cols = list(range(n))
    out = _native.kernels.select_weights("noise-threshold", xi, nl, cols, held, readmit)
    ref = _HysteresisPolicy(xi, 0.1, readmit).weights(nl, np.ones((1, n)), [0], previous=held[None])[0]
    assert np.array_equal(out, ref)
    kept_out = (held == 0) & (nl >= readmit) & (nl < xi)
    assert kept_out.any() and np.all(out[kept_out] == 0.0)   # where eq. (16) alone would readmit


@pytest.mark.parametrize("overrides", [{}, {"controller.bae": "variance", "controller.boundary_layer": 0.01},
                                       {"controller.no_reference": "coast", "controller.neighbor_acceleration": "none"},
                                       {"controller.bae": "zero"}, {"controller.kappa_matching": True},
                                       {"controller.kappa_matching": True, "controller.bae": "variance"}])
def test_the_ntsm_law_is_the_reference_bit_for_bit(paper, rng, overrides):
    from noisesel.model import kernels

    cfg = noisesel.with_overrides(paper, overrides)
    d, _ = _engine_dict(cfg)
    c = _native.EngineConfig(d)
    n, m = 4, 3
    for trial in range(20):
        A = (rng.random(n) < 0.6).astype(float) * rng.uniform(0.5, 2.0, n)
        omega = rng.choice([0.0, 0.5, 1.0], size=(n, m))
        if trial % 5 == 0:
            omega[:] = 0.0  # D = 0: the fallback or coasting
        msg_q, msg_qd, nb_qdd = (rng.normal(size=(n, m)) for _ in range(3))
        q, qd, qdd_var = rng.normal(size=m), rng.normal(size=m), np.abs(rng.normal(size=m))
        b = float(rng.choice([0.0, 1.0]))
        lead = rng.normal(size=3 * m)
        i = int(rng.integers(n))
        acc, s = _native.kernels.ntsm_law(c, i, A, omega, msg_q, msg_qd, nb_qdd, q, qd, qdd_var, b, lead)
        ref = [np.zeros((1, m)) for _ in range(4)] + [np.zeros(1)]
        W = (A[:, None] * omega)[None]
        kernels.ntsm_law(q[None], qd[None], qdd_var[None], msg_q, msg_qd, nb_qdd, W, A[None], np.array([b]),
                         lead[:m], lead[m:2 * m], lead[2 * m:], d["controller.alpha"][i:i + 1],
                         d["controller.beta"][i:i + 1], d["controller.kappa"][i:i + 1],
                         {"zero": 0, "std": 1, "variance": 2}[d["controller.bae"]], d["controller.bae_scale"],
                         d["controller.boundary_layer"], d["controller.no_reference"] == "all-neighbors",
                         1.0 if d["controller.neighbor_acceleration"] == "estimate" else 0.0,
                         d["controller.kappa_matching"], *ref)
        assert np.array_equal(acc, ref[0][0]) and np.array_equal(s, ref[3][0])


@pytest.mark.parametrize("kind, extra", [("inverse-wishart", {}), ("inverse-wishart-window", {"window": 7}),
                                         ("inverse-wishart-forgetting", {"forgetting": 0.9}),
                                         ("inverse-wishart-window", {"window": 5, "bias_correction": True})])
def test_the_inverse_wishart_estimators_are_eqs_11_to_15_bit_for_bit(paper, rng, kind, extra):
    from noisesel.model.noise import InverseWishart

    cfg = noisesel.with_overrides(paper, {"estimator": {"kind": kind, **extra}})
    d, _ = _engine_dict(cfg)
    c = _native.EngineConfig(d)
    n, dim, T = 2, 6, 23
    prior = np.abs(rng.normal(size=(n, dim))) * 0.01
    samples, biases = rng.normal(size=(T, n, dim)) * 0.1, np.abs(rng.normal(size=(T, n, dim))) * 1e-3
    est = cfg.estimator
    memory = {"inverse-wishart": "cumulative", "inverse-wishart-window": "window",
              "inverse-wishart-forgetting": "forgetting"}[kind]
    iw = InverseWishart(prior_shape=est.prior_shape, prior_scale=prior, p=est.p, floor=est.floor, memory=memory,
                        window=getattr(est, "window", None), forgetting=getattr(est, "forgetting", None),
                        bias_correction=est.bias_correction)
    state = iw.init(n, dim)
    ref = []
    for t in range(T):
        state = iw.step(state, samples[t], biases[t])
        ref.append(iw.estimate(state))
    assert np.array_equal(_native.kernels.iw_run(c, prior, False, samples, biases), np.stack(ref))


@pytest.mark.parametrize("overrides", [{}, {"estimator.ukf.shared_q": False}, {"estimator.ukf.form": "square-root"},
                                       {"estimator.ukf.integrator": "heun", "estimator.ukf.substeps": 3}])
def test_one_prediction_and_one_update_are_the_filters_bit_for_bit(paper, rng, overrides):
    """CDUKF.predict and .update (one agent) against the core's, on a state off the trajectory."""
    from noisesel.sim.scenario import Scenario

    cfg = noisesel.with_overrides(paper, overrides)
    sc = Scenario(cfg)
    ukf = sc.follower.estimator.ukf
    d, robot = _engine_dict(cfg)
    c = _native.EngineConfig(d)
    L, m = ukf.L, ukf.m
    mean = np.concatenate([rng.normal(size=m) * 0.3, rng.normal(size=m)])
    P = np.diag(np.abs(rng.normal(size=L)) * 1e-3) + 1e-5
    cov = np.linalg.cholesky(P) if ukf.form == "square-root" else P
    tau, V = rng.normal(size=m) * 0.05, np.full(L, 1e-6)
    pred = ukf.predict(mean[None], cov[None], tau[None], V[None], sc.h)
    got = _native.kernels.predict(model(sc.follower.ctx.robot), c, mean, cov, tau, V, 0.0)
    assert got is not None
    for a, b in zip((pred.mean[0], pred.cov[0], pred.qdd_hat[0], pred.qdd_var[0]), got[:4]):
        assert np.array_equal(a, b)
    y = pred.mean[0][:ukf.p] + rng.normal(size=ukf.p) * 0.01
    R = np.abs(rng.normal(size=ukf.p)) * 1e-4
    upd = ukf.update(pred.mean, pred.cov, y[None], R[None])
    got = _native.kernels.update(m, c, pred.mean[0], pred.cov[0], y, R)
    for a, b in zip((upd.mean[0], upd.cov[0], upd.innovation[0], upd.correction[0], upd.hph[0]), got):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("integrator, substeps", [("rk4", 1), ("euler", 3), ("heun", 2)])
def test_one_plant_step_is_the_plants_bit_for_bit(paper, rng, integrator, substeps):
    from noisesel.model.plant import Plant

    cfg = noisesel.with_overrides(paper, {"simulation.plant_integrator": integrator,
                                          "simulation.plant_substeps": substeps})
    d, robot = _engine_dict(cfg)
    q, v, tau = rng.normal(size=3) * 0.3, rng.normal(size=3), rng.normal(size=3) * 0.1
    qn, vn = Plant(robot, integrator, substeps).step(q[None], v[None], tau[None], cfg.noise.sensor_period, None)
    got = _native.kernels.plant_step(model(robot), _native.EngineConfig(d), q, v, tau)
    assert np.array_equal(qn[0], got[0]) and np.array_equal(vn[0], got[1])


# ---------------------------------------------------------------- the engine's indexing with n_net != n
def test_the_received_selection_indexes_the_network_not_the_local_agents(paper):
    """Two local agents of a network of four: diag Omega_j as received sums over the local receivers of
    Omega (n, n_net, m); with n != n_net the row stride is n_net."""
    d, robot = _engine_dict(paper, receivers=[1, 2])
    eng = _native.Engine(model(robot), _native.EngineConfig(d))
    n, n_net, m = 2, 4, robot.nv
    omega = np.arange(n * n_net * m, dtype=float).reshape(n, n_net, m) / 100.0
    eng.set("omega", omega.ravel())
    A = d["graph.adjacency"].reshape(-1, n, n_net)[0]
    got = eng.received_selection(0)
    deg = A.sum(axis=0)
    ref = np.where(deg[:, None] > 0, np.einsum("ij,ijk->jk", A, omega) / np.maximum(deg, 1e-300)[:, None], 1.0)
    assert np.allclose(got, ref, rtol=0, atol=1e-15)
    assert got.shape == (n_net, m)
