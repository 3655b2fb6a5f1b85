"""Files that ship inside the package: the example configs and the Phantom Omni URDF.

``configs/`` and ``urdf/`` at the top of the repository are the files users
edit and cite.  The package carries them as package data
(``noisesel/data/configs``, ``noisesel/data/urdf``), so that the tooling
(``noisesel bench``, ``noisesel figures``) works from an installed wheel,
wherever it is run.  Nothing here looks outside the installed package.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from noisesel.errors import ConfigError, Problem

__all__ = ["data_file", "shipped_config", "omni_urdf"]


def data_file(*parts: str) -> Path:
    """The path of a file shipped in ``noisesel/data`` (``data_file("configs", "paper.toml")``)."""
    path = Path(str(importlib.resources.files("noisesel").joinpath("data", *parts)))
    if not path.is_file():
        raise ConfigError(Problem("/".join(parts), "this file should ship with noisesel but is missing; "
                                  "reinstall noisesel"))
    return path


def shipped_config(name: str) -> Path:
    """One of the example configs, by file stem: ``shipped_config("paper")``."""
    return data_file("configs", f"{name}.toml")


def omni_urdf() -> Path:
    """The Phantom Omni URDF of Table 1 (``docs/model.md``)."""
    return data_file("urdf", "phantom_omni.urdf")
