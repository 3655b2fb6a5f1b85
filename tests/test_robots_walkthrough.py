"""docs/robots.md, "Bring your own arm": the commands work as written, and the docs quote the shipped files."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from noisesel.cli import app

from .conftest import CONFIGS, ROOT

runner = CliRunner()
DOC = (ROOT / "docs" / "robots.md").read_text()


def test_the_walkthrough_quotes_the_shipped_urdf_and_config():
    assert (ROOT / "urdf" / "planar_2link.urdf").read_text().strip() in DOC
    assert (CONFIGS / "planar_ring.toml").read_text().strip() in DOC


def test_robots_lists_the_hand_written_arm():
    res = runner.invoke(app, ["robots", str(ROOT / "urdf" / "planar_2link.urdf")])
    assert res.exit_code == 0, res.output
    assert "shoulder" in res.output and "elbow" in res.output


def test_validate_as_written(monkeypatch):
    monkeypatch.chdir(ROOT)
    res = runner.invoke(app, ["validate", "configs/planar_ring.toml"])
    assert res.exit_code == 0, res.output
    assert " ".join(res.output.split()) in " ".join(DOC.split())


@pytest.mark.slow
def test_run_export_and_cosim_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["run", str(CONFIGS / "planar_ring.toml")])
    assert res.exit_code == 0, res.output
    out = tmp_path / "results" / "planar_ring"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["focus_agents"] == [2] and (out / "fig4_tracking_error.png").is_file()
    # the improvement the walk-through quotes: agent 2's RMS after the step, with against without selection
    rms = {v: summary["variants"][v]["tracking_error"]["1.5-4 s"]["rms"][1] for v in summary["variants"]}
    assert all(a < 0.5 * b for a, b in zip(rms["with-selection"], rms["without-selection"])), rms
    for agent in range(1, 6):
        res = runner.invoke(app, ["export-fmu", str(CONFIGS / "planar_ring.toml"), "--agent", str(agent),
                                  "--out", "fmus/"])
        assert res.exit_code == 0 and "validated" in res.output, res.output
    res = runner.invoke(app, ["cosim", str(CONFIGS / "planar_ring.toml"), "--fmu-dir", "fmus/", "--variant",
                              "with-selection", "--set", "simulation.duration=0.1", "--no-figures"])
    assert res.exit_code == 0, res.output
