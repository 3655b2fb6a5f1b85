"""Compiled numerical kernels of the hot path (numba), batched over agents.

Everything here is a pure function of numpy arrays that writes into
caller-provided output buffers.  Pinocchio's batched ABA and RNEA run between
the kernels; nothing else in a simulation step loops in Python over agents or
sigma points.

Shapes: ``n`` agents, ``m`` joints, ``L = 2m`` states, ``N = 2L + 1`` sigma points.

Why a closed form for part of the unscented transform
------------------------------------------------------
The process model is ``f(q, q̇) = [q̇; a(q, q̇, τ)]``.  Its first block is
linear, and the unscented transform of a linear map is exact: the sigma
points give ``E[q̇] = m_q̇`` and ``Cov(X, q̇) = P[:, m:]`` exactly.  Only the
acceleration block ``a`` needs the sigma points.  With symmetric sigma points
``m ± c S_j`` and ``w_i = 1/(2c²)`` for ``i ≥ 1``, the mean-centred sums of
eqs. (8)-(9) become

    ā      = a_0 + w Σ_j (a_+j + a_−j − 2 a_0)
    Cov(X, a) = (1 / 2c) Σ_j S_j (a_+j − a_−j)ᵀ,

where the -1e6 weight of the central point never multiplies anything
(``docs/theory.md``).  The same holds for the linear measurement (4): the
sums of (10) are exactly ``H P Hᵀ`` and ``P Hᵀ``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cholesky", "spd_solve", "minv_accelerations", "sigma_inputs", "sigma_points", "factor_product",
           "sqrt_rate", "linear_flow", "sqrt_update", "accel_moments", "linear_update", "ntsm_law"]

_OPTS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


@njit(**_OPTS)
def cholesky(P, S):
    """Lower Cholesky factor ``S`` of the symmetric ``P`` (L, L), column by column (Cholesky–Crout).

    Written out, rather than LAPACK's, so that the compiled core
    (``noisesel/native/engine.hpp``) can run the very same operations in the
    same order: every ``S[i, j]`` is ``P[i, j] - S[i, 0] S[j, 0] - … - S[i, j-1] S[j, j-1]``,
    then its square root (``i == j``) or that over ``S[j, j]``.  The entries
    below a diagonal do not depend on each other, so a column's sums can
    overlap in the pipeline.  Returns False when ``P`` is not positive
    definite (a pivot ``<= 0`` or not finite); ``S`` is then incomplete.
    """
    L = P.shape[0]
    for j in range(L):
        s = P[j, j]
        for k in range(j):
            s -= S[j, k] * S[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        S[j, j] = d
        for i in range(j + 1, L):
            x = P[i, j]
            for k in range(j):
                x -= S[i, k] * S[j, k]
            S[i, j] = x / d
        for i in range(j):
            S[i, j] = 0.0
    return True


@njit(**_OPTS)
def spd_solve(A, B, G, X):
    """``X = A⁻¹ B`` for a symmetric positive-definite ``A`` (p, p) and ``B`` (p, L), via :func:`cholesky`.

    ``G`` (p, p) is scratch for the factor.  Returns False when ``A`` is not
    positive definite.
    """
    if not cholesky(A, G):
        return False
    p, L = B.shape
    for col in range(L):
        for i in range(p):                      # G y = b
            s = B[i, col]
            for k in range(i):
                s -= G[i, k] * X[k, col]
            X[i, col] = s / G[i, i]
        for i in range(p - 1, -1, -1):          # Gᵀ x = y
            s = X[i, col]
            for k in range(i + 1, p):
                s -= G[k, i] * X[k, col]
            X[i, col] = s / G[i, i]
    return True


@njit(**_OPTS)
def sigma_inputs(mean, cov, c, S, Q, V):
    """Cholesky factors and the sigma points' positions and velocities.

    Parameters
    ----------
    mean : (n, L); cov : (n, L, L); c : spread √(L + λ)

    Outputs (written)
    -----------------
    S : (n, L, L) lower Cholesky factors of ``cov``
    Q, V : (n, N, m) positions and velocities of ``mean + c [0, S, −S]``

    Returns
    -------
    -1 if every factorisation succeeded and is finite, else the index of the
    first agent that failed (the caller repairs it and calls again).
    """
    n, L = mean.shape
    m = L // 2
    for a in range(n):
        P = cov[a]
        ok = True
        for i in range(L):
            for j in range(L):
                if not np.isfinite(P[i, j]):
                    ok = False
        if not ok:
            return a
        if not cholesky(P, S[a]):
            return a
        _points(mean[a], S[a], c, Q[a], V[a])
    return -1


@njit(**_OPTS)
def _points(mean, S, c, Q, V):
    """One agent's sigma points ``mean + c [0, S, −S]``: positions Q and velocities V, (N, m)."""
    L = mean.shape[0]
    m = L // 2
    for k in range(m):
        Q[0, k] = mean[k]
        V[0, k] = mean[m + k]
    for j in range(L):
        for k in range(m):
            dq = c * S[k, j]
            dv = c * S[m + k, j]
            Q[1 + j, k] = mean[k] + dq
            Q[1 + L + j, k] = mean[k] - dq
            V[1 + j, k] = mean[m + k] + dv
            V[1 + L + j, k] = mean[m + k] - dv


@njit(**_OPTS)
def sigma_points(mean, S, c, Q, V):
    """The sigma points of the square-root form, from its factors ``S (n, L, L)`` (nothing to factorise).

    Returns -1, or the first agent whose factor is not finite.
    """
    n, L = mean.shape
    for a in range(n):
        for i in range(L):
            for j in range(L):
                if not np.isfinite(S[a, i, j]):
                    return a
        _points(mean[a], S[a], c, Q[a], V[a])
    return -1


@njit(**_OPTS)
def factor_product(S, P):
    """``P = S Sᵀ`` for lower-triangular ``S (n, L, L)``, summed in index order (as core.cpp)."""
    n, L, _ = S.shape
    for a in range(n):
        for i in range(L):
            for j in range(i + 1):
                s = 0.0
                for k in range(j + 1):
                    s += S[a, i, k] * S[a, j, k]
                P[a, i, j] = s
                P[a, j, i] = s


@njit(**_OPTS)
def sqrt_rate(S, dP, dS):
    """Särkkä's square-root rate ``dS/dt = S Φ(S⁻¹ Ṗ S⁻ᵀ)`` (Φ: lower triangle, diagonal halved).

    S (n, L, L) lower-triangular factors, dP (n, L, L) the symmetric mean-centred ``Ṗ`` of eq. (9)
    (``accel_moments``), dS (n, L, L) written.  ``Ṗ = S Ṁ Sᵀ + S Ṁᵀ Sᵀ`` with ``Ṁ = Φ(…)`` lower
    triangular keeps S lower triangular.
    """
    n, L, _ = S.shape
    Y = np.empty((L, L))
    M = np.empty((L, L))
    for a in range(n):
        # Y = S⁻¹ Ṗ (forward substitution, column by column)
        for col in range(L):
            for i in range(L):
                s = dP[a, i, col]
                for k in range(i):
                    s -= S[a, i, k] * Y[k, col]
                Y[i, col] = s / S[a, i, i]
        # M = S⁻¹ Yᵀ = S⁻¹ Ṗ S⁻ᵀ (Ṗ symmetric)
        for col in range(L):
            for i in range(L):
                s = Y[col, i]
                for k in range(i):
                    s -= S[a, i, k] * M[k, col]
                M[i, col] = s / S[a, i, i]
        # dS = S Φ(M): only M's lower triangle, its diagonal halved
        for i in range(L):
            for j in range(i + 1):
                s = 0.0
                for k in range(j, i + 1):
                    phi = 0.5 * M[k, j] if k == j else M[k, j]
                    s += S[a, i, k] * phi
                dS[a, i, j] = s
            for j in range(i + 1, L):
                dS[a, i, j] = 0.0


@njit(**_OPTS)
def _tria(G, v):
    """Bring ``G (r, c)``, ``c ≥ r``, to lower-triangular form ``[T, 0]`` in place, by Householder
    reflections applied from the right (row i: one reflection of columns i..c−1 zeroes ``G[i, i+1:]``),
    with a positive diagonal (a column's sign is flipped where needed).  ``T Tᵀ = G Gᵀ`` throughout:
    the product is built from sums of squares only, so it cannot lose positive semi-definiteness.
    ``v (c,)`` is scratch.
    """
    r, c = G.shape
    for i in range(r):
        nrm = 0.0
        for j in range(i, c):
            nrm += G[i, j] * G[i, j]
        nrm = np.sqrt(nrm)
        if nrm == 0.0:
            continue
        alpha = -nrm if G[i, i] > 0.0 else nrm
        for j in range(i, c):
            v[j] = G[i, j]
        v[i] -= alpha
        vv = 0.0
        for j in range(i, c):
            vv += v[j] * v[j]
        if vv == 0.0:
            continue
        for k in range(i, r):
            s = 0.0
            for j in range(i, c):
                s += G[k, j] * v[j]
            f = 2.0 * s / vv
            for j in range(i, c):
                G[k, j] -= f * v[j]
        for j in range(i + 1, c):  # zero by construction; drop the rounding residue
            G[i, j] = 0.0
    for i in range(r):
        if G[i, i] < 0.0:
            for k in range(i, r):
                G[k, i] = -G[k, i]


@njit(**_OPTS)
def linear_flow(mean, S, Vd, tau, mean_out, S_out):
    """The exact flow over ``tau`` of the filter's linear part, ``dq/dt = q̇`` with the process noise
    ``V = diag(V_q, V_q̇)``, in the square-root form: ``X ← Φ X`` and ``P ← Φ P Φᵀ + Q(τ)`` with
    ``Φ = [[I, τI], [0, I]]`` and, per joint, ``Q = [[V_q τ + V_q̇ τ³/3, V_q̇ τ²/2], [V_q̇ τ²/2, V_q̇ τ]]``.

    The compound ``[Φ S, G]`` (L × 2L), with ``G Gᵀ = Q`` in closed form (``G = [[√(V_q τ + V_q̇ τ³/12),
    τ/2 √(V_q̇ τ)], [0, √(V_q̇ τ)]]`` per joint, no subtraction), is triangularised by :func:`_tria`.
    S (n, L, L) lower triangular, Vd (n, L) ≥ 0; ``mean_out``, ``S_out`` are written (they may alias).
    """
    n, L, _ = S.shape
    m = L // 2
    c = 2 * L
    G = np.empty((L, c))
    v = np.empty(c)
    for a in range(n):
        G[:, :] = 0.0
        for i in range(L):
            for j in range(i + 1):
                G[i, j] = S[a, i, j]
        for k in range(m):
            for j in range(L):
                G[k, j] = G[k, j] + tau * G[m + k, j]
            vq, vv = Vd[a, k], Vd[a, m + k]
            sv = np.sqrt(vv * tau)
            G[k, L + k] = np.sqrt(vq * tau + vv * tau * tau * tau / 12.0)
            G[k, L + m + k] = 0.5 * tau * sv
            G[m + k, L + m + k] = sv
        _tria(G, v)
        for k in range(m):
            mean_out[a, k] = mean[a, k] + tau * mean[a, m + k]
            mean_out[a, m + k] = mean[a, m + k]
        for i in range(L):
            for j in range(L):
                S_out[a, i, j] = G[i, j] if j <= i else 0.0


@njit(**_OPTS)
def sqrt_update(mean, S, y, R, post_mean, post_S, innovation, correction, hph, dcov):
    """The update of the square-root form for ``Y = H X + r`` (``H`` = the first p states), by one
    orthogonal "array" step: the pre-array ``[[√R, H S], [0, S]]`` is brought to lower-triangular
    form ``[[S_y, 0], [K̄, S⁺]]`` by Householder reflections applied from the right.  Then
    ``S_y S_yᵀ = H P Hᵀ + R``, ``K̄ = P Hᵀ S_y⁻ᵀ``, ``S⁺ S⁺ᵀ = P⁺`` and ``X⁺ = X⁻ + K̄ S_y⁻¹ ν``: no
    covariance is formed and nothing is subtracted, so P⁺ = S⁺ S⁺ᵀ cannot become indefinite.

    The outputs are those of :func:`linear_update`, with ``post_S`` in place of ``post_cov``
    (diagonal positive).  Returns -1, or the first agent whose ``S_y`` is singular.
    """
    n, L = mean.shape
    p = y.shape[1]
    r = p + L
    G = np.empty((r, r))
    v = np.empty(r)
    z = np.empty(p)
    for a in range(n):
        G[:, :] = 0.0
        for i in range(p):
            G[i, i] = np.sqrt(R[a, i])
            s = 0.0
            for j in range(L):
                G[i, p + j] = S[a, i, j]
                s += S[a, i, j] * S[a, i, j]
            hph[a, i] = s
        for i in range(L):
            for j in range(i + 1):
                G[p + i, p + j] = S[a, i, j]
        _tria(G, v)
        for i in range(p):
            if not G[i, i] > 0.0:
                return a
        for i in range(p):
            innovation[a, i] = y[a, i] - mean[a, i]
        for i in range(p):  # S_y z = ν
            s = innovation[a, i]
            for k in range(i):
                s -= G[i, k] * z[k]
            z[i] = s / G[i, i]
        for l in range(L):
            s = 0.0
            d = 0.0
            for k in range(p):
                s += G[p + l, k] * z[k]
                d += G[p + l, k] * G[p + l, k]
            correction[a, l] = s
            post_mean[a, l] = mean[a, l] + s
            dcov[a, l] = d
            for j in range(L):
                post_S[a, l, j] = G[p + l, p + j] if j <= l else 0.0
    return -1


@njit(**_OPTS)
def minv_accelerations(Minv, tau, nle, out):
    """``out[a, r] = M⁻¹_a (τ_a − nle[a, r])``: accelerations of sigma points that share agent a's mean q.

    Minv : (n, m, m) the symmetric inverse mass matrix at each agent's mean q
    tau : (n, m); nle : (n, R, m) C(q, v) v + g(q) at the R points; out : (n, R, m), written.
    The sums run in index order, as in ``noisesel/native/engine.hpp``.
    """
    n, R, m = nle.shape
    for a in range(n):
        for r in range(R):
            for k in range(m):
                s = 0.0
                for j in range(m):
                    s += Minv[a, k, j] * (tau[a, j] - nle[a, r, j])
                out[a, r, k] = s


@njit(**_OPTS)
def accel_moments(mean, cov, S, A, c, w, wc0, Vdiag, dm, dP, acc_mean, acc_var, kinematics=True):
    """Right-hand sides of eqs. (8)-(9) from the sigma points' accelerations.

    Parameters
    ----------
    mean : (n, L); cov : (n, L, L); S : (n, L, L) its Cholesky factors
    A : (n, N, m) accelerations of the sigma points (row 0 central, then +S_j, then −S_j)
    c : spread; w : weight of a non-central point, 1/(2c²); wc0 : central covariance weight
    Vdiag : (n, L) diagonal process-noise density
    kinematics : include the linear part ``dq/dt = q̇`` (False: only the acceleration's terms, for the
        square-root form, whose :func:`linear_flow` takes the linear part exactly)

    Outputs (written)
    -----------------
    dm : (n, L) dX̄/dt;  dP : (n, L, L) dP/dt
    acc_mean, acc_var : (n, m) unscented mean and variance of the acceleration
    """
    n, L = mean.shape
    m = L // 2
    inv2c = 0.5 / c
    cross = np.empty((L, L))
    for a in range(n):
        for k in range(m):
            a0 = A[a, 0, k]
            s = 0.0
            for j in range(L):
                s += (A[a, 1 + j, k] - a0) + (A[a, 1 + L + j, k] - a0)
            abar = a0 + w * s
            acc_mean[a, k] = abar
            d0 = a0 - abar
            v = wc0 * d0 * d0
            for j in range(L):
                dp = A[a, 1 + j, k] - abar
                dn = A[a, 1 + L + j, k] - abar
                v += w * (dp * dp + dn * dn)
            acc_var[a, k] = v if v > 0.0 else 0.0
            dm[a, k] = mean[a, m + k] if kinematics else 0.0
            dm[a, m + k] = abar
        for l in range(L):
            for k in range(m):
                cross[l, k] = cov[a, l, m + k] if kinematics else 0.0
                s = 0.0
                for j in range(l + 1):  # S is lower triangular: the terms j > l are exact zeros
                    s += S[a, l, j] * (A[a, 1 + j, k] - A[a, 1 + L + j, k])
                cross[l, m + k] = inv2c * s
        for i in range(L):
            for j in range(L):
                dP[a, i, j] = cross[i, j] + cross[j, i]
            dP[a, i, i] += Vdiag[a, i]


@njit(**_OPTS)
def linear_update(mean, cov, y, R, post_mean, post_cov, innovation, correction, hph, dcov):
    """The discrete update after eq. (10) for ``Y = H X + r``, ``H`` = the first ``p`` states.

    Parameters
    ----------
    mean (n, L), cov (n, L, L): prior; y (n, p): measurement; R (n, p): diagonal noise

    Outputs (written)
    -----------------
    post_mean (n, L), post_cov (n, L, L): posterior
    innovation (n, p): ``Y − Ŷ⁻`` (eq. 14);  correction (n, L): ``K ν`` (eq. 13)
    hph (n, p): ``diag(H P⁻ Hᵀ)``;  dcov (n, L): ``diag(P⁻ − P⁺)``

    Returns
    -------
    -1, or the index of the first agent whose innovation covariance is singular.
    """
    n, L = mean.shape
    p = y.shape[1]
    G = np.empty((p, p))
    Kt = np.empty((p, L))
    for a in range(n):
        Py = cov[a, :p, :p].copy()
        for i in range(p):
            Py[i, i] += R[a, i]
            hph[a, i] = cov[a, i, i]
        Pxy = cov[a, :, :p]
        if not spd_solve(Py, np.ascontiguousarray(Pxy.T), G, Kt):  # Py Kᵀ = Pxyᵀ
            return a
        for i in range(p):
            innovation[a, i] = y[a, i] - mean[a, i]
        for l in range(L):
            s = 0.0
            for i in range(p):
                s += Kt[i, l] * innovation[a, i]
            correction[a, l] = s
            post_mean[a, l] = mean[a, l] + s
        # P+ = P- - K Py Kᵀ = P- - K Pxyᵀ  (since K Py = Pxy)
        for i in range(L):
            for j in range(i, L):
                s = 0.0
                for k in range(p):
                    s += Kt[k, i] * Pxy[j, k]
                s2 = 0.0
                for k in range(p):
                    s2 += Kt[k, j] * Pxy[i, k]
                v = cov[a, i, j] - 0.5 * (s + s2)
                post_cov[a, i, j] = v
                post_cov[a, j, i] = v
        for l in range(L):
            dcov[a, l] = cov[a, l, l] - post_cov[a, l, l]
    return -1


@njit(**_OPTS)
def _spow(x, e):
    if x > 0.0:
        return x**e
    if x < 0.0:
        return -((-x) ** e)
    return 0.0


@njit(**_OPTS)
def ntsm_law(q, qd, qdd_var, nbr_q, nbr_qd, nbr_qdd, W, adjacency, b, q0, qd0, qdd0, alpha, beta, kappa,
             bae_mode, bae_scale, phi, fallback_all, ff_gain, match_gain, acc, e_out, ed_out, s_out, bae_out):
    """Eqs. (18)-(20) and the braces of (21), divided by D (erratum E4), for r receivers.

    Parameters
    ----------
    q, qd, qdd_var : (r, m) own signals and own predicted acceleration variance
    nbr_q, nbr_qd, nbr_qdd : (n, m) every sender's message
    W : (r, n, m) ``a_ij Ω_ij``; adjacency : (r, n); b : (r,)
    q0, qd0, qdd0 : (m,) leader; alpha, beta, kappa : (r,)
    bae_mode : 0 zero, 1 std, 2 variance; bae_scale; phi : boundary layer (0 = sgn)
    fallback_all : on a joint with D = 0, use the unweighted neighbours (else coast)
    ff_gain : 1 to feed the neighbours' estimated accelerations forward (eq. 21), 0 to drop them
    match_gain : keep the switching amplitude at its value with every neighbour, (B^ae_all + κ)/D_all, where
        D_all = Σ_j a_ij + b_i and B^ae_all is B^ae with Ω = I (the κ/D-matched control); the rest of
        D⁻¹ u is unchanged

    Outputs (written)
    -----------------
    acc : (r, m) the acceleration D⁻¹ u that τ = RNEA(q, q̇, acc) realises
    e_out, ed_out, s_out : (r, m); bae_out : (r,)
    """
    r, m = q.shape
    n = nbr_q.shape[0]
    for i in range(r):
        Dk = np.zeros(m)
        ek = np.zeros(m)
        edk = np.zeros(m)
        ffk = np.zeros(m)
        nbk = np.zeros(m)
        dead = np.zeros(m, dtype=np.bool_)
        for k in range(m):
            d = 0.0
            e = 0.0
            ed = 0.0
            ff = 0.0
            for j in range(n):
                wij = W[i, j, k]
                d += wij
                e -= wij * nbr_q[j, k]
                ed -= wij * nbr_qd[j, k]
                ff += wij * nbr_qdd[j, k]
            if d <= 0.0 and b[i] <= 0.0 and fallback_all:
                for j in range(n):
                    wij = adjacency[i, j]
                    d += wij
                    e -= wij * nbr_q[j, k]
                    ed -= wij * nbr_qd[j, k]
                    ff += wij * nbr_qdd[j, k]
            nb = d  # Σ_j w_ij on this joint
            d += b[i]
            ek[k] = d * q[i, k] + e - b[i] * q0[k]              # eq. (18)
            edk[k] = d * qd[i, k] + ed - b[i] * qd0[k]          # eq. (19)
            ffk[k] = ff_gain * ff + b[i] * qdd0[k]
            Dk[k] = d
            dead[k] = d <= 0.0
            nbk[k] = nb
        # B^ae = scale * Σ_k (Σ_j w_ij,k) σ_k (or σ_k² as printed), own variance as proxy
        bae = 0.0
        for k in range(m):
            if not dead[k]:
                if bae_mode == 1:
                    bae += nbk[k] * np.sqrt(qdd_var[i, k])
                elif bae_mode == 2:
                    bae += nbk[k] * qdd_var[i, k]
        bae_out[i] = bae_scale * bae
        amp = 0.0
        if match_gain:
            a_all = 0.0
            for j in range(n):
                a_all += adjacency[i, j]
            d_all = a_all + b[i]
            bae_all = 0.0
            if d_all > 0.0:
                for k in range(m):
                    if bae_mode == 1:
                        bae_all += a_all * np.sqrt(qdd_var[i, k])
                    elif bae_mode == 2:
                        bae_all += a_all * qdd_var[i, k]
                amp = (bae_scale * bae_all + kappa[i]) / d_all
        for k in range(m):
            s = ek[k] + beta[i] * _spow(edk[k], alpha[i])                          # eq. (20)
            if phi > 0.0:
                sw = min(1.0, max(-1.0, s / phi))
            else:
                sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            if match_gain:
                u = -_spow(edk[k], 2.0 - alpha[i]) / (alpha[i] * beta[i]) + ffk[k]
                acc[i, k] = 0.0 if dead[k] else u / Dk[k] - amp * sw
            else:
                u = -_spow(edk[k], 2.0 - alpha[i]) / (alpha[i] * beta[i]) + ffk[k] - (bae_out[i] + kappa[i]) * sw
                acc[i, k] = 0.0 if dead[k] else u / Dk[k]
            e_out[i, k] = ek[k]
            ed_out[i, k] = edk[k]
            s_out[i, k] = s


@njit(**_OPTS)
def iw_step(memory, lam, shape, scale, bias, ring, ring_bias, head, filled, sample, bias_in, prior_scale):
    """Eqs. (11)-(12) on the diagonal for one sample per agent; returns the new ``(head, filled)``.

    memory : 0 cumulative, 1 window (ring buffers used), 2 forgetting with factor ``lam``.
    shape (n,), scale (n, d), bias (n, d) are updated in place; ring, ring_bias (N, n, d).
    """
    n, d = sample.shape
    if memory == 0:
        for a in range(n):
            shape[a] += 1.0
            for k in range(d):
                scale[a, k] += sample[a, k] * sample[a, k]
                bias[a, k] += bias_in[a, k]
        return head, filled
    if memory == 2:
        for a in range(n):
            shape[a] = lam * shape[a] + 1.0
            for k in range(d):
                scale[a, k] = lam * scale[a, k] + sample[a, k] * sample[a, k]
                bias[a, k] = lam * bias[a, k] + bias_in[a, k]
        return head, filled
    N = ring.shape[0]
    full = filled == N
    for a in range(n):
        if not full:
            shape[a] += 1.0
        for k in range(d):
            sq = sample[a, k] * sample[a, k]
            if full:
                scale[a, k] -= ring[head, a, k]
                bias[a, k] -= ring_bias[head, a, k]
            ring[head, a, k] = sq
            ring_bias[head, a, k] = bias_in[a, k]
            scale[a, k] += sq
            bias[a, k] += bias_in[a, k]
    if not full:
        filled += 1
    head = (head + 1) % N
    if head == 0:
        # re-sum exactly once per lap, so that add/subtract rounding cannot drift
        for a in range(n):
            for k in range(d):
                s = prior_scale[a, k]
                b = 0.0
                for j in range(N):
                    s += ring[j, a, k]
                    b += ring_bias[j, a, k]
                scale[a, k] = s
                bias[a, k] = b
    return head, filled
