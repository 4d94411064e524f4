"""The software RCM controller: the paper's Algorithm 1 with the interpretations of SPEC §3.

One call of :meth:`RcmController.step` is one control loop's RCM step. From the measured joints
``q`` it builds a target for the needle tip and base, solves ``J dq = x_targ - x`` by Newton
iterations on the stacked 6x5 translational Jacobian, checks the RCM error at mid-step, and returns
joint and motor targets together with a result that says what happened.

Interpretations (the printed algorithm is ambiguous; SPEC §3):

1. **Targets.** A tip translation ``dx`` moves the tip to ``x_tip + dx``; the base target is the
   point on the line from the new tip through ``x_rcm`` at the needle's operative length behind
   the tip (eq. 7 with fixed length; eq. 7 alone is singular at lambda = 1). A pivot (rotation
   vector ``rho`` about world axes through ``x_rcm``) rotates tip and base rigidly about
   ``x_rcm``. The new lambda follows from the target geometry, ``1 - |x_rcm - tip| / length``,
   which is eq. 8 (``d lambda = dx . n / length``) without its linearisation error. ``x_tip``
   here is the ideal tip (measured direction, through ``x_rcm`` at the tracked lambda), so that
   residual errors do not accumulate from loop to loop (see ``_targets``).
2. **Solve** with Newton steps until ``|x_targ - x| <= eps1``, at most ``max_newton_iterations``;
   no convergence, or a joint or motor limit in the way, means hold (``dq = 0``) with a reason.
3. **Mid-step check.** ``e_rcm`` (eq. 10) is evaluated at the pose the needle passes half-way
   through the loop. The motors move linearly in *motor* space, so that pose is the motor
   midpoint mapped back through the transmission; for the prismatic joints this is SPEC's
   ``q + dq/2`` and for the rotations it differs only at second order, but it is the pose the
   needle really passes. (Motor-linear motion of a parallel unit moves its translation and the
   tangent of its rotation together, so a pivot about one unit's axis passes almost exactly
   through the RCM; the joint-space midpoint would overstate the error several-fold.) Above
   ``eps2`` the step is halved ("step size decrease") and solved again, at most
   ``max_halvings`` times; at that bound the controller holds with a reason.
4. ``eps1 = eps2 = 1 um`` [paper].
5. A step that would tilt the needle by more than ``max_step_tilt_rad`` in one loop (a tip
   translation close to the RCM) is treated like a mid-step violation: halved, or refused.

The **reference method** of the paper's Figs. 9-10 is the same controller with
``step_size_decrease=False``: the mid-step error is reported but never acted on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from safety_core.kinematics import RobotModel
from safety_core.rcm_geometry import rcm_line_error
from safety_core.validation import (
    ConfigError,
    require_in_range,
    require_int_in_range,
    require_positive,
)


class StepOutcome(StrEnum):
    """What one RCM step did. Every ``HOLD_*`` outcome commands no motion."""

    MOVED = "moved"
    MOVED_REDUCED = "moved_reduced"
    NO_MOTION_REQUESTED = "no_motion_requested"
    HOLD_BAD_INPUT = "hold_bad_input"
    HOLD_IK_NOT_CONVERGED = "hold_ik_not_converged"
    HOLD_JOINT_LIMIT = "hold_joint_limit"
    HOLD_MOTOR_LIMIT = "hold_motor_limit"
    HOLD_MIDSTEP_DEVIATION = "hold_midstep_deviation"
    HOLD_STEP_TOO_LARGE = "hold_step_too_large"
    HOLD_TIP_LEAVES_TROCAR = "hold_tip_leaves_trocar"
    HOLD_BEYOND_OPERATIVE_SEGMENT = "hold_beyond_operative_segment"

    @property
    def moved(self) -> bool:
        return self in (StepOutcome.MOVED, StepOutcome.MOVED_REDUCED)


@dataclass(frozen=True, kw_only=True, slots=True)
class RcmControllerParams:
    """Tolerances and bounds of Algorithm 1. Defaults: the paper's proposed method."""

    tip_tolerance_m: float = 1.0e-6
    """eps1: Newton convergence on the stacked tip/base error [paper]."""
    rcm_tolerance_m: float = 1.0e-6
    """eps2: largest mid-step e_rcm accepted without halving [paper]."""
    max_newton_iterations: int = 10
    max_halvings: int = 8
    """Bound on the recursive step-size decrease (a real-time loop must have bounded work)."""
    step_size_decrease: bool = True
    """False gives the paper's reference method."""
    min_lambda: float = 0.0
    """Smallest lambda allowed: 0 puts the RCM at the needle base, the end of the segment."""
    max_step_tilt_rad: float = math.radians(1.0)
    """Largest needle tilt one loop may command: 5.5 x a 12 deg/s pivot's 0.18 deg per loop. A
    tip translation close to the RCM implies a fast swing (90 deg at lambda = 1); such a step is
    halved by the proposed method and refused when halving cannot bring it within bounds."""

    def __post_init__(self) -> None:
        require_positive("tip_tolerance_m", self.tip_tolerance_m)
        require_positive("rcm_tolerance_m", self.rcm_tolerance_m)
        require_int_in_range("max_newton_iterations", self.max_newton_iterations, 1, 100)
        require_int_in_range("max_halvings", self.max_halvings, 0, 30)
        if not isinstance(self.step_size_decrease, bool):
            raise ConfigError("step_size_decrease", "must be true or false")
        require_in_range("min_lambda", self.min_lambda, 0.0, 1.0)
        require_in_range("max_step_tilt_rad", self.max_step_tilt_rad, 1e-6, math.pi / 2)

    @classmethod
    def reference_method(cls, **overrides: object) -> RcmControllerParams:
        """The paper's reference method: no step-size decrease."""
        return cls(step_size_decrease=False, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class NeedleMotion:
    """One loop's requested needle motion: a tip translation and a pivot about ``x_rcm``."""

    tip_translation_m: tuple[float, float, float]
    pivot_rotation_rad: tuple[float, float, float]

    @classmethod
    def from_speeds(cls, speeds: np.ndarray, loop_period_s: float) -> NeedleMotion:
        """From shaped master speeds ``[vx, vy, vz, wx, wy]`` held over one loop period."""
        s = [float(v) * loop_period_s for v in speeds]
        return cls((s[0], s[1], s[2]), (s[3], s[4], 0.0))

    @property
    def is_zero(self) -> bool:
        return not any(self.tip_translation_m) and not any(self.pivot_rotation_rad)

    @property
    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (*self.tip_translation_m, *self.pivot_rotation_rad))


@dataclass(frozen=True, slots=True)
class RcmStepResult:
    """Motor command of one RCM step and the record of how it was obtained."""

    outcome: StepOutcome
    joint_targets: np.ndarray | None
    """q + dq; the measured q on hold; None only when q itself was not five finite numbers."""
    motor_targets_m: np.ndarray | None
    motor_speeds_m_s: np.ndarray
    """Per-motor speeds that bring every motor to its target at the end of the loop."""
    lambda_ratio: float
    """lambda after the step (unchanged on hold)."""
    applied_fraction: float
    """Fraction of the requested motion commanded: 1, 1/2, 1/4 ... or 0 on hold."""
    newton_iterations: int
    """Newton updates summed over every solve, halvings included."""
    halvings: int
    target_error_m: float
    rcm_error_end_m: float
    """e_rcm at the commanded pose (or the current one on hold)."""
    rcm_error_mid_m: float
    """e_rcm at mid-step of the commanded motion (or of the last refused attempt)."""

    @property
    def moved(self) -> bool:
        return self.outcome.moved


def _rotate_about(
    point: np.ndarray, center: np.ndarray, rho: tuple[float, float, float]
) -> np.ndarray:
    """Rotate ``point`` about ``center`` by rotation vector ``rho`` (Rodrigues' formula)."""
    angle = math.sqrt(rho[0] ** 2 + rho[1] ** 2 + rho[2] ** 2)
    if angle == 0.0:
        return point.copy()
    kx, ky, kz = rho[0] / angle, rho[1] / angle, rho[2] / angle
    vx, vy, vz = (float(point[i] - center[i]) for i in range(3))
    c, s = math.cos(angle), math.sin(angle)
    dot = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
    return np.array(
        [
            center[0] + vx * c + (ky * vz - kz * vy) * s + kx * dot,
            center[1] + vy * c + (kz * vx - kx * vz) * s + ky * dot,
            center[2] + vz * c + (kx * vy - ky * vx) * s + kz * dot,
        ]
    )


class RcmController:
    """Algorithm 1 for one robot model. Holds a private kinematics workspace (not thread-safe)."""

    __slots__ = ("_workspace", "model", "params")

    def __init__(self, model: RobotModel, params: RcmControllerParams | None = None) -> None:
        self.model = model
        self.params = params or RcmControllerParams()
        self._workspace = model.create_workspace()

    # -- public -------------------------------------------------------------------------------

    def step(
        self,
        q: np.ndarray,
        motion: NeedleMotion,
        x_rcm: np.ndarray,
        lambda_ratio: float,
        loop_period_s: float,
    ) -> RcmStepResult:
        """One RCM step from measured joints ``q`` for the requested ``motion``."""
        params = self.params
        q = np.asarray(q, dtype=float)
        x_rcm = np.asarray(x_rcm, dtype=float)
        if not self._inputs_valid(q, motion, x_rcm, lambda_ratio, loop_period_s):
            return self._hold(q, lambda_ratio, StepOutcome.HOLD_BAD_INPUT)
        tip, base = self._workspace.needle_points(q)
        e_now = rcm_line_error(x_rcm, tip, base)
        if motion.is_zero:
            return self._hold(q, lambda_ratio, StepOutcome.NO_MOTION_REQUESTED, e_now)

        motors_now = self.model.transmission.motors_from_joints(q)
        direction_now = (base - tip) / self.model.needle_length_m
        min_cos_tilt = math.cos(params.max_step_tilt_rad)
        fraction = 1.0
        dq_guess = np.zeros(5)
        iterations = 0
        e_mid = math.nan
        refusal = StepOutcome.HOLD_MIDSTEP_DEVIATION
        for halvings in range(params.max_halvings + 1):
            targets = self._targets(tip, base, x_rcm, lambda_ratio, motion, fraction)
            if isinstance(targets, StepOutcome):
                return self._hold(
                    q, lambda_ratio, targets, e_now, iterations=iterations, halvings=halvings
                )
            tip_target, base_target, new_lambda = targets
            direction_target = (base_target - tip_target) / self.model.needle_length_m
            if float(direction_target @ direction_now) < min_cos_tilt:
                refusal = StepOutcome.HOLD_STEP_TOO_LARGE
            else:
                solved = self._solve(q, dq_guess, tip_target, base_target)
                iterations += solved.iterations
                if not solved.converged:
                    return self._hold(
                        q,
                        lambda_ratio,
                        StepOutcome.HOLD_IK_NOT_CONVERGED,
                        e_now,
                        iterations=iterations,
                        halvings=halvings,
                        target_error=solved.error,
                    )
                q_new = q + solved.dq
                if not self.model.joints_within_limits(q_new):
                    return self._hold(
                        q,
                        lambda_ratio,
                        StepOutcome.HOLD_JOINT_LIMIT,
                        e_now,
                        iterations=iterations,
                        halvings=halvings,
                    )
                motors_new = self.model.transmission.motors_from_joints(q_new)
                if not self.model.motors_within_limits(motors_new):
                    return self._hold(
                        q,
                        lambda_ratio,
                        StepOutcome.HOLD_MOTOR_LIMIT,
                        e_now,
                        iterations=iterations,
                        halvings=halvings,
                    )
                q_mid = self.model.transmission.joints_from_motors(0.5 * (motors_now + motors_new))
                e_mid = rcm_line_error(x_rcm, *self._workspace.needle_points(q_mid))
                if not params.step_size_decrease or e_mid <= params.rcm_tolerance_m:
                    return RcmStepResult(
                        outcome=StepOutcome.MOVED if halvings == 0 else StepOutcome.MOVED_REDUCED,
                        joint_targets=q_new,
                        motor_targets_m=motors_new,
                        motor_speeds_m_s=np.abs(motors_new - motors_now) / loop_period_s,
                        lambda_ratio=new_lambda,
                        applied_fraction=fraction,
                        newton_iterations=iterations,
                        halvings=halvings,
                        target_error_m=solved.error,
                        rcm_error_end_m=rcm_line_error(x_rcm, solved.tip, solved.base),
                        rcm_error_mid_m=e_mid,
                    )
                refusal = StepOutcome.HOLD_MIDSTEP_DEVIATION
                dq_guess = 0.5 * solved.dq
            if not params.step_size_decrease:
                break
            fraction *= 0.5
        return self._hold(
            q, lambda_ratio, refusal, e_now, iterations=iterations, halvings=halvings, e_mid=e_mid
        )

    # -- internals ----------------------------------------------------------------------------

    def _inputs_valid(
        self,
        q: np.ndarray,
        motion: NeedleMotion,
        x_rcm: np.ndarray,
        lambda_ratio: float,
        loop_period_s: float,
    ) -> bool:
        return (
            q.shape == (5,)
            and x_rcm.shape == (3,)
            and bool(np.isfinite(q).all())
            and bool(np.isfinite(x_rcm).all())
            and motion.is_finite
            and isinstance(lambda_ratio, int | float)
            and self.params.min_lambda <= lambda_ratio <= 1.0
            and isinstance(loop_period_s, int | float)
            and math.isfinite(loop_period_s)
            and loop_period_s > 0.0
        )

    def _targets(
        self,
        tip: np.ndarray,
        base: np.ndarray,
        x_rcm: np.ndarray,
        lambda_ratio: float,
        motion: NeedleMotion,
        fraction: float,
    ) -> tuple[np.ndarray, np.ndarray, float] | StepOutcome:
        """Tip and base targets and the new lambda for ``fraction`` of ``motion`` (SPEC §3.1).

        Targets start from the *ideal* needle: the measured direction, placed through ``x_rcm``
        at the tracked lambda. Whatever one loop leaves behind (the Newton tolerance, a lagging
        plant) is then corrected by the next loop instead of being carried along; a rigid
        rotation of the measured pose would keep it, and on an exact plant let it grow by up to
        eps1 per loop (about 7 um over the paper's 30-degree pivot).
        """
        length = self.model.needle_length_m
        direction = (base - tip) / length
        new_lambda = lambda_ratio
        dx = motion.tip_translation_m
        if any(dx):
            tip_goal = x_rcm - ((1.0 - lambda_ratio) * length) * direction
            tip_goal += fraction * np.array(dx)
            to_rcm = x_rcm - tip_goal
            if float(to_rcm @ direction) < 0.0:
                # The new tip would lie outside the trocar: RCM mode cannot follow it there.
                return StepOutcome.HOLD_TIP_LEAVES_TROCAR
            distance = math.sqrt(float(to_rcm @ to_rcm))
            new_lambda = 1.0 - distance / length
            if new_lambda < self.params.min_lambda:
                return StepOutcome.HOLD_BEYOND_OPERATIVE_SEGMENT
            if distance > 1e-12:
                direction = to_rcm / distance
        rho = motion.pivot_rotation_rad
        if any(rho):
            origin = np.zeros(3)
            direction = _rotate_about(
                direction, origin, (rho[0] * fraction, rho[1] * fraction, rho[2] * fraction)
            )
        tip_target = x_rcm - ((1.0 - new_lambda) * length) * direction
        base_target = x_rcm + (new_lambda * length) * direction
        return tip_target, base_target, new_lambda

    def _solve(
        self, q: np.ndarray, dq: np.ndarray, tip_target: np.ndarray, base_target: np.ndarray
    ) -> _Solution:
        """Newton iterations on J dq = x_targ - x from the initial guess ``dq``."""
        params = self.params
        workspace = self._workspace
        residual = np.empty(6)
        dq = dq.copy()
        for updates in range(params.max_newton_iterations + 1):
            tip, base, jac = workspace.needle_points_and_jacobian(q + dq)
            np.subtract(tip_target, tip, out=residual[:3])
            np.subtract(base_target, base, out=residual[3:])
            error = math.sqrt(float(residual @ residual))
            if error <= params.tip_tolerance_m:
                return _Solution(dq, tip, base, updates, error, True)
            if updates == params.max_newton_iterations or not math.isfinite(error):
                break
            jt = jac.T
            # J has full column rank over the workspace (tests/test_kinematics.py), so the
            # normal equations give J's pseudo-inverse solution at a fraction of an SVD's cost.
            try:
                dq += np.linalg.solve(jt @ jac, jt @ residual)
            except np.linalg.LinAlgError:
                break
        return _Solution(np.zeros(5), tip, base, params.max_newton_iterations, error, False)

    def _hold(
        self,
        q: np.ndarray,
        lambda_ratio: float,
        outcome: StepOutcome,
        e_now: float = math.nan,
        *,
        iterations: int = 0,
        halvings: int = 0,
        target_error: float = math.nan,
        e_mid: float = math.nan,
    ) -> RcmStepResult:
        valid_q = q.shape == (5,) and bool(np.isfinite(q).all())
        q_hold = q.copy() if valid_q else None
        motors = self.model.transmission.motors_from_joints(q) if valid_q else None
        return RcmStepResult(
            outcome=outcome,
            joint_targets=q_hold,
            motor_targets_m=motors,
            motor_speeds_m_s=np.zeros(5),
            lambda_ratio=lambda_ratio,
            applied_fraction=0.0,
            newton_iterations=iterations,
            halvings=halvings,
            target_error_m=target_error,
            rcm_error_end_m=e_now,
            rcm_error_mid_m=e_mid,
        )


@dataclass(frozen=True, slots=True)
class _Solution:
    dq: np.ndarray
    tip: np.ndarray
    base: np.ndarray
    iterations: int
    error: float
    converged: bool
