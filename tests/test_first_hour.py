"""A researcher's first hour: defaults derived from the graph, advice that names the fix, a headline
that shows harm, and the small frictions of a first session (issue 28)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import warnings
import zipfile

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from noisesel.cli import app
from noisesel.components.control import CHATTER_GAIN_LIMIT
from noisesel.config import load_config, parse_config, with_overrides
from noisesel.model.graph import Graph, chatter_gain, named_topology

from .conftest import CONFIGS, ROOT

runner = CliRunner()
OMNI = {"urdf": str(ROOT / "urdf" / "phantom_omni.urdf"), "gravity": 9.8}


def _graph(topology, n, b):
    return Graph(np.array([0.0]), named_topology(topology, n)[None], np.asarray(b, dtype=float))


def _line(n=4, **extra):
    data = {"robot": OMNI, "graph": {"topology": "line", "n": n, "leader": [1] + [0] * (n - 1)},
            "leader": {"kind": "sinusoid", "offset": [0.0, 1.0, -1.6], "amplitude": ["-pi/5", 0, 0],
                       "frequency": "pi/3"},
            "simulation": {"duration": 1.0}, "output": {"figures": False}}
    for key, value in extra.items():
        data.setdefault(key, {}).update(value)
    return parse_config(data)


# ---------------------------------------------------------------- the graph decides the feedforward
def test_chatter_gain_of_the_paper_graph_and_of_sparse_graphs():
    """1 / |1 + λ| of D⁻¹A: the paper's complete graph 1.5; a line and an even ring near −1, so large."""
    assert chatter_gain(_graph("complete", 4, [1, 0, 0, 1])) == pytest.approx(1.5)
    line = chatter_gain(_graph("line", 4, [1, 0, 0, 0]))
    assert line == pytest.approx(1 / (1 - 0.9239), rel=1e-3)               # λ_min = −cos(π/8)
    assert chatter_gain(_graph("line", 16, [1] + [0] * 15)) > line > CHATTER_GAIN_LIMIT
    assert chatter_gain(_graph("ring", 8, [1] + [0] * 7)) > CHATTER_GAIN_LIMIT


def test_chatter_gain_takes_the_worst_topology_phase():
    A = named_topology("complete", 4)
    B = named_topology("line", 4)
    g = Graph(np.array([0.0, 1.0]), np.stack([A, B]), np.array([1.0, 0, 0, 0]))
    assert chatter_gain(g) == pytest.approx(chatter_gain(_graph("line", 4, [1, 0, 0, 0])))


def test_auto_keeps_the_paper_feedforward_and_drops_it_on_a_line():
    paper = load_config(CONFIGS / "paper.toml")
    assert paper.controller.neighbor_acceleration == "auto"
    from noisesel.config.build import build_graph

    assert paper.controller.neighbor_acceleration_for(build_graph(paper)) == "estimate"
    line = _line()
    assert line.controller.neighbor_acceleration_for(build_graph(line)) == "none"
    explicit = _line(controller={"neighbor_acceleration": "estimate"})
    assert explicit.controller.neighbor_acceleration_for(build_graph(explicit)) == "estimate"


def test_the_engines_run_what_auto_decides():
    """The native spec and the Python law both see the resolved setting."""
    from noisesel.config.build import build_context, load_robot
    from noisesel.sim.native import engine_config

    line = _line()
    robot = load_robot(line)
    ctx = build_context(line, robot)
    assert line.controller.native_spec(ctx)["controller.neighbor_acceleration"] == "none"
    assert line.controller.build(ctx).ff_gain == 0.0
    paper = load_config(CONFIGS / "paper.toml")
    assert paper.controller.build(build_context(paper, load_robot(paper))).ff_gain == 1.0
    assert callable(engine_config)


def test_a_line_on_the_defaults_converges_where_the_feedforward_diverged():
    """The issue's failure, noise-free: four Omnis on a line, the defaults (auto → none) against "estimate"."""
    from noisesel.sim.scenario import Scenario

    cfg = _line(simulation={"duration": 4.0})
    r = Scenario(cfg).run()
    assert r.numerical_events == ()
    late = r.t >= 3.0
    assert np.abs(r.tracking_error[late]).max() < 0.05
    forced = Scenario(with_overrides(cfg, {"controller.neighbor_acceleration": "estimate"})).run()
    assert np.abs(forced.tracking_error[late]).max() > 5 * np.abs(r.tracking_error[late]).max()


# ---------------------------------------------------------------- advice that names the fix
def test_validate_names_the_feedforward_when_it_is_the_risk(tmp_path):
    path = tmp_path / "line.toml"
    path.write_text(_line(controller={"neighbor_acceleration": "estimate"}).to_toml())
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 0, res.output
    assert "controller.neighbor_acceleration" in res.output and 'set it to "none"' in res.output


def test_validate_predicts_an_assumption2_cut_from_the_schedule(tmp_path):
    """The line's only relay goes above ξ at 2 s: followers 3 and 4 would lose the leader."""
    cfg = _line(noise={"schedule": [{"t": 0.0, "R": 1e-4}, {"t": 2.0, "R": [1e-4, 0.05, 1e-4, 1e-4]}]},
                selection={"kind": "noise-threshold", "xi": 0.01})
    path = tmp_path / "line.toml"
    path.write_text(cfg.to_toml())
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 0, res.output
    out = " ".join(res.output.split())
    assert "follower(s) [2] above ξ from t = 2 s" in out and "follower(s) [3, 4]" in out
    assert "connectivity-preserving" in out
    safe = with_overrides(cfg, {"selection.kind": "connectivity-preserving"})
    path.write_text(safe.to_toml())
    assert "above ξ" not in runner.invoke(app, ["validate", str(path)]).output


def test_the_paper_config_validates_without_a_warning():
    res = runner.invoke(app, ["validate", str(CONFIGS / "paper.toml")])
    assert res.exit_code == 0 and "warning" not in res.output, res.output


def test_a_divergence_names_the_variant_and_lists_the_risky_settings_first():
    """The advice printed with a divergence: the failing variant's settings, the risky ones first."""
    from noisesel.errors import DivergenceError
    from noisesel.sim.diagnostics import divergence_advice as _divergence_advice

    cfg = _line(simulation={"variants": {"forced": {"controller": {"neighbor_acceleration": "estimate"}},
                                         "safe": {}}})
    exc = DivergenceError("agent 2: innovation covariance is singular at t=0.088 s")
    exc.variant, exc.events = "forced", ()
    text = _divergence_advice(cfg, exc)
    assert "in variant 'forced', the risky ones first" in text, text
    first = text.split("the risky ones first:\n", 1)[1].splitlines()[0]
    assert "controller.neighbor_acceleration" in first and "<- risky" in first, text
    exc.variant = "safe"
    assert "<- risky" not in _divergence_advice(cfg, exc)


# ---------------------------------------------------------------- the headline
def _summary(n=16, m=7):
    from noisesel.study.report import ErrorStats, Summary, VariantSummary, Window

    rng = np.random.default_rng(1)

    def stats(scale):
        return ErrorStats(max=(scale * rng.uniform(1, 2, (n, m))).tolist(), rms=(scale * rng.uniform(0, 1, (n, m))).tolist())

    def variant(kind, scale):
        return VariantSummary.model_construct(selection_kind=kind, tracking_error={
            "all": stats(scale), "0-2 s": stats(scale), "2-4 s": stats(scale)})

    sel, ref = variant("noise-threshold", 1.0), variant("all-neighbors", 1.0)
    sel.tracking_error["2-4 s"].rms[2] = [5.0] * m        # agent 3 much worse with selection
    return Summary.model_construct(
        windows=[Window(name="all", start=0, end=4), Window(name="0-2 s", start=0, end=2),
                 Window(name="2-4 s", start=2, end=4)],
        focus_agents=[1], focus_joints=list(range(1, m + 1)),
        variants={"with-selection": sel, "without-selection": ref})


def test_the_headline_fits_80_columns_and_shows_the_worst_agent_joint():
    from noisesel.cli.output import headline as _headline

    con = Console(width=80, record=True, file=io.StringIO())
    con.print(_headline(_summary()))
    text = con.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80, text
    assert "worst agent-joint" in text and "a3 j" in text and "5.000" in text


def test_the_harm_line_names_the_agents_selection_made_worse():
    from noisesel.study.report import harm_line as _harm_line
    from noisesel.study.report import selection_harm

    s = _summary()
    ref, rows = selection_harm(s)
    assert ref == "without-selection"
    assert {r["agent"] for r in rows} >= {3} and all(r["window"] != "all" for r in rows)
    assert "agent 3" in _harm_line(s)
    same = _summary()
    same.variants["with-selection"] = same.variants["without-selection"].model_copy(
        update={"selection_kind": "noise-threshold"})
    assert "harmed no agent" in _harm_line(same)


def test_the_same_cut_on_several_joints_is_one_line(monkeypatch):
    from noisesel.cli import output
    from noisesel.errors import SelectionWarning

    buf = io.StringIO()
    monkeypatch.setattr(output, "err_console", Console(file=buf, width=200))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for j in (1, 2, 3):
            warnings.warn(SelectionWarning(f"v: the selection cut follower(s) [3, 4] of joint {j} off from the "
                                           "leader at t = 2 s, never reached again", joint=j, t=2.0, agents=(3, 4)))
    output.print_warnings(caught)
    lines = buf.getvalue().strip().splitlines()
    assert len(lines) == 1 and "of joint(s) 1, 2, 3 off" in lines[0], lines


def test_the_api_warns_about_an_effort_limit_excess():
    from noisesel.errors import EffortWarning
    from noisesel.sim.scenario import Scenario

    cfg = _line(controller={"kappa": 400.0}, simulation={"duration": 0.05})
    with pytest.warns(EffortWarning, match="effort limit"):
        r = Scenario(cfg).run()
    assert r.effort_limit.shape == (3,)


# ---------------------------------------------------------------- frictions
@pytest.mark.parametrize("spec, n, want", [("all", 4, [1, 2, 3, 4]), ("2", 4, [2]), ("2-4", 4, [2, 3, 4]),
                                            ("1,3", 4, [1, 3]), ("1-2,2,4", 4, [1, 2, 4])])
def test_agent_lists(spec, n, want):
    from noisesel.cli.fmu import _agent_list

    assert _agent_list(spec, n) == want


@pytest.mark.parametrize("spec", ["0", "5", "x", "3-1", "1,,2", ""])
def test_bad_agent_lists_are_clear_errors(spec, tmp_path):
    res = runner.invoke(app, ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", spec, "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--agent" in res.output, res.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_export_fmu_all_agents(tmp_path):
    res = runner.invoke(app, ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", "all", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == [f"noisesel_follower{a}.fmu" for a in range(1, 5)]
    for p in tmp_path.glob("*.fmu"):
        zipfile.ZipFile(p).testzip()
    res = runner.invoke(app, ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", "1-2", "--out",
                              str(tmp_path / "x.fmu")])
    assert res.exit_code == 2 and "need a folder" in res.output


def test_import_and_help_load_no_heavy_module():
    """``import noisesel`` and the CLI's module load neither Pinocchio, scipy nor numba."""
    code = ("import sys, noisesel, noisesel.cli; heavy = [m for m in ('pinocchio', 'scipy', 'numba', 'matplotlib') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_the_help_shows_version_as_a_flag():
    res = runner.invoke(app, ["--help"])
    assert "--version" in res.output and "<bool>" not in res.output and "BOOLEAN" not in res.output, res.output


def test_the_schema_names_its_dialect():
    res = runner.invoke(app, ["schema"])
    assert json.loads(res.output)["$schema"].endswith("/2020-12/schema")


def test_figures_write_outside_the_committed_docs_by_default():
    import inspect

    from noisesel.cli.inspect import figures

    default = inspect.signature(figures).parameters["out"].default.default
    assert str(default) == "results/figures"


def test_the_api_writes_a_results_folder(tmp_path):
    import noisesel

    cfg = with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 0.2})
    summary = noisesel.write_results(noisesel.simulate(cfg), tmp_path / "r", figures=False)
    assert (tmp_path / "r" / "summary.json").is_file() and (tmp_path / "r" / "config.toml").is_file()
    assert set(summary.variants) == {"with-selection", "without-selection"}


def test_a_urdf_read_once_is_not_parsed_by_yourdfpy_again(tmp_path):
    """validate starts faster the second time: yourdfpy (and trimesh) are not imported for a known URDF."""
    import os

    code = ("import sys; from noisesel.model.robot import RobotModel; r = RobotModel(sys.argv[1]); "
            "print('yourdfpy' in sys.modules, r.limits.effort.tolist(), r.name)")
    env = dict(os.environ, NOISESEL_CACHE_DIR=str(tmp_path))
    urdf = str(ROOT / "urdf" / "phantom_omni.urdf")
    runs = [subprocess.run([sys.executable, "-c", code, urdf], capture_output=True, text=True, check=True, env=env)
            .stdout.split(" ", 1) for _ in range(2)]
    assert runs[0][0] == "True" and runs[1][0] == "False"
    assert runs[0][1] == runs[1][1]                      # the same limits and name from the cache
    assert len(list((tmp_path / "urdf").glob("*.json"))) == 1


def test_a_killed_write_leaves_no_hidden_folder_behind(tmp_path):
    """A write killed midway leaves .<out>.partial-<pid>; the next write to that folder removes it."""
    import noisesel

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    orphan = tmp_path / f".r.partial-{dead}"
    orphan.mkdir()
    (orphan / "summary.json").write_text("{}")
    cfg = with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 0.05})
    noisesel.write_results(noisesel.simulate(cfg), tmp_path / "r", figures=False)
    assert not orphan.exists() and (tmp_path / "r" / "summary.json").is_file()


@pytest.mark.parametrize("engine", ["native", "python"])
def test_a_divergence_names_the_joint_with_the_largest_torque(engine):
    """The issue-18 Panda that diverges in both engines: the advice names the failing agent's joint."""
    from noisesel.errors import DivergenceError
    from noisesel.sim.diagnostics import divergence_advice as _divergence_advice
    from noisesel.sim.scenario import Scenario

    from .test_native import _panda

    cfg = with_overrides(_panda(0.03), {"simulation.engine": engine})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(DivergenceError) as exc:
            Scenario(cfg).run()
    assert exc.value.torque.shape == (5, 7)
    text = _divergence_advice(cfg, exc.value)
    assert "largest torque against its limit was joint" in text and "panda_joint" in text, text
