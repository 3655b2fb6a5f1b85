"""The 3D page's size and write time for the paper run and a 6-UR5 ring of 15 s, and the faults sweep's report
(docs/view.md).

    python docs/examples/view_sizes.py     # about 2 min; writes docs/data/view_sizes.json

Each run is simulated first (not timed), then `noisesel view` writes its page; the time is the page's alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CASES = {
    "paper": ["configs/paper.toml"],
    "ur5-ring-6-15s": ["configs/ur5_ring.toml", "--set", "simulation.duration=15"],
}


def main() -> dict:
    exe = str(Path(sys.executable).with_name("noisesel"))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in CASES.items():
            res = Path(tmp) / name
            subprocess.run([exe, "run", *args, "--no-figures", "--out", str(res)], cwd=ROOT, check=True,
                           capture_output=True)
            t0 = time.perf_counter()
            subprocess.run([exe, "view", str(res), "--out", str(res / "view.html")], cwd=ROOT, check=True,
                           capture_output=True)
            out[name] = {"command": " ".join(["noisesel", "run", *args]), "write_s": round(time.perf_counter() - t0, 2),
                         "bytes": (res / "view.html").stat().st_size}
        t0 = time.perf_counter()
        report = Path(tmp) / "faults-report.html"
        subprocess.run([exe, "report", "docs/data/studies/faults", "--out", str(report)], cwd=ROOT, check=True,
                       capture_output=True)
        out["report-of-studies-faults"] = {"command": "noisesel report docs/data/studies/faults",
                                           "write_s": round(time.perf_counter() - t0, 2),
                                           "bytes": report.stat().st_size}
    return out


if __name__ == "__main__":
    result = main()
    (ROOT / "docs" / "data" / "view_sizes.json").write_text(json.dumps(
        {"what": "the size of `noisesel view`'s page and the wall time of the command that writes it (process "
                 "start included), per run; and the same for `noisesel report` of a sweep", "command": "python docs/examples/view_sizes.py", "runs": result},
        indent=1) + "\n")
    print(json.dumps(result, indent=1))
