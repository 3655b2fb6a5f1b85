"""Config loading, collected errors, overrides, variants and the TOML round trip."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest

from noisesel.config import config_model, load_config, parse_config, with_overrides
from noisesel.errors import ConfigError

from .conftest import CONFIGS, OMNI_URDF, ROOT


@pytest.fixture(scope="module")
def paper():
    return load_config(CONFIGS / "paper.toml")


def _paper_data():
    return tomllib.loads((CONFIGS / "paper.toml").read_text())


def _parse(data):
    return parse_config(data, source=CONFIGS / "paper.toml")


def test_paper_config_holds_section4_values(paper):
    assert paper.graph.n == 4 and paper.graph.topology == "complete" and paper.graph.leader == [1, 0, 0, 1]
    assert paper.controller.alphas(4).tolist() == [1.4] * 4
    assert paper.controller.beta == 1 and paper.controller.kappa == 8
    assert paper.selection.period == 0.1 and paper.selection.xi == [0.2, 0.2, 0.2]
    assert (paper.estimator.ukf.kappa, paper.estimator.ukf.mu, paper.estimator.ukf.varsigma) == (0, 1e-3, 2)
    assert paper.estimator.p == 1
    assert paper.leader.amplitude[0] == pytest.approx(-np.pi / 5)
    assert paper.leader.frequency == pytest.approx(np.pi / 3)
    assert paper.simulation.duration == 15
    assert [ph.t for ph in paper.noise.schedule] == [0, 6, 8]
    assert paper.noise.schedule[1].R[2][0] == 1.0  # agent 3, joint 1 from 6 s
    assert paper.noise.schedule[2].R[0][:2] == [0.3, 0.3]  # agent 1, joints 1-2 from 8 s
    assert paper.variant_names() == ["with-selection", "without-selection"]
    assert paper.variant("without-selection").selection.kind == "all-neighbors"
    assert paper.variant("with-selection").selection.kind == "noise-threshold"


def test_errors_are_collected_with_their_paths():
    data = _paper_data()
    data["controller"]["alhpa"] = "7/5"                    # unknown key
    data["controller"]["alpha"] = "6/5"                    # not odd/odd
    data["noise"]["schedule"][1]["R"] = -0.1               # negative variance
    data["selection"]["xi"] = [0.2, 0.2]                   # wrong length (robot has 3 joints)
    data["graph"]["leader"] = [1, 0, 0]                    # wrong length (4 followers)
    with pytest.raises(ConfigError) as exc:
        _parse(data)
    where = {p.where for p in exc.value.problems}
    assert {"controller.alhpa", "controller.alpha", "noise.schedule[1].R", "selection.xi",
            "graph.leader"} <= where, where
    assert "did you mean 'alpha'" in str(exc.value)


@pytest.mark.parametrize("key,where", [("estimator.form", "estimator.ukf.form"),
                                       ("estimator.ukf.exchange", "simulation.exchange"),
                                       ("exchange", "simulation.exchange"), ("controller.xi", "selection.xi")])
def test_a_key_in_the_wrong_section_points_to_where_it_lives(key, where):
    with pytest.raises(ConfigError, match=rf"{re.escape(key)}: unknown key; did you mean '{re.escape(where)}'\?"):
        with_overrides(load_config(CONFIGS / "paper.toml"), {key: 1})


def test_unknown_kind_lists_known_kinds_and_suggests():
    data = _paper_data()
    data["selection"]["kind"] = "noise-treshold"
    with pytest.raises(ConfigError, match=r"selection\.kind: unknown kind 'noise-treshold'; did you mean "
                                          r"'noise-threshold'\? Known kinds: ") as exc:
        _parse(data)
    # every built-in kind, sorted (a plugin registered by another test may add its own)
    known = str(exc.value).split("Known kinds: ", 1)[1].split(";")[0].split("\n")[0].rstrip(".").split(", ")
    assert known == sorted(known)
    assert {"all-neighbors", "connectivity-preserving", "huber", "inverse-variance", "noise-threshold",
            "oracle"} <= set(known)


def test_assumption2_violation_is_rejected_with_the_reason():
    data = _paper_data()
    data["graph"] = {"adjacency": [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], "leader": [1, 0, 0, 0]}
    with pytest.raises(ConfigError, match=r"Assumption 2 .* disconnected: components \[\[1, 2\], \[3, 4\]\]"):
        _parse(data)


def test_time_varying_graph_is_checked_on_every_phase():
    data = _paper_data()
    data["graph"] = {"topology": "line", "n": 4, "leader": [1, 0, 0, 0],
                     "events": [{"t": 5.0, "remove": [[2, 3]]}, {"t": 7.0, "add": [[2, 3]]}]}
    with pytest.raises(ConfigError, match=r"graph\.events\[0\]: Assumption 2 is violated from t = 5\.0 s"):
        _parse(data)


def test_period_must_be_a_multiple_of_the_sensor_period():
    data = _paper_data()
    data["selection"]["period"] = 0.0105
    with pytest.raises(ConfigError, match="selection.period: T_ns = 0.0105 s must be a whole multiple"):
        _parse(data)


def test_schedule_must_be_sorted():
    data = _paper_data()
    data["noise"]["schedule"][2]["t"] = 5.0
    with pytest.raises(ConfigError, match=r"noise\.schedule\[2\]\.t: times must increase strictly"):
        _parse(data)


def test_missing_urdf_is_named():
    data = _paper_data()
    data["robot"]["urdf"] = "nope.urdf"
    with pytest.raises(ConfigError, match=r"robot\.urdf .*nope\.urdf.*: URDF file not found"):
        _parse(data)


def test_overrides_are_validated(paper):
    c = with_overrides(paper, {"controller.kappa": 4.0, "simulation.seed": 9})
    assert c.controller.kappa == 4.0 and c.simulation.seed == 9
    assert paper.controller.kappa == 8  # the original is untouched (frozen)
    with pytest.raises(ConfigError, match="controller.kappa"):
        with_overrides(paper, {"controller.kappa": -1})
    with pytest.raises(ConfigError, match="unknown key"):
        with_overrides(paper, {"controller.gain": 1})
    swapped = with_overrides(paper, {"selection.kind": "all-neighbors"})
    assert swapped.selection.kind == "all-neighbors"


def test_toml_round_trip(paper, tmp_path):
    text = paper.to_toml()
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "phantom_omni.urdf").write_text(OMNI_URDF.read_text())
    sub = tmp_path / "configs"
    sub.mkdir()
    (sub / "rt.toml").write_text(text)
    again = load_config(sub / "rt.toml")
    assert again.model_dump() == paper.model_dump()


def test_missing_kind_takes_the_default():
    data = _paper_data()
    del data["estimator"]["kind"]
    cfg = _parse(data)
    assert cfg.estimator.kind == "inverse-wishart-window"


def test_bad_toml_is_a_config_error(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[robot\nurdf = 1")
    with pytest.raises(ConfigError, match="bad.toml: malformed TOML"):
        load_config(p)


def test_expressions_in_numbers():
    data = _paper_data()
    data["leader"]["frequency"] = "2*pi/6"
    assert _parse(data).leader.frequency == pytest.approx(np.pi / 3)
    data["leader"]["frequency"] = "__import__('os')"
    with pytest.raises(ConfigError, match="leader.frequency"):
        _parse(data)


def test_config_model_has_every_section():
    assert set(config_model().model_fields) == {"robot", "graph", "leader", "noise", "estimator", "selection",
                                                "controller", "simulation", "output", "faults"}


def test_docs_config_lists_every_field_with_its_unit():
    """docs/config.md embeds `noisesel schema --markdown`; a new or changed field must update it."""
    from noisesel.config.schema import field_reference

    text = (ROOT / "docs" / "config.md").read_text()
    block = text.split("<!-- field-reference:start -->\n", 1)[1].split("<!-- field-reference:end -->", 1)[0]
    assert block == field_reference(include_plugins=False), "regenerate the table with `noisesel schema --markdown`"
    assert "`leader.frequency` | `1.0` | rad/s" in block and "`selection.xi` | `0.2` | rad2 | joint" in block


# ---------------------------------------------------------------- extends, indexed keys
def test_a_config_extends_another_and_keeps_its_urdf(tmp_path):
    sub = tmp_path / "studies"
    sub.mkdir()
    base = tmp_path / "base.toml"
    base.write_text((CONFIGS / "paper.toml").read_text().replace('"../urdf/phantom_omni.urdf"', '"urdf/omni.urdf"'))
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "omni.urdf").write_bytes((ROOT / "urdf" / "phantom_omni.urdf").read_bytes())
    (sub / "child.toml").write_text('extends = "../base.toml"\n[selection]\nxi = 0.1\n'
                                    '[simulation.variants.extra]\ncontroller = { kappa = 6.0 }\n')
    cfg = load_config(sub / "child.toml")
    ref = load_config(base)
    assert cfg.selection.xi == 0.1 and cfg.controller.kappa == ref.controller.kappa
    assert (cfg.base_dir / cfg.robot.urdf).resolve() == (tmp_path / "urdf" / "omni.urdf").resolve()
    assert cfg.variant_names() == ["with-selection", "without-selection", "extra"]
    assert cfg.variant("extra").controller.kappa == 6.0


@pytest.mark.parametrize("text,match", [
    ('extends = "nowhere.toml"\n', "no such file"),
    ('extends = "child.toml"\n', "cycle"),
    ("extends = 3\n", "must be the path"),
])
def test_bad_extends(tmp_path, text, match):
    (tmp_path / "child.toml").write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(tmp_path / "child.toml")


def test_an_override_may_index_an_array():
    cfg = with_overrides(load_config(CONFIGS / "paper.toml"), {"noise.schedule[1].R[2][0]": 0.5})
    assert cfg.noise.schedule[1].R[2] == [0.5, 0.08, 0.08] and cfg.noise.schedule[2].R[2][0] == 0.01


@pytest.mark.parametrize("key,match", [
    ("noise.schedule[5].R", "out of range"), ("noise.sensor_period[0]", "not an array"),
    ("noise.schedule[x].R", "name\\[0\\]"),
])
def test_bad_indexed_overrides(key, match):
    with pytest.raises(ConfigError, match=match):
        with_overrides(load_config(CONFIGS / "paper.toml"), {key: 0.5})
