"""Mutations of a native follower FMU's resources and state buffers, each run in a child process.

``python -m tests.fmu_fuzz FMU CASE`` is the child: it applies one mutation to a copy of the FMU, then
instantiates it with fmpy, initialises, steps, gets and sets state, and prints one line,
``outcome <kind>``: ``clean`` (every call succeeded), ``refused`` (a call returned an error status or
instantiate returned null, as FMI wants) or ``exception`` (fmpy raised its FMICallException for a
status). A crash, a hang or any other output is the failure the parent test looks for
(tests/test_fmu_native.py).
"""

from __future__ import annotations

import random
import shutil
import sys
import tempfile
from pathlib import Path

#: follower.txt and engine.txt lines replaced by hostile values (the issue-35 cases first)
RESOURCE_CASES = [
    ("follower.txt", "agent", "agent 0"), ("follower.txt", "agent", "agent 99"),
    ("follower.txt", "agent", "agent -1"), ("follower.txt", "m", "m -3"), ("follower.txt", "m", "m 0"),
    ("follower.txt", "m", "m 99999999999"), ("follower.txt", "neighbors", "neighbors 1 3 99"),
    ("follower.txt", "neighbors", "neighbors -5"), ("follower.txt", "var 0", "var 0 y 999999 y[1]"),
    ("follower.txt", "var 0", "var -1 y 0 y[1]"), ("follower.txt", "var 15", "var 15 nbr 99999 neighbor1.q[1]"),
    ("follower.txt", "format", "format 99"), ("follower.txt", "io.feedthrough", "io.feedthrough 7"),
    ("engine.txt", "estimator.ukf.a", "estimator.ukf.a"), ("engine.txt", "estimator.ukf.b", "estimator.ukf.b"),
    ("engine.txt", "estimator.kind", "estimator.kind seven"), ("engine.txt", "selection.period",
                                                                "selection.period 0"),
    ("engine.txt", "n_net", "n_net 0"), ("engine.txt", "n_net", "n_net -4"), ("engine.txt", "n_net", "n_net 1e12"),
    ("engine.txt", "n ", "n 0"), ("engine.txt", "estimator.window", "estimator.window -1"),
    ("engine.txt", "estimator.window", "estimator.window 1e300"),
    ("engine.txt", "noise.sensor_period", "noise.sensor_period nan"),
    ("engine.txt", "noise.sensor_period", "noise.sensor_period 0"),
    ("engine.txt", "estimator.prior_scale", "estimator.prior_scale 1 2"),
    ("engine.txt", "selection.xi", "selection.xi"), ("engine.txt", "controller.alpha", "controller.alpha 2"),
    ("engine.txt", "robot.threads", "robot.threads 100000"),
]
#: whole files replaced
FILE_CASES = [("follower.txt", b""), ("engine.txt", b""), ("model.txt", b"garbage"), ("model.txt", b""),
              ("follower.txt", b"\x00" * 4096), ("engine.txt", "é\n".encode() * 1000)]


def _mutate(folder: Path, case: str) -> None:
    kind, _, index = case.partition(":")
    res = folder / "resources"
    if kind == "line":
        name, prefix, new = RESOURCE_CASES[int(index)]
        lines = (res / name).read_text().splitlines()
        hit = [i for i, ln in enumerate(lines) if ln.startswith(prefix)]
        if not hit:
            raise SystemExit(f"fuzz setup: no line {prefix!r} in {name}")
        lines[hit[0]] = new
        (res / name).write_text("\n".join(lines) + "\n")
    elif kind == "file":
        name, data = FILE_CASES[int(index)]
        (res / name).write_bytes(data)
    elif kind == "devzero":
        (res / "follower.txt").unlink()
        (res / "follower.txt").symlink_to("/dev/zero")
    elif kind not in ("state", "none"):
        raise SystemExit(f"fuzz setup: unknown case {case!r}")


def child(fmu: str, case: str) -> None:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    tmp = Path(tempfile.mkdtemp(prefix="noisesel_fuzz_"))
    try:
        folder = Path(extract(fmu, unzipdir=str(tmp / "fmu")))
        md = read_model_description(fmu)
        _mutate(folder, case)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fuzz")
        try:
            slave.instantiate()
        except Exception:
            print("outcome refused", flush=True)
            return
        try:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            for k in range(3):
                slave.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
            if case.startswith("state"):
                _state_case(slave, int(case.partition(":")[2]))
            print("outcome clean", flush=True)
        except Exception:
            print("outcome exception", flush=True)
        finally:
            try:
                slave.terminate()
            except Exception:
                pass
            slave.freeInstance()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _state_case(slave, seed: int) -> None:
    """A serialised state with a few bytes changed and its checksum recomputed (a crafted, not a
    damaged, buffer); setting it must be refused or give a state that steps."""
    state = slave.getFMUstate()
    blob = bytearray(slave.serializeFMUstate(state))
    rng = random.Random(seed)
    for _ in range(rng.randint(1, 8)):
        pos = rng.randrange(12, len(blob) - 24)           # past the magic and version, before the trailer
        blob[pos:pos + 8] = rng.choice([b"\xff" * 8, b"\x00" * 8, (2**31 + 7).to_bytes(8, "little"),
                                        rng.randbytes(8)])
    _fix_checksum(blob)
    try:
        slave.setFMUstate(slave.deSerializeFMUstate(bytes(blob)))
    except Exception:
        return                                            # refused: the FMU stays usable
    for _ in range(3):
        try:
            slave.doStep(currentCommunicationPoint=slave_time(slave), communicationStepSize=1e-3)
        except Exception:
            return


def slave_time(slave) -> float:
    """The time the instance believes it is at (fmi2GetRealStatus(fmi2LastSuccessfulTime))."""
    from fmpy.fmi2 import fmi2LastSuccessfulTime

    return slave.getRealStatus(fmi2LastSuccessfulTime)


def _fix_checksum(blob: bytearray) -> None:
    """The native layout ends with an FNV-1a 64 of the payload, then the total length (fmu/native/state.cpp,
    whose offset basis is 1469598103934665603, one digit short of FNV's: it only has to match itself)."""
    h = 1469598103934665603
    for b in blob[:-16]:
        h ^= b
        h = (h * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    blob[-16:-8] = h.to_bytes(8, "little")


if __name__ == "__main__":
    child(sys.argv[1], sys.argv[2])
    sys.stdout.flush()
