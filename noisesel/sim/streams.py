"""The random streams and the time-driven inputs of a run, drawn by the compiled core.

Every random number of a run is a pure function of (seed, stream, agent, step, index): Philox4x64-10 and
the transforms of ``noisesel/native/streams.hpp``, which the extension serves to Python and the plant FMUs
run in their library.  So every engine draws the same numbers by construction, for any duration and from
any starting step; adding an agent does not change the others' noise, and a scenario's variants share
their realisations.  What is drawn from them (the readings' errors with their law, schedule and sensor
faults; the process noise) is ``noisesel/native/inputs.hpp``, set by the core's inputs section
(:func:`input_settings`, the ``EngineConfig`` keys ``simulation.seed``, ``noise.*``, ``faults.sensor`` and
``leader.*``).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

__all__ = ["STREAM_INITIAL", "STREAM_MEASUREMENT", "STREAM_PROCESS", "STREAM_SHAPE", "STREAM_FAULTS", "INPUT_KEYS",
           "phase_starts", "input_defaults", "input_settings", "Inputs", "initial_uniforms", "noise_source"]

#: the keys of the core's inputs section (``EngineConfig``): what the plants sense and the leader plays
INPUT_KEYS = ("simulation.seed", "noise.streams", "noise.distribution.kind", "noise.distribution.dof",
              "noise.distribution.fraction", "noise.distribution.scale", "noise.distribution.rho",
              "noise.phase_start", "noise.std", "noise.process", "faults.sensor", "leader.offset",
              "leader.amplitude", "leader.frequency", "leader.phase")
LEADER_KEYS = INPUT_KEYS[-4:]


def _native():
    from noisesel.native import _native

    return _native

#: the streams (the Philox key's second word, ``streams.hpp``): the plants' initial positions, the sensor
#: noise's Gaussian part, the process noise, the extra draws of a non-Gaussian sensor law (so that its
#: Gaussian part is the same as the Gaussian noise's, paired by seed), a sensor fault's own draws (the
#: counter's agent word is then the fault's index in the ``faults`` list)
STREAM_INITIAL, STREAM_MEASUREMENT, STREAM_PROCESS, STREAM_SHAPE, STREAM_FAULTS = 0, 1, 2, 3, 4


def phase_starts(times: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The first step of each noise phase starting at ``times`` and the phases kept: step k is in the last
    phase with ``times[i] <= k h`` (``k h`` as the engines compute the communication points).  A phase that
    another one overtakes within the same step never applies and is dropped."""
    starts = []
    for t in np.asarray(times, dtype=float):
        k = max(0, int(math.ceil(t / h)))
        while k > 0 and (k - 1) * h >= t:
            k -= 1
        while k * h < t:
            k += 1
        starts.append(k)
    keep = [i for i in range(len(starts)) if i + 1 == len(starts) or starts[i + 1] > starts[i]]
    out = np.array([starts[i] for i in keep], dtype=float)
    out[0] = 0.0
    return out, np.array(keep, dtype=int)


def input_settings(sc, agents: Optional[Sequence[int]] = None) -> dict:
    """The core's inputs section (``noisesel/native/config.hpp``) for the local agents ``agents`` (0-based, all
    by default) of scenario ``sc``: the seed, the law, the schedule's standard deviations, the process noise,
    the sensor faults and the leader's sinusoid (empty when the leader kind has no native form)."""
    from noisesel.components.base import BuildContext

    cfg = sc.cfg
    agents = list(range(sc.n)) if agents is None else [int(a) for a in agents]
    starts, keep = phase_starts(sc.noise_times, sc.h)
    std = np.stack([np.sqrt(vp)[:, : sc.p] for vp in sc.var_phase])[keep][:, agents]
    process = sc.process_density if np.any(sc.process_density > 0) else np.zeros(0)
    out = input_defaults()
    # the law's kind and parameters are its fields (noisesel/config/schema.py), keyed by their TOML paths
    out.update({f"noise.distribution.{k}": v for k, v in cfg.noise.distribution.model_dump().items()})
    out.update({"simulation.seed": float(cfg.simulation.seed), "noise.streams": np.array(agents, dtype=float),
                "noise.phase_start": starts, "noise.std": np.ascontiguousarray(std), "noise.process": process,
                "faults.sensor": sc.faults().sensor_rows(agents)})
    out.update(cfg.leader.native_spec(BuildContext(sc.robot, sc.n, sc.h)) or {})
    return out


def input_defaults() -> dict:
    """The inputs section as the core declares it by default (empty: nothing drawn or played): what the
    engines that run followers only (the extension's, a follower FMU's) hand the core."""
    d = _native().EngineConfig.partial({}).to_dict()
    return {k: d[k] for k in INPUT_KEYS}


def _config(sc, agents, p: int):
    d = {"n": len(agents), "n_net": sc.n, "noise.sensor_period": float(sc.h),
         "estimator.ukf.measure": "full" if p == 2 * sc.m else "position", **input_settings(sc, agents)}
    return _native().EngineConfig.partial(d)


class Inputs:
    """The time-driven draws of the local agents ``agents`` (all by default) of scenario ``sc``, configured once.

    ``noise.sample(k)`` is e_k ``(n, p)`` and ``noise.table(k0, count)`` the steps k0 … ``(count, n, p)``;
    :meth:`process` the process-noise increments.
    """

    def __init__(self, sc, agents: Optional[Sequence[int]] = None) -> None:
        self.agents = list(range(sc.n)) if agents is None else [int(a) for a in agents]
        self.m = sc.m
        self.config = _config(sc, self.agents, sc.p)
        self.noise = _native().streams.SensorNoise(self.config, sc.m)
        self._process = _native().streams.ProcessNoise(self.config, sc.m)

    def process(self, k0: int, count: int) -> np.ndarray:
        """w_k0 … ``(count, n, 2m)`` (zeros without process noise)."""
        return self._process.table(self.m, int(k0), int(count))


def initial_uniforms(seed: int, n: int, m: int) -> np.ndarray:
    """Uniforms in (0, 1) for the agents' initial positions, ``(n, m)``: ``STREAM_INITIAL``, step 0."""
    return _native().streams.uniforms(int(seed), STREAM_INITIAL, list(range(n)), 0, 1, m)[0]


def noise_source(seed: int, n: int, d: int, law=None, std=1.0, sensor_rows=(), h: float = 1e-3):
    """The core's sensor noise without a scenario: ``n`` agents of ``d`` channels, one noise phase of standard
    deviation ``std`` (a number or ``(n, d)``), the law ``law`` (a ``noise.distribution`` section; Gaussian by
    default) and ``faults.sensor`` rows; ``.sample(k)`` / ``.table(k0, count)`` as :attr:`Inputs.noise`."""
    settings = input_defaults()
    if law is not None:
        settings.update({f"noise.distribution.{k}": v for k, v in law.model_dump().items()})
    settings.update({"n": n, "n_net": n, "noise.sensor_period": float(h), "estimator.ukf.measure": "position",
                     "simulation.seed": float(seed), "noise.streams": np.arange(n, dtype=float),
                     "noise.phase_start": np.zeros(1), "noise.std": np.broadcast_to(np.asarray(std, float), (1, n, d)),
                     "faults.sensor": np.asarray(sensor_rows, dtype=float).reshape(-1)})
    return _native().streams.SensorNoise(_native().EngineConfig.partial(settings), d)
