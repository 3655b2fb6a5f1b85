"""Continuous-discrete unscented Kalman filter (Särkkä 2007), batched over agents.

Shapes: ``n`` agents on the leading axis, state size ``L = 2m``, ``p``
measured channels, ``N = 2L + 1`` sigma points.  ``mean (n, L)``,
``cov (n, L, L)``, sigma points ``(n, N, L)``.

Numerics
--------
With the paper's ``mu = 1e-3`` the unscented weights are huge and of mixed
sign: for ``L = 6`` ``w0 ~ -1e6`` and ``wi ~ 8.3e4``, and the literal matrix
``W^mc`` of eq. (7) has entries ~1e12.  Forming ``chi W^mc F^T`` as printed
sums terms of order 1e12 to get a result of order 1, which leaves no correct
digit in double precision (``tests/test_ukf.py`` shows it).

We use the algebraically identical *mean-centred* form instead.  Since
``(I - W^m 1^T)`` subtracts the weighted mean,

    chi W^mc F^T = sum_i w^c_i (chi_i - m)(F_i - F_bar)^T ,

and for the state the deviations ``chi_i - m = c [0, S, -S]_i`` are formed
directly, so the central deviation is exactly zero and the -1e6 weight never
multiplies anything.  Means are taken about the central point,
``F_bar = F_0 + sum_{i>=1} w^m_i (F_i - F_0)``, which avoids cancelling the
large weights against each other.  ``tests/test_ukf.py`` checks that ``dP/dt``
equals ``A P + P A^T + V`` to 1e-9 relative on a linear model at mu = 1e-3.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import numpy as np

from .errors import DivergenceError, NumericalWarning

__all__ = [
    "UnscentedWeights",
    "unscented_weights",
    "literal_weight_matrix",
    "sigma_deviations",
    "unscented_mean",
    "unscented_cross",
    "safe_cholesky",
    "CDUKF",
    "Prediction",
    "Update",
    "BUTCHER",
    "explicit_rk_step",
]


# ---------------------------------------------------------------- weights
@dataclass(frozen=True)
class UnscentedWeights:
    """Weights of eqs. (5)-(6) and the sigma-point scale ``c``.

    Attributes
    ----------
    L : state dimension
    kappa, mu, varsigma : the paper's (ϰ, μ, ς)
    lam : λ = μ²(L + ϰ) − L
    c : √(L + λ), the sigma-point spread
    wm, wc : arrays of shape ``(2L+1,)``
    """

    L: int
    kappa: float
    mu: float
    varsigma: float
    lam: float
    c: float
    wm: np.ndarray = field(repr=False)
    wc: np.ndarray = field(repr=False)


def unscented_weights(L: int, kappa: float = 0.0, mu: float = 1e-3, varsigma: float = 2.0) -> UnscentedWeights:
    """Eqs. (5)-(6): the mean and covariance weights ``W^m``, ``W^c``.

    ``w0m = λ/(L+λ)``, ``w0c = λ/(L+λ) + 1 − μ² + ς``, ``wpm = wpc = 1/(2(L+λ))``.
    """
    lam = mu**2 * (L + kappa) - L
    if L + lam <= 0:
        raise ValueError(f"L + lambda = {L + lam} must be positive (mu={mu}, kappa={kappa})")
    wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
    wc = wm.copy()
    wm[0] = lam / (L + lam)
    wc[0] = lam / (L + lam) + (1.0 - mu**2 + varsigma)
    return UnscentedWeights(L, kappa, mu, varsigma, lam, float(np.sqrt(L + lam)), wm, wc)


def literal_weight_matrix(w: UnscentedWeights) -> np.ndarray:
    """Eq. (7) evaluated as printed: ``(I − [W^m…]) diag(W^c) (I − [W^m…])^T``.

    Kept only to demonstrate (in tests and docs) why it must not be used
    with small μ: its entries are ~1e12 for L = 6, μ = 1e-3.
    """
    N = 2 * w.L + 1
    A = np.eye(N) - np.tile(w.wm[:, None], (1, N))
    return A @ np.diag(w.wc) @ A.T


# ---------------------------------------------------------------- UT pieces
def sigma_deviations(chol: np.ndarray, c: float, out: np.ndarray | None = None) -> np.ndarray:
    """Sigma-point deviations ``c [0, S, −S]`` (the sigma points minus the mean).

    Parameters
    ----------
    chol : (n, L, L) lower Cholesky factors ``S`` of the covariances
    c : spread √(L + λ)
    out : optional (n, 2L+1, L) buffer

    Returns
    -------
    (n, 2L+1, L): row 0 is exactly zero, rows 1..L are ``c S[:, :, j]``,
    rows L+1..2L their negatives.
    """
    n, L, _ = chol.shape
    if out is None:
        out = np.empty((n, 2 * L + 1, L))
    out[:, 0] = 0.0
    np.multiply(np.swapaxes(chol, 1, 2), c, out=out[:, 1 : L + 1])
    np.negative(out[:, 1 : L + 1], out=out[:, L + 1 :])
    return out


def unscented_mean(Y: np.ndarray, wm: np.ndarray) -> np.ndarray:
    """Weighted mean ``Y W^m`` taken about the central point.

    ``Y_0 + Σ_{i≥1} w_i (Y_i − Y_0)``: equal to ``Σ_i w_i Y_i`` because the
    weights sum to one, but without cancelling ±1e6 weights.

    Parameters
    ----------
    Y : (n, N, k) transformed sigma points
    wm : (N,) mean weights

    Returns
    -------
    (n, k)
    """
    Y0 = Y[:, 0]
    return Y0 + np.einsum("i,nik->nk", wm[1:], Y[:, 1:] - Y0[:, None])


def unscented_cross(dev_a: np.ndarray, dev_b: np.ndarray, wc: np.ndarray) -> np.ndarray:
    """``Σ_i w^c_i a_i b_iᵀ`` for deviation arrays ``a (n, N, ka)``, ``b (n, N, kb)``.

    This is ``chi W^mc Fᵀ`` of eqs. (9)-(10) in mean-centred form.
    Returns ``(n, ka, kb)``.
    """
    return np.matmul(np.swapaxes(dev_a, 1, 2) * wc, dev_b)


def _agent_label(agents: Sequence[int] | None, a: int) -> int:
    return int(agents[a]) if agents is not None else a + 1


def safe_cholesky(P: np.ndarray, *, t: float | None = None, agents: Sequence[int] | None = None,
                  what: str = "covariance") -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factors of a batch of covariances, repairing failures.

    A covariance that is not positive definite is symmetrised and its
    eigenvalues are lifted to a small positive floor.  A
    :class:`NumericalWarning` names the agent and the time.  A non-finite
    covariance raises :class:`DivergenceError`.  No bare ``LinAlgError``
    escapes.

    Parameters
    ----------
    P : (n, L, L)
    t : simulated time, for the message (s)
    agents : agent numbers (1-based) of the batch rows, for the message

    Returns
    -------
    (S, P): the factors, and the covariances actually factorised (``P``
    itself when nothing was repaired).
    """
    try:
        S = np.linalg.cholesky(P)
        if np.isfinite(S.sum()):  # LAPACK passes NaN through silently
            return S, P
    except np.linalg.LinAlgError:
        pass
    P = P.copy()
    S = np.empty_like(P)
    when = f" at t={t:.6g} s" if t is not None else ""
    for a in range(P.shape[0]):
        if not np.all(np.isfinite(P[a])):
            raise DivergenceError(f"agent {_agent_label(agents, a)}: filter {what} is not finite{when}")
        try:
            S[a] = np.linalg.cholesky(P[a])
            continue
        except np.linalg.LinAlgError:
            pass
        Pa = 0.5 * (P[a] + P[a].T)
        w, U = np.linalg.eigh(Pa)
        floor = max(1e-12 * max(abs(w).max(), 1e-300), 1e-300)
        fixed = (U * np.maximum(w, floor)) @ U.T
        fixed = 0.5 * (fixed + fixed.T)
        warnings.warn(
            f"agent {_agent_label(agents, a)}: filter {what} lost positive-definiteness{when} "
            f"(smallest eigenvalue {w[0]:.3g}); repaired by eigenvalue flooring",
            NumericalWarning,
            stacklevel=2,
        )
        P[a] = fixed
        try:
            S[a] = np.linalg.cholesky(fixed)
        except np.linalg.LinAlgError:  # pragma: no cover - floor makes this unreachable
            S[a] = np.linalg.cholesky(fixed + floor * np.eye(fixed.shape[0]))
    return S, P


# ---------------------------------------------------------------- integrators
#: Explicit Runge-Kutta tableaux (a, b) for the moment ODEs.
BUTCHER: dict[str, tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]] = {
    "euler": ((), (1.0,)),
    "heun": (((1.0,),), (0.5, 0.5)),
    "rk4": (((0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6)),
}

Integrator = Literal["euler", "heun", "rk4"]


def explicit_rk_step(deriv: Callable, y: tuple[np.ndarray, ...], dt: float, scheme: str):
    """One explicit Runge-Kutta step of ``dy/dt = deriv(y)`` for a tuple of arrays.

    Parameters
    ----------
    deriv : ``deriv(y_stage) -> (dy_stage, aux)`` with ``dy_stage`` a tuple
        shaped like ``y``; ``aux`` is anything the caller wants back per stage
    y : the state at the start of the step
    dt : step length
    scheme : a key of :data:`BUTCHER`

    Returns
    -------
    y_next : tuple of arrays
    stages : list of ``(b_s, aux_s)``, the quadrature weight and aux of each stage
    """
    a_tab, b_tab = BUTCHER[scheme]
    ks: list[tuple[np.ndarray, ...]] = []
    stages = []
    for s, b in enumerate(b_tab):
        ys = y
        if s > 0:
            ys = tuple(yi + dt * sum(a * k[i] for a, k in zip(a_tab[s - 1], ks) if a) for i, yi in enumerate(y))
        dy, aux = deriv(ys)
        ks.append(dy)
        stages.append((b, aux))
    y_next = tuple(yi + dt * sum(b * k[i] for b, k in zip(b_tab, ks)) for i, yi in enumerate(y))
    return y_next, stages

#: Signature of the acceleration model: ``qdd = f(q, v, tau)`` on ``(..., m)`` arrays.
Dynamics = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Prediction:
    """Result of :meth:`CDUKF.predict`.

    mean (n, L), cov (n, L, L): the prior at the end of the interval.
    qdd_hat (n, m): predicted joint acceleration, the integrator-weighted
    average of the unscented acceleration means over the interval (rad/s²).
    qdd_var (n, m): the same average of the acceleration variances (rad²/s⁴).
    """

    mean: np.ndarray
    cov: np.ndarray
    qdd_hat: np.ndarray
    qdd_var: np.ndarray


@dataclass(frozen=True)
class Update:
    """Result of :meth:`CDUKF.update`.

    mean (n, L), cov (n, L, L): the posterior.
    innovation (n, p): ``Y − Ŷ⁻``, the sample of eq. (14).
    correction (n, L): ``X⁺ − X⁻ = K·innovation``, the sample of eq. (13).
    hph (n, p): ``diag(Py − R)``, the part of the innovation variance due
    to the prior (``H P⁻ Hᵀ`` for a linear measurement).
    dcov (n, L): ``diag(P⁻ − P⁺)``, the expected variance of ``correction``.
    """

    mean: np.ndarray
    cov: np.ndarray
    innovation: np.ndarray
    correction: np.ndarray
    hph: np.ndarray
    dcov: np.ndarray


class CDUKF:
    """The continuous-discrete UKF of section 3.1 for manipulator states.

    The state is ``X = [q; qd]`` (eq. 2); the process model is
    ``dX/dt = [qd; f(q, qd, tau)]`` with additive noise of spectral density
    ``V`` (eq. 3), ``tau`` held over the interval; the measurement is
    ``Y = H X + r`` with ``H`` selecting all of ``X`` (eq. 4) or positions only.

    Parameters
    ----------
    dynamics : batched acceleration model, e.g. ``RobotModel.forward_dynamics``
    m : joints per agent
    kappa, mu, varsigma : unscented parameters (ϰ, μ, ς)
    measure : ``"full"`` (Y = X + r) or ``"position"`` (Y = q + r)
    integrator : ``"euler"``, ``"heun"`` or ``"rk4"``
    substeps : integrator steps per sensor interval
    """

    def __init__(self, dynamics: Dynamics, m: int, *, kappa: float = 0.0, mu: float = 1e-3,
                 varsigma: float = 2.0, measure: Literal["full", "position"] = "full",
                 integrator: Integrator = "rk4", substeps: int = 1) -> None:
        if integrator not in BUTCHER:
            raise ValueError(f"unknown integrator {integrator!r}; choose from {sorted(BUTCHER)}")
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.dynamics = dynamics
        self.m = int(m)
        self.L = 2 * self.m
        self.weights = unscented_weights(self.L, kappa, mu, varsigma)
        self.measure = measure
        self.p = self.L if measure == "full" else self.m
        self.integrator = integrator
        self.substeps = int(substeps)

    # ------------------------------------------------------------ eqs (8)-(9)
    def moment_derivatives(self, mean: np.ndarray, cov: np.ndarray, tau: np.ndarray, V: np.ndarray, *,
                           t: float | None = None, agents: Sequence[int] | None = None):
        """Right-hand sides of eqs. (8)-(9) at one instant.

        Sigma points are formed from the *current* ``(mean, cov)``, as in
        Särkkä's method.

        Parameters
        ----------
        mean (n, L), cov (n, L, L), tau (n, m) (N m), V (n, L) diagonal
        spectral density of the process noise.

        Returns
        -------
        dmean (n, L), dcov (n, L, L), acc_mean (n, m), acc_var (n, m)
        """
        S, _ = safe_cholesky(cov, t=t, agents=agents)
        dev = sigma_deviations(S, self.weights.c)
        chi = mean[:, None, :] + dev
        n, N, L = chi.shape
        m = self.m
        F = np.empty_like(chi)
        F[..., :m] = chi[..., m:]
        tau_b = np.broadcast_to(tau[:, None, :], (n, N, m))
        F[..., m:] = self.dynamics(chi[..., :m], chi[..., m:], tau_b)
        Fbar = unscented_mean(F, self.weights.wm)
        dF = F - Fbar[:, None, :]
        cross = unscented_cross(dev, dF, self.weights.wc)
        dcov = cross + np.swapaxes(cross, 1, 2)
        idx = np.arange(L)
        dcov[:, idx, idx] += V
        acc_dev = dF[..., m:]
        acc_var = np.einsum("i,nik->nk", self.weights.wc, acc_dev * acc_dev)
        return Fbar, dcov, Fbar[:, m:], acc_var

    def predict(self, mean: np.ndarray, cov: np.ndarray, tau: np.ndarray, V: np.ndarray, h: float, *,
                t: float = 0.0, agents: Sequence[int] | None = None) -> Prediction:
        """Integrate eqs. (8)-(9) over ``[t, t + h]`` with ``tau`` held.

        Parameters
        ----------
        mean (n, L), cov (n, L, L): posterior at ``t``
        tau (n, m): torque held over the interval (N m)
        V (n, L): diagonal process-noise spectral density (state²/s)
        h: interval length (s)
        """
        dt = h / self.substeps
        acc_hat = np.zeros((mean.shape[0], self.m))
        acc_var = np.zeros_like(acc_hat)
        for sub in range(self.substeps):
            t0 = t + sub * dt

            def deriv(y):
                dm, dP, am, av = self.moment_derivatives(y[0], y[1], tau, V, t=t0, agents=agents)
                return (dm, dP), (am, av)

            (mean, cov), stages = explicit_rk_step(deriv, (mean, cov), dt, self.integrator)
            cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
            for b, (am, av) in stages:
                acc_hat += (b / self.substeps) * am
                acc_var += (b / self.substeps) * av
        return Prediction(mean, cov, acc_hat, acc_var)

    # ------------------------------------------------------------ update
    def update(self, mean: np.ndarray, cov: np.ndarray, y: np.ndarray, R: np.ndarray, *,
               t: float | None = None, agents: Sequence[int] | None = None) -> Update:
        """The discrete update after eq. (10).

        Parameters
        ----------
        mean (n, L), cov (n, L, L): prior at the measurement time
        y (n, p): measurement
        R (n, p): diagonal measurement-noise covariance
        """
        w = self.weights
        S, cov = safe_cholesky(cov, t=t, agents=agents, what="prior covariance")
        dev = sigma_deviations(S, w.c)
        # Y = H chi with H selecting the first p state components
        dev_y = dev[..., : self.p]
        Ybar = mean[:, : self.p] + unscented_mean(dev_y, w.wm)
        dY = dev_y - (Ybar - mean[:, : self.p])[:, None, :]
        Py = unscented_cross(dY, dY, w.wc)                      # eq. (10) without R
        hph = np.diagonal(Py, axis1=1, axis2=2).copy()
        idx = np.arange(self.p)
        Py[:, idx, idx] += R
        Pxy = unscented_cross(dev, dY, w.wc)
        # K = Pxy Py^-1, Py symmetric: solve Py K^T = Pxy^T
        try:
            K = np.swapaxes(np.linalg.solve(Py, np.swapaxes(Pxy, 1, 2)), 1, 2)
        except np.linalg.LinAlgError:
            bad = [_agent_label(agents, a) for a in range(Py.shape[0]) if not np.all(np.isfinite(Py[a]))
                   or np.linalg.matrix_rank(Py[a]) < self.p]
            raise DivergenceError(f"agent(s) {bad}: innovation covariance is singular"
                                  + (f" at t={t:.6g} s" if t is not None else "")) from None
        innovation = y - Ybar
        correction = np.einsum("nlp,np->nl", K, innovation)
        post_mean = mean + correction
        post_cov = cov - K @ Py @ np.swapaxes(K, 1, 2)
        post_cov = 0.5 * (post_cov + np.swapaxes(post_cov, 1, 2))
        dcov = np.diagonal(cov, axis1=1, axis2=2) - np.diagonal(post_cov, axis1=1, axis2=2)
        return Update(post_mean, post_cov, innovation, correction, hph, dcov)
