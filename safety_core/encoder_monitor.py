"""Encoder plausibility monitor: missing, non-finite, frozen and implausible readings (SPEC §5).

Each loop brings one reading per motor with the time it was sampled: a list of
:class:`EncoderReading` (``None`` for a channel that gave nothing), or an :class:`EncoderFrame`
of arrays, as an encoder interface that reads every channel at once delivers them. A reading is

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
that jumped becomes the motor's position. A reading that creeps under the allowances, sample by
sample, passes here; the motion-consistency monitor adds its strays up across every stop and
reset (:mod:`safety_core.motion_consistency`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel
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
class EncoderFrame:
    """One sample of every encoder, read at once: each channel's position (m) and the time its
    sample was taken (s), as float64 arrays of one value per channel. Every channel has a
    sample (a channel that gave none is a ``None`` in a list of :class:`EncoderReading`).
    The monitor copies what it takes, so a caller may reuse the arrays afterwards."""

    positions_m: np.ndarray
    timestamps_s: np.ndarray

    def __post_init__(self) -> None:
        for name, value in (("positions_m", self.positions_m), ("timestamps_s", self.timestamps_s)):
            if type(value) is not np.ndarray or value.dtype != np.float64 or value.ndim != 1:
                raise TypeError(f"{name}: a one-dimensional float64 array, got {value!r}")
        if self.positions_m.shape != self.timestamps_s.shape:
            raise ValueError(
                f"timestamps_s: one per position ({self.positions_m.shape[0]}), "
                f"got {self.timestamps_s.shape[0]}"
            )

    def readings(self) -> list[EncoderReading]:
        """The same samples as one :class:`EncoderReading` per channel."""
        return [
            EncoderReading(position, stamp)
            for position, stamp in zip(
                self.positions_m.tolist(), self.timestamps_s.tolist(), strict=True
            )
        ]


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


CAUSES = (
    None,
    EStopCause.ENCODER_MISSING,
    EStopCause.ENCODER_NON_FINITE,
    EStopCause.ENCODER_FROZEN,
    EStopCause.ENCODER_IMPLAUSIBLE,
)
""":func:`classify_readings_kernel`'s verdicts, by code (0: the reading passes)."""
PASSES, MISSING, NON_FINITE, FROZEN, IMPLAUSIBLE = range(len(CAUSES))


class EncoderMonitor:
    """Checks each loop's readings against the previous accepted ones."""

    __slots__ = (
        "_every_channel",
        "_last_check_s",
        "_last_positions",
        "_last_times",
        "_lower",
        "_max_speeds",
        "_reach",
        "_settings",
        "_upper",
        "params",
    )

    def __init__(self, model: RobotModel, params: EncoderMonitorParams | None = None) -> None:
        self.params = params or EncoderMonitorParams()
        p = self.params
        motors = model.description.motors
        self._max_speeds = np.array([m.unloaded_speed_m_s * p.speed_margin for m in motors])
        self._lower = np.array([m.lower_m - p.stroke_margin_m for m in motors])
        self._upper = np.array([m.upper_m + p.stroke_margin_m for m in motors])
        self._settings = np.array(
            [p.max_age_s, p.future_tolerance_s, p.slip_allowance_m + p.jump_allowance_m]
        )
        # NaN: no accepted sample yet (an accepted one is always finite).
        self._last_positions = np.full(len(motors), np.nan)
        self._last_times = np.full(len(motors), np.nan)
        self._every_channel = np.ones(len(motors), dtype=np.bool_)
        """A frame's channels all have a sample (the classify kernel only reads this)."""
        self._reach = np.zeros(len(motors))
        """How far each motor's commands allowed it to move since its last accepted sample."""
        self._last_check_s: float | None = None

    def check(
        self,
        readings: EncoderFrame | Sequence[EncoderReading | None] | None,
        now_s: float,
        commanded_speeds_m_s: Sequence[float] | None = None,
    ) -> EncoderCheck:
        """Judge one loop's readings at loop time ``now_s`` given the speeds the motors were
        commanded since the previous loop (None: any speed up to unloaded); never raises."""
        count = len(self._max_speeds)
        if commanded_speeds_m_s is None:
            speeds, margin = self._max_speeds, 1.0
        else:
            speeds = np.asarray(commanded_speeds_m_s, dtype=float)
            if speeds.shape != (count,):
                raise ValueError(
                    f"commanded_speeds_m_s: one per motor ({count}), got {speeds.shape}"
                )
            margin = self.params.speed_margin
        # Each motor may have moved as far as its commands allowed over the loop just ended;
        # the allowance sums over the loops since its last good sample.
        elapsed = 0.0
        if self._last_check_s is not None and math.isfinite(now_s):
            elapsed = max(0.0, now_s - self._last_check_s)
        if math.isfinite(now_s):
            self._last_check_s = now_s
        extend_reach_kernel(self._reach, speeds, margin, self._max_speeds, elapsed)
        values = self._arrays(readings)
        if values is None:
            return EncoderCheck(None, frozenset({EStopCause.ENCODER_MISSING}), tuple(range(count)))
        positions, stamps, present = values
        # Only readings that pass become the reference for the next jump check (accepted).
        codes, failed = self._classify(
            positions, stamps, present, now_s, self._reach, baseline=True, accept=True
        )
        if failed:
            causes = frozenset(CAUSES[code] for code in codes if code != PASSES)
            return EncoderCheck(None, causes, tuple(i for i, c in enumerate(codes) if c != PASSES))
        return EncoderCheck(positions, frozenset(), ())

    def readable(self, readings: object, now_s: float) -> bool:
        """Every reading present, finite, fresh and within its stroke: what a baseline needs."""
        values = self._arrays(readings)
        if values is None:
            return False
        reach = np.full(len(self._max_speeds), math.inf)
        return self._classify(*values, now_s, reach, baseline=False, accept=False)[1] == 0

    def rebaseline(
        self, readings: EncoderFrame | Sequence[EncoderReading], now_s: float
    ) -> np.ndarray:
        """Take the current readings as every channel's baseline (they must be
        :meth:`readable`): the operator's explicit act, in idle with the motors unpowered.
        Returns the new baseline positions."""
        values = self._arrays(readings)
        assert values is not None and values[2].all()
        positions, stamps, _ = values
        self._last_positions[:] = positions
        self._last_times[:] = stamps
        self._reach[:] = 0.0
        return positions.copy()

    def _classify(
        self,
        positions: np.ndarray,
        stamps: np.ndarray,
        present: np.ndarray,
        now_s: float,
        reach: np.ndarray,
        *,
        baseline: bool,
        accept: bool,
    ) -> tuple[np.ndarray, int]:
        codes = np.empty(len(positions), dtype=np.int64)
        failed = classify_readings_kernel(
            positions,
            stamps,
            present,
            float(now_s),
            reach,
            self._last_positions,
            self._last_times,
            baseline,
            accept,
            self._lower,
            self._upper,
            self._settings,
            codes,
        )
        return codes, failed

    def _arrays(self, readings: object) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The readings' positions, stamps and whether each is a reading of real numbers; None
        when ``readings`` is not one entry per motor."""
        count = len(self._max_speeds)
        if isinstance(readings, EncoderFrame):
            if readings.positions_m.shape != (count,):
                return None
            return readings.positions_m.copy(), readings.timestamps_s.copy(), self._every_channel
        common = type(readings) is list or type(readings) is tuple  # without the ABC check
        if not common and (not isinstance(readings, Sequence) or isinstance(readings, str | bytes)):
            return None
        if len(readings) != count:  # type: ignore[arg-type]
            return None
        positions, stamps = np.zeros(count), np.zeros(count)
        present = np.zeros(count, dtype=np.bool_)
        for index, reading in enumerate(readings):
            values = _values(reading)
            if values is not None:
                positions[index], stamps[index] = values
                present[index] = True
        return positions, stamps, present


def _values(reading: object) -> tuple[float, float] | None:
    """(position, stamp) as floats if ``reading`` is an :class:`EncoderReading` of real
    numbers, else None."""
    if type(reading) is EncoderReading:
        position, stamp = reading.position_m, reading.timestamp_s
        if type(position) is float and type(stamp) is float:  # the common case, without ABCs
            return position, stamp
    if not isinstance(reading, EncoderReading):
        return None
    position, stamp = reading.position_m, reading.timestamp_s
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in (position, stamp)):
        return None
    try:
        return float(position), float(stamp)
    except (OverflowError, ValueError):
        return math.inf, math.inf


@kernel
def extend_reach_kernel(
    reach_m: np.ndarray,
    speeds_m_s: np.ndarray,
    margin: float,
    max_speeds_m_s: np.ndarray,
    elapsed_s: float,
) -> None:
    """Each motor's reach grows by its commanded speed times ``margin``, at most its unloaded
    speed (with the margin), over ``elapsed_s``; NaN wins, as in ``np.minimum``."""
    for i in range(reach_m.shape[0]):
        speed = speeds_m_s[i] * margin
        if not speed <= max_speeds_m_s[i] and not math.isnan(speed):
            speed = max_speeds_m_s[i]
        reach_m[i] += speed * elapsed_s


@kernel
def classify_readings_kernel(
    positions: np.ndarray,
    stamps: np.ndarray,
    present: np.ndarray,
    now_s: float,
    reach_m: np.ndarray,
    last_positions: np.ndarray,
    last_times: np.ndarray,
    baseline: bool,
    accept: bool,
    lower: np.ndarray,
    upper: np.ndarray,
    settings: np.ndarray,
    codes: np.ndarray,
) -> int:
    """Each reading's verdict (:data:`CAUSES`) into ``codes``: missing, non-finite, frozen,
    implausible (from the future, outside its stroke, or, against its baseline when
    ``baseline``, older than it or further from it than ``reach_m`` plus the slip and jump
    allowances). With ``accept``, each reading that passes becomes its motor's baseline (its
    reach starts over). ``settings``: max age, future tolerance, slip + jump allowance.
    Returns how many readings failed."""
    max_age, future, allowance = settings[0], settings[1], settings[2]
    failed = 0
    for i in range(positions.shape[0]):
        position, stamp = positions[i], stamps[i]
        if not present[i]:
            codes[i] = MISSING
        elif not (math.isfinite(position) and math.isfinite(stamp)):
            codes[i] = NON_FINITE
        elif not math.isfinite(now_s) or now_s - stamp > max_age:
            codes[i] = FROZEN
        elif stamp > now_s + future:
            codes[i] = IMPLAUSIBLE  # a sample from the future
        elif not lower[i] <= position <= upper[i]:  # noqa: SIM114 (a reason of its own)
            codes[i] = IMPLAUSIBLE
        elif (
            baseline
            and not math.isnan(last_positions[i])
            and (
                stamp < last_times[i] or abs(position - last_positions[i]) > reach_m[i] + allowance
            )
        ):
            codes[i] = IMPLAUSIBLE
        else:
            codes[i] = PASSES
        if codes[i] != PASSES:
            failed += 1
        elif accept:
            last_positions[i], last_times[i], reach_m[i] = position, stamps[i], 0.0
    return failed
