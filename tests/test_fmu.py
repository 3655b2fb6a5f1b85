"""The follower-controller FMU, both backends: validation, feedthrough, state rollback, reset, co-simulation.

What only the native FMU promises (no Python at the importer, fmi2Error on bad input, serialized
states, threads) is in tests/test_fmu_native.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

import noisesel
from noisesel.config import load_config, with_overrides
from noisesel.errors import ConfigError
from noisesel.fmu.master import FMUGroup, cosimulate, export_all

from .conftest import CONFIGS


@pytest.fixture(scope="module")
def paper():
    return with_overrides(load_config(CONFIGS / "paper.toml"), {"simulation.duration": 1.0})


@pytest.fixture(scope="module", params=["native", "python"])
def backend(request):
    return request.param


@pytest.fixture(scope="module")
def fmus(paper, backend, tmp_path_factory):
    return export_all(paper.variant("with-selection"), tmp_path_factory.mktemp(f"fmus-{backend}"), backend)


def test_fmu_validates(fmus):
    from fmpy.validation import validate_fmu

    for path in fmus.values():
        assert validate_fmu(str(path)) == []


def test_model_description_has_units_structure_and_parameters(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus[2]))
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["y[1]"].unit == "rad" and by_name["y[4]"].unit == "rad/s"
    assert by_name["tau[1]"].unit == "N.m" and by_name["neighbor1.qdd_hat[1]"].unit == "rad/s2"
    assert by_name["controller.kappa"].causality == "parameter" and float(by_name["controller.kappa"].start) == 8.0
    assert all(v.description for v in md.modelVariables)
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert len(md.outputs) == len(outputs)
    # outputs are calculated at initialization (pythonfmu), or start at their exact start values (native)
    calculated = [v for v in outputs if v.initial in (None, "calculated")]
    assert len(md.initialUnknowns) == len(calculated)
    # messages depend on the measurement only; the torque on every input
    dep = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert dep["message.q[1]"] == {f"y[{k}]" for k in range(1, 7)}
    assert "neighbor3.noise_level[2]" in dep["tau[1]"] and "leader.qdd[3]" in dep["tau[1]"]
    # agent 2's neighbours in the complete graph
    assert {n.split(".")[0] for n in by_name if n.startswith("neighbor")} == {"neighbor1", "neighbor3", "neighbor4"}


def test_cosimulation_equals_the_in_process_run(paper, fmus, tmp_path):
    """Same config and seed: the fmpy co-simulation reproduces noisesel.simulate (1 s of the paper scenario)."""
    ref = noisesel.simulate(paper, variants=["with-selection"])["with-selection"]
    co = cosimulate(paper, variants=["with-selection"], fmu_dir=next(iter(fmus.values())).parent)["with-selection"]
    assert np.abs(co.q - ref.q).max() <= 1e-9
    assert np.abs(co.tau - ref.tau).max() <= 1e-9
    assert np.abs(co.selection - ref.selection).max() <= 1e-9


def _group(fmus, agent, name):
    return FMUGroup(fmus[agent], agent, 4, 3, 1e-3, instance_name=name)


def _drive(g, steps, seed=0, t0=0.0):
    """Feed a follower FMU synthetic inputs; return the torques."""
    rng = np.random.default_rng(seed)
    out = []
    x = np.array([0.1, 1.0, -1.6, 0.0, 0.0, 0.0])
    for k in range(steps):
        t = t0 + k * 1e-3
        y = (x + rng.normal(size=6) * 0.05)[None]
        if k == 0 and t0 == 0.0:
            g.start(y, t)
        else:
            g.observe(y, t)
        g.message()
        inbox = noisesel.sim.follower.Message(*(np.tile(v, (4, 1)) for v in (x[:3], x[3:], np.zeros(3),
                                                                         np.full(3, 0.02))))
        out.append(g.act(inbox, None, None, (x[:3], np.zeros(3), np.zeros(3)), t))
    return np.array(out)


def test_fmu_state_rollback_restores_the_whole_controller(fmus):
    """Save, step, restore, step: identical torques (filter covariances and noise posteriors included)."""
    g = _group(fmus, 2, "rollback")
    try:
        _drive(g, 150)  # past a selection refresh and a window lap
        state = g.fmu.getFMUstate()
        first = _drive(g, 40, seed=5, t0=0.15)
        g.fmu.setFMUstate(state)
        second = _drive(g, 40, seed=5, t0=0.15)
        assert np.array_equal(first, second)
        g.fmu.freeFMUstate(state)
    finally:
        g.close()


def test_a_crafted_state_is_refused_and_never_unpickled(fmus, backend, tmp_path):
    """The serialised state of the pythonfmu FMU is data only: a pickled payload in it runs nothing."""
    import base64
    import json
    import pickle

    if backend != "python":
        pytest.skip("the native FMU's state is its versioned binary layout (tests/test_fmu_native.py)")
    g = _group(fmus, 2, "crafted")
    _drive(g, 20)
    blob = bytes(g.fmu.serializeFMUstate(g.fmu.getFMUstate()))
    g.fmu.setFMUstate(g.fmu.deSerializeFMUstate(blob))            # its own state restores
    state = json.loads(blob.decode())
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    state["__noisesel__"] = base64.b64encode(pickle.dumps(Evil())).decode()
    crafted = json.dumps(state).encode()
    with pytest.raises(Exception, match="fmi2SetFMUstate"):
        g.fmu.setFMUstate(g.fmu.deSerializeFMUstate(crafted))
    assert not marker.exists()
    # pythonfmu turns the refusal into fmi2Fatal: the instance is not used again (nor freed: freeing an
    # instance after a fatal status crashes pythonfmu's wrapper)


def test_two_agents_and_two_instances_in_one_process(fmus):
    a, b, c = _group(fmus, 1, "a"), _group(fmus, 3, "b"), _group(fmus, 3, "c")
    try:
        ta, tb, tc = _drive(a, 30), _drive(b, 30), _drive(c, 30)
        assert np.all(np.isfinite(ta)) and np.array_equal(tb, tc)  # same FMU, same inputs, independent instances
        assert not np.array_equal(ta, tb)                           # agent 1 hears the leader, agent 3 does not
    finally:
        for g in (a, b, c):
            g.close()


def test_reset_returns_to_the_initial_state(fmus):
    g = _group(fmus, 2, "reset")
    try:
        first = _drive(g, 30)
        g.fmu.reset()
        second = _drive(g, 30)
        assert np.array_equal(first, second)
    finally:
        g.close()


@pytest.fixture(scope="module")
def python_fmus(paper, tmp_path_factory):
    from noisesel.fmu.export import export_fmu

    return {2: export_fmu(paper.variant("with-selection"), 2, tmp_path_factory.mktemp("pyfmu"), "python")}


def test_nan_input_is_an_error_status_not_a_crash(python_fmus):
    """pythonfmu: doStep refuses non-finite inputs with a non-OK status and an error-level log naming them.

    (The native FMU's stricter contract, fmi2Error until reset, is in test_fmu_native.py.)"""
    fmus = python_fmus
    messages = []
    g = FMUGroup(fmus[2], 2, 4, 3, 1e-3, instance_name="nan", logger=lambda status, msg: messages.append((status, msg)))
    try:
        _drive(g, 5)
        g.observe(np.full((1, 6), np.nan), 0.005)
        with pytest.raises(FMICallException, match=r"fmi2DoStep failed with status 2 \(discard\)"):
            g.fmu.doStep(currentCommunicationPoint=0.005, communicationStepSize=1e-3)
        assert any(s == "ERROR" and "not finite" in m and "y" in m for s, m in messages), messages
        # the instance itself stays usable: finite inputs again, and the step goes through
        g.observe(np.array([[0.1, 1.0, -1.6, 0.0, 0.0, 0.0]]), 0.005)
        g.fmu.doStep(currentCommunicationPoint=0.005, communicationStepSize=1e-3)
    finally:
        g.close()
    # the host survives and a new instance works
    h = _group(fmus, 2, "after-nan")
    try:
        assert np.all(np.isfinite(_drive(h, 10)))
    finally:
        h.close()


def test_cli_export_and_cosim(tmp_path):
    """`noisesel export-fmu` (native by default) and `noisesel cosim --fmu-dir` from the command line."""
    from typer.testing import CliRunner

    from noisesel.cli import app

    runner = CliRunner()
    for agent in (1, 2, 3, 4):
        res = runner.invoke(app, ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", str(agent),
                                  "--out", str(tmp_path / "fmus")])
        assert res.exit_code == 0, res.output
        assert "validated" in res.output and "native" in res.output
    out = tmp_path / "co"
    res = runner.invoke(app, ["cosim", str(CONFIGS / "paper.toml"), "--fmu-dir", str(tmp_path / "fmus"),
                              "--variant", "with-selection", "--set", "simulation.duration=0.2", "--out", str(out),
                              "--no-figures"])
    assert res.exit_code == 0, res.output
    assert (out / "summary.json").is_file() and (out / "timeseries_with-selection.npz").is_file()
    bad = runner.invoke(app, ["export-fmu", str(CONFIGS / "paper.toml"), "--agent", "9", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "followers 1..4" in bad.output


def test_fmus_exported_from_other_settings_are_refused(paper, fmus):
    """`--fmu-dir` FMUs run their own settings: a run whose config differs from theirs is refused, naming
    the keys, before anything runs (it would otherwise run the FMUs' settings under this run's name).
    Keys only the master uses (the duration, the seed, the exchange) may differ."""
    folder = next(iter(fmus.values())).parent
    other = noisesel.with_overrides(paper, {"estimator.ukf.form": "square-root"})
    with pytest.raises(ConfigError, match=r"--fmu-dir.*estimator\.ukf\.form = 'covariance' in the FMU, "
                                          r"'square-root' here"):
        cosimulate(other, variants=["with-selection"], fmu_dir=folder)
    with pytest.raises(ConfigError, match="variant 'without-selection'.*selection.kind"):
        cosimulate(paper, variants=["with-selection", "without-selection"], fmu_dir=folder)
    master_only = noisesel.with_overrides(paper, {"simulation.duration": 0.02, "simulation.seed": 7,
                                                  "simulation.exchange": "jacobi"})
    assert len(cosimulate(master_only, variants=["with-selection"], fmu_dir=folder)["with-selection"].t) == 21
