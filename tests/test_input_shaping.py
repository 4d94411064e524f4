"""Master input shaping (eq. 11-12): limits hold for any input, bad input never moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from safety_core.input_shaping import (
    AXIS_COUNT,
    ShapingReason,
    SpeedLimits,
    shape_master_input,
)
from safety_core.validation import ConfigError
from tests.strategies import any_float

LIMITS = SpeedLimits()
DT = 0.015
SLACK = 1e-12

masters = st.lists(any_float, min_size=AXIS_COUNT, max_size=AXIS_COUNT)
finite_masters = st.lists(
    st.floats(-1e3, 1e3, allow_nan=False), min_size=AXIS_COUNT, max_size=AXIS_COUNT
)
loop_periods = st.one_of(st.floats(1e-4, 0.1), st.sampled_from([0.015]))
scales = st.floats(0.0, 1.0)


def _assert_within_limits(
    speeds: np.ndarray, previous: np.ndarray, dt: float, scale: float
) -> None:
    assert np.all(np.isfinite(speeds))
    for axis in range(AXIS_COUNT):
        vmax = LIMITS.vmax(axis) * scale
        assert abs(speeds[axis]) <= vmax * (1 + SLACK)
        change = abs(speeds[axis] - previous[axis])
        if change > LIMITS.amax(axis) * dt * (1 + SLACK):
            # Only a Vmax just lowered below the previous speed may cut faster than Amax.
            assert abs(speeds[axis]) == pytest.approx(vmax)
            assert abs(speeds[axis]) < abs(previous[axis])


@given(
    sequence=st.lists(st.tuples(masters, scales), min_size=1, max_size=40),
    dt=loop_periods,
)
def test_output_never_exceeds_limits_nor_goes_non_finite(
    sequence: list[tuple[list[float], float]], dt: float
) -> None:
    previous = np.zeros(AXIS_COUNT)
    for master, scale in sequence:
        shaped = shape_master_input(master, previous, LIMITS, dt, vmax_scale=scale)
        if not all(math.isfinite(v) for v in master):
            assert shaped.reason is ShapingReason.NON_FINITE_INPUT
            assert not shaped.is_motion
            np.testing.assert_array_equal(shaped.speeds, np.zeros(AXIS_COUNT))
        else:
            _assert_within_limits(shaped.speeds, previous, dt, scale)
        previous = shaped.speeds


@given(master=finite_masters, loops=st.integers(20, 60))
def test_steady_input_settles_on_the_dominant_axis_only(master: list[float], loops: int) -> None:
    previous = np.zeros(AXIS_COUNT)
    for _ in range(loops):
        shaped = shape_master_input(master, previous, LIMITS, DT)
        previous = shaped.speeds
    deflections = [abs(m) / LIMITS.vmax(axis) for axis, m in enumerate(master)]
    if max(deflections) == 0.0:
        assert shaped.dominant_axis is None
        assert not shaped.is_motion
        return
    dominant = int(np.argmax(deflections))
    assert shaped.dominant_axis == dominant
    vmax = LIMITS.vmax(dominant)
    wanted = min(max(master[dominant], -vmax), vmax)
    expected = np.zeros(AXIS_COUNT)
    expected[dominant] = wanted
    # 60 loops of 15 ms reach any speed at the accelerations' 0.2 s to full scale.
    if loops * DT >= 0.2 * 2 + DT:
        np.testing.assert_allclose(shaped.speeds, expected, atol=1e-15)


def test_dominant_axis_compares_deflections_not_raw_units() -> None:
    # 0.9 mm/s is 90 % of full translation; 0.1 rad/s is 48 % of the 12 deg/s full pivot.
    shaped = shape_master_input([0.0, 0.9e-3, 0.0, 0.1, 0.0], np.zeros(5), LIMITS, DT)
    assert shaped.dominant_axis == 1
    assert shaped.speeds[3] == 0.0


def test_acceleration_limit_applies_when_stopping_and_switching() -> None:
    full = LIMITS.vmax_rotation_rad_s
    previous = np.array([0.0, 0.0, 0.0, full, 0.0])
    switched = shape_master_input([1e-3, 0.0, 0.0, 0.0, 0.0], previous, LIMITS, DT)
    assert switched.speeds[3] == pytest.approx(full - LIMITS.amax_rotation_rad_s2 * DT)
    assert switched.speeds[0] == pytest.approx(LIMITS.amax_translation_m_s2 * DT)
    assert switched.rate_limited


def test_lowered_vmax_slows_at_once() -> None:
    full = LIMITS.vmax_rotation_rad_s
    previous = np.array([0.0, 0.0, 0.0, 0.0, full])
    shaped = shape_master_input([0.0, 0.0, 0.0, 0.0, full], previous, LIMITS, DT, vmax_scale=0.5)
    assert shaped.speeds[4] == pytest.approx(0.5 * full)
    assert shaped.vmax_clamped


@pytest.mark.parametrize(
    ("master", "dt", "scale", "reason"),
    [
        ([math.nan, 0, 0, 0, 0], DT, 1.0, ShapingReason.NON_FINITE_INPUT),
        ([0, 0, 0, math.inf, 0], DT, 1.0, ShapingReason.NON_FINITE_INPUT),
        ([0, 0, 0, 0], DT, 1.0, ShapingReason.MALFORMED_INPUT),
        (["fast", 0, 0, 0, 0], DT, 1.0, ShapingReason.MALFORMED_INPUT),
        (None, DT, 1.0, ShapingReason.MALFORMED_INPUT),
        ("12345", DT, 1.0, ShapingReason.MALFORMED_INPUT),
        ({1, 2, 3, 4, 5}, DT, 1.0, ShapingReason.MALFORMED_INPUT),
        ([True, 0, 0, 0, 0], DT, 1.0, ShapingReason.MALFORMED_INPUT),
        ([1e-3, 0, 0, 0, 0], True, 1.0, ShapingReason.BAD_LOOP_PERIOD),
        ([1e-3, 0, 0, 0, 0], 0.0, 1.0, ShapingReason.BAD_LOOP_PERIOD),
        ([1e-3, 0, 0, 0, 0], math.nan, 1.0, ShapingReason.BAD_LOOP_PERIOD),
        ([1e-3, 0, 0, 0, 0], DT, 1.5, ShapingReason.BAD_VMAX_SCALE),
        ([1e-3, 0, 0, 0, 0], DT, math.nan, ShapingReason.BAD_VMAX_SCALE),
    ],
)
def test_bad_input_gives_zero_motion_and_a_reason(
    master: object, dt: float, scale: float, reason: ShapingReason
) -> None:
    previous = np.array([1e-3, 0.0, 0.0, 0.0, 0.0])
    shaped = shape_master_input(master, previous, LIMITS, dt, vmax_scale=scale)  # type: ignore[arg-type]
    assert shaped.reason is reason
    np.testing.assert_array_equal(shaped.speeds, np.zeros(AXIS_COUNT))
    assert shaped.dominant_axis is None


def test_huge_finite_input_is_clamped_not_rejected() -> None:
    shaped = shape_master_input([0.0, 0.0, 0.0, 0.0, -1e308], np.zeros(5), LIMITS, DT)
    assert shaped.reason is ShapingReason.MOVING
    assert shaped.dominant_axis == 4
    assert shaped.speeds[4] == pytest.approx(-LIMITS.amax_rotation_rad_s2 * DT)


def test_non_finite_previous_speed_is_treated_as_rest() -> None:
    shaped = shape_master_input([1e-3, 0, 0, 0, 0], [math.nan] * 5, LIMITS, DT)
    assert np.all(np.isfinite(shaped.speeds))
    assert shaped.speeds[0] == pytest.approx(LIMITS.amax_translation_m_s2 * DT)


@pytest.mark.parametrize("field", ["vmax_translation_m_s", "amax_rotation_rad_s2"])
def test_speed_limits_validate_fields(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        SpeedLimits(**{field: -1.0})


def test_numpy_scalars_are_accepted() -> None:
    master = np.array([1e-3, 0, 0, 0, 0], dtype=np.float32)
    shaped = shape_master_input(master, np.zeros(5), LIMITS, np.float32(DT), np.float64(0.5))
    assert shaped.reason is ShapingReason.MOVING
    assert shaped.speeds[0] == pytest.approx(LIMITS.amax_translation_m_s2 * DT, rel=1e-6)
