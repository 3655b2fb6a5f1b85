"""Table-driven: every bad command-line input gives exit 2, a message naming the option or field, no traceback,
and leaves every file as it was.

Each case runs in an empty working directory holding the user's ``notes.txt``.
The slow work (simulate, co-simulate, sweep, FMU build, figures, benchmarks)
is replaced by a function that fails the test, so a bad input must be refused
before any of it starts.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from noisesel.cli import app
from noisesel.errors import ConfigError

from .conftest import CONFIGS, ROOT, shipped_configs

PAPER = str(CONFIGS / "paper.toml")
NOTES = "my notes, not to be lost\n"
runner = CliRunner()


def _text(output: str) -> str:
    """The output as one line, without rich's panel borders."""
    for ch in "│╭╮╰╯─":
        output = output.replace(ch, " ")
    return " ".join(output.split())


def _snapshot(root: Path) -> dict:
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            p = Path(dirpath) / d
            out[str(p.relative_to(root))] = "link" if p.is_symlink() else "dir"
        for f in filenames:
            p = Path(dirpath) / f
            out[str(p.relative_to(root))] = ("link", os.readlink(p)) if p.is_symlink() else p.read_bytes()
    return out


def _fail(*a, **k):
    raise AssertionError("a refused input must be refused before this work starts")


@pytest.fixture
def guarded(tmp_path, monkeypatch):
    """Working directory tmp_path with the user's notes.txt; the slow work fails the test."""
    from pythonfmu import FmuBuilder

    from noisesel import benchmarks
    from noisesel.fmu import master as cosim
    from noisesel.sim import scenario as sim
    from noisesel.study import estimation_figures, sweep

    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text(NOTES)
    monkeypatch.setattr(sim, "simulate", _fail)
    monkeypatch.setattr(cosim, "cosimulate", _fail)
    monkeypatch.setattr(sweep, "run_plan", _fail)
    monkeypatch.setattr(sweep, "open_client", _fail)
    monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(_fail))
    monkeypatch.setattr(estimation_figures, "make_estimation_figures", _fail)
    monkeypatch.setattr(benchmarks, "run_all", _fail)
    return tmp_path


def _config_with_output_dir(folder: Path, out_dir: str) -> Path:
    """A copy of paper.toml in ``folder`` whose output.dir is ``out_dir``."""
    text = (CONFIGS / "paper.toml").read_text()
    text = text.replace('"../urdf/phantom_omni.urdf"', json.dumps(str(ROOT / "urdf" / "phantom_omni.urdf")))
    text = text.replace("[output]\n", f"[output]\ndir = {json.dumps(out_dir)}\n")
    path = folder / "scenario.toml"
    path.write_text(text)
    return path


def _setup_results_with_foreign_file(root: Path) -> None:
    d = root / "earlier"
    d.mkdir()
    (d / "summary.json").write_text(json.dumps({"noisesel_version": "0.1"}))
    (d / "README.txt").write_text("noisesel results: paper\n")
    (d / "my_analysis.py").write_text("print('mine')\n")


def _setup_fake_results_folder(root: Path) -> None:
    d = root / "fake"
    d.mkdir()
    (d / "summary.json").write_text("not json")
    (d / "README.txt").write_text("noisesel results: paper\n")


SETUPS = {
    "folder": lambda r: (r / "folder").mkdir(),
    "data": lambda r: ((r / "data").mkdir(), (r / "data" / "raw.csv").write_text("1,2\n")),
    "earlier": _setup_results_with_foreign_file,
    "fake": _setup_fake_results_folder,
    "link": lambda r: ((r / "target").mkdir(), (r / "link").symlink_to(r / "target")),
    "fmu_text": lambda r: (r / "notes.fmu").write_text(NOTES),
    "fmu_dir": lambda r: (r / "x.fmu").mkdir(),
    "default_out_file": lambda r: ((r / "results").mkdir(), (r / "results" / "paper").write_text(NOTES)),
    "output_dir_file": lambda r: _config_with_output_dir(r, "notes.txt"),
    "output_dir_data": lambda r: ((r / "data").mkdir(), (r / "data" / "raw.csv").write_text("1,2\n"),
                                  _config_with_output_dir(r, "data")),
    "cosim_output_dir": lambda r: ((r / "data-cosim").mkdir(), (r / "data-cosim" / "raw.csv").write_text("x"),
                                   _config_with_output_dir(r, "data")),
    "empty_fmus": lambda r: (r / "fmus").mkdir(),
    "old_json_dir": lambda r: (r / "out.json").mkdir(),
}

# (command line with {C} for paper.toml and {S} for the scenario copy, text the message must contain, setup)
CASES = [
    # run
    ("run {C} --seed -3", "--seed", None),
    ("run {C} --seed abc", "--seed", None),
    ("run {C} --set simulation.seed=-3", "simulation.seed", None),
    ("run {C} --set simulation.seed=1.5", "simulation.seed", None),
    ("run {C} --set simulation.duration=1e9", "simulation.duration", None),
    ("run {C} --set simulation.duration=1e9", "GiB", None),
    ("run {C} --set noise.sensor_period=1e-9", "noise.sensor_period", None),
    ("run {C} --set noise.sensor_period=1e-9", "output.decimation", None),
    ("run {C} --set simulation.duration=-1", "simulation.duration", None),
    ("run {C} --set output.decimation=0", "output.decimation", None),
    ("run {C} --set controller.kappa=-1", "controller.kappa", None),
    ("run {C} --set controller.kapa=1", "did you mean 'kappa'", None),
    ("run {C} --set nonsense", "--set", None),
    ("run {C} --set =3", "--set", None),
    ("run {C} --set simulation..duration=3", "--set", None),
    ("run {C} --set simulation=3", "simulation", None),
    ("run {C} --variant nosuch", "simulation.variants", None),
    ("run {C} --variant with-selecton", "did you mean 'with-selection'", None),
    ("run nowhere.toml", "nowhere.toml", None),
    ("run notes.txt", "notes.txt", None),
    ("run . ", "is a folder", None),
    ("run {C} --out notes.txt", "--out", None),
    ("run {C} --out notes.txt/results", "--out", None),
    ("run {C} --out .", "--out", None),
    ("run {C} --out data", "--out", "data"),
    ("run {C} --out earlier", "my_analysis.py", "earlier"),
    ("run {C} --out fake", "--out", "fake"),
    ("run {C} --out link", "--out", "link"),
    ("run {C}", "--out (default results/paper)", "default_out_file"),
    ("run {S}", "output.dir", "output_dir_file"),
    ("run {S}", "output.dir", "output_dir_data"),
    # sweep
    ("sweep {C} --seeds 5-1", "--seeds", None),
    ("sweep {C} --seeds abc", "--seeds", None),
    ("sweep {C} --seeds 1-2,x", "--seeds", None),
    ("sweep {C} --seeds=-3", "--seeds", None),
    ("sweep {C} --seeds 1--3", "non-negative", None),
    ("sweep {C} --seeds 1,,2", "--seeds", None),
    ("sweep {C} --seeds=", "--seeds", None),
    ("sweep {C} --seeds 1-3,2", "seed 2 is listed twice", None),
    ("sweep {C} --seeds 1.5", "--seeds", None),
    ("sweep {C} --seeds 0-99999", "--seeds", None),
    ("sweep {C} --workers 0", "--workers", None),
    ("sweep {C} --seeds 1 --out notes.txt", "--out", None),
    ("sweep {C} --seeds 1 --out notes.txt/s", "--out", None),
    ("sweep {C} --seeds 1 --out .", "holds no sweep", None),
    ("sweep {C} --seeds 1 --grid controller.kapa=4,8", "controller.kapa", None),
    ("sweep {C} --seeds 1 --grid controller.kappa=4,-1", "grid cell controller.kappa=-1", None),
    ("sweep {C} --seeds 1 --grid controller.kappa", "--grid", None),
    ("sweep {C} --seeds 1 --grid controller.kappa=", "--grid", None),
    ("sweep {C} --seeds 1 --grid controller.kappa=4,4", "listed twice", None),
    ("sweep {C} --seeds 1 --grid simulation.seed=1,2", "--seeds", None),
    ("sweep {C} --seeds 1 --grid controller.kappa=4 --grid controller.kappa=5", "given twice", None),
    ("sweep {C} --seeds 1 --grid controller.kappa=4 --set controller.kappa=5", "both", None),
    ("sweep {C} --seeds 0-9999 --grid controller.kappa=1,2,3,4,5,6", "more than 100000", None),
    ("sweep {C} --seeds 1 --scheduler somewhere", "--scheduler", None),
    ("sweep {C} --seeds 1 --scheduler tcp://nohost", "--scheduler", None),
    ("sweep {C} --seeds 1 --plots some", "--plots", None),
    ("sweep {C} --seeds 1 --variant nope", "no variant", None),
    ("sweep {C} --seeds 1 --tls-cert c.pem", "--tls", None),
    ("sweep {C} --seeds 1 --scheduler tcp://127.0.0.1:1 --workers 2", "--workers", None),
    ("sweep {C} --seeds 1 --set simulation.duration=1e9", "simulation.duration", None),
    ("sweep {C} --seeds 1 --set noise.sensor_period=1e-9", "noise.sensor_period", None),
    ("sweep {C} --seeds 1 --set controller.kappa=-1", "controller.kappa", None),
    # validate
    ("validate {C} --set simulation.seed=-3", "simulation.seed", None),
    ("validate {C} --set estimator.ukf.mu=1e-9", "estimator.ukf.mu", None),
    ("validate {C} --set estimator.ukf.kappa=-7", "estimator.ukf.kappa", None),
    ("validate {C} --set simulation.duration=1e9", "simulation.duration", None),
    ("validate {C} --set noise.sensor_period=1e-9", "noise.sensor_period", None),
    ("validate {C} --set =3", "--set", None),
    ("validate {C} --set 'selection.xi=[0.1,0.1]'", "selection.xi", None),
    ("validate nowhere.toml", "nowhere.toml", None),
    # export-fmu
    ("export-fmu {C} --agent 1 --out notes.txt", "--out", None),
    ("export-fmu {C} --agent 1 --out notes.fmu", "--out", "fmu_text"),
    ("export-fmu {C} --agent 1 --out x.fmu", "--out", "fmu_dir"),
    ("export-fmu {C} --agent 1 --out notes.txt/f.fmu", "--out", None),
    ("export-fmu {C} --agent 9", "--agent", None),
    ("export-fmu {C} --agent 0", "--agent", None),
    ("export-fmu {C}", "--agent", None),
    ("export-fmu {C} --agent 1 --variant nosuch", "simulation.variants", None),
    ("export-fmu {C} --agent 1 --set simulation.seed=-3", "simulation.seed", None),
    ("export-fmu {C} --agent 1 --backend fortran", "--backend", None),
    # cosim
    ("cosim {C} --seed -3", "--seed", None),
    ("cosim {C} --set simulation.seed=-3", "simulation.seed", None),
    ("cosim {C} --set noise.sensor_period=1e-9", "noise.sensor_period", None),
    ("cosim {C} --set simulation.duration=1e9", "simulation.duration", None),
    ("cosim {C} --variant nosuch", "simulation.variants", None),
    ("cosim {C} --fmu-dir nowhere", "--fmu-dir", None),
    ("cosim {C} --backend fortran", "--backend", None),
    ("cosim {C} --fmu-dir notes.txt", "--fmu-dir", None),
    ("cosim {C} --fmu-dir fmus", "noisesel_follower1.fmu", "empty_fmus"),
    ("cosim {C} --out notes.txt", "--out", None),
    ("cosim {C} --out data", "--out", "data"),
    ("cosim {S}", "output.dir", "cosim_output_dir"),
    # figures
    ("figures --out notes.txt", "--out", None),
    ("figures --out notes.txt/figs", "--out", None),
    # bench
    ("bench --json notes.txt", "--json", None),
    ("bench --json .", "--json", None),
    ("bench --repeats 0", "--repeats", None),
    # check-model
    ("check-model nowhere.urdf", "nowhere.urdf", None),
    ("check-model notes.txt", "notes.txt", None),
    ("check-model {U} --samples 0", "--samples", None),
]


@pytest.mark.parametrize("line,expect,setup", CASES, ids=[f"{c[0]} [{c[2] or ''}]" for c in CASES])
def test_bad_input_exits_2_and_touches_nothing(guarded, line, expect, setup):
    import shlex

    if setup:
        SETUPS[setup](guarded)
    args = [a.format(C=PAPER, S=str(guarded / "scenario.toml"), U=str(ROOT / "urdf" / "phantom_omni.urdf"))
            for a in shlex.split(line)]
    before = _snapshot(guarded)
    res = runner.invoke(app, args)
    text = _text(res.output)
    assert res.exit_code == 2, (res.output, res.exception)
    assert expect in text, res.output
    assert "Traceback" not in res.output
    assert _snapshot(guarded) == before
    assert (guarded / "notes.txt").read_text() == NOTES


def test_the_table_covers_every_command():
    covered = {c[0].split()[0] for c in CASES}
    assert covered >= {"run", "sweep", "validate", "export-fmu", "cosim", "figures", "bench", "check-model"}


# ---------------------------------------------------------------- messages in detail
def test_memory_refusal_names_a_decimation_that_fits(guarded, monkeypatch):
    """With a 1 GiB budget, 3000 s of the paper do not fit at decimation 1; the suggested decimation does."""
    import re

    from noisesel.config import limits

    monkeypatch.setattr(limits, "memory_budget", lambda: 2**30)
    res = runner.invoke(app, ["validate", PAPER, "--set", "simulation.duration=3000"])
    text = _text(res.output)
    assert res.exit_code == 2 and "GiB" in text and "output.decimation" in text, res.output
    fit = int(re.search(r"output\.decimation = (\d+) would fit", text).group(1))
    assert fit > 1
    ok = runner.invoke(app, ["validate", PAPER, "--set", "simulation.duration=3000", "--set",
                             f"output.decimation={fit}"])
    assert ok.exit_code == 0, ok.output
    tight = runner.invoke(app, ["validate", PAPER, "--set", "simulation.duration=3000", "--set",
                                f"output.decimation={fit - 1}"])
    assert tight.exit_code == 2, tight.output


def test_memory_estimate_matches_the_numpy_allocation():
    """The estimate counts what sim.Scenario.run allocates: e.g. one (T, 4, 3) array of 1e12 + 1 samples."""
    from noisesel.config.limits import run_bytes

    recorded, per_step = run_bytes(10**12, 4, 3, 1)
    assert recorded == 8 * (10**12 + 1) * (8 * 12 + 1 + 6)
    assert 8 * (10**12 + 1) * 12 / 2**40 == pytest.approx(87.3, abs=0.05)  # numpy's "87.3 TiB" for q alone
    assert per_step == 8 * (10**12 + 1) * (1 + 9 + 2)


def test_the_shipped_configs_fit():
    from noisesel.config import load_config

    for path in shipped_configs():
        load_config(path)  # raises ConfigError if the size check refused it


def test_a_variant_too_long_is_named(tmp_path):
    from noisesel.config import load_config, with_overrides

    cfg = load_config(PAPER)
    with pytest.raises(ConfigError, match=r"simulation\.variants\.with-selection -> simulation\.duration"):
        with_overrides(cfg, {"simulation.variants.with-selection.simulation.duration": 1e9})


def test_python_api_refuses_a_seed_below_zero():
    from noisesel.config import load_config, with_overrides

    with pytest.raises(ConfigError, match="simulation.seed"):
        with_overrides(load_config(PAPER), {"simulation.seed": -3})


@pytest.mark.parametrize("text,seeds", [
    ("1-5", [1, 2, 3, 4, 5]), ("1,3,7", [1, 3, 7]), ("2-4,9", [2, 3, 4, 9]), (" 0 - 2 , 5 ", [0, 1, 2, 5]),
    ("3-3", [3]), ("007", [7]),
])
def test_parse_seeds_accepts(text, seeds):
    from noisesel.study.sweep import parse_seeds

    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text,match", [
    ("5-1", "runs backwards; write 1-5"), ("abc", "'abc' is not a seed"), ("1-2,x", "'x' is not a seed"),
    ("", "no seeds"), ("  ", "no seeds"), ("1,,2", "empty item"), ("1,", "empty item"), ("-3", "non-negative"),
    ("1--3", "non-negative"), ("3-", "missing a number"), ("1-2-3", "not a seed"), ("1,1", "listed twice"),
    ("1-3,2", "seed 2 is listed twice"), ("1.5", "not a seed"), ("+3", "not a seed"), ("１", "not a seed"),
    ("0-10000000000", "more than"),
])
def test_parse_seeds_refuses(text, match):
    from noisesel.study.sweep import parse_seeds

    with pytest.raises(ConfigError, match="--seeds") as info:
        parse_seeds(text)
    assert match in str(info.value)


# ---------------------------------------------------------------- write_results and replacing results
@pytest.mark.parametrize("setup", ["file", "data", "earlier", "fake", "link", "under_file"])
def test_write_results_refuses_what_it_did_not_write(tmp_path, setup):
    """The Python API is as safe as the CLI: write_results checks before it reads the results."""
    from noisesel.study.report import write_results

    (tmp_path / "notes.txt").write_text(NOTES)
    target = {"file": tmp_path / "notes.txt", "under_file": tmp_path / "notes.txt" / "r"}.get(setup)
    if target is None:
        SETUPS[setup](tmp_path)
        target = tmp_path / setup
    before = _snapshot(tmp_path)
    with pytest.raises(ConfigError, match="out_dir"):
        write_results({}, target, config_text="")
    assert _snapshot(tmp_path) == before


def test_rerun_announces_the_replacement(tmp_path, monkeypatch):
    """An empty folder is filled; an earlier results folder is replaced, and the console says so."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    args = ["run", PAPER, "--out", "r", "--no-figures", "--variant", "with-selection", "--set",
            "simulation.duration=0.02"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "replacing" not in first.output
    second = runner.invoke(app, args + ["--seed", "3"])
    assert second.exit_code == 0, second.output
    assert "replacing the earlier results in r" in _text(second.output)
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["seed"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_cosim_honours_output_dir(tmp_path, monkeypatch):
    from noisesel.cli import cosim, run

    seen = {}
    for mod in (cosim, run):
        monkeypatch.setattr(mod, "simulate_write_report", lambda cfg, config, out_dir, *a, **k: seen.update(d=out_dir))
    cfg = _config_with_output_dir(tmp_path, "out")
    res = runner.invoke(app, ["cosim", str(cfg)])
    assert res.exit_code == 0, res.output
    assert seen["d"] == tmp_path / "out-cosim"
    res = runner.invoke(app, ["run", str(cfg)])
    assert res.exit_code == 0, res.output
    assert seen["d"] == tmp_path / "out"


def test_run_help_shows_variant_and_set_examples():
    res = runner.invoke(app, ["run", "--help"])
    text = _text(res.output)
    assert res.exit_code == 0
    for piece in ("--variant", "--set controller.kappa=6", "--set 'selection.xi=[0.1,0.1,0.1]'", "TOML",
                  "every variant"):
        assert piece in text, piece
