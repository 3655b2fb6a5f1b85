"""The native follower FMU: what it promises beyond the pythonfmu one.

No Python at the importer (a bare venv with only fmpy and numpy simulates it), every fmi2 symbol,
fmi2Error on bad inputs and parameters (the instance then refuses to step until reset), full state
save/restore and serialization (corrupted buffers are errors, never crashes), tunable parameters
equal to exporting the changed config, instances stepped from several threads, and the
co-simulation equal to noisesel.simulate over the full paper scenario.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

import noisesel
from noisesel.config import load_config, with_overrides
from noisesel.fmu.export import export_fmu
from noisesel.fmu.master import FMUGroup, cosimulate
from noisesel.sim.follower import Message

from .conftest import CONFIGS, shipped_configs
from .test_native import OPTION_IDS, OPTIONS


@pytest.fixture(scope="module")
def paper():
    return with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 1.0}).variant("with-selection")


@pytest.fixture(scope="module")
def fmus(paper, tmp_path_factory):
    folder = tmp_path_factory.mktemp("native")
    return {a: export_fmu(paper, a, folder, "native") for a in (1, 2, 3, 4)}


def _group(path, agent, name="t", logger=None, m=3, n=4):
    return FMUGroup(path, agent, n, m, 1e-3, instance_name=name, logger=logger)


def _drive(g, steps, seed=0, k0=0, m=3, n=4):
    """Synthetic inputs at points k0 .. k0+steps-1: torque, message and selection of every point."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([np.linspace(0.1, -0.4, m), np.zeros(m)])
    out = []
    for k in range(k0, k0 + steps):
        t = k * 1e-3
        y = (x + rng.normal(size=2 * m) * 0.05)[None]
        if k == 0:
            g.start(y, t)
        else:
            g.observe(y, t)
        msg = g.message()
        nl = np.abs(rng.normal(size=(n, m))) * 0.2   # some neighbours above ξ = 0.2, some below
        inbox = Message(np.tile(x[:m], (n, 1)) + 0.01 * rng.normal(size=(n, m)), np.tile(x[m:], (n, 1)),
                        rng.normal(size=(n, m)), nl)
        tau = g.act(inbox, None, None, (x[:m] + 0.05, np.zeros(m), np.zeros(m)), t)
        out.append(np.concatenate([tau[0], msg.q[0], msg.noise_level[0], g._last_sel.ravel()]))
    return np.array(out)


def _unzip(path: Path, dest: Path) -> Path:
    with zipfile.ZipFile(path) as z:
        z.extractall(dest)
    return dest


# ---------------------------------------------------------------- the archive
def test_binaries_resolve_inside_the_fmu_and_need_no_python(fmus, tmp_path):
    root = _unzip(fmus[2], tmp_path / "x")
    binaries = root / "binaries" / "linux64"
    main = binaries / "noisesel_follower2.so"
    bundled = sorted(p.name for p in binaries.iterdir() if p != main)
    assert any(name.startswith("libpinocchio") for name in bundled), bundled
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    out = subprocess.run(["ldd", str(main)], capture_output=True, text=True, check=True, env=env).stdout
    assert "not found" not in out and "python" not in out.lower(), out
    # every non-system library comes from the FMU itself
    for line in out.splitlines():
        if "=>" in line:
            target = line.split("=>")[1].split("(")[0].strip()
            if not target.startswith(("/lib/", "/lib64/", "/usr/lib/", "/usr/lib64/")):
                assert Path(target).resolve().parent == binaries.resolve(), line
    assert (root / "resources" / "model.txt").is_file() and (root / "resources" / "phantom_omni.urdf").is_file()


def test_every_fmi2_function_is_exported(fmus, tmp_path):
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / "fmi2Functions.h").read_text()
    names = sorted(set(re.findall(r"FMI2_Export\s+\w+TYPE\s+(fmi2\w+);", header)))
    assert len(names) >= 40, names
    root = _unzip(fmus[2], tmp_path / "x")
    lib = ctypes.CDLL(str(root / "binaries" / "linux64" / "noisesel_follower2.so"))
    missing = [nm for nm in names if not hasattr(lib, nm)]
    assert not missing


def test_model_description_is_native_and_validates(fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus[2])) == []
    md = read_model_description(str(fmus[2]))
    assert md.coSimulation.needsExecutionTool is False
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by = {v.name: v for v in md.modelVariables}
    assert by["estimator.window"].type == "Integer" and by["selection.xi[2]"].unit == "rad2"
    assert md.defaultExperiment.stepSize == "0.001" or float(md.defaultExperiment.stepSize) == 1e-3


def test_unsupported_capabilities_are_errors_with_a_message(fmus):
    logs = []
    g = _group(fmus[2], 2, "caps", logger=lambda s, msg: logs.append((s, msg)))
    try:
        _drive(g, 3)
        f = g.fmu
        comp = ctypes.c_void_p(f.component if isinstance(f.component, int) else f.component.value)
        assert f.dll.fmi2SetTime(comp, ctypes.c_double(0.0)) == 3            # model exchange
        assert f.dll.fmi2CancelStep(comp) == 3
        with pytest.raises(FMICallException):
            f.getDirectionalDerivative([0], [1], [1.0])
        assert any(s == "ERROR" and "not supported" in msg for s, msg in logs), logs
        assert np.all(np.isfinite(_drive(g, 3, k0=3)))                                # still usable
    finally:
        g.close()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("what", ["y", "neighbor"])
def test_nan_input_is_fmi2error_and_the_instance_refuses_until_reset(fmus, what):
    logs = []
    g = _group(fmus[2], 2, "nan", logger=lambda s, msg: logs.append((s, msg)))
    try:
        reference = _drive(g, 10)
        vr = g.vr["y[2]"] if what == "y" else g.vr["neighbor3.noise_level[1]"]
        with pytest.raises(FMICallException, match="status 3"):
            g.fmu.setReal([vr], [float("nan")])
        name = "y[2]" if what == "y" else "neighbor3.noise_level[1]"
        assert any(s == "ERROR" and name in msg and "not finite" in msg for s, msg in logs), logs
        with pytest.raises(FMICallException, match="status 3"):
            g.fmu.doStep(currentCommunicationPoint=0.01, communicationStepSize=1e-3)
        assert any("fmi2Reset" in msg for _, msg in logs)
        g.fmu.reset()
        assert np.array_equal(_drive(g, 10), reference)   # after the reset, as new
    finally:
        g.close()


@pytest.mark.parametrize("name, value, says", [
    ("controller.alpha", 1.5, "odd"),
    ("controller.alpha", 2.6, "(1, 2)"),
    ("controller.kappa", -1.0, "positive"),
    ("selection.period", 0.0015, "multiple"),
    ("selection.xi[2]", 1.2, "[0, 1)"),
    ("estimator.window", 0, "must lie in [1, 1000000]"),
    ("estimator.window", 10**9, "must lie in [1, 1000000]"),
    ("selection.period", 1e12, "multiple"),
])
def test_invalid_parameter_is_fmi2error_at_exit_initialization(fmus, name, value, says):
    logs = []
    g = _group(fmus[2], 2, "param", logger=lambda s, msg: logs.append((s, msg)))
    try:
        f = g.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        if name == "estimator.window":
            f.setInteger([g.vr[name]], [int(value)])
        else:
            f.setReal([g.vr[name]], [value])
        with pytest.raises(FMICallException, match="status 3"):
            f.exitInitializationMode()
        assert any(s == "ERROR" and name in msg and says in msg for s, msg in logs), logs
        with pytest.raises(FMICallException):
            f.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    finally:
        g.close()


# ---------------------------------------------------------------- tunable parameters
def _start_with(g, name, value):
    f = g.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    if isinstance(value, int):
        f.setInteger([g.vr[name]], [value])
    else:
        f.setReal([g.vr[name]], [value])
    f.exitInitializationMode()


@pytest.mark.parametrize("name, value, override", [
    ("controller.kappa", 5.0, {"controller.kappa": 5.0}),
    ("controller.alpha", 9 / 7, {"controller.alpha": "9/7"}),
    ("controller.beta", 0.5, {"controller.beta": 0.5}),
    ("controller.boundary_layer", 0.01, {"controller.boundary_layer": 0.01}),
    ("controller.bae_scale", 3.0, {"controller.bae_scale": 3.0}),
    ("selection.xi[2]", 0.05, {"selection.xi": [0.2, 0.05, 0.2]}),
    ("selection.period", 0.004, {"selection.period": 0.004}),
    ("estimator.window", 37, {"estimator.window": 37}),
    ("estimator.ukf.mu", 0.5, {"estimator.ukf.mu": 0.5}),
    ("estimator.ukf.kappa", 1.0, {"estimator.ukf.kappa": 1.0}),
    ("estimator.ukf.varsigma", 1.0, {"estimator.ukf.varsigma": 1.0}),
    ("estimator.p", 2.0, {"estimator.p": 2.0}),
    ("estimator.prior_shape", 3.0, {"estimator.prior_shape": 3.0}),
    ("graph.leader", 1.0, {"graph.leader": [1, 1, 0, 1]}),
])
def test_a_tuned_parameter_equals_exporting_the_changed_config(paper, fmus, tmp_path, name, value, override):
    """The library's rule for each tunable (C++) against the components' native_spec (Python)."""
    changed = export_fmu(with_overrides(paper, override), 2, tmp_path / "changed.fmu", "native")
    a, b = _group(fmus[2], 2, "tuned"), _group(changed, 2, "exported")
    try:
        _start_with(a, name, value)
        b.fmu.setupExperiment(startTime=0.0)
        b.fmu.enterInitializationMode()
        b.fmu.exitInitializationMode()
        a.start = b.start = lambda y, t, g=None: None  # already initialised
        ra, rb = _drive(a, 120), _drive(b, 120)
        base = _group(fmus[2], 2, "base")
        try:
            r0 = _drive(base, 120)
        finally:
            base.close()
        assert np.array_equal(ra, rb)
        assert not np.array_equal(ra, r0)   # the parameter did change something
    finally:
        a.close()
        b.close()


# ---------------------------------------------------------------- state
def test_rollback_and_serialization_restore_the_whole_controller(fmus):
    g = _group(fmus[2], 2, "state")
    h = _group(fmus[2], 2, "fresh")
    try:
        _drive(g, 150)                           # past a selection refresh and a window lap (N = 100)
        state = g.fmu.getFMUstate()
        first = _drive(g, 40, seed=5, k0=150)
        g.fmu.setFMUstate(state)
        second = _drive(g, 40, seed=5, k0=150)
        assert np.array_equal(first, second)
        blob = g.fmu.serializeFMUstate(state)
        g.fmu.freeFMUstate(state)
        # a fresh instance, initialised, then the deserialized state
        h.fmu.setupExperiment(startTime=0.0)
        h.fmu.enterInitializationMode()
        h.fmu.exitInitializationMode()
        st = h.fmu.deSerializeFMUstate(blob)
        h.fmu.setFMUstate(st)
        h.fmu.freeFMUstate(st)
        third = _drive(h, 40, seed=5, k0=150)
        assert np.array_equal(first, third)
    finally:
        g.close()
        h.close()


def test_a_state_saved_inside_a_communication_point_restores_it(fmus):
    """Saved after y is set and the torque read, before doStep: restoring repeats the same step."""
    g = _group(fmus[2], 2, "mid")
    try:
        _drive(g, 20)
        g.observe(np.array([[0.1, 0.0, -0.3, 0.0, 0.0, 0.0]]), 0.02)
        g.message()
        g.fmu.setReal([g.vr["leader.q[1]"]], [0.3])
        tau = g.torque()
        state = g.fmu.getFMUstate()
        g.step(0.02)
        after = _drive(g, 10, seed=3, k0=21)
        g.fmu.setFMUstate(state)
        assert np.array_equal(g.torque(), tau)
        g.step(0.02)
        assert np.array_equal(_drive(g, 10, seed=3, k0=21), after)
        g.fmu.freeFMUstate(state)
    finally:
        g.close()


def test_corrupted_truncated_and_foreign_states_are_errors_not_crashes(fmus):
    logs = []
    g = _group(fmus[2], 2, "corrupt", logger=lambda s, msg: logs.append((s, msg)))
    other = _group(fmus[3], 3, "other")
    try:
        _drive(g, 30)
        _drive(other, 30)
        good = g.fmu.serializeFMUstate(g.fmu.getFMUstate())
        foreign = other.fmu.serializeFMUstate(other.fmu.getFMUstate())
        bad_version = good[:8] + (99).to_bytes(4, "little") + good[12:]
        cases = {"truncated": good[: len(good) // 2], "tiny": good[:5], "empty-ish": b"\0" * 16,
                 "magic": b"X" + good[1:], "version": bad_version, "padded": good + b"\0" * 8,
                 "foreign": foreign, "random": bytes(np.random.default_rng(0).integers(0, 256, len(good),
                                                                                      dtype=np.uint8))}
        for label, blob in cases.items():
            with pytest.raises(FMICallException):
                st = g.fmu.deSerializeFMUstate(blob)
                g.fmu.setFMUstate(st)
        for needle in ("not a serialized noisesel FMU state", "version 99", "truncated", "another FMU"):
            assert any(needle in msg for _, msg in logs), (needle, logs)
        # random flips in a valid buffer: an error or a state, never a crash
        rng = np.random.default_rng(1)
        for _ in range(200):
            b = bytearray(good)
            for pos in rng.integers(0, len(b) - 8, 3):
                b[pos] ^= int(rng.integers(1, 256))
            try:
                st = g.fmu.deSerializeFMUstate(bytes(b))
                g.fmu.setFMUstate(st)
            except FMICallException:
                pass
        g.fmu.reset()
        assert np.all(np.isfinite(_drive(g, 5)))      # the instance works after all that
    finally:
        g.close()
        other.close()


# the serialized format of docs/fmu.md, written out here to craft buffers
def _fnv(data: bytes) -> int:
    h = 1469598103934665603
    for byte in data:
        h = ((h ^ byte) * 1099511628211) % (1 << 64)
    return h


def _parse(blob: bytes):
    import struct

    pos = 12
    (glen,) = struct.unpack_from("<I", blob, pos)
    guid = blob[pos + 4: pos + 4 + glen].decode()
    pos += 4 + glen
    (nf,) = struct.unpack_from("<I", blob, pos)
    pos += 4
    fields = []
    for _ in range(nf):
        (ln,) = struct.unpack_from("<I", blob, pos)
        name = blob[pos + 4: pos + 4 + ln].decode()
        pos += 4 + ln
        (cnt,) = struct.unpack_from("<Q", blob, pos)
        pos += 8
        fields.append([name, list(struct.unpack_from(f"<{cnt}d", blob, pos))])
        pos += 8 * cnt
    return guid, fields


def _pack(guid: str, fields, version: int = 2, counts=None) -> bytes:
    import struct

    out = b"nselFMUs" + struct.pack("<I", version) + struct.pack("<I", len(guid)) + guid.encode()
    out += struct.pack("<I", len(fields))
    for i, (name, values) in enumerate(fields):
        cnt = len(values) if counts is None or i not in counts else counts[i]
        out += struct.pack("<I", len(name)) + name.encode() + struct.pack("<Q", cnt)
        out += struct.pack(f"<{len(values)}d", *values)
    out += struct.pack("<Q", _fnv(out))
    return out + struct.pack("<Q", len(out) + 8)


def test_crafted_states_with_valid_checksums_are_errors_not_crashes(fmus):
    """Buffers that pass the checksum but lie: a count past the end, a field of the wrong size,
    a window position out of range, a non-finite value.  Each is fmi2Error with a log line."""
    logs = []
    g = _group(fmus[2], 2, "crafted", logger=lambda s, msg: logs.append((s, msg)))
    try:
        _drive(g, 120)
        good = g.fmu.serializeFMUstate(g.fmu.getFMUstate())
        guid, fields = _parse(good)
        assert _pack(guid, fields) == good          # the format is what docs/fmu.md says
        names = [f[0] for f in fields]
        head = names.index("engine.iwR.head")
        cov = names.index("engine.cov")

        def changed(i, value):
            out = [[n, list(v)] for n, v in fields]
            out[i][1] = value
            return out

        cases = {
            "count past the end": _pack(guid, fields, counts={cov: 10**12}),
            "wrong size": _pack(guid, changed(cov, fields[cov][1][:-1])),
            "window position": _pack(guid, changed(head, [1e5])),
            "negative position": _pack(guid, changed(head, [-3.0])),
            "not finite": _pack(guid, changed(cov, [float("nan")] * len(fields[cov][1]))),
            "a field missing": _pack(guid, fields[:-1]),
        }
        for label, blob in cases.items():
            with pytest.raises(FMICallException):
                st = g.fmu.deSerializeFMUstate(blob)
                g.fmu.setFMUstate(st)
            g.fmu.reset()
            _drive(g, 2)
        assert any("window position" in msg for _, msg in logs), logs
        assert any("not finite" in msg for _, msg in logs), logs
    finally:
        g.close()


def test_time_and_step_are_checked_and_multiples_of_h_hold_the_inputs(fmus):
    a, b = _group(fmus[2], 2, "one"), _group(fmus[2], 2, "two")
    try:
        for g in (a, b):
            _drive(g, 5)
            g.observe(np.array([[0.1, 0.0, -0.3, 0.0, 0.0, 0.0]]), 0.005)
            g.message()
            g.torque()
        for t, h in ((float("nan"), 1e-3), (0.005, float("nan")), (0.005, 1.5e-3), (0.004, 1e-3)):
            with pytest.raises(FMICallException):
                a.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            a.fmu.reset()
            _drive(a, 5)
            a.observe(np.array([[0.1, 0.0, -0.3, 0.0, 0.0, 0.0]]), 0.005)
        # one step of 3h equals three steps of h with the same inputs
        a.fmu.doStep(currentCommunicationPoint=0.005, communicationStepSize=3e-3)
        for k in range(3):
            b.fmu.doStep(currentCommunicationPoint=0.005 + k * 1e-3, communicationStepSize=1e-3)
        assert np.array_equal(a.torque(), b.torque()) and np.array_equal(a.estimate(), b.estimate())
    finally:
        a.close()
        b.close()


# ---------------------------------------------------------------- instances and threads
def test_instances_stepped_from_four_threads_equal_sequential_stepping(fmus):
    groups = [_group(fmus[a], a, f"seq{a}") for a in (1, 2, 3, 4)]
    try:
        sequential = [_drive(g, 120, seed=a) for a, g in zip((1, 2, 3, 4), groups)]
    finally:
        for g in groups:
            g.close()
    groups = [_group(fmus[a], a, f"thr{a}") for a in (1, 2, 3, 4)]
    results = [None] * 4
    errors = []

    def work(i, g):
        try:
            results[i] = _drive(g, 120, seed=i + 1)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i, g)) for i, g in enumerate(groups)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        for g in groups:
            g.close()
    assert not errors
    for seq, par in zip(sequential, results):
        assert np.array_equal(seq, par)


def test_omni_and_ur5_fmus_in_one_process(fmus, tmp_path):
    ur5 = with_overrides(load_config(CONFIGS / "ur5_ring.toml"), {"simulation.duration": 0.2})
    ur5 = ur5.variant(ur5.variant_names()[0]) if ur5.variant_names() else ur5
    path = export_fmu(ur5, 1, tmp_path / "ur5.fmu", "native")
    n = len(ur5.graph.leader)
    a, b = _group(fmus[2], 2, "omni"), _group(path, 1, "ur5", m=6, n=n)
    try:
        ra = _drive(a, 30)
        rb = _drive(b, 30, m=6, n=n)
        assert np.all(np.isfinite(ra)) and np.all(np.isfinite(rb)) and rb.shape[1] > ra.shape[1]
    finally:
        a.close()
        b.close()


# ---------------------------------------------------------------- co-simulation
def _same_as_simulate(cfg, tol=0.0):
    ref, co = noisesel.simulate(cfg), cosimulate(cfg, backend="native")
    for name in ref:
        for field in ("q", "qd", "tau", "noise_level", "q_hat"):
            diff = np.abs(getattr(co[name], field) - getattr(ref[name], field)).max()
            assert diff <= tol, (name, field, diff)
        assert np.array_equal(co[name].selection, ref[name].selection), name


@pytest.mark.slow
@pytest.mark.parametrize("overrides", OPTIONS, ids=OPTION_IDS)
def test_every_option_cosimulates_like_simulate(overrides):
    """Integrators and substeps, memories, position-only sensing, every NTSM option, V̂ estimation."""
    cfg = with_overrides(load_config(CONFIGS / "paper.toml").variant("with-selection"),
                         {"simulation.duration": 0.3, **overrides})
    _same_as_simulate(cfg)


@pytest.mark.slow
@pytest.mark.parametrize("name", [p.stem for p in shipped_configs()])
def test_every_shipped_config_cosimulates_like_simulate_over_2s(name):
    """Switching topologies, other robots, the noise-step figure's memories: bit for bit."""
    _same_as_simulate(with_overrides(load_config(CONFIGS / f"{name}.toml"), {"simulation.duration": 2.0}))


@pytest.mark.slow
def test_native_cosimulation_equals_simulate_over_the_full_paper_scenario():
    cfg = load_config(CONFIGS / "paper.toml")
    ref = noisesel.simulate(cfg)
    co = cosimulate(cfg, backend="native")
    for name in ("with-selection", "without-selection"):
        assert np.abs(co[name].q - ref[name].q).max() <= 1e-9
        assert np.abs(co[name].tau - ref[name].tau).max() <= 1e-9
        assert np.array_equal(co[name].selection, ref[name].selection)


@pytest.mark.slow
def test_the_fmu_runs_in_a_bare_venv_with_only_fmpy_and_numpy(fmus, tmp_path):
    """The check that fails for a pythonfmu FMU: no noisesel, no Pinocchio, no pythonfmu at the importer."""
    venv = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    pip = subprocess.run([str(py), "-m", "pip", "install", "-q", "fmpy", "numpy"], capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr[-2000:]
    shutil.copy(fmus[2], tmp_path / "follower.fmu")
    script = tmp_path / "bare.py"
    script.write_text('''
import importlib.util, sys
import numpy as np
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
for mod in ("noisesel", "pinocchio", "pythonfmu"):
    assert importlib.util.find_spec(mod) is None, mod
assert validate_fmu("follower.fmu") == []
dtype = [("time", float), ("y[1]", float), ("y[2]", float), ("y[3]", float), ("leader.q[1]", float)]
t = np.linspace(0.0, 0.3, 301)
inputs = np.array([(ti, 0.1, 0.0, -0.2, 0.2 * np.sin(ti)) for ti in t], dtype=dtype)
res = simulate_fmu("follower.fmu", stop_time=0.3, output_interval=1e-3, input=inputs,
                   output=["tau[1]", "tau[2]", "tau[3]", "message.noise_level[1]"])
assert len(res) >= 300, len(res)
assert np.all(np.isfinite(res["tau[1]"])) and np.any(res["tau[1]"] != 0.0)
print("ok", len(res), float(res["tau[1]"][-1]))
''')
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run([str(py), str(script)], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().splitlines()[-1].startswith("ok 3"), run.stdout


@pytest.mark.slow
def test_four_fmus_run_in_libcosim(fmus, tmp_path):
    """Another importer: docs/examples/libcosim_followers.py in a venv with only libcosimpy."""
    venv = tmp_path / "lc"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    pip = subprocess.run([str(py), "-m", "pip", "install", "-q", "libcosimpy"], capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr[-2000:]
    for a, path in fmus.items():
        shutil.copy(path, tmp_path / f"noisesel_follower{a}.fmu")
    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "libcosim_followers.py"
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run([str(py), str(example)], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    lines = run.stdout.strip().splitlines()
    assert lines[0].startswith("1 s of 4 follower FMUs") and sum(ln.startswith("follower ") for ln in lines) == 4


# ---------------------------------------------------------------- hostile resources and states (issue 35)
from .fmu_fuzz import FILE_CASES, RESOURCE_CASES  # noqa: E402

#: the cases the issue names: agent 0 and 99, a negative size, a broken topology, a zero period, /dev/zero
_FAST = ["line:0", "line:1", "line:3", "line:6", "line:16", "line:17", "devzero"] + [f"state:{i}" for i in range(6)]
_ALL = ([f"line:{i}" for i in range(len(RESOURCE_CASES))] + [f"file:{i}" for i in range(len(FILE_CASES))]
        + ["devzero"] + [f"state:{i}" for i in range(24)])


def _fuzz(fmus, case):
    """One mutation in a child process: a crash or a hang fails here, not in the test process."""
    try:
        p = subprocess.run([sys.executable, "-m", "tests.fmu_fuzz", str(fmus[2]), case], capture_output=True,
                           text=True, timeout=60, cwd=Path(__file__).resolve().parents[1])
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case}: the FMU hung (over 60 s)")
    assert p.returncode == 0, f"{case}: the importer died (exit {p.returncode}): {p.stderr[-800:]}"
    outcome = p.stdout.strip().splitlines()[-1] if p.stdout.strip() else ""
    assert outcome.startswith("outcome "), (case, p.stdout[-500:], p.stderr[-500:])
    if not case.startswith("state") and case != "none":
        # a hostile resource is refused at instantiate (or at the first call), never run with
        assert outcome in ("outcome refused", "outcome exception"), (case, p.stderr[-500:])
    return outcome


@pytest.mark.parametrize("case", _FAST)
def test_hostile_resources_and_states_are_refused_not_crashes(fmus, case):
    _fuzz(fmus, case)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in _ALL if c not in _FAST])
def test_every_resource_and_state_mutation_is_refused_or_runs(fmus, case):
    _fuzz(fmus, case)


def test_the_fuzzer_sees_an_intact_fmu_run(fmus):
    """The harness itself: without a mutation the FMU initialises and steps."""
    assert _fuzz(fmus, "none") == "outcome clean"


def test_cosim_refuses_an_fmu_of_another_agent_and_a_broken_one(fmus, tmp_path):
    """Agent 3's FMU under agent 2's name, or a broken modelDescription.xml: exit 2, nothing written."""
    from typer.testing import CliRunner

    from noisesel.cli import app

    folder = tmp_path / "fmus"
    folder.mkdir()
    for a, path in fmus.items():
        shutil.copy(path, folder / path.name)
    shutil.copy(fmus[3], folder / "noisesel_follower2.fmu")
    args = ["cosim", str(CONFIGS / "paper.toml"), "--fmu-dir", str(folder), "--variant", "with-selection",
            "--set", "simulation.duration=1.0", "--out", str(tmp_path / "res")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "holds follower 3's controller" in res.output, res.output
    broken = folder / "noisesel_follower2.fmu"
    with zipfile.ZipFile(fmus[2]) as a, zipfile.ZipFile(broken, "w") as b:
        for info in a.infolist():
            b.writestr(info, b"<fmiModelDescription" if info.filename == "modelDescription.xml" else a.read(info))
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "modelDescription.xml cannot be read" in res.output, res.output
    assert not (tmp_path / "res").exists()


def test_cosim_names_an_fmu_whose_resources_are_corrupted(fmus, tmp_path):
    """A follower.txt broken behind an intact config.toml: exit 2 with the FMU's own reason, no traceback,
    and no unpacked folder left in the temporary directory."""
    import tempfile

    from typer.testing import CliRunner

    from noisesel.cli import app

    folder = tmp_path / "fmus"
    folder.mkdir()
    for a, path in fmus.items():
        shutil.copy(path, folder / path.name)
    broken = folder / "noisesel_follower2.fmu"
    with zipfile.ZipFile(fmus[2]) as a, zipfile.ZipFile(broken, "w") as b:
        for info in a.infolist():
            data = a.read(info)
            b.writestr(info, data.replace(b"\nm 3\n", b"\nm x\n") if info.filename == "resources/follower.txt"
                       else data)
    before = set(Path(tempfile.gettempdir()).iterdir())
    res = CliRunner().invoke(app, ["cosim", str(CONFIGS / "paper.toml"), "--fmu-dir", str(folder), "--variant",
                                   "with-selection", "--set", "simulation.duration=1.0", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "cannot be instantiated" in res.output and "'x' is not a number" in res.output, \
        res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    # an unpacked FMU is a folder with a modelDescription.xml (other tests running in parallel, a browser's
    # among them, may create and remove temporary folders of their own meanwhile)
    left = [p for p in set(Path(tempfile.gettempdir()).iterdir()) - before
            if p.name.startswith("tmp") and (p / "modelDescription.xml").is_file()]
    assert left == [], left


@pytest.mark.parametrize("entry", ["../../evil.txt", "/abs/evil", "C:/evil", "resources\\evil"])
def test_cosim_refuses_an_fmu_with_an_unsafe_entry(fmus, tmp_path, entry):
    """Traversal, absolute, drive-letter and backslash entries: exit 2 with noisesel's message, before fmpy
    unpacks anything."""
    from typer.testing import CliRunner

    from noisesel.cli import app

    folder = tmp_path / "fmus"
    folder.mkdir()
    for a, path in fmus.items():
        shutil.copy(path, folder / path.name)
    with zipfile.ZipFile(folder / "noisesel_follower2.fmu", "a") as z:
        z.writestr(entry, b"x")
    res = CliRunner().invoke(app, ["cosim", str(CONFIGS / "paper.toml"), "--fmu-dir", str(folder), "--variant",
                                   "with-selection", "--set", "simulation.duration=1.0", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "refusing to unpack" in res.output and "--fmu-dir" in res.output, res.output
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path.parent / "evil.txt").exists()
