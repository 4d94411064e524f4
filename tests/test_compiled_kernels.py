"""The safety core's compiled kernels against their references of record, on the same inputs.

The motion-consistency monitor runs filterpy's Kalman equations in a kernel; here filterpy's own
``KalmanFilter`` (F = H = B = I, the monitor's Q and R) runs beside it, and the monitor's rules
(SPEC §5: an innovation beyond its widened limit for ``latency_s``, a holding motor straying
``hold_tolerance_m``) are applied to filterpy's figures, independently of the kernel. The
Newton solve of eq. 6 runs on the compiled chain kinematics; Pinocchio says where its solution
puts the needle, and a Newton solve on Pinocchio's kinematics is its reference.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from safety_core.chain_kinematics import needle_points_and_jacobian
from safety_core.following_error import FollowingErrorMonitor, guarded_point_sensitivity
from safety_core.kinematics import RobotModel
from safety_core.loop_measurements import FIGURES as MEASUREMENT_FIGURES
from safety_core.loop_measurements import measure_loop_kernel
from safety_core.motion_consistency import (
    MOTORS,
    MotionConsistencyMonitor,
    MotionConsistencyParams,
    reference_filter,
)
from safety_core.needle_ik import newton_kernel, solve_needle_ik
from safety_core.rcm_controller import RcmControllerParams
from safety_core.rcm_geometry import rcm_deviation, rcm_line_error, rcm_point

position = st.floats(-5e-3, 5e-3)
step = st.one_of(st.just(0.0), st.floats(-2e-4, 2e-4))
noise = st.floats(-3e-4, 3e-4)
loop = st.tuples(
    st.lists(step, min_size=MOTORS, max_size=MOTORS),
    st.lists(noise, min_size=MOTORS, max_size=MOTORS),
    st.floats(0.005, 0.03),
)


@given(
    anchor=st.lists(position, min_size=MOTORS, max_size=MOTORS),
    loops=st.lists(loop, min_size=1, max_size=40),
)
def test_the_consistency_kernel_is_filterpys_kalman_filter_and_the_monitors_rules(
    anchor: list[float], loops: list[tuple[list[float], list[float], float]]
) -> None:
    params = MotionConsistencyParams()
    monitor = MotionConsistencyMonitor(params)
    monitor.update(np.array(anchor), np.zeros(MOTORS), 0.015)  # anchors
    kf = reference_filter(params, np.array(anchor))
    truth = np.array(anchor)
    beyond = np.zeros(MOTORS)
    anchor = np.array(anchor, dtype=float)  # the first update anchored the stray here
    previous = anchor.copy()
    for displacement, error, dt in loops:
        u = np.array(displacement)
        truth = truth + u + np.array(error)
        check = monitor.update(truth, u, dt)

        kf.Q = np.eye(MOTORS) * (params.process_noise_m_per_sqrt_s**2 * dt)
        kf.predict(u=u)
        innovation = truth - kf.x
        kf.update(truth)
        gain = np.diagonal(kf.K)
        np.testing.assert_allclose(check.innovation_m, innovation, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(monitor._state[0], kf.x, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(monitor._state[1], np.diagonal(kf.P), rtol=1e-12)
        assert np.count_nonzero(kf.P - np.diag(np.diagonal(kf.P))) == 0  # stays diagonal

        limit = params.innovation_limit_m + params.shortfall_fraction * np.abs(u) / gain
        beyond = np.where(np.abs(innovation) > limit, beyond + dt, 0.0)
        # The anchor moves by the command and the part of the following error it explains.
        explained = np.abs(u)
        anchor = anchor + u + np.clip((truth - previous) - u, -explained, explained)
        previous = truth
        drift = np.abs(truth - anchor)
        expected = (beyond >= params.latency_s) | (drift > params.hold_tolerance_m)
        np.testing.assert_allclose(check.beyond_s, beyond, rtol=1e-12)
        np.testing.assert_allclose(check.hold_drift_m, drift, rtol=1e-12, atol=1e-18)
        assert check.tripped_motors == tuple(int(i) for i in np.flatnonzero(expected))
        assert monitor.worst_innovation_m == pytest.approx(np.max(np.abs(innovation)), rel=1e-12)


NOMINAL = RobotModel.nominal()


def _pinocchio_newton(
    q: np.ndarray, tip_target: np.ndarray, base_target: np.ndarray, tolerance: float, most: int
) -> tuple[np.ndarray, int, bool]:
    """Eq. 6's Newton iterations with Pinocchio's kinematics and numpy's solver: the reference."""
    workspace = NOMINAL.create_workspace()
    dq = np.zeros(5)
    for updates in range(most + 1):
        tip, base, jacobian = workspace.needle_points_and_jacobian(q + dq)
        residual = np.concatenate([tip_target - tip, base_target - base])
        if np.linalg.norm(residual) <= tolerance:
            return dq, updates, True
        if updates == most:
            break
        dq = dq + np.linalg.lstsq(jacobian, residual, rcond=None)[0]
    return dq, most, False


joint_fraction = st.floats(0.15, 0.85)


@given(
    start=st.lists(joint_fraction, min_size=5, max_size=5),
    offset=st.lists(st.floats(-0.02, 0.02), min_size=5, max_size=5),
)
def test_the_newton_kernel_reaches_what_pinocchio_says_and_as_pinocchios_newton_does(
    start: list[float], offset: list[float]
) -> None:
    """Targets are Pinocchio's needle points at a nearby pose; the kernel's solution puts
    Pinocchio's needle on them within eps1, after as many updates as a Newton solve on
    Pinocchio's kinematics needs, with the same joint change."""
    lower, upper = NOMINAL.joint_lower, NOMINAL.joint_upper
    q = lower + np.array(start) * (upper - lower)
    goal = q + np.array(offset) * (upper - lower)
    workspace = NOMINAL.create_workspace()
    tip_target, base_target = workspace.needle_points(goal)
    tolerance = RcmControllerParams().tip_tolerance_m
    most = RcmControllerParams().max_newton_iterations
    solved = solve_needle_ik(workspace, q, np.zeros(5), tip_target, base_target, tolerance, most)
    reference, updates, converged = _pinocchio_newton(q, tip_target, base_target, tolerance, most)
    assert solved.converged == converged
    if converged:
        assert solved.iterations == updates
        np.testing.assert_allclose(solved.dq, reference, rtol=0.0, atol=1e-12)
        tip, base = workspace.needle_points(q + solved.dq)
        assert np.linalg.norm(np.concatenate([tip - tip_target, base - base_target])) <= tolerance
        np.testing.assert_allclose(solved.tip, tip, rtol=0.0, atol=1e-13)
        np.testing.assert_allclose(solved.base, base, rtol=0.0, atol=1e-13)


def test_a_singular_newton_system_ends_unconverged_without_raising() -> None:
    """A chain whose joints move nothing (zero axes: J = 0, J^T J exactly singular, where
    numpy's solve raised) is not solved: no update, the error of the start reported."""
    joints = np.zeros((5, 7))  # every axis zero, prismatic (kind 0)
    needle = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.03]])
    dq, points = np.zeros(5), np.empty((2, 3))
    target = np.array([0.0, 1e-3, 0.0])
    updates, error = newton_kernel(
        np.zeros(5), dq, target, target + needle[1], 1e-9, 5, joints, needle, points
    )
    assert updates == 0 and not dq.any()
    assert error == pytest.approx(math.sqrt(2) * 1e-3)  # both points 1 mm off, not solved


@given(
    loops=st.lists(
        st.tuples(
            st.lists(st.floats(-3e-5, 3e-5), min_size=MOTORS, max_size=MOTORS),
            st.lists(st.floats(-2e-5, 2e-5), min_size=MOTORS, max_size=MOTORS),
            st.lists(st.floats(0.0, 2e-3), min_size=MOTORS, max_size=MOTORS),
            st.floats(0.005, 0.03),
            st.booleans(),
        ),
        min_size=1,
        max_size=25,
    ),
    tip_weight=st.sampled_from([1.0, 0.8, 0.35]),
    registered=st.booleans(),
)
def test_the_loop_kernel_is_the_monitors_own_updates(
    loops: list[tuple[list[float], list[float], list[float], float, bool]],
    tip_weight: float,
    registered: bool,
) -> None:
    """The supervisor's one-call loop measurements (measure_loop_kernel) leave both monitors
    exactly as their public updates do, and measure the pose and d_rcm as the public
    kinematics and geometry do, loop after loop on the same readings; a monitor without
    previous readings (the first loop, after a gap) is anchored as its update anchors it."""
    public_consistency, public_following = MotionConsistencyMonitor(), FollowingErrorMonitor()
    fused_consistency, fused_following = MotionConsistencyMonitor(), FollowingErrorMonitor()
    spacing = NOMINAL.transmission.unit_spacing_m
    chain = NOMINAL.chain
    home = NOMINAL.transmission.motors_from_joints(NOMINAL.home_q)
    tip0, base0 = NOMINAL.create_workspace().needle_points(NOMINAL.home_q)
    x_rcm = np.array(rcm_point(0.8, tip0, base0)) + 3e-6
    motors, origin, budget = home.copy(), home.copy(), 1e-4
    figures = np.empty(len(MEASUREMENT_FIGURES))
    for command, slip, speeds, elapsed, gap in loops:
        if gap:  # a loop without valid readings: the following-error monitor re-anchors
            public_following.skip()
            fused_following.skip()
        targets = origin + np.array(command)
        speed = np.array(speeds)
        motors = motors + np.clip(targets - origin, -speed * elapsed, speed * elapsed)
        motors = motors + np.array(slip)

        q_public = NOMINAL.transmission.joints_from_motors(motors)
        tip, base, jacobian = needle_points_and_jacobian(q_public, chain)
        reach = speed * elapsed
        expected = np.minimum(np.maximum(targets - origin, -reach), reach)
        consistency = public_consistency.update(motors, expected, elapsed)
        sensitivity = guarded_point_sensitivity(jacobian, tip, base, motors, spacing, tip_weight)
        following = public_following.update(motors, expected, sensitivity, budget)

        q, points, fused_jacobian = np.empty(5), np.empty((2, 3)), np.empty((6, 5))
        state, settings, worst = fused_consistency.kernel_arrays
        previous, streaks, accumulated, following_settings = fused_following.kernel_arrays
        update_consistency, update_following = fused_consistency.anchored, fused_following.anchored
        measure_loop_kernel(
            motors, targets, origin, speed, elapsed, spacing, chain.joints, chain.needle_m,
            state, settings, previous, streaks, accumulated, following_settings,
            tip_weight, budget, update_consistency, update_following, registered, x_rcm, 0.8,
            q, points, fused_jacobian, figures,
        )  # fmt: skip
        if update_consistency:
            worst[0] = figures[0]
        else:
            fused_consistency.reset(motors)
        if not update_following:
            fused_following.anchor(motors)
        np.testing.assert_array_equal(q, q_public)
        np.testing.assert_array_equal(points, np.array([tip, base]))
        np.testing.assert_array_equal(fused_jacobian, jacobian)
        np.testing.assert_array_equal(state, public_consistency.kernel_arrays[0])
        assert fused_consistency.worst_innovation_m == public_consistency.worst_innovation_m
        assert bool(figures[1]) is consistency.tripped
        for fused, public in zip(
            fused_following.kernel_arrays, public_following.kernel_arrays, strict=True
        ):
            np.testing.assert_array_equal(fused, public)
        assert fused_following.accumulated_m == public_following.accumulated_m
        assert bool(figures[3]) is following.tripped
        assert bool(figures[4]) is following.following
        if registered:
            assert figures[5] == rcm_deviation(x_rcm, 0.8, tip, base)
            assert figures[6] == rcm_line_error(x_rcm, tip, base)
        else:
            assert math.isnan(figures[5]) and math.isnan(figures[6])
        origin = motors


ONE_TYPE_PER_KERNEL = """
from fault_scenarios.cli import kernel_cache
from fault_scenarios.registry import make
for scenario in ("paper-pivot-v1", "motor-runaway-v1", "encoder-delayed-v1", "loop-overrun-v1"):
    make(scenario).run(seed=4)
for label, kernel in sorted(kernel_cache._our_kernels().items()):
    if len(kernel.signatures) > 1:
        print(label, len(kernel.signatures))
"""


def test_a_campaign_compiles_each_kernel_for_one_set_of_argument_types() -> None:
    """Runs with and without faults, registered or not, hand every kernel the same types: a
    second specialisation (a read-only array, an int where a float goes) is a second compile,
    seconds on a cold cache in the middle of a run. In a fresh interpreter, so that the
    other tests' calls do not count."""
    done = subprocess.run(
        [sys.executable, "-c", ONE_TYPE_PER_KERNEL], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == "", f"kernels compiled for more than one set of types:\n{done.stdout}"
