"""What a run writes: summary numbers, time series, figures, written atomically.

A results folder holds

* ``config.toml``: the resolved config (CLI overrides applied, defaults filled in);
* ``summary.json``: per variant, tracking-error statistics per agent and
  joint over the whole run and over each noise phase, the times at which
  selection weights dropped to 0 or came back, the times at which noise
  levels crossed ξ, the torque peaks, the wall time and the real-time factor;
  its schema is :class:`Summary` (``noisesel.study.report.Summary.model_json_schema()``);
* ``timeseries_<variant>.npz``: every time series (NumPy's documented
  ``.npz`` format: a zip of ``.npy`` arrays), readable with ``numpy.load``
  alone; ``README.txt`` lists the arrays and their units;
* ``fig2_noise_estimate.png`` … ``fig5_tracking.png``: the paper's Figs. 2-5.

The folder is assembled under a hidden temporary name and renamed into place
only when complete, so an interrupted or failed run never leaves a folder
that looks finished.

The folder replaces only an earlier results folder (:func:`is_results_folder`),
an empty folder or nothing: a file, or a folder holding anything noisesel did
not write, is refused with a :class:`~noisesel.errors.ConfigError`
(:func:`check_out_dir`) and left untouched.
"""

from __future__ import annotations

import datetime as _dt
import fnmatch
import json
import os
import shutil
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict

from noisesel.files import process_gone
from noisesel.sim.scenario import Results, SimulationResult

__all__ = ["Summary", "summarize", "harm_line", "write_results", "check_out_dir", "is_results_folder", "phase_windows", "is_placebo",
           "threshold_crossings"]


# ---------------------------------------------------------------- schema
class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorStats(_Model):
    """Statistics of |q_i − q_0| (rad), ``[agent][joint]``."""

    max: list[list[float]]
    rms: list[list[float]]


class Window(_Model):
    name: str
    start: float
    end: float


class Crossings(_Model):
    """Times (s) at which a signal of one agent's joint crossed a level."""

    agent: int
    joint: int
    down: list[float]
    up: list[float]


class Detection(_Model):
    """How long after a noise step the noise level ω crossed ξ (``delay`` null: never)."""

    agent: int
    joint: int
    t_step: float
    direction: str
    delay: Optional[float]


class Cut(_Model):
    """From ``t`` on, the selection left followers ``agents`` of ``joint`` without a path from the leader
    (Assumption 2 broken on the selected graph); an empty list: all reached again."""

    t: float
    joint: int
    agents: list[int]


class Isolation(_Model):
    """How the network's sound listeners treated a faulty sender: after its fault at ``t``, the first time every
    one of them gave every faulty joint the weight 0 (``delay``, s after ``t``; null: never), and the share of
    the samples from ``t`` on at which they all did."""

    agent: int
    t: float
    delay: Optional[float]
    share: Optional[float]


class VariantSummary(_Model):
    selection_kind: str
    engine: str = "python"
    engine_note: str = ""
    wall_time_s: float
    real_time_factor: float
    tracking_error: dict[str, ErrorStats]
    selection_changes: list[Crossings]
    noise_level_crossings: list[Crossings]
    noise_step_detection: list[Detection]
    torque_max: list[list[float]]
    effort_exceeded: list[list[bool]]
    #: every change of the followers the selection cut off from the leader, per joint
    assumption2: list[Cut] = []
    #: sign reversals of the torque per second, ``[agent][joint]``, a measure of chattering (from the
    #: recorded samples: with output.decimation > 1 it counts fewer)
    torque_reversals_per_s: list[list[float]] = []
    #: sign changes of the sliding variable s (eq. 20) per second, ``[agent][joint]``: how often sgn(s) in
    #: eq. (21) switches, from the recorded samples like the torque reversals (empty when the run has no s,
    #: NaN for the agents whose controller does not report it)
    s_sign_flips_per_s: list[list[float]] = []
    #: ∫ τ² dt per ``[agent][joint]`` (N² m² s), by the trapezoid rule over the recorded samples: the control
    #: effort a gain in tracking is paid with
    torque_sq_integral: list[list[float]] = []
    #: times ω rose above ξ while the true variance was below it (a false detection), over agents and joints
    false_alarms: int = 0
    #: how often a joint went from every follower reached to some cut off
    assumption2_violations: int = 0
    #: the time (s), summed over joints, during which some follower was cut off
    cut_off_s: float = 0.0
    #: per window, the mean share of the honest agents' links (as senders, every joint) that their sound
    #: listeners gave the weight 0: honest neighbours wrongly isolated (empty: the run did not record it)
    wrongly_isolated: dict[str, Optional[float]] = {}
    #: per fault of the run, how its sender was isolated (:class:`Isolation`)
    isolation: list[Isolation] = []


class Summary(_Model):
    """Schema of ``summary.json``."""

    name: str
    config: Optional[str]
    created: str
    noisesel_version: str
    agents: list[int]
    joints: list[str]
    duration: float
    sensor_period: float
    seed: int
    xi: Optional[list[float]]
    windows: list[Window]
    focus_agent: int
    focus_agents: list[int]
    focus_joints: list[int]
    #: the 1-based agents without a fault whose true noise variance stays at or below the scenario's reference
    #: level on every joint for the whole run (:func:`honest_agents`): the network endpoint is over these
    honest_agents: list[int] = []
    variants: dict[str, VariantSummary]


# ---------------------------------------------------------------- numbers
#: the placebo window's prefix, and the start-up a placebo window must not reach into (s)
PLACEBO, START_UP = "placebo ", 2.0


def phase_windows(res: SimulationResult) -> list[tuple[str, float, float]]:
    """The whole run, each noise phase and, when the first noise step comes after the start-up, the placebo
    window: the second before that step (``"placebo 5-6 s"`` on the paper's schedule), ``(name, start, end)``.

    No variant can differ there because of the step, so a difference in the placebo window is what the
    comparison finds when there is nothing to find.
    """
    end = float(res.t[-1])
    starts = [float(ph.t) for ph in res.config.noise.schedule if ph.t < end]
    out = [("all", 0.0, end)]
    if len(starts) > 1:
        bounds = starts + [end]
        out += [(f"{a:g}-{b:g} s", a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        if starts[1] - 1.0 >= START_UP:
            out.append((f"{PLACEBO}{starts[1] - 1.0:g}-{starts[1]:g} s", starts[1] - 1.0, starts[1]))
    return out


def is_placebo(window: str) -> bool:
    return window.startswith(PLACEBO)


def _stats(err: np.ndarray) -> ErrorStats:
    a = np.abs(err)
    return ErrorStats(max=a.max(axis=0).tolist(), rms=np.sqrt((a**2).mean(axis=0)).tolist())


def threshold_crossings(t: np.ndarray, x: np.ndarray, level: np.ndarray | float, *, strict_zero: bool = False):
    """Times at which ``x (T, n, m)`` goes below/above ``level`` (per agent and joint).

    With ``strict_zero`` the "down" event is ``x`` becoming exactly 0 (a
    selection weight dropping out) and "up" is leaving 0.
    """
    lev = np.broadcast_to(np.asarray(level, dtype=float), x.shape[1:])
    above = x > 0 if strict_zero else x > lev
    out = []
    for a in range(x.shape[1]):
        for j in range(x.shape[2]):
            s = above[:, a, j]
            ch = np.flatnonzero(s[1:] != s[:-1]) + 1
            down = [round(float(t[i]), 9) for i in ch if not s[i]]
            up = [round(float(t[i]), 9) for i in ch if s[i]]
            if down or up:
                out.append(Crossings(agent=a + 1, joint=j + 1, down=down, up=up))
    return out


def detection_delays(r: SimulationResult, xi) -> list[Detection]:
    """For every noise step that moves a true variance across ξ, the delay until ω follows.

    A ramp of the schedule counts from the piece at which its variance crosses ξ
    (:func:`noisesel.config.build.noise_variances`)."""
    from noisesel.config.build import noise_variances

    out = []
    if xi is None:
        return out
    xi = np.asarray(xi, dtype=float)
    starts, _ = noise_variances(r.config, r.q.shape[1], r.q.shape[2])
    R = r.R_true
    for t_start in starts[1:]:
        if t_start >= r.t[-1]:
            continue
        i = int(np.searchsorted(r.t, t_start))
        if i == 0 or i >= len(r.t):
            continue
        before, after = R[i - 1], R[i]
        for a, j in zip(*np.nonzero((before < xi) != (after < xi))):
            up = bool(after[a, j] >= xi[j])
            w = r.noise_level[i:, a, j]
            hit = np.flatnonzero(w > xi[j]) if up else np.flatnonzero(w < xi[j])
            delay = float(r.t[i + hit[0]] - t_start) if hit.size else None
            out.append(Detection(agent=int(a) + 1, joint=int(j) + 1, t_step=float(t_start),
                                 direction="up" if up else "down",
                                 delay=None if delay is None else round(delay, 9)))
    return out


def _reversals(r: SimulationResult, signal: str = "tau") -> np.ndarray:
    """Sign changes of τ (or of another recorded signal, e.g. the sliding variable ``s``) per second of
    run, ``(n, m)``; exact zeros and NaN (a signal the controller does not report) are skipped."""
    x = getattr(r, signal)
    if x is None or np.isnan(x).all():  # not recorded, or not reported by the controller
        return np.full(r.tau.shape[1:], np.nan)
    sgn = np.where(np.isnan(x), 0.0, np.sign(x))
    flips = np.zeros(x.shape[1:])
    for a in range(sgn.shape[1]):
        for j in range(sgn.shape[2]):
            s = sgn[:, a, j][sgn[:, a, j] != 0]
            flips[a, j] = np.count_nonzero(s[1:] != s[:-1])
    span = float(r.t[-1] - r.t[0])
    return flips / span if span > 0 else flips


def _s_flips(r: SimulationResult) -> list[list[float]]:
    """Sign flips of s per second, ``[agent][joint]``; empty when the run has no s at all."""
    flips = _reversals(r, "s")
    return [] if np.isnan(flips).all() else flips.tolist()


def _false_alarms(r: SimulationResult, crossings: list[Crossings], xi) -> int:
    """Up-crossings of ξ by ω at which the agent-joint's true variance was below ξ."""
    if xi is None:
        return 0
    count = 0
    for c in crossings:
        for t in c.up:
            i = min(int(np.searchsorted(r.t, t - 1e-12)), len(r.t) - 1)
            count += bool(r.R_true[i, c.agent - 1, c.joint - 1] < xi[c.joint - 1])
    return count


def _cut_summary(events, end: float) -> dict:
    """``assumption2``, ``assumption2_violations`` and ``cut_off_s`` of a run's selection cuts."""
    cuts = [Cut(t=e.t, joint=e.joint, agents=list(e.agents)) for e in events]
    violations, cut_time = 0, 0.0
    for joint in {c.joint for c in cuts}:
        since = None
        for c in (c for c in cuts if c.joint == joint):
            if c.agents and since is None:
                violations += 1
                since = c.t
            elif not c.agents and since is not None:
                cut_time += c.t - since
                since = None
        if since is not None:
            cut_time += end - since
    return {"assumption2": cuts, "assumption2_violations": violations, "cut_off_s": round(cut_time, 9)}


def summarize(results: Results, *, config_path: Optional[str] = None) -> Summary:
    """The :class:`Summary` of a set of variant results."""
    from noisesel._version import __version__

    first = next(iter(results.values()))
    cfg = first.config
    n, m = first.q.shape[1:]
    windows = phase_windows(first)
    agents, joints = focus(cfg, n, m)
    # the level noise levels are compared with, if the selection policy has one (the first variant that does)
    levels = [r.config.selection.noise_threshold(m) for r in results.values()]
    xi = next((x for x in levels if x is not None), None)
    xi_vec = None if xi is None else np.asarray(xi, dtype=float).tolist()
    honest = honest_agents(first.R_true, reference_level([r.config for r in results.values()], m),
                           {f.agent for r in results.values() for f in getattr(r.config, "faults", ())})
    variants = {}
    for name, r in results.items():
        err = r.tracking_error
        te = {}
        for wname, a, b in windows:
            mask = (r.t >= a) & ((r.t < b) if wname != "all" else (r.t <= b))
            te[wname] = _stats(err[mask])
        lim = r.effort_limit if r.effort_limit.size else np.full(m, np.inf)
        tmax = np.abs(r.tau).max(axis=0)
        crossings = [] if xi_vec is None else threshold_crossings(r.t, r.noise_level, xi_vec)
        variants[name] = VariantSummary(
            selection_kind=r.config.selection.kind, engine=r.engine, engine_note=r.engine_note,
            wall_time_s=r.wall_time, real_time_factor=r.real_time_factor,
            tracking_error=te, selection_changes=threshold_crossings(r.t, r.selection, 0.0, strict_zero=True),
            noise_level_crossings=crossings,
            false_alarms=_false_alarms(r, crossings, xi_vec),
            torque_reversals_per_s=_reversals(r).tolist(),
            s_sign_flips_per_s=_s_flips(r),
            noise_step_detection=detection_delays(r, xi_vec),
            torque_max=tmax.tolist(), effort_exceeded=(tmax > lim).tolist(),
            torque_sq_integral=_trapezoid(r.tau**2, r.t).tolist(),
            **_cut_summary(r.selection_cuts, float(r.t[-1])), **_isolation_summary(r, windows, honest))
    return Summary(
        name=cfg.name, config=config_path, created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        noisesel_version=__version__, agents=list(range(1, n + 1)), joints=list(first.joint_names),
        duration=float(first.t[-1]), sensor_period=first.sensor_period, seed=cfg.simulation.seed, xi=xi_vec,
        windows=[Window(name=w, start=a, end=b) for w, a, b in windows], focus_agent=agents[0],
        focus_agents=agents, focus_joints=joints, variants=variants,
        honest_agents=honest)


def _isolation_summary(r: SimulationResult, windows, honest: list[int]) -> dict:
    """:attr:`VariantSummary.wrongly_isolated` and :attr:`VariantSummary.isolation` of one run."""
    if r.isolated is None:
        return {}
    iso = np.asarray(r.isolated, dtype=float)                               # (T, n, m)
    rows = [a - 1 for a in honest]
    wrong = {}
    for wname, a, b in windows:
        mask = (r.t >= a) & ((r.t < b) if wname != "all" else (r.t <= b))
        wrong[wname] = float(iso[mask][:, rows].mean()) if rows and mask.any() else None
    out = []
    for f in getattr(r.config, "faults", ()):
        joints = [j - 1 for j in f.joints] if f.joints else list(range(iso.shape[2]))
        after = r.t >= f.t - 1e-12
        full = (iso[:, f.agent - 1, joints] >= 1.0).all(axis=1) & after
        hit = np.flatnonzero(full)
        out.append(Isolation(agent=f.agent, t=float(f.t), delay=float(r.t[hit[0]] - f.t) if hit.size else None,
                             share=float(full[after].mean()) if after.any() else None))
    return {"wrongly_isolated": wrong, "isolation": out}


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫ y dt over the first axis of ``y (T, ...)`` (zero for a single sample)."""
    if len(t) < 2:
        return np.zeros(y.shape[1:])
    dt = np.diff(np.asarray(t, dtype=float)).reshape(-1, *([1] * (y.ndim - 1)))
    return 0.5 * ((y[1:] + y[:-1]) * dt).sum(axis=0)


def reference_level(configs, m: int) -> Optional[np.ndarray]:
    """The level ``(m,)`` that says which agents are noisy: the first selection threshold ξ among ``configs``
    (a scenario and its variants, in order), else the first CUSUM level, else ``None``."""
    for c in configs:
        xi = c.selection.noise_threshold(m)
        if xi is not None:
            return np.asarray(xi, dtype=float)
    for c in configs:
        cusum = getattr(c.estimator, "cusum", None)
        if cusum is not None:
            return np.broadcast_to(np.asarray(cusum.level, dtype=float), (m,)).copy()
    return None


def honest_agents(R_true: np.ndarray, level: Optional[np.ndarray], faulty=()) -> list[int]:
    """The 1-based followers the network endpoint averages over: those with no fault (``faulty``, 1-based) whose
    true position variance ``R_true (P, n, m)`` (every phase or sample) never exceeds ``level`` on any joint.

    The set is the scenario's, not the variant's: a variant without a threshold (no selection, the soft
    weights) is measured on the same agents as the one with it, so that their network errors compare.
    """
    R = np.asarray(R_true, dtype=float)
    n = R.shape[1]
    over = np.zeros(n, dtype=bool) if level is None else (R > np.asarray(level)[None, None, :]).any(axis=(0, 2))
    bad = set(int(a) for a in faulty)
    return [a + 1 for a in range(n) if not over[a] and a + 1 not in bad]


def scenario_honest_agents(cfg) -> list[int]:
    """:func:`honest_agents` of a scenario config, its variants included (the sweep's planner calls it per grid
    cell, so that every variant of a cell is measured on the same agents)."""
    from noisesel.config.build import load_robot, noise_variances

    m = load_robot(cfg).nv
    n = len(cfg.graph.leader)
    configs = [cfg] + [cfg.variant(v) for v in cfg.variant_names()]
    _, R = noise_variances(cfg, n, m)
    faulty = {f.agent for c in configs for f in getattr(c, "faults", ())}
    return honest_agents(R, reference_level(configs, m), faulty)


def worst_joint(stats: ErrorStats, agents, joints) -> tuple[int, int]:
    """The 0-based ``(agent, joint)`` among ``agents × joints`` with the largest RMS error (ties: the larger max)."""
    return max(((a, j) for a in agents for j in joints), key=lambda aj: (stats.rms[aj[0]][aj[1]], stats.max[aj[0]][aj[1]]))


def selection_harm(summary: Summary, rel: float = 0.1, floor: float = 1e-3):
    """Where a variant with selection tracks worse than the one without it.

    The reference is the only variant whose selection kind is ``all-neighbors``; ``None`` when there is
    no such variant or nothing to compare with it.  Otherwise ``(reference, rows)``: one row per variant,
    window (the noise phases; ``all`` only when there is no other) and agent whose RMS error over its
    joints exceeds the reference's by more than ``rel`` (relative) and ``floor`` (rad) both.
    """
    refs = [k for k, v in summary.variants.items() if v.selection_kind == "all-neighbors"]
    if len(refs) != 1 or len(summary.variants) < 2:
        return None
    ref = refs[0]
    windows = [w.name for w in summary.windows if w.name != "all" and not is_placebo(w.name)] or ["all"]
    agent_rms = lambda st, a: float(np.sqrt(np.mean(np.square(st.rms[a]))))  # noqa: E731 (equal samples per joint)
    rows = []
    for name, v in summary.variants.items():
        if name == ref:
            continue
        for w in windows:
            st, st_ref = v.tracking_error[w], summary.variants[ref].tracking_error[w]
            for a in range(len(st.rms)):
                x, x_ref = agent_rms(st, a), agent_rms(st_ref, a)
                if x > x_ref * (1.0 + rel) and x - x_ref > floor:
                    rows.append({"variant": name, "window": w, "agent": a + 1, "rms": x, "rms_reference": x_ref})
    return ref, rows


def focus(cfg, n: int, m: int) -> tuple[list[int], list[int]]:
    """The 1-based agents and joints that figures and headline show (``output.focus``, else the defaults).

    The default agent is the one most exposed to its neighbours' noise steps:
    the largest sum, over its neighbours (over every topology phase) and
    joints, of the rises of their true variance at each step of the schedule.
    Ties go to the lowest number; without steps it is agent 2 (the paper's)
    when there are two or more agents.  The default joints are all of them.
    """
    from noisesel.config.build import build_graph, noise_variances

    f = cfg.output.focus
    joints = list(f.joints) if f.joints else list(range(1, m + 1))
    if f.agents:
        return list(f.agents), joints
    _, R = noise_variances(cfg, n, m)
    rise = np.clip(np.diff(R, axis=0), 0.0, None).sum(axis=(0, 2)) if len(R) > 1 else np.zeros(n)   # (n,)
    heard = (build_graph(cfg).adjacency > 0).any(axis=0)                                              # (n, n)
    score = heard.astype(float) @ rise
    if not np.any(score > 0):
        return [2 if n >= 2 else 1], joints
    return [int(np.argmax(score)) + 1], joints


# ---------------------------------------------------------------- writing
README = """noisesel results: {name}

config.toml              the resolved scenario (defaults filled in, overrides applied)
summary.json             numbers per variant; schema: noisesel.study.report.Summary
timeseries_<variant>.npz NumPy .npz (zip of .npy arrays), read with numpy.load(path):
    t            (T,)       time, s
    q, qd        (T, n, m)  true joint positions (rad) and velocities (rad/s)
    q_hat, qd_hat(T, n, m)  filter estimates (rad, rad/s)
    tau          (T, n, m)  the controllers' torques, N m (held until the next sample; with
                            simulation.exchange = "jacobi" each drives the plant one sample later)
    noise_level  (T, n, m)  transmitted noise levels omega (eq. 15), rad^2
    selection    (T, n, m)  selection weights diag(Omega_j) (eq. 16), 1
    isolated     (T, n, m)  the share of agent j's sound listeners that give its joint the weight 0, 1
    links        (T, n, n)  the weight receiver i gives sender j, the joints' mean, NaN where i does not
                            hear j (up to 16 agents), 1
    R_true       (T, n, m)  true position-noise variances, rad^2
    s            (T, n, m)  the controller's sliding variable (eq. 20), rad (NaN if not reported)
    q_leader, qd_leader (T, m) leader reference (rad, rad/s)
  axes: T samples every {dec} sensor period(s) of {h} s; n = {n} agents; m = {m} joints ({joints})
"""

README_FIGURES = """fig2_noise_estimate.png  estimated vs true measurement-noise variance (paper Fig. 2)
fig3_selection.png       noise levels of agent {focus}'s neighbours vs the threshold (Fig. 3)
fig4_tracking_error.png  the tracking error of agent(s) {agents} in every variant (Fig. 4)
fig5_tracking.png        joint tracking of all followers against the leader (Fig. 5)
"""


#: names a results folder may hold (what :func:`write_results` writes)
_ARTEFACTS = ("config.toml", "summary.json", "README.txt", "timeseries_*.npz", "fig*.png", "view.html", "report.html")


def is_results_folder(path: Path) -> bool:
    """Whether ``path`` is a folder written by :func:`write_results`.

    It must hold a ``README.txt`` that starts "noisesel results" and a
    ``summary.json`` that parses and names the ``noisesel_version``.
    """
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    try:
        data = json.loads((path / "summary.json").read_text(encoding="utf-8"))
        readme = (path / "README.txt").read_text(encoding="utf-8")
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "noisesel_version" in data and readme.startswith("noisesel results")


def check_out_dir(out_dir: Path, where: str = "out_dir") -> bool:
    """Check that a results folder may be written at ``out_dir``; True if it replaces earlier results.

    Allowed: nothing there yet (below folders, not files), an empty folder,
    or an earlier results folder holding only what noisesel writes.

    Raises
    ------
    ConfigError
        naming ``where`` (``--out`` on the command line) for anything else;
        nothing is touched.
    """
    from noisesel.errors import ConfigError, Problem

    out_dir = Path(out_dir)

    def refuse(msg: str) -> ConfigError:
        return ConfigError(Problem(where, f"{msg}; it was left untouched. Give a new folder, an empty one or an "
                                   "earlier noisesel results folder"))

    if out_dir.is_symlink():
        raise refuse(f"{out_dir} is a symbolic link")
    if out_dir.exists() and not out_dir.is_dir():
        raise refuse(f"{out_dir} is an existing file, not a results folder")
    if not out_dir.exists():
        for parent in out_dir.absolute().parents:
            if parent.exists():
                if not parent.is_dir():
                    raise refuse(f"{parent} is a file, so {out_dir} cannot be created")
                break
        return False
    try:
        entries = sorted(p.name for p in out_dir.iterdir())
    except OSError as exc:
        raise refuse(f"{out_dir} cannot be read ({exc.strerror})") from None
    if not entries:
        return False
    if not is_results_folder(out_dir):
        listed = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
        raise refuse(f"{out_dir} is a folder that is not empty and holds no noisesel results ({listed})")
    foreign = [e for e in entries if not any(fnmatch.fnmatchcase(e, pat) for pat in _ARTEFACTS)
               or not (out_dir / e).is_file()]
    if foreign:
        listed = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise refuse(f"{out_dir} holds earlier results but also files noisesel did not write ({listed})")
    return True


def _remove_orphans(out_dir: Path) -> None:
    """Clean up after writes whose process is gone (killed while writing); a live process's folders are
    left alone.  A ``.<out>.partial-<pid>`` folder is removed.  A ``.<out>.old-<pid>`` folder holds the
    earlier results: when the process died between its two renames, ``out_dir`` is missing and that folder
    is the only copy, so it is renamed back; otherwise it is removed."""
    for leftover in sorted(out_dir.parent.glob(f".{out_dir.name}.*-*")):
        kind, _, pid = leftover.name[len(out_dir.name) + 2:].partition("-")
        if kind not in ("partial", "old") or not pid.isdigit() or not leftover.is_dir() or leftover.is_symlink():
            continue
        if not process_gone(int(pid)):
            continue
        if kind == "old" and not (out_dir.exists() or out_dir.is_symlink()):
            os.replace(leftover, out_dir)             # the earlier results, back where they were
            continue
        shutil.rmtree(leftover, ignore_errors=True)


def write_results(results: Results, out_dir: Path, *, config_text: Optional[str] = None,
                  config_path: Optional[str] = None, figures: bool = True) -> Summary:
    """Write every artefact into ``out_dir``, atomically (see module docstring): what ``noisesel run``
    writes, from the API::

        results = noisesel.simulate(cfg)
        noisesel.write_results(results, "results/mine")      # config.toml, time series, summary, figures

    ``config_text`` is the config.toml written (default: the first result's config, with paths relative to
    ``out_dir``); ``config_path`` is recorded in summary.json.

    Raises
    ------
    ConfigError
        if ``out_dir`` is a file, or a folder other than an empty one or an
        earlier results folder (see :func:`check_out_dir`); nothing is written.
    """
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    if config_text is None:
        config_text = next(iter(results.values())).config.to_toml(relative_to=out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    _remove_orphans(out_dir)
    tmp = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        summary = summarize(results, config_path=config_path)
        (tmp / "config.toml").write_text(config_text)
        first = next(iter(results.values()))
        for name, r in results.items():
            np.savez_compressed(tmp / f"timeseries_{name}.npz", **r.arrays())
        n, m = first.q.shape[1:]
        readme = README.format(name=summary.name, dec=first.config.output.decimation, h=first.sensor_period, n=n,
                               m=m, joints=", ".join(first.joint_names))
        if figures:
            readme += README_FIGURES.format(focus=summary.focus_agent,
                                            agents=", ".join(map(str, summary.focus_agents)))
        (tmp / "README.txt").write_text(readme)
        if figures:
            from noisesel.study.plots import make_run_figures

            make_run_figures(results, tmp, summary)
        # summary last: its presence marks a complete folder
        (tmp / "summary.json").write_text(json.dumps(summary.model_dump(), indent=2))
        old = None
        if out_dir.exists() or out_dir.is_symlink():
            check_out_dir(out_dir)  # again: it may have changed while the figures were drawn
            old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def harm_line(summary) -> Optional[str]:
    """One line on whether selection raised any agent's error against the variant without selection: it starts
    with ``selection harmed no agent`` or ``harm:``; ``None`` without such a pair of variants."""
    found = selection_harm(summary)
    if found is None:
        return None
    ref, rows = found
    if not rows:
        return (f"selection harmed no agent: every agent's RMS error in every window is within 10 % "
                f"(or 1 mrad) of {ref!r} or below it")
    by_variant: dict = {}
    for r in rows:
        by_variant.setdefault(r["variant"], []).append(r)
    parts = []
    for name, rs in by_variant.items():
        agents = sorted({r["agent"] for r in rs})
        w = max(rs, key=lambda r: r["rms"] / max(r["rms_reference"], 1e-12))
        parts.append(f"{name} raised the RMS error of agent(s) {', '.join(map(str, agents))} against {ref!r} "
                     f"(worst: agent {w['agent']} over {w['window']}, {w['rms']:.3g} against "
                     f"{w['rms_reference']:.3g} rad)")
    return "harm: " + "; ".join(parts)
