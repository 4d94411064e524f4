"""Unconstrained-mode motion: the needle moves freely outside the eye (paper §III-B, mode a).

The master's translation moves tip and base together; its rotation pivots the needle about its
own tip (what aligning the tip with the trocar calls for). Targets are solved with the same
two-point Newton scheme as RCM mode; a step that would cross a limit is refused, one that asks a
motor for more than its speed is scaled down to that speed, and one that would tilt the needle by
more than the tilt bound in a loop is refused.
"""

from __future__ import annotations

import math

import numpy as np

from safety_core.kinematics import RobotModel
from safety_core.needle_ik import check_move, max_motor_speeds, solve_needle_ik
from safety_core.needle_motion import (
    NeedleMotion,
    StepOutcome,
    StepResult,
    hold_result,
    rotate_about,
)
from safety_core.rcm_controller import RcmControllerParams

# One re-solve after scaling to the motors' speed is enough: the map is nearly linear.
SPEED_SCALING_ATTEMPTS = 2


class FreeMotionController:
    """Unconstrained motion for one robot model; shares the RCM controller's tolerances."""

    __slots__ = ("_max_speeds", "_workspace", "model", "params")

    def __init__(self, model: RobotModel, params: RcmControllerParams | None = None) -> None:
        self.model = model
        self.params = params or RcmControllerParams()
        self._workspace = model.create_workspace()
        self._max_speeds = max_motor_speeds(model, self.params.motor_speed_fraction)

    def step(
        self,
        q: np.ndarray,
        motion: NeedleMotion,
        loop_period_s: float,
        speed_scale: float = 1.0,
    ) -> StepResult:
        """One free step from measured joints ``q``, asking no motor for more than
        ``speed_scale`` of its speed limit (the online Vmax reset's scale); never raises."""
        params = self.params
        valid = (
            isinstance(q, np.ndarray)
            and q.shape == (5,)
            and bool(np.isfinite(q).all())
            and isinstance(motion, NeedleMotion)
            and motion.is_valid
            and math.isfinite(loop_period_s)
            and loop_period_s >= params.min_loop_period_s
            and 0.0 < speed_scale <= 1.0
        )
        if not valid:
            bad_q = q if isinstance(q, np.ndarray) and q.shape == (5,) else np.full(5, math.nan)
            return hold_result(self.model, bad_q, 1.0, StepOutcome.HOLD_BAD_INPUT)
        if motion.is_zero:
            return hold_result(self.model, q, 1.0, StepOutcome.NO_MOTION_REQUESTED)
        if motion.rotation_angle_rad > params.max_step_tilt_rad:
            return hold_result(self.model, q, 1.0, StepOutcome.HOLD_STEP_TOO_LARGE)
        tip, base = self._workspace.needle_points(q)
        motors_now = self.model.transmission.motors_from_joints(q)
        fraction = 1.0
        iterations = 0
        for _ in range(SPEED_SCALING_ATTEMPTS):
            shift = fraction * np.array(motion.tip_translation_m)
            rho = tuple(fraction * r for r in motion.pivot_rotation_rad)
            tip_target = tip + shift
            base_target = rotate_about(base + shift, tip_target, rho)  # type: ignore[arg-type]
            solved = solve_needle_ik(
                self._workspace,
                q,
                np.zeros(5),
                tip_target,
                base_target,
                params.tip_tolerance_m,
                params.max_newton_iterations,
            )
            iterations += solved.iterations
            if not solved.converged:
                return hold_result(
                    self.model,
                    q,
                    1.0,
                    StepOutcome.HOLD_IK_NOT_CONVERGED,
                    iterations=iterations,
                    target_error=solved.error,
                )
            move = check_move(
                self.model, q, solved.dq, motors_now, loop_period_s, self._max_speeds * speed_scale
            )
            if move.limit is not None:
                return hold_result(self.model, q, 1.0, move.limit, iterations=iterations)
            if move.overspeed <= 1.0:
                return StepResult(
                    outcome=StepOutcome.MOVED if fraction == 1.0 else StepOutcome.MOVED_REDUCED,
                    joint_targets=move.joints,
                    motor_targets_m=move.motors_m,
                    motor_speeds_m_s=move.speeds_m_s,
                    lambda_ratio=1.0,
                    applied_fraction=fraction,
                    newton_iterations=iterations,
                    halvings=0 if fraction == 1.0 else 1,
                    target_error_m=solved.error,
                    rcm_error_end_m=math.nan,
                    rcm_error_mid_m=math.nan,
                )
            fraction *= 0.999 / move.overspeed
        return hold_result(self.model, q, 1.0, StepOutcome.HOLD_MOTOR_SPEED, iterations=iterations)
