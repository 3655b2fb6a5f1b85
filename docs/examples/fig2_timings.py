"""Fig. 2's adaptation times over seeds: docs/reproduction.md, Fig. 2.

    python docs/examples/fig2_timings.py

Runs configs/fig2_noise_step.toml (agent 2's R steps from 0.01 to 0.1 rad² at 4 s; one variant per estimator
memory) for its own seed and for seeds 1-32, and writes docs/data/fig2_timings.json: per variant, the delay
until agent 2's joint-1 estimate first exceeds the midpoint 0.055 rad² (the number `noisesel figures` prints for
the config's seed), and its median, minimum and maximum over the 32 seeds (null: some seed never crossed within the run).  About two minutes.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "data" / "fig2_timings.json"


def main() -> None:
    import noisesel
    from noisesel.study.estimation_figures import fig2_step

    warnings.simplefilter("ignore")
    cfg = noisesel.load_config(ROOT / "configs" / "fig2_noise_step.toml")
    own = fig2_step(cfg)
    out = {"config": "configs/fig2_noise_step.toml", "level_rad2": 0.055, "t_step_s": 4.0,
           "config_seed": int(cfg.simulation.seed),
           "config_seed_delay_s": {k: own.crossing_delay(k, 4.0, 0.055) for k in own.estimates}, "seeds": "1-32"}
    per: dict[str, list[float]] = {k: [] for k in own.estimates}
    for seed in range(1, 33):
        res = fig2_step(noisesel.with_overrides(cfg, {"simulation.seed": seed}))
        for k in per:
            per[k].append(res.crossing_delay(k, 4.0, 0.055))
    finite = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731 (JSON has no infinity: never crossed)
    out["config_seed_delay_s"] = {k: finite(v) for k, v in out["config_seed_delay_s"].items()}
    out["over_seeds"] = {k: {"median_s": finite(np.median(v)), "min_s": finite(np.min(v)),
                             "max_s": finite(np.max(v)), "never": int(np.sum(~np.isfinite(v)))}
                         for k, v in per.items()}
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
