"""Regenerate the paper's estimation figures (Figs. 1 and 2) without the closed loop.

``noisesel figures --out docs/figures`` calls :func:`make_estimation_figures`.

* Fig. 1: the inverse-Wishart density of one variance after 5, 15, 25 and 35
  noise samples, on 500 points of [0, 5e-3], with its mode (eq. 15).  The
  paper does not state the true variance; we use 1e-3.
* Fig. 2: estimated against true measurement-noise variance of agent 2,
  whose R steps from diag(0.01) to diag(0.1) at t = 4 s, for each memory of
  the inverse-Wishart recursion, with a zoom on the step.  The run is the
  shipped config ``configs/fig2_noise_step.toml`` through :func:`noisesel.simulate`:
  the real estimator, controller and plants, one variant per memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from noisesel.model.noise import InverseWishart

__all__ = ["fig1_density", "fig2_step", "make_estimation_figures", "StepResult"]

#: the agent and joint Fig. 2 looks at (1-based agent, 0-based joint)
FIG2_AGENT, FIG2_JOINT = 2, 0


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
        state = est.step(state, np.array([[x]]))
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


def fig2_step(config=None) -> StepResult:
    """Run the Fig. 2 scenario (default: the shipped ``fig2_noise_step`` config), every variant.

    Returns agent 2's joint-1 noise level per variant and its true variance.
    """
    from noisesel.config import load_config
    from noisesel.resources import shipped_config
    from noisesel.sim.scenario import simulate

    cfg = config if config is not None else load_config(shipped_config("fig2_noise_step"))
    results = simulate(cfg)
    first = next(iter(results.values()))
    a, j = FIG2_AGENT - 1, FIG2_JOINT
    return StepResult(first.t, first.R_true[:, a, j], {name: r.noise_level[:, a, j] for name, r in results.items()})


def make_estimation_figures(out_dir: Path, config=None) -> dict:
    """Write ``fig1_iw_density.png`` and ``fig2_variance_step.png``; return key numbers.

    ``config``: the Fig. 2 scenario (default: the shipped ``configs/fig2_noise_step.toml``).
    """
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    modes = fig1_density(out_dir / "fig1_iw_density.png")
    res = fig2_step(config)
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 4.0), gridspec_kw={"width_ratios": [1.4, 1]})
    for a in (ax, az):
        a.step(res.t, res.true, where="post", color="k", lw=1.5, label=f"true variance, agent {FIG2_AGENT}")
        for name, w in res.estimates.items():
            a.plot(res.t, w, lw=1, label=name)
        a.set_xlabel("time (s)")
        a.set_ylabel("variance of q₁ noise (rad²)")
    az.set_xlim(3.9, 4.5)
    az.set_ylim(0, 0.16)
    ax.set_title(f"(a) measurement-noise variance estimate, agent {FIG2_AGENT}, joint {FIG2_JOINT + 1}")
    az.set_title("(b) zoom on the step at t = 4 s")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out_dir / "fig2_variance_step.png", dpi=130)
    plt.close(fig)
    delays = {name: res.crossing_delay(name, 4.0, 0.055) for name in res.estimates}
    return {"fig1_modes": modes, "fig2_midpoint_delay_s": delays}
