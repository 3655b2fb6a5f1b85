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

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal, Union

import numpy as np
from pydantic import NonNegativeFloat, field_validator

from noisesel.arrays import f64
from noisesel.components.base import BuildContext, CheckContext, Component, param
from noisesel.components.protocols import Controller
from noisesel.errors import Problem
from noisesel.model import kernels

__all__ = ["spow", "ControlInputs", "Controller", "NTSMConfig", "NTSM", "NTSMAsPrintedConfig", "NTSMAsPrinted",
           "BUILTIN_CONTROLLERS", "parse_odd_ratio"]


def spow(x: np.ndarray, a: np.ndarray | float) -> np.ndarray:
    """Sign-preserving real power ``sgn(x) |x|^a``, vectorised.

    This is how ``x^(p/q)`` with odd p and q is read in eqs. (20)-(21).  The
    compiled law (:func:`noisesel.model.kernels.ntsm_law`) applies the same rule per
    scalar; this array version is for analysis and the tests' references.
    """
    return np.sign(x) * np.abs(x) ** a


@dataclass(slots=True)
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


def parse_odd_ratio(v) -> Fraction:
    """Read α = p/q from ``"7/5"``, ``[7, 5]`` or ``1.4``; check p, q odd and 1 < α < 2."""
    if isinstance(v, str):
        try:
            if len(v) > 100:
                raise ValueError
            frac = Fraction(v.strip())
        except (ValueError, ZeroDivisionError):
            raise ValueError(f"α = {v[:40]!r} is not a ratio p/q of integers") from None
        if frac.denominator > 99:
            raise ValueError(f"α = {v}: the denominator must be at most 99 (the compiled core and the FMU "
                             "read α as a number)")
    elif isinstance(v, (list, tuple)) and len(v) == 2:
        if not all(isinstance(p, int) and not isinstance(p, bool) for p in v) or v[1] == 0:
            raise ValueError(f"α = {v}: a pair must be two integers [p, q] with q ≠ 0")
        frac = Fraction(int(v[0]), int(v[1]))
    elif isinstance(v, (int, float)) and not isinstance(v, bool):
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"α = {x} is not finite")
        frac = Fraction(x).limit_denominator(99)
        if abs(float(frac) - x) > 1e-12:
            raise ValueError(f"α = {x} is not a ratio of small odd integers; write it as 'p/q'")
    else:
        raise ValueError(f"α must be 'p/q', [p, q] or a number; got {v!r}"[:200])
    p, q = frac.numerator, frac.denominator
    if p % 2 == 0 or q % 2 == 0:
        raise ValueError(f"α = {p}/{q}: p and q must both be odd (eq. 20)")
    if not 1 < frac < 2:
        raise ValueError(f"α = {p}/{q} must lie in (1, 2)")
    return frac


AlphaValue = Union[str, float, list[int]]


def _alpha_entries(v) -> list:
    """The α entries of a config value: one value (``"7/5"``, ``1.4``, ``[7, 5]``) or a per-agent list."""
    is_pair = isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) for x in v)
    return v if isinstance(v, list) and not is_pair else [v]


#: ``neighbor_acceleration = "auto"`` drops the term above this chatter gain (noisesel.model.graph.chatter_gain);
#: chosen from docs/data/neighbor_acceleration.json (docs/theory.md)
CHATTER_GAIN_LIMIT = 3.0


class NTSMConfig(Component):
    """The NTSM controller of eqs. (20)-(21), with the selection of (18)-(19)."""

    kind: Literal["ntsm"] = "ntsm"
    alpha: Union[AlphaValue, list[AlphaValue]] = param(
        "7/5", description="α_i = p/q with odd p, q and 1 < α < 2: one value, or one per agent", unit="1",
        fmu="agent")
    beta: Union[float, list[float]] = param(1.0, description="β_i > 0: one value, or one per agent "
                                            "(unit s^α rad^(1-α))", fmu="agent")
    kappa: Union[float, list[float]] = param(8.0, description="κ_i > 0: one value, or one per agent",
                                             unit="rad/s2", fmu="agent")
    bae: Literal["std", "variance", "zero"] = param(
        "std", description="B^ae from the agent's own predicted acceleration covariance: "
        "'std' Σ_k D_k σ_k (dimensionally an acceleration), 'variance' Σ_k D_k σ_k² (as printed), 'zero'")
    bae_scale: NonNegativeFloat = param(1.0, description="multiplier of B^ae (e.g. 3 for a 3σ bound)", unit="1",
                                        fmu="scalar", allow_inf_nan=False)
    boundary_layer: NonNegativeFloat = param(
        0.0, description="φ: use sat(s/φ) instead of sgn(s) against chattering; 0 = sgn, as in the paper",
        unit="rad", fmu="scalar", allow_inf_nan=False)
    no_reference: Literal["all-neighbors", "coast"] = param(
        "all-neighbors", description="what a joint does when no neighbour is selected and there is no "
        "leader link (D = 0): use all neighbours unweighted, or coast (compensate C q̇ + g only)")
    neighbor_acceleration: Literal["auto", "estimate", "none"] = param(
        "auto", description="feed the neighbours' estimated accelerations forward, as in eq. (21) "
        "('estimate'), or drop that term ('none'); 'auto' keeps it unless the graph amplifies an alternating "
        f"torque more than {CHATTER_GAIN_LIMIT:g}× (noisesel.model.graph.chatter_gain: lines, even rings and stars "
        "drop it, the paper's complete graph keeps it; docs/theory.md)")
    kappa_matching: bool = param(
        False, description="keep the switching amplitude (B^ae + κ)/D at the value it has with every "
        "neighbour selected, so that dropping a neighbour does not raise the effective gain (the κ/D-matched "
        "control; docs/theory.md, section 3.3); false: eq. (21) as printed")

    @field_validator("alpha")
    @classmethod
    def _alpha(cls, v):
        for x in _alpha_entries(v):
            parse_odd_ratio(x)
        return v

    @field_validator("beta", "kappa")
    @classmethod
    def _positive(cls, v, info):
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"{info.field_name} must be positive")
        return v

    def neighbor_acceleration_for(self, graph) -> str:
        """``"estimate"`` or ``"none"``: the setting, with ``"auto"`` decided by the graph's chatter gain
        (``"estimate"`` when no graph is known)."""
        if self.neighbor_acceleration != "auto":
            return self.neighbor_acceleration
        if graph is None:
            return "estimate"
        from noisesel.model.graph import chatter_gain

        return "estimate" if chatter_gain(graph) <= CHATTER_GAIN_LIMIT else "none"

    def alphas(self, n: int) -> np.ndarray:
        """α of every agent, ``(n,)`` (a single value is shared)."""
        a = np.array([float(parse_odd_ratio(x)) for x in _alpha_entries(self.alpha)])
        return np.full(n, a[0]) if a.size == 1 else a

    def check(self, ctx: CheckContext) -> list[Problem]:
        """β, κ and α have one value or one per agent."""
        n = ctx.n
        problems = ctx.per_agent("beta", self.beta) + ctx.per_agent("kappa", self.kappa)
        count = len(_alpha_entries(self.alpha))
        if count not in (1, n):
            problems.append(Problem("alpha", f"needs 1 or {n} values; got {count}"))
        return problems

    def advice(self, ctx: CheckContext) -> list:
        """κ and B^ae: the switching gain is κ + B^ae, and B^ae grows with the filter's covariance."""
        from noisesel.components.base import Advice

        bae = ("B^ae = 0" if self.bae == "zero" else
               f"B^ae = {self.bae_scale:g} × Σ_k D_k σ_k{'²' if self.bae == 'variance' else ''} from the filter's "
               "own acceleration spread is added to it")
        out = [Advice("kappa", f"κ = {self.kappa} rad/s²; {bae}: large gains saturate light joints, and a filter "
                      "that starts far too uncertain makes B^ae dominate")]
        if ctx.graph is not None:
            from noisesel.model.graph import chatter_gain

            gain, used = chatter_gain(ctx.graph), self.neighbor_acceleration_for(ctx.graph)
            setting = (f"'{self.neighbor_acceleration}'" if self.neighbor_acceleration != "auto" else
                       f"'auto' ('{used}' on this graph)")
            risky = used == "estimate" and gain > CHATTER_GAIN_LIMIT
            out.insert(0 if risky else 1, Advice(
                "neighbor_acceleration",
                f"{setting}; the graph amplifies an alternating torque {gain:.3g}× (chatter gain, above "
                f"{CHATTER_GAIN_LIMIT:g} the term makes neighbours alternate their torques)"
                + ("; set it to \"none\" (or \"auto\")" if risky else ""), risky=risky))
        return out

    def native_spec(self, ctx: BuildContext) -> dict:
        rt = self.build(ctx)
        return {"controller.alpha": rt.alpha, "controller.beta": rt.beta, "controller.kappa": rt.kappa,
                "controller.bae": self.bae, "controller.bae_scale": self.bae_scale,
                "controller.boundary_layer": self.boundary_layer, "controller.no_reference": self.no_reference,
                "controller.neighbor_acceleration": self.neighbor_acceleration_for(ctx.graph),
                "controller.kappa_matching": self.kappa_matching}

    def parameter_array(self, path: str, n: int, m: int) -> np.ndarray:
        return self.alphas(n) if path == "alpha" else super().parameter_array(path, n, m)

    def encode_parameter(self, path: str, value: np.ndarray):
        if path != "alpha":
            return super().encode_parameter(path, value)
        # α is a ratio of odd integers: an FMU sets 1.4, the config keeps "7/5"
        return [str(Fraction(float(v)).limit_denominator(99)) for v in np.atleast_1d(value)]

    def build(self, ctx: BuildContext) -> "NTSM":
        n = ctx.n
        per_agent = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()  # noqa: E731
        rec = list(ctx.receivers)
        return NTSM(ctx.robot, alpha=self.alphas(n)[rec], beta=per_agent(self.beta)[rec],
                    kappa=per_agent(self.kappa)[rec], bae=self.bae, bae_scale=self.bae_scale,
                    boundary_layer=self.boundary_layer, no_reference=self.no_reference,
                    neighbor_acceleration=self.neighbor_acceleration_for(ctx.graph),
                    kappa_matching=self.kappa_matching)


class NTSM:
    """Eqs. (18)-(21) for a batch of receivers.

    The algebra runs in :func:`noisesel.model.kernels.ntsm_law`; the torque is then
    ``τ = C q̇ + g + M D⁻¹ u = RNEA(q, q̇, D⁻¹ u)``, one batched
    ``pinocchio.rneaInParallel`` call for all receivers.

    Parameters
    ----------
    robot : the receivers' RobotModel
    alpha, beta, kappa : (r,) per-receiver gains
    bae, bae_scale : how B^ae is formed from the own acceleration variance
    boundary_layer : φ ≥ 0; 0 gives sgn(s)
    no_reference : behaviour of a joint with D = 0
    neighbor_acceleration : ``"estimate"`` feeds Σ a_ij Ω_j q̈̂_j forward as in (21); ``"none"`` drops it
    kappa_matching : switch with the amplitude of every neighbour, (B^ae_all + κ)/D_all (kernels.ntsm_law)
    """

    _BAE = {"zero": 0, "std": 1, "variance": 2}

    def __init__(self, robot, *, alpha, beta, kappa, bae="std", bae_scale=1.0, boundary_layer=0.0,
                 no_reference="all-neighbors", neighbor_acceleration="estimate", kappa_matching=False) -> None:
        self.robot = robot
        self.ff_gain = 1.0 if neighbor_acceleration == "estimate" else 0.0
        self.alpha = np.ascontiguousarray(alpha, dtype=float)
        self.beta = np.ascontiguousarray(beta, dtype=float)
        self.kappa = np.ascontiguousarray(kappa, dtype=float)
        self.bae = bae
        self.bae_scale = float(bae_scale)
        self.phi = float(boundary_layer)
        self.no_reference = no_reference
        self.kappa_matching = bool(kappa_matching)

    def desired_acceleration(self, inp: ControlInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``D⁻¹ u``: the joint acceleration the law asks for, and the diagnostics e, ė, s, B^ae.

        ``u`` is the braces of eq. (21); a joint with ``D = 0`` under
        ``no_reference = "coast"`` asks for 0.
        """
        r, m = inp.q.shape
        acc, e, ed, s = (np.empty((r, m)) for _ in range(4))
        bae = np.empty(r)
        c = f64
        kernels.ntsm_law(c(inp.q), c(inp.qd), c(inp.qdd_var), c(inp.nbr_q), c(inp.nbr_qd), c(inp.nbr_qdd),
                         c(inp.weights), c(inp.adjacency), c(inp.b), c(inp.q0), c(inp.qd0), c(inp.qdd0),
                         self.alpha, self.beta, self.kappa, self._BAE[self.bae], self.bae_scale, self.phi,
                         self.no_reference == "all-neighbors", self.ff_gain, self.kappa_matching, acc, e, ed, s, bae)
        return acc, {"e": e, "ed": ed, "s": s, "bae": bae}

    def switching(self, s: np.ndarray) -> np.ndarray:
        """sgn(s), or sat(s/φ) with a boundary layer (as the kernel applies it)."""
        return np.sign(s) if self.phi == 0.0 else np.clip(s / self.phi, -1.0, 1.0)

    def torque(self, inp: ControlInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Eq. (21), with ``M_i D_i⁻¹`` in the order that makes (22) hold (erratum E4).

        Returns ``tau (r, m)`` (N m) and diagnostics ``e, ed, s`` (r, m) and ``bae`` (r,).
        """
        acc, diag = self.desired_acceleration(inp)
        return self.robot.inverse_dynamics(inp.q, inp.qd, acc), diag


class NTSMAsPrintedConfig(NTSMConfig):
    """Eq. (21) as the paper prints it, for the Phantom Omni: errata E1 and E4 left in (docs/errata.md).

    ``τ = C_printed q̇ + g + D⁻¹ M {…}``: the Coriolis matrix with the printed cos(2q₂ + q₃) in place of
    sin(2q₂ + q₃) (E1; the difference of the closed forms at Table 1's parameters is added to the model's
    own C q̇), and D⁻¹ in front of M rather than after it (E4).  ``bae`` defaults to the printed variance.
    The filter and the plants keep the corrected dynamics.  For the 3-joint Omni only; Python engine.
    """

    kind: Literal["ntsm-as-printed"] = "ntsm-as-printed"
    bae: Literal["zero", "std", "variance"] = param(
        "variance", description="B^ae from the own acceleration spread: σ² as printed (the default here), σ, "
        "or zero")

    def check(self, ctx: CheckContext) -> list[Problem]:
        problems = super().check(ctx)
        if ctx.m != 3:
            problems.append(Problem("kind", f"ntsm-as-printed is the paper's eq. (21) for the 3-joint Phantom Omni; "
                                    f"this robot has {ctx.m} joints"))
        return problems

    def native_spec(self, ctx: BuildContext) -> None:
        return None

    def build(self, ctx: BuildContext) -> "NTSMAsPrinted":
        base = super().build(ctx)
        out = NTSMAsPrinted.__new__(NTSMAsPrinted)
        out.__dict__.update(base.__dict__)
        return out


class NTSMAsPrinted(NTSM):
    """:class:`NTSM` with the printed Coriolis term (E1) and the printed order D⁻¹ M (E4)."""

    def torque(self, inp: ControlInputs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        from noisesel.model import omni

        acc, diag = self.desired_acceleration(inp)                 # D⁻¹ u per joint
        D = np.asarray(inp.weights, float).sum(axis=1) + np.asarray(inp.b, float)[:, None]
        fallback = (D <= np.asarray(inp.b, float)[:, None]) & (np.asarray(inp.b, float)[:, None] <= 0)
        if self.no_reference == "all-neighbors":                  # a joint with no selected neighbour (the law's)
            D = np.where(fallback, np.asarray(inp.adjacency, float).sum(axis=1)[:, None], D)
        safe = np.where(D > 0, D, 1.0)
        u = acc * safe                                            # the braces of (21)
        M = self.robot.mass_matrix(inp.q)                         # (r, m, m)
        typo = (omni.coriolis_matrix(inp.q, inp.qd, as_printed=True) - omni.coriolis_matrix(inp.q, inp.qd))
        bias = self.robot.nonlinear_effects(inp.q, inp.qd) + np.einsum("rij,rj->ri", typo, inp.qd)
        tau = bias + np.einsum("rij,rj->ri", M, u) / safe
        return np.where(np.isfinite(tau), tau, np.nan), diag


BUILTIN_CONTROLLERS = (NTSMConfig, NTSMAsPrintedConfig)
