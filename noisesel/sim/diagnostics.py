"""What a person reads when a run goes wrong: grouped numerical warnings and divergence advice.

A filter that repairs its covariance may do so hundreds of times.  The
simulator records every :class:`~noisesel.errors.NumericalWarning` of a run
with :class:`capture_numerical` and reports one :class:`NumericalEvent` per
agent and kind of event (how many, first and last time).  When a run
diverges, :func:`advice` lists the settings that usually cause it, with the
values the config has: the core's (initial positions, sensor period) and
every component's own (:meth:`noisesel.components.base.Component.advice`).
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np

from noisesel.components.base import PRIOR_RISK_RATIO, Advice, value_range
from noisesel.errors import NumericalWarning, SelectionWarning

__all__ = ["NumericalEvent", "capture_numerical", "Advice", "advice", "risks", "value_range", "PRIOR_RISK_RATIO",
           "divergence_advice", "torque_hint", "warning_lines"]

@dataclass(frozen=True)
class NumericalEvent:
    """Every numerical warning of one kind for one agent in a run."""

    agent: Optional[int]
    event: str
    count: int
    first_t: Optional[float]
    last_t: Optional[float]

    def first(self) -> str:
        """The first occurrence: ``agent 3: filter covariance lost positive definiteness (repaired) at t = 0.006 s``."""
        who = f"agent {self.agent}: " if self.agent is not None else ""
        when = "" if self.first_t is None else f" at t = {self.first_t:.4g} s"
        return f"{who}{self.event}{when}"

    def line(self) -> str:
        """One line: ``agent 3: filter covariance lost positive definiteness (repaired), 12 times, t = 6 ms … 20 ms``."""
        who = f"agent {self.agent}: " if self.agent is not None else ""
        times = "" if self.first_t is None else (
            f" at t = {self.first_t:.4g} s" if self.count == 1 or self.last_t == self.first_t
            else f", first at t = {self.first_t:.4g} s, last at {self.last_t:.4g} s")
        count = "once" if self.count == 1 else f"{self.count} times"
        return f"{who}{self.event}, {count}{times}"


class capture_numerical:
    """Record the :class:`NumericalWarning` s of a block, grouped; other warnings pass through unchanged.

    ``events`` (after the block, or at any time inside it): the groups, ordered
    by their first occurrence.
    """

    def __enter__(self) -> "capture_numerical":
        self._ctx = warnings.catch_warnings(record=True)
        self._records = self._ctx.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc) -> bool:
        records = list(self._records)
        self._ctx.__exit__(*exc)
        self._others = [r for r in records if not issubclass(r.category, NumericalWarning)]
        self._numerical = [r.message for r in records if issubclass(r.category, NumericalWarning)]
        for r in self._others:  # not ours to group: let them through as they came
            warnings.warn_explicit(r.message, r.category, r.filename, r.lineno, source=r.source)
        return False

    @property
    def events(self) -> tuple[NumericalEvent, ...]:
        msgs = getattr(self, "_numerical", None)
        if msgs is None:
            msgs = [r.message for r in self._records if issubclass(r.category, NumericalWarning)]
        groups: dict[tuple, list] = {}
        for w in msgs:
            key = (getattr(w, "agent", None), getattr(w, "event", str(w)))
            groups.setdefault(key, []).append(getattr(w, "t", None))
        out = []
        for (agent, event), ts in groups.items():
            known = [t for t in ts if t is not None]
            out.append(NumericalEvent(agent, event, len(ts), min(known) if known else None,
                                      max(known) if known else None))
        return tuple(sorted(out, key=lambda e: (e.first_t if e.first_t is not None else np.inf,
                                                e.agent or 0)))


def _core_advice(cfg, robot) -> list[Advice]:
    out: list[Advice] = []
    lo, hi = robot.limits.lower, robot.limits.upper
    finite = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    init = cfg.simulation.initial_position
    if init is None:
        out.append(Advice("simulation.initial_position", "unset: every joint starts at the leader's initial "
                          "position ± 0.2 rad (within the URDF limits)"))
    else:
        a = np.asarray(init, dtype=float)
        span = np.where(finite, (a[:, 1] - a[:, 0]) / np.where(finite, hi - lo, 1.0), 0.0)
        wide = [robot.joint_names[k] for k in np.flatnonzero(span > 0.5)]
        outside = [robot.joint_names[k] for k in np.flatnonzero(finite & ((a[:, 0] < lo) | (a[:, 1] > hi)))]
        widest = float(span.max()) if span.size else 0.0
        # a wide spread is the paper's own choice and runs (configs/paper.toml); only leaving the limits is risky
        msg = (f"goes beyond the URDF limits of {', '.join(outside)}: followers start where the arm cannot be; "
               "keep it within `noisesel robots` limits" if outside else
               f"spans up to {widest:.0%} of a joint's URDF range ({', '.join(wide)}): the followers start far "
               "from each other and from the leader, and the first torques are large" if wide else
               f"spans at most {widest:.0%} of a joint's URDF range")
        out.append(Advice("simulation.initial_position", msg, risky=bool(outside)))
    cores = os.cpu_count() or 1
    if cfg.robot.threads is not None and cfg.robot.threads > cores:
        out.append(Advice("robot.threads", f"{cfg.robot.threads} threads on a machine with {cores} core(s): capped "
                          f"at {cores}", risky=True))
    out.append(Advice("noise.sensor_period", f"h = {cfg.noise.sensor_period:g} s: the filter and the controller "
                      "update once per period; a longer one makes the moment ODEs stiffer"))
    return out


def advice(cfg, robot=None) -> list[Advice]:
    """Every robustness-relevant setting of ``cfg``, with its value (components' own advice included)."""
    from noisesel.components.registry import GROUPS
    from noisesel.config.build import build_graph, check_context, load_robot

    robot = robot if robot is not None else load_robot(cfg)
    try:
        graph = build_graph(cfg)
    except Exception:  # advice must never fail: it is printed when something already went wrong
        graph = None
    ctx = check_context(cfg, robot, len(cfg.graph.leader), graph)
    out = []
    for section in GROUPS:
        comp = getattr(cfg, section)
        try:
            found = comp.advice(ctx)
        except Exception:  # pragma: no cover - a plugin's advice must not hide the error being reported
            found = []
        out += [Advice(f"{section}.{a.where}" if a.where else section, a.message, a.risky) for a in found]
    return out + _core_advice(cfg, robot)


def risks(cfg, robot=None) -> list[Advice]:
    """The settings of :func:`advice` that look risky (``noisesel validate`` warns about them)."""
    return [a for a in advice(cfg, robot) if a.risky]


#: settings by how often they were the cause of a divergence in the measured runs (lower: more often)
LIKELY_CAUSES = {"controller.neighbor_acceleration": 0, "estimator.prior_scale": 1, "selection.kind": 2}


def torque_hint(cfg, exc) -> Optional[str]:
    """The failing agent's joint with the largest torque against its URDF limit when the run diverged."""
    tau, hit = getattr(exc, "torque", None), re.search(r"agent (\d+)", str(exc))
    if tau is None or hit is None:
        return None
    try:
        from noisesel.config.build import load_robot

        robot = load_robot(cfg)
        a = int(hit.group(1)) - 1
        row = np.abs(np.asarray(tau, dtype=float)[a])
        lim = np.asarray(robot.limits.effort, dtype=float)
        ratio = np.where(np.isfinite(lim) & (lim > 0), row / np.where(lim > 0, lim, 1.0), 0.0)
        j = int(np.argmax(ratio)) if np.any(ratio > 0) else int(np.argmax(row))
    except Exception:  # the hint must never hide the divergence being reported
        return None
    if not np.isfinite(row[j]):
        return f"  then agent {a + 1}'s joint {j + 1} ({robot.joint_names[j]}) had a torque that is not finite"
    of = f", {ratio[j]:.2g}× its URDF limit" if ratio[j] > 0 else ""
    return (f"  then agent {a + 1}'s largest torque against its limit was joint {j + 1} ({robot.joint_names[j]}): "
            f"{row[j]:.3g} N m{of}")


def divergence_advice(cfg, exc) -> str:
    """What happened first, and the settings that usually cause a divergence, with this config's values."""
    lines = []
    events = getattr(exc, "events", ())
    if events:
        first = events[0]
        more = sum(e.count for e in events) - 1
        lines.append(f"  first symptom: {first.first()}" + (f" (then {more} more numerical warning(s))" if more else ""))
    else:
        lines.append("  first symptom: the divergence itself (no numerical warning before it)")
    cut = next((c for c in getattr(exc, "selection_cuts", ()) if c.agents), None)
    if cut is not None:
        lines.append(f"  before it, the selection cut follower(s) {list(cut.agents)} of joint {cut.joint} off from "
                     f"the leader at t = {cut.t:g} s (Assumption 2 on the selected graph); "
                     "selection.kind = \"connectivity-preserving\" never drops such a link")
    variant = getattr(exc, "variant", None)
    hint = torque_hint(cfg.variant(variant) if variant in cfg.variant_names() else cfg, exc)
    if hint:
        lines.append(hint)
    try:
        vcfg = cfg.variant(variant) if variant in cfg.variant_names() else cfg
        # the risky ones first; among them the causes the conformance runs saw (docs/theory.md: every divergence
        # of docs/data/neighbor_acceleration.json is the feedforward on a sparse graph), then each list's order
        items = sorted(advice(vcfg), key=lambda a: (not a.risky, LIKELY_CAUSES.get(a.where, len(LIKELY_CAUSES))))
    except Exception:  # the advice must never hide the divergence being reported
        items = []
    if items:
        where = f"variant {variant!r}" if variant in cfg.variant_names() else "this config"
        lines.append(f"  settings that usually cause it, in {where}" + (", the risky ones first:" if any(
            a.risky for a in items) else ":"))
        lines += [f"    - {a}" + ("  <- risky" if a.risky else "") for a in items]
    lines.append("  see docs/robots.md, 'Bring your own arm', for what each setting does")
    return "\n".join(lines)


def warning_lines(messages) -> tuple[list[str], int, int]:
    """The lines a person reads for a run's warnings (``warnings.WarningMessage.message`` objects, in order):
    one per warning, the same Assumption 2 cut on several joints folded into one ("of joint(s) 1, 2, 3");
    with the number of numerical events and of their groups."""
    numerical = [w for w in messages if isinstance(w, NumericalWarning)]
    lines: dict[str, list[int]] = {}          # message (joint left out) -> joints, in order of arrival
    for w in messages:
        text = str(w)
        if isinstance(w, SelectionWarning):
            key = re.sub(r"of joint \d+ ", "of joint(s) {} ", text, count=1)
            if key != text:
                lines.setdefault(key, []).append(w.joint)
                continue
        lines.setdefault(text, [])
    out = []
    for text, joints in lines.items():
        if joints:
            text = (text.replace("joint(s) {}", f"joint {joints[0]}") if len(joints) == 1 else
                    text.replace("{}", ", ".join(map(str, joints))))
        out.append(text)
    return out, sum(getattr(w, "count", 1) for w in numerical), len(numerical)
