"""OCT depth monitor: freshness and depth limits of the tip-to-retina measurement (SPEC §5, §7).

An OCT reading gives the signed distance from the needle tip to the retinal surface along the
needle: positive above the surface, negative below it (``depth = -distance``). It serves twice:

* the insertion guard: a fresh reading within ``insertion_distance_m`` (0.5 mm [paper]) of the
  retina allows the switch to insertion mode;
* in insertion, e-stop causes: a reading older than ``max_age_s`` (or none) is stale, and a
  depth beyond ``max_depth_m`` is past the hard limit before the RPE.

A reading describes the tip when the volume was taken, seconds ago, and the slider may have
advanced since. :class:`DepthTracker` therefore *predicts* the depth now: the reading's depth
plus the slider's advance since the reading's timestamp (from a history of slider positions).
Tissue deforms before it is punctured, so the true depth grows by at most the advance: the
prediction errs on the safe side. The insertion step may advance only up to the hard limit.

A volume takes about 2.4 s to scan (128 x 512 A-scans at 27,000 A-scans/s) plus 0.4 s to
process [paper], so readings arrive every few seconds; the default maximum age allows one late
volume.
"""

from __future__ import annotations

import math
import numbers
from collections import deque
from dataclasses import dataclass

from safety_core.safety_states import EStopCause
from safety_core.validation import require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class OctMonitorParams:
    insertion_distance_m: float = 0.5e-3
    max_age_s: float = 6.0
    max_depth_m: float = 200.0e-6
    """Hard limit below the retinal surface: inside the ~250 um retina, before the RPE."""

    def __post_init__(self) -> None:
        require_positive("insertion_distance_m", self.insertion_distance_m)
        require_positive("max_age_s", self.max_age_s)
        require_positive("max_depth_m", self.max_depth_m)


@dataclass(frozen=True, slots=True)
class OctReading:
    """Signed tip-to-surface distance (m, positive above the retina) and its time (s)."""

    distance_to_surface_m: float
    timestamp_s: float


def _fresh(reading: object, now_s: float, params: OctMonitorParams) -> bool:
    if not isinstance(reading, OctReading):
        return False
    values = (reading.distance_to_surface_m, reading.timestamp_s)
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values):
        return False
    try:
        distance, stamp = (float(v) for v in values)
    except (OverflowError, ValueError):
        return False
    return (
        math.isfinite(distance)
        and math.isfinite(stamp)
        and (0.0 <= now_s - stamp <= params.max_age_s)
    )


class DepthTracker:
    """Predicted tip-to-surface distance from the last OCT reading and the slider's advance."""

    __slots__ = ("_history", "params")

    def __init__(self, params: OctMonitorParams, history: int = 2048) -> None:
        self.params = params
        self._history: deque[tuple[float, float]] = deque(maxlen=history)

    def record_slider(self, now_s: float, slider_m: float) -> None:
        """Remember where the slider was at ``now_s`` (once per loop with valid encoders)."""
        if not self._history or now_s > self._history[-1][0]:
            self._history.append((now_s, slider_m))

    def _slider_at(self, stamp_s: float) -> float | None:
        """The slider position at ``stamp_s``: the last recorded at or before it."""
        found = None
        for time_s, slider in reversed(self._history):
            if time_s <= stamp_s:
                found = slider
                break
        return found

    def predicted_distance_m(self, reading: object, now_s: float) -> float | None:
        """Distance to the surface now (negative below it), or None without a fresh reading or
        a slider history reaching back to it."""
        if not _fresh(reading, now_s, self.params) or not self._history:
            return None
        assert isinstance(reading, OctReading)
        then = self._slider_at(float(reading.timestamp_s))
        if then is None:
            return None
        advance = self._history[-1][1] - then
        return float(reading.distance_to_surface_m) - advance

    def tip_near_retina(self, reading: object, now_s: float) -> bool:
        """The insertion guard: the tip within the insertion distance of the retina, and not
        already past the hard depth limit."""
        distance = self.predicted_distance_m(reading, now_s)
        return distance is not None and (
            -self.params.max_depth_m < distance <= self.params.insertion_distance_m
        )

    def insertion_causes(self, reading: object, now_s: float) -> frozenset[EStopCause]:
        """E-stop causes of the OCT channel while in insertion mode."""
        distance = self.predicted_distance_m(reading, now_s)
        if distance is None:
            return frozenset({EStopCause.OCT_STALE})
        if -distance > self.params.max_depth_m:
            return frozenset({EStopCause.OCT_DEPTH_LIMIT})
        return frozenset()

    def depth_budget_m(self, reading: object, now_s: float) -> float:
        """How much further the slider may advance before the predicted depth reaches the hard
        limit (0 without a fresh reading)."""
        distance = self.predicted_distance_m(reading, now_s)
        if distance is None:
            return 0.0
        return max(0.0, distance + self.params.max_depth_m)
