"""Plugins through entry points, the plugin contract, and the conformance of every kind."""

from __future__ import annotations

import contextlib
import importlib
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from noisesel.components import registry
from noisesel.config import load_config, with_overrides
from noisesel.config.build import build_graph, check_context
from noisesel.errors import ConfigError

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


@contextlib.contextmanager
def _installed(folder, name: str, entry: str):
    """A distribution ``name`` in ``folder`` whose only entry point is ``entry`` (a line of entry_points.txt
    under [noisesel.selection]), importable while the block runs."""
    dist = folder / f"{name}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[noisesel.selection]\n{entry}\n")
    sys.path.insert(0, str(folder))
    importlib.invalidate_caches()
    registry.clear_cache()
    try:
        yield
    finally:
        sys.path.remove(str(folder))
        registry.clear_cache()


def test_a_broken_plugin_is_skipped_with_a_warning(tmp_path):
    with _installed(tmp_path, "broken_plugin", "broken = no_such_module_xyz:Thing"):
        with pytest.warns(RuntimeWarning, match="skipping plugin 'broken'"):
            kinds = registry.kinds("selection")
        assert "noise-threshold" in kinds and "broken" not in kinds


# ---------------------------------------------------------------- conformance
def _all_kinds():
    # collected at call time, so that installed plugins are included
    return [(sec, kind, cls) for sec in registry.GROUPS for kind, cls in registry.kinds(sec).items()]


def test_every_kind_conforms(plugins, omni_model):
    """Every registered kind, built-ins and the example plugins, passes the shipped conformance check, on its
    reference scenario and on the paper's."""
    from noisesel.components.testing import check_component
    from noisesel.config.build import build_context

    # the filtered q with its variance in the messages: the scenario every built-in kind can run in
    # (information-weighted needs both, cusum the alarm; the others do not care)
    paper = with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.transmit": "estimate",
                                                                   "estimator.publish_position_variance": True,
                                                                   "estimator.cusum": {"level": 0.2}})
    ctx = build_context(paper, omni_model)  # with the graph and the noise schedule (the oracles need them)
    check_ctx = check_context(paper, omni_model, 4, build_graph(paper))
    seen = []
    for section, kind, cls in _all_kinds():
        check_component(cls)
        check_component(cls, build_ctx=ctx, check_ctx=check_ctx)
        seen.append((section, kind))
    assert ("selection", "k-least-noisy") in seen and ("controller", "computed-torque-pd") in seen
    assert {s for s, _ in seen} == set(registry.GROUPS)


def _policy(**methods):
    """A selection kind whose runtime object has the given methods (the rest of the contract is right)."""
    from typing import Literal

    from noisesel.components.base import Component

    runtime = type("Runtime", (), {"period": None, **methods})

    class Probe(Component):
        kind: Literal["probe"] = "probe"

        def build(self, ctx):
            return runtime()

    return Probe


def test_the_conformance_check_names_what_falls_short():
    from noisesel.components.testing import check_component

    good = _policy(weights=lambda self, nl, A, receivers: np.ones((len(receivers), *A.shape[:1], nl.shape[1])))
    check_component(good, "selection")
    cases = [
        (_policy(weights=lambda self, nl, A, receivers: np.ones((2, 2))), "weights() must be finite and non-negative"),
        (_policy(weights=lambda self, nl, A, receivers, postions=None: np.ones((4, 4, 3))),
         "declares ['postions'], which noisesel never passes"),
        (_policy(), "lacks weights of noisesel.components.protocols.SelectionPolicy"),
        (_policy(weights=lambda self, nl, A, receivers: 1 / 0), "one step raised ZeroDivisionError"),
    ]
    for cls, msg in cases:
        with pytest.raises(AssertionError, match=re.escape(msg)):
            check_component(cls, "selection")
    with pytest.raises(ValueError, match="give section="):
        check_component(good)


def test_registration_refuses_a_kind_that_would_fail_silently():
    """The registration checks: what used to load and then misbehave (a plain pydantic sub-model loses its
    FMU parameters, a default that its own field refuses, a field shadowing the contract)."""
    from typing import Literal

    from pydantic import BaseModel

    from noisesel.components.base import Component, param

    class Plain(BaseModel):
        gain: float = param(1.0, description="g", unit="1", fmu="scalar")

    with pytest.warns(UserWarning, match="shadows an attribute"):
        class Broken(Component):
            kind: Literal["Broken_Kind"] = "Broken_Kind"
            rate: float = param(-1.0, gt=0, description="r", unit="furlong/s")
            check: int = 0
            nested: Plain = Plain()

            def advice(self, context):
                return []

    found = " | ".join(registry.contract_problems(Broken))
    for msg in ("kind 'Broken_Kind' must be lower-case words joined by '-'", "does not define build(self, ctx)",
                "advice takes (context)", "unit 'furlong/s' is not one FMI can express",
                "its default -1.0 does not validate", "the field shadows the contract's check",
                "the nested section Plain must derive from noisesel.components.base.Section"):
        assert msg in found, (msg, found)
    assert all(registry.contract_problems(c) == [] for s in registry.GROUPS for c in registry.builtin_kinds(s).values())


def test_a_plugin_that_breaks_the_contract_is_skipped_with_its_problems(tmp_path):
    (tmp_path / "bad_kind_plugin.py").write_text(
        "from typing import Literal\nfrom noisesel.components.base import Component\n\n"
        "class NoBuild(Component):\n    kind: Literal['no-build'] = 'no-build'\n")
    try:
        with _installed(tmp_path, "bad_kind_plugin", "no-build = bad_kind_plugin:NoBuild"):
            with pytest.warns(RuntimeWarning, match=r"skipping plugin 'no-build'.*NoBuild does not define build"):
                kinds = registry.kinds("selection")
            assert "no-build" not in kinds
    finally:
        sys.modules.pop("bad_kind_plugin", None)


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

    import noisesel
    from noisesel.fmu.master import cosimulate, export_all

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
