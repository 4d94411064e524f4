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

from safety_core.transmission import Transmission
from safety_core.validation import ConfigError, require_non_negative


@dataclass(frozen=True, kw_only=True, slots=True)
class TrocarParams:
    enabled: bool = True
    lateral_stiffness_n_per_m: float = 100.0
    """100 mN/mm, mid-range of 50-200 mN/mm."""
    axial_coulomb_n: float = 0.02
    axial_static_n: float = 0.035
    stick_speed_m_s: float = 20.0e-6
    """Below this sliding speed the drag is static friction (regularised)."""
    spike_rate_hz: float = 1.0
    spike_force_n: float = 0.03
    spike_duration_s: float = 0.05
    tilt_stiffness_n_m_per_rad: float = 1.5e-3
    """The sclera resists tilting the cannula: 0.1 N at each end of a 4 mm cannula for a 15-degree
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs twenty times more on arrays this small)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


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
    axis = base - tip
    length = math.sqrt(float(axis @ axis))
    unit = axis / length
    along = float((trocar - tip) @ unit)
    nearest = tip + along * unit
    offset = trocar - nearest
    fraction = along / length
    # The cannula holds the needle over its length: contact while any of it is in the cannula
    # (at lambda = 1 the tip sits at the trocar and must not flicker in and out).
    reach = 0.5 * params.cannula_length_m / length
    inside = params.enabled and -reach < fraction <= 1.0
    if not inside:
        return TrocarContact(False, fraction, offset, np.zeros(3))
    lateral = params.lateral_stiffness_n_per_m * offset
    # Regularised below the stick speed, spikes included, so that a numerically noisy axial
    # speed near rest cannot chatter the full force back and forth.
    ramp = min(1.0, abs(axial_speed_m_s) / params.stick_speed_m_s)
    if ramp >= 1.0:
        magnitude = params.axial_coulomb_n + spike_n
    else:
        magnitude = (params.axial_static_n + spike_n) * ramp
    drag = -math.copysign(magnitude, axial_speed_m_s) if axial_speed_m_s else 0.0
    # Deeper = towards the tip = -unit; the drag opposes the sliding.
    force = lateral + drag * (-unit)
    couple = np.zeros(3)
    if cannula_axis is not None and params.tilt_stiffness_n_m_per_rad > 0.0:
        # Restoring moment k * phi about c x u; a couple of +-F half a cannula either side.
        normal = _cross(cannula_axis, unit)
        sine = math.sqrt(float(normal @ normal))
        if sine > 1e-12:
            tilt = math.atan2(sine, float(cannula_axis @ unit))
            moment = -params.tilt_stiffness_n_m_per_rad * tilt * normal / sine
            couple = _cross(moment, unit) / params.cannula_length_m
    half = 0.5 * params.cannula_length_m / length
    return TrocarContact(True, fraction, offset, force, couple, half)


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

    def point_jacobian(fraction: float) -> np.ndarray:
        s = min(1.0, max(0.0, fraction))
        return (1.0 - s) * stacked_jacobian[:3] + s * stacked_jacobian[3:]

    s = contact.fraction_from_tip
    joint_torques = point_jacobian(s).T @ contact.force_n
    if contact.couple_half_fraction:
        half = contact.couple_half_fraction
        joint_torques += (point_jacobian(s + half) - point_jacobian(s - half)).T @ (
            contact.couple_force_n
        )
    return transmission.joint_jacobian(motors_m).T @ joint_torques
