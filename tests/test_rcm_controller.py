"""Algorithm 1 on an exact plant: RCM kept, lambda tracked, limits and bad input refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fault_scenarios.scenarios.ideal_pivot import PivotSpec, run_ideal_pivot
from safety_core.needle_motion import NeedleMotion, StepOutcome
from safety_core.rcm_controller import RcmController, RcmControllerParams
from safety_core.rcm_geometry import lambda_of_projection, rcm_deviation, rcm_line_error, rcm_point
from safety_core.supervisor import SupervisorParams
from safety_core.validation import ConfigError
from tests.strategies import NOMINAL, reachable_joint_vectors

DT = 0.015
EPS = 1e-6
PROPOSED = RcmController(NOMINAL)
REFERENCE = RcmController(NOMINAL, RcmControllerParams.reference_method())
WORKSPACE = NOMINAL.create_workspace()

# One loop at full speed: 1 mm/s of tip translation, 12 deg/s of pivot.
translations = st.floats(-15e-6, 15e-6, allow_nan=False)
rotations = st.floats(-math.radians(0.18), math.radians(0.18), allow_nan=False)
motions = st.builds(
    lambda tx, ty, tz, rx, ry: NeedleMotion((tx, ty, tz), (rx, ry, 0.0)),
    translations,
    translations,
    translations,
    rotations,
    rotations,
)


MAX_MOTOR_SPEEDS = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])
# Refusals a random full-speed step from a pose on the RCM may legitimately meet: a tip
# translation with the RCM just behind the tip swings the needle faster than tilt bound or motors
# allow, however far it is decreased.
EXPECTED_HOLDS = {
    StepOutcome.NO_MOTION_REQUESTED,
    StepOutcome.HOLD_TIP_LEAVES_TROCAR,
    StepOutcome.HOLD_STEP_TOO_LARGE,
    StepOutcome.HOLD_MOTOR_SPEED,
}


def _registered(q: np.ndarray, lam: float) -> np.ndarray:
    tip, base = WORKSPACE.needle_points(q)
    return np.array(rcm_point(lam, tip, base))


def _rotation(rho: tuple[float, float, float]) -> np.ndarray:
    angle = math.sqrt(sum(r * r for r in rho))
    if angle == 0.0:
        return np.eye(3)
    k = np.array(rho) / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


@given(q=reachable_joint_vectors(margin=0.1), lam=st.floats(0.2, 1.0), motion=motions)
def test_moved_steps_keep_the_needle_through_the_rcm(
    q: np.ndarray, lam: float, motion: NeedleMotion
) -> None:
    x_rcm = _registered(q, lam)
    result = PROPOSED.step(q, motion, x_rcm, lam, DT)
    if not result.moved:
        assert result.outcome in EXPECTED_HOLDS, result.outcome
        np.testing.assert_array_equal(result.joint_targets, q)
        assert not np.any(result.motor_speeds_m_s)
        assert result.lambda_ratio == lam
        return
    assert np.all(result.motor_speeds_m_s <= MAX_MOTOR_SPEEDS * (1 + 1e-12))
    assert _path_excess(q, result.joint_targets, x_rcm, samples=5) <= 1.5 * EPS
    tip, base = WORKSPACE.needle_points(result.joint_targets)
    assert rcm_line_error(x_rcm, tip, base) <= EPS
    assert result.rcm_error_end_m <= EPS
    assert result.rcm_error_mid_m <= EPS
    # The RCM sits at the tracked lambda on the new needle, within the Newton tolerance.
    assert rcm_deviation(x_rcm, result.lambda_ratio, tip, base) <= EPS
    # Motors arrive together at the end of the loop.
    motors_now = NOMINAL.transmission.motors_from_joints(q)
    np.testing.assert_allclose(
        result.motor_speeds_m_s * DT, np.abs(result.motor_targets_m - motors_now), atol=1e-15
    )


@given(q=reachable_joint_vectors(margin=0.1), lam=st.floats(0.2, 1.0), rotation=rotations)
def test_pivot_rotates_the_needle_about_the_rcm(q: np.ndarray, lam: float, rotation: float) -> None:
    x_rcm = _registered(q, lam)
    tip0, base0 = WORKSPACE.needle_points(q)
    rho = (0.0, rotation, 0.0)
    result = PROPOSED.step(q, NeedleMotion((0.0, 0.0, 0.0), rho), x_rcm, lam, DT)
    if rotation == 0.0:
        assert result.outcome is StepOutcome.NO_MOTION_REQUESTED
        return
    assert result.moved
    tip, base = WORKSPACE.needle_points(result.joint_targets)
    scale = result.applied_fraction
    expected_rotation = _rotation((0.0, rotation * scale, 0.0))
    np.testing.assert_allclose(tip - x_rcm, expected_rotation @ (tip0 - x_rcm), atol=EPS)
    np.testing.assert_allclose(base - x_rcm, expected_rotation @ (base0 - x_rcm), atol=EPS)
    assert result.lambda_ratio == lam


@given(
    q=reachable_joint_vectors(margin=0.1), lam=st.floats(0.3, 0.9), depth=st.floats(-15e-6, 15e-6)
)
def test_lambda_follows_insertion(q: np.ndarray, lam: float, depth: float) -> None:
    """Moving the tip along the needle by ``depth`` (positive = deeper) lowers lambda by depth/L."""
    x_rcm = _registered(q, lam)
    tip, base = WORKSPACE.needle_points(q)
    inward = (tip - base) / np.linalg.norm(tip - base)
    result = PROPOSED.step(q, NeedleMotion(tuple(depth * inward), (0.0, 0.0, 0.0)), x_rcm, lam, DT)
    if depth == 0.0:
        return
    assert result.moved
    expected = lam - result.applied_fraction * depth / NOMINAL.needle_length_m
    assert result.lambda_ratio == pytest.approx(expected, abs=1e-12)
    new_tip, new_base = WORKSPACE.needle_points(result.joint_targets)
    assert lambda_of_projection(x_rcm, new_tip, new_base) == pytest.approx(expected, abs=EPS / 0.03)
    np.testing.assert_allclose(new_tip - tip, result.applied_fraction * depth * inward, atol=EPS)


def test_a_millimetre_of_insertion_on_the_exact_plant() -> None:
    q = NOMINAL.home_q
    lam = 0.8
    x_rcm = _registered(q, lam)
    tip0, base0 = WORKSPACE.needle_points(q)
    inward = (tip0 - base0) / np.linalg.norm(tip0 - base0)
    for _ in range(100):
        result = PROPOSED.step(
            q, NeedleMotion(tuple(10e-6 * inward), (0.0, 0.0, 0.0)), x_rcm, lam, DT
        )
        assert result.outcome is StepOutcome.MOVED
        q, lam = result.joint_targets, result.lambda_ratio
    assert lam == pytest.approx(0.8 - 1e-3 / 0.03, abs=1e-9)
    tip, base = WORKSPACE.needle_points(q)
    np.testing.assert_allclose(tip - tip0, 1e-3 * inward, atol=EPS)
    assert rcm_deviation(x_rcm, lam, tip, base) <= EPS


@pytest.mark.parametrize("lam", [1.0, 0.8, 0.6])
def test_reference_method_completes_and_keeps_its_residuals(lam: float) -> None:
    """The reference (SPEC §3 as printed) pivots the measured needle about its own RCM point:
    on an exact plant it completes, and the Newton residual of every loop stays in the pose."""
    result = run_ideal_pivot(PivotSpec(lambda_ratio=lam, speed_deg_s=12.0, method="reference"))
    assert result.completed
    assert EPS < result.worst_rcm_error_end_m < 10 * EPS
    assert result.worst_rcm_deviation_m < 50 * EPS


@pytest.mark.parametrize("lam", [1.0, 0.8, 0.6])
def test_paper_pivot_completes_within_one_micrometre(lam: float) -> None:
    """30 deg at 12 deg/s (paper §IV-A) on the exact plant: e_rcm <= 1 um at ends and midpoints."""
    result = run_ideal_pivot(PivotSpec(lambda_ratio=lam, speed_deg_s=12.0, method="proposed"))
    assert result.completed, result
    assert result.swept_deg >= 29.4
    assert result.worst_rcm_error_end_m <= EPS
    assert result.worst_rcm_error_mid_m <= EPS
    assert result.worst_rcm_deviation_m <= EPS
    assert result.final_lambda == lam


def test_the_paper_method_is_the_proposed_one_without_the_benchs_additions() -> None:
    """SPEC §3: ``method = paper`` keeps the step-size decrease, the online Vmax reset and every
    stop, and drops only the bounded deviation correction, the motor-speed planning and the
    per-loop tilt bound."""
    paper, proposed = SupervisorParams.for_method("paper"), SupervisorParams.for_method("proposed")
    assert paper.controller.step_size_decrease
    assert paper.controller.max_correction_m == 0.0  # no correction of the measured deviation
    assert paper.controller.motor_speed_fraction == 1.0  # the full unloaded speed, unplanned
    assert paper.controller.max_step_tilt_rad >= math.pi / 2  # no tilt bound a step can reach
    assert paper.deviation == proposed.deviation  # Vmax reset at kappa eps, e-stop at eps
    assert paper.following == proposed.following and paper.encoders == proposed.encoders
    assert (paper.deviation.vmax_reset, paper.deviation.deviation_estop) == (True, True)
    with pytest.raises(ConfigError, match="method"):
        SupervisorParams.for_method("paperish")


@pytest.mark.parametrize("lam", [1.0, 0.8, 0.6])
def test_the_paper_method_completes_and_keeps_what_a_loop_leaves(lam: float) -> None:
    """Without the bounded correction, each loop's Newton residual (up to eps1 = 1 um) stays in
    the pose, as in the reference, bounded by the mid-step check on each step's excess."""
    paper = run_ideal_pivot(PivotSpec(lambda_ratio=lam, speed_deg_s=12.0, method="paper"))
    assert paper.completed
    assert paper.worst_rcm_error_end_m < 10 * EPS
    assert paper.worst_rcm_deviation_m < 50 * EPS


def test_pivot_about_x_completes_too() -> None:
    result = run_ideal_pivot(PivotSpec(lambda_ratio=0.8, axis="x"))
    assert result.completed
    assert result.worst_rcm_error_mid_m <= EPS


TILTED = np.array([0.003, 0.2, -0.002, -0.15, 0.008])


LOOSE_TILT = RcmControllerParams(max_step_tilt_rad=math.radians(5.0))
SLOW_LOOP_S = 1.0  # 3 degrees in a second: slow enough for every motor


def _path_excess(q: np.ndarray, q_new: np.ndarray, x_rcm: np.ndarray, samples: int = 21) -> float:
    """Largest e_rcm along the motor-linear path in excess of the straight line between its
    end values: what a step adds to the deviation, computed independently of the controller."""
    motors, motors_new = (NOMINAL.transmission.motors_from_joints(v) for v in (q, q_new))
    errors = [
        rcm_line_error(
            x_rcm,
            *WORKSPACE.needle_points(
                NOMINAL.transmission.joints_from_motors(motors + s * (motors_new - motors))
            ),
        )
        for s in np.linspace(0.0, 1.0, samples)
    ]
    return max(
        e - (errors[0] + s * (errors[-1] - errors[0]))
        for e, s in zip(errors, np.linspace(0.0, 1.0, samples), strict=True)
    )


def test_large_step_is_halved_by_the_proposed_method_only() -> None:
    """3 deg in one step from a tilted pose: the mid-step error exceeds eps2 unless halved."""
    q = TILTED
    lam = 0.6
    x_rcm = _registered(q, lam)
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(3.0), 0.0))
    proposed = RcmController(NOMINAL, LOOSE_TILT).step(q, motion, x_rcm, lam, SLOW_LOOP_S)
    reference = RcmController(
        NOMINAL, RcmControllerParams.reference_method(max_step_tilt_rad=math.radians(5.0))
    ).step(q, motion, x_rcm, lam, SLOW_LOOP_S)
    assert proposed.outcome is StepOutcome.MOVED_REDUCED
    assert proposed.halvings >= 1
    assert proposed.applied_fraction == 0.5**proposed.halvings
    assert proposed.rcm_error_mid_m <= EPS
    assert _path_excess(q, proposed.joint_targets, x_rcm) <= EPS
    assert reference.outcome is StepOutcome.MOVED
    assert reference.applied_fraction == 1.0
    assert reference.rcm_error_mid_m > EPS
    assert _path_excess(q, reference.joint_targets, x_rcm) > EPS


def test_step_faster_than_the_motors_is_scaled_down_by_the_proposed_method() -> None:
    q = NOMINAL.home_q
    x_rcm = _registered(q, 1.0)
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(0.5), 0.0))  # 33 deg/s
    unloaded = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])
    max_speeds = unloaded * RcmControllerParams().motor_speed_fraction
    proposed = RcmController(NOMINAL).step(q, motion, x_rcm, 1.0, DT)
    assert proposed.outcome is StepOutcome.MOVED_REDUCED
    assert 0.0 < proposed.applied_fraction < 1.0
    assert np.all(proposed.motor_speeds_m_s <= max_speeds * (1 + 1e-12))
    assert np.max(proposed.motor_speeds_m_s / max_speeds) > 0.95, "scaled to the limit, not below"
    assert not proposed.motor_speed_saturated
    max_speeds = unloaded  # the reference asks for up to the full unloaded speed
    reference = REFERENCE.step(q, motion, x_rcm, 1.0, DT)
    assert reference.outcome is StepOutcome.MOVED
    assert reference.motor_speed_saturated
    np.testing.assert_array_less(reference.motor_speeds_m_s, max_speeds * (1 + 1e-12))


def test_midstep_deviation_that_halving_cannot_fix_holds() -> None:
    q = TILTED
    x_rcm = _registered(q, 0.6)
    controller = RcmController(
        NOMINAL, RcmControllerParams(max_halvings=0, max_step_tilt_rad=math.radians(5.0))
    )
    result = controller.step(
        q, NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(3.0), 0.0)), x_rcm, 0.6, SLOW_LOOP_S
    )
    assert result.outcome is StepOutcome.HOLD_MIDSTEP_DEVIATION
    assert result.rcm_error_mid_m > EPS
    np.testing.assert_array_equal(result.joint_targets, q)
    assert not np.any(result.motor_speeds_m_s)


def _pivot_into_limit(q: np.ndarray, lam: float = 1.0):
    x_rcm = _registered(q, lam)
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(0.18), 0.0))
    return PROPOSED.step(q, motion, x_rcm, lam, DT)


def test_step_across_a_joint_limit_is_refused_and_nothing_moves() -> None:
    q = np.array([-0.012, NOMINAL.joint_upper[1] - 1e-4, 0.0, 0.0, 0.005])
    result = _pivot_into_limit(q)
    assert result.outcome is StepOutcome.HOLD_JOINT_LIMIT
    np.testing.assert_array_equal(result.joint_targets, q)
    np.testing.assert_array_equal(
        result.motor_targets_m, NOMINAL.transmission.motors_from_joints(q)
    )
    assert not np.any(result.motor_speeds_m_s)
    assert result.applied_fraction == 0.0


def test_step_across_a_motor_stroke_is_refused_and_nothing_moves() -> None:
    q = np.array([0.0, math.atan(0.01499 / NOMINAL.transmission.unit_spacing_m), 0.0, 0.0, 0.005])
    result = _pivot_into_limit(q)
    assert result.outcome is StepOutcome.HOLD_MOTOR_LIMIT
    np.testing.assert_array_equal(result.joint_targets, q)
    assert not np.any(result.motor_speeds_m_s)


def test_slider_limit_refuses_deeper_insertion() -> None:
    q = np.array([0.0, 0.0, 0.0, 0.0, NOMINAL.joint_upper[4] - 1e-6])
    x_rcm = _registered(q, 0.5)
    result = PROPOSED.step(q, NeedleMotion((0.0, 0.0, -10e-6), (0.0, 0.0, 0.0)), x_rcm, 0.5, DT)
    assert result.outcome is StepOutcome.HOLD_JOINT_LIMIT


def test_tip_cannot_be_withdrawn_through_the_trocar_in_rcm_mode() -> None:
    q = NOMINAL.home_q
    lam = 1.0 - 50e-6 / NOMINAL.needle_length_m  # tip 50 um inside the eye
    x_rcm = _registered(q, lam)
    result = PROPOSED.step(q, NeedleMotion((0.0, 0.0, 100e-6), (0.0, 0.0, 0.0)), x_rcm, lam, DT)
    assert result.outcome is StepOutcome.HOLD_TIP_LEAVES_TROCAR
    assert not np.any(result.motor_speeds_m_s)


def test_insertion_beyond_the_operative_segment_is_refused() -> None:
    q = NOMINAL.home_q
    lam = 50e-6 / NOMINAL.needle_length_m  # RCM 50 um in front of the needle base
    x_rcm = _registered(q, lam)
    result = PROPOSED.step(q, NeedleMotion((0.0, 0.0, -100e-6), (0.0, 0.0, 0.0)), x_rcm, lam, DT)
    assert result.outcome is StepOutcome.HOLD_BEYOND_OPERATIVE_SEGMENT


def test_at_lambda_one_only_straight_insertion_moves() -> None:
    q = NOMINAL.home_q
    x_rcm = _registered(q, 1.0)
    inserted = PROPOSED.step(q, NeedleMotion((0.0, 0.0, -10e-6), (0.0, 0.0, 0.0)), x_rcm, 1.0, DT)
    assert inserted.outcome is StepOutcome.MOVED
    assert inserted.lambda_ratio == pytest.approx(1.0 - 10e-6 / NOMINAL.needle_length_m)
    for controller in (PROPOSED, REFERENCE):
        sideways = controller.step(
            q, NeedleMotion((10e-6, 0.0, 0.0), (0.0, 0.0, 0.0)), x_rcm, 1.0, DT
        )
        # With the RCM at the tip, a lateral tip move would swing the needle by 90 degrees.
        assert sideways.outcome is StepOutcome.HOLD_STEP_TOO_LARGE
        assert not np.any(sideways.motor_speeds_m_s)


def test_translation_near_the_rcm_is_halved_to_a_bounded_tilt() -> None:
    q = NOMINAL.home_q
    lam = 1.0 - 300e-6 / NOMINAL.needle_length_m  # tip 0.3 mm inside: 15 um sideways = 2.9 deg
    x_rcm = _registered(q, lam)
    motion = NeedleMotion((15e-6, 0.0, 0.0), (0.0, 0.0, 0.0))
    proposed = PROPOSED.step(q, motion, x_rcm, lam, DT)
    assert proposed.outcome is StepOutcome.MOVED_REDUCED
    tip, base = WORKSPACE.needle_points(proposed.joint_targets)
    tilt = math.degrees(math.acos(float((base - tip) @ np.array([0.0, 0.0, 1.0])) / 0.03))
    assert 0.0 < tilt <= 1.0
    assert REFERENCE.step(q, motion, x_rcm, lam, DT).outcome is StepOutcome.HOLD_STEP_TOO_LARGE


@pytest.mark.parametrize(
    "case",
    ["nan_q", "inf_rcm", "nan_motion", "lambda_above_one", "lambda_nan", "zero_dt", "short_q"],
)
def test_bad_input_holds_without_non_finite_commands(case: str) -> None:
    q = NOMINAL.home_q
    x_rcm = _registered(q, 0.8)
    lam, dt = 0.8, DT
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, 0.001, 0.0))
    if case == "nan_q":
        q = q.copy()
        q[2] = math.nan
    elif case == "inf_rcm":
        x_rcm = np.array([0.0, math.inf, 0.0])
    elif case == "nan_motion":
        motion = NeedleMotion((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    elif case == "lambda_above_one":
        lam = 1.2
    elif case == "lambda_nan":
        lam = math.nan
    elif case == "zero_dt":
        dt = 0.0
    elif case == "short_q":
        q = q[:4]
    result = PROPOSED.step(q, motion, x_rcm, lam, dt)
    assert result.outcome is StepOutcome.HOLD_BAD_INPUT
    assert not np.any(result.motor_speeds_m_s)
    assert np.all(np.isfinite(result.motor_speeds_m_s))
    if result.motor_targets_m is not None:
        assert np.all(np.isfinite(result.motor_targets_m))


def test_newton_that_cannot_converge_holds() -> None:
    q = NOMINAL.home_q
    x_rcm = _registered(q, 0.8)
    strict = RcmController(
        NOMINAL, RcmControllerParams(tip_tolerance_m=1e-15, max_newton_iterations=1)
    )
    result = strict.step(q, NeedleMotion((0.0, 0.0, 0.0), (0.0, 0.003, 0.0)), x_rcm, 0.8, DT)
    assert result.outcome is StepOutcome.HOLD_IK_NOT_CONVERGED
    assert result.target_error_m > 1e-15
    assert not np.any(result.motor_speeds_m_s)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("tip_tolerance_m", 0.0),
        ("rcm_tolerance_m", -1.0),
        ("max_newton_iterations", 0),
        ("max_halvings", 31),
        ("min_lambda", 1.5),
        ("step_size_decrease", "yes"),
        ("max_step_tilt_rad", 0.0),
    ],
)
def test_controller_params_validate_their_fields(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        RcmControllerParams(**{field: value})  # type: ignore[arg-type]


def _offset_pose(q: np.ndarray, lateral_m: float) -> np.ndarray:
    """The joints of the same needle shifted sideways by ``lateral_m`` (a plant that lagged)."""
    return q + np.array([lateral_m, 0.0, 0.0, 0.0, 0.0])


def test_measured_deviation_is_corrected_gradually_and_never_freezes() -> None:
    """A plant left 50 um off the RCM: each loop corrects at most max_correction_m, pivots on."""
    lam = 0.8
    x_rcm = _registered(NOMINAL.home_q, lam)
    q = _offset_pose(NOMINAL.home_q, 50e-6)
    limit = PROPOSED.params.max_correction_m
    # 6 deg/s: within every motor's speed, so no step is scaled down and each corrects fully.
    pivot = NeedleMotion((0.0, 0.0, 0.0), (0.0, math.radians(0.09), 0.0))
    deviation = rcm_deviation(x_rcm, lam, *WORKSPACE.needle_points(q))
    assert deviation == pytest.approx(50e-6, rel=1e-6)
    for _ in range(8):
        result = PROPOSED.step(q, pivot, x_rcm, lam, DT)
        assert result.outcome is StepOutcome.MOVED
        q = result.joint_targets
        new_deviation = rcm_deviation(x_rcm, lam, *WORKSPACE.needle_points(q))
        assert new_deviation >= deviation - limit - EPS
        assert new_deviation <= max(deviation - limit, 0.0) + EPS
        deviation = new_deviation
    assert deviation <= EPS


def test_lambda_inconsistent_with_the_pose_moves_no_more_than_the_correction_bound() -> None:
    """x_rcm registered at lambda 0.8 but 0.6 passed: a 6 mm disagreement, never a 6 mm jump."""
    q = NOMINAL.home_q
    x_rcm = _registered(q, 0.8)
    tip, _ = WORKSPACE.needle_points(q)
    result = PROPOSED.step(q, NeedleMotion((0.0, 0.0, 0.0), (0.0, 1e-4, 0.0)), x_rcm, 0.6, DT)
    assert result.moved
    new_tip, _ = WORKSPACE.needle_points(result.joint_targets)
    assert np.linalg.norm(new_tip - tip) <= PROPOSED.params.max_correction_m + 10e-6


@pytest.mark.parametrize(
    "motion",
    [
        NeedleMotion((0.0, 0.0, 0.0), (0.0, 2 * math.pi + 0.01, 0.0)),
        NeedleMotion((0.0, 0.0, 0.0), (1e154, 0.0, 0.0)),
        NeedleMotion((0.0, 0.0, 0.0), (1e300, 1e300, 0.0)),
        NeedleMotion((2.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        NeedleMotion((0.0, 0.0), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
        NeedleMotion(("a", 0.0, 0.0), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
        NeedleMotion((True, 0.0, 0.0), (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
        None,
    ],
)
def test_corrupt_motion_requests_hold_without_raising(motion: NeedleMotion | None) -> None:
    q = NOMINAL.home_q
    result = PROPOSED.step(q, motion, _registered(q, 0.8), 0.8, DT)  # type: ignore[arg-type]
    assert result.outcome is StepOutcome.HOLD_BAD_INPUT
    assert not np.any(result.motor_speeds_m_s)


@pytest.mark.parametrize(
    ("q", "x_rcm", "lam", "dt"),
    [
        ("home", [0.0, 0.0, -0.1], 0.8, DT),
        (None, [0.0, 0.0, -0.1], 0.8, DT),
        ([0.0] * 5, "centre", 0.8, DT),
        ([0.0] * 5, [0.0, 0.0, -0.1], True, DT),
        ([0.0] * 5, [0.0, 0.0, -0.1], 0.8, 1e-300),
        ([0.0] * 5, [0.0, 0.0, -0.1], 0.8, "15 ms"),
    ],
)
def test_non_numeric_inputs_hold_without_raising(
    q: object, x_rcm: object, lam: object, dt: object
) -> None:
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, 1e-3, 0.0))
    result = PROPOSED.step(q, motion, x_rcm, lam, dt)  # type: ignore[arg-type]
    assert result.outcome is StepOutcome.HOLD_BAD_INPUT
    assert not np.any(result.motor_speeds_m_s)


def test_numpy_scalars_are_accepted() -> None:
    q = NOMINAL.home_q
    x_rcm = _registered(q, 0.8)
    motion = NeedleMotion((0.0, 0.0, 0.0), (0.0, np.float32(1e-3), 0.0))
    result = PROPOSED.step(q, motion, x_rcm, np.float64(0.8), np.float32(DT))
    assert result.outcome is StepOutcome.MOVED


@given(
    q=reachable_joint_vectors(margin=0.1),
    lam=st.floats(-0.2, 1.2) | st.just(math.nan),
    motion=motions,
    scale=st.sampled_from([0.0, 1e-3, 0.5, 1.0, 1.5, math.nan]),
    dt=st.sampled_from([DT, 1e-5, math.inf, math.nan]),
)
def test_the_supervisors_array_entry_is_the_public_step_with_its_checks(
    q: np.ndarray, lam: float, motion: NeedleMotion, scale: float, dt: float
) -> None:
    """step_arrays skips only the conversions: its outcome, motor command, lambda and fraction
    are the public step's, a bad lambda, loop period or speed scale holding as bad input."""
    x_rcm = _registered(q, min(max(lam, 0.2), 1.0) if math.isfinite(lam) else 0.8)
    public = PROPOSED.step(q, motion, x_rcm, lam, dt, scale)
    move = PROPOSED.step_arrays(
        q,
        x_rcm,
        lam,
        dt,
        scale,
        np.array(motion.tip_translation_m),
        np.array(motion.pivot_rotation_rad),
    )
    in_range = 0.0 < scale <= 1.0 and 0.0 <= lam <= 1.0 and DT <= dt < math.inf
    assert (public.outcome is StepOutcome.HOLD_BAD_INPUT) is not in_range
    assert move.outcome is public.outcome
    assert move.lambda_ratio == public.lambda_ratio or math.isnan(lam)
    assert move.applied_fraction == public.applied_fraction
    np.testing.assert_array_equal(move.motor_speeds_m_s, public.motor_speeds_m_s)
    if public.outcome.moved:
        np.testing.assert_array_equal(move.motor_targets_m, public.motor_targets_m)


@pytest.mark.parametrize(
    "q, x_rcm",
    [
        (np.full(5, math.nan), np.zeros(3)),
        (np.zeros(5), np.array([0.0, math.inf, 0.0])),
    ],
)
def test_the_array_entry_holds_on_non_finite_joints_or_rcm_point(
    q: np.ndarray, x_rcm: np.ndarray
) -> None:
    move = PROPOSED.step_arrays(q, x_rcm, 0.8, DT, 1.0, np.array([1e-6, 0, 0.0]), np.zeros(3))
    assert move.outcome is StepOutcome.HOLD_BAD_INPUT
    assert not move.motor_speeds_m_s.any()
