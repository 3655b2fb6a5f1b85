"""Measure the test tiers of this checkout and write docs/data/test_tiers.json.

    .venv/bin/python docs/examples/measure_tests.py            # the fast tier (about a minute)
    .venv/bin/python docs/examples/measure_tests.py --full     # and the whole suite (about 7 minutes)

Each tier runs as the README's command does (pytest's own settings: two xdist workers); the JSON keeps the
counts pytest prints and the wall time, with the commit and the machine's cores.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def tier(args: list[str]) -> dict:
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else ""
    counts = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|skipped|errors?|deselected)", last)}
    return {"command": "python -m pytest -q " + " ".join(args), "exit_status": res.returncode,
            "summary": last.strip("= "), "counts": counts, "wall_s": round(wall, 1)}


def main() -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    out = {"date": time.strftime("%Y-%m-%d"), "commit": commit, "cpus": os.cpu_count(),
           "fast": tier(["-m", "not slow"])}
    if "--full" in sys.argv:
        out["full"] = tier([])
    dest = ROOT / "docs" / "data" / "test_tiers.json"
    dest.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
