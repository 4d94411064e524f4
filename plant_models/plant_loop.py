"""One control loop of the plant, integrated in servo sub-steps by compiled code.

Each sub-step: the true geometry's needle points and Jacobian at the motors' joints, the trocar
point moved by the eye, the trocar contact and its loads through Jᵀ and the transmission, the
servo's drive, the motors' response. The true RCM deviation (trocar point to true needle axis) is
taken at every sub-step. The encoder sample the next loop reads is interpolated at exactly its
latency before the loop's end, so that neither depends on the sub-step rate.

The kernel composes the models' own compiled kernels (:mod:`piezo_motor`, :mod:`servo`,
:mod:`trocar`, :mod:`eye_motion`, and safety_core's chain and transmission); it is a pure step
function ``(state, loop input, constants) -> (state, outputs)``. The loop's random draws (step
noise, stick spikes) come in as inputs, drawn by the caller from the run's generators.
"""

from __future__ import annotations

import math

import numpy as np

from plant_models.eye_motion import eye_offset_into, eye_rotation_step
from plant_models.piezo_motor import motor_velocity_kernel
from plant_models.servo import servo_drive_kernel
from plant_models.trocar import (
    FORCE,
    MOMENT,
    OFFSET,
    SPIKE_FORCE,
    contact_into,
    motor_loads_into,
)
from safety_core.chain_kinematics import needle_points_and_jacobian_into
from safety_core.compiled import kernel
from safety_core.transmission import joints_from_motors_into

# Layout of the state vector: five motor positions, the time, the last axial position of the
# trocar along the needle (NaN before the first sub-step), the eye's rotation vector.
MOTORS, TIME, ALONG, EYE_ROTATION = slice(0, 5), 5, 6, slice(7, 10)
STATE_SIZE = 10
# Layout of the loop's timing input.
PERIOD, SUBSTEPS, SAMPLE_AT, SPIKE_FROM, SPIKE_UNTIL = range(5)


@kernel
def plant_loop_kernel(
    state: np.ndarray,
    targets_m: np.ndarray,
    speeds_m_s: np.ndarray,
    speed_factors: np.ndarray,
    forced_velocity_m_s: np.ndarray,
    timing: np.ndarray,
    chain_joints: np.ndarray,
    chain_needle: np.ndarray,
    unit_spacing_m: float,
    motor_table: np.ndarray,
    motor_constants: np.ndarray,
    trocar_constants: np.ndarray,
    trocar_geometry: np.ndarray,
    eye_table: np.ndarray,
    eye_jerk: np.ndarray,
    eye_rotation_constants: np.ndarray,
    servo_gain_per_s: float,
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Run one loop's command; returns (state, worst true deviation, last |F|, sample).

    ``trocar_geometry`` is (2, 3): the trocar's rest point and the cannula's rest axis (unit,
    out of the eye); the eye's centre lies its radius inside along that axis.
    ``sample`` is the five motor positions at the sample time and that time (NaN if the sample
    time did not fall in this loop). ``forced_velocity_m_s`` overrides a motor's velocity
    whatever it is driven and loaded with (a fault: a runaway or slipping motor), NaN for none.
    """
    substeps, sample_at, dt, closing = _substep_timing(timing, servo_gain_per_s)
    motors, time_s, previous_along, rotation = _unpack_state(state)
    sample = np.full(6, np.nan)
    worst = 0.0
    force_norm = 0.0
    rest, rest_axis = trocar_geometry[0], trocar_geometry[1]
    radius = eye_rotation_constants[0]
    n = chain_joints.shape[0]
    q, frames, points, jacobian, trocar, cannula_axis, eye_torque, vectors, torques, loads = (
        _scratch(n)
    )
    for _ in range(substeps):
        joints_from_motors_into(motors, unit_spacing_m, q)
        needle_points_and_jacobian_into(q, chain_joints, chain_needle, frames, points, jacobian)
        # The trocar and the cannula turn with the eye (small rotation vector about its centre,
        # which lies `radius` inside along the cannula's rest axis), and breathe with it.
        eye_offset_into(time_s, eye_table, eye_jerk, trocar)
        wx, wy, wz = rotation[0], rotation[1], rotation[2]
        cx, cy, cz = rest_axis[0], rest_axis[1], rest_axis[2]
        turned_x, turned_y, turned_z = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        trocar[0] += rest[0] + radius * turned_x
        trocar[1] += rest[1] + radius * turned_y
        trocar[2] += rest[2] + radius * turned_z
        cannula_x, cannula_y, cannula_z = cx + turned_x, cy + turned_y, cz + turned_z
        norm = math.sqrt(cannula_x**2 + cannula_y**2 + cannula_z**2)
        cannula_axis[0], cannula_axis[1], cannula_axis[2] = (
            cannula_x / norm,
            cannula_y / norm,
            cannula_z / norm,
        )
        ax = points[1, 0] - points[0, 0]
        ay = points[1, 1] - points[0, 1]
        az = points[1, 2] - points[0, 2]
        length = math.sqrt(ax * ax + ay * ay + az * az)
        along = (
            (trocar[0] - points[0, 0]) * ax
            + (trocar[1] - points[0, 1]) * ay
            + (trocar[2] - points[0, 2]) * az
        ) / length
        axial = 0.0 if math.isnan(previous_along) else (along - previous_along) / dt
        previous_along = along
        spiking = timing[SPIKE_FROM] <= time_s < timing[SPIKE_UNTIL]
        spike = trocar_constants[SPIKE_FORCE] if spiking else 0.0
        inside, fraction, half = contact_into(
            points, trocar, axial, spike, trocar_constants, cannula_axis, True, vectors
        )
        # The true deviation: the physical trocar point's distance from the true needle axis,
        # on every sub-step, in contact or not.
        worst = max(
            worst,
            math.sqrt(vectors[OFFSET, 0] ** 2 + vectors[OFFSET, 1] ** 2 + vectors[OFFSET, 2] ** 2),
        )
        if inside:
            motor_loads_into(
                jacobian, motors, unit_spacing_m, fraction, half, vectors, torques, loads
            )
            # The eye takes the opposite of the trocar force (at the trocar, `radius` out from
            # its centre) and of the cannula's moment.
            arm_x, arm_y, arm_z = trocar[0] - rest[0], trocar[1] - rest[1], trocar[2] - rest[2]
            arm_x += radius * cx
            arm_y += radius * cy
            arm_z += radius * cz
            fx, fy, fz = -vectors[FORCE, 0], -vectors[FORCE, 1], -vectors[FORCE, 2]
            eye_torque[0] = arm_y * fz - arm_z * fy - vectors[MOMENT, 0]
            eye_torque[1] = arm_z * fx - arm_x * fz - vectors[MOMENT, 1]
            eye_torque[2] = arm_x * fy - arm_y * fx - vectors[MOMENT, 2]
        else:
            loads[:] = 0.0
            eye_torque[:] = 0.0
        eye_rotation_step(rotation, eye_torque, dt, eye_rotation_constants)
        force_norm = math.sqrt(
            vectors[FORCE, 0] ** 2 + vectors[FORCE, 1] ** 2 + vectors[FORCE, 2] ** 2
        )
        started = time_s
        time_s += dt
        sampling = started <= sample_at <= time_s
        share = (sample_at - started) / dt
        for i in range(n):
            drive = servo_drive_kernel(targets_m[i], motors[i], speeds_m_s[i], closing)
            velocity = motor_velocity_kernel(
                drive, loads[i], speed_factors[i], motor_table[i], motor_constants
            )
            if not math.isnan(forced_velocity_m_s[i]):
                velocity = forced_velocity_m_s[i]
            if sampling:
                # Taken exactly `latency` before the next loop, interpolated in the sub-step.
                sample[i] = motors[i] + share * velocity * dt
            motors[i] += velocity * dt
        if sampling:
            sample[5] = sample_at
    return _state(motors, time_s, previous_along, rotation), worst, force_norm, sample


@kernel
def _substep_timing(timing: np.ndarray, servo_gain_per_s: float) -> tuple:
    """(sub-steps, sample time, sub-step length, the servo's closing rate per second)."""
    substeps = int(timing[SUBSTEPS])
    dt = timing[PERIOD] / substeps
    closing = (1.0 - math.exp(-servo_gain_per_s * dt)) / dt
    return substeps, timing[SAMPLE_AT], dt, closing


@kernel
def _scratch(n: int) -> tuple:
    """Scratch, allocated once per loop so that the sub-steps themselves allocate nothing:
    joints, frames, needle points, Jacobian, trocar point, cannula axis, eye torque, contact
    vectors, joint torques, motor loads."""
    return (
        np.empty(n),
        np.empty((n, 6)),
        np.empty((2, 3)),
        np.empty((6, n)),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty((4, 3)),
        np.empty(n),
        np.empty(n),
    )


@kernel
def _unpack_state(state: np.ndarray) -> tuple:
    """The plant's state at the start of the loop: motor positions and eye rotation (copies,
    advanced in place by the sub-steps), time, and the trocar's last place along the needle."""
    return state[MOTORS].copy(), state[TIME], state[ALONG], state[EYE_ROTATION].copy()


@kernel
def _state(motors: np.ndarray, time_s: float, along: float, eye_rotation: np.ndarray) -> np.ndarray:
    """The plant's state at the end of the loop, as the next loop takes it."""
    out = np.empty(STATE_SIZE)
    out[MOTORS] = motors
    out[TIME] = time_s
    out[ALONG] = along
    out[EYE_ROTATION] = eye_rotation
    return out
