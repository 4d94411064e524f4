"""Control-loop timing (Fig. 8): compute times below 14 ms, idle < busy, periods at 15 ms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_models.loop_timing import (
    LoopTimingParams,
    sample_compute_times,
    sample_loop_periods,
    sample_start_jitter,
    with_overruns,
)
from safety_core.validation import ConfigError

PAPER_LOOPS = 50_000
PARAMS = LoopTimingParams()


@pytest.mark.parametrize("load", ["idle", "busy"])
def test_every_one_of_50000_loops_computes_in_under_14_ms(load: str) -> None:
    times = sample_compute_times(load, PAPER_LOOPS, np.random.default_rng(8), PARAMS)
    assert times.shape == (PAPER_LOOPS,)
    assert np.all(times < 0.014)
    assert np.all(times >= PARAMS.min_compute_s)


def test_busy_loops_take_longer_than_idle_ones_on_average() -> None:
    rng = np.random.default_rng(3)
    idle = sample_compute_times("idle", PAPER_LOOPS, rng, PARAMS)
    busy = sample_compute_times("busy", PAPER_LOOPS, rng, PARAMS)
    assert idle.mean() < busy.mean()
    assert idle.mean() == pytest.approx(PARAMS.idle_compute_mean_s, rel=0.02)
    assert busy.mean() == pytest.approx(PARAMS.busy_compute_mean_s, rel=0.02)


def test_periods_of_50000_loops_stay_within_half_a_ms_of_15_ms() -> None:
    periods = sample_loop_periods(PAPER_LOOPS, np.random.default_rng(15), PARAMS)
    assert periods.shape == (PAPER_LOOPS,)
    assert np.all((periods >= 0.0145) & (periods <= 0.0155))
    assert np.all(np.abs(periods - PARAMS.period_s) <= 2 * PARAMS.max_jitter_s + 1e-15)
    assert periods.std() > 0.0, "the periods jitter"


def test_the_loop_grid_does_not_drift() -> None:
    periods = sample_loop_periods(PAPER_LOOPS, np.random.default_rng(4), PARAMS)
    drift = periods.sum() - PAPER_LOOPS * PARAMS.period_s
    assert abs(drift) <= 2 * PARAMS.max_jitter_s + 1e-9


def test_start_jitter_is_bounded() -> None:
    jitter = sample_start_jitter(PAPER_LOOPS, np.random.default_rng(5), PARAMS)
    assert np.all(np.abs(jitter) <= PARAMS.max_jitter_s)


def test_the_same_seed_gives_the_same_timings() -> None:
    for draw in (
        lambda rng: sample_compute_times("busy", 1000, rng, PARAMS),
        lambda rng: sample_loop_periods(1000, rng, PARAMS),
    ):
        first, again = draw(np.random.default_rng(42)), draw(np.random.default_rng(42))
        assert np.array_equal(first, again)
        assert not np.array_equal(first, draw(np.random.default_rng(43)))


def test_a_bad_load_is_rejected_with_one_line_naming_the_field() -> None:
    with pytest.raises(ConfigError) as caught:
        sample_compute_times("heavy", 10, np.random.default_rng(0), PARAMS)
    message = str(caught.value)
    assert caught.value.field == "load"
    assert "\n" not in message
    assert message.startswith("load:")
    assert "'idle'" in message and "'busy'" in message and "'heavy'" in message


def test_a_bad_count_is_rejected() -> None:
    with pytest.raises(ConfigError, match="count"):
        sample_loop_periods(-1, np.random.default_rng(0), PARAMS)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"period_s": 0.0}, "period_s"),
        ({"max_compute_s": 0.016}, "max_compute_s"),
        ({"busy_compute_mean_s": 0.015}, "busy_compute_mean_s"),
        ({"idle_compute_sd_s": -1e-3}, "idle_compute_sd_s"),
        ({"max_jitter_s": 0.008}, "max_jitter_s"),
        ({"jitter_sd_s": 1e-3}, "jitter_sd_s"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        LoopTimingParams(**changes)
    assert caught.value.field == field


def test_overruns_make_chosen_loops_late_and_leave_the_input_alone() -> None:
    periods = sample_loop_periods(100, np.random.default_rng(1), PARAMS)
    original = periods.copy()
    late = with_overruns(periods, [10, 20], 0.02)
    assert np.array_equal(periods, original)
    assert late[10] == pytest.approx(original[10] + 0.02)
    assert late[20] == pytest.approx(original[20] + 0.02)
    untouched = np.ones(100, dtype=bool)
    untouched[[10, 20]] = False
    assert np.array_equal(late[untouched], original[untouched])


@given(
    indices=st.lists(st.integers(0, 49), max_size=10),
    extra=st.floats(0.0, 1.0),
)
def test_overruns_add_exactly_the_extra_time(indices: list[int], extra: float) -> None:
    periods = np.full(50, PARAMS.period_s)
    late = with_overruns(periods, indices, extra)
    assert late.sum() == pytest.approx(periods.sum() + extra * len(indices))
    assert np.all(late >= periods)


@pytest.mark.parametrize(
    ("indices", "extra", "field"),
    [
        ([100], 0.01, "indices"),
        ([-1], 0.01, "indices"),
        ([1], -0.01, "extra_s"),
        ([1, 2], [0.01, 0.02, 0.03], "extra_s"),
        ([1], float("nan"), "extra_s"),
    ],
)
def test_bad_overruns_are_rejected(indices: list[int], extra: object, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        with_overruns(np.full(100, PARAMS.period_s), indices, extra)  # type: ignore[arg-type]
    assert caught.value.field == field
