"""Rebuild ``paper_reference_2s.npz``: the pre-optimisation engine (commit d43e8fe) on today's noise streams.

    python tests/data/make_paper_reference.py        (from the repository's top folder; about a minute)

That engine drew its noise with numpy generators; here it is fed the counter-based streams that every engine
now draws (``noisesel/native/streams.hpp``): the unit measurement noise of seed 1 and the initial positions,
computed by the installed package.  It runs from a temporary git worktree, in a venv that sees this venv's
packages but not its editable noisesel, so the reference stays an independent, plain-numpy implementation.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OLD = "d43e8fe"
OLD_RUN = r'''
import sys
import numpy as np
import noisesel, noisesel.sim as S
fed = np.load(sys.argv[1])
class Fed:  # the old _Stream, fed the new unit noise (the reference has no process noise)
    def __init__(self, seed, purpose, n, d):
        assert purpose == S.STREAM_MEASUREMENT
        self.z, self.i = fed["z"], 0
    def next(self):
        self.i += 1
        return self.z[self.i - 1]
S._Stream = Fed
S.Scenario.initial_positions = lambda self: fed["q0"].copy()
cfg = noisesel.config.with_overrides(noisesel.config.load_config("configs/paper.toml"),
                                     {"simulation.duration": 2.0, "output.decimation": 10})
out = {}
for variant in ("with-selection", "without-selection"):
    r = S.Scenario(cfg.variant(variant)).run(variant=variant)
    out.update({f"{variant}/{k}": getattr(r, k) for k in ("t", "q", "tau", "noise_level")})
np.savez_compressed(sys.argv[2], **out)
'''


def main() -> None:
    import noisesel
    from noisesel.sim.scenario import Scenario
    from noisesel.sim.streams import noise_source

    cfg = noisesel.with_overrides(noisesel.load_config(ROOT / "configs" / "paper.toml"), {"simulation.duration": 2.0})
    sc = Scenario(cfg.variant("with-selection"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        np.savez(tmp / "fed.npz", z=noise_source(cfg.simulation.seed, sc.n, 2 * sc.m).table(0, sc.steps + 2),
                 q0=sc.initial_positions())
        tree, venv = tmp / "old", tmp / "venv"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(tree), OLD], check=True)
        try:
            subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
            site = next(venv.glob("lib/python*/site-packages"))
            here = next(p for p in map(Path, sys.path) if (p / "cmeel_pth.py").exists() or (p / "numpy").is_dir())
            (site / "a_old.pth").write_text(f"{tree}\n")
            (site / "b_deps.pth").write_text(f"{here}\n")
            (site / "c_cmeel.pth").write_text("import cmeel_pth\n")
            (tmp / "run_old.py").write_text(OLD_RUN)
            subprocess.run([str(venv / "bin" / "python"), str(tmp / "run_old.py"), str(tmp / "fed.npz"),
                            str(ROOT / "tests" / "data" / "paper_reference_2s.npz")], cwd=tree, check=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=True)
    print("wrote tests/data/paper_reference_2s.npz")


if __name__ == "__main__":
    main()
