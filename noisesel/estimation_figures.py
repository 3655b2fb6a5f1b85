"""Regenerate the paper's estimation figures (Figs. 1 and 2) without the closed loop.

``noisesel figures --out docs/figures`` calls :func:`make_estimation_figures`.

* Fig. 1: the inverse-Wishart density of one variance after 5, 15, 25 and 35
  noise samples, on 500 points of [0, 5e-3], with its mode (eq. 15).  The
  paper does not state the true variance; we use 1e-3.
* Fig. 2: estimated against true measurement-noise variance of one Omni
  (agent 2) whose R steps from diag(0.01) to diag(0.1) at t = 4 s, for each
  estimator kind, with a zoom on the step.  The robot tracks the paper's
  leader trajectory under a computed-torque law on its own estimates; no
  network is involved.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .estimator import (
    ForgettingInverseWishartConfig,
    InverseWishartConfig,
    WindowedInverseWishartConfig,
)
from .noise import InverseWishart
from .plant import integrate_plant
from .robot import RobotModel

__all__ = ["fig1_density", "fig2_step", "make_estimation_figures", "StepResult"]

_ROOT = Path(__file__).resolve().parents[1]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig1_density(path: Path, *, true_variance: float = 1e-3, seed: int = 0) -> dict[int, float]:
    """Plot Fig. 1; return the mode after each number of samples.

    Solid curves: the posterior after k samples whose mean square equals the
    true variance (what the recursion gives on average), which shows the
    narrowing cleanly.  Markers: the modes of one seeded random realisation,
    which shows how much a handful of samples scatters.
    """
    from scipy import stats

    plt = _plt()
    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, 5e-3, 500)[1:]
    prior_shape, prior_scale = 1.0, true_variance
    est = InverseWishart(prior_shape=prior_shape, prior_scale=[prior_scale], p=1.0)
    state = est.init(1, 1)
    samples = rng.normal(size=35) * np.sqrt(true_variance)
    modes: dict[int, float] = {}
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, x in enumerate(samples, start=1):
        est.step(state, np.array([[x]]))
        if k not in (5, 15, 25, 35):
            continue
        shape = prior_shape + k
        scale = prior_scale + k * true_variance
        mode = scale / (shape + 1.0 + est.p)  # eq. (15)
        modes[k] = mode
        (line,) = ax.plot(grid, stats.invwishart(df=shape, scale=scale).pdf(grid), label=f"{k} samples")
        ax.axvline(mode, color=line.get_color(), ls=":", lw=1)
        ax.plot(est.estimate(state)[0, 0], 0, marker="v", ms=8, color=line.get_color(), clip_on=False)
    ax.axvline(true_variance, color="k", lw=1.2, label="true variance")
    ax.set_xlabel("variance (rad²)")
    ax.set_ylabel("probability density (1/rad²)")
    ax.set_title("Inverse-Wishart posterior and its mode (dotted), eq. (15)", fontsize=10)
    ax.text(0.98, 0.55, "▼ modes of one random realisation", transform=ax.transAxes, ha="right", fontsize=8)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return modes


@dataclass
class StepResult:
    """Time series of one Fig. 2 run: ``t (T,)``, ``true (T,)``, ``estimates[name] (T,)``."""

    t: np.ndarray
    true: np.ndarray
    estimates: dict[str, np.ndarray]

    def crossing_delay(self, name: str, t_step: float, level: float) -> float:
        """Seconds after ``t_step`` until the estimate first exceeds ``level`` (inf if never)."""
        idx = np.flatnonzero((self.t >= t_step) & (self.estimates[name] > level))
        return float(self.t[idx[0]] - t_step) if idx.size else float("inf")


def _leader(t: float):
    f = np.pi / 3
    q = np.array([-np.pi / 5 * np.sin(f * t), 1.0, -1.6])
    qd = np.array([-np.pi / 5 * f * np.cos(f * t), 0.0, 0.0])
    qdd = np.array([np.pi / 5 * f * f * np.sin(f * t), 0.0, 0.0])
    return q, qd, qdd


def fig2_step(robot: RobotModel, *, duration: float = 8.0, t_step: float = 4.0, low: float = 0.01,
              high: float = 0.1, h: float = 1e-3, seed: int = 2) -> StepResult:
    """Run one Omni through the Fig. 2 noise step with each estimator kind."""
    kinds = {
        "inverse-wishart (cumulative)": InverseWishartConfig(prior_scale=0.03),
        "inverse-wishart-window (N=100)": WindowedInverseWishartConfig(window=100, prior_scale=0.03),
        "inverse-wishart-forgetting (λ=0.99)": ForgettingInverseWishartConfig(forgetting=0.99, prior_scale=0.03),
    }
    names = list(kinds)
    n = len(names)
    # one agent per estimator kind, all seeing the same plant and the same noise
    ests = [cfg.build_for(robot.forward_dynamics, 3, h, agents=[2]) for cfg in kinds.values()]
    rng = np.random.default_rng(seed)
    steps = int(round(duration / h))
    q = np.tile([0.0, 1.0, -1.6], (n, 1))
    v = np.zeros((n, 3))
    Kp, Kd = 100.0, 20.0

    def noise(t):
        r = high if t >= t_step else low
        return r, rng.normal(size=6) * np.sqrt(r)

    r, z = noise(0.0)
    states = [e.init((np.hstack([q[i], v[i]]) + z)[None], 0.0) for i, e in enumerate(ests)]
    t_hist, true_hist = np.empty(steps), np.empty(steps)
    est_hist = np.empty((n, steps))
    for k in range(1, steps + 1):
        t_prev = (k - 1) * h
        q0, qd0, qdd0 = _leader(t_prev)
        taus = []
        for s in states:
            qh, vh = s.mean[:, :3], s.mean[:, 3:]
            acc = qdd0 + Kd * (qd0 - vh) + Kp * (q0 - qh)
            taus.append(robot.nonlinear_effects(qh, vh) + np.einsum("bij,bj->bi", robot.mass_matrix(qh), acc))
        tau = np.vstack(taus)
        states = [e.predict(s, tau[i : i + 1]) for i, (e, s) in enumerate(zip(ests, states))]
        q, v = integrate_plant(robot, q, v, tau, h)
        t = k * h
        r, z = noise(t)
        states = [e.update(s, (np.hstack([q[i], v[i]]) + z)[None], t) for i, (e, s) in enumerate(zip(ests, states))]
        t_hist[k - 1], true_hist[k - 1] = t, r
        for i, (e, s) in enumerate(zip(ests, states)):
            est_hist[i, k - 1] = e.noise_level(s)[0, 0]
    return StepResult(t_hist, true_hist, dict(zip(names, est_hist)))


def make_estimation_figures(out_dir: Path, robot: RobotModel | None = None) -> dict:
    """Write ``fig1_iw_density.png`` and ``fig2_variance_step.png``; return key numbers."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    modes = fig1_density(out_dir / "fig1_iw_density.png")
    robot = robot or RobotModel.from_urdf(_ROOT / "urdf" / "phantom_omni.urdf", gravity=9.8)
    res = fig2_step(robot)
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 4.0), gridspec_kw={"width_ratios": [1.4, 1]})
    for a in (ax, az):
        a.step(res.t, res.true, where="post", color="k", lw=1.5, label="true $R_{2,11}$")
        for name, w in res.estimates.items():
            a.plot(res.t, w, lw=1, label=name)
        a.set_xlabel("time (s)")
        a.set_ylabel("variance of q₁ noise (rad²)")
    az.set_xlim(3.9, 4.5)
    az.set_ylim(0, 0.16)
    ax.set_title("(a) measurement-noise variance estimate, agent 2, joint 1")
    az.set_title("(b) zoom on the step at t = 4 s")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out_dir / "fig2_variance_step.png", dpi=130)
    plt.close(fig)
    delays = {name: res.crossing_delay(name, 4.0, 0.055) for name in res.estimates}
    return {"fig1_modes": modes, "fig2_midpoint_delay_s": delays}
