"""The package's layers (pyproject.toml [tool.importlinter]) hold, the check can fail, and the architecture
document lists every module."""

import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path, package_root: Path) -> subprocess.CompletedProcess:
    """import-linter over the copy of the package in ``package_root``: ``-S`` keeps the editable install's
    path hook (a .pth file) from redirecting ``noisesel`` to the checkout."""
    code = (f"import sys; sys.path[:0] = [{str(package_root)!r}, {sysconfig.get_paths()['purelib']!r}]; "
            "sys.argv[0] = 'lint-imports'; from importlinter.cli import lint_imports_command; "
            "sys.exit(lint_imports_command())")
    return subprocess.run([sys.executable, "-S", "-c", code, "--no-cache", "--config", str(ROOT / "pyproject.toml")],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


def _copy(tmp_path: Path) -> Path:
    """The package's Python sources, alone, in ``tmp_path`` (no compiled core, no data links)."""
    dest = tmp_path / "noisesel"
    shutil.copytree(ROOT / "noisesel", dest, symlinks=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "data", "*.cpp", "*.hpp"))
    (dest / "fmu_slave").unlink()
    shutil.copytree(ROOT / "fmu", dest / "fmu_slave", ignore=shutil.ignore_patterns("native", "__pycache__"))
    return tmp_path


@pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e '.[test]')")
def test_the_layers_and_the_acyclic_contract_are_kept(tmp_path):
    res = _lint(tmp_path, _copy(tmp_path))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "2 kept, 0 broken" in res.stdout


@pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e '.[test]')")
@pytest.mark.parametrize("where, line, broken", [
    # a component reaching up into the simulation, inside a function: a deferred cycle, still refused
    ("components/control.py", "def _up():\n    from noisesel.sim import scenario  # noqa\n", "layers"),
    # two siblings of one package importing each other
    ("model/robot.py", "def _side():\n    from noisesel.model import plant  # noqa\n", "no import cycles"),
])
def test_an_import_against_the_layers_breaks_the_contract(tmp_path, where, line, broken):
    src = _copy(tmp_path)
    path = src / "noisesel" / where
    path.write_text(path.read_text() + "\n\n" + line)
    res = _lint(tmp_path, src)
    assert res.returncode == 1 and re.search(rf"{broken}.* BROKEN", res.stdout), res.stdout



@pytest.mark.parametrize("old, name, new", [
    ("noisesel.base", "Component", "noisesel.components.base"),
    ("noisesel.control", "ControlInputs", "noisesel.components.control"),
    ("noisesel.graph", "Graph", "noisesel.model.graph"),
    ("noisesel.fmu_export", "export_fmu", "noisesel.fmu.export"),
    ("noisesel.fmu_export", "base_units", "noisesel.units"),
    ("noisesel.build", "build_follower", "noisesel.sim.follower"),
    ("noisesel.build", "load_robot", "noisesel.config.build"),
    ("noisesel.native.engine", "engine_config", "noisesel.sim.native"),
])
def test_an_old_path_still_imports_with_a_deprecation_warning(old, name, new):
    import importlib

    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=rf"{re.escape(old)} moved to .*{re.escape(new)}") as rec:
        mod = importlib.import_module(old)
    assert getattr(mod, name) is getattr(importlib.import_module(new), name)
    assert rec[0].filename == __file__  # attributed to the importing line, not to importlib
    sys.modules.pop(old, None)


def test_the_public_api_and_the_console_script_are_where_they_were():
    import noisesel
    from noisesel import cli, config, sim

    for name in ("load_config", "with_overrides", "simulate", "RobotModel", "ConfigError", "DivergenceError",
                 "SimulationResult", "Results", "write_results"):
        assert getattr(noisesel, name) is not None
    assert config.load_config is noisesel.load_config and sim.simulate is noisesel.simulate
    assert callable(cli.main)
    text = (ROOT / "pyproject.toml").read_text()
    assert 'noisesel = "noisesel.cli:main"' in text


def test_the_architecture_document_lists_every_module():
    doc = (ROOT / "docs/architecture.md").read_text()
    mods = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "noisesel").rglob("*.py")
                  if "__pycache__" not in p.parts and "fmu_slave" not in p.parts and p.name != "__init__.py")
    missing = [m for m in mods if f"`{m}`" not in doc]
    assert not missing, f"docs/architecture.md does not list {missing}"
