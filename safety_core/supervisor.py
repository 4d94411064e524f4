"""The safety supervisor: one entry point per control loop around the RCM controller.

:meth:`SafetySupervisor.step` takes one loop's inputs (encoder readings with their timestamps,
the master input, an optional OCT reading, the measured loop time and an optional operator
command) and returns a :class:`LoopRecord`: the motor command (targets and speeds) and
everything that decided it (mode, safety level, d_rcm, Vmax, causes, reasons). Each loop:

1. **Monitors** on the measurements: encoder plausibility, motion consistency (Kalman filter),
   the loop watchdog and the loop clock, d_rcm against ``eps`` (when registered) and, in
   insertion (including the loop that enters it), the predicted OCT depth.
   Any cause present trips the latched e-stop *in this loop*; causes are logged on their rising
   edge only.
2. **Command**: checked against the command-validity table with this loop's guard facts; a
   refused command changes nothing and the record says why.
3. **Vmax reset** from d_rcm (lowered in the same loop it crosses ``kappa * eps``), which also
   moves the safety level between normal and speed-limited.
4. **Motion** for the mode, unless in e-stop or idle: shaping (eq. 11-12), then free motion,
   Algorithm 1, or the slider alone. A streak of solver failures trips the e-stop.
5. Last guards: a command that is not finite never leaves (it is replaced by a hold and trips
   the e-stop), and an input the loop cannot even read (a defect upstream) gives a hold and an
   e-stop instead of an exception: :meth:`step` never raises.

In e-stop and idle the command is a hold: the last targets at zero speed (stick-slip motors hold
position unpowered). In insertion, motors 1-4 keep the targets latched on entry, exactly.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from safety_core.command_table import Guard
from safety_core.deviation_monitor import DeviationSafetyParams, update_vmax_scale
from safety_core.encoder_monitor import EncoderMonitor, EncoderMonitorParams, EncoderReading
from safety_core.free_motion import FreeMotionController
from safety_core.input_shaping import (
    AXIS_COUNT,
    ShapingReason,
    SpeedLimits,
    shape_master_input,
)
from safety_core.insertion_motion import insertion_step
from safety_core.kinematics import RobotModel
from safety_core.loop_watchdog import LoopWatchdog, WatchdogParams, finite_real
from safety_core.motion_consistency import MotionConsistencyMonitor, MotionConsistencyParams
from safety_core.needle_motion import NeedleMotion, StepOutcome
from safety_core.oct_monitor import DepthEstimator, OctMonitorParams, OctReading
from safety_core.rcm_controller import RcmController, RcmControllerParams
from safety_core.rcm_geometry import rcm_deviation, rcm_line_error, rcm_point
from safety_core.safety_machine import CommandResult, SafetyStateMachine
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from safety_core.validation import require_in_range, require_int_in_range, require_positive

LOGGER = logging.getLogger(__name__)

SOLVER_FAILURES = frozenset({StepOutcome.HOLD_IK_NOT_CONVERGED, StepOutcome.HOLD_MIDSTEP_DEVIATION})
_ZEROS = np.zeros(AXIS_COUNT)
_ZEROS.setflags(write=False)


@dataclass(frozen=True, kw_only=True, slots=True)
class SupervisorParams:
    """Every setting of the safety core; the defaults are the paper's proposed method."""

    loop_period_s: float = 0.015
    controller: RcmControllerParams = field(default_factory=RcmControllerParams)
    limits: SpeedLimits = field(default_factory=SpeedLimits)
    deviation: DeviationSafetyParams = field(default_factory=DeviationSafetyParams)
    encoders: EncoderMonitorParams = field(default_factory=EncoderMonitorParams)
    motion: MotionConsistencyParams = field(default_factory=MotionConsistencyParams)
    watchdog: WatchdogParams = field(default_factory=WatchdogParams)
    oct: OctMonitorParams = field(default_factory=OctMonitorParams)
    ik_failure_streak: int = 5
    """Consecutive loops in which Algorithm 1 could not find a step that trip the e-stop."""
    out_of_eye_depth_m: float = 50.0e-6
    """A tip at most this far inside the trocar counts as out of the eye."""
    registration_lambda: float = 1.0
    """The needle point ``register`` takes as x_rcm: 1 is the tip, as in surgery (SPEC §2).
    The paper's bench pivots (Figs. 9-10) registered points further up the needle."""

    def __post_init__(self) -> None:
        require_positive("loop_period_s", self.loop_period_s)
        require_int_in_range("ik_failure_streak", self.ik_failure_streak, 1, 10_000)
        require_positive("out_of_eye_depth_m", self.out_of_eye_depth_m)
        require_in_range("registration_lambda", self.registration_lambda, 0.05, 1.0)

    @classmethod
    def reference_configuration(cls) -> SupervisorParams:
        """The paper's reference: no step-size decrease, no Vmax reset, no d_rcm e-stop."""
        return cls(
            controller=RcmControllerParams.reference_method(),
            deviation=DeviationSafetyParams.reference_configuration(),
        )


@dataclass(frozen=True, slots=True)
class LoopInput:
    """One control loop's inputs."""

    time_s: float
    encoders: Sequence[EncoderReading | None] | None
    master: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    loop_time_s: float = 0.015
    """Measured time since the previous loop started (for the watchdog)."""
    oct: OctReading | None = None
    command: Command | None = None


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """What the host sends the servo: each motor moves towards its target at its speed."""

    targets_m: np.ndarray
    speeds_m_s: np.ndarray

    @property
    def moving(self) -> bool:
        return bool(np.any(self.speeds_m_s > 0.0))


@dataclass(frozen=True, slots=True)
class LoopRecord:
    """Everything one loop decided and why; the invariants are stated over these fields."""

    time_s: float
    mode: Mode
    level: SafetyLevel
    x_rcm: tuple[float, float, float] | None
    lambda_ratio: float
    d_rcm_m: float
    """Measured RCM deviation (eq. 13); NaN when not registered or encoders invalid."""
    e_rcm_m: float
    vmax_scale: float
    vmax_translation_m_s: float
    vmax_rotation_rad_s: float
    shaped_speeds: np.ndarray
    """The shaped master input s of eq. 11-12 this loop (zero when not moving)."""
    previous_shaped_speeds: np.ndarray
    shaping_reason: ShapingReason | None
    step_outcome: StepOutcome | None
    step_fraction: float
    """Fraction of the shaped motion the step commanded (1 unless decreased; 0 on hold)."""
    command_result: CommandResult | None
    present_causes: frozenset[EStopCause]
    """E-stop causes detected this loop."""
    active_causes: frozenset[EStopCause]
    """Causes latched since the e-stop tripped (empty outside e-stop)."""
    new_causes: frozenset[EStopCause]
    """Causes on their rising edge this loop (each logged once)."""
    max_innovation_m: float
    command: MotorCommand
    oct_distance_m: float = math.nan
    """The depth filter's tip-to-surface distance now (negative below the surface); NaN
    without a fresh OCT estimate."""
    oct_distance_sd_m: float = math.inf
    oct_readings_accepted: int = 0
    """OCT readings fused so far (the insertion workflow counts its calibration volumes)."""
    oct_scan_time_s: float = math.nan
    """Scan (mid-)time of the newest fused OCT reading."""
    oct_depth_bound_m: float = math.nan
    """The depth bound (the depth below the least-deformed surface since insertion began;
    NaN outside insertion or without a fresh estimate)."""
    oct_confirmed: bool = True
    """No OCT volume awaits confirmation (see :class:`~safety_core.oct_monitor.DepthEstimator`)."""

    @property
    def registered(self) -> bool:
        return self.x_rcm is not None


class _Monitors:
    """What the monitors found this loop (a scratch record, not kept across loops)."""

    __slots__ = ("base", "d_rcm", "e_rcm", "motors", "new", "present", "q", "registered", "tip")

    def __init__(self) -> None:
        self.present: set[EStopCause] = set()
        self.new: set[EStopCause] = set()
        self.motors: np.ndarray | None = None
        self.q: np.ndarray | None = None
        self.tip: np.ndarray | None = None
        self.base: np.ndarray | None = None
        self.d_rcm = math.nan
        self.e_rcm = math.nan
        self.registered = False


class SafetySupervisor:
    """Mode and safety state machine, monitors and controllers for one robot."""

    def __init__(self, model: RobotModel, params: SupervisorParams | None = None) -> None:
        self.model = model
        self.params = params or SupervisorParams()
        p = self.params
        self.machine = SafetyStateMachine()
        self._rcm = RcmController(model, p.controller)
        self._free = FreeMotionController(model, p.controller)
        self._workspace = model.create_workspace()
        self._encoders = EncoderMonitor(model, p.encoders)
        self._consistency = MotionConsistencyMonitor(p.motion)
        self._watchdog = LoopWatchdog(p.watchdog)
        self._depth = DepthEstimator(p.oct)
        self._x_rcm: np.ndarray | None = None
        self._lambda = 1.0
        self._vmax_scale = 1.0
        self._shaped = np.zeros(AXIS_COUNT)
        self._targets: np.ndarray = model.transmission.motors_from_joints(model.home_q)
        self._speeds = np.zeros(5)
        self._command_origin = self._targets.copy()
        """The measured motor positions the last command was computed from."""
        self._latched: np.ndarray | None = None
        self._entry_lambda = 1.0
        """Lambda when insertion began: insertion's lambda follows the slider's target from it."""
        self._active: set[EStopCause] = set()
        self._present_before: frozenset[EStopCause] = frozenset()
        self._ik_streak = 0
        self._last_now: float | None = None

    # -- the loop -------------------------------------------------------------------------------

    def step(self, loop: LoopInput) -> LoopRecord:
        """One control loop. Never raises: an unreadable input is a hold and an e-stop."""
        try:
            return self._step(loop)
        except Exception:  # a control loop must answer; the defect is logged and stops motion
            LOGGER.exception("loop input could not be processed; holding in e-stop")
            return self._failsafe_record(loop)

    def _step(self, loop: LoopInput) -> LoopRecord:
        p = self.params
        now = finite_real(loop.time_s)
        now = math.nan if now is None else now
        seen = self._monitor(loop, now)
        if seen.present:
            self._trip(seen.present)

        mode_before = self.machine.mode
        command_result = self._command(loop, now, seen)
        if self.machine.mode is Mode.INSERTION and mode_before is not Mode.INSERTION:
            # The loop that enters insertion: the slider must not move on a bad depth (loops
            # already in insertion were checked with the other monitors).
            depth_causes = self._depth.insertion_causes(now)
            if depth_causes:
                seen.present |= depth_causes
                self._trip(seen.present)
        seen.new |= seen.present - self._present_before

        # Unregistered, nothing to deviate from; registered with invalid encoders, d_rcm is NaN
        # and counts as large.
        deviation_for_vmax = seen.d_rcm if seen.registered and self._x_rcm is not None else 0.0
        if self._x_rcm is None:
            seen.d_rcm = seen.e_rcm = math.nan
        self._vmax_scale = update_vmax_scale(
            self._vmax_scale, deviation_for_vmax, p.loop_period_s, p.deviation
        )
        self.machine.set_speed_limited(self._vmax_scale < 1.0)

        previous_shaped = self._shaped
        shaping_reason, outcome, fraction = self._motion(loop, now, seen, previous_shaped)

        if not (
            np.isfinite(self._targets).all()
            and np.isfinite(self._speeds).all()
            and (self._speeds >= 0.0).all()
        ):
            LOGGER.error("non-finite motor command replaced by a hold at t=%.3f s", now)
            self._targets = self._fallback_targets(seen.motors)
            self._speeds = np.zeros(5)
            seen.present.add(EStopCause.COMMAND_NON_FINITE)
            seen.new.add(EStopCause.COMMAND_NON_FINITE)
            self._trip(seen.present)

        for cause in sorted(seen.new):
            LOGGER.warning("e-stop cause %s at t=%.3f s", cause.value, now)
        self._present_before = frozenset(seen.present)
        if seen.motors is not None:
            self._command_origin = seen.motors
        return self._record(
            now, seen, previous_shaped, shaping_reason, outcome, fraction, command_result
        )

    # -- phases ---------------------------------------------------------------------------------

    def _monitor(self, loop: LoopInput, now: float) -> _Monitors:
        p = self.params
        seen = _Monitors()
        loop_time = finite_real(loop.loop_time_s)
        if math.isnan(now) or not self._clock_consistent(now, loop_time):
            seen.present.add(EStopCause.CLOCK_INVALID)
        if not math.isnan(now):
            self._last_now = now

        encoders = self._encoders.check(loop.encoders, now, self._speeds)
        seen.present |= encoders.causes
        seen.motors = encoders.positions_m
        if seen.motors is not None:
            seen.q = self.model.transmission.joints_from_motors(seen.motors)
            seen.tip, seen.base = self._workspace.needle_points(seen.q)
            elapsed = loop_time if loop_time is not None and loop_time > 0.0 else p.loop_period_s
            reach = self._speeds * elapsed
            expected = np.clip(self._targets - self._command_origin, -reach, reach)
            if self._consistency.update(seen.motors, expected, elapsed).tripped:
                seen.present.add(EStopCause.MOTION_INCONSISTENT)
            if not math.isnan(now):
                self._depth.record_slider(now, float(seen.motors[4]))
        self._depth.observe(loop.oct, now)
        if self._watchdog.check(loop.loop_time_s):
            seen.present.add(EStopCause.LOOP_OVERRUN)

        seen.registered = self._x_rcm is not None
        if seen.registered and seen.tip is not None:
            seen.d_rcm = rcm_deviation(self._x_rcm, self._lambda, seen.tip, seen.base)
            seen.e_rcm = rcm_line_error(self._x_rcm, seen.tip, seen.base)
            if p.deviation.deviation_estop and seen.d_rcm >= p.deviation.tolerance_m:
                seen.present.add(EStopCause.RCM_DEVIATION)
        if self.machine.mode is Mode.INSERTION:
            seen.present |= self._depth.insertion_causes(now)
        return seen

    def _clock_consistent(self, now: float, loop_time: float | None) -> bool:
        """The loop clock must advance, and by about the measured loop time."""
        if self._last_now is None:
            return True
        elapsed = now - self._last_now
        if elapsed <= 0.0:
            return False
        tolerance = 0.5 * self.params.loop_period_s
        return loop_time is None or abs(elapsed - loop_time) <= tolerance

    def _command(self, loop: LoopInput, now: float, seen: _Monitors) -> CommandResult | None:
        command = _as_command(loop.command)
        if loop.command is not None and command is None:
            valid = ", ".join(c.value for c in Command)
            return CommandResult(None, False, f"unknown command {loop.command!r} (valid: {valid})")
        if command is None:
            return None
        result = self._apply_command(command, loop, now, seen)
        if result.accepted and command is Command.ESTOP:
            if EStopCause.OPERATOR not in self._active:
                seen.new.add(EStopCause.OPERATOR)
            self._active.add(EStopCause.OPERATOR)
        if result.accepted and command is Command.REGISTER:
            # x_rcm is the measured tip: no deviation by definition.
            seen.registered, seen.d_rcm, seen.e_rcm = True, 0.0, 0.0
        return result

    def _motion(
        self, loop: LoopInput, now: float, seen: _Monitors, previous_shaped: np.ndarray
    ) -> tuple[ShapingReason | None, StepOutcome | None, float]:
        p = self.params
        mode, level = self.machine.mode, self.machine.level
        if level is SafetyLevel.ESTOP or mode is Mode.IDLE or seen.q is None:
            self._shaped = _ZEROS
            self._speeds = np.zeros(5)
            return None, None, 0.0
        shaped = shape_master_input(
            loop.master, previous_shaped, p.limits, p.loop_period_s, self._vmax_scale
        )
        self._shaped = shaped.speeds
        budget = self._depth.depth_budget_m(now) if mode is Mode.INSERTION else 0.0
        outcome, fraction = self._move(mode, seen.q, seen.tip, seen.base, shaped.speeds, budget)
        if outcome in SOLVER_FAILURES:
            self._ik_streak += 1
            if self._ik_streak >= p.ik_failure_streak:
                seen.present.add(EStopCause.IK_FAILURE_STREAK)
                seen.new.add(EStopCause.IK_FAILURE_STREAK)
                self._trip(seen.present)
                self._speeds = np.zeros(5)
        else:
            self._ik_streak = 0
        return shaped.reason, outcome, fraction

    def _record(
        self,
        now: float,
        seen: _Monitors,
        previous_shaped: np.ndarray,
        shaping_reason: ShapingReason | None,
        outcome: StepOutcome | None,
        fraction: float,
        command_result: CommandResult | None,
    ) -> LoopRecord:
        limits = self.params.limits
        x = self._x_rcm
        level = self.machine.level
        distance = self._depth.predicted_distance_m(now)
        bound = self._depth.depth_bound_m(now)
        return LoopRecord(
            time_s=now,
            mode=self.machine.mode,
            level=level,
            x_rcm=None if x is None else (float(x[0]), float(x[1]), float(x[2])),
            lambda_ratio=self._lambda,
            d_rcm_m=seen.d_rcm,
            e_rcm_m=seen.e_rcm,
            vmax_scale=self._vmax_scale,
            vmax_translation_m_s=limits.vmax_translation_m_s * self._vmax_scale,
            vmax_rotation_rad_s=limits.vmax_rotation_rad_s * self._vmax_scale,
            shaped_speeds=self._shaped,
            previous_shaped_speeds=previous_shaped,
            shaping_reason=shaping_reason,
            step_outcome=outcome,
            step_fraction=fraction,
            command_result=command_result,
            present_causes=frozenset(seen.present),
            active_causes=frozenset(self._active) if level is SafetyLevel.ESTOP else frozenset(),
            new_causes=frozenset(seen.new),
            max_innovation_m=self._consistency.worst_innovation_m,
            command=MotorCommand(self._targets.copy(), self._speeds.copy()),
            oct_distance_m=math.nan if distance is None else distance,
            oct_distance_sd_m=self._depth.distance_sd_m(),
            oct_readings_accepted=self._depth.accepted,
            oct_scan_time_s=(
                math.nan if self._depth.accepted_stamp_s is None else self._depth.accepted_stamp_s
            ),
            oct_confirmed=self._depth.confirmed,
            oct_depth_bound_m=math.nan if bound is None else bound,
        )

    def _failsafe_record(self, loop: object) -> LoopRecord:
        self._speeds = np.zeros(5)
        self._shaped = _ZEROS
        if not np.isfinite(self._targets).all():
            self._targets = self._fallback_targets(None)
        new = (
            set() if EStopCause.INPUT_UNREADABLE in self._active else {EStopCause.INPUT_UNREADABLE}
        )
        self._trip({EStopCause.INPUT_UNREADABLE})
        self._present_before = frozenset({EStopCause.INPUT_UNREADABLE})
        seen = _Monitors()
        seen.present = {EStopCause.INPUT_UNREADABLE}
        seen.new = new
        now = finite_real(getattr(loop, "time_s", None))
        return self._record(math.nan if now is None else now, seen, _ZEROS, None, None, 0.0, None)

    # -- internals ------------------------------------------------------------------------------

    def _trip(self, causes: set[EStopCause]) -> None:
        self._active |= causes
        self.machine.trip()

    def _fallback_targets(self, motors: np.ndarray | None) -> np.ndarray:
        if motors is not None:
            return motors.copy()
        return self.model.transmission.motors_from_joints(self.model.home_q)

    def _apply_command(
        self, command: Command, loop: LoopInput, now: float, seen: _Monitors
    ) -> CommandResult:
        p = self.params
        depth_inside = (1.0 - self._lambda) * self.model.needle_length_m
        facts = {
            Guard.ENCODERS_VALID: seen.motors is not None,
            Guard.TIP_NEAR_RETINA: self._depth.tip_near_retina(now),
            Guard.NEEDLE_OUT_OF_EYE: (
                self._x_rcm is not None and depth_inside <= p.out_of_eye_depth_m
            ),
            # A reset also waits for the commanded and measured motion to agree again.
            Guard.CAUSES_CLEARED: not (seen.present - {EStopCause.OPERATOR})
            and self._consistency.worst_innovation_m <= p.motion.innovation_limit_m,
        }
        result = self.machine.apply(command, facts)
        if not result.accepted:
            LOGGER.info("command refused: %s", result.reason)
            return result
        motors, tip = seen.motors, seen.tip
        if command is Command.ENABLE and motors is not None:
            self._targets = motors.copy()
        elif command is Command.REGISTER and tip is not None:
            lam = p.registration_lambda
            self._x_rcm = np.array(rcm_point(lam, tip, seen.base))
            self._lambda = lam
        elif command in (Command.TO_UNCONSTRAINED, Command.DISABLE):
            self._x_rcm = None
            self._lambda = 1.0
            self._latched = None
            self._depth.end_insertions()
        elif command is Command.TO_INSERTION:
            self._latched = self._targets.copy()
            self._entry_lambda = self._lambda
            self._depth.begin_insertion()
        elif command is Command.TO_RCM:
            self._latched = None
        elif command is Command.RESET:
            self._active.clear()
            self._ik_streak = 0
            self._watchdog.reset()
            if motors is not None:
                self._consistency.reset(motors)
        return result

    def _move(
        self,
        mode: Mode,
        q: np.ndarray,
        tip: np.ndarray,
        base: np.ndarray,
        speeds: np.ndarray,
        depth_budget_m: float,
    ) -> tuple[StepOutcome, float]:
        dt = self.params.loop_period_s
        motion = NeedleMotion.from_speeds(speeds, dt)
        if mode is Mode.UNCONSTRAINED:
            result = self._free.step(q, motion, dt)
        elif mode is Mode.RCM:
            result = self._rcm.step(q, motion, self._x_rcm, self._lambda, dt)
        else:
            inward = (tip - base) / self.model.needle_length_m
            advance = float(np.dot(speeds[:3], inward)) * dt
            result = insertion_step(
                self.model,
                q,
                self._latched,
                advance,
                self._entry_lambda,
                self._lambda,
                dt,
                self.params.controller,
                max_advance_m=depth_budget_m,
            )
        if result.moved:
            self._targets = result.motor_targets_m
            self._speeds = result.motor_speeds_m_s
            if mode is not Mode.UNCONSTRAINED:
                self._lambda = result.lambda_ratio
        else:
            self._speeds = np.zeros(5)
        return result.outcome, result.applied_fraction


def _as_command(raw: object) -> Command | None:
    if raw is None or isinstance(raw, Command):
        return raw
    try:
        return Command(raw)
    except (ValueError, TypeError):
        return None
