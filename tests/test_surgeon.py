"""The surgeon: the paper's pivot, vessel tracking below 6 deg/s, and the free-hand baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_models.surgeon import (
    FreeHandParams,
    FreeHandSurgeon,
    PivotProfile,
    PivotProfileParams,
    VesselTrackingParams,
    VesselTrackingProfile,
)
from safety_core.input_shaping import SpeedLimits
from safety_core.validation import ConfigError

RATE = math.radians(12.0)
DT = 1e-3


def _integrate(profile: PivotProfile, end_s: float, rng: np.random.Generator) -> np.ndarray:
    """Sum of the master over [0, end_s) at DT (midpoint samples)."""
    times = np.arange(0.0, end_s, DT) + 0.5 * DT
    return np.sum([profile.master(t, rng) for t in times], axis=0) * DT


# -- pivot --------------------------------------------------------------------------------------


def test_the_paper_pivot_holds_goes_to_minus_15_pauses_and_sweeps_30_degrees() -> None:
    profile = PivotProfile()
    rng = np.random.default_rng(0)
    assert profile.duration_s == pytest.approx(0.5 + 1.25 + 0.5 + 2.5 + 0.5)
    assert profile.sweep_interval_s == pytest.approx((2.25, 4.75))
    expected = {0.2: 0.0, 1.0: -RATE, 2.0: 0.0, 3.0: RATE, 4.9: 0.0, 6.0: 0.0, -1.0: 0.0}
    for time_s, rate in expected.items():
        assert profile.master(time_s, rng) == (0.0, 0.0, 0.0, 0.0, rate), time_s


def test_the_pivot_reaches_minus_and_plus_half_the_amplitude() -> None:
    profile = PivotProfile()
    rng = np.random.default_rng(0)
    start, end = profile.sweep_interval_s
    assert math.degrees(_integrate(profile, start, rng)[4]) == pytest.approx(-15.0, abs=1e-6)
    assert math.degrees(_integrate(profile, end, rng)[4]) == pytest.approx(15.0, abs=1e-6)
    assert math.degrees(profile.angle_rad(start)) == pytest.approx(-15.0)
    assert math.degrees(profile.angle_rad(profile.duration_s)) == pytest.approx(15.0)


def test_a_pivot_about_x_uses_the_wx_axis() -> None:
    profile = PivotProfile(PivotProfileParams(axis="x"))
    assert profile.axis_index == 3
    assert profile.master(3.0, np.random.default_rng(0)) == (0.0, 0.0, 0.0, RATE, 0.0)


def test_the_noiseless_pivot_draws_nothing_from_the_rng() -> None:
    rng = np.random.default_rng(7)
    state = rng.bit_generator.state
    profile = PivotProfile()
    for t in np.arange(0.0, profile.duration_s, 0.015):
        profile.master(float(t), rng)
    assert rng.bit_generator.state == state


@given(
    amplitude=st.floats(1.0, 60.0),
    rate=st.floats(0.5, 20.0),
    settle=st.floats(0.0, 2.0),
    time_s=st.floats(-1.0, 20.0),
    axis=st.sampled_from(["x", "y"]),
)
def test_any_pivot_moves_only_its_axis_at_the_set_rate(
    amplitude: float, rate: float, settle: float, time_s: float, axis: str
) -> None:
    params = PivotProfileParams(
        amplitude_deg=amplitude, rate_deg_s=rate, settle_s=settle, axis=axis
    )
    profile = PivotProfile(params)
    m = profile.master(time_s, np.random.default_rng(0))
    others = [v for i, v in enumerate(m) if i != profile.axis_index]
    assert others == [0.0] * 4
    assert abs(m[profile.axis_index]) in (0.0, math.radians(rate))
    start, end = profile.sweep_interval_s
    assert end - start == pytest.approx(amplitude / rate)
    assert math.degrees(profile.angle_rad(end)) == pytest.approx(amplitude / 2)


def test_pivot_cross_axis_noise_stays_within_three_sigma_off_the_pivot_axis() -> None:
    params = PivotProfileParams(cross_axis_noise_fraction=0.05)
    profile = PivotProfile(params)
    rng = np.random.default_rng(2)
    samples = np.array([profile.master(3.0, rng) for _ in range(2000)])
    limits = SpeedLimits()
    assert np.all(samples[:, 4] == RATE)
    for axis in range(4):
        bound = 3 * 0.05 * limits.vmax(axis)
        assert np.all(np.abs(samples[:, axis]) <= bound * (1 + 1e-12))
        assert samples[:, axis].std() == pytest.approx(0.05 * limits.vmax(axis), rel=0.1)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"axis": "z"}, "axis"),
        ({"rate_deg_s": 0.0}, "rate_deg_s"),
        ({"amplitude_deg": -30.0}, "amplitude_deg"),
        ({"settle_s": -0.1}, "settle_s"),
    ],
)
def test_bad_pivot_parameters_are_rejected_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        PivotProfileParams(**changes)
    assert caught.value.field == field


def test_a_non_finite_time_is_an_error() -> None:
    with pytest.raises(ValueError, match="time_s"):
        PivotProfile().master(math.nan, np.random.default_rng(0))


# -- vessel tracking ----------------------------------------------------------------------------


def _vessel_rates(seed: int, params: VesselTrackingParams | None = None) -> np.ndarray:
    profile = VesselTrackingProfile(params, np.random.default_rng(seed))
    times = np.arange(0.0, profile.duration_s, 0.01)
    return np.array([profile.pivot_rates_rad_s(t) for t in times])


@pytest.mark.parametrize("seed", range(5))
def test_vessel_tracking_pivots_both_axes_below_6_deg_s(seed: int) -> None:
    rates_deg_s = np.degrees(_vessel_rates(seed))
    assert np.all(np.abs(rates_deg_s) < 6.0)
    assert np.all(np.abs(rates_deg_s).max(axis=0) > 1.0), "both axes move"


@pytest.mark.parametrize("seed", range(5))
def test_vessel_tracking_stays_within_its_excursion_and_starts_and_ends_at_rest(
    seed: int,
) -> None:
    params = VesselTrackingParams()
    rates = _vessel_rates(seed, params)
    angles_deg = np.degrees(np.cumsum(rates, axis=0) * 0.01)
    assert np.all(np.abs(angles_deg) <= params.max_excursion_deg)
    assert np.all(np.abs(rates[0]) < 1e-12)
    assert np.all(np.abs(rates[-1]) < math.radians(0.01))


def test_vessel_tracking_path_is_smooth() -> None:
    rates = _vessel_rates(1)
    accel = np.abs(np.diff(rates, axis=0)) / 0.01
    assert accel.max() < math.radians(30.0), "well under the shaping's 60 deg/s^2"


def test_vessel_tracking_adds_small_translation_noise_only() -> None:
    profile = VesselTrackingProfile(None, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    times = np.arange(0.0, profile.duration_s, 0.015)
    samples = np.array([profile.master(t, rng) for t in times])
    full_scale = SpeedLimits().vmax_translation_m_s
    assert np.all(np.abs(samples[:, :3]) <= 3 * 0.05 * full_scale * (1 + 1e-12))
    assert samples[:, :3].std() == pytest.approx(0.05 * full_scale, rel=0.1)
    clean = np.array([profile.pivot_rates_rad_s(t) for t in times])
    assert np.array_equal(samples[:, 3:], clean)
    assert profile.master(profile.duration_s, rng) == (0.0,) * 5


def test_vessel_tracking_is_deterministic_for_a_seed() -> None:
    def run(seed: int) -> np.ndarray:
        profile = VesselTrackingProfile(None, np.random.default_rng(seed))
        rng = np.random.default_rng(seed + 100)
        return np.array([profile.master(t, rng) for t in np.arange(0.0, 10.0, 0.015)])

    assert np.array_equal(run(9), run(9))
    assert not np.array_equal(run(9), run(10))


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"max_rate_deg_s": -1.0}, "max_rate_deg_s"),
        ({"frequency_band_hz": (0.2, 0.1)}, "frequency_band_hz"),
        ({"frequency_band_hz": (0.0, 0.1)}, "frequency_band_hz"),
        ({"ramp_s": 60.0}, "ramp_s"),
        ({"component_count": 0}, "component_count"),
    ],
)
def test_bad_vessel_parameters_are_rejected_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        VesselTrackingParams(**changes)
    assert caught.value.field == field


# -- free hand ----------------------------------------------------------------------------------

SESSION = np.arange(0.0, 90.0, 2e-3)
FREE_HAND_SEEDS = (0, 1, 2, 3)


@pytest.mark.parametrize("seed", FREE_HAND_SEEDS)
def test_free_hand_worst_deviation_over_90_s_is_about_2_mm(seed: int) -> None:
    surgeon = FreeHandSurgeon(None, np.random.default_rng(seed))
    worst_mm = np.linalg.norm(surgeon.offsets_m(SESSION), axis=1).max() * 1e3
    assert 1.5 <= worst_mm <= 2.7


@pytest.mark.parametrize("seed", FREE_HAND_SEEDS)
def test_free_hand_tremor_rms_matches_its_parameter(seed: int) -> None:
    params = FreeHandParams()
    surgeon = FreeHandSurgeon(params, np.random.default_rng(seed))
    tremor = surgeon.tremor_offsets_m(SESSION)
    rms = math.sqrt(np.mean(np.sum(tremor**2, axis=1)))
    assert rms == pytest.approx(params.tremor_rms_m, rel=0.2)


def _band_power_fraction(signal: np.ndarray, dt: float, low: float, high: float) -> float:
    window = np.hanning(signal.shape[0])[:, None]
    power = np.abs(np.fft.rfft(signal * window, axis=0)) ** 2
    freqs = np.fft.rfftfreq(signal.shape[0], dt)
    in_band = (freqs >= low) & (freqs <= high)
    return float(power[in_band].sum() / power.sum())


def test_tremor_lies_in_8_to_12_hz_and_voluntary_motion_below_2_hz() -> None:
    surgeon = FreeHandSurgeon(None, np.random.default_rng(5))
    tremor = surgeon.tremor_offsets_m(SESSION)[:, :2]
    voluntary = surgeon.voluntary_offsets_m(SESSION)[:, :2]
    assert _band_power_fraction(tremor, 2e-3, 7.9, 12.1) > 0.99
    assert _band_power_fraction(voluntary, 2e-3, 0.0, 2.1) > 0.99


def test_free_hand_offsets_are_lateral_and_the_sum_of_their_parts() -> None:
    surgeon = FreeHandSurgeon(None, np.random.default_rng(6))
    times = np.linspace(0.0, 5.0, 101)
    offsets = surgeon.offsets_m(times)
    assert offsets.shape == (101, 3)
    assert np.all(offsets[:, 2] == 0.0)
    parts = surgeon.tremor_offsets_m(times) + surgeon.voluntary_offsets_m(times)
    np.testing.assert_allclose(offsets, parts, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(surgeon.lateral_offset_m(2.5), surgeon.offsets_m([2.5])[0])


def test_free_hand_is_deterministic_for_a_seed() -> None:
    times = np.linspace(0.0, 90.0, 1001)
    first = FreeHandSurgeon(None, np.random.default_rng(11)).offsets_m(times)
    again = FreeHandSurgeon(None, np.random.default_rng(11)).offsets_m(times)
    other = FreeHandSurgeon(None, np.random.default_rng(12)).offsets_m(times)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"tremor_rms_m": -1e-6}, "tremor_rms_m"),
        ({"tremor_band_hz": (12.0, 8.0)}, "tremor_band_hz"),
        ({"voluntary_band_hz": (0.0,)}, "voluntary_band_hz"),
        ({"voluntary_error_rms_m": math.inf}, "voluntary_error_rms_m"),
        ({"tremor_components": 0}, "tremor_components"),
    ],
)
def test_bad_free_hand_parameters_are_rejected_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        FreeHandParams(**changes)
    assert caught.value.field == field
