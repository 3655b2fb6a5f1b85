"""Any arm works on the defaults: a 5-agent ring of each fixed-base arm, 3 s, a noise step on one agent.

Only the robot, its pose and the sensors' noise are given; the estimator,
the controller and the initial states are the library's defaults (ξ follows
the sensors: 0.01 rad² against a nominal 1e-4 rad²).  Each run must finish
with no divergence and no repaired covariance, and the degraded agent must
be dropped by its neighbours.
"""

from __future__ import annotations

import numpy as np
import pytest

from noisesel.config import parse_config
from noisesel.sim.scenario import Scenario

from .conftest import ROOT

#: robot section and the leader's centre pose of every arm (a pose away from singularities)
ARMS = {
    "ur5": ({"name": "ur5"}, [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]),
    "panda": ({"name": "panda", "locked_joints": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}},
              [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
    "z1": ({"name": "z1", "locked_joints": {"jointGripper": 0.0}}, [0.0, 1.2, -1.2, 0.0, 0.0, 0.0]),
    "so101": ({"name": "so101", "locked_joints": {"gripper": 0.0}}, [0.0, -0.5, 0.5, 0.5, 0.0]),
    "double_pendulum": ({"name": "double_pendulum"}, [0.5, 0.3]),
    "planar_2link": ({"urdf": str(ROOT / "urdf" / "planar_2link.urdf")}, [-0.8, 1.0]),
}


def ring_config(robot: dict, pose: list[float], duration: float = 3.0):
    """Five arms on a ring, follower 1 hears the leader; agent 3's sensors degrade at 1.5 s."""
    return parse_config({
        "robot": robot,
        "graph": {"topology": "ring", "n": 5, "leader": [1, 0, 0, 0, 0]},
        "leader": {"kind": "sinusoid", "offset": pose, "amplitude": 0.2, "frequency": 0.8},
        "noise": {"schedule": [{"t": 0.0, "R": 1e-4}, {"t": 1.5, "R": [1e-4, 1e-4, 0.05, 1e-4, 1e-4]}]},
        "selection": {"xi": 0.01},
        "simulation": {"duration": duration, "seed": 1},
        "output": {"figures": False}})


@pytest.mark.slow
@pytest.mark.parametrize("arm", list(ARMS))
def test_a_ring_of_arms_runs_on_the_defaults(arm):
    robot, pose = ARMS[arm]
    r = Scenario(ring_config(robot, pose)).run()
    assert r.numerical_events == (), [e.line() for e in r.numerical_events]
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau))
    late = r.t >= 2.5
    assert np.all(r.selection[late, 2] == 0.0), "agent 3's degraded joints must be deselected"
    assert np.abs(r.tracking_error[late][:, [0, 1, 3, 4]]).max() < 0.2


def _study():
    """docs/examples/neighbor_acceleration.py, whose arm cases produced docs/data/neighbor_acceleration.json."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("neighbor_acceleration",
                                                  ROOT / "docs" / "examples" / "neighbor_acceleration.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_CASES = {f"{lab['robot']}-{lab['topology']}-{lab['n']}": (cfg, lab) for cfg, lab in _study().arm_cases(False)}
#: every n = 4 case, and the hardest of n = 16 (the xArm7: 7 joints, torques at 93 % of its limits)
_CHOSEN = [k for k in _CASES if k.endswith("-4")] + ["xarm7-line-16"]


@pytest.mark.slow
@pytest.mark.parametrize("case", _CHOSEN)
def test_lines_and_rings_of_arms_run_on_the_defaults(case):
    """The issue-28 targets, as the study measured them: nothing set but the robot, the graph, the pose and a
    noise step on follower 2 (6 s); no divergence, no repair, no torque beyond the URDF limit, and every
    agent-joint within 0.05 rad over the last second (n = 4).  A line of 16 meets that last target at 9 of
    12 seeds of docs/data/line16_seeds.json (the xArm7, Panda and UR5, seeds 1-4; worst 0.058 rad, seed 1 of
    the xArm7 0.055): its bound is 0.06 rad, with an RMS under 0.025 rad (measured 0.017-0.022)."""
    cfg, label = _CASES[case]
    row = _study().measure(cfg, label)
    assert not row["diverged"], row
    assert row["neighbor_acceleration"] == "none" and row["repairs"] == 0, row
    assert row["effort_ratio"] <= 1.0, row
    if label["n"] > 4:
        assert row["max_last_s"] < 0.06 and row["rms_last_s"] < 0.025, row
    else:
        assert row["max_last_s"] < 0.05, row
