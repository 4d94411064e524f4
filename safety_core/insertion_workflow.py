"""The insertion workflow of the paper's depth-tracking experiment (section IV-B, SPEC §7).

In insertion mode the slider is driven by a program, not the joystick: the operator switches to
insertion with the tip about 0.5 mm above the retina, then

1. **calibration**: five OCT volumes with the slider still (the paper reconstructs the needle
   from them [ref. 27]; here they anchor the depth filter, whose estimate is their mean);
2. **approach**: 20 um slider steps, a volume after each; when the predicted tip-to-surface
   distance falls below 20 um the needle is taken to be puncturing the tissue;
3. **advance**: further 20 um steps, a volume after each, until the filtered depth reaches the
   target depth (or the paper's 50 further steps have been made); a step that would pass the
   target is shortened to end on it, so that the depth the program stops at is off the target
   by the estimate's error only, not by up to half a step as well; and "target reached" is
   checked once more on a second volume scanned with the slider still (a gripped tissue may
   release stored deformation after the step, and two volumes average the OCT's error);
4. **done**: the slider holds.

:class:`InsertionWorkflow` is the program: each loop, from what the supervisor reported the loop
before (:class:`~safety_core.supervisor.LoopRecord`: mode, level, the depth filter's distance
and its count of fused volumes) and the measured slider, it returns the master input for the
slider and whether the OCT should scan a volume now. It never bypasses the safety core: the
supervisor still bounds every step by the depth budget before the hard limit, trips the e-stop on
a stale OCT or a depth beyond the limit, and moves only q5. An e-stop or leaving insertion mode
ends the program (``aborted``).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

import numpy as np

from safety_core.input_shaping import AXIS_COUNT
from safety_core.safety_states import Mode, SafetyLevel
from safety_core.validation import (
    ConfigError,
    require_int_in_range,
    require_positive,
)

LOGGER = logging.getLogger(__name__)
STEP_TOLERANCE_M = 0.1e-6
"""A step has arrived within two encoder counts of its goal."""
STEP_SETTLE_S = 0.05
"""Slack on "scanned after the step": the slider's last loop of motion is a few um/s."""


@dataclass(frozen=True, kw_only=True, slots=True)
class InsertionWorkflowParams:
    calibration_volumes: int = 5
    """[paper]"""
    step_m: float = 20.0e-6
    """Slider advance per step [paper]."""
    step_speed_m_s: float = 0.1e-3
    """The slider's speed within a step: 20 um in 0.2 s, so that a step with its volume takes
    about 3 s (the paper: 2.5-3.0 s)."""
    puncture_distance_m: float = 20.0e-6
    """Predicted tip-to-surface distance below which puncture is assumed [paper]."""
    target_depth_m: float = 150.0e-6
    """Where the injection is to be made: inside the ~250 um retina, short of the hard limit."""
    target_tolerance_m: float = 2.0e-6
    """The filtered depth this close to the target is the target (a last step shorter than this
    is below what the depth estimate can resolve)."""
    max_steps_after_puncture: int = 50
    """[paper: "the motor advances an additional 50 steps"]"""
    max_approach_steps: int = 100
    """A tip that has not reached the surface after 2 mm of approach is not where it was
    thought to be: the program stops (done, not punctured)."""
    step_timeout_s: float = 2.0
    """A step that has not arrived after this long (a stalled slider, or a slider held at the
    depth limit) ends the program."""
    volume_scan_s: float = 128 * 512 / 27_000
    """How long the OCT takes to scan a volume (2.43 s): a volume counts as "after the step"
    only if its scan began after the step ended (its reading is stamped mid-scan)."""
    volume_timeout_s: float = 2.9
    """A requested volume not fused after this long (scan 2.43 s and processing 0.4 +- 0.05 s)
    was lost or rejected: the program asks again (an OCT still busy with a late one ignores
    the request)."""

    def __post_init__(self) -> None:
        require_int_in_range("calibration_volumes", self.calibration_volumes, 1, 100)
        require_positive("step_m", self.step_m)
        require_positive("step_speed_m_s", self.step_speed_m_s)
        require_positive("puncture_distance_m", self.puncture_distance_m)
        require_positive("target_depth_m", self.target_depth_m)
        require_positive("target_tolerance_m", self.target_tolerance_m)
        require_int_in_range("max_steps_after_puncture", self.max_steps_after_puncture, 0, 10_000)
        require_int_in_range("max_approach_steps", self.max_approach_steps, 1, 10_000)
        require_positive("step_timeout_s", self.step_timeout_s)
        require_positive("volume_scan_s", self.volume_scan_s)
        require_positive("volume_timeout_s", self.volume_timeout_s)


class Phase(enum.Enum):
    WAITING = "waiting"
    """Not yet in insertion mode."""
    CALIBRATING = "calibrating"
    APPROACHING = "approaching"
    ADVANCING = "advancing"
    DONE = "done"
    ABORTED = "aborted"


@dataclass(frozen=True, slots=True)
class WorkflowOutput:
    master: tuple[float, ...]
    """The master input for this loop (a slider speed along the needle's dominant axis)."""
    request_volume: bool
    """Scan a volume now (asked once per volume the program needs; again after a timeout)."""
    phase: Phase


class InsertionWorkflow:
    """The programmed insertion of one run; ``inward`` is the needle's unit direction (base to
    tip), fixed in insertion mode since only the slider moves."""

    def __init__(
        self, params: InsertionWorkflowParams, inward: np.ndarray, loop_period_s: float
    ) -> None:
        direction = np.asarray(inward, dtype=float)
        norm = float(np.linalg.norm(direction))
        if direction.shape != (3,) or not math.isfinite(norm) or norm < 1e-9:
            raise ConfigError("inward", f"must be a finite non-zero 3-vector, got {inward!r}")
        self.params = params
        self._axis = int(np.argmax(np.abs(direction)))
        self._sign = math.copysign(1.0, direction[self._axis])
        # The supervisor advances by the master's projection on the needle: a master on the
        # dominant axis advances |inward[axis]| of its value.
        self._gain = abs(direction[self._axis]) / norm
        self._dt = loop_period_s
        self.phase = Phase.WAITING
        self._volumes_at_start: int | None = None
        self._accepted_at_request = 0
        self._goal_m: float | None = None
        self._step_started_s = 0.0
        self._still_since_s: float | None = None
        """When the slider last came to rest: the next decision needs a volume scanned after."""
        self._requested_at_s: float | None = None
        self._verifying = False
        """The target was reached on one volume: a second, scanned later, must confirm it."""
        self.why = ""
        """Why the program ended."""
        self.steps = 0
        self.steps_after_puncture = 0
        self.puncture_slider_m: float | None = None
        """The slider's position when puncture was assumed."""

    def step(
        self,
        now_s: float,
        mode: Mode,
        level: SafetyLevel,
        distance_m: float,
        volumes_accepted: int,
        slider_m: float,
        scan_time_s: float = math.nan,
        confirmed: bool = True,
    ) -> WorkflowOutput:
        """The program's output for the loop at ``now_s``, from the last loop's record: the
        depth filter's distance, its count of fused volumes, the newest one's scan (mid-)time
        and whether the estimate is confirmed, and the measured slider."""
        p = self.params
        if self.phase in (Phase.DONE, Phase.ABORTED):
            return self._hold(False)
        if mode is not Mode.INSERTION or level is SafetyLevel.ESTOP:
            if self.phase is not Phase.WAITING:
                self._finish(now_s, f"left insertion ({mode.value}, {level.value})", True)
            return self._hold(False)
        if self.phase is Phase.WAITING:
            self.phase = Phase.CALIBRATING
            self._volumes_at_start = volumes_accepted
            self._still_since_s = now_s
        if self._goal_m is not None:
            return self._move(now_s, slider_m)
        assert self._still_since_s is not None
        if self.phase is Phase.CALIBRATING:
            assert self._volumes_at_start is not None
            if volumes_accepted - self._volumes_at_start < p.calibration_volumes:
                return self._wait_for_volume(now_s, volumes_accepted)
            self.phase = Phase.APPROACHING
        fresh = scan_time_s - 0.5 * p.volume_scan_s >= self._still_since_s - STEP_SETTLE_S
        if not (fresh and confirmed and math.isfinite(distance_m)):
            return self._wait_for_volume(now_s, volumes_accepted)
        return self._decide(now_s, distance_m, slider_m, volumes_accepted)

    # -- internals ------------------------------------------------------------------------------

    def _wait_for_volume(self, now_s: float, volumes_accepted: int) -> WorkflowOutput:
        """Hold, asking for a volume once (again when it has not come in time)."""
        if self._requested_at_s is not None and volumes_accepted > self._accepted_at_request:
            self._requested_at_s = None  # it came; ask for the next only when needed
        timed_out = (
            self._requested_at_s is not None
            and now_s - self._requested_at_s > self.params.volume_timeout_s
        )
        if self._requested_at_s is None or timed_out:
            self._requested_at_s = now_s
            self._accepted_at_request = volumes_accepted
            return self._hold(True)
        return self._hold(False)

    def _decide(
        self, now_s: float, distance_m: float, slider_m: float, volumes_accepted: int
    ) -> WorkflowOutput:
        p = self.params
        if self.phase is Phase.APPROACHING and distance_m < p.puncture_distance_m:
            self.phase = Phase.ADVANCING
            self.puncture_slider_m = slider_m
            LOGGER.info("puncture assumed at t=%.3f s (distance %.1f um)", now_s, distance_m * 1e6)
        step = p.step_m
        if self.phase is Phase.ADVANCING:
            remaining = p.target_depth_m + distance_m
            if remaining <= p.target_tolerance_m:
                if self._verifying:
                    return self._finish(now_s, "target depth reached")
                self._verifying = True
                self._still_since_s = now_s  # the confirming volume is scanned from now on
                self._requested_at_s = None
                return self._wait_for_volume(now_s, volumes_accepted)
            self._verifying = False
            if self.steps_after_puncture >= p.max_steps_after_puncture:
                return self._finish(now_s, "step bound after puncture")
            step = min(step, remaining)
        elif self.steps >= p.max_approach_steps:
            return self._finish(now_s, "no surface within the approach bound")
        self._goal_m = slider_m + step
        self._step_started_s = now_s
        self._requested_at_s = None
        self.steps += 1
        if self.phase is Phase.ADVANCING:
            self.steps_after_puncture += 1
        return self._move(now_s, slider_m)

    def _move(self, now_s: float, slider_m: float) -> WorkflowOutput:
        assert self._goal_m is not None
        remaining = self._goal_m - slider_m
        if remaining <= STEP_TOLERANCE_M:
            self._goal_m = None
            self._still_since_s = now_s
            return self._hold(False)
        if now_s - self._step_started_s > self.params.step_timeout_s:
            why = "the slider did not arrive (stalled, or held at the depth limit)"
            return self._finish(now_s, why, aborted=True)
        speed = min(self.params.step_speed_m_s, remaining / self._dt)
        master = [0.0] * AXIS_COUNT
        master[self._axis] = self._sign * speed / self._gain
        return WorkflowOutput(tuple(master), False, self.phase)

    def _finish(self, now_s: float, why: str, aborted: bool = False) -> WorkflowOutput:
        self.phase = Phase.ABORTED if aborted else Phase.DONE
        self._goal_m = None
        self.why = why
        LOGGER.info("insertion program %s at t=%.3f s: %s", self.phase.value, now_s, why)
        return self._hold(False)

    def _hold(self, request_volume: bool) -> WorkflowOutput:
        return WorkflowOutput((0.0,) * AXIS_COUNT, request_volume, self.phase)
