"""`noisesel run`: artefacts, schema, atomic writes, overrides and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from noisesel.cli import app
from noisesel.study.report import Summary

from .conftest import CONFIGS

PAPER = str(CONFIGS / "paper.toml")
runner = CliRunner()


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "paper"
    res = runner.invoke(app, ["run", PAPER, "--out", str(out), "--set", "simulation.duration=2.0",
                              "--set", "output.decimation=2"])
    assert res.exit_code == 0, res.output
    return out, res.output


def test_run_writes_every_artefact(short_run):
    out, output = short_run
    names = {p.name for p in out.iterdir()}
    assert names == {"config.toml", "summary.json", "README.txt", "timeseries_with-selection.npz",
                     "timeseries_without-selection.npz", "fig2_noise_estimate.png", "fig3_selection.png",
                     "fig4_tracking_error.png", "fig5_tracking.png"}
    assert "results:" in output and "real-time factor" in output


def test_summary_matches_its_schema(short_run):
    out, _ = short_run
    data = json.loads((out / "summary.json").read_text())
    s = Summary.model_validate(data)
    assert set(s.variants) == {"with-selection", "without-selection"}
    assert [w.name for w in s.windows] == ["all", "0-2 s"] or [w.name for w in s.windows] == ["all"]
    v = s.variants["with-selection"]
    assert np.array(v.tracking_error["all"].max).shape == (4, 3)
    assert v.real_time_factor > 0


def test_timeseries_are_readable_with_numpy_alone(short_run):
    out, _ = short_run
    code = ("import numpy as np, sys; d = np.load(sys.argv[1]); "
            "print(d['t'].shape[0], d['q'].shape, d['q_leader'].shape)")
    proc = subprocess.run([sys.executable, "-c", code, str(out / "timeseries_with-selection.npz")],
                          capture_output=True, text=True, check=True)
    assert proc.stdout.split()[0] == "1001"  # 2 s at 1 ms, every 2nd sample


def test_resolved_config_reproduces_the_overrides(short_run):
    from noisesel.config import load_config

    out, _ = short_run
    text = (out / "config.toml").read_text()
    assert "duration = 2.0" in text and "decimation = 2" in text
    again = load_config(out / "config.toml")  # the URDF path was rewritten relative to the results
    assert again.simulation.duration == 2.0 and again.variant_names() == ["with-selection", "without-selection"]


def test_interrupted_run_leaves_no_complete_looking_folder(tmp_path, monkeypatch):
    from noisesel.sim import scenario as sim

    calls = {"n": 0}
    original = sim.Scenario.run

    def interrupt_second(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, *a, **k)

    monkeypatch.setattr(sim.Scenario, "run", interrupt_second)
    out = tmp_path / "paper"
    res = runner.invoke(app, ["run", PAPER, "--out", str(out), "--set", "simulation.duration=0.05"])
    assert res.exit_code == 130
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_sigterm_during_a_run_exits_143_and_leaves_nothing(tmp_path):
    """A SIGTERM while the scenario runs: the message, exit 128 + 15, no traceback, no results folder and no
    hidden partial one."""
    import signal
    import time

    out = tmp_path / "paper"
    proc = subprocess.Popen([sys.executable, "-m", "noisesel.cli", "run", PAPER, "--out", str(out), "--no-figures",
                             "--set", "simulation.duration=120", "--set", "simulation.engine=python"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)  # past the imports and the checks, inside the (Python engine's, minutes-long) run
    if proc.poll() is not None:
        pytest.skip(f"the run ended before the signal (exit {proc.returncode})")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "terminated: no results were written" in " ".join(err.split()) and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


def test_failure_while_writing_leaves_nothing(tmp_path, monkeypatch):
    from noisesel.study import plots

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "make_run_figures", boom)
    out = tmp_path / "paper"
    res = runner.invoke(app, ["run", PAPER, "--out", str(out), "--set", "simulation.duration=0.05"])
    assert res.exit_code != 0
    assert list(tmp_path.iterdir()) == []


def test_rerun_replaces_a_previous_folder(tmp_path):
    out = tmp_path / "paper"
    for dur in ("0.05", "0.1"):
        res = runner.invoke(app, ["run", PAPER, "--out", str(out), "--no-figures", "--set",
                                  f"simulation.duration={dur}"])
        assert res.exit_code == 0, res.output
    assert json.loads((out / "summary.json").read_text())["duration"] == pytest.approx(0.1)
    assert [p.name for p in tmp_path.iterdir()] == ["paper"]


@pytest.mark.parametrize("args,match", [
    (["--set", "controller.kappa=-1"], "controller.kappa"),
    (["--set", "controller.kapa=1"], "did you mean 'kappa'"),
    (["--set", "nonsense"], "expected key=value"),
    (["--variant", "with-selecton"], "did you mean 'with-selection'"),
])
def test_bad_overrides_exit_2(tmp_path, args, match):
    res = runner.invoke(app, ["run", PAPER, "--out", str(tmp_path / "x"), *args])
    assert res.exit_code == 2, res.output
    assert match in res.output
    assert not (tmp_path / "x").exists()


def test_seed_option_and_single_variant(tmp_path):
    out = tmp_path / "s"
    res = runner.invoke(app, ["run", PAPER, "--out", str(out), "--seed", "7", "--variant", "without-selection",
                              "--no-figures", "--set", "simulation.duration=0.05"])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["seed"] == 7 and list(s["variants"]) == ["without-selection"]


def test_bad_config_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((CONFIGS / "paper.toml").read_text().replace('n = 4 ', 'n = "four" '))
    proc = subprocess.run([sys.executable, "-m", "noisesel.cli", "run", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "graph.n" in proc.stderr
    assert not (tmp_path / "o").exists()
