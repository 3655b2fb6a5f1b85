"""The README's Quickstart and .ci/run must not drift apart."""

from __future__ import annotations

import re

from .conftest import ROOT


def _ci_test_command() -> str:
    text = (ROOT / ".ci" / "run").read_text()
    m = re.search(r"^TEST_COMMAND='(.+)'$", text, flags=re.M)
    assert m, ".ci/run defines TEST_COMMAND"
    return m.group(1)


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    assert _ci_test_command() in readme.splitlines()


def test_quickstart_has_exactly_two_setup_commands():
    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    setup = [ln for ln in quick.splitlines() if ln.startswith("python3 -m venv")]
    assert len(setup) == 2
    assert "noisesel run configs/paper.toml" in setup[0]
    assert setup[1] == _ci_test_command()
