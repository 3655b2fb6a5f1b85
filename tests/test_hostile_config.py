"""Hostile and broken configs (issue 35, the config layer): every case is exit 2 with a message naming
the field, never a traceback, a hang or a write outside the results folder."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from noisesel.cli import app

from .conftest import CONFIGS, ROOT

runner = CliRunner()
PAPER = (CONFIGS / "paper.toml").read_text().replace('"../urdf/', f'"{ROOT}/urdf/')
BASE = PAPER.split("[simulation.variants")[0]


def _validate(tmp_path, text, *args):
    path = tmp_path / "c.toml"
    path.write_text(text)
    res = runner.invoke(app, ["validate", str(path), *args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output
    return res


@pytest.mark.parametrize("name", ["../x", "../../escape", "a/b", "/abs", "..", "v" * 65, "a b", "x\\y"])
def test_a_variant_name_that_would_leave_the_results_folder_is_refused(tmp_path, name):
    res = _validate(tmp_path, BASE + f"[simulation.variants.'{name}']\n")
    assert res.exit_code == 2 and "simulation.variants" in res.output and "variant name" in res.output, res.output


def test_run_writes_nothing_for_such_a_variant(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(BASE + '[simulation.variants."../../escape"]\n')
    res = runner.invoke(app, ["run", "c.toml", "--out", "res"])
    assert res.exit_code == 2 and not (tmp_path / "res").exists()
    assert not any(p.name.startswith("timeseries") for p in tmp_path.parent.rglob("timeseries_*escape*"))


@pytest.mark.parametrize("text", [
    "x = " + "[" * 100_000 + "]" * 100_000 + "\n",                     # arrays 100 000 deep
    "x = " + "{a = " * 50_000 + "1" + "}" * 50_000 + "\n",              # inline tables 50 000 deep
    "[" + ".".join(["a"] * 2000) + "]\nb = 1\n",                         # a dotted header of 2000 levels
    "[simulation.variants.deep]\n" + "x = " + "{a = " * 500 + "1" + "}" * 500 + "\n",   # a deep override
])
def test_deep_nesting_is_a_clear_error(tmp_path, text):
    res = _validate(tmp_path, BASE + text)
    assert res.exit_code == 2 and "nested" in res.output, res.output[-300:]


@pytest.mark.parametrize("expr", ["1+" * 3000 + "1", "-" * 5000 + "1", "9" * 10_000_000, "(-1)**0.5",
                                  "(-8)**(1/3)", "2**99999", "1e308*10", "-(" * 30 + "1" + ")" * 30])
def test_hostile_expressions_are_clear_errors(tmp_path, expr):
    res = _validate(tmp_path, BASE, "--set", f'leader.frequency="{expr}"')
    assert res.exit_code == 2 and "leader.frequency" in res.output, res.output[-300:]
    assert len(res.output) < 2000                       # the message does not echo megabytes


def test_a_huge_file_is_refused_at_once(tmp_path):
    res = _validate(tmp_path, BASE + "# " + "x" * (5 * 1024 ** 2) + "\n")
    assert res.exit_code == 2 and "MB" in res.output


@pytest.mark.parametrize("urdf, why", [("/proc/self/mem", "bytes"), ("/dev/zero", "regular file"),
                                       ("/" + "a" * 5000, "File name too long"), ("/", "regular file")])
def test_a_urdf_path_that_is_not_a_sane_file(tmp_path, urdf, why):
    res = _validate(tmp_path, BASE, "--set", f'robot.urdf="{urdf}"')
    assert res.exit_code == 2 and "robot.urdf" in res.output and why in res.output, res.output[-300:]


def test_more_threads_than_cores_are_capped_with_a_warning(tmp_path):
    from noisesel.config import parse_config
    from noisesel.config.build import load_robot

    res = _validate(tmp_path, BASE, "--set", "robot.threads=1000")
    assert res.exit_code == 0 and "robot.threads" in res.output and "capped" in res.output
    cfg = parse_config(tomllib.loads(BASE.replace("gravity = 9.8", "gravity = 9.8\nthreads = 1000")))
    assert load_robot(cfg).threads == (os.cpu_count() or 1)


@pytest.mark.parametrize("raw", ["4]#,8", "4 # 8", "[1, 2", '"open', "4\n8"])
def test_grid_values_are_values_not_toml_text(raw):
    from noisesel.errors import ConfigError
    from noisesel.study.sweep.plan import parse_grid

    with pytest.raises(ConfigError, match="--grid"):
        parse_grid([f"controller.kappa={raw}"])
    assert parse_grid(["controller.kappa=4,8"]) == {"controller.kappa": [4, 8]}
    assert parse_grid(['selection.kind=connectivity-preserving,"noise-threshold"'])["selection.kind"] == \
        ["connectivity-preserving", "noise-threshold"]


# ---------------------------------------------------------------- a property-based mutator
_KEYS = ["robot.gravity", "robot.threads", "graph.n", "graph.leader", "graph.topology", "leader.frequency",
         "leader.amplitude", "noise.sensor_period", "noise.velocity_factor", "estimator.window", "estimator.p",
         "estimator.prior_scale", "estimator.ukf.substeps", "estimator.ukf.mu", "selection.xi",
         "selection.period", "controller.alpha", "controller.kappa", "controller.beta", "simulation.duration",
         "simulation.seed", "simulation.plant_substeps", "simulation.message_delay", "output.decimation",
         "simulation.variants", "controller.neighbor_acceleration", "output.dir"]
_leaf = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30),
                  st.sampled_from(["pi/3", "../x", "1e999", "-0", "7/5", "nan", "(-1)**0.5", "a/b"]))
_value = st.recursive(_leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                      max_leaves=12)


def _toml_value(v) -> str:
    import json
    import math

    if v is None:
        return '""'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v) if abs(v) < 2**63 else json.dumps(str(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


@settings(max_examples=int(os.environ.get("NOISESEL_FUZZ_EXAMPLES", "40")), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_KEYS), _value), min_size=1, max_size=3))
def test_mutated_configs_validate_or_fail_cleanly(tmp_path, mutations):
    """validate with random --set values: exit 0 or 2, with a message, never a traceback."""
    args = []
    for key, value in mutations:
        args += ["--set", f"{key}={_toml_value(value)}"]
    res = _validate(tmp_path, PAPER, *args)
    assert res.exit_code in (0, 2), (args, res.output[-500:])
    if res.exit_code == 2:
        assert "error:" in res.output


# ---------------------------------------------------------------- the data-only state codec
def test_the_state_codec_round_trips_noisesel_state():
    from dataclasses import dataclass

    import numpy as np

    from noisesel import datacodec
    from noisesel.sim.follower import Message

    m = Message(np.arange(3.0), np.ones(3), np.zeros(3), np.full(3, np.inf))
    x = {"k": 3, "t": 0.25, "msg": m, "pair": (1, None), "arrays": {"a": np.eye(2)}, "nan": float("nan")}
    y = datacodec.decode(datacodec.encode(x))
    assert y["k"] == 3 and y["pair"] == (1, None) and isinstance(y["msg"], Message)
    assert np.array_equal(y["msg"].noise_level, m.noise_level) and np.array_equal(y["arrays"]["a"], np.eye(2))

    @dataclass
    class Foreign:
        a: int

    with pytest.raises(ValueError):
        datacodec.encode(object())
    with pytest.raises(ValueError, match="not one of noisesel's state types"):
        datacodec.decode(datacodec.encode(Foreign(1)))          # only noisesel's own dataclasses are built


@pytest.mark.parametrize("node", [
    {"__dc__": "os:system", "fields": {}}, {"__dc__": "subprocess:Popen", "fields": {}},
    {"__dc__": "noisesel.sim.follower:Message", "fields": {"q": 1}},            # fields that do not match
    {"__dc__": "noisesel.cli:app", "fields": {}},                           # not a dataclass
    {"__nd__": "object", "shape": [1], "data": ""}, {"__nd__": "float64", "shape": [2], "data": "AAAA"},
    {"__nd__": "float64", "shape": [-1], "data": ""}, {"__f__": "1.0"}, {"unknown": 1},
])
def test_the_state_codec_refuses_what_it_did_not_write(node):
    import hashlib
    import json

    from noisesel import datacodec

    payload = json.dumps(node)
    text = json.dumps({"noisesel_state": 1, "sha256": hashlib.sha256(payload.encode()).hexdigest(),
                       "payload": payload})
    with pytest.raises(ValueError):
        datacodec.decode(text)


def test_the_state_codec_checks_its_digest_and_version():
    import json

    from noisesel import datacodec

    good = json.loads(datacodec.encode({"a": 1}))
    with pytest.raises(ValueError, match="digest"):
        datacodec.decode(json.dumps(dict(good, payload=good["payload"].replace("1", "2"))))
    with pytest.raises(ValueError, match="version"):
        datacodec.decode(json.dumps(dict(good, noisesel_state=99)))
    with pytest.raises(ValueError):
        datacodec.decode("not json")


@pytest.mark.parametrize("error", [
    OSError(28, "No space left on device"),          # ENOSPC: a full disk
    OSError(30, "Read-only file system"),            # EROFS: a read-only mount
    PermissionError(13, "Permission denied"),        # a folder the user may not write (the suite runs as root)
])
def test_a_results_folder_that_cannot_be_written_is_a_clear_error(tmp_path, monkeypatch, error):
    """The results cannot be written: exit 2 with what and where, and the earlier results untouched."""
    from noisesel.study import report

    def refuse(*args, **kwargs):
        raise type(error)(error.errno, error.strerror, str(tmp_path / "res" / "timeseries.npz"))

    earlier = tmp_path / "res"
    first = runner.invoke(app, ["run", str(CONFIGS / "paper.toml"), "--set", "simulation.duration=0.05",
                                "--no-figures", "--out", str(earlier)])
    assert first.exit_code == 0, first.output
    before = (earlier / "summary.json").read_bytes()
    monkeypatch.setattr(report, "write_results", refuse)
    res = runner.invoke(app, ["run", str(CONFIGS / "paper.toml"), "--set", "simulation.duration=0.05",
                              "--out", str(earlier)])
    text = " ".join(res.output.split())
    assert res.exit_code == 2 and error.strerror in text and "nothing was replaced" in text, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert (earlier / "summary.json").read_bytes() == before


def test_a_full_disk_in_a_sweep_record_names_the_file(tmp_path, monkeypatch):
    """write_atomic gives the path to an OSError that has none (a write() that fills the disk)."""
    import errno

    from noisesel.files import write_atomic

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(OSError) as exc:
        write_atomic(tmp_path / "runs" / "k.json", "{}")
    assert exc.value.errno == errno.ENOSPC and exc.value.filename == str(tmp_path / "runs" / "k.json")
    assert not list((tmp_path / "runs").iterdir())


def test_hidden_leftovers_of_killed_writes_are_cleaned_up_and_earlier_results_restored(tmp_path):
    """A killed sweep leaves .<file>.partial-<pid> files; a killed run between its two renames leaves the earlier
    results only as .<out>.old-<pid>. Both are cleaned up by the next write, the earlier results first put back."""
    import subprocess
    import sys

    from noisesel.files import remove_orphans
    from noisesel.study.report import _remove_orphans
    from noisesel.study.sweep.runs import RunStore

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    runs = tmp_path / "sweep" / "runs"
    runs.mkdir(parents=True)
    (runs / f".k1.json.partial-{dead}").write_text("{")
    (runs / f".k2.json.partial-{os.getpid()}").write_text("{")      # a live process's: left alone
    (tmp_path / "sweep" / f".runs.csv.partial-{dead}").write_text("key")
    RunStore(tmp_path / "sweep")
    assert sorted(p.name for p in runs.iterdir()) == [f".k2.json.partial-{os.getpid()}"]
    assert not list((tmp_path / "sweep").glob(".runs.csv.partial-*"))
    assert remove_orphans(runs) == []
    old = tmp_path / f".res.old-{dead}"
    old.mkdir()
    (old / "summary.json").write_text('{"earlier": true}')
    _remove_orphans(tmp_path / "res")
    assert (tmp_path / "res" / "summary.json").read_text() == '{"earlier": true}' and not old.exists()


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("NOISESEL_FUZZ_RUNS", "15")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_KEYS), _value), min_size=1, max_size=2))
def test_mutated_configs_run_or_fail_cleanly(tmp_path_factory, mutations):
    """A short run of a mutated config: exit 0, 1 with a divergence message, or 2 with an error; nothing is
    written outside --out (or the config's output.dir, which must stay inside the config's folder)."""
    tmp = tmp_path_factory.mktemp("run")
    cfg = tmp / "cfgdir" / "c.toml"
    cfg.parent.mkdir()
    cfg.write_text(PAPER)
    args = ["run", str(cfg), "--no-figures", "--set", "simulation.duration=0.05"]
    for key, value in mutations:
        if key != "simulation.duration":
            args += ["--set", f"{key}={_toml_value(value)}"]
    before = {p for p in tmp.rglob("*")}
    res = runner.invoke(app, [*args, "--out", str(tmp / "out")])
    assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception)
    assert res.exit_code in (0, 1, 2), (args, res.output[-500:])
    if res.exit_code == 1:
        assert "diverged" in res.output
    if res.exit_code == 2:
        assert "error:" in res.output
    new = {p for p in tmp.rglob("*")} - before
    assert all(p.is_relative_to(tmp / "out") for p in new), sorted(map(str, new))[:5]
