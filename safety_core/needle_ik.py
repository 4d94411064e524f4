"""Newton solve of the two-point needle scheme: J dq = x_targ - x (paper eq. 6).

``J = [J_tip; J_base]`` is the stacked 6x5 translational Jacobian. Iterations stop when the
stacked error is within the tolerance (eps1) or after a bounded number of updates; a system that
cannot be solved (non-finite, singular) ends the iterations as not converged, never raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.kinematics import KinematicsWorkspace, RobotModel
from safety_core.needle_motion import StepOutcome


@dataclass(frozen=True, slots=True)
class IkSolution:
    dq: np.ndarray
    """Joint change; zeros when not converged."""
    tip: np.ndarray
    base: np.ndarray
    """Needle points at ``q + dq`` (at the last iterate when not converged)."""
    iterations: int
    error: float
    converged: bool


def solve_needle_ik(
    workspace: KinematicsWorkspace,
    q: np.ndarray,
    dq: np.ndarray,
    tip_target: np.ndarray,
    base_target: np.ndarray,
    tolerance_m: float,
    max_iterations: int,
) -> IkSolution:
    """Newton iterations from ``q + dq`` towards the tip and base targets."""
    residual = np.empty(6)
    dq = dq.copy()
    error = math.inf
    tip = base = tip_target
    for updates in range(max_iterations + 1):
        tip, base, jac = workspace.needle_points_and_jacobian(q + dq)
        np.subtract(tip_target, tip, out=residual[:3])
        np.subtract(base_target, base, out=residual[3:])
        error = math.sqrt(float(residual @ residual))
        if error <= tolerance_m:
            return IkSolution(dq, tip, base, updates, error, True)
        if updates == max_iterations or not math.isfinite(error):
            break
        jt = jac.T
        # J has full column rank over the workspace (tests/test_kinematics.py), so the
        # normal equations give J's pseudo-inverse solution at a fraction of an SVD's cost.
        try:
            dq += np.linalg.solve(jt @ jac, jt @ residual)
        except np.linalg.LinAlgError:
            break
    return IkSolution(np.zeros(5), tip, base, max_iterations, error, False)


@dataclass(frozen=True, slots=True)
class CheckedMove:
    """A solved joint change checked against joint limits, strokes and motor speeds."""

    limit: StepOutcome | None
    """HOLD_JOINT_LIMIT or HOLD_MOTOR_LIMIT when a limit refuses the move, else None."""
    joints: np.ndarray
    motors_m: np.ndarray
    speeds_m_s: np.ndarray
    overspeed: float
    """Largest ratio of a commanded motor speed to that motor's speed limit."""


def check_move(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray,
    motors_now_m: np.ndarray,
    loop_period_s: float,
    max_motor_speeds_m_s: np.ndarray,
) -> CheckedMove:
    """Limits and speeds of moving from ``q`` to ``q + dq`` within one loop."""
    q_new = q + dq
    motors_new = model.transmission.motors_from_joints(q_new)
    speeds = np.abs(motors_new - motors_now_m) / loop_period_s
    limit = None
    if not model.joints_within_limits(q_new):
        limit = StepOutcome.HOLD_JOINT_LIMIT
    elif not model.motors_within_limits(motors_new):
        limit = StepOutcome.HOLD_MOTOR_LIMIT
    return CheckedMove(
        limit, q_new, motors_new, speeds, float(np.max(speeds / max_motor_speeds_m_s))
    )


def max_motor_speeds(model: RobotModel, fraction: float = 1.0) -> np.ndarray:
    """Each motor's usable speed: ``fraction`` of its unloaded speed."""
    return np.array([m.unloaded_speed_m_s * fraction for m in model.description.motors])
