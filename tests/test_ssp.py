"""The scenario as an SSP system (noisesel export-ssp, noisesel.fmu.ssp): plant and leader FMUs, the SSD,
and libcosim running it against the in-process run with simulation.exchange = "jacobi"."""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import noisesel
from noisesel.cli import app
from noisesel.config import load_config, with_overrides
from noisesel.fmu import ssp
from noisesel.sim.scenario import Scenario

from .conftest import CONFIGS

# libcosimpy comes with the test extras (pyproject.toml): a missing one fails here, it is never skipped


FIELDS = ("q", "qd", "q_hat", "qd_hat", "tau", "noise_level", "selection")


def _paper(variant="with-selection", **overrides):
    cfg = load_config(CONFIGS / "paper.toml").variant(variant)
    return with_overrides(cfg, overrides) if overrides else cfg


def _in_process(cfg):
    vcfg, name = ssp.system_config(cfg)
    return Scenario(vcfg).run(variant=name)


def _assert_equal(a, b, tol):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape, f
        assert np.isfinite(x).all(), f
        assert np.max(np.abs(x - y)) <= tol, (f, float(np.max(np.abs(x - y))))


@pytest.fixture(scope="module")
def short_ssp(tmp_path_factory):
    cfg = _paper(**{"simulation.duration": 0.3})
    return cfg, ssp.export_ssp(cfg, tmp_path_factory.mktemp("ssp") / "paper.ssp")


def test_the_ssd_is_valid_ssp_and_wires_every_link(short_ssp):
    cfg, path = short_ssp
    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd
    from fmpy.validation import validate_fmu

    with zipfile.ZipFile(path) as z:
        xml = z.read("SystemStructure.ssd")
        names = z.namelist()
        tmp = path.parent / "unzipped"
        z.extractall(tmp)
    assert ssp.validate_ssd(xml) == []
    fmus = sorted(n for n in names if n.endswith(".fmu"))
    assert fmus == sorted(["resources/noisesel_leader.fmu"] + [f"resources/noisesel_{k}{a}.fmu"
                                                                for k in ("plant", "follower") for a in range(1, 5)])
    for f in fmus:
        assert validate_fmu(str(tmp / f)) == [], f
    # fmpy's own SSP reader (another tool) reads the system back
    system = read_ssd(str(path), validate=True).system
    elements = {e.name: e for e in system.elements}
    assert set(elements) == {"leader"} | {f"{k}{a}" for k in ("plant", "follower") for a in range(1, 5)}
    causality = {}
    for name, e in elements.items():
        md = read_model_description(str(tmp / e.source))
        causality[name] = {v.name: v.causality for v in md.modelVariables}
        assert {c.name for c in e.connectors} == {v for v, k in causality[name].items()
                                                  if k in ("input", "output", "parameter")}
    ends = set()
    for c in system.connections:
        assert causality[c.startElement][c.startConnector] == "output", c.startConnector
        assert causality[c.endElement][c.endConnector] == "input", c.endConnector
        ends.add((c.endElement, c.endConnector))
    # every input of every FMU is driven, exactly once
    inputs = {(e, v) for e, vs in causality.items() for v, k in vs.items() if k == "input"}
    assert ends == inputs and len(system.connections) == len(inputs)
    m, p, links = 3, 6, 0
    for a in range(1, 5):
        links += p + m + 3 * m + 4 * m * len(noisesel.fmu.units.neighbors_of(cfg, a))
    assert len(system.connections) == links


def test_the_schema_check_can_fail(short_ssp):
    _, path = short_ssp
    with zipfile.ZipFile(path) as z:
        xml = z.read("SystemStructure.ssd").decode()
    assert ssp.validate_ssd(xml.replace(' kind="input"', ' kind="sideways"', 1).encode())
    assert ssp.validate_ssd(xml.replace('startElement="', 'beginElement="', 1).encode())


def test_the_parts_need_no_python(short_ssp):
    from noisesel.fmu.native import _dynamic

    _, path = short_ssp
    tmp = path.parent / "parts"
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp)
    for fmu in (tmp / "resources").glob("*.fmu"):
        with zipfile.ZipFile(fmu) as z:
            ident = fmu.stem
            z.extract(f"binaries/linux64/{ident}.so", tmp / ident)
            assert not any(n.startswith("resources/") and n.endswith(".py") for n in z.namelist())
        needed, _ = _dynamic(tmp / ident / "binaries" / "linux64" / f"{ident}.so")
        assert not any("python" in n for n in needed), (ident, needed)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["with-selection", "without-selection"])
def test_libcosim_runs_the_paper_system_as_the_jacobi_exchange(variant):
    """The 15 s paper scenario in libcosim: the in-process run with exchange = "jacobi", to 1e-9 rad."""
    cfg = _paper(variant)
    a, b = ssp.run_libcosim(cfg), _in_process(cfg)
    _assert_equal(a, b, 1e-9)
    assert a.engine == "libcosim" and a.config.simulation.exchange == "jacobi"
    assert a.s.shape == a.q.shape and np.isnan(a.s).all()  # no FMU outputs s (README.txt: NaN if not reported)


@pytest.mark.slow
def test_an_exported_system_runs_four_times_its_duration_bit_for_bit(short_ssp, tmp_path):
    """The plants draw their noise and the leader plays its reference at each step: an archive exported for
    0.3 s runs 1.2 s in libcosim as the in-process jacobi run of 1.2 s, bit for bit; and its size does not
    depend on the duration it was exported with."""
    cfg, path = short_ssp
    long = with_overrides(cfg, {"simulation.duration": 4 * cfg.simulation.duration})
    _assert_equal(ssp.run_libcosim(long, ssp=path), _in_process(long), 0.0)
    other = ssp.export_ssp(long, tmp_path / "long.ssp")
    assert abs(other.stat().st_size - path.stat().st_size) < 1024


#: options that change what the plant and leader FMUs draw or integrate (two systems, to keep exports few)
SYSTEMS = {
    "process-noise-mismatch-heun-plant": {"noise.process": 1e-5, "estimator.process_noise.estimate": True,
                                          "robot.model_mass_scale": 1.2, "simulation.plant_integrator": "heun",
                                          "simulation.plant_substeps": 2},
    "square-root-position-only": {"estimator": {"kind": "inverse-wishart",
                                                "ukf": {"measure": "position", "form": "square-root"}},
                                  "simulation.transmit": "estimate"},
    # the plant FMUs tabulate the non-Gaussian law and round the positions themselves (plant.hpp measure);
    # the followers select with hysteresis (the posterior rule) and switch with the matched amplitude
    "student-t-quantum-posterior-matched": {"noise.distribution": {"kind": "student-t", "dof": 3.0},
                                            "noise.quantum": 1e-3, "controller.kappa_matching": True,
                                            "selection": {"kind": "posterior-threshold", "period": 0.02}},
}


@pytest.mark.slow
@pytest.mark.parametrize("overrides", SYSTEMS.values(), ids=SYSTEMS.keys())
def test_libcosim_runs_every_option_as_the_jacobi_exchange(overrides):
    cfg = _paper(**{"simulation.duration": 0.4, **overrides})
    _assert_equal(ssp.run_libcosim(cfg), _in_process(cfg), 1e-12)


@pytest.mark.slow
def test_a_switching_topology_and_a_sinusoid_leader():
    cfg = with_overrides(load_config(CONFIGS / "omni_switching.toml"), {"simulation.duration": 0.8})
    name = cfg.variant_names()[0] if cfg.variant_names() else None
    a = ssp.run_libcosim(cfg, name)
    b = _in_process(cfg.variant(name) if name else cfg)
    _assert_equal(a, b, 1e-12)
    assert len(Scenario(ssp.system_config(cfg, name)[0]).graph.times) > 1


@pytest.mark.slow
def test_a_system_run_equals_the_in_process_one_only_with_the_jacobi_exchange():
    """The check above can fail: the ordered exchange differs from the system after its first step."""
    cfg = _paper(**{"simulation.duration": 0.1})
    ordered = Scenario(with_overrides(cfg, {"simulation.exchange": "ordered"})).run()
    system = ssp.run_libcosim(cfg)
    assert np.max(np.abs(system.q - ordered.q)) > 1e-9
    assert np.array_equal(system.q[0], ordered.q[0])  # the same start; the ordered loop applies τ₀ at once


@pytest.mark.slow
def test_the_system_runs_in_a_venv_with_only_libcosimpy(short_ssp, tmp_path):
    """No noisesel, no Pinocchio, no numpy: docs/examples/libcosim_system.py in a bare venv."""
    cfg, path = short_ssp
    venv = tmp_path / "lc"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    pip = subprocess.run([str(py), "-m", "pip", "install", "-q", "libcosimpy"], capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr[-2000:]
    shutil.copy(path, tmp_path / "system.ssp")
    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "libcosim_system.py"
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run([str(py), str(example), "system.ssp", "q.csv"], cwd=tmp_path, capture_output=True,
                         text=True, env=env)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    with open(tmp_path / "q.csv") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    ref = _in_process(cfg)
    assert data.shape == (ref.q.shape[0], 1 + 12)
    for c, col in enumerate(header[1:], start=1):
        plant, joint = col.split(".q[")
        a, k = int(plant.removeprefix("plant")) - 1, int(joint.rstrip("]")) - 1
        assert np.array_equal(data[:, c], ref.q[:, a, k]), col


@pytest.mark.parametrize("entry", ["../../outside.txt", "/abs.txt", "resources\\x.fmu"])
def test_the_libcosim_example_refuses_an_archive_that_would_unpack_outside(tmp_path, entry):
    """Exit 2 and the entry named, before libcosim sees the archive; nothing written outside."""
    import zipfile

    pytest.importorskip("libcosimpy")
    bad = tmp_path / "work" / "bad.ssp"
    bad.parent.mkdir()
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("SystemStructure.ssd", "<x/>")
        z.writestr(entry, b"x")
    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "libcosim_system.py"
    run = subprocess.run([sys.executable, str(example), "bad.ssp", "q.csv"], cwd=bad.parent, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and "refusing to unpack the entry" in run.stderr, run.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["bad.ssp", "work"]


# ---------------------------------------------------------------- the command line
runner = CliRunner()


def test_export_ssp_writes_a_validated_archive(tmp_path):
    res = runner.invoke(app, ["export-ssp", str(CONFIGS / "paper.toml"), "--set", "simulation.duration=0.1",
                              "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "noisesel_paper_with-selection.ssp").is_file()
    assert "9 FMI 2.0 FMUs" in res.output and "jacobi" in res.output


@pytest.mark.parametrize("args, field", [
    (["--set", "simulation.message_delay=1"], "simulation.message_delay"),
    (["--set", "estimator.kind=variational-bayes"], "estimator: "),
    (["--set", "selection.kind=inverse-variance"], "selection: "),
    (["--variant", "nope"], "simulation.variants"),
])
def test_export_ssp_refuses_what_a_system_cannot_run(tmp_path, args, field):
    res = runner.invoke(app, ["export-ssp", str(CONFIGS / "paper.toml"), "--out", str(tmp_path / "x.ssp"), *args])
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.ssp").exists()


def test_export_ssp_leaves_a_file_that_is_not_an_ssp_untouched(tmp_path):
    target = tmp_path / "notes.ssp"
    target.write_text("mine")
    res = runner.invoke(app, ["export-ssp", str(CONFIGS / "paper.toml"), "--out", str(target)])
    assert res.exit_code == 2 and "not an SSP archive" in res.output
    assert target.read_text() == "mine"


def test_cosim_with_libcosim_writes_the_results(tmp_path):
    out = tmp_path / "res"
    res = runner.invoke(app, ["cosim", str(CONFIGS / "paper.toml"), "--engine", "libcosim", "--variant",
                              "with-selection", "--set", "simulation.duration=0.2", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "libcosim" in res.output and (out / "config.toml").is_file()
    assert 'exchange = "jacobi"' in (out / "config.toml").read_text()


@pytest.mark.parametrize("args, field", [
    (["--engine", "openmodelica"], "--engine"),
    (["--engine", "libcosim", "--fmu-dir", "."], "--fmu-dir"),
    (["--engine", "libcosim", "--backend", "python"], "--backend"),
])
def test_cosim_engine_errors_name_the_option(tmp_path, args, field):
    res = runner.invoke(app, ["cosim", str(CONFIGS / "paper.toml"), "--out", str(tmp_path / "r"), *args])
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output


def test_a_system_follower_is_refused_by_the_ordered_master(short_ssp, tmp_path):
    """The followers inside an SSP publish one step late: noisesel's ordered master must not take them."""
    from noisesel.errors import ConfigError
    from noisesel.fmu.master import cosimulate

    cfg, path = short_ssp
    with zipfile.ZipFile(path) as z:
        for a in range(1, 5):
            (tmp_path / f"noisesel_follower{a}.fmu").write_bytes(z.read(f"resources/noisesel_follower{a}.fmu"))
    with pytest.raises(ConfigError, match=r"--fmu-dir.*exported for an SSP system"):
        cosimulate(cfg, fmu_dir=tmp_path)


@pytest.mark.slow
def test_selection_cuts_and_covariance_repairs_are_reported_as_in_process():
    """ξ = 0.02 cuts agents 2 and 3 off on joint 2 at 6.1 s (tests/test_selection.py); the system reports the
    same cuts as the in-process jacobi run, from the weights its followers output."""
    import warnings

    from noisesel.errors import SelectionWarning

    cfg = _paper(**{"selection.xi": 0.02, "simulation.duration": 6.3})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = ssp.run_libcosim(cfg)
        b = _in_process(cfg)
    assert a.selection_cuts == b.selection_cuts and a.selection_cuts
    assert any(isinstance(w.message, SelectionWarning) for w in caught)
    # the covariance repairs, logged by the FMUs, grouped as the in-process run groups them
    cfg = _paper(**{"simulation.duration": 0.05, "estimator.ukf.measure": "position",
                    "estimator.ukf.initial_velocity_variance": 1e4, "simulation.transmit": "estimate"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = ssp.run_libcosim(cfg), _in_process(cfg)
    assert b.numerical_events
    assert [(e.agent, e.event, e.count, e.first_t) for e in a.numerical_events] == \
        [(e.agent, e.event, e.count, pytest.approx(e.first_t, abs=1e-6)) for e in b.numerical_events]


@pytest.mark.slow
def test_a_divergence_in_the_system_is_the_in_process_divergence():
    from noisesel.errors import DivergenceError

    cfg = _paper(**{"simulation.duration": 0.1, "controller.kappa": 1e14})
    with pytest.raises(DivergenceError) as lc:
        ssp.run_libcosim(cfg)
    with pytest.raises(DivergenceError) as ip:
        _in_process(cfg)
    assert str(lc.value) == str(ip.value)


def test_the_follower_of_a_system_declares_its_initial_outputs(short_ssp):
    """message.* and estimate.* are calculated from y in initialization mode; a master that sets y and reads
    them before leaving it gets the filter's start."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    _, path = short_ssp
    tmp = path.parent / "init"
    with zipfile.ZipFile(path) as z:
        z.extract("resources/noisesel_follower2.fmu", tmp)
    fmu = tmp / "resources" / "noisesel_follower2.fmu"
    md = read_model_description(str(fmu))
    by = {v.name: v for v in md.modelVariables}
    assert by["message.q[1]"].initial == "calculated" and by["message.q[1]"].start is None
    assert by["tau[1]"].initial == "exact"
    unknowns = {u.variable.name: [d.name for d in u.dependencies] for u in md.initialUnknowns}
    assert set(unknowns) == {n for n in by if n.startswith(("message.", "estimate."))}
    assert unknowns["message.q[1]"] == [f"y[{k}]" for k in range(1, 7)]
    assert all(not u.dependencies for u in md.outputs)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="init")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    y0 = [0.1, 0.9, -1.5, 0.0, 0.0, 0.0]
    slave.setReal([by[f"y[{k}]"].valueReference for k in range(1, 7)], y0)
    q_init = slave.getReal([by[f"message.q[{k}]"].valueReference for k in range(1, 4)])
    slave.exitInitializationMode()
    q_after = slave.getReal([by[f"message.q[{k}]"].valueReference for k in range(1, 4)])
    assert q_init == y0[:3] == q_after
    slave.terminate()
    slave.freeInstance()


def test_a_sensor_period_libcosim_cannot_step_is_refused():
    from noisesel.errors import ConfigError

    with pytest.raises(ConfigError, match=r"noise\.sensor_period.*nanoseconds"):
        ssp.system_config(_paper(**{"noise.sensor_period": 1 / 3000}))


def test_cosim_runs_a_given_ssp_file_as_the_in_process_jacobi_run(short_ssp, tmp_path):
    """noisesel cosim FILE.ssp: the exported system as it is, in libcosim; the in-process run (as the
    libcosim runs above, to 1e-12)."""
    cfg, path = short_ssp
    out = tmp_path / "res"
    res = runner.invoke(app, ["cosim", str(path), "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    ref = _in_process(cfg)
    with np.load(out / "timeseries_base.npz") as z:
        for f in FIELDS:
            assert z[f].shape == getattr(ref, f).shape and np.max(np.abs(z[f] - getattr(ref, f))) <= 1e-12, f
    assert "the scenario of paper.ssp" in (out / "config.toml").read_text()


def _copy_with_entry(src, dest, name, data=b"x", *, link=False):
    import zipfile

    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dest, "w") as b:
        for info in a.infolist():
            b.writestr(info, a.read(info))
        info = zipfile.ZipInfo(name)
        if link:
            info.external_attr = (0o120777 << 16)
        b.writestr(info, data)
    return dest


@pytest.mark.parametrize("entry, link", [("../escape.txt", False), ("/etc/evil", False), ("C:/evil", False),
                                         ("resources\\evil", False), ("resources/link", True)])
def test_cosim_refuses_an_ssp_with_an_unsafe_entry(short_ssp, tmp_path, entry, link):
    _, path = short_ssp
    bad = _copy_with_entry(path, tmp_path / "bad.ssp", entry, link=link)
    res = runner.invoke(app, ["cosim", str(bad), "--no-figures", "--out", str(tmp_path / "res")])
    assert res.exit_code == 2, res.output
    assert "refusing to unpack" in res.output and not (tmp_path / "res").exists()
    assert not (tmp_path.parent / "escape.txt").exists()


def test_cosim_refuses_an_ssp_whose_fmu_has_an_unsafe_entry(short_ssp, tmp_path):
    import io
    import zipfile

    _, path = short_ssp
    with zipfile.ZipFile(path) as z:
        inner = z.read("resources/noisesel_follower2.fmu")
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(inner)) as a, zipfile.ZipFile(buf, "w") as b:
        for info in a.infolist():
            b.writestr(info, a.read(info))
        b.writestr("../../outside.txt", b"x")
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(path) as a, zipfile.ZipFile(bad, "w") as b:
        for info in a.infolist():
            b.writestr(info, buf.getvalue() if info.filename == "resources/noisesel_follower2.fmu" else a.read(info))
    res = runner.invoke(app, ["cosim", str(bad), "--no-figures", "--out", str(tmp_path / "res")])
    assert res.exit_code == 2, res.output
    assert "noisesel_follower2.fmu" in res.output and "'..'" in res.output


@pytest.mark.parametrize("args, field", [(["--set", "simulation.seed=2"], "--set"), (["--seed", "3"], "--seed"),
                                         (["--variant", "x"], "--variant")])
def test_cosim_of_an_ssp_file_refuses_changes(short_ssp, tmp_path, args, field):
    _, path = short_ssp
    res = runner.invoke(app, ["cosim", str(path), *args, "--out", str(tmp_path / "res")])
    assert res.exit_code == 2 and field in res.output, res.output


def test_cosim_refuses_a_file_that_is_not_an_ssp(tmp_path):
    bad = tmp_path / "x.ssp"
    bad.write_text("not a zip")
    res = runner.invoke(app, ["cosim", str(bad), "--out", str(tmp_path / "res")])
    assert res.exit_code == 2 and "not a zip archive" in res.output, res.output


@pytest.mark.parametrize("name, value, why", [("controller.alpha", "2", "odd"), ("selection.xi[2]", "1.5", "xi"),
                                              ("controller.kappa", "-1", "kappa")])
def test_cosim_refuses_a_parameter_binding_the_fmu_would_refuse(short_ssp, tmp_path, name, value, why):
    """libcosim aborts on an FMU's refusal at initialisation; the core's validator refuses the value first."""
    _, path = short_ssp
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(path) as a, zipfile.ZipFile(bad, "w") as b:
        for info in a.infolist():
            data = a.read(info)
            if info.filename == "SystemStructure.ssd":
                text = data.decode()
                at = text.index(f'<ssv:Parameter name="{name}">')
                head, tail = text[:at], text[at:]
                data = (head + re.sub(r'value="[^"]*"', f'value="{value}"', tail, count=1)).encode()
            b.writestr(info, data)
    res = runner.invoke(app, ["cosim", str(bad), "--no-figures", "--out", str(tmp_path / "res")])
    assert res.exit_code == 2 and "parameter binding the FMU would refuse" in res.output, res.output
    assert why in res.output.lower() or why in res.output, res.output
    assert not (tmp_path / "res").exists()
