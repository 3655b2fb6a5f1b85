"""What a sweep runs: the grid × seeds × variants, each run one resolved config with a content key.

Everything here happens before any simulation starts, so that a wrong grid
key, a value that fails validation or an absurd size is reported at once,
with the grid cell named.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from noisesel.errors import ConfigError, Problem

__all__ = ["MAX_SEEDS", "MAX_RUNS", "Run", "Plan", "parse_seeds", "parse_grid", "make_plan", "cell_label"]

#: most seeds one sweep may run (a typo such as 1-10000000 is refused, not started)
MAX_SEEDS = 10_000
#: most runs one sweep may hold (grid cells x seeds x variants)
MAX_RUNS = 100_000


def parse_seeds(text: str) -> list[int]:
    """``"1-5"``, ``"1,3,7"`` or ``"2-4,9"`` -> a list of seeds (non-negative, no repeats).

    Raises
    ------
    ConfigError
        naming ``--seeds``, for anything else: an empty list or item, a word,
        a negative seed, a descending range, a seed listed twice or more than
        :data:`MAX_SEEDS` seeds.
    """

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


def _split_values(raw: str) -> list[str]:
    """``raw`` split at the commas outside brackets, braces and quotes; a comment or a line break outside
    quotes, or an unbalanced bracket, is an error (the values are read one by one, never spliced into TOML)."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(raw):
        if quote:
            if ch == quote and raw[i - 1] != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"an unmatched {ch!r}")
        elif ch in "#\n\r":
            raise ValueError(f"{'a comment' if ch == '#' else 'a line break'} outside quotes")
        elif ch == "," and depth == 0:
            parts.append(raw[start:i])
            start = i + 1
    if quote or depth:
        raise ValueError("an unclosed quote or bracket")
    return parts + [raw[start:]]


def _grid_values(raw: str) -> list:
    """``0.1,0.2`` -> [0.1, 0.2]; each value is a TOML value (number, array, quoted text), else a bare word
    of letters, digits and ``_ . + -`` read as text (``connectivity-preserving``)."""
    import re

    try:
        parts = _split_values(raw)
    except ValueError as exc:
        raise ConfigError(Problem("--grid", f"{raw[:60]!r}: {exc}")) from None
    out = []
    for part in (p.strip() for p in parts):
        try:
            doc = tomllib.loads(f"v = {part}")
        except (tomllib.TOMLDecodeError, RecursionError):
            doc = None
        if doc is not None and set(doc) == {"v"}:
            out.append(doc["v"])
        elif re.fullmatch(r"[A-Za-z0-9_.+-]*", part):
            out.append(part)
        else:
            raise ConfigError(Problem("--grid", f"{part[:60]!r} is neither a TOML value nor a bare word"))
    return out


def parse_grid(items: list[str]) -> dict[str, list]:
    """``["selection.xi=0.1,0.2", ...]`` -> ``{"selection.xi": [0.1, 0.2]}`` (keys checked later)."""
    grid: dict[str, list] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(Problem("--grid", f"expected KEY=V1,V2,..., got {item!r}"))
        key, raw = (s.strip() for s in item.split("=", 1))
        if not key or any(not part.strip() for part in key.split(".")):
            raise ConfigError(Problem("--grid", f"{item!r}: the key must be a dotted config path such as "
                                      "selection.xi"))
        if key in grid:
            raise ConfigError(Problem("--grid", f"{key!r} is given twice; list all its values in one --grid"))
        if key == "simulation.seed":
            raise ConfigError(Problem("--grid", "the seed is not a grid key; use --seeds"))
        values = _grid_values(raw) if raw else []
        if any(v == "" for v in values) or not values:
            raise ConfigError(Problem("--grid", f"{item!r} has an empty value"))
        dup = next((v for i, v in enumerate(values) if v in values[:i]), None)
        if dup is not None:
            raise ConfigError(Problem("--grid", f"{key}: the value {dup!r} is listed twice"))
        grid[key] = values
    return grid


def cell_label(cell: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in cell.items()) or "(no grid)"


@dataclass(frozen=True)
class Run:
    """One simulation: a grid cell, a seed and a variant, resolved to one config."""

    key: str                  #: content hash of the resolved config (seed included) and the noisesel version
    cell: dict[str, Any]      #: grid key -> value
    seed: int
    variant: str
    toml: str                 #: the resolved config (no variants), for the worker
    source: Optional[str]     #: the config file relative paths resolve from
    #: the cell's honest agents (``report.scenario_honest_agents``): every variant's network endpoint is over these
    honest: tuple[int, ...] = ()


@dataclass
class Plan:
    config: str
    seeds: list[int]
    grid: dict[str, list]
    sets: dict[str, Any]
    variants: list[str]
    runs: list[Run] = field(default_factory=list)

    def unique(self) -> dict[str, Run]:
        """One run per key (two grid cells may resolve to the same config)."""
        out: dict[str, Run] = {}
        for r in self.runs:
            out.setdefault(r.key, r)
        return out

    def manifest(self) -> dict:
        return {"config": self.config, "seeds": self.seeds, "grid": self.grid, "sets": self.sets,
                "variants": self.variants,
                "runs": [{"key": r.key, "cell": r.cell, "seed": r.seed, "variant": r.variant,
                          "honest": list(r.honest)} for r in self.runs]}


def _content_key(cfg, version: str) -> str:
    """A hash of what determines a run's numbers: the config without its output section, with
    the URDF's content in place of its path, and the noisesel version."""
    data = cfg.model_dump(mode="json", exclude_none=True)
    data.pop("output", None)
    data.pop("name", None)
    urdf = data.get("robot", {}).get("urdf")
    if urdf is not None:
        p = Path(urdf) if Path(urdf).is_absolute() else cfg.base_dir / urdf
        data["robot"]["urdf"] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else urdf
    data["robot"].pop("threads", None)  # results do not depend on it
    text = json.dumps({"config": data, "noisesel": version}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def make_plan(config_path: str | Path, seeds: list[int], grid: Optional[dict[str, list]] = None,
              sets: Optional[dict[str, Any]] = None, variants: Optional[list[str]] = None) -> Plan:
    """Every run of a sweep, each config validated (errors name the grid cell), before any work.

    Pinocchio's and the native core's threads are pinned to 1 per run
    (``robot.threads = 1``): the workers already use the cores.
    """
    from noisesel._version import __version__
    from noisesel.config.loading import load_config, with_overrides
    from noisesel.sim.scenario import _variant_config
    from noisesel.study.report import scenario_honest_agents

    grid = dict(grid or {})
    sets = dict(sets or {})
    bad = [k for k in grid if k in sets]
    if bad:
        raise ConfigError(Problem("--grid", f"{bad[0]!r} is both a --grid key and a --set key"))
    base = load_config(config_path)
    if sets:
        base = with_overrides(base, sets)
    names = list(variants) if variants else (base.variant_names() or ["base"])
    for v in names:
        if v != "base" or base.variant_names():
            base.variant(v)  # unknown names fail now
    n_cells = 1
    for vals in grid.values():
        n_cells *= len(vals)
    total = n_cells * len(seeds) * len(names)
    if total > MAX_RUNS:
        raise ConfigError(Problem("--grid", f"{n_cells} grid cells x {len(seeds)} seeds x {len(names)} variants = "
                                  f"{total} runs, more than {MAX_RUNS}; split the sweep"))
    import tomli_w

    source = str(base.source) if base.source else None
    plan = Plan(config=str(config_path), seeds=list(seeds), grid=grid, sets=sets, variants=names)
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        cell = dict(zip(keys, combo))
        try:
            cfg = with_overrides(base, {**cell, "robot.threads": 1})
            vcfgs = {v: _variant_config(cfg, v) for v in names}
            honest = tuple(scenario_honest_agents(cfg))
        except ConfigError as exc:
            raise exc.with_source(f"{config_path}, grid cell {cell_label(cell)}") from None
        for v, vcfg in vcfgs.items():
            data = tomllib.loads(vcfg.to_toml())
            urdf = data["robot"].get("urdf")
            if urdf is not None and not Path(urdf).is_absolute():  # the saved copy runs from any folder
                data["robot"]["urdf"] = str((vcfg.base_dir / urdf).resolve())
            for seed in seeds:
                data["simulation"]["seed"] = seed
                plan.runs.append(Run(key=_content_key(_seeded(vcfg, seed), __version__), cell=cell, seed=seed,
                                     variant=v, toml=tomli_w.dumps(data), source=source, honest=honest))
    return plan


def _seeded(cfg, seed: int):
    return cfg.model_copy(update={"simulation": cfg.simulation.model_copy(update={"seed": seed})})


def cell_honest(config_path: str | Path, sets: dict, cells: list[dict]) -> dict[str, tuple[int, ...]]:
    """The honest agents of each grid cell (``report.scenario_honest_agents``), keyed by the cell's JSON (sorted
    keys), as :func:`make_plan` finds them."""
    from noisesel.config.loading import load_config, with_overrides
    from noisesel.study.report import scenario_honest_agents

    base = load_config(config_path)
    if sets:
        base = with_overrides(base, sets)
    out: dict[str, tuple[int, ...]] = {}
    for cell in cells:
        key = json.dumps(cell, sort_keys=True)
        if key not in out:
            out[key] = tuple(scenario_honest_agents(with_overrides(base, {**cell, "robot.threads": 1})))
    return out
