"""Checks on the FMU and SSP archives a command is given, before anything extracts them.

An FMU or an SSP is a zip file.  Before noisesel, fmpy or libcosim unpack one, every entry is checked:
no absolute path, drive letter or backslash, no ``..`` that climbs out of the folder it is unpacked
into, no symbolic link, and sizes a disk can hold.  The FMUs inside an SSP are checked the same way.
A violation is a :class:`~noisesel.errors.ConfigError` naming the archive and the entry.
"""

from __future__ import annotations

import io
import stat
import zipfile
from pathlib import Path, PurePosixPath

from noisesel.errors import ConfigError, Problem

__all__ = ["check_archive", "read_member"]

#: at most this many entries, and this many bytes unpacked, per archive (the paper's SSP: 13 entries, 90 MB)
MAX_ENTRIES = 10_000
MAX_UNPACKED = 4 * 1024 ** 3
#: nested archives (the FMUs of an SSP) are opened in memory up to this size each
MAX_NESTED = 1024 ** 3


def _entry_problem(name: str, info: zipfile.ZipInfo) -> str | None:
    if "\\" in name:
        return "has a backslash in its path"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "is an absolute path"
    if any(part == ".." for part in PurePosixPath(name).parts):
        return "climbs out of the archive's folder ('..')"
    if stat.S_ISLNK(info.external_attr >> 16):
        return "is a symbolic link"
    return None


def _check(z: zipfile.ZipFile, label: str, where: str, nested: bool) -> None:
    infos = z.infolist()
    if len(infos) > MAX_ENTRIES:
        raise ConfigError(Problem(where, f"{label} has {len(infos)} entries (at most {MAX_ENTRIES})"))
    total = 0
    for info in infos:
        why = _entry_problem(info.filename, info)
        if why:
            raise ConfigError(Problem(where, f"{label}: entry {info.filename!r} {why}; refusing to unpack it"))
        total += info.file_size
        if total > MAX_UNPACKED:
            raise ConfigError(Problem(where, f"{label} unpacks to more than {MAX_UNPACKED / 1024 ** 3:g} GiB"))
    if nested:
        for info in infos:
            if info.filename.lower().endswith(".fmu") and not info.is_dir():
                if info.file_size > MAX_NESTED:
                    raise ConfigError(Problem(where, f"{label}: {info.filename} is larger than "
                                              f"{MAX_NESTED / 1024 ** 3:g} GiB"))
                try:
                    inner = zipfile.ZipFile(io.BytesIO(z.read(info)))
                except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as exc:
                    raise ConfigError(Problem(where, f"{label}: {info.filename} is not a zip archive "
                                              f"({exc})")) from None
                with inner:
                    _check(inner, f"{label}: {info.filename}", where, nested=False)


def check_archive(path: Path, where: str, kind: str = "archive") -> None:
    """Refuse an archive at ``path`` that is not a zip file or that has an entry unsafe to unpack.

    ``where`` names the option or field in the error; ``kind`` words it (``"FMU"``, ``"SSP"``).  An SSP's
    nested FMUs are checked too.
    """
    path = Path(path)
    label = f"{kind} {path}"
    if not path.is_file():
        raise ConfigError(Problem(where, f"{path} is not a file"))
    try:
        with zipfile.ZipFile(path) as z:
            _check(z, label, where, nested=True)
    except zipfile.BadZipFile as exc:
        raise ConfigError(Problem(where, f"{label} is not a zip archive ({exc})")) from None
    except (zipfile.LargeZipFile, EOFError, OSError) as exc:
        raise ConfigError(Problem(where, f"{label} cannot be read: {exc}")) from None


def read_member(path: Path, member: str, where: str, limit: int = 64 * 1024 ** 2) -> bytes:
    """The bytes of ``member`` of the (checked) archive at ``path``; a clear error when it is missing or huge.

    ``member`` may name an entry inside a nested archive as ``outer.fmu!inner/path``.
    """
    outer, _, inner = member.partition("!")
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo(outer)
            if info.file_size > (MAX_NESTED if inner else limit):
                raise ConfigError(Problem(where, f"{path}: {outer} is too large to read"))
            data = z.read(info)
        if inner:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                info = z.getinfo(inner)
                if info.file_size > limit:
                    raise ConfigError(Problem(where, f"{path}: {member} is too large to read"))
                data = z.read(info)
    except KeyError:
        raise ConfigError(Problem(where, f"{path} has no {member}")) from None
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ConfigError(Problem(where, f"{path}: {member} cannot be read ({exc})")) from None
    return data
