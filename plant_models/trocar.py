"""Trocar and sclera: the forces on the needle where it passes through the eye wall (SPEC §6).

The trocar sits in the sclera. Where the needle passes it:

* a **lateral spring**: the needle axis offset from the trocar point by ``d`` is pushed back
  with ``k * d`` (sclera 50-200 mN/mm [assumed]);
* **axial drag**: sliding through the trocar costs a Coulomb force (5-50 mN [assumed]), more
  (static friction) near rest, with occasional stick spikes; the paper attributes its robot's
  0.39 mm deviation to this drag (Fig. 11);
* **tilt resistance**: the trocar is a cannula, not a point; pivoting the needle tilts it in the
  sclera, which pushes back with a couple proportional to the tilt.

The force acts on the needle at the point nearest the trocar and reaches the joints through the
transposed Jacobian of that point and the motors through the transmission, where it slows or
stalls them. No force acts while the tip is outside the eye.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safety_core.compiled import kernel
from safety_core.transmission import Transmission, motor_forces_into
from safety_core.validation import ConfigError, require_non_negative


@dataclass(frozen=True, kw_only=True, slots=True)
class TrocarParams:
    enabled: bool = True
    lateral_stiffness_n_per_m: float = 50.0
    """50 mN/mm, the soft end of 50-200 mN/mm (an ex vivo sclera) [assumed]; calibrated with the
    tilt stiffness and the eye's rotation to the paper's 0.39 mm vessel tracking (issue 4)."""
    axial_coulomb_n: float = 0.02
    axial_static_n: float = 0.035
    stick_speed_m_s: float = 20.0e-6
    """Below this sliding speed the drag is static friction (regularised)."""
    spike_rate_hz: float = 1.0
    spike_force_n: float = 0.03
    spike_duration_s: float = 0.05
    tilt_stiffness_n_m_per_rad: float = 3.0e-3
    """The sclera resists tilting the cannula: 0.13 N at each end of a 4 mm cannula for a 10-degree
    pivot, inside the 10-150 mN tool-sclera forces of the literature [assumed]."""
    cannula_length_m: float = 4.0e-3

    def __post_init__(self) -> None:
        for name in (
            "tilt_stiffness_n_m_per_rad",
            "cannula_length_m",
            "lateral_stiffness_n_per_m",
            "axial_coulomb_n",
            "axial_static_n",
            "spike_rate_hz",
            "spike_force_n",
            "spike_duration_s",
        ):
            require_non_negative(name, getattr(self, name))
        if self.stick_speed_m_s <= 0.0:
            raise ConfigError("stick_speed_m_s", "must be > 0")

    def constants(self) -> np.ndarray:
        """The contact constants as the kernels take them (ENABLED, ... CANNULA)."""
        return np.array(
            [
                1.0 if self.enabled else 0.0,
                self.lateral_stiffness_n_per_m,
                self.axial_coulomb_n,
                self.axial_static_n,
                self.stick_speed_m_s,
                self.spike_force_n,
                self.tilt_stiffness_n_m_per_rad,
                self.cannula_length_m,
            ]
        )


@dataclass(frozen=True, slots=True)
class TrocarContact:
    """Where and how the trocar pushes the needle this instant."""

    inside: bool
    fraction_from_tip: float
    """Contact point along the needle: 0 at the tip, 1 at the base."""
    lateral_offset_m: np.ndarray
    """Trocar point minus the nearest point of the needle axis (perpendicular to it)."""
    force_n: np.ndarray
    """Force on the needle at the contact point (world frame)."""
    couple_force_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The cannula's restoring couple: +this force half a cannula towards the base, minus it
    half a cannula towards the tip."""
    couple_half_fraction: float = 0.0
    """Half the cannula length as a fraction of the needle's operative length."""
    moment_n_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The cannula's restoring moment on the needle (the couple's moment); the eye takes the
    opposite."""


# Layout of :meth:`TrocarParams.constants`, what the compiled kernels take.
ENABLED, LATERAL, COULOMB, STATIC, STICK_SPEED, SPIKE_FORCE, TILT, CANNULA = range(8)


# Rows of the contact's vector buffer.
OFFSET, FORCE, COUPLE, MOMENT = range(4)


@kernel
def contact_into(
    points: np.ndarray,
    trocar: np.ndarray,
    axial_speed_m_s: float,
    spike_n: float,
    constants: np.ndarray,
    cannula_axis: np.ndarray,
    resist_tilt: bool,
    vectors: np.ndarray,
) -> tuple[bool, float, float]:
    """:func:`trocar_contact` compiled: fills ``vectors`` (4, 3) with the lateral offset, the
    force, the couple force and the cannula's restoring moment on the needle (N m), and returns
    (inside, fraction from tip, half cannula fraction). ``points`` is (2, 3): tip and base."""
    tx, ty, tz = points[0, 0], points[0, 1], points[0, 2]
    ax, ay, az = points[1, 0] - tx, points[1, 1] - ty, points[1, 2] - tz
    length = math.sqrt(ax * ax + ay * ay + az * az)
    ux, uy, uz = ax / length, ay / length, az / length
    along = (trocar[0] - tx) * ux + (trocar[1] - ty) * uy + (trocar[2] - tz) * uz
    ox = trocar[0] - (tx + along * ux)
    oy = trocar[1] - (ty + along * uy)
    oz = trocar[2] - (tz + along * uz)
    vectors[:] = 0.0
    vectors[OFFSET, 0], vectors[OFFSET, 1], vectors[OFFSET, 2] = ox, oy, oz
    fraction = along / length
    # The cannula holds the needle over its length: contact while any of it is in the cannula
    # (at lambda = 1 the tip sits at the trocar and must not flicker in and out).
    reach = 0.5 * constants[CANNULA] / length
    if constants[ENABLED] == 0.0 or not (-reach < fraction <= 1.0):
        return False, fraction, 0.0
    # Regularised below the stick speed, spikes included, so that a numerically noisy axial
    # speed near rest cannot chatter the full force back and forth.
    ramp = min(1.0, abs(axial_speed_m_s) / constants[STICK_SPEED])
    if ramp >= 1.0:
        magnitude = constants[COULOMB] + spike_n
    else:
        magnitude = (constants[STATIC] + spike_n) * ramp
    drag = -math.copysign(magnitude, axial_speed_m_s) if axial_speed_m_s != 0.0 else 0.0
    # Deeper = towards the tip = -unit; the drag opposes the sliding.
    k = constants[LATERAL]
    vectors[FORCE, 0] = k * ox - drag * ux
    vectors[FORCE, 1] = k * oy - drag * uy
    vectors[FORCE, 2] = k * oz - drag * uz
    if resist_tilt and constants[TILT] > 0.0:
        # Restoring moment k * phi about c x u; a couple of +-F half a cannula either side.
        cx, cy, cz = cannula_axis[0], cannula_axis[1], cannula_axis[2]
        nx, ny, nz = cy * uz - cz * uy, cz * ux - cx * uz, cx * uy - cy * ux
        sine = math.sqrt(nx * nx + ny * ny + nz * nz)
        if sine > 1e-12:
            tilt = math.atan2(sine, cx * ux + cy * uy + cz * uz)
            scale = -constants[TILT] * tilt / sine / constants[CANNULA]
            mx, my, mz = scale * nx, scale * ny, scale * nz
            vectors[COUPLE, 0] = my * uz - mz * uy
            vectors[COUPLE, 1] = mz * ux - mx * uz
            vectors[COUPLE, 2] = mx * uy - my * ux
            length_c = constants[CANNULA]
            vectors[MOMENT, 0], vectors[MOMENT, 1], vectors[MOMENT, 2] = (
                mx * length_c,
                my * length_c,
                mz * length_c,
            )
    return True, fraction, 0.5 * constants[CANNULA] / length


@kernel
def _add_point_torques(
    torques: np.ndarray,
    stacked_jacobian: np.ndarray,
    fraction: float,
    vectors: np.ndarray,
    row: int,
    sign: float,
) -> None:
    """torques += sign J_p^T F, F = vectors[row], for the needle point ``fraction`` from the tip
    (0) to the base (1): the point's Jacobian interpolates the tip's and the base's."""
    s = min(1.0, max(0.0, fraction))
    for j in range(stacked_jacobian.shape[1]):
        for r in range(3):
            column = (1.0 - s) * stacked_jacobian[r, j] + s * stacked_jacobian[3 + r, j]
            torques[j] += sign * column * vectors[row, r]


@kernel
def motor_loads_into(
    stacked_jacobian: np.ndarray,
    motors_m: np.ndarray,
    unit_spacing_m: float,
    fraction: float,
    half: float,
    vectors: np.ndarray,
    torques: np.ndarray,
    loads: np.ndarray,
) -> None:
    """:func:`motor_loads_n` compiled, for a contact that is inside; ``torques`` is scratch."""
    torques[:] = 0.0
    _add_point_torques(torques, stacked_jacobian, fraction, vectors, FORCE, 1.0)
    if half != 0.0:
        _add_point_torques(torques, stacked_jacobian, fraction + half, vectors, COUPLE, 1.0)
        _add_point_torques(torques, stacked_jacobian, fraction - half, vectors, COUPLE, -1.0)
    motor_forces_into(motors_m, unit_spacing_m, torques, loads)


def trocar_contact(
    tip: np.ndarray,
    base: np.ndarray,
    trocar: np.ndarray,
    axial_speed_m_s: float,
    spike_n: float,
    params: TrocarParams,
    cannula_axis: np.ndarray | None = None,
) -> TrocarContact:
    """The contact for a needle from ``tip`` to ``base`` sliding at ``axial_speed_m_s``
    (positive = deeper) through a trocar at ``trocar``, with a stick spike of ``spike_n``;
    ``cannula_axis`` (unit, tip to base) is the cannula's rest direction, None for no tilt
    resistance."""
    vectors = np.empty((4, 3))
    inside, fraction, half = contact_into(
        np.array([tip, base], dtype=float),
        np.asarray(trocar, dtype=float),
        float(axial_speed_m_s),
        float(spike_n),
        params.constants(),
        np.zeros(3) if cannula_axis is None else np.asarray(cannula_axis, dtype=float),
        cannula_axis is not None,
        vectors,
    )
    return TrocarContact(
        inside, fraction, vectors[OFFSET], vectors[FORCE], vectors[COUPLE], half, vectors[MOMENT]
    )


def motor_loads_n(
    stacked_jacobian: np.ndarray,
    motors_m: np.ndarray,
    contact: TrocarContact,
    transmission: Transmission,
) -> np.ndarray:
    """Axial load on each motor from the trocar force: J_c^T F through the transmission.

    ``stacked_jacobian`` is the 6x5 [J_tip; J_base] at the current joints; the contact point's
    Jacobian interpolates them (points of one rigid body).
    """
    if not contact.inside:
        return np.zeros(5)
    loads = np.empty(5)
    motor_loads_into(
        np.ascontiguousarray(stacked_jacobian, dtype=float),
        np.asarray(motors_m, dtype=float),
        transmission.unit_spacing_m,
        contact.fraction_from_tip,
        contact.couple_half_fraction,
        np.array([contact.lateral_offset_m, contact.force_n, contact.couple_force_n]),
        np.empty(5),
        loads,
    )
    return loads
