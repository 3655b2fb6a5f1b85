"""The ``noisesel`` application, its shared options and helpers.

Every command is wrapped in :func:`user_errors`: a :class:`~noisesel.errors.ConfigError` (or a file
system refusal) is one message on stderr and exit code 2, without a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import signal
import threading
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console

from noisesel.errors import ConfigError, Problem

app = typer.Typer(
    name="noisesel",
    help="Noise-estimation-based neighbour selection for networked manipulators.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # plain click help: typer's rich panels print "<bool>" after every flag with the click this installs
    rich_markup_mode=None,
)


console = Console()


err_console = Console(stderr=True)


SET_HELP = ("Override a config value: key=value, the value read as TOML (a bare word as text); repeatable. "
            "E.g. --set controller.kappa=6, --set 'selection.xi=[0.1, 0.1, 0.1]'. Applies to every variant, "
            "except where a variant sets that key itself (the variant's value wins).")


def examples(cmd: str, extra: str = "", variant: bool = True) -> str:
    """The epilog of a command that takes --set: examples, and how overrides meet variants."""
    head = f"noisesel {cmd} configs/paper.toml{extra}"
    return (f"Examples: {head} --set controller.kappa=6 ; {head} --set 'selection.xi=[0.1,0.1,0.1]'"
            + (" --variant with-selection" if variant else "") + f" ; {head} --set simulation.duration=2 --set "
            "output.decimation=10. --set values are TOML and apply to every variant (a variant's own setting of the "
            "same key wins).")


VARIANT_HELP = ("Run only this variant of simulation.variants, e.g. --variant with-selection (repeatable; "
                "default: every variant).")


BACKEND_HELP = ("FMU backend: native (the compiled core; no Python needed at the importer), python (pythonfmu) "
                "or auto (native whenever every component of the config has a native implementation).")


class Terminated(KeyboardInterrupt):
    """A SIGTERM, raised where a Ctrl-C would be, so that both leave the same clean state behind."""


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread (a no-op in other threads)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def interrupt_exit(exc: KeyboardInterrupt) -> tuple[str, int]:
    """How to name an interruption, and its exit code: 143 for SIGTERM, 130 for Ctrl-C (128 + the signal)."""
    return ("terminated", 128 + signal.SIGTERM) if isinstance(exc, Terminated) else ("interrupted", 130)


def user_errors(fn: Callable) -> Callable:
    """Map user-fixable errors to exit code 2 with a one-screen message; Ctrl-C and SIGTERM to 130 and 143
    (a command that leaves something behind says what, before this catches it)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with sigterm_as_interrupt():
                return fn(*args, **kwargs)
        except KeyboardInterrupt as exc:
            what, code = interrupt_exit(exc)
            err_console.print(f"[bold red]{what}[/]", highlight=False)
            raise typer.Exit(code=code) from None
        except ConfigError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None
        except (PermissionError, IsADirectoryError, NotADirectoryError) as exc:
            # the file system refused (a read-only --out, say): what and where, not a traceback
            err_console.print(f"[bold red]error:[/] {exc.strerror or exc}: {exc.filename or ''}", highlight=False,
                              markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.ENAMETOOLONG):
                raise
            err_console.print(f"[bold red]error:[/] {exc.strerror}: {exc.filename or ''}", highlight=False,
                              markup=True, soft_wrap=True)
            raise typer.Exit(code=2) from None

    return wrapper


def _version(value: bool) -> None:
    if value:
        from noisesel._version import __version__

        console.print(f"noisesel {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Noise-estimation-based neighbour selection for networked manipulators."""


def parse_sets(items: list[str]) -> dict:
    """``key=value`` pairs; values are read as TOML (so 4, 0.1, true, [1, 2], "x"), else as text."""
    import tomllib

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(Problem("--set", f"expected key=value, got {item!r}"))
        key, raw = item.split("=", 1)
        if not key.strip() or any(not part.strip() for part in key.split(".")):
            raise ConfigError(Problem("--set", f"{item!r}: the key must be a dotted config path such as "
                                      "controller.kappa"))
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except RecursionError:
            raise ConfigError(Problem(f"--set {key.strip()}", "the value is nested too deeply")) from None
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out


def load_with_overrides(config: Path, sets: list[str], seed: Optional[int]):
    from noisesel.config import load_config, with_overrides

    cfg = load_config(config)
    overrides = parse_sets(sets)
    if seed is not None:
        overrides["simulation.seed"] = seed
    return with_overrides(cfg, overrides) if overrides else cfg


def results_dir(cfg, out: Optional[Path], suffix: str = "") -> tuple[Path, str]:
    """The results folder of a run and how to name it in a message: --out, else output.dir, else results/<name>."""
    if out is not None:
        return out, "--out"
    if cfg.output.dir:
        d = cfg.base_dir / cfg.output.dir
        return d.with_name(d.name + suffix), "output.dir"
    d = Path("results") / f"{cfg.name}{suffix}"
    return d, f"--out (default {d})"


def check_results_out(out_dir: Path, where: str) -> None:
    """Refuse an output folder that is not noisesel's to replace, before any work; announce a replacement."""
    from noisesel.study.report import check_out_dir

    if check_out_dir(out_dir, where):
        console.print(f"replacing the earlier results in [bold]{out_dir}[/]", highlight=False)
