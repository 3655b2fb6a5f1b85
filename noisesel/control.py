"""Consensus errors and the non-singular terminal sliding-mode controller (sections 3.2-3.3).

The controller contract, shared by built-in and plugin controllers:

    torque(inputs: ControlInputs) -> (tau (r, m), diagnostics dict of (r, m) arrays)

for a batch of ``r`` receiving agents.  ``ControlInputs`` carries the
receivers' own signals, every sender's message, the selection-weighted
adjacency ``W[i, j, k] = a_ij Ω_ij,k``, the leader links and the leader's
reference.

Erratum E4 (``docs/errata.md``): the printed eq. (21) multiplies
``(Σ a_ij Ω_j + b_i I)⁻¹ M_i``; the proof's step to (22) needs
``M_i (Σ a_ij Ω_j + b_i I)⁻¹``.  ``D_i = Σ_j a_ij Ω_j + b_i I`` is diagonal
but ``M_i`` is not, so the two differ.  We implement the order that makes
(22) true; ``tests/test_control.py`` proves it.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Literal, Protocol, Union

import numpy as np
from pydantic import Field, NonNegativeFloat, field_validator

from .base import BuildContext, Component

__all__ = ["spow", "consensus_errors", "ControlInputs", "Controller", "NTSMConfig", "NTSM",
           "BUILTIN_CONTROLLERS", "parse_odd_ratio"]


def spow(x: np.ndarray, a: np.ndarray | float) -> np.ndarray:
    """Sign-preserving real power ``sgn(x) |x|^a``.

    This is how ``x^(p/q)`` with odd p and q is read in eqs. (20)-(21).
    """
    return np.sign(x) * np.abs(x) ** a


@dataclass(frozen=True)
class ControlInputs:
    """Everything a controller sees at one instant, for ``r`` receivers of ``n`` agents.

    q, qd : (r, m) the receivers' own joint signals (rad, rad/s)
    qdd_var : (r, m) the receivers' own predicted acceleration variance (rad²/s⁴)
    nbr_q, nbr_qd, nbr_qdd : (n, m) every sender's transmitted q, q̇, q̈̂
    weights : (r, n, m) ``a_ij Ω_ij`` per joint
    adjacency : (r, n) the receivers' rows of A
    b : (r,) leader links
    q0, qd0, qdd0 : (m,) the leader's reference
    """

    q: np.ndarray
    qd: np.ndarray
    qdd_var: np.ndarray
    nbr_q: np.ndarray
    nbr_qd: np.ndarray
    nbr_qdd: np.ndarray
    weights: np.ndarray
    adjacency: np.ndarray
    b: np.ndarray
    q0: np.ndarray
    qd0: np.ndarray
    qdd0: np.ndarray


class Controller(Protocol):
    """Runtime interface of a controller."""

    def torque(self, inp: ControlInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:  # pragma: no cover
        ...


def consensus_errors(inp: ControlInputs, weights: np.ndarray | None = None):
    """Eqs. (18)-(19) for every receiver.

    ``e_i = Σ_j w_ij ⊙ (q_i − q_j) + b_i (q_i − q0)``, likewise for ė.

    Returns
    -------
    e, ed : (r, m); D : (r, m) the diagonal of ``Σ_j a_ij Ω_j + b_i I``.
    """
    W = inp.weights if weights is None else weights
    b = inp.b[:, None]
    D = W.sum(axis=1) + b
    e = D * inp.q - np.einsum("rnk,nk->rk", W, inp.nbr_q) - b * inp.q0
    ed = D * inp.qd - np.einsum("rnk,nk->rk", W, inp.nbr_qd) - b * inp.qd0
    return e, ed, D


def parse_odd_ratio(v) -> Fraction:
    """Read α = p/q from ``"7/5"``, ``[7, 5]`` or ``1.4``; check p, q odd and 1 < α < 2."""
    if isinstance(v, str):
        frac = Fraction(v.strip())
    elif isinstance(v, (list, tuple)) and len(v) == 2:
        frac = Fraction(int(v[0]), int(v[1]))
    else:
        x = float(v)
        frac = Fraction(x).limit_denominator(99)
        if abs(float(frac) - x) > 1e-12:
            raise ValueError(f"α = {x} is not a ratio of small odd integers; write it as 'p/q'")
    p, q = frac.numerator, frac.denominator
    if p % 2 == 0 or q % 2 == 0:
        raise ValueError(f"α = {p}/{q}: p and q must both be odd (eq. 20)")
    if not 1 < frac < 2:
        raise ValueError(f"α = {p}/{q} must lie in (1, 2)")
    return frac


AlphaValue = Union[str, float, list[int]]


class NTSMConfig(Component):
    """The NTSM controller of eqs. (20)-(21), with the selection of (18)-(19)."""

    kind: Literal["ntsm"] = "ntsm"
    alpha: Union[AlphaValue, list[AlphaValue]] = Field(
        "7/5", description="α_i = p/q with odd p, q and 1 < α < 2: one value, or one per agent")
    beta: Union[float, list[float]] = Field(1.0, description="β_i > 0: one value, or one per agent")
    kappa: Union[float, list[float]] = Field(8.0, description="κ_i > 0 (rad/s²): one value, or one per agent")
    bae: Literal["std", "variance", "zero"] = Field(
        "std", description="B^ae from the agent's own predicted acceleration covariance: "
        "'std' Σ_k D_k σ_k (dimensionally an acceleration), 'variance' Σ_k D_k σ_k² (as printed), 'zero'")
    bae_scale: NonNegativeFloat = Field(1.0, description="multiplier of B^ae (e.g. 3 for a 3σ bound)")
    boundary_layer: NonNegativeFloat = Field(
        0.0, description="φ: use sat(s/φ) instead of sgn(s) against chattering; 0 = sgn, as in the paper")
    no_reference: Literal["all-neighbors", "coast"] = Field(
        "all-neighbors", description="what a joint does when no neighbour is selected and there is no "
        "leader link (D = 0): use all neighbours unweighted, or coast (compensate C q̇ + g only)")

    @field_validator("alpha")
    @classmethod
    def _alpha(cls, v):
        vals = v if isinstance(v, list) and not (len(v) == 2 and all(isinstance(x, int) for x in v)) else [v]
        for x in vals:
            parse_odd_ratio(x)
        return v

    @field_validator("beta", "kappa")
    @classmethod
    def _positive(cls, v, info):
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"{info.field_name} must be positive")
        return v

    def alphas(self, n: int) -> np.ndarray:
        v = self.alpha
        vals = v if isinstance(v, list) and not (len(v) == 2 and all(isinstance(x, int) for x in v)) else [v]
        a = np.array([float(parse_odd_ratio(x)) for x in vals])
        return np.full(n, a[0]) if a.size == 1 else a

    def build(self, ctx: BuildContext) -> "NTSM":
        n = ctx.n
        per_agent = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()  # noqa: E731
        rec = list(ctx.receivers)
        return NTSM(ctx.robot, alpha=self.alphas(n)[rec], beta=per_agent(self.beta)[rec],
                    kappa=per_agent(self.kappa)[rec], bae=self.bae, bae_scale=self.bae_scale,
                    boundary_layer=self.boundary_layer, no_reference=self.no_reference)


class NTSM:
    """Eqs. (18)-(21) for a batch of receivers.

    Parameters
    ----------
    robot : the receivers' RobotModel (M, C q̇ + g at their own signals)
    alpha, beta, kappa : (r,) per-receiver gains
    bae, bae_scale : how B^ae is formed from the own acceleration variance
    boundary_layer : φ ≥ 0; 0 gives sgn(s)
    no_reference : behaviour of a joint with D = 0
    """

    def __init__(self, robot, *, alpha, beta, kappa, bae="std", bae_scale=1.0, boundary_layer=0.0,
                 no_reference="all-neighbors") -> None:
        self.robot = robot
        self.alpha = np.asarray(alpha, dtype=float)[:, None]
        self.beta = np.asarray(beta, dtype=float)[:, None]
        self.kappa = np.asarray(kappa, dtype=float)[:, None]
        self.bae = bae
        self.bae_scale = float(bae_scale)
        self.phi = float(boundary_layer)
        self.no_reference = no_reference

    def switching(self, s: np.ndarray) -> np.ndarray:
        """sgn(s), or sat(s/φ) with a boundary layer."""
        return np.sign(s) if self.phi == 0.0 else np.clip(s / self.phi, -1.0, 1.0)

    def reference_acceleration(self, inp: ControlInputs):
        """The braces of eq. (21) and what they are made of.

        Returns
        -------
        u : (r, m) ``−ė^(2−α)/(αβ) + Σ_j w_ij q̈̂_j + b_i q̈0 − (B^ae + κ) sgn(s)``
        D : (r, m) diagonal of ``Σ_j a_ij Ω_j + b_i I`` (after the no-reference rule)
        diag : dict with e, ed, s, bae
        """
        W = inp.weights
        e, ed, D = consensus_errors(inp, W)
        dead = D <= 0.0
        if np.any(dead) and self.no_reference == "all-neighbors":
            # on such joints, fall back to the unweighted neighbours a_ij
            W = np.where(dead[:, None, :], inp.adjacency[:, :, None], W)
            e, ed, D = consensus_errors(inp, W)
            dead = D <= 0.0
        s = e + self.beta * spow(ed, self.alpha)                                  # eq. (20)
        if self.bae == "zero":
            bae = np.zeros((e.shape[0], 1))
        else:
            sig = np.sqrt(inp.qdd_var) if self.bae == "std" else inp.qdd_var
            bae = self.bae_scale * (np.where(dead, 0.0, D - inp.b[:, None]) * sig).sum(axis=1, keepdims=True)
        u = (-spow(ed, 2.0 - self.alpha) / (self.alpha * self.beta)
             + np.einsum("rnk,nk->rk", W, inp.nbr_qdd) + inp.b[:, None] * inp.qdd0
             - (bae + self.kappa) * self.switching(s))
        u = np.where(dead, 0.0, u)
        return u, np.where(dead, 1.0, D), {"e": e, "ed": ed, "s": s, "bae": np.broadcast_to(bae, e.shape)}

    def torque(self, inp: ControlInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Eq. (21), with ``M_i D_i⁻¹`` in the order that makes (22) hold (erratum E4).

        Returns ``tau (r, m)`` (N m) and diagnostics ``e, ed, s, bae``.
        """
        u, D, diag = self.reference_acceleration(inp)
        M = self.robot.mass_matrix(inp.q)
        nle = self.robot.nonlinear_effects(inp.q, inp.qd)
        tau = nle + np.einsum("rij,rj->ri", M, u / D)
        return tau, diag


BUILTIN_CONTROLLERS = (NTSMConfig,)
