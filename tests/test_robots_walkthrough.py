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


def _xarm7_line(tmp_path):
    """The walk-through's xArm7 line, written where the doc says, from the doc's own TOML block."""
    section = DOC.split("## Walk-through: a line of four xArm7s, from nothing", 1)[1]
    toml = section.split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "xarm7_line.toml").write_text(toml)
    return section


def test_the_xarm7_line_validates_as_written(tmp_path, monkeypatch):
    section = _xarm7_line(tmp_path)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["validate", "xarm7_line.toml"])
    assert res.exit_code == 0, res.output
    quoted = section.split("$ noisesel validate xarm7_line.toml\n", 1)[1].split("```", 1)[0]
    assert " ".join(res.output.split()) == " ".join(quoted.split())


@pytest.mark.slow
def test_the_xarm7_line_runs_on_the_defaults_as_written(tmp_path, monkeypatch):
    """No repair and no torque warning; the cut, the harm line and the worst agent-joint the doc quotes."""
    section = _xarm7_line(tmp_path)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["run", "xarm7_line.toml", "--no-figures"])
    assert res.exit_code == 0, res.output
    out = " ".join(res.output.split())
    quoted = section.split("$ noisesel run xarm7_line.toml\n", 1)[1].split("```", 1)[0].split("\n...\n")
    for line in quoted:
        assert " ".join(line.split()) in out, line
    assert "numerical warning" not in out and "effort limit" not in out
    summary = json.loads((tmp_path / "results" / "xarm7_line" / "summary.json").read_text())
    te = summary["variants"]["with-selection"]["tracking_error"]["2-4 s"]
    assert max(map(max, te["max"])) > 0.1          # the drift of followers 3 and 4 (0.18; 0.013 without)
    res = runner.invoke(app, ["run", "xarm7_line.toml", "--no-figures", "--set",
                              "selection.kind=connectivity-preserving", "--out", "fixed"])
    assert res.exit_code == 0 and "selection harmed no agent" in res.output, res.output
