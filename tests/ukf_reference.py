"""Plain reference implementations of the unscented transform, for identity tests only.

They follow the paper's formulas directly (general f, mean-centred sums over
all sigma points), with none of the structure the library's kernels exploit.
"""

from __future__ import annotations

import numpy as np


def sigma_deviations(chol: np.ndarray, c: float) -> np.ndarray:
    """``c [0, S, −S]`` as rows: (n, 2L+1, L)."""
    n, L, _ = chol.shape
    out = np.zeros((n, 2 * L + 1, L))
    out[:, 1 : L + 1] = c * np.swapaxes(chol, 1, 2)
    out[:, L + 1 :] = -out[:, 1 : L + 1]
    return out


def unscented_mean(Y: np.ndarray, wm: np.ndarray) -> np.ndarray:
    """``Σ_i w_i Y_i`` taken about the central point."""
    Y0 = Y[:, 0]
    return Y0 + np.einsum("i,nik->nk", wm[1:], Y[:, 1:] - Y0[:, None])


def unscented_cross(dev_a: np.ndarray, dev_b: np.ndarray, wc: np.ndarray) -> np.ndarray:
    """``Σ_i w^c_i a_i b_iᵀ``."""
    return np.matmul(np.swapaxes(dev_a, 1, 2) * wc, dev_b)


def sigma_point_update(mean, cov, y, R, w, p):
    """The update after eq. (10) with the sigma-point sums, for Y = X[:p] + r."""
    S = np.linalg.cholesky(cov)
    dev = sigma_deviations(S, w.c)
    dev_y = dev[..., :p]
    Ybar = mean[:, :p] + unscented_mean(dev_y, w.wm)
    dY = dev_y - (Ybar - mean[:, :p])[:, None, :]
    Py = unscented_cross(dY, dY, w.wc) + R[:, None, :] * np.eye(p)
    Pxy = unscented_cross(dev, dY, w.wc)
    K = np.swapaxes(np.linalg.solve(Py, np.swapaxes(Pxy, 1, 2)), 1, 2)
    post_mean = mean + np.einsum("nlp,np->nl", K, y - Ybar)
    post_cov = cov - K @ Py @ np.swapaxes(K, 1, 2)
    return post_mean, 0.5 * (post_cov + np.swapaxes(post_cov, 1, 2))
