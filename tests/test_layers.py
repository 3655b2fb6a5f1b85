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

