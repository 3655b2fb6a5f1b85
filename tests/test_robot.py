"""RobotModel: Pinocchio against the paper's closed form, and dynamic identities."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from noisesel.errors import ConfigError
from noisesel.model import omni
from noisesel.model.robot import RobotModel, example_robots

from .conftest import OMNI_URDF


def _omni_states(rng, n=1000):
    lo, hi = omni.SECTION4_RANGES.T
    corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    q = np.vstack([corners, rng.uniform(lo, hi, size=(n, 3))])
    v = rng.uniform(-10, 10, size=q.shape)
    return q, v


# ---------------------------------------------------------------- closed form
def test_mass_matrix_matches_closed_form(omni_model, rng):
    q, _ = _omni_states(rng)
    assert np.abs(omni_model.mass_matrix(q) - omni.mass_matrix(q)).max() <= 1e-9


def test_coriolis_matrix_matches_corrected_closed_form(omni_model, rng):
    q, v = _omni_states(rng)
    err = np.abs(omni_model.coriolis_matrix(q, v) - omni.coriolis_matrix(q, v)).max()
    assert err <= 1e-9


def test_printed_coriolis_is_wrong(omni_model, rng):
    """The erratum: a1 needs sin(2 q2 + q3); the printed cos is off by O(theta4 |qd|)."""
    q, v = _omni_states(rng)
    err = np.abs(omni_model.coriolis_matrix(q, v) - omni.coriolis_matrix(q, v, as_printed=True)).max()
    assert err > 1e-3


def test_corrected_coriolis_is_christoffel_of_closed_form_mass(rng):
    """Derive C from M by finite-difference Christoffel symbols: independent of Pinocchio."""
    q, v = _omni_states(rng, 50)
    h = 1e-6
    for qk, vk in zip(q, v):
        dM = np.empty((3, 3, 3))  # dM[i] = dM/dq_i
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            dM[i] = (omni.mass_matrix(qk + e) - omni.mass_matrix(qk - e)) / (2 * h)
        # c_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) v_i
        gamma = 0.5 * (np.einsum("ikj->kji", dM) + np.einsum("jki->kji", dM) - np.einsum("kij->kji", dM))
        C = np.einsum("kji,i->kj", gamma, vk)
        assert np.allclose(C, omni.coriolis_matrix(qk, vk), atol=1e-9)


def test_gravity_matches_closed_form(omni_model, rng):
    q, _ = _omni_states(rng)
    assert np.abs(omni_model.gravity(q) - omni.gravity(q)).max() <= 1e-9


def test_compare_helper_reports_all_quantities(omni_model):
    res = omni.compare_with_closed_form(omni_model, samples=200, seed=1)
    assert res["samples"] == 200
    assert max(res["M"], res["C"], res["g"]) <= 1e-9
    assert res["C_as_printed"] > 1e-3


# ---------------------------------------------------------------- URDF facts
def test_urdf_limits_contain_section4_ranges(omni_model):
    lo, hi = omni_model.limits.lower, omni_model.limits.upper
    assert np.all(lo <= omni.SECTION4_RANGES[:, 0] + 1e-15)
    assert np.all(hi >= omni.SECTION4_RANGES[:, 1] - 1e-15)


def test_elbow_offset_is_theta4_over_theta6():
    root = ET.parse(OMNI_URDF).getroot()
    j3 = next(j for j in root.iter("joint") if j.get("name") == "joint3")
    d = float(j3.find("origin").get("xyz").split()[0])
    assert d == pytest.approx(omni.TABLE1.elbow_offset, rel=1e-15)
    assert d == pytest.approx(1 / 13, rel=1e-15)
    assert abs(d - omni.TABLE1.l2) > 0.05  # not l2: see docs/model.md


def test_urdf_inertials_are_physically_valid():
    for link in ET.parse(OMNI_URDF).getroot().iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass = float(inertial.find("mass").get("value"))
        a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                            [a["ixz"], a["iyz"], a["izz"]]])
        w = np.linalg.eigvalsh(inertia)
        assert mass > 0 and w[0] > 0, link.get("name")
        # triangle inequality of principal moments (equality = a planar body)
        assert w[2] <= w[0] + w[1] + 1e-15, link.get("name")


# ---------------------------------------------------------------- identities
@pytest.fixture(scope="module", params=["omni", "ur5", "z1-locked", "double_pendulum", "so101"])
def any_robot(request):
    from .conftest import OMNI_URDF as path

    if request.param == "omni":
        return RobotModel.from_urdf(path, gravity=9.8)
    if request.param == "z1-locked":
        return RobotModel.from_example("z1", locked_joints={"jointGripper": 0.0})
    return RobotModel.from_example(request.param)


def _states(robot, rng, n):
    lo = np.nan_to_num(robot.limits.lower, neginf=-np.pi).clip(-np.pi, np.pi)
    hi = np.nan_to_num(robot.limits.upper, posinf=np.pi).clip(-np.pi, np.pi)
    q = rng.uniform(lo, hi, size=(n, robot.nv))
    v = rng.normal(size=(n, robot.nv))
    tau = rng.normal(size=(n, robot.nv))
    return q, v, tau


def test_forward_dynamics_equals_solve(any_robot, rng):
    q, v, tau = _states(any_robot, rng, 100)
    a = any_robot.forward_dynamics(q, v, tau)
    M = any_robot.mass_matrix(q)
    rhs = tau - np.einsum("bij,bj->bi", any_robot.coriolis_matrix(q, v), v) - any_robot.gravity(q)
    ref = np.linalg.solve(M, rhs[..., None])[..., 0]
    assert np.allclose(a, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_nonlinear_effects_is_coriolis_plus_gravity(any_robot, rng):
    q, v, _ = _states(any_robot, rng, 50)
    nle = any_robot.nonlinear_effects(q, v)
    ref = np.einsum("bij,bj->bi", any_robot.coriolis_matrix(q, v), v) + any_robot.gravity(q)
    assert np.allclose(nle, ref, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_mdot_minus_2c_is_skew(any_robot, rng):
    q, v, _ = _states(any_robot, rng, 30)
    h = 1e-6
    Mdot = (any_robot.mass_matrix(q + h * v) - any_robot.mass_matrix(q - h * v)) / (2 * h)
    N = Mdot - 2 * any_robot.coriolis_matrix(q, v)
    scale = np.abs(Mdot).max() + 1e-12
    assert np.abs(N + np.swapaxes(N, -1, -2)).max() <= 1e-6 * scale


def test_mass_matrix_is_symmetric_positive_definite(any_robot, rng):
    q, _, _ = _states(any_robot, rng, 30)
    M = any_robot.mass_matrix(q)
    assert np.array_equal(M, np.swapaxes(M, -1, -2))
    assert np.all(np.linalg.eigvalsh(M)[:, 0] > 0)


def test_batched_api_equals_loop(any_robot, rng):
    q, v, tau = _states(any_robot, rng, 10)
    shape = (2, 5, any_robot.nv)
    qb, vb, tb = q.reshape(shape), v.reshape(shape), tau.reshape(shape)
    for name, args in [("mass_matrix", (qb,)), ("coriolis_matrix", (qb, vb)), ("gravity", (qb,)),
                       ("nonlinear_effects", (qb, vb)), ("forward_dynamics", (qb, vb, tb))]:
        fn = getattr(any_robot, name)
        batched = fn(*args)
        looped = np.array([[fn(*(a[i, j] for a in args)) for j in range(5)] for i in range(2)])
        assert batched.shape == looped.shape, name
        assert np.array_equal(batched, looped), name


def test_forward_dynamics_out_argument(omni_model, rng):
    q, v, tau = _states(omni_model, rng, 7)
    out = np.empty_like(q)
    res = omni_model.forward_dynamics(q, v, tau, out=out)
    assert res is out
    assert np.array_equal(out, omni_model.forward_dynamics(q, v, tau))


def test_gravity_is_configurable(rng):
    a = RobotModel.from_urdf(OMNI_URDF, gravity=9.8)
    b = RobotModel.from_urdf(OMNI_URDF, gravity=[0.0, 0.0, -19.6])
    q, _, _ = _states(a, rng, 5)
    assert np.allclose(2 * a.gravity(q), b.gravity(q), atol=1e-15)


def test_locked_joint_is_removed():
    z1 = RobotModel.from_example("z1", locked_joints={"jointGripper": 0.0})
    assert z1.nv == 6 and "jointGripper" not in z1.joint_names
    assert z1.limits.lower.shape == (6,)


def test_example_robot_discovery():
    robots = example_robots()
    for name in ["ur5", "double_pendulum", "so101", "z1"]:
        assert name in robots and robots[name].is_file()


# ---------------------------------------------------------------- bad input
def _write(tmp_path, text, name="bad.urdf"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        RobotModel.from_urdf(tmp_path / "nope.urdf")


def test_malformed_xml_is_a_config_error(tmp_path):
    p = _write(tmp_path, OMNI_URDF.read_text().replace("</robot>", ""))
    with pytest.raises(ConfigError, match="malformed XML") as exc:
        RobotModel.from_urdf(p)
    assert "bad.urdf" in str(exc.value)


def test_missing_inertial_is_a_config_error(tmp_path):
    text = OMNI_URDF.read_text()
    start = text.index("<link name=\"link3\">")
    end = text.index("</link>", start)
    p = _write(tmp_path, text[:start] + '<link name="link3">' + text[end:])
    with pytest.raises(ConfigError, match="singular") as exc:
        RobotModel.from_urdf(p)
    assert "link3" in str(exc.value) and "bad.urdf" in str(exc.value)


def test_no_inertials_at_all_is_a_config_error(tmp_path):
    import re

    text = re.sub(r"<inertial>.*?</inertial>", "", OMNI_URDF.read_text(), flags=re.S)
    with pytest.raises(ConfigError, match="singular"):
        RobotModel.from_urdf(_write(tmp_path, text))


def test_unknown_robot_name_suggests(tmp_path):
    with pytest.raises(ConfigError, match="did you mean 'ur5'"):
        RobotModel.load("ur55")


def test_unknown_locked_joint(tmp_path):
    with pytest.raises(ConfigError, match="unknown joint"):
        RobotModel.from_urdf(OMNI_URDF, locked_joints=["elbow"])


def test_continuous_joint_is_rejected():
    with pytest.raises(ConfigError, match="one scalar coordinate"):
        RobotModel.from_example("double_pendulum_continuous")


def test_not_a_urdf(tmp_path):
    p = _write(tmp_path, "<robot name='x'><link name='a'/><joint name='j' type='revolute'>"
               "<parent link='a'/><child link='missing'/></joint></robot>")
    with pytest.raises(ConfigError) as exc:
        RobotModel.from_urdf(p)
    assert "bad.urdf" in str(exc.value)


# ---------------------------------------------------------------- CLI
def test_cli_check_model_passes():
    from typer.testing import CliRunner

    from noisesel.cli import app

    res = CliRunner().invoke(app, ["check-model", str(OMNI_URDF), "--samples", "200"])
    assert res.exit_code == 0, res.output
    assert res.output.count("pass") == 3


def test_cli_bad_urdf_exits_2_without_traceback(tmp_path):
    p = _write(tmp_path, "<robot>")
    proc = subprocess.run([sys.executable, "-m", "noisesel.cli", "check-model", str(p)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "bad.urdf" in proc.stderr and "malformed XML" in proc.stderr


def test_forward_dynamics_does_not_depend_on_batching(omni_model, rng):
    """One item gives the same bits alone, in a small batch (1 thread) or a large one (threads)."""
    q, v, tau = _states(omni_model, rng, 64)
    big = omni_model.forward_dynamics(q, v, tau)
    small = omni_model.forward_dynamics(q[:3], v[:3], tau[:3])
    single = omni_model.forward_dynamics(q[:1], v[:1], tau[:1])
    assert np.array_equal(big[:3], small) and np.array_equal(big[:1], single)


def test_inverse_dynamics_is_m_a_plus_nle(any_robot, rng):
    q, v, a = _states(any_robot, rng, 40)
    tau = any_robot.inverse_dynamics(q, v, a)
    ref = np.einsum("bij,bj->bi", any_robot.mass_matrix(q), a) + any_robot.nonlinear_effects(q, v)
    assert np.allclose(tau, ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()))
    assert np.allclose(any_robot.forward_dynamics(q, v, tau), a, rtol=1e-7, atol=1e-7)
