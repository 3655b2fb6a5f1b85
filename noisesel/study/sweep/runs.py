"""One run of a sweep, as a worker executes it, and the store its record goes to.

A record is plain JSON: the run's status, its error if it failed, the
engine, its wall time and one flat ``metrics`` mapping (every agent and
joint, not only the focus).  The store writes each record atomically, as
``runs/<key>.json`` next to the run's resolved config ``runs/<key>.toml``,
the moment it arrives: what is on disk is always whole, and a rerun skips it
(unless it failed with an unexpected error: that run is tried again).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path
from typing import Optional

import numpy as np

from noisesel.files import remove_orphans, write_atomic

__all__ = ["execute", "metrics_of", "RunStore", "WALL_COLUMNS"]

#: columns that measure the machine rather than the model (left out of identity checks)
WALL_COLUMNS = ("wall_time_s", "real_time_factor")


def _tag(window: str) -> str:
    return window.replace(" ", "")


def metrics_of(summary) -> dict[str, float]:
    """One summary (one variant) -> ``{metric: value}``.

    - ``rms_<window>_a<i>_j<j>``, ``max_<window>_a<i>_j<j>``: |q_i - q_0| (rad) per noise phase
      window (``all``, ``0-6s``, ...), every agent and joint;
    - the study's fixed endpoints (``docs/study.md``), per window: ``rms_<window>_network``, the RMS error
      over the honest agents (``Summary.honest_agents``) and every joint, and ``rms_<window>_worst``, the
      largest RMS error of any agent-joint;
    - ``torque_max_a<i>_j<j>`` (N m) and ``effort_exceeded`` (how many agent-joints went past the limit);
    - the control cost: ``torque_sq_int_a<i>_j<j>`` (∫τ² dt, N² m² s), and over the network
      ``torque_max_network`` (the largest |τ|), ``torque_sq_int_network`` (the sum of ∫τ² dt) and
      ``reversals_per_s_network`` (the mean of the torque reversals per second);
    - ``reversals_per_s_a<i>_j<j>``: sign reversals of the torque per second (chattering), and
      ``s_flips_per_s_a<i>_j<j>``: sign changes of the sliding variable s per second;
    - ``selection_flips`` (every change of a selection weight to or from 0) and ``flips_a<i>``;
      ``first_drop_a<i>_j<j>``: when agent i's joint j was first dropped (only for those that change);
    - ``delay_a<i>_j<j>_<up|down>_<t>s``: how long ω took to cross ξ after the noise step at t
      (NaN when it never did), ``missed_detections``, and ``false_alarms`` (ω rising above ξ while the
      true variance is below it);
    - ``assumption2_violations`` (how often the selection cut a follower of a joint off from the leader)
      and ``cut_off_s`` (for how long, summed over joints);
    - ``wrongly_isolated_<window>``: the share of the honest agents' links that their sound listeners gave
      the weight 0; per faulty agent i, ``isolate_delay_a<i>`` (s from the fault until every sound listener
      dropped every faulty joint; NaN: never) and ``isolated_share_a<i>`` (the share of the time after the
      fault that they all did).
    """
    (vs,) = summary.variants.values()
    out: dict[str, float] = {}
    n, m = len(summary.agents), len(summary.joints)
    for w in summary.windows:
        stats = vs.tracking_error[w.name]
        for stat in ("rms", "max"):
            table = getattr(stats, stat)
            for a in range(n):
                for j in range(m):
                    out[f"{stat}_{_tag(w.name)}_a{a + 1}_j{j + 1}"] = table[a][j]
    honest = [a - 1 for a in (summary.honest_agents or summary.agents)]
    for w in summary.windows:
        rms = np.asarray(vs.tracking_error[w.name].rms, dtype=float)
        out[f"rms_{_tag(w.name)}_network"] = float(np.sqrt(np.mean(rms[honest] ** 2))) if honest else math.nan
        out[f"rms_{_tag(w.name)}_worst"] = float(rms.max())
    for a in range(n):
        for j in range(m):
            out[f"torque_max_a{a + 1}_j{j + 1}"] = vs.torque_max[a][j]
            if vs.torque_sq_integral:
                out[f"torque_sq_int_a{a + 1}_j{j + 1}"] = vs.torque_sq_integral[a][j]
    out["torque_max_network"] = float(np.max(vs.torque_max))
    if vs.torque_sq_integral:
        out["torque_sq_int_network"] = float(np.sum(vs.torque_sq_integral))
    if vs.torque_reversals_per_s:
        out["reversals_per_s_network"] = float(np.mean(vs.torque_reversals_per_s))
    out["effort_exceeded"] = float(sum(map(sum, vs.effort_exceeded)))
    for a in range(n):
        for j in range(m):
            out[f"reversals_per_s_a{a + 1}_j{j + 1}"] = vs.torque_reversals_per_s[a][j]
            if vs.s_sign_flips_per_s:
                out[f"s_flips_per_s_a{a + 1}_j{j + 1}"] = vs.s_sign_flips_per_s[a][j]
    flips = [0] * n
    for c in vs.selection_changes:
        flips[c.agent - 1] += len(c.down) + len(c.up)
        out[f"first_drop_a{c.agent}_j{c.joint}"] = c.down[0] if c.down else math.nan
    out["selection_flips"] = float(sum(flips))
    for a in range(n):
        out[f"flips_a{a + 1}"] = float(flips[a])
    missed = 0
    for d in vs.noise_step_detection:
        out[f"delay_a{d.agent}_j{d.joint}_{d.direction}_{d.t_step:g}s"] = math.nan if d.delay is None else d.delay
        missed += d.delay is None
    out["missed_detections"] = float(missed)
    out["false_alarms"] = float(vs.false_alarms)
    out["assumption2_violations"] = float(vs.assumption2_violations)
    out["cut_off_s"] = vs.cut_off_s
    for w, share in vs.wrongly_isolated.items():
        out[f"wrongly_isolated_{_tag(w)}"] = math.nan if share is None else share
    for iso in vs.isolation:
        if f"isolate_delay_a{iso.agent}" in out:    # an agent's first fault is the one measured
            continue
        out[f"isolate_delay_a{iso.agent}"] = math.nan if iso.delay is None else iso.delay
        out[f"isolated_share_a{iso.agent}"] = math.nan if iso.share is None else iso.share
    return out


def execute(toml_text: str, source: Optional[str]) -> dict:
    """Simulate one resolved config and return its record (a failure is a record too, not an exception)."""
    import tomllib

    from noisesel.config.loading import parse_config
    from noisesel.errors import DivergenceError
    from noisesel.sim.scenario import simulate
    from noisesel.study.report import summarize

    t0 = time.perf_counter()
    cfg = parse_config(tomllib.loads(toml_text), source=source, check=False)
    rec: dict = {"status": "ok", "error": "", "engine": "", "seed": cfg.simulation.seed, "metrics": {},
                 "focus_agents": [], "focus_joints": []}
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # kept in the record, not printed by the worker
            warnings.simplefilter("always")
            summary = summarize(simulate(cfg))
    except DivergenceError as exc:
        rec.update(status="diverged", error=str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad run must not end a sweep of hundreds; it is recorded
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    else:
        (vs,) = summary.variants.values()
        rec.update(engine=vs.engine, metrics=metrics_of(summary), focus_agents=summary.focus_agents,
                   focus_joints=summary.focus_joints, real_time_factor=vs.real_time_factor)
    rec["warnings"] = sorted({str(w.message) for w in caught})
    rec["wall_time_s"] = time.perf_counter() - t0
    rec.setdefault("real_time_factor", math.nan)
    return rec


class RunStore:
    """``DIR/runs/<key>.json`` (the record) and ``<key>.toml`` (the config), one pair per run."""

    def __init__(self, out_dir: Path):
        self.dir = Path(out_dir) / "runs"
        self.dir.mkdir(parents=True, exist_ok=True)
        # a sweep killed while writing a record (or a table) leaves a hidden partial file; clean up after it
        remove_orphans(self.dir)
        remove_orphans(Path(out_dir))

    def has(self, key: str) -> bool:
        """A record is on disk (whatever its status)."""
        return (self.dir / f"{key}.json").is_file()

    def done(self, key: str) -> bool:
        """A record is on disk and final: ``ok`` or ``diverged``.  A ``failed`` run (an unexpected
        exception, perhaps of an environment since fixed) is run again by the next sweep."""
        if not self.has(key):
            return False
        try:
            return self.load(key).get("status") in ("ok", "diverged")
        except (OSError, ValueError):
            return False

    def load(self, key: str) -> dict:
        return json.loads((self.dir / f"{key}.json").read_text())

    def save_config(self, key: str, toml_text: str) -> None:
        p = self.dir / f"{key}.toml"
        if not p.is_file():
            write_atomic(p, toml_text)

    def save(self, key: str, record: dict) -> None:
        write_atomic(self.dir / f"{key}.json", json.dumps(record, indent=1, allow_nan=True))
