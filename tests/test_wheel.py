"""The tooling works from a built wheel, installed (not editable) into a fresh venv, run from another folder.

``pip wheel .`` compiles the native core; the wheel is then installed and run
with no compiler on PATH (only the venv's own ``bin``), as on a machine
without one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import CONFIGS, ROOT


def _run(cmd, cwd, **kw):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """``pip wheel .``, then ``pip install --no-deps`` of that wheel into a new venv; yields (venv bin, a work
    folder).

    The wheel's dependencies are this test run's own (pip resolved them from the same pyproject.toml): a
    ``.pth`` file appends their folder after the new venv's own site-packages and runs cmeel's path hook,
    but not the editable install's hook, so ``noisesel`` is the wheel's.  Installing the ~850 MB of
    dependencies again took about 150 s of the suite and tests pip, not the wheel; README command 1
    installs them from scratch.
    """
    import sysconfig

    tmp = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp / "dist"), str(ROOT)], tmp)
    wheel = next((tmp / "dist").glob("noisesel-*.whl"))
    assert "py3-none-any" not in wheel.name, "the wheel must carry the compiled core"
    _run([sys.executable, "-m", "venv", str(tmp / "venv")], tmp)
    bin_ = tmp / "venv" / "bin"
    _run([str(bin_ / "pip"), "install", "--quiet", "--no-deps", str(wheel)], tmp, env=_env(bin_))
    site = Path(_run([str(bin_ / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     tmp, env=_env(bin_)).stdout.strip())
    deps = Path(sysconfig.get_paths()["purelib"])
    (site / "noisesel_test_deps.pth").write_text(f"{deps}\nimport cmeel_pth\n")
    # the compiled core and the FMU library find Pinocchio through RUNPATH $ORIGIN/../../cmeel.prefix/lib
    (site / "cmeel.prefix").symlink_to(deps / "cmeel.prefix", target_is_directory=True)
    work = tmp / "elsewhere"
    work.mkdir()
    return bin_, work


def _env(bin_: Path | None = None):
    """The environment of a machine without a compiler: PATH is only the venv's bin."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "CC", "CXX")}
    env["NUMBA_CACHE_DIR"] = str(Path(env.get("TMPDIR", "/tmp")) / "noisesel-wheel-numba")
    if bin_ is not None:
        env["PATH"] = str(bin_)
    return env


@pytest.mark.slow
def test_no_compiler_is_visible_and_the_native_core_runs(wheel_venv):
    import shutil

    bin_, work = wheel_venv
    for cc in ("gcc", "g++", "cc", "c++", "clang"):  # (the pin wheel brings a cmake of its own; no compiler)
        assert shutil.which(cc, path=str(bin_)) is None, cc
    code = ("import noisesel; from noisesel.sim.scenario import Scenario; import noisesel.resources as r; "
            "cfg = noisesel.with_overrides(noisesel.load_config(r.shipped_config('paper')).variant('with-selection'), "
            "{'simulation.duration': 0.2}); res = Scenario(cfg).run(); print(res.engine, res.q.shape)")
    out = _run([str(bin_ / "python"), "-c", code], work, env=_env(bin_))
    assert out.stdout.split()[0] == "native", out.stdout


@pytest.mark.slow
def test_the_installed_package_is_the_wheel_not_the_checkout(wheel_venv):
    bin_, work = wheel_venv
    out = _run([str(bin_ / "python"), "-c", "import noisesel, noisesel.resources as r; "
                "print(noisesel.__file__); print(r.shipped_config('paper')); print(r.omni_urdf())"], work,
               env=_env(bin_))
    for line in out.stdout.split():
        assert str(ROOT) not in line and "site-packages" in line, out.stdout


@pytest.mark.slow
def test_bench_from_the_wheel(wheel_venv):
    """The harness finds its scenarios in the wheel and times the FMU (the whole quick bench runs in
    test_bench.py)."""
    bin_, work = wheel_venv
    _run([str(bin_ / "noisesel"), "bench", "--quick", "--only", "fmu", "--json", "bench.json"], work, env=_env(bin_))
    data = json.loads((work / "bench.json").read_text())
    assert data["fmu"]


@pytest.mark.slow
def test_figures_from_the_wheel(wheel_venv):
    bin_, work = wheel_venv
    _run([str(bin_ / "noisesel"), "figures", "--out", "figs"], work, env=_env(bin_))
    assert (work / "figs" / "fig1_iw_density.png").is_file() and (work / "figs" / "fig2_variance_step.png").is_file()


@pytest.mark.slow
def test_run_a_config_by_path_from_the_wheel(wheel_venv):
    bin_, work = wheel_venv
    _run([str(bin_ / "noisesel"), "run", str(CONFIGS / "paper.toml"), "--set", "simulation.duration=1.0",
          "--out", "paper"], work, env=_env(bin_))
    summary = json.loads((work / "paper" / "summary.json").read_text())
    assert set(summary["variants"]) == {"with-selection", "without-selection"}
    assert (work / "paper" / "fig4_tracking_error.png").is_file()


@pytest.mark.slow
def test_a_native_fmu_from_the_wheel(wheel_venv):
    """The wheel carries the FMU library; its export bundles the libraries of the wheel's pin."""
    import zipfile

    bin_, work = wheel_venv
    out = _run([str(bin_ / "noisesel"), "export-fmu", str(CONFIGS / "paper.toml"), "--agent", "2", "--out",
                "f2.fmu"], work, env=_env(bin_))
    assert "native" in out.stdout, out.stdout
    names = zipfile.ZipFile(work / "f2.fmu").namelist()
    assert "binaries/linux64/noisesel_follower2.so" in names and any("libpinocchio" in n for n in names)
