"""Insertion-mode motion: only the needle slider (q5) moves (paper §III-B mode c, §III-D).

Motors 1-4 keep the targets latched on entering insertion, at zero speed, exactly; the slider
advances the needle along its own axis, so the needle keeps passing through ``x_rcm`` and lambda
falls by the advance over the operative length (eq. 8 along the needle). Each step's target is
the measured slider plus the step, and lambda follows that *target* from where insertion began
(``entry_lambda`` at the latched slider target): a slider that lags its targets does not make
lambda run ahead of the needle loop by loop. A step past the
slider's stroke or past the end of the operative segment is refused; one faster than the slider
motor, or deeper than the depth budget left before the hard limit, is shortened to fit.
"""

from __future__ import annotations

import math

import numpy as np

from safety_core.kinematics import RobotModel
from safety_core.needle_motion import StepOutcome, StepResult, hold_result
from safety_core.rcm_controller import RcmControllerParams

SLIDER = 4
MIN_ADVANCE_M = 50.0e-9
"""A depth budget below one encoder count (0.05 um) is no budget: hold rather than creep."""


def insertion_step(
    model: RobotModel,
    q: np.ndarray,
    latched_motors_m: np.ndarray,
    advance_m: float,
    entry_lambda: float,
    lambda_ratio: float,
    loop_period_s: float,
    params: RcmControllerParams,
    max_advance_m: float = math.inf,
    speed_scale: float = 1.0,
) -> StepResult:
    """Advance the slider by ``advance_m`` (positive = deeper) from measured joints ``q``, by
    at most ``max_advance_m`` deeper (the depth budget left before the hard limit); lambda is
    ``entry_lambda`` less the target's advance beyond the latched slider target over the
    needle's length. The slider moves at most ``speed_scale`` of its speed limit (the online
    Vmax reset's scale)."""
    if not (
        math.isfinite(advance_m)
        and abs(advance_m) <= 1.0
        and math.isfinite(loop_period_s)
        and loop_period_s >= params.min_loop_period_s
        and bool(np.isfinite(q).all())
        and bool(np.isfinite(latched_motors_m).all())
        and math.isfinite(entry_lambda)
        and 0.0 < speed_scale <= 1.0
    ):
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_BAD_INPUT)
    if advance_m == 0.0:
        return hold_result(model, q, lambda_ratio, StepOutcome.NO_MOTION_REQUESTED)
    if advance_m > 0.0 and max_advance_m <= MIN_ADVANCE_M:
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_DEPTH_LIMIT)
    slider = model.description.motors[SLIDER]
    reach = slider.unloaded_speed_m_s * params.motor_speed_fraction * speed_scale * loop_period_s
    if advance_m > 0.0:
        reach = min(reach, max_advance_m)
    fraction = min(1.0, reach / abs(advance_m))
    advance = advance_m * fraction
    slider_now = float(model.transmission.motors_from_joints(q)[SLIDER])
    slider_target = slider_now + advance
    travelled = slider_target - float(latched_motors_m[SLIDER])
    new_lambda = entry_lambda - travelled / model.needle_length_m
    if new_lambda < params.min_lambda:
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_BEYOND_OPERATIVE_SEGMENT)
    if new_lambda > 1.0:
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_TIP_LEAVES_TROCAR)
    joint = model.description.joints[SLIDER]
    if not (joint.lower <= slider_target <= joint.upper):
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_JOINT_LIMIT)
    if not (slider.lower_m <= slider_target <= slider.upper_m):
        return hold_result(model, q, lambda_ratio, StepOutcome.HOLD_MOTOR_LIMIT)
    targets = latched_motors_m.copy()
    targets[SLIDER] = slider_target
    speeds = np.zeros(5)
    speeds[SLIDER] = abs(advance) / loop_period_s
    joints = q.copy()
    joints[SLIDER] = slider_target
    return StepResult(
        outcome=StepOutcome.MOVED if fraction == 1.0 else StepOutcome.MOVED_REDUCED,
        joint_targets=joints,
        motor_targets_m=targets,
        motor_speeds_m_s=speeds,
        lambda_ratio=new_lambda,
        applied_fraction=fraction,
        newton_iterations=0,
        halvings=0,
        target_error_m=0.0,
        rcm_error_end_m=math.nan,
        rcm_error_mid_m=math.nan,
    )
