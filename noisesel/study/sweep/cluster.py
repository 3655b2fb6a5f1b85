"""Where a sweep's runs execute: a local Dask cluster, or any cluster by address.

The local cluster has N worker processes with one thread each, listens on
127.0.0.1 only and has no dashboard.  A remote scheduler is reached within
``timeout`` seconds or not at all (a :class:`ConfigError` naming
``--scheduler``), must have at least one worker, and its workers must run the
same noisesel version as this process (their numbers would differ otherwise).
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

from noisesel.errors import ConfigError, Problem

__all__ = ["TLS", "PINNED_ENV", "open_client", "check_options", "check_scheduler_address"]

#: thread counts pinned in the local workers (each run is single-threaded; the workers use the cores)
PINNED_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


@dataclass(frozen=True)
class TLS:
    """distributed's TLS settings for a remote scheduler (all three files, or none)."""

    ca_file: Optional[Path] = None
    cert: Optional[Path] = None
    key: Optional[Path] = None

    def given(self) -> bool:
        return any((self.ca_file, self.cert, self.key))

    def security(self):
        from distributed.security import Security

        names = {"--tls-ca-file": self.ca_file, "--tls-cert": self.cert, "--tls-key": self.key}
        missing = [k for k, v in names.items() if v is None]
        if missing:
            raise ConfigError(Problem(missing[0], "TLS needs --tls-ca-file, --tls-cert and --tls-key together"))
        for opt, p in names.items():
            if not Path(p).is_file():
                raise ConfigError(Problem(opt, f"{p}: no such file"))
        return Security(tls_ca_file=str(self.ca_file), tls_client_cert=str(self.cert),
                        tls_client_key=str(self.key), require_encryption=True)


def check_scheduler_address(text: str) -> str:
    """``local`` or ``tcp://host:port`` / ``tls://host:port``."""
    if text == "local":
        return text
    proto, sep, rest = text.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or proto not in ("tcp", "tls") or not colon or not host or not port.isdigit():
        raise ConfigError(Problem("--scheduler", f"{text!r}: give 'local' or a scheduler address such as "
                                  "tcp://10.0.0.5:8786 (tls://... with the --tls-* options)"))
    return text


def _worker_version() -> str:
    from noisesel._version import __version__

    return __version__


def check_options(scheduler: str, workers: Optional[int], tls: TLS):
    """Refuse options that do not go together; return the remote cluster's Security (or None)."""
    scheduler = check_scheduler_address(scheduler)
    if scheduler == "local":
        if tls.given():
            raise ConfigError(Problem("--tls-ca-file", "the TLS options are for a remote --scheduler; the local "
                                      "cluster listens on 127.0.0.1 only"))
        return None
    if workers is not None:
        raise ConfigError(Problem("--workers", "a remote cluster has the workers it was started with; "
                                  "--workers is for the local cluster"))
    security = tls.security() if tls.given() else None
    if scheduler.startswith("tls://") and security is None:
        raise ConfigError(Problem("--scheduler", "a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key"))
    return security


def _probe_scheduler(address: str, timeout: float) -> None:
    """Refuse a ``tcp://`` address whose server is not a Dask scheduler, within ``timeout``.

    A Dask server sends its handshake as soon as a connection opens: a message whose first 8 bytes are
    its length (little-endian). A server that sends nothing (an HTTP server waits for a request) or
    sends a length no handshake has would otherwise leave the client waiting, or allocating, forever.
    """
    import socket
    import struct
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise ConfigError(Problem("--scheduler", f"{address!r} is not tcp://HOST:PORT"))
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise ConfigError(Problem("--scheduler", f"{address} accepted the connection but sent no Dask handshake "
                                  f"within {timeout:g} s: is it a Dask scheduler? (--connect-timeout)")) from None
    except OSError as exc:
        raise ConfigError(Problem("--scheduler", f"cannot reach {address} within {timeout:g} s "
                                  f"({type(exc).__name__}: {exc})")) from None
    size = struct.unpack("<Q", head)[0] if len(head) == 8 else 0
    if not 0 < size < 1 << 20:
        raise ConfigError(Problem("--scheduler", f"{address} is not a Dask scheduler (its first bytes are not a "
                                  "Dask handshake)"))


@contextlib.contextmanager
def open_client(scheduler: str = "local", workers: Optional[int] = None, tls: TLS = TLS(),
                timeout: float = 5.0) -> Iterator:
    """A connected ``distributed.Client``; the local cluster, if any, is shut down on exit."""
    from distributed import Client, LocalCluster

    from noisesel._version import __version__

    security = check_options(scheduler, workers, tls)
    if scheduler == "local":
        n = workers or os.cpu_count() or 1
        import dask

        # no dashboard; the scheduler's plain HTTP endpoints (health, metrics) on a free loopback port
        from distributed.security import Security

        # loopback keeps other machines out, not other users of this one: TLS with a key made for this
        # cluster alone, so that only this process and its workers can talk to the scheduler
        local_security = Security.temporary()
        # the workers log at CRITICAL only: a run's own failure reaches the user through its record, a dead
        # worker through the lost runs, and on Ctrl-C a worker still sending a result to the closing client
        # would otherwise print that broken stream's traceback after the "interrupted" line
        with dask.config.set({"distributed.scheduler.dashboard.address": "127.0.0.1:0"}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.CRITICAL, env=dict(PINNED_ENV),
                                   security=local_security, protocol="tls://")
        client = Client(cluster, security=local_security)
        try:
            yield client
        finally:
            client.close(timeout=10)
            cluster.close(timeout=10)
        return
    if scheduler.startswith("tcp://"):
        _probe_scheduler(scheduler, timeout)
    try:
        client = Client(scheduler, timeout=timeout, security=security)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(Problem("--scheduler", f"cannot reach {scheduler} within {timeout:g} s "
                                  f"({type(exc).__name__}: {exc})")) from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ConfigError(Problem("--scheduler", f"{scheduler} has no workers (start some with "
                                      f"'dask worker {scheduler} --nthreads 1')")) from None
        versions = client.run(_worker_version)
        wrong = {w: v for w, v in versions.items() if v != __version__}
        if wrong:
            w, v = next(iter(wrong.items()))
            raise ConfigError(Problem("--scheduler", f"worker {w} runs noisesel {v}, this process {__version__}; "
                                      "install the same version on every worker"))
        yield client
    finally:
        client.close(timeout=10)
