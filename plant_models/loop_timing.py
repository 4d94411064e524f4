"""Control-loop timing: per-loop compute times, loop periods with jitter, injected overruns.

The paper fixes the control loop at 15 ms and measured every loop below 14 ms over 50,000 loops,
with the robot idle and busy (Fig. 8) [paper]. This module models those measurements:

* **Compute time** of one loop (host work from reading the encoders to sending the commands):
  a normal distribution per load, truncated to ``[min_compute_s, max_compute_s]`` by redrawing.
  "idle" is a loop with the robot standing still, "busy" one with the robot moving (Algorithm 1
  iterating, monitors active). The defaults are assumed readings of Fig. 8: idle about 3 ms,
  busy about 8 ms, both well below the 14 ms bound.
* **Loop period**, the measured time between consecutive loop starts. The loop is timer driven:
  each start lands on the 15 ms grid plus a small start-time jitter (normal, truncated at
  ``max_jitter_s``), so a period is ``period_s + j[k+1] - j[k]`` and never an overrun in the
  default model; the grid does not drift.
* **Overruns** are not part of the healthy model: a fault scenario injects them with
  :func:`with_overruns`.

All randomness comes from the caller's ``np.random.Generator``; the functions are pure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safety_core.validation import (
    ConfigError,
    require_choice,
    require_in_range,
    require_int_in_range,
    require_non_negative,
    require_positive,
)

LOADS = ("idle", "busy")
MAX_COUNT = 100_000_000


@dataclass(frozen=True, kw_only=True, slots=True)
class LoopTimingParams:
    """Loop timing; the period is the paper's, the distributions assumed readings of Fig. 8."""

    period_s: float = 0.015
    """Fixed control-loop period [paper]."""
    idle_compute_mean_s: float = 3.0e-3
    idle_compute_sd_s: float = 0.4e-3
    busy_compute_mean_s: float = 8.0e-3
    busy_compute_sd_s: float = 1.0e-3
    min_compute_s: float = 0.5e-3
    max_compute_s: float = 0.014
    """Every loop measured below 14 ms [paper]; compute times are truncated here."""
    jitter_sd_s: float = 40e-6
    """Start-time jitter of the timer-driven loop [assumed]."""
    max_jitter_s: float = 150e-6
    """Start-time jitter is truncated here, so periods stay within 2 x this of ``period_s``."""

    def __post_init__(self) -> None:
        require_positive("period_s", self.period_s)
        require_positive("min_compute_s", self.min_compute_s)
        require_in_range("max_compute_s", self.max_compute_s, self.min_compute_s, self.period_s)
        spread = self.max_compute_s - self.min_compute_s
        for load in LOADS:
            mean_name, sd_name = f"{load}_compute_mean_s", f"{load}_compute_sd_s"
            require_in_range(
                mean_name, getattr(self, mean_name), self.min_compute_s, self.max_compute_s
            )
            # An sd at most the truncation range keeps redrawing cheap (acceptance >= 34 %).
            require_in_range(sd_name, getattr(self, sd_name), 0.0, spread)
        require_non_negative("max_jitter_s", self.max_jitter_s)
        if 2.0 * self.max_jitter_s >= self.period_s:
            raise ConfigError("max_jitter_s", f"must be < period_s / 2, got {self.max_jitter_s!r}")
        require_in_range("jitter_sd_s", self.jitter_sd_s, 0.0, self.max_jitter_s)

    def compute_mean_s(self, load: str) -> float:
        require_choice("load", load, LOADS)
        return self.idle_compute_mean_s if load == "idle" else self.busy_compute_mean_s

    def compute_sd_s(self, load: str) -> float:
        require_choice("load", load, LOADS)
        return self.idle_compute_sd_s if load == "idle" else self.busy_compute_sd_s


def _truncated_normal(
    mean: float, sd: float, low: float, high: float, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` normal draws redrawn until all lie in ``[low, high]`` (``low <= mean <= high``)."""
    values = mean + sd * rng.standard_normal(count)
    outside = (values < low) | (values > high)
    while outside.any():
        values[outside] = mean + sd * rng.standard_normal(int(outside.sum()))
        outside = (values < low) | (values > high)
    return values


def sample_compute_times(
    load: str, count: int, rng: np.random.Generator, params: LoopTimingParams | None = None
) -> np.ndarray:
    """Per-loop compute times in s, ``(count,)``, for ``load`` in {"idle", "busy"}."""
    params = params or LoopTimingParams()
    require_choice("load", load, LOADS)
    require_int_in_range("count", count, 0, MAX_COUNT)
    return _truncated_normal(
        params.compute_mean_s(load),
        params.compute_sd_s(load),
        params.min_compute_s,
        params.max_compute_s,
        count,
        rng,
    )


def sample_start_jitter(
    count: int, rng: np.random.Generator, params: LoopTimingParams | None = None
) -> np.ndarray:
    """Offsets in s of ``count`` loop starts from their 15 ms grid points, ``(count,)``."""
    params = params or LoopTimingParams()
    require_int_in_range("count", count, 0, MAX_COUNT)
    limit = params.max_jitter_s
    return _truncated_normal(0.0, params.jitter_sd_s, -limit, limit, count, rng)


def sample_loop_periods(
    count: int, rng: np.random.Generator, params: LoopTimingParams | None = None
) -> np.ndarray:
    """Measured periods in s between ``count + 1`` consecutive loop starts, ``(count,)``.

    ``period_s + j[k+1] - j[k]`` with ``j`` the start-time jitter: within ``2 * max_jitter_s``
    of ``period_s``, and their sum stays within ``2 * max_jitter_s`` of ``count * period_s``.
    """
    params = params or LoopTimingParams()
    require_int_in_range("count", count, 0, MAX_COUNT)
    jitter = sample_start_jitter(count + 1, rng, params)
    return params.period_s + np.diff(jitter)


def with_overruns(
    periods_s: np.ndarray | Sequence[float],
    indices: Sequence[int] | np.ndarray,
    extra_s: float | Sequence[float] | np.ndarray,
) -> np.ndarray:
    """A copy of ``periods_s`` with the loops at ``indices`` late by ``extra_s`` (s, >= 0).

    ``extra_s`` is one value for all or one per index; a repeated index adds up. A late loop
    re-phases the schedule: the periods after it keep their nominal length.
    """
    periods = np.array(periods_s, dtype=float)
    if periods.ndim != 1:
        raise ConfigError("periods_s", f"must be one-dimensional, got shape {periods.shape}")
    where = np.asarray(indices)
    if where.ndim != 1 or (where.size and where.dtype.kind not in "iu"):
        raise ConfigError("indices", f"must be a list of integers, got {indices!r}")
    where = where.astype(int)
    if where.size and (where.min() < 0 or where.max() >= periods.size):
        raise ConfigError("indices", f"must be in [0, {periods.size}), got {indices!r}")
    extra = np.asarray(extra_s, dtype=float)
    if extra.shape not in ((), where.shape):
        raise ConfigError("extra_s", f"must be one value or one per index, got {extra_s!r}")
    extra = np.broadcast_to(extra, where.shape)
    if not np.all(np.isfinite(extra)) or np.any(extra < 0.0):
        raise ConfigError("extra_s", f"must be finite and >= 0, got {extra_s!r}")
    np.add.at(periods, where, extra)
    return periods
