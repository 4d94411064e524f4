"""Eye motion: the trocar point moves with breathing and heartbeat, and with the eye's rotation.

Breathing at 0.2-0.3 Hz with 50-100 um amplitude and the heartbeat at about 1.2 Hz with
10-20 um (SPEC §6 [lit]); each run draws its frequencies, amplitudes, phases and directions from
its rng within those ranges. A fault may add a sudden jerk (a step of the trocar point at a given
time).

The eye also **rotates** under the load the needle puts on the trocar: the cannula is a cylinder
fixed in the sclera, so pivoting the needle tilts it and the eye takes the cannula's moment (and
the trocar force, at the eye's radius); the orbit, or ex vivo the eye holder, resists with a
rotational stiffness and damping [assumed]. The trocar point and the cannula's axis turn with
the eye, away from the robot's registered RCM: a deviation the encoders cannot see, which is how
the paper explains its robot's 0.39 mm against the < 0.1 mm the kinematics promise (Fig. 11,
"distortion of tissue ... during needle pivoting"). :func:`eye_rotation_step` is a pure step of
the rotation vector (small angles, overdamped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel
from safety_core.validation import ConfigError, require_non_negative


@dataclass(frozen=True, kw_only=True, slots=True)
class EyeMotionParams:
    breathing_hz: tuple[float, float] = (0.2, 0.3)
    breathing_amplitude_m: tuple[float, float] = (50.0e-6, 100.0e-6)
    heartbeat_hz: tuple[float, float] = (1.1, 1.3)
    heartbeat_amplitude_m: tuple[float, float] = (10.0e-6, 20.0e-6)
    scale: float = 1.0
    """1 for the literature amplitudes, 0 for an eye that does not breathe (ex vivo)."""
    radius_m: float = 12.0e-3
    """Eye radius: the trocar's lever about the eye's centre (human and pig eyes about 12 mm)."""
    rotational_stiffness_n_m_per_rad: float = 5.0e-3
    """The orbit's (or the holder's) resistance to rotating the eye [assumed: of the order of the
    passive extraocular stiffness]."""
    rotational_damping_n_m_s_per_rad: float = 2.0e-4
    """Sets how fast the eye settles under a load: about 10 ms with the sclera spring [assumed]."""

    def __post_init__(self) -> None:
        for name in (
            "breathing_hz",
            "breathing_amplitude_m",
            "heartbeat_hz",
            "heartbeat_amplitude_m",
        ):
            low, high = getattr(self, name)
            require_non_negative(f"{name}[0]", low)
            if high < low:
                raise ConfigError(name, f"must be (low, high) with low <= high, got {low, high}")
        require_non_negative("scale", self.scale)
        require_non_negative("radius_m", self.radius_m)
        require_non_negative(
            "rotational_stiffness_n_m_per_rad", self.rotational_stiffness_n_m_per_rad
        )
        if self.rotational_damping_n_m_s_per_rad <= 0.0:
            raise ConfigError("rotational_damping_n_m_s_per_rad", "must be > 0")

    def rotation_constants(self) -> np.ndarray:
        """RADIUS, STIFFNESS, DAMPING, as :func:`eye_rotation_step` takes them."""
        return np.array(
            [
                self.radius_m,
                self.rotational_stiffness_n_m_per_rad,
                self.rotational_damping_n_m_s_per_rad,
            ]
        )


def _unit(rng: np.random.Generator) -> np.ndarray:
    vector = rng.standard_normal(3)
    return vector / np.linalg.norm(vector)


@dataclass(frozen=True, slots=True)
class EyeMotion:
    """One run's eye motion: two sinusoids in random directions (and an optional jerk)."""

    components: tuple[tuple[float, float, float, np.ndarray], ...]
    """(frequency Hz, amplitude m, phase rad, unit direction) per component."""
    jerk_time_s: float = math.inf
    jerk_m: np.ndarray | None = None

    @classmethod
    def sample(cls, params: EyeMotionParams, rng: np.random.Generator) -> EyeMotion:
        components = []
        for band, amplitude in (
            (params.breathing_hz, params.breathing_amplitude_m),
            (params.heartbeat_hz, params.heartbeat_amplitude_m),
        ):
            components.append(
                (
                    float(rng.uniform(*band)),
                    float(rng.uniform(*amplitude)) * params.scale,
                    float(rng.uniform(0.0, 2.0 * math.pi)),
                    _unit(rng),
                )
            )
        return cls(tuple(components))

    def with_jerk(self, time_s: float, displacement_m: np.ndarray) -> EyeMotion:
        return EyeMotion(self.components, time_s, np.asarray(displacement_m, dtype=float))

    @property
    def table(self) -> np.ndarray:
        """(components, 6) rows of frequency, amplitude, phase, direction; for the kernel."""
        return np.array([[f, a, p, *d] for f, a, p, d in self.components], dtype=float)

    @property
    def jerk(self) -> np.ndarray:
        """(4,) the jerk's time and displacement (never, zero without one); for the kernel."""
        displacement = np.zeros(3) if self.jerk_m is None else self.jerk_m
        return np.array([self.jerk_time_s, *displacement], dtype=float)

    def offset_m(self, time_s: float) -> np.ndarray:
        """Displacement of the trocar point from its rest position at ``time_s``."""
        offset = np.empty(3)
        eye_offset_into(float(time_s), self.table, self.jerk, offset)
        return offset


@kernel
def eye_offset_into(time_s: float, table: np.ndarray, jerk: np.ndarray, offset: np.ndarray) -> None:
    """:meth:`EyeMotion.offset_m` compiled, from :attr:`EyeMotion.table` and ``jerk``."""
    offset[:] = 0.0
    for k in range(table.shape[0]):
        frequency, amplitude, phase = table[k, 0], table[k, 1], table[k, 2]
        wave = amplitude * math.sin(2.0 * math.pi * frequency * time_s + phase)
        for r in range(3):
            offset[r] += wave * table[k, 3 + r]
    if time_s >= jerk[0]:
        for r in range(3):
            offset[r] += jerk[1 + r]


RADIUS, STIFFNESS, DAMPING = range(3)


@kernel
def eye_rotation_step(
    rotation: np.ndarray, load_torque_n_m: np.ndarray, dt_s: float, constants: np.ndarray
) -> None:
    """Advance the eye's small rotation vector (rad, about its centre) in place by ``dt_s``
    under ``load_torque_n_m``: ``c dθ/dt = τ - k θ``, with the eye's own stiffness implicit."""
    gain = dt_s / constants[DAMPING]
    relax = 1.0 / (1.0 + gain * constants[STIFFNESS])
    for r in range(3):
        rotation[r] = (rotation[r] + gain * load_torque_n_m[r]) * relax
