"""The benchmark harness runs end to end (its numbers are reported, never asserted)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from noisesel.cli import app


@pytest.mark.slow
def test_bench_quick_writes_every_section(tmp_path):
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(app, ["bench", "--quick", "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    for key in ("aba", "paper", "components", "scaling", "robots", "memory", "system", "native"):
        assert data[key], key
    assert {r["engine"] for r in data["system"]} == {"in-process (native)", "libcosim (SSP)"}
    assert {r["integrator"] for r in data["paper"]} == {"rk4", "heun", "euler"}
    assert all(r["rtf"] > 0 for r in data["paper"])
    native = {r["scenario"]: r for r in data["native"]}
    for r in native.values():  # the share of the bound: the median of paired timings, and their range
        assert 0 < r["share_min"] <= r["share_of_bound"] <= r["share_max"], r
    # the bound counts the paper step's calls: 4 agents, 2 Heun stages of 2m + 1 ABAs (2m sigma points,
    # one at the mean for M^-1's workspace), 2m + 1 RNEAs and one M^-1 each (shared q), 4 RK4 plant ABAs,
    # one RNEA for the torque
    paper = native["paper, with selection"]
    assert (paper["abas_per_step"], paper["rneas_per_step"], paper["minvs_per_step"]) == (72, 60, 8)
