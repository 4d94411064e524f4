"""The Pinocchio model against an independent closed form, its Jacobian, rank and conditioning."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_models.true_geometry import perturbed_description
from safety_core.chain_kinematics import needle_points_and_jacobian
from safety_core.kinematics import RobotModel
from safety_core.robot_description import RobotDescription
from safety_core.validation import ConfigError
from tests.strategies import NOMINAL, joint_vectors, reachable_joint_vectors

# The bound on cond(J) we promise over the whole joint box of the nominal robot; the measured
# worst case over a 9^5 grid of the joint box is 129 (J mixes m/m and m/rad columns).
CONDITION_BOUND = 150.0


def _rotation(axis: tuple[float, ...], angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix, written out independently of Pinocchio."""
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


def closed_form_needle_points(
    description: RobotDescription, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Tip and base by chaining the description's joint offsets and motions by hand."""
    rotation = np.eye(3)
    position = np.zeros(3)
    for joint, value in zip(description.joints, q, strict=True):
        position = position + rotation @ np.asarray(joint.origin_m)
        if joint.kind == "prismatic":
            position = position + rotation @ (value * np.asarray(joint.axis))
        else:
            rotation = rotation @ _rotation(joint.axis, value)
    tip = position + rotation @ np.asarray(description.needle.tip_m)
    base = position + rotation @ np.asarray(description.needle.base_m)
    return tip, base


def test_home_pose_points_the_needle_straight_down() -> None:
    tip, base = NOMINAL.create_workspace().needle_points(NOMINAL.home_q)
    direction = (tip - base) / np.linalg.norm(tip - base)
    np.testing.assert_allclose(direction, [0.0, 0.0, -1.0], atol=1e-12)
    assert np.linalg.norm(tip - base) == pytest.approx(0.030, abs=1e-12)


@given(q=joint_vectors())
def test_forward_kinematics_matches_closed_form(q: np.ndarray) -> None:
    tip, base = NOMINAL.create_workspace().needle_points(q)
    expected_tip, expected_base = closed_form_needle_points(NOMINAL.description, q)
    np.testing.assert_allclose(tip, expected_tip, atol=1e-12)
    np.testing.assert_allclose(base, expected_base, atol=1e-12)


@given(q=joint_vectors())
def test_needle_length_is_constant(q: np.ndarray) -> None:
    tip, base = NOMINAL.create_workspace().needle_points(q)
    assert np.linalg.norm(tip - base) == pytest.approx(NOMINAL.needle_length_m, abs=1e-12)


@given(q=joint_vectors(margin=0.01))
def test_stacked_jacobian_matches_finite_differences(q: np.ndarray) -> None:
    workspace = NOMINAL.create_workspace()
    jac = workspace.stacked_jacobian(q)
    step = 1e-7
    numeric = np.empty((6, 5))
    for column in range(5):
        dq = np.zeros(5)
        dq[column] = step
        tip_plus, base_plus = workspace.needle_points(q + dq)
        tip_minus, base_minus = workspace.needle_points(q - dq)
        numeric[:3, column] = (tip_plus - tip_minus) / (2 * step)
        numeric[3:, column] = (base_plus - base_minus) / (2 * step)
    np.testing.assert_allclose(jac, numeric, atol=1e-8)


@given(q=joint_vectors())
def test_points_and_jacobian_agree_with_separate_calls(q: np.ndarray) -> None:
    workspace = NOMINAL.create_workspace()
    tip, base, jac = workspace.needle_points_and_jacobian(q)
    tip2, base2 = workspace.needle_points(q)
    np.testing.assert_array_equal(tip, tip2)
    np.testing.assert_array_equal(base, base2)
    assert jac.shape == (6, 5)


@given(q=joint_vectors())
def test_jacobian_has_rank_five_and_bounded_condition(q: np.ndarray) -> None:
    jac = NOMINAL.create_workspace().stacked_jacobian(q)
    singular = np.linalg.svd(jac, compute_uv=False)
    assert singular[-1] > 1e-3, f"near-singular at q={q}: {singular}"
    assert singular[0] / singular[-1] < CONDITION_BOUND


def test_condition_number_bounded_over_joint_box() -> None:
    """A 7^5 grid over the joint box, corners included: no singularity anywhere (SPEC §1)."""
    workspace = NOMINAL.create_workspace()
    axes = [
        np.linspace(lo, hi, 7)
        for lo, hi in zip(NOMINAL.joint_lower, NOMINAL.joint_upper, strict=True)
    ]
    worst = 0.0
    for q in itertools.product(*axes):
        singular = np.linalg.svd(workspace.stacked_jacobian(np.array(q)), compute_uv=False)
        assert singular[-1] > 1e-3
        worst = max(worst, singular[0] / singular[-1])
    assert worst < CONDITION_BOUND, f"worst condition number {worst:.1f}"


@given(q=reachable_joint_vectors())
def test_reachable_poses_keep_the_needle_below_the_robot(q: np.ndarray) -> None:
    tip, base = NOMINAL.create_workspace().needle_points(q)
    assert tip[2] < base[2], "the needle must point into the eye (down) in every reachable pose"


def test_workspaces_are_independent() -> None:
    model = RobotModel.nominal()
    first, second = model.create_workspace(), model.create_workspace()
    q_a = model.home_q
    q_b = q_a + np.array([0.002, 0.1, -0.001, 0.05, 0.003])
    tip_a, _ = first.needle_points(q_a)
    second.needle_points(q_b)
    tip_a_again, _ = first.needle_points(q_a)
    np.testing.assert_array_equal(tip_a, tip_a_again)


def test_model_limits_are_read_only() -> None:
    with pytest.raises(ValueError):
        NOMINAL.joint_lower[0] = 1.0


def _unit_axes() -> st.SearchStrategy[tuple[float, float, float]]:
    return (
        st.tuples(*(st.floats(-1.0, 1.0) for _ in range(3)))
        .filter(lambda v: math.dist(v, (0.0, 0.0, 0.0)) > 0.2)
        .map(lambda v: tuple(float(c) / math.dist(v, (0.0, 0.0, 0.0)) for c in v))
    )


@given(
    q=joint_vectors(),
    seed=st.integers(0, 2**32 - 1),
    axes=st.lists(_unit_axes(), min_size=5, max_size=5),
)
def test_compiled_chain_kernel_matches_pinocchio(
    q: np.ndarray, seed: int, axes: list[tuple[float, float, float]]
) -> None:
    """The compiled chain kernel the plant and the solver use is the Pinocchio model: on the
    nominal chain, on perturbed geometries and on chains with arbitrary (unaligned) axes."""
    description = perturbed_description(NOMINAL.description, np.random.default_rng(seed), 1e-3)
    for candidate in (
        NOMINAL.description,
        description,
        dataclasses.replace(
            description,
            joints=tuple(
                dataclasses.replace(j, axis=a)
                for j, a in zip(description.joints, axes, strict=True)
            ),
        ),
    ):
        try:
            model = RobotModel(candidate)
        except ConfigError:
            continue  # an arbitrary axis set may be singular at home; the model refuses it
        tip, base, jacobian = model.create_workspace().needle_points_and_jacobian(q)
        fast_tip, fast_base, fast_jacobian = needle_points_and_jacobian(q, model.chain)
        np.testing.assert_allclose(fast_tip, tip, rtol=0, atol=1e-15)
        np.testing.assert_allclose(fast_base, base, rtol=0, atol=1e-15)
        np.testing.assert_allclose(fast_jacobian, jacobian, rtol=0, atol=1e-14)
