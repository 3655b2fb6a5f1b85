"""Plugins through entry points, the plugin contract, and the conformance of every kind."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import tomli_w

from noisesel.components import registry
from noisesel.config.build import build_graph, check_context
from noisesel.config import load_config, with_overrides
from noisesel.components.control import ControlInputs
from noisesel.errors import ConfigError, Problem
from noisesel.fmu.units import base_units

from .conftest import CONFIGS, ROOT

PLUGIN_SRC = ROOT / "tests" / "plugin_example"


@pytest.fixture(scope="session")
def plugins(tmp_path_factory):
    """Install the example plugin package with pip into a private folder and expose it."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                    str(PLUGIN_SRC)], check=True)
    sys.path.insert(0, str(target))
    importlib.invalidate_caches()
    registry.clear_cache()
    yield target
    sys.path.remove(str(target))
    for mod in [m for m in sys.modules if m.startswith("noisesel_example_plugins")]:
        del sys.modules[mod]
    registry.clear_cache()


def test_plugins_are_discovered(plugins):
    assert "k-least-noisy" in registry.kinds("selection")
    assert "computed-torque-pd" in registry.kinds("controller")
    assert set(registry.kinds("selection")) >= {"noise-threshold", "all-neighbors"}


def test_a_config_picks_plugins_by_kind(plugins):
    import noisesel

    cfg = with_overrides(load_config(CONFIGS / "paper.toml"), {
        "simulation.duration": 0.3,
        "simulation.variants": {"k2": {"selection": {"kind": "k-least-noisy", "k": 2}},
                                "ct": {"controller": {"kind": "computed-torque-pd", "kp": 25.0, "kd": 10.0}}}})
    res = noisesel.simulate(cfg)
    assert res["k2"].config.selection.kind == "k-least-noisy"
    assert np.all(np.isfinite(res["k2"].q)) and np.all(np.isfinite(res["ct"].tau))
    # k = 2 of 3 neighbours: each receiver keeps two senders per joint
    assert res["k2"].selection.shape == (301, 4, 3)


def test_unknown_kind_lists_plugin_kinds_too(plugins):
    data = tomllib.loads((CONFIGS / "paper.toml").read_text())
    data["selection"] = {"kind": "k-least-nosy"}
    from noisesel.config import parse_config

    with pytest.raises(ConfigError, match="did you mean 'k-least-noisy'.*all-neighbors, .*k-least-noisy, noise-threshold"):
        parse_config(data, source=CONFIGS / "paper.toml")


def test_docs_show_the_tested_plugin_code():
    """docs/plugins.md quotes the example package's classes verbatim."""
    docs = (ROOT / "docs" / "plugins.md").read_text()
    src = (PLUGIN_SRC / "noisesel_example_plugins" / "__init__.py").read_text()
    for cls in ("KLeastNoisy", "KLeastNoisyConfig", "ComputedTorquePD", "ComputedTorquePDConfig"):
        m = re.search(rf"^class {cls}\b.*?(?=^class |^# -----|\Z)", src, flags=re.S | re.M)
        assert m, cls
        assert m.group(0).strip() in docs, f"docs/plugins.md is out of date for {cls}"


def test_a_broken_plugin_is_skipped_with_a_warning(tmp_path):
    dist = tmp_path / "broken_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[noisesel.selection]\nbroken = no_such_module_xyz:Thing\n")
    sys.path.insert(0, str(tmp_path))
    importlib.invalidate_caches()
    registry.clear_cache()
    try:
        with pytest.warns(RuntimeWarning, match="skipping plugin 'broken'"):
            kinds = registry.kinds("selection")
        assert "noise-threshold" in kinds and "broken" not in kinds
    finally:
        sys.path.remove(str(tmp_path))
        registry.clear_cache()


# ---------------------------------------------------------------- conformance
def _all_kinds():
    # collected at call time, so that installed plugins are included
    return [(sec, kind, cls) for sec in registry.GROUPS for kind, cls in registry.kinds(sec).items()]


def _round_trip(comp):
    cls = type(comp)
    text = tomli_w.dumps({k: v for k, v in comp.model_dump(mode="json").items() if v is not None})
    assert cls.model_validate(tomllib.loads(text)) == comp


def _contract(comp, check_ctx, n, m):
    """The component contract: checks return problems, FMU parameters read back and round-trip."""
    problems = comp.check(check_ctx)
    assert isinstance(problems, list) and all(isinstance(p, Problem) for p in problems)
    assert problems == [], f"{comp.kind}: its defaults fail its own check on the paper scenario: {problems}"
    for tun in comp.fmu_parameters():
        full = comp.parameter_array(tun.path, n, m)
        assert full.shape == {"scalar": (), "agent": (n,), "joint": (m,)}[tun.per], tun
        assert tun.unit is None or base_units(tun.unit) is not None
        own = full[1] if tun.per == "agent" else full
        assert comp.with_parameters({tun.path: own}, agent=1, n=n, m=m) == comp, tun
    for sig in comp.message_signals():
        assert sig.name and sig.unit and sig.description


def test_every_kind_conforms(plugins, omni_model, rng):
    """Every registered kind: build -> one step -> finite outputs of the right shapes -> TOML round trip."""
    from noisesel.config.build import build_context
    from noisesel.components.selection import policy_inputs

    n, m = 4, 3
    paper = load_config(CONFIGS / "paper.toml")
    ctx = build_context(paper, omni_model)  # with the graph and the noise schedule (the oracles need them)
    check_ctx = check_context(paper, omni_model, n, build_graph(paper))
    A = 1.0 - np.eye(n)
    q = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(0.5, 1.5, n), rng.uniform(-2.0, -1.0, n)])
    seen = []
    for section, kind, cls in _all_kinds():
        comp = cls()
        assert comp.kind == kind
        rt = comp.build(ctx)
        if section == "estimator":
            y = np.hstack([q, np.zeros((n, m))])[:, : rt.p]
            s = rt.init(y, 0.0)
            s = rt.update(rt.predict(s, np.zeros((n, m)), 1e-3), y + 0.01, 1e-3)
            assert s.mean.shape == (n, 2 * m) and np.all(np.isfinite(s.mean))
            assert s.qdd_hat.shape == (n, m) and s.qdd_var.shape == (n, m)
            w = rt.noise_level(s)
            assert w.shape == (n, m) and np.all(np.isfinite(w)) and np.all(w > 0)
        elif section == "selection":
            nl = rng.uniform(0, 0.5, (n, m))
            offered = {"t": 0.3, "previous": np.ones((n, n, m)), "positions": q, "own": q, "own_noise_level": nl}
            W = rt.weights(nl, A, ctx.receivers,
                           **{k: offered[k] for k in policy_inputs(rt)})
            assert np.shape(W) == (n, n, m) and np.all(np.isfinite(W)) and np.all(np.asarray(W) >= 0)
            assert rt.period is None or rt.period > 0
        elif section == "controller":
            inp = ControlInputs(q=q, qd=np.zeros((n, m)), qdd_var=np.full((n, m), 1e-4), nbr_q=q[::-1].copy(),
                                nbr_qd=np.zeros((n, m)), nbr_qdd=np.zeros((n, m)), weights=A[:, :, None] * np.ones(m),
                                adjacency=A, b=np.array([1.0, 0, 0, 1]), q0=np.zeros(m), qd0=np.zeros(m),
                                qdd0=np.zeros(m))
            tau, diag = rt.torque(inp)
            assert tau.shape == (n, m) and np.all(np.isfinite(tau)) and isinstance(diag, dict)
        elif section == "leader":
            q0, qd0, qdd0 = rt(0.3)
            assert np.shape(q0) == (m,) and np.all(np.isfinite(q0))
            Q0, _, _ = rt(np.linspace(0, 1, 5)[:, None])
            assert np.shape(Q0) == (5, m) and np.allclose(Q0[0], rt(0.0)[0])
        _round_trip(comp)
        _contract(comp, check_ctx, n, m)
        seen.append((section, kind))
    assert ("selection", "k-least-noisy") in seen and ("controller", "computed-torque-pd") in seen
    assert {s for s, _ in seen} == set(registry.GROUPS)


# ---------------------------------------------------------------- the contract, through the plugin example
def test_a_plugin_check_fails_validation_with_its_toml_path(plugins):
    """k-least-noisy checks k against the graph; the CLI reports it like any built-in problem."""
    from typer.testing import CliRunner

    from noisesel.cli import app

    res = CliRunner().invoke(app, ["validate", str(CONFIGS / "omni_line.toml"), "--set",
                                   'selection={kind = "k-least-noisy", k = 2}'])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "selection.k: k = 2 exceeds the 1 neighbour(s)" in text and "Traceback" not in res.output
    # and once only, although the config has variants
    assert text.count("selection.k") == 1, text


def test_a_plugin_fmu_exposes_its_parameters_and_runs(plugins, tmp_path):
    """The FMU of a config with both plugins has their declared parameters, and co-simulates like simulate()."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from noisesel.fmu.master import cosimulate, export_all

    import noisesel

    cfg = with_overrides(load_config(CONFIGS / "paper.toml").variant("with-selection"), {
        "simulation.duration": 0.05,
        "selection": {"kind": "k-least-noisy", "k": 2}, "controller": {"kind": "computed-torque-pd", "kp": 30.0}})
    paths = export_all(cfg, tmp_path)   # backend auto: pythonfmu, since the plugins have no native twin
    md = read_model_description(str(paths[2]))
    assert md.coSimulation.needsExecutionTool is True
    by_name = {v.name: v for v in md.modelVariables}
    k = by_name["selection.k"]
    assert (k.causality, k.type, int(k.start)) == ("parameter", "Integer", 2)
    kp = by_name["controller.kp"]
    assert (kp.causality, kp.unit, float(kp.start)) == ("parameter", "1/s2", 30.0)
    assert validate_fmu(str(paths[2])) == []
    ref = noisesel.simulate(cfg)["base"]
    co = cosimulate(cfg, fmu_dir=tmp_path)["base"]
    assert np.abs(co.q - ref.q).max() <= 1e-9 and np.abs(co.tau - ref.tau).max() <= 1e-9


def test_the_plugin_example_needs_no_file_outside_its_own():
    """docs/architecture.md's promise: a plugin is its module and its pyproject.toml; the core never names it."""
    tracked = subprocess.run(["git", "ls-files", "tests/plugin_example"], cwd=ROOT, capture_output=True, text=True)
    files = sorted(tracked.stdout.split()) if tracked.returncode == 0 and tracked.stdout else sorted(
        str(p.relative_to(ROOT)) for p in PLUGIN_SRC.rglob("*")
        if p.is_file() and not {"build", "__pycache__"} & set(p.parts) and ".egg-info" not in str(p))
    assert files == ["tests/plugin_example/noisesel_example_plugins/__init__.py",
                     "tests/plugin_example/pyproject.toml"], files
    names = ("k-least-noisy", "computed-torque-pd", "KLeastNoisy", "ComputedTorquePD", "noisesel_example_plugins")
    core = [*sorted((ROOT / "noisesel").rglob("*.py")), *sorted((ROOT / "fmu").glob("*.py"))]
    mentions = [(p.relative_to(ROOT), n) for p in core for n in names if n in p.read_text()]
    assert mentions == [], mentions
    table = (ROOT / "docs" / "architecture.md").read_text()
    assert "| a selection policy |" in table and "your module and your `pyproject.toml`" in table


def test_a_plugin_config_cannot_be_a_native_fmu(plugins, tmp_path):
    """--backend native names why, and which backend to use instead; nothing is written."""
    from noisesel.errors import ConfigError
    from noisesel.fmu.export import export_fmu

    cfg = with_overrides(load_config(CONFIGS / "paper.toml").variant("with-selection"), {
        "selection": {"kind": "k-least-noisy", "k": 2}})
    with pytest.raises(ConfigError, match=r"k-least-noisy.*--backend python"):
        export_fmu(cfg, 1, tmp_path, "native")
    assert not list(tmp_path.iterdir())
