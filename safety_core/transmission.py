"""Motor <-> joint transmission of the two parallel units and the slider (paper eq. 1-2).

Each parallel unit has two back-to-back prismatic piezo motors ``d`` apart. Their common travel
is a virtual prismatic joint and their difference a virtual rotation:

    q_trans = L_first                 q_rot = atan((L_second - L_first) / d)
    L_first = q_trans                 L_second = q_trans + d * tan(q_rot)

Motor vector ``L = [L1..L5]`` (unit A = motors 1-2, unit B = motors 3-4, slider = motor 5) maps
to joints ``q = [q1..q5]`` (unit A -> q1, q2; unit B -> q3, q4; slider -> q5). The functions work
on plain 5-vectors with scalar math, compiled (``*_into``): the plant's and Algorithm 1's
compiled loops call them directly, and :class:`Transmission`'s methods call them from Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.array_checks import motor_vector
from safety_core.compiled import kernel
from safety_core.validation import require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class Transmission:
    """The eq. 1-2 mapping for parallel units whose motors are ``unit_spacing_m`` apart."""

    unit_spacing_m: float

    def __post_init__(self) -> None:
        require_positive("unit_spacing_m", self.unit_spacing_m)

    def joints_from_motors(self, motors: np.ndarray) -> np.ndarray:
        """Joint vector q for motor positions L (eq. 1-2)."""
        q = np.empty(5)
        joints_from_motors_into(motor_vector(motors, "motors"), self.unit_spacing_m, q)
        return q

    def motors_from_joints(self, joints: np.ndarray) -> np.ndarray:
        """Motor positions L for joint vector q (inverse of eq. 1-2)."""
        motors = np.empty(5)
        motors_from_joints_into(motor_vector(joints, "joints"), self.unit_spacing_m, motors)
        return motors

    def joint_jacobian(self, motors: np.ndarray) -> np.ndarray:
        """dq/dL at motor positions L (5x5, block diagonal)."""
        return joint_jacobian_of(motor_vector(motors, "motors"), self.unit_spacing_m)

    def motor_jacobian(self, joints: np.ndarray) -> np.ndarray:
        """dL/dq at joint vector q (5x5, block diagonal; the inverse of :meth:`joint_jacobian`)."""
        _, q2, _, q4, _ = (float(v) for v in joints)
        d = self.unit_spacing_m
        jac = np.eye(5)
        for row, angle in ((1, q2), (3, q4)):
            jac[row, row - 1] = 1.0
            jac[row, row] = d / math.cos(angle) ** 2
        return jac


@kernel
def joint_jacobian_of(motors: np.ndarray, unit_spacing_m: float) -> np.ndarray:
    """dq/dL at motor positions L (5x5, block diagonal)."""
    d = unit_spacing_m
    jac = np.eye(5)
    for row in (1, 3):
        ratio = (motors[row] - motors[row - 1]) / d
        slope = 1.0 / (d * (1.0 + ratio * ratio))
        jac[row, row - 1] = -slope
        jac[row, row] = slope
    return jac


@kernel
def motors_from_joints_into(joints: np.ndarray, unit_spacing_m: float, motors: np.ndarray) -> None:
    """Motor positions L for joint vector q (inverse of eq. 1-2), into ``motors``."""
    d = unit_spacing_m
    motors[0], motors[2], motors[4] = joints[0], joints[2], joints[4]
    motors[1] = joints[0] + d * math.tan(joints[1])
    motors[3] = joints[2] + d * math.tan(joints[3])


@kernel
def joints_from_motors_into(motors: np.ndarray, unit_spacing_m: float, q: np.ndarray) -> None:
    """Joint vector q for motor positions L (eq. 1-2), into ``q``."""
    d = unit_spacing_m
    q[0], q[2], q[4] = motors[0], motors[2], motors[4]
    q[1] = math.atan((motors[1] - motors[0]) / d)
    q[3] = math.atan((motors[3] - motors[2]) / d)


@kernel
def motor_forces_into(
    motors: np.ndarray, unit_spacing_m: float, joint_torques: np.ndarray, forces: np.ndarray
) -> None:
    """The motor forces equivalent to ``joint_torques`` (virtual work): (dq/dL)^T tau."""
    d = unit_spacing_m
    forces[4] = joint_torques[4]
    for rot in (1, 3):
        ratio = (motors[rot] - motors[rot - 1]) / d
        slope = 1.0 / (d * (1.0 + ratio * ratio))
        forces[rot - 1] = joint_torques[rot - 1] - slope * joint_torques[rot]
        forces[rot] = slope * joint_torques[rot]
