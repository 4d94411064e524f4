"""A run's fixed-size summary for the reports: quantile sketches of its per-loop figures.

A campaign of 100,000 runs cannot be reported by decoding 100,000 traces. Each run therefore
stores, beside its verdicts, what the report's distributions need in a size that does not grow
with the run's length: a **quantile sketch** of its per-loop true RCM deviation (the operating
loops, as the box plots pool them) and, for the loop-time test, of its modelled and measured
compute times; and the few figures of an insertion (:func:`insertion_summary`).

The sketch is a log-binned histogram with relative accuracy (as DDSketch, Masson et al., VLDB
2019): bin ``i`` holds the values in ``(GAMMA ** (i - 1), GAMMA ** i]`` and stands for
``2 * GAMMA ** i / (GAMMA + 1)``, which is within ``RELATIVE_ACCURACY`` (2 %) of every value in
it; values at or below ``ZERO_M`` (1 nm, or 1 ns) count as zero. Sketches of many runs merge by
adding their counts, so a pooled percentile (the value at rank ``ceil(q * n)``, numpy's
``inverted_cdf``) from merged sketches is within 2 % of the exact one over all the pooled
loops, whatever their number (a test holds it to that). Stored as its counts in the fewest
bytes that hold them, after a small header: about 150 bytes a run.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

RELATIVE_ACCURACY = 0.02
GAMMA = (1.0 + RELATIVE_ACCURACY) / (1.0 - RELATIVE_ACCURACY)
ZERO_M = 1e-9
"""Values at or below this (1 nm of deviation, 1 ns of loop time) are counted as zero."""
_LOG_GAMMA = math.log(GAMMA)
_HEADER = struct.Struct("<BBqiq")  # format, bytes a count, zero count, first bin, bins
_FORMAT = 1
_WIDTHS = {1: "u1", 2: "<u2", 4: "<u4", 8: "<u8"}


@dataclass(frozen=True, slots=True)
class Sketch:
    """Counts of values by log bin: ``counts[k]`` values in bin ``first + k``, ``zeros`` at or
    below :data:`ZERO_M`."""

    zeros: int
    first: int
    counts: np.ndarray

    @property
    def total(self) -> int:
        return int(self.zeros + self.counts.sum())

    @classmethod
    def of(cls, values: np.ndarray) -> Sketch:
        values = np.asarray(values, dtype=float)
        values = values[np.isfinite(values)]
        positive = values[values > ZERO_M]
        zeros = int(len(values) - len(positive))
        if not len(positive):
            return cls(zeros, 0, np.zeros(0, dtype=np.int64))
        bins = np.ceil(np.log(positive) / _LOG_GAMMA).astype(np.int64)
        first = int(bins.min())
        return cls(zeros, first, np.bincount(bins - first).astype(np.int64))

    def encode(self) -> bytes:
        """The counts in the fewest bytes that hold the largest, after a small header; not
        compressed, so that 100,000 of them decode as fast as numpy reads bytes."""
        largest = int(self.counts.max()) if len(self.counts) else 0
        width = next(w for w in _WIDTHS if largest < 256**w)
        counts = self.counts.astype(_WIDTHS[width])
        return _HEADER.pack(_FORMAT, width, self.zeros, self.first, len(counts)) + counts.tobytes()

    @classmethod
    def decode(cls, data: bytes) -> Sketch:
        zeros, first, counts = _unpack(data)
        return cls(zeros, first, counts.astype(np.int64))

    def values(self) -> np.ndarray:
        """Each non-empty bin's representative value, lowest first (zero first, if any)."""
        index = np.flatnonzero(self.counts)
        values = 2.0 * GAMMA ** (self.first + index) / (GAMMA + 1.0)
        return np.concatenate(([0.0], values)) if self.zeros else values

    def weights(self) -> np.ndarray:
        """The counts of :meth:`values`."""
        counts = self.counts[self.counts > 0]
        return np.concatenate(([self.zeros], counts)) if self.zeros else counts

    def quantile(self, q: float) -> float | None:
        """The value at rank ``ceil(q * n)`` (at least 1), within 2 % of the exact one."""
        total = self.total
        if not total:
            return None
        rank = max(1, math.ceil(q * total))
        cumulative = np.cumsum(self.weights())
        return float(self.values()[int(np.searchsorted(cumulative, rank))])


def merge_encoded(blobs: Iterable[bytes]) -> Sketch:
    """One sketch of all the values of encoded sketches (:meth:`Sketch.encode`), merged in one
    pass: a campaign's 100,000 runs in well under a second."""
    zeros, firsts, parts = 0, [], []
    for blob in blobs:
        zero, first, counts = _unpack(blob)
        zeros += zero
        if len(counts):
            firsts.append(first)
            parts.append(counts.astype(np.int64))
    if not parts:
        return Sketch(zeros, 0, np.zeros(0, dtype=np.int64))
    lengths = np.array([len(p) for p in parts])
    starts = np.array(firsts)
    low = int(starts.min())
    offsets = np.repeat(starts - low, lengths) + (
        np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    )
    counts = np.bincount(offsets, weights=np.concatenate(parts).astype(float))
    return Sketch(zeros, low, np.rint(counts).astype(np.int64))


def _unpack(data: bytes) -> tuple[int, int, np.ndarray]:
    version, width, zeros, first, length = _HEADER.unpack_from(data)
    if version != _FORMAT or width not in _WIDTHS:
        raise ValueError(f"sketch format {version}/{width} is not one this package reads")
    counts = np.frombuffer(data, dtype=_WIDTHS[width], count=length, offset=_HEADER.size)
    return int(zeros), int(first), counts


def merge(sketches: Iterable[Sketch]) -> Sketch:
    """One sketch of all the values of ``sketches``."""
    sketches = [s for s in sketches if s.total]
    if not sketches:
        return Sketch(0, 0, np.zeros(0, dtype=np.int64))
    filled = [s for s in sketches if len(s.counts)]
    zeros = sum(s.zeros for s in sketches)
    if not filled:
        return Sketch(zeros, 0, np.zeros(0, dtype=np.int64))
    first = min(s.first for s in filled)
    last = max(s.first + len(s.counts) for s in filled)
    counts = np.zeros(last - first, dtype=np.int64)
    for s in filled:
        counts[s.first - first : s.first - first + len(s.counts)] += s.counts
    return Sketch(zeros, first, counts)


def box_statistics(sketch: Sketch, scale: float = 1.0) -> dict[str, Any] | None:
    """Matplotlib ``bxp`` statistics of the sketched values times ``scale``: quartiles,
    whiskers at the furthest bins within 1.5 IQR, and every bin beyond them as a flier."""
    if not sketch.total:
        return None
    values, weights = sketch.values() * scale, sketch.weights()
    cumulative = np.cumsum(weights)
    total = int(cumulative[-1])

    def at(q: float) -> float:
        return float(values[int(np.searchsorted(cumulative, max(1, math.ceil(q * total))))])

    q1, median, q3 = at(0.25), at(0.5), at(0.75)
    reach = 1.5 * (q3 - q1)
    inside = values[(values >= q1 - reach) & (values <= q3 + reach)]
    low = float(inside.min()) if len(inside) else q1
    high = float(inside.max()) if len(inside) else q3
    return {
        "med": median,
        "q1": q1,
        "q3": q3,
        "whislo": low,
        "whishi": high,
        "fliers": values[(values < low) | (values > high)],
    }


DEVIATION = "true_deviation_m"
LOOP_TIMES = ("modelled_compute_s", "measured_compute_s")


def deviation_sketch(trace: Mapping[str, np.ndarray]) -> Sketch | None:
    """The sketch of a trace's per-loop true deviation over its operating loops (None: the
    trace has no deviation)."""
    if DEVIATION not in trace:
        return None
    values = np.asarray(trace[DEVIATION], dtype=float)
    if "operating" in trace:
        values = values[np.asarray(trace["operating"], dtype=bool)]
    return Sketch.of(values)


def loop_time_sketches(trace: Mapping[str, np.ndarray]) -> dict[str, Sketch]:
    """The sketches of a loop-time test's modelled and measured compute times (s)."""
    return {name: Sketch.of(trace[name]) for name in LOOP_TIMES if name in trace}


INSERTION_FIGURES = (
    "target_depth_m",
    "hard_limit_m",
    "max_depth_m",
    "final_depth_m",
    "done",
    "entered",
    "punctured_advance_m",
    "assumed_puncture_advance_m",
)


def insertion_summary(trace: Mapping[str, np.ndarray]) -> dict[str, float | bool | None] | None:
    """An insertion's figures for the report, from its depth channels (``insertion.<name>``):
    target and hard limit, the deepest and the final tip depth, whether it completed, whether
    the tip entered the tissue, and where the tissue was really and supposedly punctured."""
    if "insertion.tip_depth_m" not in trace:
        return None
    depth = np.nan_to_num(np.asarray(trace["insertion.tip_depth_m"], dtype=float), nan=0.0)

    def scalar(name: str) -> float | None:
        value = float(np.asarray(trace[f"insertion.{name}"]).reshape(-1)[0])
        return value if math.isfinite(value) else None

    done = bool(scalar("done")) if "insertion.done" in trace else False  # before "done"
    return {
        "target_depth_m": scalar("target_depth_m"),
        "hard_limit_m": scalar("hard_limit_m"),
        "max_depth_m": float(depth.max()) if len(depth) else 0.0,
        "final_depth_m": float(depth[-1]) if len(depth) else 0.0,
        "done": done,
        "entered": bool(len(depth) and depth.max() > 0.0),
        "punctured_advance_m": scalar("punctured_advance_m"),
        "assumed_puncture_advance_m": scalar("assumed_puncture_advance_m"),
    }


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What a run stores for the reports besides its verdicts, in a size that does not grow
    with the run: encoded sketches (:meth:`Sketch.encode`) and its insertion's figures."""

    deviation: bytes | None = None
    modelled_compute: bytes | None = None
    measured_compute: bytes | None = None
    insertion: Mapping[str, float | bool | None] | None = None

    @classmethod
    def of_trace(cls, trace: Mapping[str, np.ndarray] | None) -> RunSummary:
        """The summary of a run's trace arrays (as :func:`encode_trace` stores them, so that a
        store's summaries and the figures of its traces agree)."""
        if trace is None:
            return cls()
        deviation = deviation_sketch(trace)
        loops = loop_time_sketches(trace)
        modelled, measured = (loops.get(name) for name in LOOP_TIMES)
        return cls(
            deviation=None if deviation is None else deviation.encode(),
            modelled_compute=None if modelled is None else modelled.encode(),
            measured_compute=None if measured is None else measured.encode(),
            insertion=insertion_summary(trace),
        )
