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


def test_relative_links_and_images_in_docs_exist():
    """Every relative link or image in README.md and docs/*.md points at a file that exists."""
    import re

    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not missing, missing
