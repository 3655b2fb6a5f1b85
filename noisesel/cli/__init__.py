"""The ``noisesel`` command line: one module per command group over :mod:`noisesel.cli.app`.

=========================  ==========================================
module                     commands
=========================  ==========================================
:mod:`.run`                ``run``
:mod:`.sweep`              ``sweep``
:mod:`.cosim`              ``cosim``
:mod:`.fmu`                ``export-fmu``, ``export-ssp``
:mod:`.inspect`            ``validate``, ``schema``, ``robots``, ``check-model``, ``figures``
:mod:`.bench`              ``bench``
=========================  ==========================================

The commands hold options and printing; what they check and the texts they print come from the library
(:mod:`noisesel.files`, :mod:`noisesel.sim.diagnostics`, :mod:`noisesel.study.report`).
"""

import sys

from noisesel.cli import bench, cosim, fmu, inspect, run, sweep, view  # noqa: F401  (each registers its commands)
from noisesel.cli.app import app

__all__ = ["app", "main"]


def main() -> None:  # pragma: no cover - console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
