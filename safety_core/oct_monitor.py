"""OCT depth monitor: freshness and depth limits of the tip-to-retina measurement (SPEC §5, §7).

An OCT reading gives the signed distance from the needle tip to the retinal surface along the
needle: positive above the surface, negative below it (``depth = -distance``). It serves twice:

* the insertion guard: a fresh reading within ``insertion_distance_m`` (0.5 mm [paper]) of the
  retina allows the switch to insertion mode;
* in insertion, e-stop causes: a reading older than ``max_age_s`` (or none) is stale, and a
  depth beyond ``max_depth_m`` is past the hard limit before the RPE.

A volume takes about 2.4 s to scan (128 x 512 A-scans at 27,000 A-scans/s) plus 0.4 s to
process [paper], so readings arrive every few seconds; the default maximum age allows one late
volume.
"""

from __future__ import annotations

import math
import numbers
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


def _fresh(reading: OctReading | None, now_s: float, params: OctMonitorParams) -> bool:
    if reading is None:
        return False
    distance, stamp = reading.distance_to_surface_m, reading.timestamp_s
    return (
        all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in (distance, stamp))
        and math.isfinite(distance)
        and math.isfinite(stamp)
        and 0.0 <= now_s - stamp <= params.max_age_s
    )


def tip_near_retina(reading: OctReading | None, now_s: float, params: OctMonitorParams) -> bool:
    """The insertion guard: a fresh reading within the insertion distance of the retina."""
    return _fresh(reading, now_s, params) and (
        reading.distance_to_surface_m <= params.insertion_distance_m  # type: ignore[union-attr]
    )


def insertion_causes(
    reading: OctReading | None, now_s: float, params: OctMonitorParams
) -> frozenset[EStopCause]:
    """E-stop causes of the OCT channel while in insertion mode."""
    if not _fresh(reading, now_s, params):
        return frozenset({EStopCause.OCT_STALE})
    if -reading.distance_to_surface_m > params.max_depth_m:  # type: ignore[union-attr]
        return frozenset({EStopCause.OCT_DEPTH_LIMIT})
    return frozenset()
