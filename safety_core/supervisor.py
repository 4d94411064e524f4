"""The safety supervisor: one entry point per control loop around the RCM controller.

:meth:`SafetySupervisor.step` takes one loop's inputs (encoder readings with their timestamps,
the master input, an optional OCT reading, the measured loop time and an optional operator
command) and returns a :class:`LoopRecord`: the motor command (targets and speeds) and
everything that decided it (mode, safety level, d_rcm, Vmax, causes, reasons). Each loop:

1. **Monitors** on the measurements: encoder plausibility, motion consistency (Kalman filter),
   the loop watchdog, d_rcm against ``eps`` (when registered) and, in insertion, the OCT depth.
   Any cause present trips the latched e-stop *in this loop*; causes are logged on their rising
   edge only.
2. **Command**: checked against the command-validity table with this loop's guard facts; a
   refused command changes nothing and the record says why.
3. **Vmax reset** from d_rcm (lowered in the same loop it crosses ``kappa * eps``), which also
   moves the safety level between normal and speed-limited.
4. **Motion** for the mode, unless in e-stop or idle: shaping (eq. 11-12), then free motion,
   Algorithm 1, or the slider alone. A streak of solver failures trips the e-stop.
5. A last guard: a command that is not finite never leaves; it is replaced by a hold and trips
   the e-stop.

In e-stop and idle the command is a hold: the last targets at zero speed (stick-slip motors hold
position unpowered). In insertion, motors 1-4 keep the targets latched on entry, exactly.
"""

from __future__ import annotations

import logging
import math
import numbers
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
from safety_core.loop_watchdog import LoopWatchdog, WatchdogParams
from safety_core.motion_consistency import MotionConsistencyMonitor, MotionConsistencyParams
from safety_core.needle_motion import NeedleMotion, StepOutcome
from safety_core.oct_monitor import OctMonitorParams, OctReading, insertion_causes, tip_near_retina
from safety_core.rcm_controller import RcmController, RcmControllerParams
from safety_core.rcm_geometry import rcm_deviation, rcm_line_error
from safety_core.safety_machine import CommandResult, SafetyStateMachine
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from safety_core.validation import require_int_in_range, require_positive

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

    def __post_init__(self) -> None:
        require_positive("loop_period_s", self.loop_period_s)
        require_int_in_range("ik_failure_streak", self.ik_failure_streak, 1, 10_000)
        require_positive("out_of_eye_depth_m", self.out_of_eye_depth_m)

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

    @property
    def registered(self) -> bool:
        return self.x_rcm is not None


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
        self._x_rcm: np.ndarray | None = None
        self._lambda = 1.0
        self._vmax_scale = 1.0
        self._shaped = np.zeros(AXIS_COUNT)
        self._targets: np.ndarray = model.transmission.motors_from_joints(model.home_q)
        self._speeds = np.zeros(5)
        self._command_origin = self._targets.copy()
        """The measured motor positions the last command was computed from."""
        self._latched: np.ndarray | None = None
        self._active: set[EStopCause] = set()
        self._present_before: frozenset[EStopCause] = frozenset()
        self._ik_streak = 0

    # -- the loop -------------------------------------------------------------------------------

    def step(self, loop: LoopInput) -> LoopRecord:
        p = self.params
        now = float(loop.time_s) if _is_finite_real(loop.time_s) else math.nan
        present: set[EStopCause] = set()
        if math.isnan(now):
            present.add(EStopCause.CLOCK_INVALID)

        encoders = self._encoders.check(loop.encoders, now)
        present |= encoders.causes
        motors = encoders.positions_m
        q = tip = base = None
        max_innovation = 0.0
        if motors is not None:
            q = self.model.transmission.joints_from_motors(motors)
            tip, base = self._workspace.needle_points(q)
            elapsed = (
                loop.loop_time_s
                if _is_finite_real(loop.loop_time_s) and loop.loop_time_s > 0.0
                else p.loop_period_s
            )
            reach = self._speeds * float(elapsed)
            expected = np.clip(self._targets - self._command_origin, -reach, reach)
            consistency = self._consistency.update(motors, expected, float(elapsed))
            max_innovation = float(np.max(np.abs(consistency.innovation_m)))
            if consistency.tripped:
                present.add(EStopCause.MOTION_INCONSISTENT)
        if self._watchdog.check(loop.loop_time_s):
            present.add(EStopCause.LOOP_OVERRUN)

        d_rcm = e_rcm = math.nan
        registered = self._x_rcm is not None
        if registered and tip is not None:
            d_rcm = rcm_deviation(self._x_rcm, self._lambda, tip, base)
            e_rcm = rcm_line_error(self._x_rcm, tip, base)
            if p.deviation.deviation_estop and d_rcm >= p.deviation.tolerance_m:
                present.add(EStopCause.RCM_DEVIATION)
        if self.machine.mode is Mode.INSERTION:
            present |= insertion_causes(loop.oct, now, p.oct)

        new = set(present - self._present_before)
        if present:
            self._trip(present)

        command_result = None
        command = _as_command(loop.command)
        if loop.command is not None and command is None:
            valid = ", ".join(c.value for c in Command)
            command_result = CommandResult(
                None, False, f"unknown command {loop.command!r} (valid: {valid})"
            )
        elif command is not None:
            command_result = self._apply_command(command, loop, now, present, motors, tip)
            if command_result.accepted and command is Command.ESTOP:
                if EStopCause.OPERATOR not in self._active:
                    new.add(EStopCause.OPERATOR)
                self._active.add(EStopCause.OPERATOR)
            if command_result.accepted and command is Command.REGISTER:
                # x_rcm is the measured tip: no deviation by definition.
                registered, d_rcm, e_rcm = True, 0.0, 0.0
        for cause in sorted(new):
            LOGGER.warning("e-stop cause %s at t=%.3f s", cause.value, now)

        # Unregistered, nothing to deviate from; registered with invalid encoders, d_rcm is NaN
        # and counts as large.
        deviation_for_vmax = d_rcm if registered and self._x_rcm is not None else 0.0
        if self._x_rcm is None:
            d_rcm = e_rcm = math.nan
        self._vmax_scale = update_vmax_scale(
            self._vmax_scale, deviation_for_vmax, p.loop_period_s, p.deviation
        )
        self.machine.set_speed_limited(self._vmax_scale < 1.0)

        previous_shaped = self._shaped
        shaping_reason = None
        outcome = None
        fraction = 0.0
        mode, level = self.machine.mode, self.machine.level
        if level is SafetyLevel.ESTOP or mode is Mode.IDLE or q is None:
            self._shaped = _ZEROS
            self._speeds = np.zeros(5)
        else:
            shaped = shape_master_input(
                loop.master, previous_shaped, p.limits, p.loop_period_s, self._vmax_scale
            )
            self._shaped = shaped.speeds
            shaping_reason = shaped.reason
            outcome, fraction = self._move(mode, q, tip, base, shaped.speeds)
            if outcome in SOLVER_FAILURES:
                self._ik_streak += 1
                if self._ik_streak >= p.ik_failure_streak:
                    present.add(EStopCause.IK_FAILURE_STREAK)
                    new.add(EStopCause.IK_FAILURE_STREAK)
                    LOGGER.warning(
                        "e-stop cause %s at t=%.3f s", EStopCause.IK_FAILURE_STREAK.value, now
                    )
                    self._trip(present)
                    self._speeds = np.zeros(5)
            else:
                self._ik_streak = 0

        if not (
            np.isfinite(self._targets).all()
            and np.isfinite(self._speeds).all()
            and (self._speeds >= 0.0).all()
        ):
            LOGGER.error("non-finite motor command replaced by a hold at t=%.3f s", now)
            self._targets = self._fallback_targets(motors)
            self._speeds = np.zeros(5)
            present.add(EStopCause.COMMAND_NON_FINITE)
            new.add(EStopCause.COMMAND_NON_FINITE)
            self._trip(present)

        self._present_before = frozenset(present)
        if motors is not None:
            self._command_origin = motors
        limits = p.limits
        x_rcm = (
            None
            if self._x_rcm is None
            else (float(self._x_rcm[0]), float(self._x_rcm[1]), float(self._x_rcm[2]))
        )
        level = self.machine.level
        return LoopRecord(
            time_s=now,
            mode=self.machine.mode,
            level=level,
            x_rcm=x_rcm,
            lambda_ratio=self._lambda,
            d_rcm_m=d_rcm,
            e_rcm_m=e_rcm,
            vmax_scale=self._vmax_scale,
            vmax_translation_m_s=limits.vmax_translation_m_s * self._vmax_scale,
            vmax_rotation_rad_s=limits.vmax_rotation_rad_s * self._vmax_scale,
            shaped_speeds=self._shaped,
            previous_shaped_speeds=previous_shaped,
            shaping_reason=shaping_reason,
            step_outcome=outcome,
            step_fraction=fraction,
            command_result=command_result,
            present_causes=frozenset(present),
            active_causes=frozenset(self._active) if level is SafetyLevel.ESTOP else frozenset(),
            new_causes=frozenset(new),
            max_innovation_m=max_innovation,
            command=MotorCommand(self._targets.copy(), self._speeds.copy()),
        )

    # -- internals ------------------------------------------------------------------------------

    def _trip(self, causes: set[EStopCause]) -> None:
        self._active |= causes
        self.machine.trip()

    def _fallback_targets(self, motors: np.ndarray | None) -> np.ndarray:
        if motors is not None:
            return motors.copy()
        return self.model.transmission.motors_from_joints(self.model.home_q)

    def _apply_command(
        self,
        command: Command,
        loop: LoopInput,
        now: float,
        present: set[EStopCause],
        motors: np.ndarray | None,
        tip: np.ndarray | None,
    ) -> CommandResult:
        depth_inside = (1.0 - self._lambda) * self.model.needle_length_m
        facts = {
            Guard.ENCODERS_VALID: motors is not None,
            Guard.TIP_NEAR_RETINA: tip_near_retina(loop.oct, now, self.params.oct),
            Guard.NEEDLE_OUT_OF_EYE: (
                self._x_rcm is not None and depth_inside <= self.params.out_of_eye_depth_m
            ),
            Guard.CAUSES_CLEARED: not (present - {EStopCause.OPERATOR}),
        }
        result = self.machine.apply(command, facts)
        if not result.accepted:
            LOGGER.info("command refused: %s", result.reason)
            return result
        if command is Command.ENABLE and motors is not None:
            self._targets = motors.copy()
        elif command is Command.REGISTER and tip is not None:
            self._x_rcm = tip.copy()
            self._lambda = 1.0
        elif command is Command.TO_UNCONSTRAINED:
            self._x_rcm = None
            self._lambda = 1.0
        elif command is Command.TO_INSERTION:
            self._latched = self._targets.copy()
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
        self, mode: Mode, q: np.ndarray, tip: np.ndarray, base: np.ndarray, speeds: np.ndarray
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
                self.model, q, self._latched, advance, self._lambda, dt, self.params.controller
            )
        if result.moved:
            self._targets = result.motor_targets_m
            self._speeds = result.motor_speeds_m_s
            if mode is not Mode.UNCONSTRAINED:
                self._lambda = result.lambda_ratio
        else:
            self._speeds = np.zeros(5)
        return result.outcome, result.applied_fraction


def _is_finite_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _as_command(raw: object) -> Command | None:
    if raw is None or isinstance(raw, Command):
        return raw
    try:
        return Command(raw)
    except ValueError:
        return None
