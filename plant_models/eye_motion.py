"""Eye motion: the trocar point moves with breathing and heartbeat (SPEC §6 [lit]).

Breathing at 0.2-0.3 Hz with 50-100 um amplitude and the heartbeat at about 1.2 Hz with
10-20 um; each run draws its frequencies, amplitudes, phases and directions from its rng within
those ranges. A fault may add a sudden jerk (a step of the trocar point at a given time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from safety_core.validation import ConfigError, require_non_negative


@dataclass(frozen=True, kw_only=True, slots=True)
class EyeMotionParams:
    breathing_hz: tuple[float, float] = (0.2, 0.3)
    breathing_amplitude_m: tuple[float, float] = (50.0e-6, 100.0e-6)
    heartbeat_hz: tuple[float, float] = (1.1, 1.3)
    heartbeat_amplitude_m: tuple[float, float] = (10.0e-6, 20.0e-6)
    scale: float = 1.0
    """1 for the literature amplitudes, 0 for a still eye."""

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


@njit(cache=True)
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
