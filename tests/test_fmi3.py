"""FMI 3.0 FMUs from the same native library (fmu/native/fmi3.cpp over the instance code of fmi2.cpp).

Checked with fmpy only: libcosim does not import FMI 3 (adding an FMI 3 FMU to a libcosim execution crashes
the process; its FMI 3 support is an open issue upstream), so the FMI 3 system is stepped here by fmpy under a
fixed-step Jacobi master that reads the SSP's own connections.
"""

from __future__ import annotations

import ctypes
import re
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import noisesel
from noisesel.cli import app
from noisesel.config import load_config, with_overrides
from noisesel.fmu.export import export_fmu
from noisesel.fmu.master import FMUGroup, cosimulate
from noisesel.fmu.ssp import SSD_NAMESPACES, export_ssp, system_config
from noisesel.sim.scenario import Scenario

from .conftest import CONFIGS
from .test_fmu_native import _drive

FIELDS = ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection")


@pytest.fixture(scope="module")
def paper():
    return with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 0.5}).variant("with-selection")


@pytest.fixture(scope="module")
def fmu3(paper, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmi3")
    return {a: export_fmu(paper, a, folder / f"f{a}.fmu", "native", fmi=3) for a in (2, 3)}


def _group(path, agent, name="t", logger=None):
    return FMUGroup(path, agent, 4, 3, 1e-3, instance_name=name, logger=logger)


def test_the_fmi3_follower_validates_and_declares_arrays_of_structural_dimensions(fmu3):
    assert validate_fmu(str(fmu3[2])) == []
    md = read_model_description(str(fmu3[2]))
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is None
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["m"].causality == "structuralParameter" and int(by_name["m"].start) == 3
    assert int(by_name["p"].start) == 6
    for name, dim in (("y", "p"), ("tau", "m"), ("message.q", "m"), ("neighbor1.noise_level", "m"),
                      ("neighbor3.selection", "m"), ("selection.xi", "m")):
        assert [d.variable.name for d in by_name[name].dimensions] == [dim], name
    assert not by_name["estimator.window"].dimensions and by_name["estimator.window"].type == "Int32"
    with zipfile.ZipFile(fmu3[2]) as z:
        assert "binaries/x86_64-linux/noisesel_follower2.so" in z.namelist()


def test_every_fmi3_function_is_exported(fmu3, tmp_path):
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / "fmi3Functions.h").read_text()
    names = sorted(set(re.findall(r"FMI3_Export\s+\w+TYPE\s+(fmi3\w+);", header)))
    assert len(names) >= 70, names
    with zipfile.ZipFile(fmu3[2]) as z:
        z.extractall(tmp_path)
    lib = ctypes.CDLL(str(tmp_path / "binaries" / "x86_64-linux" / "noisesel_follower2.so"))
    assert [nm for nm in names if not hasattr(lib, nm)] == []


@pytest.mark.slow
def test_fmi3_cosimulation_equals_fmi2_and_the_in_process_run_bit_for_bit(paper):
    cfg = with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 0.5})
    a, b, c = cosimulate(cfg, fmi=3), cosimulate(cfg, fmi=2), noisesel.simulate(cfg)
    for v in a:
        for f in FIELDS:
            assert np.array_equal(getattr(a[v], f), getattr(b[v], f)), (v, f)
            assert np.array_equal(getattr(a[v], f), getattr(c[v], f)), (v, f)


def test_fmi3_states_roll_back_and_serialize_in_the_fmi2_format(fmu3):
    g, h = _group(fmu3[2], 2, "state"), _group(fmu3[2], 2, "fresh")
    try:
        _drive(g, 120)
        state = g.fmu.getFMUState()
        first = _drive(g, 30, seed=5, k0=120)
        g.fmu.setFMUState(state)
        assert np.array_equal(_drive(g, 30, seed=5, k0=120), first)
        blob = g.fmu.serializeFMUState(state)
        g.fmu.freeFMUState(state)
        h.fmu.enterInitializationMode(startTime=0.0)
        h.fmu.exitInitializationMode()
        st = h.fmu.deserializeFMUState(blob)
        h.fmu.setFMUState(st)
        h.fmu.freeFMUState(st)
        assert np.array_equal(_drive(h, 30, seed=5, k0=120), first)
        # a flipped byte fails the checksum: fmi3Error, and the instance still steps
        bad = bytearray(blob)
        bad[len(bad) // 2] ^= 0x40
        with pytest.raises(FMICallException):
            h.fmu.deserializeFMUState(bytes(bad))
        with pytest.raises(FMICallException):
            h.fmu.deserializeFMUState(blob[: len(blob) // 3])
        _drive(h, 5, seed=6, k0=150)
    finally:
        g.close()
        h.close()


def test_nan_wrong_counts_and_structural_changes_are_fmi3error(fmu3):
    logs: list = []
    g = _group(fmu3[2], 2, "bad", logger=lambda s, msg: logs.append((s, msg)))
    try:
        md = g.md
        vr = {v.name: v.valueReference for v in md.modelVariables}
        with pytest.raises(FMICallException):                     # m is fixed by the exported robot
            g.fmu.setUInt64([vr["m"]], [4])
        assert any("structural parameter m" in msg for _, msg in logs)
        assert g.fmu.getUInt64([vr["m"], vr["p"]]) == [3, 6]
        _drive(g, 3)
        assert g.fmu.getFloat64([vr["time"]]) == [0.003]                  # the independent variable
        t_and_tau = g.fmu.getFloat64([vr["time"], vr["tau"]], nValues=4)
        assert t_and_tau[0] == 0.003 and len(t_and_tau) == 4
        with pytest.raises(FMICallException):                     # more values than nValues
            g.fmu.getFloat64([vr["tau"], vr["tau"]], nValues=3)
        with pytest.raises(FMICallException):                     # y holds p = 6 values, not 5
            g.fmu.setFloat64([vr["y"]], [0.0] * 5)
        with pytest.raises(FMICallException):
            g.fmu.setFloat64([vr["y"]], [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])
        assert any("not finite" in msg for _, msg in logs)
        with pytest.raises(FMICallException):                     # refuses to step until reset
            g.fmu.doStep(currentCommunicationPoint=0.003, communicationStepSize=1e-3)
        g.fmu.reset()
        g.start(np.zeros((1, 6)), 0.0)
    finally:
        g.close()


def test_a_structural_parameter_that_contradicts_the_model_is_refused_at_instantiation(fmu3, tmp_path):
    from noisesel.errors import ConfigError

    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(fmu3[2]) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "resources/follower.txt":
                data = data.replace(b"structural 0 m 3", b"structural 0 m 4")
                assert b"structural 0 m 4" in data
            dst.writestr(item, data)
    with pytest.raises(ConfigError, match="structural parameter m = 4, but the FMU's model has 3"):
        _group(bad, 2, "bad-m")


def test_the_cli_refuses_an_unknown_fmi_version_and_fmi3_with_the_python_backend(tmp_path):
    for args in (["export-fmu", str(CONFIGS / "paper.toml"), "--agent", "1", "--fmi", "4", "--out",
                  str(tmp_path / "a.fmu")],
                 ["export-ssp", str(CONFIGS / "paper.toml"), "--fmi", "two", "--out", str(tmp_path / "a.ssp")],
                 ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", "1", "--fmi", "3", "--backend", "python",
                  "--out", str(tmp_path / "b.fmu")]):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2 and "--fmi" in r.output, r.output
        assert r.exception is None or isinstance(r.exception, SystemExit), r.exception   # no traceback
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------- the FMI 3 system, stepped by fmpy
def _run_ssp_fmpy(path: Path, steps: int, h: float) -> dict[str, np.ndarray]:
    """A fixed-step Jacobi master over the SSP's FMI 3 FMUs (fmpy): every part steps from t_k, then every
    connection carries its output to its input; the plants' q at t_0 … t_steps."""
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    ns = {"ssd": SSD_NAMESPACES["ssd"]}
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        root = ET.parse(Path(tmp) / "SystemStructure.ssd").getroot()
        parts, refs = {}, {}
        for comp in root.iterfind(".//ssd:Component", ns):
            fmu = Path(tmp) / comp.get("source")
            md = read_model_description(str(fmu))
            size = {v.name: int(v.start) for v in md.modelVariables if v.causality == "structuralParameter"}
            refs[comp.get("name")] = {v.name: (v.valueReference, size[v.dimensions[0].variable.name]
                                               if v.dimensions else 1) for v in md.modelVariables}
            s = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp.get("name"))
            s.instantiate()
            s.enterInitializationMode(startTime=0.0)
            parts[comp.get("name")] = s
        links = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                 for c in root.iterfind(".//ssd:Connection", ns)]

        def transfer():
            values = {}
            for se, sc, _, _ in links:
                vr, count = refs[se][sc]
                values[se, sc] = parts[se].getFloat64([vr], nValues=count)
            for se, sc, ee, ec in links:
                vr, count = refs[ee][ec]
                parts[ee].setFloat64([vr], values[se, sc])

        def plants_q():
            return {name: np.array(s.getFloat64([refs[name]["q"][0]], nValues=refs[name]["q"][1]))
                    for name, s in parts.items() if name.startswith("plant")}

        transfer()
        transfer()  # the followers' messages in initialization mode follow from the y set by the first
        for s in parts.values():
            s.exitInitializationMode()
        rows = [plants_q()]
        for k in range(steps):
            for s in parts.values():
                s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            transfer()
            rows.append(plants_q())
        for s in parts.values():
            s.terminate()
            s.freeInstance()
    return {name: np.stack([r[name] for r in rows]) for name in rows[0]}


@pytest.mark.slow
def test_the_fmi3_system_stepped_by_fmpy_is_the_in_process_jacobi_run(paper, tmp_path):
    """export-ssp --fmi 3: the archive validates, and its FMUs, wired by its own connections, give the plants'
    q of the in-process run with exchange = "jacobi" bit for bit; also over four times the exported duration."""
    path = export_ssp(paper, tmp_path / "p3.ssp", fmi=3)
    with zipfile.ZipFile(path) as z:
        for name in (n for n in z.namelist() if n.endswith(".fmu")):
            z.extract(name, tmp_path)
            assert validate_fmu(str(tmp_path / name)) == [], name
    vcfg, _ = system_config(paper)
    long = with_overrides(vcfg, {"simulation.duration": 4 * paper.simulation.duration})
    ref = Scenario(long).run()
    steps = int(round(long.simulation.duration / 1e-3))
    got = _run_ssp_fmpy(path, steps, 1e-3)
    for a in range(4):
        assert np.array_equal(got[f"plant{a + 1}"], ref.q[:, a]), a
