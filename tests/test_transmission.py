"""The motor <-> joint transmission of eq. 1-2: round trips and Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given

from safety_core.transmission import Transmission
from safety_core.validation import ConfigError
from tests.strategies import NOMINAL, joint_vectors, motor_vectors

TRANSMISSION = NOMINAL.transmission


def test_eq_1_2_on_a_known_point() -> None:
    d = TRANSMISSION.unit_spacing_m
    motors = np.array([0.001, 0.001 + d, -0.002, -0.002 - d, 0.004])
    q = TRANSMISSION.joints_from_motors(motors)
    np.testing.assert_allclose(q, [0.001, math.pi / 4, -0.002, -math.pi / 4, 0.004], atol=1e-15)


@given(motors=motor_vectors())
def test_motor_joint_motor_round_trip(motors: np.ndarray) -> None:
    back = TRANSMISSION.motors_from_joints(TRANSMISSION.joints_from_motors(motors))
    np.testing.assert_allclose(back, motors, atol=1e-15)


@given(q=joint_vectors())
def test_joint_motor_joint_round_trip(q: np.ndarray) -> None:
    back = TRANSMISSION.joints_from_motors(TRANSMISSION.motors_from_joints(q))
    np.testing.assert_allclose(back, q, atol=1e-13)


@given(motors=motor_vectors(margin=0.01))
def test_joint_jacobian_matches_finite_differences(motors: np.ndarray) -> None:
    step = 1e-8
    numeric = np.empty((5, 5))
    for column in range(5):
        dl = np.zeros(5)
        dl[column] = step
        numeric[:, column] = (
            TRANSMISSION.joints_from_motors(motors + dl)
            - TRANSMISSION.joints_from_motors(motors - dl)
        ) / (2 * step)
    np.testing.assert_allclose(TRANSMISSION.joint_jacobian(motors), numeric, rtol=1e-6, atol=1e-6)


@given(q=joint_vectors())
def test_motor_jacobian_is_the_inverse_of_the_joint_jacobian(q: np.ndarray) -> None:
    motors = TRANSMISSION.motors_from_joints(q)
    product = TRANSMISSION.motor_jacobian(q) @ TRANSMISSION.joint_jacobian(motors)
    np.testing.assert_allclose(product, np.eye(5), atol=1e-9)


def test_spacing_must_be_positive() -> None:
    with pytest.raises(ConfigError, match="unit_spacing_m"):
        Transmission(unit_spacing_m=0.0)
