"""A test double of the plant: motors do exactly what they are told, encoders report it.

Each loop every motor moves towards its target by at most its speed x the loop time (so the
supervisor's synchronised speeds bring all of them to their targets at the loop's end), and the
encoders report the positions, stamped with the loop's time. Faults are injected by the tests:
a motor can be shoved (slip), an encoder can be overridden.
"""

from __future__ import annotations

import math

import numpy as np

from safety_core.encoder_monitor import EncoderReading
from safety_core.kinematics import RobotModel
from safety_core.supervisor import MotorCommand


class ExactPlant:
    def __init__(self, model: RobotModel, q: np.ndarray | None = None) -> None:
        self.model = model
        self.motors_m = model.transmission.motors_from_joints(
            model.home_q if q is None else q)
        self.time_s = 0.0

    def readings(self) -> list[EncoderReading | None]:
        return [EncoderReading(float(p), self.time_s) for p in self.motors_m]

    def apply(self, command: MotorCommand, dt_s: float) -> None:
        reach = command.speeds_m_s * dt_s
        step = np.clip(command.targets_m - self.motors_m, -reach, reach)
        # Arrive exactly where the arithmetic says (no rounding drift past the target).
        arrived = np.abs(command.targets_m - self.motors_m) <= reach + 1e-15
        self.motors_m = np.where(arrived, command.targets_m, self.motors_m + step)
        self.time_s += dt_s

    def shove(self, motor: int, distance_m: float) -> None:
        self.motors_m[motor] += distance_m

    @property
    def joints(self) -> np.ndarray:
        return self.model.transmission.joints_from_motors(self.motors_m)


def finite(value: float) -> bool:
    return math.isfinite(value)
