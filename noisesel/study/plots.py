"""The paper's Figs. 2-5 from the results of a run (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from noisesel.sim.scenario import Results, SimulationResult

__all__ = ["make_run_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _selection_run(results: Results) -> tuple[str, SimulationResult]:
    """The first variant whose selection ever drops a weight below 1 (else the first): it shows the action."""
    for name, r in results.items():
        if np.any(r.selection < 1.0):
            return name, r
    return next(iter(results.items()))


def _changing_channels(r: SimulationResult, limit: int = 4) -> list[tuple[int, int]]:
    R = r.R_true
    ch = [(a, j) for a in range(R.shape[1]) for j in range(R.shape[2]) if np.ptp(R[:, a, j]) > 0]
    return ch[:limit]


def _step_times(r: SimulationResult) -> list[float]:
    return [float(ph.t) for ph in r.config.noise.schedule if 0 < ph.t < r.t[-1]]


def fig2(results: Results, path: Path, focus: int) -> None:
    plt = _plt()
    name, r = _selection_run(results)
    chans = _changing_channels(r) or [(focus - 1, 0)]
    steps = _step_times(r)
    t0 = steps[0] if steps else float(r.t[len(r.t) // 2])
    fig, (ax, az) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.5, 1]})
    for k, (a, j) in enumerate(chans):
        c = f"C{k}"
        lab = f"agent {a + 1}, joint {j + 1}"
        for axis in (ax, az):
            axis.plot(r.t, r.noise_level[:, a, j], color=c, lw=0.9, label=f"{lab}: estimate ω")
            axis.plot(r.t, r.R_true[:, a, j], color=c, lw=1.6, ls="--", label=f"{lab}: true R")
    ax.set_yscale("log")
    ax.set_title(f"(a) measurement-noise variance, estimated vs true ({name})")
    az.set_xlim(t0 - 0.1, t0 + 0.4)
    az.set_title(f"(b) zoom on the step at t = {t0:g} s")
    for axis in (ax, az):
        axis.set_xlabel("time (s)")
        axis.set_ylabel("position-noise variance (rad²)")
    # below the axes, so that it never hides the steps it describes
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.75, -0.16))
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _neighbours(r: SimulationResult, focus: int) -> list[int]:
    from noisesel.config.build import build_graph

    g = build_graph(r.config)
    return [j for j in range(g.n) if np.any(g.adjacency[:, focus - 1, j] > 0)]


def _grid(plt, panels: int, width: float = 5.0, height: float = 3.4):
    """Small multiples: up to three panels a row."""
    cols = min(panels, 3)
    rows = -(-panels // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[panels:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:panels])


def fig3(results: Results, path: Path, focus: int, xi, joints: list[int]) -> None:
    """Fig. 3: the noise levels of the focus agent's neighbours against ξ, one panel per focus joint."""
    plt = _plt()
    name, r = _selection_run(results)
    nbrs = _neighbours(r, focus)
    fig, axes = _grid(plt, len(joints), 6.0, 4.0)
    for col, (ax, jj) in enumerate(zip(axes, joints)):
        j = jj - 1
        for j_agent in nbrs:
            (line,) = ax.plot(r.t, r.noise_level[:, j_agent, j], lw=1, label=f"ω of agent {j_agent + 1}")
            off = r.selection[:, j_agent, j] == 0
            if np.any(off):
                ax.fill_between(r.t, 0, 1, where=off, color=line.get_color(), alpha=0.12,
                                transform=ax.get_xaxis_transform(), label=f"agent {j_agent + 1} deselected")
        if xi is not None:
            ax.axhline(xi[j], color="k", ls="--", lw=1.2, label=f"threshold ξ = {xi[j]:g}")
        ax.set_yscale("log")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("selection index ω (rad²)")
        ax.set_title(f"({chr(97 + col)}) joint {jj}: neighbours of agent {focus} ({name})")
        ax.legend(fontsize=7, loc="best", framealpha=0.7)
    fig.text(0.01, 0.005, "Below ξ a receiver weighs a neighbour's joint by 1 − ω, above it by 0 (eq. 16): the "
             "weights are soft, so the variants with and without selection differ from t = 0.", fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig4(results: Results, path: Path, agents: list[int], joints: list[int]) -> None:
    """Fig. 4: tracking errors of every variant, one panel per focus agent and joint.

    With one agent and up to three joints (the paper's case) a second row
    zooms on the time from a second before the first noise step.
    """
    plt = _plt()
    first = next(iter(results.values()))
    steps = _step_times(first)
    t_zoom = max(0.0, steps[0] - 1.0) if steps else float(first.t[-1]) / 2
    zoom = len(agents) == 1 and len(joints) <= 3
    panels = [(a, j) for a in agents for j in joints]
    if zoom:
        fig, grid = plt.subplots(2, len(joints), figsize=(6 * len(joints), 6.5), squeeze=False)
        rows = [list(grid[0]), list(grid[1])]
    else:
        cols = len(joints) if len(agents) > 1 and len(joints) <= 4 else min(len(panels), 3)
        nrows = -(-len(panels) // cols)
        fig, grid = plt.subplots(nrows, cols, figsize=(4.8 * cols, 3.0 * nrows), squeeze=False)
        for ax in grid.flat[len(panels):]:
            ax.set_visible(False)
        rows = [list(grid.flat[: len(panels)])]
    late = first.t >= t_zoom
    for k, (a, jj) in enumerate(panels):
        j = jj - 1
        for row, axes in enumerate(rows):
            ax = axes[k]
            for name, r in results.items():
                ax.plot(r.t, r.tracking_error[:, a - 1, j], lw=0.9, label=name)
            lim = max(np.abs(r.tracking_error[late, a - 1, j]).max() for r in results.values()) * 1.15 or 1e-3
            if row == 1 or not zoom:
                for s_i, s in enumerate(steps):
                    ax.axvline(s, color="0.6", lw=0.8, ls=":", label="noise step" if s_i == 0 else None)
            if row == 1:
                ax.set_xlim(t_zoom, first.t[-1])
                ax.set_ylim(-lim, lim)
                ax.set_title(f"zoom from t = {t_zoom:g} s")
            elif not zoom:
                ax.set_ylim(-lim, lim)   # the transient before the first step would hide the action
                ax.set_title(f"agent {a}, joint {jj}: q − q₀", fontsize=9)
            else:
                ax.set_title(f"({chr(97 + k)}) agent {a}, joint {jj}: q − q₀")
            ax.set_xlabel("time (s)")
            ax.set_ylabel("tracking error (rad)")
            if row == len(rows) - 1 and (zoom or k == 0):
                ax.legend(fontsize=7)
            elif zoom:
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig5(results: Results, path: Path) -> None:
    plt = _plt()
    runs = list(results.items())[:3]
    m = runs[0][1].q.shape[2]
    n = runs[0][1].q.shape[1]
    fig, axes = plt.subplots(m, len(runs), figsize=(5.5 * len(runs), 2.4 * m), squeeze=False, sharex=True)
    # one colour per agent for any n: tab10 repeats after 10, so larger teams take a continuous map
    cmap = plt.get_cmap("tab10" if n <= 10 else "turbo")
    colours = [cmap(a) if n <= 10 else cmap(a / max(n - 1, 1)) for a in range(n)]
    for col, (name, r) in enumerate(runs):
        for j in range(m):
            ax = axes[j, col]
            for a in range(n):
                ax.plot(r.t, r.q[:, a, j], lw=0.9, color=colours[a], label=f"agent {a + 1}")
            ax.plot(r.t, r.q_leader[:, j], "k--", lw=1.3, label="leader")
            ax.set_ylabel(f"q{j + 1} (rad)")
            if j == 0:
                ax.set_title(f"joint tracking ({name})")
        axes[-1, col].set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    ncol = -(-(n + 1) // 24)                        # up to 24 entries per legend column
    width = fig.get_size_inches()[0]
    fig.tight_layout(rect=(0, 0, 1 - min(0.75 * ncol / width, 0.4), 1))   # about 0.75 in per column
    fig.legend(handles, labels, loc="center right", fontsize=7, ncol=ncol, frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_run_figures(results: Results, out_dir: Path, summary) -> list[Path]:
    """Write Figs. 2-5 into ``out_dir``; return their paths."""
    out_dir = Path(out_dir)
    paths = [out_dir / f for f in ("fig2_noise_estimate.png", "fig3_selection.png", "fig4_tracking_error.png",
                                   "fig5_tracking.png")]
    fig2(results, paths[0], summary.focus_agent)
    fig3(results, paths[1], summary.focus_agent, summary.xi, summary.focus_joints)
    fig4(results, paths[2], summary.focus_agents, summary.focus_joints)
    fig5(results, paths[3])
    return paths
