"""Lines of 16 arms on the defaults over several seeds: the issue-28 cases of neighbor_acceleration.py.

    python docs/examples/line16_seeds.py          (about three minutes)

writes ``docs/data/line16_seeds.json``: for the xArm7, Panda and UR5 lines of 16 (follower 2's noise steps up
at 2 s, 6 s runs), seeds 1-4, the worst agent-joint error and the RMS over the last second, and the largest
torque over the URDF limit.  The test ``tests/test_arms.py::test_lines_and_rings_of_arms_run_on_the_defaults``
reads its bounds from the spread measured here.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "examples"))

import neighbor_acceleration as na  # noqa: E402


def main() -> None:
    cases = {f"{lab['robot']}-{lab['topology']}-{lab['n']}": (cfg, lab) for cfg, lab in na.arm_cases(False)}
    rows = []
    for key in ("xarm7-line-16", "panda-line-16", "ur5-line-16"):
        for seed in (1, 2, 3, 4):
            cfg, lab = cases[key]
            cfg = copy.deepcopy(cfg)
            cfg["simulation"]["seed"] = seed
            row = na.measure(cfg, lab)
            rows.append({"case": key, "seed": seed, **{k: row.get(k) for k in
                                                      ("diverged", "repairs", "max_last_s", "rms_last_s",
                                                       "effort_ratio")}})
            print(rows[-1], flush=True)
    out = ROOT / "docs" / "data" / "line16_seeds.json"
    out.write_text(json.dumps({"command": "python docs/examples/line16_seeds.py", "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
