"""The plant's models one by one: motors, servo, encoders, true geometry, trocar, eye."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_models.encoder import EncoderParams, encoder_readings
from plant_models.eye_motion import EyeMotion, EyeMotionParams, eye_rotation_step
from plant_models.piezo_motor import (
    MotorBank,
    PiezoMotorParams,
    available_speed_m_s,
    motor_step,
    step_noise_factors,
)
from plant_models.servo import ServoParams, servo_drive
from plant_models.trocar import TrocarParams, motor_loads_n, trocar_contact
from plant_models.true_geometry import perturbed_description, true_model
from safety_core.validation import ConfigError
from tests.strategies import NOMINAL, reachable_joint_vectors

DESCRIPTION = NOMINAL.description
BANK = MotorBank.nominal(DESCRIPTION, PiezoMotorParams())
ONES = np.ones(5)


@given(load=st.floats(0.0, 3.0))
def test_speed_falls_linearly_with_opposing_load_and_is_zero_at_stall(load: float) -> None:
    forward = np.ones(5)
    speed = available_speed_m_s(forward, np.full(5, -load), BANK)
    unloaded = available_speed_m_s(forward, np.zeros(5), BANK)
    assert np.all(speed <= unloaded + 1e-15)
    if load >= BANK.stall_force_n[0]:
        assert np.all(speed == 0.0)
    assert np.all(speed >= 0.0)


def test_helping_load_does_not_speed_the_motor_up_and_backward_is_slower() -> None:
    forward = available_speed_m_s(np.ones(5), np.full(5, 0.5), BANK)
    free = available_speed_m_s(np.ones(5), np.zeros(5), BANK)
    backward = available_speed_m_s(-np.ones(5), np.zeros(5), BANK)
    np.testing.assert_allclose(forward, free)
    # Friction depends a little on speed, hence the tolerance.
    np.testing.assert_allclose(backward, free * PiezoMotorParams().backward_ratio, rtol=1e-2)


def test_load_beyond_holding_force_slips_backwards_even_undriven() -> None:
    load = BANK.holding_force_n * 1.2
    _, velocity = motor_step(np.zeros(5), np.zeros(5), load, 1e-3, ONES, BANK)
    assert np.all(velocity > 0.0), "pushed along +axis, the motor slides along +axis"
    held, _ = motor_step(np.zeros(5), np.zeros(5), BANK.holding_force_n * 0.9, 1e-3, ONES, BANK)
    np.testing.assert_array_equal(held, np.zeros(5))


def test_step_noise_averages_over_the_steps_of_a_loop() -> None:
    rng = np.random.default_rng(0)
    fast = np.array([step_noise_factors(np.full(5, 0.01), 0.015, rng, BANK) for _ in range(4000)])
    slow = np.array([step_noise_factors(np.full(5, 1e-5), 0.015, rng, BANK) for _ in range(4000)])
    assert fast.std() == pytest.approx(0.07 / np.sqrt(150), rel=0.1)
    assert slow.std() == pytest.approx(0.07, rel=0.1), "one step per loop keeps its full noise"


def test_unit_variation_is_seeded() -> None:
    params = PiezoMotorParams()
    first = MotorBank.sample(DESCRIPTION, params, np.random.default_rng(4))
    again = MotorBank.sample(DESCRIPTION, params, np.random.default_rng(4))
    other = MotorBank.sample(DESCRIPTION, params, np.random.default_rng(5))
    np.testing.assert_array_equal(first.unloaded_speed_m_s, again.unloaded_speed_m_s)
    assert not np.array_equal(first.unloaded_speed_m_s, other.unloaded_speed_m_s)
    assert np.all(np.abs(first.unloaded_speed_m_s / 0.01 - 1.0) < 0.2)


def test_servo_travels_at_the_commanded_speed_then_settles() -> None:
    params = ServoParams()
    targets = np.full(5, 100e-6)
    positions = np.zeros(5)
    dt = 1.0 / params.rate_hz
    speed = np.full(5, 100e-6 / 0.015)
    for _ in range(150):  # one 15 ms loop
        drive = servo_drive(targets, positions, speed, dt, params)
        positions, _ = motor_step(positions, drive, np.zeros(5), dt, ONES, BANK)
        assert np.all(np.abs(drive) <= speed + 1e-12)
    # Linear at speed until the error is speed/gain, then exp(-gain t) for the last 2.5 ms.
    lag = speed / params.position_gain_per_s * np.exp(-1.0)
    np.testing.assert_allclose(targets - positions, lag, rtol=0.05)
    for _ in range(100):  # 10 ms more: four time constants
        drive = servo_drive(targets, positions, speed, dt, params)
        positions, _ = motor_step(positions, drive, np.zeros(5), dt, ONES, BANK)
    np.testing.assert_allclose(targets - positions, lag * np.exp(-4.0), rtol=0.05)


def test_servo_discretisation_is_rate_independent_when_unloaded() -> None:
    params = ServoParams()
    results = []
    for rate in (1_000.0, 10_000.0):
        positions, dt = np.zeros(5), 1.0 / rate
        for _ in range(round(0.015 * rate)):
            drive = servo_drive(np.full(5, 1e-6), positions, np.full(5, 1.0), dt, params)
            positions, _ = motor_step(positions, drive, np.zeros(5), dt, ONES, BANK)
        results.append(positions)
    np.testing.assert_allclose(results[0], results[1], rtol=1e-9)


def test_servo_params_must_be_stable() -> None:
    with pytest.raises(ConfigError, match="position_gain_per_s"):
        ServoParams(rate_hz=100.0, position_gain_per_s=400.0)


def test_encoder_quantises_to_its_resolution() -> None:
    params = EncoderParams()
    readings = encoder_readings(np.array([1.23456789e-3] * 5), np.random.default_rng(1), params)
    counts = readings / params.resolution_m
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(readings - 1.23456789e-3) < 0.2e-6)


@given(
    true=st.lists(st.floats(-5e-3, 5e-3), min_size=5, max_size=5),
    seed=st.integers(0, 2**32 - 1),
)
def test_encoder_readings_are_the_noisy_positions_rounded_to_whole_counts(
    true: list[float], seed: int
) -> None:
    """The compiled quantiser gives exactly numpy's: the true position plus the noise times a
    standard normal draw of the encoder stream, rounded half to even to whole counts."""
    params = EncoderParams()
    readings = encoder_readings(np.array(true), np.random.default_rng(seed), params)
    draws = np.random.default_rng(seed).standard_normal(5)
    noisy = np.array(true) + params.noise_m * draws
    np.testing.assert_array_equal(
        readings, np.round(noisy / params.resolution_m) * params.resolution_m
    )


def test_true_geometry_differs_from_nominal_by_manufacturing_error() -> None:
    rng = np.random.default_rng(2)
    perturbed = perturbed_description(DESCRIPTION, rng)
    deltas = np.array(
        [
            np.subtract(p.origin_m, n.origin_m)
            for p, n in zip(perturbed.joints, DESCRIPTION.joints, strict=True)
        ]
    )
    assert 1e-6 < np.std(deltas) < 10e-6
    true = true_model(DESCRIPTION, np.random.default_rng(2))
    tip_true, _ = true.create_workspace().needle_points(NOMINAL.home_q)
    tip_nominal, _ = NOMINAL.create_workspace().needle_points(NOMINAL.home_q)
    assert 0.0 < np.linalg.norm(tip_true - tip_nominal) < 50e-6


def test_trocar_spring_pushes_the_needle_back_and_no_force_outside() -> None:
    params = TrocarParams()
    tip, base = np.array([0.0, 0.0, -0.1]), np.array([0.0, 0.0, -0.07])
    trocar = np.array([0.2e-3, 0.0, -0.09])  # 10 mm up the needle, 0.2 mm to the side
    contact = trocar_contact(tip, base, trocar, 0.0, 0.0, params)
    assert contact.inside
    assert contact.fraction_from_tip == pytest.approx(1.0 / 3.0)
    spring = params.lateral_stiffness_n_per_m * 0.2e-3
    np.testing.assert_allclose(contact.force_n, [spring, 0.0, 0.0], atol=1e-12)
    outside = trocar_contact(tip, base, np.array([0.0, 0.0, -0.11]), 0.0, 0.0, params)
    assert not outside.inside
    np.testing.assert_array_equal(outside.force_n, np.zeros(3))
    deeper = trocar_contact(tip, base, trocar, 1e-3, 0.0, params)
    assert deeper.force_n[2] == pytest.approx(params.axial_coulomb_n), "drag opposes going deeper"


@given(q=reachable_joint_vectors(margin=0.1))
def test_motor_loads_do_the_same_virtual_work_as_the_trocar_force(q: np.ndarray) -> None:
    """loads . dL = F . dp for a small motor displacement dL (J^T through the transmission)."""
    workspace = NOMINAL.create_workspace()
    tip, base = workspace.needle_points(q)
    trocar = tip + 0.4 * (base - tip) + np.array([0.1e-3, -0.05e-3, 0.0])
    contact = trocar_contact(tip, base, trocar, 2e-4, 0.0, TrocarParams())
    motors = NOMINAL.transmission.motors_from_joints(q)
    loads = motor_loads_n(workspace.stacked_jacobian(q), motors, contact, NOMINAL.transmission)
    step = np.array([1e-7, -2e-7, 1.5e-7, 0.5e-7, -1e-7])
    q_moved = NOMINAL.transmission.joints_from_motors(motors + step)
    tip2, base2 = workspace.needle_points(q_moved)
    s = contact.fraction_from_tip
    moved = ((1 - s) * tip2 + s * base2) - ((1 - s) * tip + s * base)
    assert float(loads @ step) == pytest.approx(float(contact.force_n @ moved), rel=1e-4, abs=1e-14)


def test_eye_motion_stays_within_the_literature_amplitudes() -> None:
    eye = EyeMotion.sample(EyeMotionParams(), np.random.default_rng(3))
    offsets = np.array([eye.offset_m(t) for t in np.linspace(0.0, 10.0, 2001)])
    peak = np.max(np.linalg.norm(offsets, axis=1))
    assert 50e-6 <= peak <= 120e-6
    still = EyeMotion.sample(EyeMotionParams(scale=0.0), np.random.default_rng(3))
    assert np.all(still.offset_m(1.234) == 0.0)
    jerked = eye.with_jerk(5.0, np.array([0.0, 0.0, 1e-3]))
    assert jerked.offset_m(5.5)[2] - eye.offset_m(5.5)[2] == pytest.approx(1e-3)


@given(q=reachable_joint_vectors(margin=0.1))
def test_cannula_couple_resists_tilt_and_does_its_virtual_work(q: np.ndarray) -> None:
    workspace = NOMINAL.create_workspace()
    tip, base = workspace.needle_points(q)
    trocar = tip + 0.4 * (base - tip)
    upright = np.array([0.0, 0.0, 1.0])
    params = TrocarParams(lateral_stiffness_n_per_m=0.0, axial_coulomb_n=0.0)
    contact = trocar_contact(tip, base, trocar, 0.0, 0.0, params, cannula_axis=upright)
    unit = (base - tip) / np.linalg.norm(base - tip)
    half = contact.couple_half_fraction * NOMINAL.needle_length_m
    torque = np.cross(half * unit, contact.couple_force_n) * 2.0
    tilt_axis = np.cross(upright, unit)
    if np.linalg.norm(tilt_axis) > 1e-9:
        assert float(torque @ tilt_axis) < 0.0, "the couple turns the needle back upright"
    motors = NOMINAL.transmission.motors_from_joints(q)
    loads = motor_loads_n(workspace.stacked_jacobian(q), motors, contact, NOMINAL.transmission)
    # A small step: the couple's lever is only the cannula, so the first-order agreement needs
    # a motion well below it.
    step = np.array([1e-9, -2e-9, 1.5e-9, 0.5e-9, -1e-9])
    tip2, base2 = workspace.needle_points(NOMINAL.transmission.joints_from_motors(motors + step))
    s, h = contact.fraction_from_tip, contact.couple_half_fraction

    def point(t: np.ndarray, b: np.ndarray, f: float) -> np.ndarray:
        return (1 - f) * t + f * b

    work = float(
        contact.couple_force_n
        @ (
            (point(tip2, base2, s + h) - point(tip, base, s + h))
            - (point(tip2, base2, s - h) - point(tip, base, s - h))
        )
    )
    # The couple itself changes with the pose: agreement to first order in the step.
    assert float(loads @ step) == pytest.approx(work, rel=2e-3, abs=1e-19)


@given(
    torque=st.tuples(*(st.floats(-1e-3, 1e-3) for _ in range(3))).map(np.array),
    dt=st.sampled_from([1e-4, 5e-4, 2e-3]),
)
def test_eye_rotation_settles_where_the_orbit_balances_the_load(
    torque: np.ndarray, dt: float
) -> None:
    constants = EyeMotionParams().rotation_constants()
    rotation = np.zeros(3)
    previous = np.zeros(3)
    for _ in range(round(1.0 / dt)):  # many time constants
        eye_rotation_step(rotation, torque, dt, constants)
        assert np.all(np.abs(rotation) <= np.abs(torque / constants[1]) * (1 + 1e-9) + 1e-15)
        previous = rotation.copy()
    np.testing.assert_allclose(rotation, torque / constants[1], rtol=1e-6, atol=1e-15)
    for _ in range(round(1.0 / dt)):
        eye_rotation_step(rotation, np.zeros(3), dt, constants)
    assert np.all(np.abs(rotation) <= np.abs(previous) * 1e-6 + 1e-15), "unloaded, it returns"
