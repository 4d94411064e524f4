"""Stick-slip piezo motors: speed under load, step noise, slip, asymmetry, guide friction.

The five motors are simulated together as a bank (arrays of five). A motor advances by
stick-slip steps; its speed falls linearly with the load opposing it and is zero at stall
(SPEC §6), varies from step to step (``step_noise``), differs by direction (``asymmetry``) and
from unit to unit (sampled once per run). Guide friction of Stribeck shape adds to the opposing
load while moving. A load beyond the holding force (1.1 x stall [lit]) makes the motor slip
backwards, driven or not.

The physics is in numba-compiled kernels (``*_kernel``), which the closed-loop plant runs at
servo rate; the array functions here wrap them. :func:`motor_step` is a pure step function
``(positions, drive, load, dt, factors, bank) -> (positions, velocities)``: the servo decides
the wanted velocity ``drive``, the motor delivers what its load allows; ``factors`` are this
loop's step-noise draws (:func:`step_noise_factors`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel
from safety_core.robot_description import RobotDescription
from safety_core.validation import require_in_range, require_non_negative, require_positive

MOTORS = 5


@dataclass(frozen=True, kw_only=True, slots=True)
class PiezoMotorParams:
    """Nominal motor behaviour and its spread [assumed/lit, SPEC §6]."""

    step_noise: float = 0.07
    """Relative step-to-step variation of the step size (5-10 % [lit])."""
    step_rate_hz: float = 10_000.0
    """Stick-slip steps per second at full speed (sets how step noise averages over a loop)."""
    backward_ratio: float = 0.85
    """Backward speed relative to forward: the direction asymmetry (10-20 % in stick-slip
    drives, whose stick and slip phases are not symmetric [lit/assumed])."""
    unit_spread: float = 0.03
    """Relative unit-to-unit spread (1 sigma) of speed, stall force and asymmetry."""
    slip_speed_m_s_per_n: float = 5.0e-3
    """Backward slip speed per newton of load beyond the holding force."""
    coulomb_friction_n: float = 0.30
    """Guide friction while sliding: 20 % of the 1.5 N stall force, the preloaded crossed-roller
    guides and the carried stages together [assumed]. Calibrated (issue 4): with it and the
    asymmetry, a motor delivers 80 % of its unloaded speed forward and 68 % backward, so the
    paper's reference method leaves the RCM by several mm at 12 deg/s (5.5 mm in the paper)
    and not at all at 6 deg/s; see benchmarks/paper_reproduction.py."""
    static_friction_n: float = 0.35
    stribeck_speed_m_s: float = 0.5e-3
    viscous_friction_n_s_m: float = 2.0

    def __post_init__(self) -> None:
        require_in_range("step_noise", self.step_noise, 0.0, 0.5)
        require_positive("step_rate_hz", self.step_rate_hz)
        require_in_range("backward_ratio", self.backward_ratio, 0.1, 1.0)
        require_in_range("unit_spread", self.unit_spread, 0.0, 0.3)
        require_non_negative("slip_speed_m_s_per_n", self.slip_speed_m_s_per_n)
        require_non_negative("coulomb_friction_n", self.coulomb_friction_n)
        require_non_negative("static_friction_n", self.static_friction_n)
        require_positive("stribeck_speed_m_s", self.stribeck_speed_m_s)
        require_non_negative("viscous_friction_n_s_m", self.viscous_friction_n_s_m)

    def constants(self) -> np.ndarray:
        """The friction and slip constants as the kernels take them (COULOMB, ... SLIP_RATE)."""
        return np.array(
            [
                self.coulomb_friction_n,
                self.static_friction_n,
                self.stribeck_speed_m_s,
                self.viscous_friction_n_s_m,
                self.slip_speed_m_s_per_n,
            ]
        )


@dataclass(frozen=True, slots=True)
class MotorBank:
    """The five motors of one run: nominal data with this unit's variation applied."""

    unloaded_speed_m_s: np.ndarray
    stall_force_n: np.ndarray
    holding_force_n: np.ndarray
    backward_ratio: np.ndarray
    params: PiezoMotorParams

    @property
    def table(self) -> np.ndarray:
        """(5, 4) per motor: UNLOADED, BACKWARD, STALL, HOLDING, as the kernels take it."""
        return np.column_stack(
            [self.unloaded_speed_m_s, self.backward_ratio, self.stall_force_n, self.holding_force_n]
        )

    @classmethod
    def sample(
        cls, description: RobotDescription, params: PiezoMotorParams, rng: np.random.Generator
    ) -> MotorBank:
        """This run's motors: the description's nominal values, each varied by unit_spread."""
        spread = params.unit_spread

        def varied(values: np.ndarray) -> np.ndarray:
            return values * np.clip(1.0 + spread * rng.standard_normal(MOTORS), 0.5, 1.5)

        speed = np.array([m.unloaded_speed_m_s for m in description.motors])
        stall = np.array([m.stall_force_n for m in description.motors])
        holding = np.array([m.holding_force_ratio for m in description.motors]) * stall
        stall_varied = varied(stall)
        return cls(
            unloaded_speed_m_s=varied(speed),
            stall_force_n=stall_varied,
            holding_force_n=holding * stall_varied / stall,
            backward_ratio=np.clip(varied(np.full(MOTORS, params.backward_ratio)), 0.1, 1.0),
            params=params,
        )

    @classmethod
    def nominal(cls, description: RobotDescription, params: PiezoMotorParams) -> MotorBank:
        """The motors without unit-to-unit variation."""
        stall = np.array([m.stall_force_n for m in description.motors])
        return cls(
            unloaded_speed_m_s=np.array([m.unloaded_speed_m_s for m in description.motors]),
            stall_force_n=stall,
            holding_force_n=np.array([m.holding_force_ratio for m in description.motors]) * stall,
            backward_ratio=np.full(MOTORS, params.backward_ratio),
            params=params,
        )


# Column layout of :attr:`MotorBank.table` and :meth:`PiezoMotorParams.constants`, what the
# compiled kernels take (numba cannot take the dataclasses).
UNLOADED, BACKWARD, STALL, HOLDING = range(4)
COULOMB, STATIC, STRIBECK, VISCOUS, SLIP_RATE = range(5)


@kernel
def friction_kernel(speed_m_s: float, constants: np.ndarray) -> float:
    """Stribeck guide friction at ``speed_m_s`` (magnitude; zero at rest)."""
    if speed_m_s <= 0.0:
        return 0.0
    ratio = speed_m_s / constants[STRIBECK]
    return (
        constants[COULOMB]
        + (constants[STATIC] - constants[COULOMB]) * math.exp(-ratio * ratio)
        + constants[VISCOUS] * speed_m_s
    )


@kernel
def available_speed_kernel(
    direction: float, load_n: float, motor: np.ndarray, constants: np.ndarray
) -> float:
    """Top speed of one motor (its ``table`` row) in ``direction`` against ``load_n``."""
    unloaded = motor[UNLOADED] * (1.0 if direction >= 0.0 else motor[BACKWARD])
    opposing = max(0.0, -direction * load_n)
    friction = friction_kernel(unloaded, constants)
    return unloaded * min(1.0, max(0.0, 1.0 - (opposing + friction) / motor[STALL]))


@kernel
def motor_velocity_kernel(
    drive_m_s: float, load_n: float, speed_factor: float, motor: np.ndarray, constants: np.ndarray
) -> float:
    """The velocity one motor (its ``table`` row) achieves asked for ``drive_m_s``."""
    direction = 1.0 if drive_m_s > 0.0 else (-1.0 if drive_m_s < 0.0 else 0.0)
    top = available_speed_kernel(direction, load_n, motor, constants)
    velocity = direction * min(abs(drive_m_s), top * speed_factor)
    excess = abs(load_n) - motor[HOLDING]
    if excess > 0.0:
        # A slipping motor goes with the load; driven the same way it may still step faster.
        slip = math.copysign(excess * constants[SLIP_RATE], load_n)
        same_way = velocity != 0.0 and (slip > 0.0) == (velocity > 0.0)
        if not (same_way and abs(velocity) > abs(slip)):
            velocity = slip
    return velocity


def friction_force_n(velocity_m_s: np.ndarray, params: PiezoMotorParams) -> np.ndarray:
    """Stribeck guide friction opposing motion (magnitude; zero at rest)."""
    constants = params.constants()
    return np.array([friction_kernel(abs(float(v)), constants) for v in velocity_m_s])


def available_speed_m_s(direction: np.ndarray, load_n: np.ndarray, bank: MotorBank) -> np.ndarray:
    """Top speed in ``direction`` (+1/-1) against axial ``load_n`` (positive along +axis).

    The load opposing the motion (plus guide friction at speed) slows the motor linearly to
    zero at stall; a load helping the motion does not speed the steps up.
    """
    constants = bank.params.constants()
    return np.array(
        [
            available_speed_kernel(float(d), float(f), bank.table[i], constants)
            for i, (d, f) in enumerate(zip(direction, load_n, strict=True))
        ]
    )


def step_noise_factors(
    speeds_m_s: np.ndarray, duration_s: float, rng: np.random.Generator, bank: MotorBank
) -> np.ndarray:
    """Speed factors for the steps each motor takes over ``duration_s`` at ``speeds_m_s``.

    The step-to-step variation averages over the steps taken, so its relative spread is
    ``step_noise / sqrt(steps)``. Drawn once per control loop, so that the sample path does not
    depend on how finely the servo sub-steps are integrated.
    """
    factors = rng.standard_normal(MOTORS)
    speeds = np.asarray(speeds_m_s, dtype=float)
    step_noise_into(
        speeds,
        bank.unloaded_speed_m_s,
        bank.params.step_rate_hz,
        duration_s,
        bank.params.step_noise,
        factors,
    )
    return factors


@kernel
def step_noise_into(
    speeds_m_s: np.ndarray,
    unloaded_speed_m_s: np.ndarray,
    step_rate_hz: float,
    duration_s: float,
    step_noise: float,
    normal_draws: np.ndarray,
) -> None:
    """:func:`step_noise_factors`' arithmetic, in place on its standard normal draws."""
    for i in range(normal_draws.shape[0]):
        steps = abs(speeds_m_s[i]) / unloaded_speed_m_s[i] * step_rate_hz * duration_s
        steps = steps if steps >= 1.0 or math.isnan(steps) else 1.0  # np.maximum: NaN wins
        factor = 1.0 + step_noise / math.sqrt(steps) * normal_draws[i]
        normal_draws[i] = factor if factor >= 0.0 or math.isnan(factor) else 0.0


def motor_step(
    positions_m: np.ndarray,
    drive_m_s: np.ndarray,
    load_n: np.ndarray,
    dt_s: float,
    speed_factors: np.ndarray,
    bank: MotorBank,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the motors by ``dt_s`` asked to move at ``drive_m_s`` against ``load_n``, their
    steps ``speed_factors`` of nominal (:func:`step_noise_factors`).

    Returns the new positions and the velocities actually achieved.
    """
    table, constants = bank.table, bank.params.constants()
    velocity = np.array(
        [
            motor_velocity_kernel(
                float(drive_m_s[i]), float(load_n[i]), float(speed_factors[i]), table[i], constants
            )
            for i in range(MOTORS)
        ]
    )
    return positions_m + velocity * dt_s, velocity
