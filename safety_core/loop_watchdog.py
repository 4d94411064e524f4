"""Control-loop watchdog: overrun detection against the fixed 15 ms loop (SPEC §5, §6).

The paper measured every loop below 14 ms and fixed the period at 15 ms (Fig. 8). Each loop's
commands assume the motors have one period to reach their targets, so a late loop means motion
planned for 15 ms ran for longer. The watchdog judges the measured period between loop starts,
which jitters around 15 ms on a healthy system (about half of all periods are a little over):

* one period longer than ``overrun_factor`` x the nominal (default 2, i.e. 30 ms: a whole loop
  missed) trips at once;
* ``late_streak`` consecutive periods longer than ``late_factor`` x the nominal (default 3 over
  18 ms) trip too: a loop that is persistently late has lost its real-time guarantee even if no
  single period is far off, while jitter of a few tenths of a millisecond never trips.

A period that is not a finite positive number trips as well: the clock itself is broken.

The period judged is the larger of the one the host reports and the one the loop's own clock
measured between loop starts: a host that under-reports its period (22 ms reported as 15 ms)
is late all the same.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from safety_core.validation import require_int_in_range, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class WatchdogParams:
    period_s: float = 0.015
    overrun_factor: float = 2.0
    late_factor: float = 1.2
    late_streak: int = 3

    def __post_init__(self) -> None:
        require_positive("period_s", self.period_s)
        require_positive("overrun_factor", self.overrun_factor)
        require_positive("late_factor", self.late_factor)
        require_int_in_range("late_streak", self.late_streak, 1, 1000)


def finite_real(value: object) -> float | None:
    """``value`` as a finite float if it is a real number (bool excluded), else None."""
    if type(value) is float:  # the common case, without the ABC check
        return value if math.isfinite(value) else None  # type: ignore[return-value]
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        number = float(value)
    except (OverflowError, ValueError):
        return None
    return number if math.isfinite(number) else None


class LoopWatchdog:
    """Counts late loops; :meth:`check` says whether this loop's period trips the e-stop."""

    __slots__ = ("_late", "_on_time", "params")

    def __init__(self, params: WatchdogParams | None = None) -> None:
        self.params = params or WatchdogParams()
        self._late = 0
        self._on_time = 0

    @property
    def late_loops(self) -> int:
        return self._late

    @property
    def on_time_loops(self) -> int:
        """Consecutive periods on time (within the late threshold), the last one included."""
        return self._on_time

    def check(self, loop_time_s: object, clock_period_s: float | None = None) -> bool:
        """Whether this loop's period trips: the reported ``loop_time_s`` or, if longer, the
        ``clock_period_s`` the loop's own clock measured."""
        params = self.params
        period = finite_real(loop_time_s)
        if period is None or period <= 0.0:
            self._on_time = 0
            return True
        if clock_period_s is not None and math.isfinite(clock_period_s):
            period = max(period, clock_period_s)
        late = period > params.period_s * params.late_factor
        self._on_time = 0 if late else self._on_time + 1
        if period > params.period_s * params.overrun_factor:
            self._late += 1
            return True
        self._late = self._late + 1 if late else 0
        return self._late >= params.late_streak

    def reset(self) -> None:
        self._late = 0
