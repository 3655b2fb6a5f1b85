"""Writing files so that a reader never sees half of one, and the checks that an output path may be
written (before any work, so that a refusal costs nothing)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

from noisesel.errors import ConfigError, Problem

__all__ = ["write_atomic", "process_gone", "remove_orphans", "check_parents", "check_folder_out", "check_json_out", "check_archive_out", "check_fmu_out",
           "check_ssp_out"]


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place.

    An ``OSError`` without a file name (a full disk on write) is raised with ``path`` as its name, so
    that the message says where.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.filename is None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def process_gone(pid: int) -> bool:
    """Whether no process ``pid`` exists (False when it runs, or when that cannot be told)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError, OSError):
        return False
    return False


def remove_orphans(folder: Path) -> list[Path]:
    """Remove the hidden ``.<name>.partial-<pid>`` files that :func:`write_atomic` left in ``folder`` when
    its process was killed mid-write (the process is gone); return them."""
    gone = []
    for p in Path(folder).glob(".*.partial-*"):
        pid = p.name.rpartition("-")[2]
        if pid.isdigit() and p.is_file() and not p.is_symlink() and process_gone(int(pid)):
            p.unlink(missing_ok=True)
            gone.append(p)
    return gone


def check_parents(path: Path, where: str) -> None:
    """The nearest existing ancestor of ``path`` is a folder (so ``path`` can be created)."""
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(Problem(where, f"{parent} is a file, so {path} cannot be created"))
            return


def check_folder_out(path: Path, where: str) -> None:
    """``path`` is an existing folder or can be created as one."""
    if path.exists() and not path.is_dir():
        raise ConfigError(Problem(where, f"{path} is an existing file, not a folder; it was left untouched"))
    check_parents(path, where)


def check_json_out(path: Optional[Path], where: str = "--json") -> None:
    """``path`` can be written: new, or an earlier JSON file (never a folder or another kind of file)."""
    if path is None:
        return
    if path.is_dir():
        raise ConfigError(Problem(where, f"{path} is a folder; give a file name such as results.json"))
    if path.exists():
        import json

        try:
            json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise ConfigError(Problem(where, f"{path} exists and is not a JSON file; it was left untouched "
                                      "(--json replaces only an earlier JSON file)")) from None
    check_parents(path, where)


def check_archive_out(path: Path, where: str, member: str, what: str, suffix: str) -> bool:
    """An archive may be written at ``path``: new, or replacing an earlier one of its kind (a zip holding
    ``member``).  Returns True if it replaces one."""
    import zipfile

    if path.is_dir():
        raise ConfigError(Problem(where, f"{path} is a folder; name a {suffix} file or a folder without that "
                                  "suffix"))
    if path.exists():
        try:
            with zipfile.ZipFile(path) as z:
                ok = member in z.namelist()
        except (OSError, zipfile.BadZipFile):
            ok = False
        if not ok:
            raise ConfigError(Problem(where, f"{path} exists and is not {what}; it was left untouched"))
        return True
    check_parents(path, where)
    return False


def check_fmu_out(path: Path, where: str = "--out") -> bool:
    """An FMU may be written at ``path``: new, or replacing an earlier FMU.  Returns True if it replaces one."""
    return check_archive_out(path, where, "modelDescription.xml", "an FMU", ".fmu")


def check_ssp_out(dest: Path) -> bool:
    """An SSP may be written at ``dest``: new, or replacing an earlier SSP archive.  Returns True if it replaces one."""
    return check_archive_out(dest, "--out", "SystemStructure.ssd", "an SSP archive", ".ssp")
