"""Newton solve of the two-point needle scheme: J dq = x_targ - x (paper eq. 6).

``J = [J_tip; J_base]`` is the stacked 6x5 translational Jacobian. Iterations stop when the
stacked error is within the tolerance (eps1) or after a bounded number of updates; a system that
cannot be solved (non-finite, singular) ends the iterations as not converged, never raises.

The iterations run in one compiled kernel (:func:`newton_kernel`) over the model's chain arrays
(:mod:`safety_core.chain_kinematics`, held to Pinocchio by the tests), solving each update's
normal equations by a Cholesky factorisation: J has full column rank over the workspace
(``tests/test_kinematics.py``), so J^T J is positive definite, and a pivot that is not (a
singular or non-finite system) ends the iterations as not converged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.chain_kinematics import needle_points_and_jacobian_into
from safety_core.compiled import kernel
from safety_core.kinematics import KinematicsWorkspace, RobotModel
from safety_core.needle_motion import StepOutcome
from safety_core.transmission import motors_from_joints_into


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
    chain = workspace.model.chain
    solution = np.array(dq, dtype=float)
    points = np.empty((2, 3))
    iterations, error = newton_kernel(
        np.asarray(q, dtype=float),
        solution,
        np.asarray(tip_target, dtype=float),
        np.asarray(base_target, dtype=float),
        float(tolerance_m),
        int(max_iterations),
        chain.joints,
        chain.needle_m,
        points,
    )
    converged = error <= tolerance_m
    if not converged:
        return IkSolution(np.zeros(5), points[0], points[1], max_iterations, error, False)
    return IkSolution(solution, points[0], points[1], iterations, error, True)


@kernel
def newton_kernel(
    q: np.ndarray,
    dq: np.ndarray,
    tip_target: np.ndarray,
    base_target: np.ndarray,
    tolerance_m: float,
    max_iterations: int,
    joints: np.ndarray,
    needle: np.ndarray,
    points: np.ndarray,
) -> tuple[int, float]:
    """Newton iterations on ``dq`` in place: (updates made, stacked error at the last
    iterate). ``points`` receives the needle tip and base at ``q + dq``. Converged when the
    error is within ``tolerance_m``; otherwise the error is that of the last iterate (the
    system singular, the error not finite or the iterations spent)."""
    n = q.shape[0]
    frames = np.empty((n, 6))
    jacobian = np.empty((6, n))
    residual = np.empty(6)
    normal = np.empty((n, n))
    rhs = np.empty(n)
    at = np.empty(n)
    error = math.inf
    for updates in range(max_iterations + 1):
        for i in range(n):
            at[i] = q[i] + dq[i]
        needle_points_and_jacobian_into(at, joints, needle, frames, points, jacobian)
        total = 0.0
        for k in range(3):
            residual[k] = tip_target[k] - points[0, k]
            residual[3 + k] = base_target[k] - points[1, k]
        for k in range(6):
            total += residual[k] * residual[k]
        error = math.sqrt(total)
        if error <= tolerance_m:
            return updates, error
        if updates == max_iterations or not math.isfinite(error):
            break
        # The normal equations J^T J step = J^T r, by Cholesky (J^T J is positive definite).
        for i in range(n):
            acc = 0.0
            for k in range(6):
                acc += jacobian[k, i] * residual[k]
            rhs[i] = acc
            for j in range(i + 1):
                acc = 0.0
                for k in range(6):
                    acc += jacobian[k, i] * jacobian[k, j]
                normal[i, j] = acc
        if not _cholesky_solve_in_place(normal, rhs):
            return updates, error  # not converged: the error of the last iterate
        for i in range(n):
            dq[i] += rhs[i]
    return max_iterations, error


@kernel
def _cholesky_solve_in_place(lower: np.ndarray, rhs: np.ndarray) -> bool:
    """Solve A x = rhs for symmetric positive definite A given by its lower triangle in
    ``lower`` (overwritten with the factor); x replaces ``rhs``. False if A is singular (a
    pivot that is not positive) or not finite."""
    n = rhs.shape[0]
    for j in range(n):
        pivot = lower[j, j]
        for k in range(j):
            pivot -= lower[j, k] * lower[j, k]
        # Singular only when exactly so, as for the LU solve this replaced (numpy's solve
        # raises only then): a near-singular system gives a large step the limits refuse.
        if not pivot > 0.0 or not math.isfinite(pivot):
            return False
        lower[j, j] = math.sqrt(pivot)
        for i in range(j + 1, n):
            acc = lower[i, j]
            for k in range(j):
                acc -= lower[i, k] * lower[j, k]
            lower[i, j] = acc / lower[j, j]
    for i in range(n):  # forward: L y = rhs
        acc = rhs[i]
        for k in range(i):
            acc -= lower[i, k] * rhs[k]
        rhs[i] = acc / lower[i, i]
    for i in range(n - 1, -1, -1):  # backward: L^T x = y
        acc = rhs[i]
        for k in range(i + 1, n):
            acc -= lower[k, i] * rhs[k]
        rhs[i] = acc / lower[i, i]
    return True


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
    joints, motors, speeds = np.empty(5), np.empty(5), np.empty(5)
    code, overspeed = check_move_kernel(
        np.asarray(q, dtype=float),
        np.asarray(dq, dtype=float),
        np.asarray(motors_now_m, dtype=float),
        float(loop_period_s),
        np.asarray(max_motor_speeds_m_s, dtype=float),
        model.transmission.unit_spacing_m,
        model.joint_lower,
        model.joint_upper,
        model.motor_lower_m,
        model.motor_upper_m,
        joints,
        motors,
        speeds,
    )
    limit = LIMIT_OUTCOMES[code]
    return CheckedMove(limit, joints, motors, speeds, overspeed)


LIMIT_OUTCOMES = (None, StepOutcome.HOLD_JOINT_LIMIT, StepOutcome.HOLD_MOTOR_LIMIT)
""":func:`check_move_kernel`'s codes: within limits, a joint limit, a motor limit."""


@kernel
def check_move_kernel(
    q: np.ndarray,
    dq: np.ndarray,
    motors_now: np.ndarray,
    loop_period_s: float,
    max_speeds: np.ndarray,
    unit_spacing_m: float,
    joint_lower: np.ndarray,
    joint_upper: np.ndarray,
    motor_lower: np.ndarray,
    motor_upper: np.ndarray,
    joints: np.ndarray,
    motors: np.ndarray,
    speeds: np.ndarray,
) -> tuple[int, float]:
    """Fill ``joints`` (q + dq), ``motors`` and ``speeds`` (to arrive at the end of the loop);
    return the limit code (:data:`LIMIT_OUTCOMES`; joints are checked first) and the largest
    ratio of a commanded motor speed to its limit."""
    n = q.shape[0]
    for i in range(n):
        joints[i] = q[i] + dq[i]
    motors_from_joints_into(joints, unit_spacing_m, motors)
    overspeed = -math.inf
    joint_limit = motor_limit = undefined = False
    for i in range(n):
        speeds[i] = abs(motors[i] - motors_now[i]) / loop_period_s
        ratio = speeds[i] / max_speeds[i]
        undefined = undefined or math.isnan(ratio)  # NaN wins, as in np.max
        overspeed = max(overspeed, ratio)
        # Written as "not within" so that a NaN is outside its limits.
        if not (joint_lower[i] <= joints[i] <= joint_upper[i]):
            joint_limit = True
        if not (motor_lower[i] <= motors[i] <= motor_upper[i]):
            motor_limit = True
    if undefined:
        overspeed = math.nan
    return (1 if joint_limit else 2 if motor_limit else 0), overspeed


def max_motor_speeds(model: RobotModel, fraction: float = 1.0) -> np.ndarray:
    """Each motor's usable speed: ``fraction`` of its unloaded speed."""
    return np.array([m.unloaded_speed_m_s * fraction for m in model.description.motors])
