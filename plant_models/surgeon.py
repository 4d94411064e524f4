"""The operator side of the bench: joystick profiles and the free-hand surgeon (SPEC §6).

**Joystick profiles** produce the master input of :mod:`safety_core.input_shaping`, a 5-tuple
``(vx, vy, vz, wx, wy)``: tip translation speeds in m/s along world x, y, z and pivot rates in
rad/s about world x and y through the RCM (the needle points down, -z). A profile is open loop in
time: ``master(time_s, rng)`` is what the surgeon's hand holds on the joystick at ``time_s``,
whatever the robot did. Before 0 and from ``duration_s`` on the joystick is released (zeros).

* :class:`PivotProfile` — the paper's pivot (section IV-A): hold, pivot to -amplitude/2, pause,
  pivot through the full amplitude at the set rate (the measured sweep), pause, release.
* :class:`VesselTrackingProfile` — slow pivots in both axes along a smooth random path whose rate
  stays below the vessel-tracking bound (6 deg/s), plus cross-axis noise on the translation axes.

Cross-axis noise is Gaussian, drawn from the caller's ``rng`` on every call, with a standard
deviation of ``cross_axis_noise_fraction`` x the axis' full-scale speed
(:class:`~safety_core.input_shaping.SpeedLimits`), clipped at 3 standard deviations. With a
fraction of 0 a profile draws nothing from ``rng``.

**Free-hand surgeon** (:class:`FreeHandSurgeon`) — the human baseline, no robot: the lateral
displacement of the needle at the trocar over time, tremor plus slow voluntary misalignment.

All randomness comes from explicit ``np.random.Generator`` arguments: the same seed gives the
same outputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from safety_core.input_shaping import AXIS_COUNT, ROTATION_AXES, TRANSLATION_AXES, SpeedLimits
from safety_core.validation import (
    ConfigError,
    require_choice,
    require_in_range,
    require_int_in_range,
    require_non_negative,
    require_positive,
    require_vector,
)

PIVOT_AXES = ("x", "y")
_PIVOT_AXIS_INDEX = {"x": ROTATION_AXES[0], "y": ROTATION_AXES[1]}
_NOISE_CLIP_SD = 3.0
_ZERO_MASTER = (0.0,) * AXIS_COUNT


class MasterProfile(Protocol):
    """A joystick profile: the master input at a time, open loop."""

    @property
    def duration_s(self) -> float: ...

    def master(self, time_s: float, rng: np.random.Generator) -> tuple[float, ...]: ...


def _require_time(time_s: float) -> float:
    time = float(time_s)
    if not math.isfinite(time):
        raise ValueError(f"time_s must be finite, got {time_s!r}")
    return time


def _require_band(name: str, value: Sequence[float]) -> tuple[float, float]:
    low, high = require_vector(name, value, 2)
    if low < 0.0 or high <= low:
        raise ConfigError(name, f"must be (low, high) with 0 <= low < high, got {value!r}")
    return low, high


def _cross_axis_noise(
    rng: np.random.Generator,
    fraction: float,
    limits: SpeedLimits,
    axes: Sequence[int],
) -> np.ndarray:
    """Clipped Gaussian noise on ``axes`` (zeros elsewhere), ``fraction`` of full scale."""
    noise = np.zeros(AXIS_COUNT)
    if fraction == 0.0 or not axes:
        return noise
    draws = np.clip(rng.standard_normal(len(axes)), -_NOISE_CLIP_SD, _NOISE_CLIP_SD)
    for draw, axis in zip(draws, axes, strict=True):
        noise[axis] = fraction * limits.vmax(axis) * draw
    return noise


# -- the paper's pivot --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, slots=True)
class PivotProfileParams:
    """The paper's pivot: 30 deg at 12 deg/s about world y [paper]; 0.5 s pauses [assumed]."""

    amplitude_deg: float = 30.0
    """Full sweep, centred on the start pose: from -amplitude/2 to +amplitude/2."""
    rate_deg_s: float = 12.0
    axis: str = "y"
    """Pivot axis through the RCM: "x" (master wx) or "y" (master wy)."""
    settle_s: float = 0.5
    """Hold before the first move and after each move."""
    cross_axis_noise_fraction: float = 0.0
    """Noise on the four other axes, fraction of their full scale; the paper's pivot has none."""
    full_scale: SpeedLimits = field(default_factory=SpeedLimits)

    def __post_init__(self) -> None:
        require_in_range("amplitude_deg", self.amplitude_deg, 0.0, 180.0)
        require_positive("amplitude_deg", self.amplitude_deg)
        require_positive("rate_deg_s", self.rate_deg_s)
        require_choice("axis", self.axis, PIVOT_AXES)
        require_non_negative("settle_s", self.settle_s)
        require_in_range("cross_axis_noise_fraction", self.cross_axis_noise_fraction, 0.0, 1.0)
        if not isinstance(self.full_scale, SpeedLimits):
            raise ConfigError("full_scale", "must be a SpeedLimits")


class PivotProfile:
    """The paper's pivot, open loop in time.

    Phases: hold ``settle_s``; pivot at -rate from 0 to -amplitude/2; hold ``settle_s``; pivot at
    +rate through the full amplitude to +amplitude/2 (the measured sweep,
    :attr:`sweep_interval_s`); hold ``settle_s``; release. Intervals are half-open ``[start,
    end)``.
    """

    __slots__ = ("_axis", "_boundaries", "_noise_axes", "_rate", "params")

    def __init__(self, params: PivotProfileParams | None = None) -> None:
        self.params = params or PivotProfileParams()
        p = self.params
        self._rate = math.radians(p.rate_deg_s)
        self._axis = _PIVOT_AXIS_INDEX[p.axis]
        self._noise_axes = tuple(a for a in range(AXIS_COUNT) if a != self._axis)
        half_s = 0.5 * p.amplitude_deg / p.rate_deg_s
        full_s = p.amplitude_deg / p.rate_deg_s
        t0 = p.settle_s
        t1 = t0 + half_s
        t2 = t1 + p.settle_s
        t3 = t2 + full_s
        self._boundaries = (t0, t1, t2, t3, t3 + p.settle_s)

    @property
    def duration_s(self) -> float:
        return self._boundaries[4]

    @property
    def sweep_interval_s(self) -> tuple[float, float]:
        """``(start, end)`` of the measured sweep from -amplitude/2 to +amplitude/2."""
        return self._boundaries[2], self._boundaries[3]

    @property
    def axis_index(self) -> int:
        """Index of the pivot axis in the master 5-tuple (3: wx, 4: wy)."""
        return self._axis

    def pivot_rate_rad_s(self, time_s: float) -> float:
        """The commanded pivot rate at ``time_s``, without noise."""
        t = _require_time(time_s)
        t0, t1, t2, t3, _ = self._boundaries
        if t0 <= t < t1:
            return -self._rate
        if t2 <= t < t3:
            return self._rate
        return 0.0

    def angle_rad(self, time_s: float) -> float:
        """The commanded pivot angle at ``time_s`` (integral of the rate from the start pose)."""
        t = _require_time(time_s)
        t0, t1, t2, t3, _ = self._boundaries
        angle = -self._rate * (min(max(t, t0), t1) - t0)
        return angle + self._rate * (min(max(t, t2), t3) - t2)

    def master(self, time_s: float, rng: np.random.Generator) -> tuple[float, ...]:
        """The master 5-tuple at ``time_s``; noise (if any) is drawn from ``rng``."""
        t = _require_time(time_s)
        if not 0.0 <= t < self.duration_s:
            return _ZERO_MASTER
        m = _cross_axis_noise(
            rng, self.params.cross_axis_noise_fraction, self.params.full_scale, self._noise_axes
        )
        m[self._axis] = self.pivot_rate_rad_s(t)
        return tuple(m.tolist())


# -- vessel tracking ----------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, slots=True)
class VesselTrackingParams:
    """Slow pivots following a retinal vessel: rates below 6 deg/s [paper], the path [assumed].

    Each pivot axis' rate is ``e(t) * sum_k c_k cos(2 pi f_k t + phi_k)``: ``component_count``
    sinusoids with frequencies uniform in ``frequency_band_hz``, weights uniform in [0.5, 1] and
    uniform phases, drawn once at construction; ``e`` is a raised-cosine envelope rising over
    ``ramp_s`` at the start and falling over ``ramp_s`` at the end. The weights are scaled so that
    ``sum_k c_k <= peak_rate_fraction * max_rate_deg_s`` (so the rate never exceeds it) and
    ``2 sum_k c_k / (2 pi f_k) <= max_excursion_deg`` (a bound on the angle from the start pose,
    since the envelope is monotone on each side).
    """

    duration_s: float = 90.0
    """The paper's vessel-tracking session length [assumed from the 90 s free-hand trial]."""
    max_rate_deg_s: float = 6.0
    peak_rate_fraction: float = 0.9
    max_excursion_deg: float = 10.0
    component_count: int = 3
    frequency_band_hz: tuple[float, float] = (0.03, 0.2)
    ramp_s: float = 1.0
    cross_axis_noise_fraction: float = 0.05
    """Noise on the three translation axes, fraction of their full scale."""
    full_scale: SpeedLimits = field(default_factory=SpeedLimits)

    def __post_init__(self) -> None:
        require_positive("duration_s", self.duration_s)
        require_positive("max_rate_deg_s", self.max_rate_deg_s)
        require_in_range("peak_rate_fraction", self.peak_rate_fraction, 0.0, 1.0)
        require_positive("max_excursion_deg", self.max_excursion_deg)
        require_int_in_range("component_count", self.component_count, 1, 64)
        low, _ = _require_band("frequency_band_hz", self.frequency_band_hz)
        if low <= 0.0:
            raise ConfigError("frequency_band_hz", f"low must be > 0, got {low!r}")
        require_in_range("ramp_s", self.ramp_s, 0.0, 0.5 * self.duration_s)
        require_in_range("cross_axis_noise_fraction", self.cross_axis_noise_fraction, 0.0, 1.0)
        if not isinstance(self.full_scale, SpeedLimits):
            raise ConfigError("full_scale", "must be a SpeedLimits")


class VesselTrackingProfile:
    """Vessel tracking: a smooth random pivot path drawn at construction, noise drawn per call."""

    __slots__ = ("_amplitudes", "_omegas", "_phases", "params")

    def __init__(self, params: VesselTrackingParams | None, rng: np.random.Generator) -> None:
        self.params = p = params or VesselTrackingParams()
        low, high = p.frequency_band_hz
        shape = (len(ROTATION_AXES), p.component_count)
        frequencies = rng.uniform(low, high, shape)
        weights = rng.uniform(0.5, 1.0, shape)
        self._phases = rng.uniform(0.0, 2.0 * math.pi, shape)
        self._omegas = 2.0 * math.pi * frequencies
        peak_rate = p.peak_rate_fraction * math.radians(p.max_rate_deg_s)
        excursion = math.radians(p.max_excursion_deg)
        rate_scale = peak_rate / weights.sum(axis=1)
        excursion_scale = excursion / (2.0 * (weights / self._omegas).sum(axis=1))
        self._amplitudes = weights * np.minimum(rate_scale, excursion_scale)[:, None]

    @property
    def duration_s(self) -> float:
        return self.params.duration_s

    def _envelope(self, t: float) -> float:
        ramp, end = self.params.ramp_s, self.params.duration_s
        if ramp == 0.0:
            return 1.0
        edge = min(t, end - t)
        if edge >= ramp:
            return 1.0
        return 0.5 * (1.0 - math.cos(math.pi * max(edge, 0.0) / ramp))

    def pivot_rates_rad_s(self, time_s: float) -> tuple[float, float]:
        """The path's pivot rates ``(wx, wy)`` at ``time_s``, without noise."""
        t = _require_time(time_s)
        if not 0.0 <= t < self.duration_s:
            return 0.0, 0.0
        rates = (self._amplitudes * np.cos(self._omegas * t + self._phases)).sum(axis=1)
        envelope = self._envelope(t)
        return float(envelope * rates[0]), float(envelope * rates[1])

    def master(self, time_s: float, rng: np.random.Generator) -> tuple[float, ...]:
        """The master 5-tuple at ``time_s``: path rates plus translation noise from ``rng``."""
        t = _require_time(time_s)
        if not 0.0 <= t < self.duration_s:
            return _ZERO_MASTER
        p = self.params
        m = _cross_axis_noise(rng, p.cross_axis_noise_fraction, p.full_scale, TRANSLATION_AXES)
        m[ROTATION_AXES[0]], m[ROTATION_AXES[1]] = self.pivot_rates_rad_s(t)
        return tuple(m.tolist())


# -- free-hand surgeon --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, slots=True)
class FreeHandParams:
    """Free-hand needle motion at the trocar: physiological tremor plus voluntary misalignment.

    Tremor: 8-12 Hz, 50-180 um RMS [lit]; default 120 um. Voluntary motion: below 2 Hz [lit]; its
    RMS is calibrated so that a 90 s session's worst lateral offset is about 2 mm (paper: 2.11 mm
    free-hand in vessel tracking). Both RMS values are of the lateral offset's magnitude (the
    root of the summed x and y variances), split equally between world x and y.

    Calibration of ``voluntary_error_rms_m`` (0.77 mm, tremor included, 24 sinusoids per axis
    in each band): over seeds 0-399, the worst offset magnitude of a 90 s session sampled at
    1 kHz has median 2.12 mm, 5-95 % range 1.91-2.47 mm, extremes 1.81 and 2.98 mm; at 0.86 mm
    the median was 2.35 mm. The worst is close to linear in this parameter: to aim at another
    worst, scale it by wanted / 2.12 mm. The tremor RMS measured over 90 s is 113-126 um for
    the default 120 um over the same seeds.
    """

    tremor_rms_m: float = 120e-6
    tremor_band_hz: tuple[float, float] = (8.0, 12.0)
    tremor_components: int = 24
    """Sinusoids per axis for the tremor."""
    voluntary_error_rms_m: float = 0.77e-3
    voluntary_band_hz: tuple[float, float] = (0.0, 2.0)
    voluntary_components: int = 24
    """Sinusoids per axis for the voluntary misalignment."""

    def __post_init__(self) -> None:
        require_non_negative("tremor_rms_m", self.tremor_rms_m)
        _require_band("tremor_band_hz", self.tremor_band_hz)
        require_int_in_range("tremor_components", self.tremor_components, 1, 1024)
        require_non_negative("voluntary_error_rms_m", self.voluntary_error_rms_m)
        _require_band("voluntary_band_hz", self.voluntary_band_hz)
        require_int_in_range("voluntary_components", self.voluntary_components, 1, 1024)


class _SinusoidSum:
    """Band-limited noise on two axes: a sum of sinusoids with random frequencies and phases.

    Each axis has ``count`` sinusoids of equal amplitude ``a``, so its variance over time is
    ``count * a**2 / 2``; ``a`` is set for a magnitude RMS of ``rms_m`` over the two axes.
    """

    __slots__ = ("_amplitude", "_omegas", "_phases")

    def __init__(
        self, rms_m: float, band_hz: tuple[float, float], count: int, rng: np.random.Generator
    ) -> None:
        frequencies = rng.uniform(band_hz[0], band_hz[1], (2, count))
        self._omegas = 2.0 * math.pi * frequencies
        self._phases = rng.uniform(0.0, 2.0 * math.pi, (2, count))
        self._amplitude = rms_m / math.sqrt(count)

    def evaluate(self, times_s: np.ndarray) -> np.ndarray:
        """Offsets ``(N, 2)`` at ``times_s`` ``(N,)``."""
        out = np.empty((times_s.size, 2))
        chunk = 65536
        for start in range(0, times_s.size, chunk):
            t = times_s[start : start + chunk, None, None]
            waves = np.sin(self._omegas[None] * t + self._phases[None])
            out[start : start + chunk] = self._amplitude * waves.sum(axis=2)
        return out


def _as_times(times_s: np.ndarray | Sequence[float]) -> np.ndarray:
    times = np.asarray(times_s, dtype=float)
    if times.ndim != 1:
        raise ValueError(f"times_s must be one-dimensional, got shape {times.shape}")
    if not np.all(np.isfinite(times)):
        raise ValueError("times_s must be finite")
    return times


class FreeHandSurgeon:
    """The human baseline: lateral needle offset at the trocar over time (no robot).

    The offset lies in the world x-y plane (the needle points down, -z; z is always 0), drawn
    once from ``rng`` at construction and then a deterministic function of time.
    """

    __slots__ = ("_tremor", "_voluntary", "params")

    def __init__(self, params: FreeHandParams | None, rng: np.random.Generator) -> None:
        self.params = p = params or FreeHandParams()
        self._tremor = _SinusoidSum(p.tremor_rms_m, p.tremor_band_hz, p.tremor_components, rng)
        self._voluntary = _SinusoidSum(
            p.voluntary_error_rms_m, p.voluntary_band_hz, p.voluntary_components, rng
        )

    @staticmethod
    def _lift(planar: np.ndarray) -> np.ndarray:
        out = np.zeros((planar.shape[0], 3))
        out[:, :2] = planar
        return out

    def tremor_offsets_m(self, times_s: np.ndarray | Sequence[float]) -> np.ndarray:
        """The tremor part alone, ``(N, 3)``."""
        return self._lift(self._tremor.evaluate(_as_times(times_s)))

    def voluntary_offsets_m(self, times_s: np.ndarray | Sequence[float]) -> np.ndarray:
        """The voluntary-misalignment part alone, ``(N, 3)``."""
        return self._lift(self._voluntary.evaluate(_as_times(times_s)))

    def offsets_m(self, times_s: np.ndarray | Sequence[float]) -> np.ndarray:
        """Lateral offsets ``(N, 3)`` in m at ``times_s`` ``(N,)``: tremor plus voluntary."""
        times = _as_times(times_s)
        return self._lift(self._tremor.evaluate(times) + self._voluntary.evaluate(times))

    def lateral_offset_m(self, time_s: float) -> np.ndarray:
        """The lateral offset ``(3,)`` in m at ``time_s``."""
        return self.offsets_m([_require_time(time_s)])[0]
