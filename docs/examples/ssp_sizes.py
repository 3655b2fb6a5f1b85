"""The paper's SSP archive for several durations and both FMI versions: its size and the time to export it.

    python docs/examples/ssp_sizes.py

writes ``docs/data/ssp_sizes.json``.  Each export is ``noisesel export-ssp configs/paper.toml --set
simulation.duration=D [--fmi 3]`` in its own process (so each pays the library's compression once, as a
user's command does), timed from process start to exit; the archive's bytes and its largest entries.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "data" / "ssp_sizes.json"


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for fmi in (2, 3):
            for duration in (3, 15, 60, 600):
                path = Path(tmp) / f"paper_{duration}_{fmi}.ssp"
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-c", "from noisesel.cli import main; main()", "export-ssp",
                                str(ROOT / "configs" / "paper.toml"), "--set", f"simulation.duration={duration}",
                                "--fmi", str(fmi), "--out", str(path)], check=True, capture_output=True)
                wall = time.perf_counter() - t0
                with zipfile.ZipFile(path) as z:
                    fmus = [i for i in z.infolist() if i.filename.endswith(".fmu")]
                    with z.open(fmus[0]) as fh, zipfile.ZipFile(fh) as inner:
                        parts = sorted(((i.filename, i.compress_size) for i in inner.infolist()),
                                       key=lambda x: -x[1])[:3]
                rows.append({"fmi": fmi, "duration_s": duration, "bytes": path.stat().st_size, "fmus": len(fmus),
                             "export_s": round(wall, 2), "largest_entries_of_one_fmu": parts})
                print(f"FMI {fmi}, {duration:4d} s: {path.stat().st_size / 1e6:.1f} MB, {wall:.1f} s")
    OUT.write_text(json.dumps({"command": "python docs/examples/ssp_sizes.py", "machine": platform.machine(),
                               "note": "export time from process start to exit; the machine may have been busy",
                               "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
