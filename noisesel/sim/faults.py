"""The scenario's faults at run time (the ``faults`` list): what a follower senses or sends goes wrong.

Every fault acts on the position reading or on the message of its agent's joints, from the first sensor
sample k₀ at or after its start time; the plants, and so the tracking errors that are recorded, stay true.

- ``bias`` and ``drift`` add ``offset`` or ``rate · (k − k₀) h`` to the reading's error;
- ``outliers`` replace the error, with probability ``fraction`` per sample, by a Gaussian of ``scale`` times the
  joint's scheduled standard deviation, drawn from the fault's own stream (``STREAM_FAULTS``, the fault's index);
- ``stuck`` holds the reading at its value of sample k₀;
- ``byzantine`` sends, in place of the agent's own q, q̇ and ω of those joints, the true q plus a function of t
  (with the true q̇ plus that function's central difference over one sensor period) or a fixed position
  (with q̇ = 0), and the stated ω.

The sensor faults are part of the reading's error e_k (y = [q, q̇] + e_k), which the core computes for every
engine and the plant FMUs (``noisesel/native/inputs.hpp`` ``SensorNoise``, from :meth:`Faults.sensor_rows`): they
all read the same numbers.  ``stuck`` and ``byzantine`` depend on the state and act in the loop, the
compiled core's as the Python engine's (:meth:`Faults.native_settings`, :meth:`Faults.native_lies`); at most
one of each acts on an agent's joint.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


__all__ = ["Faults", "first_sample", "no_native_faults"]


def no_native_faults() -> dict:
    """The compiled core's ``faults.*`` settings without any fault (all empty): an FMU's, whose master applies the
    faults, and the start of :meth:`Faults.native_settings`."""
    return {"faults.stuck_start": np.zeros(0), "faults.lie_start": np.zeros(0),
            "faults.lie_noise_level": np.zeros(0), "faults.lie_fixed": np.zeros(0), "faults.agents": np.zeros(0)}


def first_sample(t: float, h: float) -> int:
    """k₀: the first sensor sample at or after ``t``."""
    return max(0, int(math.ceil(t / h - 1e-9)))


class Faults:
    """The faults of a run of ``n`` agents with ``m`` joints, sensor period ``h``, steps 0 … K."""

    def __init__(self, faults: Sequence, n: int, m: int, h: float, seed: int, K: int) -> None:
        self.n, self.m, self.h = n, m, h
        self.sensor, self.stuck, self.byzantine = [], [], []
        t_all = np.arange(K + 1) * h
        for i, f in enumerate(faults):
            a = f.agent - 1
            J = np.arange(m) if f.joints is None else np.asarray(f.joints, dtype=int) - 1
            k0 = first_sample(float(f.t), h)
            if f.kind in ("bias", "drift", "outliers"):
                self.sensor.append((i, f, a, J, k0))
            elif f.kind == "stuck":
                self.stuck.append((a, J, k0, np.zeros(len(J))))
            else:
                if f.value is not None:
                    q = np.broadcast_to(np.atleast_1d(np.asarray(f.value, dtype=float)), (K + 1, len(J)))
                    self.byzantine.append((a, J, k0, float(f.noise_level), q, None))
                else:
                    lie, shape = f.lie(), (K + 1, len(J))
                    dq = (lie(t_all + 0.5 * h) - lie(t_all - 0.5 * h)) / h
                    self.byzantine.append((a, J, k0, float(f.noise_level), np.broadcast_to(lie(t_all)[:, None], shape),
                                           np.broadcast_to(dq[:, None], shape)))

    def native_settings(self) -> dict:
        """The compiled core's ``faults.*`` settings (``noisesel/native/config.hpp``): each empty or ``(n, m)``."""
        n, m = self.n, self.m
        out = no_native_faults()
        if self:
            out["faults.agents"] = np.array([float(a in self.agents) for a in range(n)])
        if self.stuck:
            start = np.full((n, m), -1.0)
            for a, J, k0, _ in self.stuck:
                start[a, J] = k0
            out["faults.stuck_start"] = start
        if self.byzantine:
            start, level, fixed = np.full((n, m), -1.0), np.zeros((n, m)), np.zeros((n, m))
            for a, J, k0, omega, _, dq in self.byzantine:
                start[a, J], level[a, J], fixed[a, J] = k0, omega, float(dq is None)
            out.update({"faults.lie_start": start, "faults.lie_noise_level": level, "faults.lie_fixed": fixed})
        return out

    def native_lies(self) -> np.ndarray:
        """The byzantine agents' lies for the compiled core, ``(K+1, n, 2m)``: the q and q̇ added to the truth, or a
        fixed lie's q and 0; empty without a byzantine fault."""
        if not self.byzantine:
            return np.zeros((0, 0, 0))
        K1 = len(self.byzantine[0][4])
        out = np.zeros((K1, self.n, 2 * self.m))
        for a, J, _, _, lie_q, lie_qd in self.byzantine:
            out[:, a, J] = lie_q
            out[:, a, self.m + J] = 0.0 if lie_qd is None else lie_qd
        return out

    def __bool__(self) -> bool:
        return bool(self.sensor or self.stuck or self.byzantine)

    @property
    def agents(self) -> frozenset[int]:
        """The faulty followers (0-based)."""
        return frozenset(a for a, *_ in self.stuck + self.byzantine) | frozenset(s[2] for s in self.sensor)

    def sensor_rows(self, agents) -> np.ndarray:
        """The core's ``faults.sensor`` rows (``noisesel/native/config.hpp``) of the sensor faults on the local
        agents ``agents`` (0-based network indices, in their local order): one per faulty joint, in the faults'
        order: kind (0 bias, 1 drift, 2 outliers), local agent, joint, first sample, value, scale, the fault's
        index (its ``STREAM_FAULTS`` stream) and the joint's place among its joints.  ``(F, 8)``, or empty."""
        local = {a: i for i, a in enumerate(agents)}
        rows = []
        for i, f, a, J, k0 in self.sensor:
            if a not in local:
                continue
            kind = ("bias", "drift", "outliers").index(f.kind)
            value = {"bias": "offset", "drift": "rate", "outliers": "fraction"}[f.kind]
            scale = float(f.scale) if f.kind == "outliers" else 0.0
            rows += [[kind, local[a], int(j), k0, float(getattr(f, value)), scale, i, place]
                     for place, j in enumerate(J)]
        return np.array(rows, dtype=float).reshape(-1)

    def hold(self, k: int, y: np.ndarray) -> None:
        """The stuck faults on the reading ``y (n, p)`` of sample ``k``, in place."""
        for a, J, k0, held in self.stuck:
            if k == k0:
                held[:] = y[a, J]
            elif k > k0:
                y[a, J] = held

    def lie(self, k: int, q: np.ndarray, v: np.ndarray, q_out: np.ndarray, qd_out: np.ndarray,
            noise_out: np.ndarray) -> None:
        """The byzantine agents' messages of step ``k``, written into ``q_out, qd_out, noise_out (n, m)`` in place;
        ``q, v (n, m)``: the plants' true state."""
        for a, J, k0, omega, lie_q, lie_qd in self.byzantine:
            if k < k0:
                continue
            if lie_qd is None:
                q_out[a, J] = lie_q[k]
                qd_out[a, J] = 0.0
            else:
                q_out[a, J] = q[a, J] + lie_q[k]
                qd_out[a, J] = v[a, J] + lie_qd[k]
            noise_out[a, J] = omega
