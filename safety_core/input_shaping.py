"""Master input shaping (paper eq. 11-12): dominant axis, Vmax clamp, Amax rate limit.

The master (joystick) gives ``m = [m1, m2, m3, m4, m5]``: tip translation speeds along world x, y,
z in m/s and pivot rates about world x and y through the RCM in rad/s. Each loop:

1. **Dominant axis.** Only the axis with the largest deflection is used, to reject unintended
   cross-axis motion. Deflections are compared relative to each axis' configured full-scale speed,
   since m/s and rad/s cannot be compared directly.
2. **Vmax clamp** (eq. 11): the dominant axis' speed is clamped to the current Vmax of its kind.
3. **Amax limit** (eq. 12), in both directions and on every axis: the shaped speed changes by at
   most ``Amax * dt`` per loop, so switching axes ramps one down while the other ramps up.
4. A final clamp to the current Vmax, which bites only when Vmax was just lowered below the
   previous speed: slowing down for safety takes precedence over the acceleration limit.

Input that is not five finite numbers, or a loop period that is not finite and positive, gives
zero motion and a reason; it never reaches the motors.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from safety_core.array_checks import all_finite
from safety_core.compiled import kernel
from safety_core.validation import require_positive

AXIS_COUNT = 5
TRANSLATION_AXES = (0, 1, 2)
ROTATION_AXES = (3, 4)
AXIS_NAMES = ("tip_x", "tip_y", "tip_z", "pivot_x", "pivot_y")


class ShapingReason(StrEnum):
    """Why the shaped speed is what it is (the first that applies)."""

    MOVING = "moving"
    IDLE = "idle"
    NON_FINITE_INPUT = "non_finite_input"
    MALFORMED_INPUT = "malformed_input"
    BAD_LOOP_PERIOD = "bad_loop_period"
    BAD_VMAX_SCALE = "bad_vmax_scale"


@dataclass(frozen=True, kw_only=True, slots=True)
class SpeedLimits:
    """Full-scale speeds and accelerations of the needle, at the RCM on the tip [assumed].

    Rotation: 12 deg/s, the paper's maximum pivot rate in RCM mode. Translation: 1 mm/s, a tenth
    of the motors' unloaded speed. Accelerations reach full speed in 0.2 s.
    """

    vmax_translation_m_s: float = 1.0e-3
    vmax_rotation_rad_s: float = math.radians(12.0)
    amax_translation_m_s2: float = 5.0e-3
    amax_rotation_rad_s2: float = math.radians(60.0)

    def __post_init__(self) -> None:
        require_positive("vmax_translation_m_s", self.vmax_translation_m_s)
        require_positive("vmax_rotation_rad_s", self.vmax_rotation_rad_s)
        require_positive("amax_translation_m_s2", self.amax_translation_m_s2)
        require_positive("amax_rotation_rad_s2", self.amax_rotation_rad_s2)

    def vmax(self, axis: int) -> float:
        return self.vmax_translation_m_s if axis < 3 else self.vmax_rotation_rad_s

    def amax(self, axis: int) -> float:
        return self.amax_translation_m_s2 if axis < 3 else self.amax_rotation_rad_s2


@dataclass(frozen=True, slots=True)
class ShapedInput:
    """The slave speed command ``s`` (5 axes, SI) and how it was obtained."""

    speeds: np.ndarray
    dominant_axis: int | None
    reason: ShapingReason
    vmax_clamped: bool = False
    rate_limited: bool = False

    @property
    def is_motion(self) -> bool:
        return bool(np.any(self.speeds != 0.0))


_ZERO = (0.0,) * AXIS_COUNT


def _stopped(reason: ShapingReason) -> ShapedInput:
    return ShapedInput(np.zeros(AXIS_COUNT), None, reason)


def _is_real(value: object) -> bool:
    kind = type(value)
    if kind is float or kind is int:  # the common case, without the ABC machinery
        return True
    return isinstance(value, numbers.Real) and kind is not bool


def _to_float(value: float) -> float:
    """A real number as a float; one too large for a float (a huge int) is infinite."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _as_floats(values: Sequence[float] | np.ndarray) -> tuple[float, ...] | None:
    """Five real numbers as floats (numpy scalars welcome); None for anything else."""
    common = type(values) is tuple and len(values) == AXIS_COUNT
    if common and all(type(v) is float for v in values):  # without the ABC checks
        return values  # type: ignore[return-value]
    if type(values) is np.ndarray:
        if values.shape != (AXIS_COUNT,) or values.dtype.kind not in "fiu":
            return None
        return tuple(values.tolist())
    if isinstance(values, str | bytes) or not isinstance(values, Sequence):
        return None
    try:
        if len(values) != AXIS_COUNT or not all(_is_real(v) for v in values):
            return None
        return tuple(_to_float(v) for v in values)
    except (TypeError, ValueError):
        return None


def shape_master_input(
    master: Sequence[float] | np.ndarray,
    previous: Sequence[float] | np.ndarray,
    limits: SpeedLimits,
    loop_period_s: float,
    vmax_scale: float = 1.0,
) -> ShapedInput:
    """Shape one loop's master input ``master`` given the previous shaped speeds ``previous``.

    ``vmax_scale`` in [0, 1] is the online Vmax reset's factor on both full-scale speeds.
    """
    if not (
        _is_real(loop_period_s) and math.isfinite(_to_float(loop_period_s)) and loop_period_s > 0.0
    ):
        return _stopped(ShapingReason.BAD_LOOP_PERIOD)
    if not (_is_real(vmax_scale) and 0.0 <= vmax_scale <= 1.0):
        return _stopped(ShapingReason.BAD_VMAX_SCALE)
    loop_period_s, vmax_scale = float(loop_period_s), float(vmax_scale)
    m = _as_floats(master)
    if m is None:
        return _stopped(ShapingReason.MALFORMED_INPUT)
    master_array = np.array(m)
    if not all_finite(master_array):
        return _stopped(ShapingReason.NON_FINITE_INPUT)
    if type(previous) is np.ndarray and previous.dtype == np.float64 and previous.shape == (5,):
        previous_array = previous  # the supervisor's own last shaped speeds
    else:
        prev = _as_floats(previous)
        previous_array = np.array(_ZERO if prev is None else prev, dtype=float)
    if not all_finite(previous_array):
        previous_array = np.zeros(AXIS_COUNT)
    speeds = np.empty(AXIS_COUNT)
    dominant, clamped, limited, moving = shape_kernel(
        master_array,
        previous_array,
        limits.vmax_translation_m_s,
        limits.vmax_rotation_rad_s,
        limits.amax_translation_m_s2 * loop_period_s,
        limits.amax_rotation_rad_s2 * loop_period_s,
        vmax_scale,
        speeds,
    )
    reason = ShapingReason.MOVING if moving else ShapingReason.IDLE
    return ShapedInput(speeds, None if dominant < 0 else dominant, reason, clamped, limited)


@kernel
def shape_kernel(
    master: np.ndarray,
    previous: np.ndarray,
    vmax_translation: float,
    vmax_rotation: float,
    step_translation: float,
    step_rotation: float,
    vmax_scale: float,
    speeds: np.ndarray,
) -> tuple[int, bool, bool, bool]:
    """Steps 1-4 on validated input, into ``speeds``: returns the dominant axis (-1: none),
    whether a Vmax clamp and whether the Amax limit acted, and whether any speed is not zero.
    ``step_*``: Amax times the loop period, the largest change of a speed in one loop."""
    dominant, best = -1, 0.0
    for axis in range(AXIS_COUNT):
        full_scale = vmax_translation if axis < 3 else vmax_rotation
        deflection = abs(master[axis]) / full_scale
        if deflection > best:
            dominant, best = axis, deflection
    clamped = limited = moving = False
    for axis in range(AXIS_COUNT):
        vmax = (vmax_translation if axis < 3 else vmax_rotation) * vmax_scale
        wanted = 0.0
        if axis == dominant:
            wanted = min(max(master[axis], -vmax), vmax)
            clamped = clamped or wanted != master[axis]
        step = step_translation if axis < 3 else step_rotation
        change = wanted - previous[axis]
        if change > step:
            change, limited = step, True
        elif change < -step:
            change, limited = -step, True
        speed = previous[axis] + change
        if speed > vmax:
            speed, clamped = vmax, True
        elif speed < -vmax:
            speed, clamped = -vmax, True
        speeds[axis] = speed
        moving = moving or speed != 0.0
    return dominant, clamped, limited, moving
