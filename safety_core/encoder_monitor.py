"""Encoder plausibility monitor: missing, non-finite, frozen and implausible readings (SPEC §5).

Each loop brings one reading per motor with the time it was sampled. A reading is

* **missing** when absent (``None``);
* **non-finite** when its position or timestamp is NaN or infinite;
* **frozen** when its sample time lags the loop time by more than ``max_age_s`` (the encoder or
  its link stopped delivering new samples);
* **implausible** when it moved further since the last accepted sample than the motor can have
  moved: the motion its commands allowed since then (``speed_margin`` x each loop's commanded
  speed x that loop's duration, summed), plus ``slip_allowance_m`` (servo overshoot, a
  stick-slip step) and ``jump_allowance_m`` (quantisation and noise). A loop commanded to hold
  adds nothing, so an offset that appears while the motor moves, or while the e-stop holds,
  stays implausible however long it lasts, instead of becoming "possible" as the gap grows.
  Without commanded speeds the unloaded speed is the bound. Also implausible: a timestamp that
  runs backwards or lies in the future, a reading outside the motor's stroke by more than
  ``stroke_margin_m``.

Only readings that pass every check become the reference (the *baseline*) for the next jump
check. :meth:`EncoderMonitor.rebaseline` replaces the baselines with the current readings, as
the operator's explicit act in idle with the motors unpowered (SPEC §5): the only way a reading
that jumped becomes the motor's position.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safety_core.kinematics import RobotModel
from safety_core.safety_states import EStopCause
from safety_core.validation import require_non_negative, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class EncoderMonitorParams:
    max_age_s: float = 0.045
    """Three 15 ms loops without a new sample is a frozen encoder."""
    speed_margin: float = 1.5
    jump_allowance_m: float = 2.0e-6
    slip_allowance_m: float = 20.0e-6
    """Quantisation (0.05 um) and noise never explain more than this between two samples."""
    stroke_margin_m: float = 0.5e-3
    future_tolerance_s: float = 1.0e-3
    """A sample stamped later than the loop by more than this is implausible."""

    def __post_init__(self) -> None:
        require_positive("max_age_s", self.max_age_s)
        require_positive("speed_margin", self.speed_margin)
        require_non_negative("jump_allowance_m", self.jump_allowance_m)
        require_non_negative("slip_allowance_m", self.slip_allowance_m)
        require_non_negative("stroke_margin_m", self.stroke_margin_m)
        require_non_negative("future_tolerance_s", self.future_tolerance_s)


@dataclass(frozen=True, slots=True)
class EncoderReading:
    """One encoder sample: position in metres and the time it was taken, in seconds."""

    position_m: float
    timestamp_s: float


@dataclass(frozen=True, slots=True)
class EncoderCheck:
    """The loop's verdict on the encoders."""

    positions_m: np.ndarray | None
    """The five positions when every reading passed, else None."""
    causes: frozenset[EStopCause]
    faulty_motors: tuple[int, ...]

    @property
    def valid(self) -> bool:
        return self.positions_m is not None


class EncoderMonitor:
    """Checks each loop's readings against the previous accepted ones."""

    __slots__ = (
        "_last_check_s",
        "_last_positions",
        "_last_times",
        "_lower",
        "_max_speeds",
        "_reach",
        "_upper",
        "params",
    )

    def __init__(self, model: RobotModel, params: EncoderMonitorParams | None = None) -> None:
        self.params = params or EncoderMonitorParams()
        motors = model.description.motors
        self._max_speeds = [m.unloaded_speed_m_s * self.params.speed_margin for m in motors]
        self._lower = [m.lower_m - self.params.stroke_margin_m for m in motors]
        self._upper = [m.upper_m + self.params.stroke_margin_m for m in motors]
        self._last_positions: list[float | None] = [None] * len(motors)
        self._last_times: list[float | None] = [None] * len(motors)
        self._reach: list[float] = [0.0] * len(motors)
        """How far each motor's commands allowed it to move since its last accepted sample."""
        self._last_check_s: float | None = None

    def check(
        self,
        readings: Sequence[EncoderReading | None] | None,
        now_s: float,
        commanded_speeds_m_s: Sequence[float] | None = None,
    ) -> EncoderCheck:
        """Judge one loop's readings at loop time ``now_s`` given the speeds the motors were
        commanded since the previous loop (None: any speed up to unloaded); never raises."""
        count = len(self._max_speeds)
        if commanded_speeds_m_s is None:
            commanded = self._max_speeds
        else:
            commanded = [
                min(float(v) * self.params.speed_margin, cap)
                for v, cap in zip(commanded_speeds_m_s, self._max_speeds, strict=True)
            ]
        # Each motor may have moved as far as its commands allowed over the loop just ended;
        # the allowance sums over the loops since its last good sample.
        elapsed = 0.0
        if self._last_check_s is not None and math.isfinite(now_s):
            elapsed = max(0.0, now_s - self._last_check_s)
        if math.isfinite(now_s):
            self._last_check_s = now_s
        self._reach = [r + v * elapsed for r, v in zip(self._reach, commanded, strict=True)]
        if (
            not isinstance(readings, Sequence)
            or isinstance(readings, str | bytes)
            or (len(readings) != count)
        ):
            return EncoderCheck(None, frozenset({EStopCause.ENCODER_MISSING}), tuple(range(count)))
        causes: set[EStopCause] = set()
        faulty: list[int] = []
        accepted: list[tuple[float, float]] = []
        for index, reading in enumerate(readings):
            verdict = self._check_one(index, reading, now_s, self._reach[index])
            if isinstance(verdict, EStopCause):
                causes.add(verdict)
                faulty.append(index)
            else:
                accepted.append(verdict)
        if faulty:
            # Only readings that pass become the reference for the next jump check.
            for index, reading in enumerate(readings):
                if index not in faulty:
                    self._accept(index, *self._values(reading))  # type: ignore[misc]
            return EncoderCheck(None, frozenset(causes), tuple(faulty))
        for index, (position, stamp) in enumerate(accepted):
            self._accept(index, position, stamp)
        return EncoderCheck(np.array([position for position, _ in accepted]), frozenset(), ())

    def _accept(self, index: int, position: float, stamp: float) -> None:
        self._last_positions[index] = position
        self._last_times[index] = stamp
        self._reach[index] = 0.0

    def readable(self, readings: object, now_s: float) -> bool:
        """Every reading present, finite, fresh and within its stroke: what a baseline needs."""
        if (
            not isinstance(readings, Sequence)
            or isinstance(readings, str | bytes)
            or len(readings) != len(self._max_speeds)
        ):
            return False
        return all(
            not isinstance(self._check_one(i, r, now_s, math.inf, baseline=False), EStopCause)
            for i, r in enumerate(readings)
        )

    def rebaseline(self, readings: Sequence[EncoderReading], now_s: float) -> np.ndarray:
        """Take the current readings as every channel's baseline (they must be
        :meth:`readable`): the operator's explicit act, in idle with the motors unpowered.
        Returns the new baseline positions."""
        positions = []
        for index, reading in enumerate(readings):
            values = self._values(reading)
            assert values is not None
            self._accept(index, *values)
            positions.append(values[0])
        return np.array(positions)

    @staticmethod
    def _values(reading: object) -> tuple[float, float] | None:
        """(position, stamp) as floats if ``reading`` is an :class:`EncoderReading` of real
        numbers, else None."""
        if not isinstance(reading, EncoderReading):
            return None
        position, stamp = reading.position_m, reading.timestamp_s
        if not all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) for v in (position, stamp)
        ):
            return None
        try:
            return float(position), float(stamp)
        except (OverflowError, ValueError):
            return math.inf, math.inf

    def _check_one(
        self, index: int, reading: object, now_s: float, reach_m: float, baseline: bool = True
    ) -> EStopCause | tuple[float, float]:
        values = self._values(reading)
        if values is None:
            return EStopCause.ENCODER_MISSING
        position, stamp = values
        if not (math.isfinite(position) and math.isfinite(stamp)):
            return EStopCause.ENCODER_NON_FINITE
        if not math.isfinite(now_s) or now_s - stamp > self.params.max_age_s:
            return EStopCause.ENCODER_FROZEN
        if stamp > now_s + self.params.future_tolerance_s:
            return EStopCause.ENCODER_IMPLAUSIBLE  # a sample from the future
        if not self._lower[index] <= position <= self._upper[index]:
            return EStopCause.ENCODER_IMPLAUSIBLE
        last_position, last_time = self._last_positions[index], self._last_times[index]
        if baseline and last_position is not None and last_time is not None:
            if stamp < last_time:
                return EStopCause.ENCODER_IMPLAUSIBLE
            reach = reach_m + self.params.slip_allowance_m + self.params.jump_allowance_m
            if abs(position - last_position) > reach:
                return EStopCause.ENCODER_IMPLAUSIBLE
        return position, stamp
