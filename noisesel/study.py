"""Monte-Carlo over seeds: the numbers behind docs/reproduction.md.

``noisesel sweep CONFIG --seeds 1-5 [--set key=value ...]`` runs every
variant of the scenario for each seed (no files written) and aggregates the
focus agent's tracking errors per noise phase and the estimator's detection
delays.  Seeds run in parallel processes (``--jobs``).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Optional

import numpy as np

__all__ = ["MAX_SEEDS", "parse_seeds", "run_seed", "sweep", "aggregate"]


#: most seeds one sweep may run (a typo such as 1-10000000 is refused, not started)
MAX_SEEDS = 10_000


def parse_seeds(text: str) -> list[int]:
    """``"1-5"``, ``"1,3,7"`` or ``"2-4,9"`` -> a list of seeds (non-negative, no repeats).

    Raises
    ------
    ConfigError
        naming ``--seeds``, for anything else: an empty list or item, a word,
        a negative seed, a descending range, a seed listed twice or more than
        :data:`MAX_SEEDS` seeds.
    """
    from .errors import ConfigError, Problem

    def bad(msg: str) -> ConfigError:
        return ConfigError(Problem("--seeds", f"{msg}; give seeds as '1-5', '1,3,7' or '2-4,9' "
                                   "(non-negative integers)"))

    def number(s: str, item: str) -> int:
        s = s.strip()
        if not s:
            raise bad(f"{item!r} is missing a number")
        if s.startswith("-"):
            raise bad(f"{item!r}: seeds are non-negative integers")
        if not (s.isascii() and s.isdigit()):  # refuses '1.5', '1e3', '+3', '0x10', words
            raise bad(f"{item!r} is not a seed")
        return int(s)

    if not text.strip():
        raise bad("no seeds given")
    out: list[int] = []
    seen: set[int] = set()
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise bad(f"empty item in {text!r}")
        if item.startswith("-"):
            raise bad(f"{item!r}: seeds are non-negative integers")
        if "-" in item:
            a_text, b_text = item.split("-", 1)
            a, b = number(a_text, item), number(b_text, item)
            if b < a:
                raise bad(f"range {item!r} runs backwards; write {b}-{a}")
            block = range(a, b + 1)
        else:
            a = number(item, item)
            block = range(a, a + 1)
        if len(out) + len(block) > MAX_SEEDS:
            raise bad(f"more than {MAX_SEEDS} seeds")
        twice = next((s for s in block if s in seen), None)
        if twice is not None:
            raise bad(f"seed {twice} is listed twice")
        out += block
        seen.update(block)
    return out


def run_seed(config_path: str, overrides: dict[str, Any], seed: int) -> dict:
    """Run every variant for one seed and return the summary as a plain dict."""
    from .config import load_config, with_overrides
    from .report import summarize
    from .sim import simulate

    cfg = with_overrides(load_config(config_path), {**overrides, "simulation.seed": seed})
    return summarize(simulate(cfg), config_path=config_path).model_dump()


def sweep(config_path: str | Path, seeds: list[int], overrides: Optional[dict] = None, jobs: int = 1,
          on_done=None) -> list[dict]:
    """Summaries of one run per seed (in seed order)."""
    overrides = overrides or {}
    if jobs <= 1:
        out = []
        for s in seeds:
            out.append(run_seed(str(config_path), overrides, s))
            if on_done:
                on_done(s)
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futs = {s: pool.submit(run_seed, str(config_path), overrides, s) for s in seeds}
        out = []
        for s in seeds:
            out.append(futs[s].result())
            if on_done:
                on_done(s)
        return out


def aggregate(summaries: list[dict]) -> dict:
    """Mean, min and max over seeds of the focus agent's errors and the detection delays."""
    first = summaries[0]
    focus = first["focus_agent"] - 1
    joints = [j - 1 for j in first.get("focus_joints", range(1, len(first["joints"]) + 1))]
    out: dict = {"seeds": [s["seed"] for s in summaries], "focus_agent": first["focus_agent"], "variants": {}}
    for vname in first["variants"]:
        rows = {}
        for w in first["windows"]:
            for stat in ("max", "rms"):
                for j in joints:
                    vals = np.array([s["variants"][vname]["tracking_error"][w["name"]][stat][focus][j]
                                     for s in summaries])
                    rows[f"{w['name']}|{stat}|j{j + 1}"] = {"mean": float(vals.mean()), "min": float(vals.min()),
                                                           "max": float(vals.max())}
        det: dict[str, list] = {}
        for s in summaries:
            for d in s["variants"][vname]["noise_step_detection"]:
                key = f"agent {d['agent']} joint {d['joint']} {d['direction']} at {d['t_step']:g} s"
                det.setdefault(key, []).append(d["delay"])
        deselect: dict[str, list] = {}
        for s in summaries:
            for c in s["variants"][vname]["selection_changes"]:
                key = f"agent {c['agent']} joint {c['joint']}"
                deselect.setdefault(key, []).append(c["down"])
        rtf = [s["variants"][vname]["real_time_factor"] for s in summaries]
        out["variants"][vname] = {
            "errors": rows,
            "detection_delay_s": {k: {"max": (None if any(v is None for v in vals) else float(max(vals))),
                                      "mean": (None if any(v is None for v in vals) else float(np.mean(vals))),
                                      "missed": sum(v is None for v in vals)}
                                  for k, vals in det.items()},
            "deselection_times_s": deselect,
            "real_time_factor_median": float(np.median(rtf)),
        }
    return out
