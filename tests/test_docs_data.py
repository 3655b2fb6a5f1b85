"""Every table of the study documents names the data it comes from, and that data is in the repository."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ["docs/study.md", "docs/reproduction.md"]
#: a link or a code span that names a file or folder under docs/data
_REF = re.compile(r"\]\(((?:\.\./)?(?:docs/)?data/[^)\s#]+)\)|`((?:docs/)?data/[^`\s]+)`")


def _tables(lines: list[str]):
    """``(first line number, the section's text up to just after the table)`` for each Markdown table."""
    section, i = 0, 0
    while i < len(lines):
        if lines[i].startswith("#"):
            section = i
        if lines[i].startswith("|") and (i == 0 or not lines[i - 1].startswith("|")):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            yield i + 1, "\n".join(lines[section:j + 3])
            i = j
        i += 1


@pytest.mark.parametrize("doc", DOCS)
def test_every_table_names_an_existing_data_file(doc):
    lines = (ROOT / doc).read_text().splitlines()
    missing = []
    for line, text in _tables(lines):
        paths = [a or b for a, b in _REF.findall(text)]
        if not any((ROOT / "docs" / p.removeprefix("../").removeprefix("docs/")).exists() for p in paths):
            missing.append(f"{doc}:{line} names {paths or 'no file under docs/data'}")
    assert not missing, "\n".join(missing)
