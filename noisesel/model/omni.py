"""The paper's closed-form Phantom Omni dynamics (section 4, Table 1).

These functions are the *reference* against which the URDF in
``urdf/phantom_omni.urdf`` is checked; the simulator itself always uses
Pinocchio.  All functions are vectorised over leading axes.

The printed formula has one typo, corrected here (see ``docs/errata.md``):
the coefficient ``a1`` of the Coriolis matrix contains ``sin(2 q2 + q3)``,
not ``cos(2 q2 + q3)``.  ``coriolis_matrix(..., as_printed=True)`` keeps the
printed version so that the discrepancy can be shown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OmniParameters", "TABLE1", "PAPER_GRAVITY", "mass_matrix", "coriolis_matrix", "gravity"]

#: The paper's gravitational acceleration, section 4 (m/s^2).
PAPER_GRAVITY = 9.8


@dataclass(frozen=True)
class OmniParameters:
    """Lumped dynamic parameters of Table 1.

    ``theta1..theta4`` in kg m^2, ``theta5, theta6`` in kg m, lengths in m.
    """

    theta1: float = 3.7e-3
    theta2: float = 7.0e-3
    theta3: float = 8.0e-3
    theta4: float = 0.4e-3
    theta5: float = 9.1e-3
    theta6: float = 5.2e-3
    l1: float = 0.0
    l2: float = 0.135
    l3: float = 0.130

    @property
    def elbow_offset(self) -> float:
        """Distance joint 2 -> joint 3 that a rigid serial chain needs: ``theta4 / theta6`` (m)."""
        return self.theta4 / self.theta6


TABLE1 = OmniParameters()


def _trig(q: np.ndarray):
    q = np.asarray(q, dtype=float)
    q2, q3 = q[..., 1], q[..., 2]
    return np.cos(q2), np.sin(q2), np.cos(q3), np.sin(q3), np.cos(q2 + q3), np.sin(q2 + q3), q2, q3


def mass_matrix(q: np.ndarray, p: OmniParameters = TABLE1) -> np.ndarray:
    """Inertia matrix ``M(q)`` of section 4.

    Parameters
    ----------
    q : array, shape ``(..., 3)`` (rad)

    Returns
    -------
    array, shape ``(..., 3, 3)`` (kg m^2)
    """
    c2, _, c3, _, c23, _, _, _ = _trig(q)
    M = np.zeros(np.shape(q)[:-1] + (3, 3))
    M[..., 0, 0] = p.theta1 + p.theta2 * c2**2 + p.theta3 * c23**2 + 2 * p.theta4 * c2 * c23
    M[..., 1, 1] = p.theta2 + p.theta3 + 2 * p.theta4 * c3
    M[..., 1, 2] = M[..., 2, 1] = p.theta3 + p.theta4 * c3
    M[..., 2, 2] = p.theta3
    return M


def coriolis_matrix(q: np.ndarray, v: np.ndarray, p: OmniParameters = TABLE1, *,
                    as_printed: bool = False) -> np.ndarray:
    """Coriolis matrix ``C(q, qd)`` of section 4 (Christoffel form).

    Parameters
    ----------
    q, v : arrays, shape ``(..., 3)`` (rad, rad/s)
    as_printed:
        Use ``cos(2 q2 + q3)`` in ``a1`` as the paper prints it (wrong);
        the default uses the derived ``sin(2 q2 + q3)``.

    Returns
    -------
    array, shape ``(..., 3, 3)`` (kg m^2 / s)
    """
    c2, s2, _, s3, c23, s23, q2, q3 = _trig(q)
    v = np.asarray(v, dtype=float)
    v1, v2, v3 = v[..., 0], v[..., 1], v[..., 2]
    last = np.cos(2 * q2 + q3) if as_printed else np.sin(2 * q2 + q3)
    a1 = p.theta2 * c2 * s2 + p.theta3 * c23 * s23 + p.theta4 * last
    a2 = p.theta3 * c23 * s23 + p.theta4 * c2 * s23
    a3 = p.theta4 * s3
    C = np.zeros(np.broadcast_shapes(np.shape(q), v.shape)[:-1] + (3, 3))
    C[..., 0, 0] = -(a1 * v2 + a2 * v3)
    C[..., 0, 1] = -a1 * v1
    C[..., 0, 2] = -a2 * v1
    C[..., 1, 0] = a1 * v1
    C[..., 1, 1] = -a3 * v3
    C[..., 1, 2] = -a3 * (v2 + v3)
    C[..., 2, 0] = a2 * v1
    C[..., 2, 1] = a3 * v2
    return C


def gravity(q: np.ndarray, p: OmniParameters = TABLE1, g: float = PAPER_GRAVITY) -> np.ndarray:
    """Gravity vector ``g(q)`` of section 4, shape ``(..., 3)`` (N m)."""
    c2, _, _, _, c23, _, _, _ = _trig(q)
    out = np.zeros(np.shape(q))
    out[..., 1] = p.theta5 * g * c2 + p.theta6 * g * c23
    out[..., 2] = p.theta6 * g * c23
    return out


def compare_with_closed_form(robot, *, samples: int = 1000, seed: int = 0,
                             p: OmniParameters = TABLE1) -> dict[str, float]:
    """Largest absolute differences between a 3-DOF RobotModel and the closed form.

    States are drawn uniformly within the joint limits intersected with the
    section-4 ranges, and the corners of those ranges are always included;
    velocities are uniform in +/- the URDF velocity limit (capped at 10 rad/s).

    Returns
    -------
    dict with keys ``M``, ``C``, ``g`` (corrected closed form),
    ``C_as_printed`` (the paper's typo) and ``samples``.
    """
    if robot.nv != 3:
        from noisesel.errors import ConfigError, Problem

        raise ConfigError(Problem(str(robot.source), f"the closed form is for 3 joints; this robot has {robot.nv}"))
    lo = np.maximum(np.nan_to_num(robot.limits.lower, neginf=-np.pi), SECTION4_RANGES[:, 0])
    hi = np.minimum(np.nan_to_num(robot.limits.upper, posinf=np.pi), SECTION4_RANGES[:, 1])
    vmax = np.minimum(np.nan_to_num(robot.limits.velocity, posinf=10.0), 10.0)
    rng = np.random.default_rng(seed)
    corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    q = np.vstack([corners, rng.uniform(lo, hi, size=(max(samples - len(corners), 0), 3))])
    v = rng.uniform(-vmax, vmax, size=q.shape)
    g = float(-robot.gravity_vector[2])
    return {
        "M": float(np.abs(robot.mass_matrix(q) - mass_matrix(q, p)).max()),
        "C": float(np.abs(robot.coriolis_matrix(q, v) - coriolis_matrix(q, v, p)).max()),
        "g": float(np.abs(robot.gravity(q) - gravity(q, p, g)).max()),
        "C_as_printed": float(np.abs(robot.coriolis_matrix(q, v) - coriolis_matrix(q, v, p, as_printed=True)).max()),
        "samples": int(len(q)),
    }


#: Section 4's physical ranges of the initial joint positions (rad), one row per joint.
SECTION4_RANGES = np.array([[-np.pi / 3, np.pi / 3], [0.0, 1.79], [-2.45, -0.25]])
