"""The FPGA servo: a position loop at 10 kHz driving each motor towards the host's target.

Each control loop the host sends every motor a target and a speed (SPEC §6). The FPGA closes a
proportional position loop at ``rate_hz``: it asks the motor for ``gain * (target - position)``,
saturated at the commanded speed, so a motor travels at the commanded speed and settles on its
target with a time constant of ``1 / gain``; the motor delivers what its load allows
(:func:`plant_models.piezo_motor.motor_step`). Because every motor's speed is scaled to its own
distance, motors that are not slowed by load stay synchronised along the motor-space line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel
from safety_core.validation import ConfigError, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class ServoParams:
    rate_hz: float = 10_000.0
    """The FPGA's loop rate [paper]."""
    position_gain_per_s: float = 400.0
    """Settling time constant 2.5 ms, well inside the 15 ms host loop [assumed]."""

    def __post_init__(self) -> None:
        require_positive("rate_hz", self.rate_hz)
        require_positive("position_gain_per_s", self.position_gain_per_s)
        if self.position_gain_per_s / self.rate_hz >= 1.0:
            raise ConfigError("position_gain_per_s", "must be below rate_hz (a stable loop)")


def servo_drive(
    targets_m: np.ndarray,
    positions_m: np.ndarray,
    speeds_m_s: np.ndarray,
    dt_s: float,
    params: ServoParams,
) -> np.ndarray:
    """The velocity the servo asks of each motor for the next ``dt_s``.

    Below saturation the continuous loop closes the error as ``exp(-gain t)``; the drive is the
    constant velocity that does exactly that over ``dt_s``, so a coarser integration step gives
    the same unloaded motion as the FPGA's own 10 kHz (only the load updates get coarser).
    """
    closing = closing_rate(params, dt_s)
    return np.array(
        [
            servo_drive_kernel(float(t), float(p), float(v), closing)
            for t, p, v in zip(targets_m, positions_m, speeds_m_s, strict=True)
        ]
    )


def closing_rate(params: ServoParams, dt_s: float) -> float:
    """The drive per metre of error that closes ``exp(-gain dt)`` of it over ``dt_s``."""
    return (1.0 - math.exp(-params.position_gain_per_s * dt_s)) / dt_s


@kernel
def servo_drive_kernel(
    target_m: float, position_m: float, speed_m_s: float, closing: float
) -> float:
    """One motor's drive: the closing velocity, saturated at the commanded speed."""
    return min(speed_m_s, max(-speed_m_s, closing * (target_m - position_m)))
