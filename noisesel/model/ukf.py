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

import inspect
import warnings
from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import numpy as np

from noisesel.arrays import f64, f64_shaped
from noisesel.errors import DivergenceError, NumericalWarning
from noisesel.model import kernels
from noisesel.model.integrators import Integrator, rk_step, tableau

__all__ = [
    "UnscentedWeights",
    "unscented_weights",
    "literal_weight_matrix",
    "safe_cholesky",
    "CDUKF",
    "Prediction",
    "Update",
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
    P = np.ascontiguousarray(P, dtype=float)
    S = np.zeros_like(P)
    if all(np.isfinite(P[a]).all() and kernels.cholesky(P[a], S[a]) for a in range(P.shape[0])):
        return S, P
    P = P.copy()
    when = f" at t={t:.6g} s" if t is not None else ""
    for a in range(P.shape[0]):
        if not np.all(np.isfinite(P[a])):
            raise DivergenceError(f"agent {_agent_label(agents, a)}: filter {what} is not finite{when}")
        if kernels.cholesky(P[a], S[a]):   # the same factorisation as the hot path's
            continue
        Pa = 0.5 * (P[a] + P[a].T)
        w, U = np.linalg.eigh(Pa)
        floor = max(1e-12 * max(abs(w).max(), 1e-300), 1e-300)
        fixed = (U * np.maximum(w, floor)) @ U.T
        fixed = 0.5 * (fixed + fixed.T)
        agent = _agent_label(agents, a)
        warnings.warn(NumericalWarning(
            f"agent {agent}: filter {what} lost positive-definiteness{when} "
            f"(smallest eigenvalue {w[0]:.3g}); repaired by eigenvalue flooring",
            agent=agent, event=f"filter {what} lost positive definiteness (repaired)", t=t), stacklevel=2)
        P[a] = fixed
        if not kernels.cholesky(P[a], S[a]):  # pragma: no cover - the floor makes this unreachable
            P[a] += floor * np.eye(fixed.shape[0])
            kernels.cholesky(P[a], S[a])
    return S, P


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


def _linear_flow(mean: np.ndarray, S: np.ndarray, V: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The square-root form's exact step of ``dq/dt = q̇`` and the process noise over ``tau`` (new arrays;
    :func:`noisesel.model.kernels.linear_flow`)."""
    mean_out, S_out = np.empty_like(mean), np.empty_like(S)
    kernels.linear_flow(mean, S, V, tau, mean_out, S_out)
    return mean_out, S_out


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
    form : ``"covariance"`` (P is propagated, eq. 9) or ``"square-root"`` (its lower factor S, P = S Sᵀ:
        the linear part ``dq/dt = q̇`` with the process noise is stepped exactly by an orthogonal
        triangularisation for half an interval on each side of the acceleration's part, which is
        integrated as Särkkä's ``dS/dt = S Φ(S⁻¹ Ṗ S⁻ᵀ)``; the update is an orthogonal array step.
        P = S Sᵀ cannot become indefinite, so nothing is repaired; the step is second order whatever
        the integrator; docs/theory.md).  In this form every ``cov`` argument and
        result is the factor S.
    robot : optional :class:`~noisesel.model.robot.RobotModel` of ``dynamics``; with it, the sigma points that
        share the mean's q (the central one and those along the velocity columns of the lower-triangular
        factor) get their accelerations as ``M⁻¹(q) (τ − C v − g)`` with one ``computeMinverse`` per
        agent and an RNEA each, instead of an ABA each: the same accelerations in exact arithmetic, at
        about half the cost for those points (``docs/theory.md``)
    """

    def __init__(self, dynamics: Dynamics, m: int, *, kappa: float = 0.0, mu: float = 1e-3,
                 varsigma: float = 2.0, measure: Literal["full", "position"] = "full",
                 integrator: Integrator = "rk4", substeps: int = 1, robot=None,
                 form: Literal["covariance", "square-root"] = "covariance") -> None:
        if form not in ("covariance", "square-root"):
            raise ValueError(f"unknown filter form {form!r}")
        self.form = form
        self.tableau = tableau(integrator)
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
        self._ws: dict[int, dict] = {}
        self.robot = robot
        L = self.L
        #: sigma-point rows whose q is the mean's: 0, and +-S_j for the velocity columns j >= m
        self.shared_rows = np.array([0] + [1 + j for j in range(self.m, L)] + [1 + L + j for j in range(self.m, L)])
        self.other_rows = np.array([1 + j for j in range(self.m)] + [1 + L + j for j in range(self.m)])
        try:
            self._fd_out = "out" in inspect.signature(dynamics).parameters
        except (TypeError, ValueError):
            self._fd_out = False

    # ------------------------------------------------------------ workspaces
    def _buffers(self, n: int) -> dict:
        """Per-batch-size scratch arrays, allocated once (no allocation in the hot loop)."""
        ws = self._ws.get(n)
        if ws is None:
            N, L, m = 2 * self.L + 1, self.L, self.m
            ws = {"S": np.empty((n, L, L)), "Q": np.empty((n, N, m)), "V": np.empty((n, N, m)),
                  "T": np.empty((n, N, m)), "A": np.empty((n, N, m))}
            ws["flat"] = tuple(ws[k].reshape(n * N, m) for k in ("Q", "V", "T", "A"))
            self._ws[n] = ws
        return ws

    def _accelerations(self, ws: dict) -> np.ndarray:
        if self.robot is not None:
            return self._shared_q_accelerations(ws)
        Qf, Vf, Tf, Af = ws["flat"]
        if self._fd_out:
            self.dynamics(Qf, Vf, Tf, out=Af)
        else:
            Af[...] = self.dynamics(Qf, Vf, Tf)
        return ws["A"]

    def _shared_q_accelerations(self, ws: dict) -> np.ndarray:
        """ABA for the points with their own q; ``M⁻¹(q)(τ − nle)`` for those sharing the mean's q."""
        Q, V, T, A = ws["Q"], ws["V"], ws["T"], ws["A"]
        n, m = Q.shape[0], self.m
        sh, ot = self.shared_rows, self.other_rows
        Minv = self.robot.inverse_mass_matrix(np.ascontiguousarray(Q[:, 0, :]))
        nle = self.robot.bias_forces(np.ascontiguousarray(Q[:, sh, :]).reshape(-1, m),
                                     np.ascontiguousarray(V[:, sh, :]).reshape(-1, m)).reshape(n, len(sh), m)
        out = np.empty((n, len(sh), m))
        kernels.minv_accelerations(Minv, np.ascontiguousarray(T[:, 0, :]), nle, out)
        A[:, sh, :] = out
        fd = self.robot.forward_dynamics(np.ascontiguousarray(Q[:, ot, :]).reshape(-1, m),
                                         np.ascontiguousarray(V[:, ot, :]).reshape(-1, m),
                                         np.ascontiguousarray(T[:, ot, :]).reshape(-1, m))
        A[:, ot, :] = fd.reshape(n, len(ot), m)
        return A

    # ------------------------------------------------------------ eqs (8)-(9)
    def moment_derivatives(self, mean: np.ndarray, cov: np.ndarray, tau: np.ndarray, V: np.ndarray, *,
                           t: float | None = None, agents: Sequence[int] | None = None):
        """Right-hand sides of eqs. (8)-(9) at one instant.

        Sigma points are formed from the *current* ``(mean, cov)``, as in
        Särkkä's method.  The linear block ``dq/dt = q̇`` is transformed in
        closed form, the acceleration block through the sigma points
        (:func:`noisesel.model.kernels.accel_moments`).

        Parameters
        ----------
        mean (n, L), cov (n, L, L), tau (n, m) (N m), V (n, L) diagonal
        spectral density of the process noise.

        Returns
        -------
        dmean (n, L), dcov (n, L, L), acc_mean (n, m), acc_var (n, m).  In the square-root form
        ``cov`` is the factor S and ``dcov`` its rate ``S Φ(S⁻¹ Ṗ S⁻ᵀ)`` for the whole Ṗ.
        """
        ws = self._buffers(mean.shape[0])
        ws["T"][...] = tau[:, None, :]
        return self._derivatives(f64(mean), f64(cov), f64_shaped(V, mean.shape), ws, t, agents, full=True)

    def initial(self, var: np.ndarray) -> np.ndarray:
        """The filter's ``cov`` for a diagonal covariance ``var (n, L)``: P, or its factor √P."""
        n, L = var.shape
        out = np.zeros((n, L, L))
        out[:, np.arange(L), np.arange(L)] = np.sqrt(var) if self.form == "square-root" else var
        return out

    def covariance(self, cov: np.ndarray) -> np.ndarray:
        """P from the filter's ``cov`` (itself, or S Sᵀ in the square-root form)."""
        if self.form != "square-root":
            return cov
        P = np.empty_like(cov)
        kernels.factor_product(f64(cov), P)
        return P

    def _derivatives(self, mean, cov, V, ws, t, agents, full=False):
        n, L, m = mean.shape[0], self.L, self.m
        w = self.weights
        if self.form == "square-root":
            return self._sqrt_derivatives(mean, cov, V, ws, t, agents, full)
        if kernels.sigma_inputs(mean, cov, w.c, ws["S"], ws["Q"], ws["V"]) >= 0:
            _, cov = safe_cholesky(cov, t=t, agents=agents)
            kernels.sigma_inputs(mean, cov, w.c, ws["S"], ws["Q"], ws["V"])
        A = self._accelerations(ws)
        dm, dP = np.empty((n, L)), np.empty((n, L, L))
        am, av = np.empty((n, m)), np.empty((n, m))
        kernels.accel_moments(mean, cov, ws["S"], A, w.c, w.wm[1], w.wc[0], V, dm, dP, am, av)
        return dm, dP, am, av

    def _sqrt_derivatives(self, mean, S, V, ws, t, agents, full):
        """The square-root form's rates: the same sigma points (from S itself), the same mean-centred
        Ṗ of eq. (9), then ``dS = S Φ(S⁻¹ Ṗ S⁻ᵀ)`` (:func:`noisesel.model.kernels.sqrt_rate`).  With ``full``
        false, only the acceleration's part (no ``dq/dt = q̇`` terms; the caller's V is zero): the part
        :meth:`predict` integrates between the exact steps of :func:`noisesel.model.kernels.linear_flow`."""
        n, L, m = mean.shape[0], self.L, self.m
        w = self.weights
        bad = kernels.sigma_points(mean, S, w.c, ws["Q"], ws["V"])
        if bad >= 0:
            when = f" at t={t:.6g} s" if t is not None else ""
            raise DivergenceError(f"agent {_agent_label(agents, bad)}: filter covariance is not finite{when}")
        P = S  # the kinematic terms read P; the acceleration's part alone does not
        if full:
            P = np.empty((n, L, L))
            kernels.factor_product(S, P)
        A = self._accelerations(ws)
        dm, dP, dS = np.empty((n, L)), np.empty((n, L, L)), np.empty((n, L, L))
        am, av = np.empty((n, m)), np.empty((n, m))
        kernels.accel_moments(mean, P, S, A, w.c, w.wm[1], w.wc[0], V, dm, dP, am, av, full)
        kernels.sqrt_rate(S, dP, dS)
        return dm, dS, am, av

    def predict(self, mean: np.ndarray, cov: np.ndarray, tau: np.ndarray, V: np.ndarray, h: float, *,
                t: float = 0.0, agents: Sequence[int] | None = None) -> Prediction:
        """Integrate eqs. (8)-(9) over ``[t, t + h]`` with ``tau`` held.

        Each stage of the explicit Runge-Kutta scheme re-forms the sigma
        points from its own ``(mean, cov)``.

        Parameters
        ----------
        mean (n, L), cov (n, L, L): posterior at ``t``
        tau (n, m): torque held over the interval (N m)
        V (n, L): diagonal process-noise spectral density (state²/s)
        h: interval length (s)
        """
        mean, cov = f64(mean), f64(cov)
        n = mean.shape[0]
        ws = self._buffers(n)
        ws["T"][...] = tau[:, None, :]
        V = f64_shaped(V, mean.shape)
        tab = self.tableau
        dt = h / self.substeps
        acc_hat = np.zeros((n, self.m))
        acc_var = np.zeros((n, self.m))
        t0 = t

        def deriv(y, s):
            dm, dP, am, av = self._derivatives(y[0], y[1], V, ws, t0, agents)
            wgt = tab.b[s] / self.substeps
            acc_hat[...] += wgt * am
            acc_var[...] += wgt * av
            return dm, dP

        split = self.form == "square-root"
        if split:
            # Strang splitting: the linear part (dq/dt = q̇ and the process noise) is taken exactly for
            # half an interval before and after the acceleration's sigma-point rate (docs/theory.md)
            Vlin, V = V, np.zeros_like(V)
        for sub in range(self.substeps):
            t0 = t + sub * dt
            if split:
                mean, cov = _linear_flow(mean, cov, Vlin, 0.5 * dt)
            mean, cov = rk_step(deriv, (mean, cov), dt, tab)
            if split:
                mean, cov = _linear_flow(mean, cov, Vlin, 0.5 * dt)
        return Prediction(mean, cov, acc_hat, acc_var)

    # ------------------------------------------------------------ update
    def update(self, mean: np.ndarray, cov: np.ndarray, y: np.ndarray, R: np.ndarray, *,
               t: float | None = None, agents: Sequence[int] | None = None) -> Update:
        """The discrete update after eq. (10) (:func:`noisesel.model.kernels.linear_update`).

        The measurement (4) is linear, so the sigma-point sums of (10) are
        exactly ``Py = H P⁻ Hᵀ + R`` and ``Pxy = P⁻ Hᵀ``; they are evaluated
        in that closed form.  ``tests/test_ukf.py`` checks it against the
        sigma-point form and against the exact Kalman filter.

        Parameters
        ----------
        mean (n, L), cov (n, L, L): prior at the measurement time
        y (n, p): measurement
        R (n, p): diagonal measurement-noise covariance
        """
        mean, cov = f64(mean), f64(cov)
        n, L, p = mean.shape[0], self.L, self.p
        out = (np.empty((n, L)), np.empty((n, L, L)), np.empty((n, p)), np.empty((n, L)), np.empty((n, p)),
               np.empty((n, L)))
        if not np.isfinite(cov.sum()):
            safe_cholesky(cov, t=t, agents=agents, what="prior covariance")  # raises, naming the agent
        step = kernels.sqrt_update if self.form == "square-root" else kernels.linear_update
        bad = step(mean, cov, f64(y), f64_shaped(R, (n, p)), *out)
        if bad >= 0:
            raise DivergenceError(f"agent {_agent_label(agents, bad)}: innovation covariance is singular"
                                  + (f" at t={t:.6g} s" if t is not None else ""))
        return Update(*out)
