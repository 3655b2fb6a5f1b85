"""Snapshot the build environment's C++ dependencies where the next build finds them again (CMakeLists.txt).

pip builds every install in a new temporary environment, so the include paths of Pinocchio, boost,
Eigen and nanobind change from one build to the next, and with them every compile command: a second
``pip install`` of the same checkout would compile everything again.  This script copies what the
compile needs (the cmeel prefix, nanobind, the FMI headers) to ``DEST/<stamp>/``, where ``stamp`` is
a digest of the dependencies' versions, once; later builds with the same versions reuse the copy,
whose paths and file times do not change, so ninja finds nothing to do.  Files are hard-linked where
the file system allows (no extra space), copied otherwise.

Usage: ``python stable_deps.py DEST`` prints the snapshot's folder.  Run by CMake, not installed.
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
import json
import os
import shutil
import sys
from pathlib import Path

#: the distributions whose files the compile reads
DISTRIBUTIONS = ("libpinocchio", "libcoal", "cmeel-boost", "cmeel-eigen", "cmeel-urdfdom", "cmeel-urdfdom-headers",
                 "cmeel-console-bridge", "cmeel-tinyxml2", "cmeel-assimp", "cmeel-octomap", "cmeel-qhull",
                 "cmeel-zlib", "nanobind", "fmpy")
#: parts of the cmeel prefix the compile never reads
SKIP = {"example-robot-data", "doc", "man"}


def _versions() -> dict[str, str]:
    out = {}
    for name in DISTRIBUTIONS:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            continue
    return out


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _copy(src: Path, dst: Path) -> None:
    shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy,
                    ignore=lambda d, names: [n for n in names if n in SKIP or n == "__pycache__"])


def _sources() -> dict[str, Path]:
    import cmeel
    import fmpy
    import nanobind

    prefix = Path(cmeel.__path__[0]).parent / "cmeel.prefix"
    fmi = Path(fmpy.__file__).parent / "c-code"
    return {"cmeel.prefix": prefix, "nanobind": Path(nanobind.__file__).parent, "fmi": fmi}


def snapshot(dest: Path) -> Path:
    versions = _versions()
    missing = [d for d in ("libpinocchio", "nanobind", "fmpy", "cmeel-eigen") if d not in versions]
    if missing:
        raise SystemExit(f"the build environment lacks {', '.join(missing)} (pyproject.toml's build-system "
                         "requires them)")
    stamp = hashlib.sha256(json.dumps([versions, sys.version], sort_keys=True).encode()).hexdigest()[:16]
    root = dest / stamp
    if (root / "complete").is_file():
        return root
    sources = _sources()
    for name, src in sources.items():
        if not src.is_dir():
            raise SystemExit(f"{name} was not found in the build environment (looked in {src})")
    dest.mkdir(parents=True, exist_ok=True)
    tmp = dest / f".{stamp}.{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for name, src in sources.items():
        _copy(src, tmp / name)
    (tmp / "versions.json").write_text(json.dumps(versions, indent=1, sort_keys=True) + "\n")
    (tmp / "complete").write_text("")
    try:
        tmp.rename(root)
    except OSError:  # another build made it meanwhile (or an incomplete one is in the way)
        if (root / "complete").is_file():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            shutil.rmtree(root, ignore_errors=True)
            tmp.rename(root)
    for old in dest.iterdir():  # snapshots of other versions are never read again
        if old.name != root.name and not old.name.startswith("."):
            shutil.rmtree(old, ignore_errors=True)
    return root


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: stable_deps.py DEST")
    print(snapshot(Path(sys.argv[1])))
