"""Does feeding the neighbours' estimated accelerations forward (eq. 21) help or harm, graph by graph?

    .venv/bin/python docs/examples/neighbor_acceleration.py [--quick] [--out docs/data/neighbor_acceleration.json]

Part 1, the sweep behind the default of ``controller.neighbor_acceleration``: Phantom Omnis on a line,
a ring, a star and the complete graph, n = 4 ... 64 (5: an odd ring), only follower 1 hearing the leader (the complete
graph of four: the paper's b), noise-free and with R = 0.01 rad² on every sensor (the paper's level),
each with the term ("estimate") and without it ("none").  Part 2, the arms on their defaults: a line
and a ring of 4 and 16 Omnis, UR5s, Pandas and xarm7s, nothing set but the robot, the graph, the
leader's pose and a noise step on follower 2 (6 s), so ``neighbor_acceleration`` is whatever the library
derives from the graph.

Each run records: whether and when it diverged, the covariance repairs, the largest torque against the
URDF's effort limit, the graph's chatter gain 1/(1 + λ_min(D⁻¹A)) (noisesel.model.graph.chatter_gain), and
the tracking error over the last second (RMS and max over agents and joints).  The JSON is what
docs/theory.md and docs/robots.md cite; it takes about ten minutes on two cores (``--quick``: n ≤ 8).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OMNI = {"urdf": str(ROOT / "urdf" / "phantom_omni.urdf"), "gravity": 9.8}
PAPER_LEADER = {"kind": "sinusoid", "offset": [0.0, 1.0, -1.6], "amplitude": ["-pi/5", 0.0, 0.0],
                "frequency": "pi/3"}
#: robot section and the leader's centre pose of the arms of part 2 (away from singularities)
ARMS = {
    "omni": (OMNI, [0.0, 1.0, -1.6]),
    "ur5": ({"name": "ur5"}, [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]),
    "panda": ({"name": "panda", "locked_joints": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}},
              [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
    "xarm7": ({"name": "xarm7"}, [0.0, -0.3, 0.0, 0.6, 0.0, 0.9, 0.0]),
}


def leader_links(topology: str, n: int) -> list[float]:
    b = [0.0] * n
    b[0] = 1.0
    if topology == "complete" and n == 4:
        b[3] = 1.0                                              # the paper's b = [1 0 0 1]
    return b


def measure(cfg_dict: dict, label: dict) -> dict:
    """Run one config; the row of the table (never raises on a divergence)."""
    import warnings

    from noisesel.config import parse_config
    from noisesel.errors import DivergenceError
    from noisesel.model.graph import chatter_gain
    from noisesel.sim.scenario import Scenario

    cfg = parse_config(cfg_dict)
    scenario = Scenario(cfg)
    row = dict(label, neighbor_acceleration=cfg.controller.neighbor_acceleration_for(scenario.graph),
               chatter_gain=round(float(chatter_gain(scenario.graph)), 3))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            r = scenario.run()
        except DivergenceError as exc:
            ev = getattr(exc, "events", ())
            row.update(diverged=True, message=str(exc).splitlines()[0],
                       repairs=int(sum(getattr(e, "count", 1) for e in ev)))
            return row
    late = r.t >= r.t[-1] - 1.0
    err = r.tracking_error[late]
    limit = np.asarray(r.effort_limit, dtype=float)
    ratio = (np.abs(r.tau).max(axis=(0, 1)) / limit).max() if limit.size and np.all(limit > 0) else float("nan")
    row.update(diverged=False, repairs=int(sum(e.count for e in r.numerical_events)),
               effort_ratio=round(float(ratio), 3), rms_last_s=float(np.sqrt(np.mean(err ** 2))),
               max_last_s=float(np.abs(err).max()), wall_s=round(time.perf_counter() - t0, 1))
    return row


def sweep_cases(quick: bool):
    sizes = (4, 5, 8) if quick else (4, 5, 8, 16, 32, 64)
    for topology in ("line", "ring", "star", "complete"):
        for n in sizes:
            if topology == "complete" and n > 16:
                continue
            for noise in ("free", "noisy"):
                for ff in ("estimate", "none"):
                    cfg = {"robot": OMNI, "graph": {"topology": topology, "n": n, "leader": leader_links(topology, n)},
                           "leader": PAPER_LEADER,
                           "noise": {"schedule": [{"t": 0.0, "R": 0.0 if noise == "free" else 0.01}]},
                           "selection": {"kind": "all-neighbors"},
                           "controller": {"neighbor_acceleration": ff},
                           "simulation": {"duration": 8.0, "seed": 1}, "output": {"figures": False}}
                    yield cfg, {"part": "sweep", "robot": "omni", "topology": topology, "n": n, "noise": noise,
                                "setting": ff}


def arm_cases(quick: bool):
    for arm, (robot, pose) in ARMS.items():
        for topology in ("line", "ring"):
            for n in ((4,) if quick else (4, 16)):
                R1 = [1e-4] * n
                R1[1] = 0.05                                     # follower 2 degrades at 2 s
                cfg = {"robot": robot, "graph": {"topology": topology, "n": n, "leader": leader_links(topology, n)},
                       "leader": {"kind": "sinusoid", "offset": pose, "amplitude": 0.2, "frequency": 0.8},
                       "noise": {"schedule": [{"t": 0.0, "R": 1e-4}, {"t": 2.0, "R": R1}]},
                       "simulation": {"duration": 6.0, "seed": 1}, "output": {"figures": False}}
                yield cfg, {"part": "arms", "robot": arm, "topology": topology, "n": n, "noise": "step",
                            "setting": "default"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "docs" / "data" / "neighbor_acceleration.json"))
    ap.add_argument("--only", choices=("sweep", "arms"))
    args = ap.parse_args()
    cases = []
    if args.only in (None, "sweep"):
        cases += list(sweep_cases(args.quick))
    if args.only in (None, "arms"):
        cases += list(arm_cases(args.quick))
    rows = []
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        futures = [pool.submit(measure, cfg, label) for cfg, label in cases]
        for i, f in enumerate(futures, 1):
            row = f.result()
            rows.append(row)
            state = ("diverged" if row["diverged"] else
                     f"rms {row['rms_last_s']:.3g} max {row['max_last_s']:.3g} rad, effort ×{row['effort_ratio']}")
            print(f"[{i}/{len(cases)}] {row['robot']} {row['topology']} n={row['n']} {row['noise']} "
                  f"{row['setting']}→{row['neighbor_acceleration']} (gain {row['chatter_gain']}): {state}, "
                  f"{row['repairs']} repairs", flush=True)
    out = Path(args.out)
    old = json.loads(out.read_text())["rows"] if out.exists() and args.only else []
    keep = [r for r in old if r["part"] != args.only]
    out.write_text(json.dumps({"command": "python docs/examples/neighbor_acceleration.py"
                               + (" --quick" if args.quick else ""), "rows": keep + rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
