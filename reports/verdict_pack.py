"""A run's verdicts packed into one binary value of fixed layout, for reading by column.

The ``verdicts`` table keeps every verdict as a row (the record, and what users query); but
100,000 runs are 500,000 such rows, and making a Python object of each takes seconds. So each
run's row also keeps its requirements' names (``requirements``, comma-separated, in the run's
order) and their verdicts packed (``verdict_pack``): per requirement a flags byte (applicable,
passed, whether the STL formula judged it, and how) and the worst value, the margin and the STL
robustness as little-endian float64 (NaN: none), 25 bytes. Runs of one set of requirements then
read as one numpy array, without a Python object per verdict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

PACKED = np.dtype([("flags", "u1"), ("worst", "<f8"), ("margin", "<f8"), ("robustness", "<f8")])
APPLICABLE, PASSED, STL_JUDGED, STL_PASSED = 1, 2, 4, 8


def _real(value: Any) -> float:
    return math.nan if value is None else float(value)


def pack_verdicts(verdicts: Sequence[Mapping[str, Any]]) -> tuple[str, bytes]:
    """The run's requirement names and its packed verdicts."""
    packed = np.zeros(len(verdicts), dtype=PACKED)
    for position, verdict in enumerate(verdicts):
        stl = verdict.get("stl_passed")
        packed[position] = (
            APPLICABLE * bool(verdict["applicable"])
            | PASSED * bool(verdict["passed"])
            | (0 if stl is None else STL_JUDGED | STL_PASSED * bool(stl)),
            _real(verdict.get("worst")),
            _real(verdict.get("margin")),
            _real(verdict.get("robustness")),
        )
    return ",".join(str(v["requirement"]) for v in verdicts), packed.tobytes()


def unpack_verdicts(names: str, blobs: Sequence[bytes]) -> tuple[tuple[str, ...], np.ndarray]:
    """Runs of one set of requirements (``names``): their verdicts as an array of shape
    (runs, requirements) of :data:`PACKED`."""
    requirements = tuple(names.split(",")) if names else ()
    array = np.frombuffer(b"".join(blobs), dtype=PACKED)
    return requirements, array.reshape(len(blobs), len(requirements))
