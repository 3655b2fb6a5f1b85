"""Table-driven: every file of tests/data/bad_configs gives exit 2, one clear message, no traceback, no results.

Each file's first line says what the message must contain: ``# expect: <text>``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from noisesel.cli import app

from .conftest import ROOT

CORPUS = sorted((ROOT / "tests" / "data" / "bad_configs").glob("*.toml"))
runner = CliRunner()


def _expect(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path.name
    return first[len("# expect: "):]


def test_the_corpus_is_large_enough():
    assert len(CORPUS) >= 20


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_validate_rejects_with_a_clear_message(path):
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 2, res.output
    assert _expect(path) in " ".join(res.output.split()), res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_run_rejects_and_writes_nothing(path, tmp_path):
    out = tmp_path / "results"
    res = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert _expect(path) in " ".join(res.output.split())
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_console_script_exits_2_without_traceback(tmp_path):
    path = CORPUS[0]
    proc = subprocess.run([sys.executable, "-m", "noisesel.cli", "run", str(path), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and path.name in proc.stderr


def test_good_configs_validate():
    for cfg in sorted((ROOT / "configs").glob("*.toml")):
        res = runner.invoke(app, ["validate", str(cfg)])
        assert res.exit_code == 0, (cfg, res.output)


def test_each_file_gives_exactly_its_problems():
    """The whole problem list of every corpus file: only real problems, each once (no repeats per variant).

    ``problems.json`` holds the reviewed lists (``<root>`` stands for the checkout).
    """
    import json

    from noisesel.config import load_config
    from noisesel.errors import ConfigError

    expected = json.loads((ROOT / "tests" / "data" / "bad_configs" / "problems.json").read_text())
    assert sorted(expected) == [p.name for p in CORPUS]
    root = str(ROOT.resolve())
    for path in CORPUS:
        with pytest.raises(ConfigError) as exc:
            load_config(path)
        got = [[p.where.replace(root, "<root>"), p.message.replace(root, "<root>")] for p in exc.value.problems]
        if path.name.startswith("01_"):   # the TOML parser's message names the file by its relative path
            got = [[w.split("/")[-1], m] for w, m in got]
            expected[path.name] = [[w.split("/")[-1], m] for w, m in expected[path.name]]
        assert got == expected[path.name], path.name
        wheres = [w for w, _ in got]
        assert len(wheres) == len(set(wheres)), f"{path.name}: a problem is repeated: {wheres}"
