"""OCT depth monitor: a Kalman filter fusing the slider's advance with OCT depth (SPEC §5, §7).

An OCT reading gives the signed distance from the needle tip to the retinal surface along the
needle: positive above the surface, negative below it (``depth = -distance``). A reading
describes the tip when the volume was scanned, seconds ago, and the slider may have advanced
since. :class:`DepthEstimator` therefore tracks the *surface's position in slider coordinates*,
``s = slider(t_scan) + distance``: any reading, however late, measures ``s`` once it is paired
with where the slider was at its scan time (a history of measured slider positions), and the
distance now is ``s - slider(now)``. A one-state ``filterpy`` Kalman filter fuses the readings:
between volumes ``s`` is a random walk whose variance grows with the slider's travel (the
tissue deforms as the tip presses and drags it, ``deformation_fraction`` of the travel), and
each volume corrects it with the OCT's error (``measurement_sd_m``). Five volumes with the
slider still (the workflow's calibration) average to a fifth of a volume's variance.

Outliers (a failed segmentation puts the tip tens to hundreds of um off) are kept out of the
estimate by a vote, and judged on the safe side:

* a volume within the gate of the filter's prediction (the OCT's 16.5 um error bound plus
  ``gate_sigmas`` of the prediction's own spread) is fused. An honest volume falls outside
  only when the prediction itself is more than ``gate_sigmas`` off, for the OCT's Gaussian
  error well under 0.3 % of volumes; it is then judged like an outlier, on the safe side
  (below: believed at once if deeper, a candidate that moves nothing if shallower);
* one beyond it is a *candidate* for a shift of the surface. It is fused only when
  ``confirm_volumes`` consecutive volumes (three: one and two more) agree with each other
  beyond the gate on the same side, within twice the OCT's error bound plus the slider's
  travel between them (a pressed surface follows the tip by at most its travel), when the
  filter re-anchors on the newest. Independent outliers do not agree three times in a row;
  a surface pressed by the tip, or springing back at puncture, does. A volume that agrees
  with the prediction again ends the candidacy;
* while a *deeper* candidate waits, the depth limits believe it at once (the safe side: in
  vivo the retina may really have moved towards the tip): the predicted distance is the
  deeper of the estimate and the candidate; a *shallower* candidate would loosen the limits
  and changes nothing until confirmed;
* ``inconsistent_volumes`` volumes in a row that each disagree with the estimate and with the
  candidate before them (three: a surface that breathes by more than the OCT's error between
  volumes, or an OCT that fails most of the time) mean the depth cannot be tracked: in
  insertion, an e-stop cause until a volume agrees with the estimate again.

Decisions (the insertion program's "punctured", "target reached") wait for a
:attr:`DepthEstimator.confirmed` estimate: no candidate waiting. A fused volume, a confirmed
shift, a deeper candidate, or a shallower one a pressed surface could explain (no further than
the slider has advanced since the last fused volume, plus the OCT's error) keeps the depth
fresh; any other shallower candidate does not (a breathing retina, an outlier), and a depth fed
only those goes stale.

It serves twice:

* the insertion guard: a fresh estimate within ``insertion_distance_m`` (0.5 mm [paper]) of the
  retina allows the switch to insertion mode;
* in insertion, e-stop causes: no accepted reading for ``max_age_s`` is stale, and a depth beyond
  ``max_depth_m`` is past the hard limit before the RPE. The slider may advance, in insertion
  and in every other mode, only up to the hard limit (:meth:`DepthEstimator.advance_budget_m`;
  :meth:`DepthEstimator.depth_budget_m` with a fresh estimate), judged by the filtered depth and
  by a bound: the depth below the least-deformed surface seen since insertion began. A tip
  pressing a soft tissue stores deformation that puncture releases in one jump (the surface
  springs back around the tip); the bound counts it before it happens, so that a tissue four
  times softer than expected is held at the limit instead of punctured past it.

Before puncture the surface moves with a pressing tip, so the true depth grows by at most the
advance: the prediction errs on the safe side. A volume takes about 2.4 s to scan (128 x 512
A-scans at 27,000 A-scans/s) plus 0.4 s to process [paper]; the default maximum age rides out
one lost volume.
"""

from __future__ import annotations

import math
import numbers
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from safety_core.safety_states import EStopCause
from safety_core.validation import require_int_in_range, require_non_negative, require_positive

DEPTH_ROUNDING_M = 1.0e-9
BOUND_SLACK_M = 2.0e-6
"""Servo overshoot and encoder noise on the measured slider (tens of counts), beyond the
target the depth budget allowed."""


@dataclass(frozen=True, kw_only=True, slots=True)
class OctMonitorParams:
    insertion_distance_m: float = 0.5e-3
    max_age_s: float = 8.0
    """A volume arrives 1.6 s after its mid-scan and, stepping, every ~3 s (0.2 s of motion,
    2.43 s of scan, 0.4 s of processing): 4.7 s old just before the next one arrives, 7.5 s
    with one volume lost. So one lost volume is ridden out, two are stale."""
    max_depth_m: float = 200.0e-6
    """Hard limit below the retinal surface: inside the ~250 um retina, before the RPE."""
    measurement_sd_m: float = 5.5e-6
    """The OCT tip prediction's error (a third of the paper's 16.5 um maximum)."""
    deformation_fraction: float = 0.1
    """How far the surface may move, per metre of slider travel, between two volumes."""
    max_error_m: float = 16.5e-6
    """The OCT tip prediction's largest error [paper]."""
    gate_sigmas: float = 3.0
    """A reading further off the prediction than the OCT's largest error plus this many of the
    prediction's standard deviations is a candidate, not fused."""
    agree_m: float = 33.0e-6
    """Two candidates agree within twice the OCT's error bound (plus the slider's travel)."""
    confirm_volumes: int = 3
    """Consecutive agreeing candidates that confirm a shift of the surface."""
    inconsistent_volumes: int = 3
    """Consecutive volumes disagreeing with the estimate and with each other that mean the
    depth cannot be tracked."""

    def __post_init__(self) -> None:
        require_positive("insertion_distance_m", self.insertion_distance_m)
        require_positive("max_age_s", self.max_age_s)
        require_positive("max_depth_m", self.max_depth_m)
        require_positive("measurement_sd_m", self.measurement_sd_m)
        require_non_negative("deformation_fraction", self.deformation_fraction)
        require_positive("gate_sigmas", self.gate_sigmas)
        require_positive("max_error_m", self.max_error_m)
        require_positive("agree_m", self.agree_m)
        require_int_in_range("confirm_volumes", self.confirm_volumes, 1, 100)
        require_int_in_range("inconsistent_volumes", self.inconsistent_volumes, 1, 100)


@dataclass(frozen=True, slots=True)
class OctReading:
    """Signed tip-to-surface distance (m, positive above the retina) and its time (s)."""

    distance_to_surface_m: float
    timestamp_s: float


def _values(reading: object) -> tuple[float, float] | None:
    """(distance, stamp) of a well-formed, finite reading, else None."""
    if not isinstance(reading, OctReading):
        return None
    values = (reading.distance_to_surface_m, reading.timestamp_s)
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values):
        return None
    try:
        distance, stamp = (float(v) for v in values)
    except (OverflowError, ValueError):
        return None
    if not (math.isfinite(distance) and math.isfinite(stamp)):
        return None
    return distance, stamp


class DepthEstimator:
    """The fused tip-to-surface distance from OCT readings and the slider's advance."""

    __slots__ = (
        "_agreeing",
        "_candidates",
        "_disagreeing",
        "_filter",
        "_fused_slider",
        "_history",
        "_last_seen_stamp",
        "_last_travel_slider",
        "_rest_surface",
        "accepted",
        "accepted_stamp_s",
        "candidates",
        "params",
    )

    def __init__(self, params: OctMonitorParams, history: int = 4096) -> None:
        self.params = params
        self._history: deque[tuple[float, float]] = deque(maxlen=history)
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.F = np.eye(1)
        kf.H = np.eye(1)
        kf.R = np.eye(1) * params.measurement_sd_m**2
        self._filter = kf
        self._last_seen_stamp = -math.inf
        self._last_travel_slider: float | None = None
        self.accepted_stamp_s: float | None = None
        """Scan time of the newest accepted reading (None: no estimate yet)."""
        self.accepted = 0
        """Volumes taken: fused, or candidates for a shift (the program's count of volumes)."""
        self.candidates = 0
        """Volumes that were candidates (beyond the gate) when they came."""
        self._candidates: list[tuple[float, float]] = []
        """Consecutive agreeing volumes beyond the gate, as (surface, slider at scan)."""
        self._disagreeing = 0
        """Consecutive volumes that agreed neither with the estimate nor with a candidate."""
        self._agreeing = 0
        """Volumes behind the estimate since it was last anchored (the anchor counts one)."""
        self._fused_slider: float | None = None
        """Where the slider stood at the scan of the last volume fused into the estimate."""
        self._rest_surface: float | None = None
        """The least-deformed surface estimate since insertion began (None outside it)."""

    # -- inputs ---------------------------------------------------------------------------------

    def record_slider(self, now_s: float, slider_m: float) -> None:
        """Remember where the slider was at ``now_s`` (once per loop with valid encoders). A
        clock that went back means the samples stamped after ``now_s`` were stamped wrong: they
        are dropped, so that the newest sample is always the slider as now measured."""
        while self._history and self._history[-1][0] >= now_s:
            self._history.pop()
        self._history.append((now_s, slider_m))

    def observe(self, reading: object, now_s: float) -> None:
        """Fuse ``reading`` if it is new (a later scan than any seen), well-formed, not from the
        future and placed in the slider's history."""
        values = _values(reading)
        if values is None or not math.isfinite(now_s):
            return
        distance, stamp = values
        if stamp <= self._last_seen_stamp or stamp > now_s:
            return
        slider_then = self._slider_at(stamp)
        if slider_then is None:
            return
        self._last_seen_stamp = stamp
        surface = slider_then + distance
        if self.accepted_stamp_s is None:
            self._anchor(surface, stamp, slider_then)
            return
        self._predict(slider_then)
        kf = self._filter
        innovation = surface - float(kf.x[0, 0])
        gate = self.params.max_error_m + self.params.gate_sigmas * math.sqrt(float(kf.P[0, 0]))
        gate += DEPTH_ROUNDING_M  # an honest pair at the error bound lies exactly on it
        if abs(innovation) <= gate:
            self._candidates.clear()
            self._disagreeing = 0
            kf.update(np.array([[surface]]))
            self._fused_slider = slider_then
            self._agreeing += 1
            self._accept(stamp)
            return
        if self._candidates:
            last_surface, last_slider = self._candidates[-1]
            same_side = (surface > float(kf.x[0, 0])) == (last_surface > float(kf.x[0, 0]))
            reach = self.params.agree_m + abs(slider_then - last_slider)
            if not (same_side and abs(surface - last_surface) <= reach):
                self._candidates.clear()
        if not self._candidates:
            self._disagreeing += 1  # agrees with nothing seen so far
        self._candidates.append((surface, slider_then))
        self.candidates += 1
        if len(self._candidates) >= self.params.confirm_volumes:
            self._candidates.clear()
            self._disagreeing = 0
            self._anchor(surface, stamp, slider_then)  # a shift, confirmed by the vote
            self._agreeing = self.params.confirm_volumes
            return
        # Taken; it keeps the depth fresh if deeper (the limits believe it) or if a pressed
        # surface could have moved that far: no further than the slider has advanced since the
        # last fused volume, plus the OCT's error. A shallower shift beyond that (a breathing
        # retina, an outlier) is evidence of nothing yet, and a depth fed only those goes stale.
        self.accepted += 1
        pressed = self._fused_slider is not None and innovation <= (
            slider_then - self._fused_slider + self.params.agree_m
        )
        if innovation < 0.0 or pressed:
            self.accepted_stamp_s = stamp

    # -- the estimate ---------------------------------------------------------------------------

    def fresh(self, now_s: float) -> bool:
        stamp = self.accepted_stamp_s
        return (
            stamp is not None
            and bool(self._history)
            and math.isfinite(now_s)
            and 0.0 <= now_s - stamp <= self.params.max_age_s
        )

    def predicted_distance_m(self, now_s: float) -> float | None:
        """Distance to the surface now (negative below it), or None without a fresh estimate:
        the estimate's, or a deeper candidate's while it waits for its vote (the safe side)."""
        if not self.fresh(now_s):
            return None
        return self._believed_surface() - self._history[-1][1]

    def _believed_surface(self) -> float:
        surface = float(self._filter.x[0, 0])
        deeper = [s for s, _ in self._candidates if s < surface]
        return min(deeper, default=surface)

    def distance_sd_m(self) -> float:
        """The estimate's standard deviation (inf before the first reading)."""
        if self.accepted_stamp_s is None:
            return math.inf
        slider_now = self._history[-1][1] if self._history else None
        extra = 0.0
        if slider_now is not None and self._last_travel_slider is not None:
            travel = abs(slider_now - self._last_travel_slider)
            extra = (self.params.deformation_fraction * travel) ** 2
        return math.sqrt(float(self._filter.P[0, 0]) + extra)

    def tip_near_retina(self, now_s: float) -> bool:
        """The insertion guard: a confirmed estimate, fused from at least two agreeing volumes
        (one failed segmentation is no ground to insert on), puts the tip within the insertion
        distance of the retina and not already past the hard depth limit."""
        distance = self.predicted_distance_m(now_s)
        return (
            self.confirmed
            and self._agreeing >= 2
            and distance is not None
            and (-self.params.max_depth_m < distance <= self.params.insertion_distance_m)
        )

    def insertion_causes(self, now_s: float) -> frozenset[EStopCause]:
        """E-stop causes of the OCT channel while in insertion mode."""
        distance = self.predicted_distance_m(now_s)
        if distance is None:
            return frozenset({EStopCause.OCT_STALE})
        causes = set() if self.consistent else {EStopCause.OCT_INCONSISTENT}
        bound = self.depth_bound_m(now_s)  # a shallow anchor must not mask the limit
        # Rounding of the slider-coordinate arithmetic must not trip a step the budget allowed
        # to end exactly at the limit (1 nm: a fiftieth of an encoder count); the bound rides on
        # the measured slider, which the servo and the encoder put a few counts past the target
        # the budget allowed.
        if -distance > self.params.max_depth_m + DEPTH_ROUNDING_M or (
            bound is not None and bound > self.params.max_depth_m + BOUND_SLACK_M
        ):
            causes.add(EStopCause.OCT_DEPTH_LIMIT)
        return frozenset(causes)

    def depth_limit_causes(self, now_s: float) -> frozenset[EStopCause]:
        """Outside insertion (RCM motion can advance the needle too): the depth limit on a
        fresh estimate; no OCT, or an old one, is no cause there."""
        distance = self.predicted_distance_m(now_s)
        if distance is not None and -distance > self.params.max_depth_m + DEPTH_ROUNDING_M:
            return frozenset({EStopCause.OCT_DEPTH_LIMIT})
        return frozenset()

    @property
    def confirmed(self) -> bool:
        """No candidate awaits its vote: the estimate is one a decision can rest on."""
        return not self._candidates

    @property
    def consistent(self) -> bool:
        """Fewer than ``inconsistent_volumes`` volumes in a row agreed with nothing."""
        return self._disagreeing < self.params.inconsistent_volumes

    def begin_insertion(self) -> None:
        """Insertion (re)starts: the rest surface becomes the surface as it is now, unless an
        earlier insertion saw it nearer; the bound only ever tightens until the needle leaves
        the eye (the supervisor then starts a new estimator)."""
        if self.accepted_stamp_s is None:
            return
        surface = float(self._filter.x[0, 0])
        rest = self._rest_surface
        self._rest_surface = surface if rest is None else min(rest, surface)

    def depth_bound_m(self, now_s: float) -> float | None:
        """The deepest the tip can be below the surface: its depth below the least-deformed
        surface seen since insertion began. The needle only ever pushes the surface away, so
        what pressing stores (and puncture releases at once) is inside this bound."""
        if self._rest_surface is None or not self.fresh(now_s):
            return None
        return self._history[-1][1] - self._rest_surface

    def depth_budget_m(self, now_s: float) -> float:
        """How much further the slider may advance before the predicted depth, or the depth
        bound, reaches the hard limit (0 without a fresh estimate)."""
        distance = self.predicted_distance_m(now_s)
        if distance is None:
            return 0.0
        depth = -distance
        bound = self.depth_bound_m(now_s)
        if bound is not None:
            depth = max(depth, bound)
        return max(0.0, self.params.max_depth_m - depth)

    def advance_budget_m(self, now_s: float, insertion: bool) -> float:
        """How much further the slider may advance the tip along the needle this loop, in any
        mode. In insertion, :meth:`depth_budget_m` (nothing without a fresh estimate, which is
        an e-stop cause there). Outside it the hard limit bounds motion along the needle as
        well (RCM translation along the needle drives the slider): with a fresh estimate the
        same budget; with one that has gone stale, no closer than ``insertion_distance_m`` to
        the surface it last placed (the eye moves, and nothing sees it now, so the tip may not
        come near the retina on an old word, let alone past the limit); with no estimate at
        all, the OCT has never seen the retina and bounds nothing (approaching it is the
        surgeon's, under the microscope)."""
        if insertion or self.fresh(now_s):
            return self.depth_budget_m(now_s)
        if self.accepted_stamp_s is None or not self._history:
            return math.inf
        distance = self._believed_surface() - self._history[-1][1]
        return max(0.0, distance - self.params.insertion_distance_m)

    # -- internals ------------------------------------------------------------------------------

    def _slider_at(self, stamp_s: float) -> float | None:
        """The slider position at ``stamp_s``: the last recorded at or before it."""
        for time_s, slider in reversed(self._history):
            if time_s <= stamp_s:
                return slider
        return None

    def _predict(self, slider_m: float) -> None:
        """Grow the variance by the deformation the travel since the last reading allows."""
        last = self._last_travel_slider
        travel = 0.0 if last is None else abs(slider_m - last)
        kf = self._filter
        kf.Q = np.eye(1) * (self.params.deformation_fraction * travel) ** 2
        kf.predict()
        self._last_travel_slider = slider_m

    def _anchor(self, surface_m: float, stamp_s: float, slider_m: float) -> None:
        kf = self._filter
        kf.x = np.array([[surface_m]])
        kf.P = kf.R.copy()
        self._last_travel_slider = slider_m
        self._fused_slider = slider_m
        self._agreeing = 1
        self._accept(stamp_s)

    def _accept(self, stamp_s: float) -> None:
        if self._rest_surface is not None and self.confirmed:
            # Only a confirmed estimate may bring the rest surface nearer: a deep outlier would
            # poison the bound for good.
            self._rest_surface = min(self._rest_surface, float(self._filter.x[0, 0]))
        self.accepted_stamp_s = stamp_s
        self.accepted += 1
