"""Optical encoders: 0.05 um quantisation, noise and sample latency (SPEC §1, §6).

A reading is the motor's true position some ``latency_s`` ago, plus Gaussian noise, rounded to
the encoder's resolution, and stamped with the time it was taken.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel
from safety_core.validation import require_non_negative, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class EncoderParams:
    resolution_m: float = 0.05e-6
    """[paper]"""
    noise_m: float = 0.02e-6
    latency_s: float = 0.5e-3
    """The sample the host reads was taken this long before the loop starts [assumed]."""

    def __post_init__(self) -> None:
        require_positive("resolution_m", self.resolution_m)
        require_non_negative("noise_m", self.noise_m)
        require_non_negative("latency_s", self.latency_s)


def encoder_readings(
    true_positions_m: np.ndarray, rng: np.random.Generator, params: EncoderParams
) -> np.ndarray:
    """Quantised, noisy readings of ``true_positions_m`` (the positions at sample time)."""
    true = np.asarray(true_positions_m, dtype=float)
    readings = rng.standard_normal(true.shape)
    quantise_into(true, params.noise_m, params.resolution_m, readings)
    return readings


@kernel
def quantise_into(
    true_positions_m: np.ndarray, noise_m: float, resolution_m: float, normal_draws: np.ndarray
) -> None:
    """In place on standard normal draws: each true position plus ``noise_m`` times its draw,
    rounded to whole counts of ``resolution_m`` (half to even, as ``np.round``)."""
    for i in range(normal_draws.shape[0]):
        noisy = true_positions_m[i] + noise_m * normal_draws[i]
        normal_draws[i] = np.rint(noisy / resolution_m) * resolution_m
