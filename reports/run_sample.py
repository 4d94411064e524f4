"""A scenario's runs as the regression gate compares them: columns, and their compact encoding.

The gate needs, of each run, its index, its seed, its worst true deviation and, per requirement,
whether it judged the run, whether it applied, whether it held and its worst value.
:class:`ScenarioRuns` keeps them as numpy columns (a 100,000-run campaign in a few MB of memory,
where a dictionary per run took hundreds), and :func:`encode_runs` writes them into a baseline
file as zlib-compressed little-endian arrays in base64 (``rcm-bench-baseline/3``: a few MB for
100,000 runs, and exact: float64 values, read back bit for bit).
"""

from __future__ import annotations

import base64
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from reports.errors import ReportError


@dataclass(frozen=True, slots=True)
class RequirementRuns:
    """One requirement's verdict in each run of a :class:`ScenarioRuns`."""

    judged: np.ndarray
    applicable: np.ndarray
    passed: np.ndarray
    worst: np.ndarray
    """NaN where the verdict kept no worst value."""

    def take(self, positions: np.ndarray) -> RequirementRuns:
        return RequirementRuns(
            self.judged[positions],
            self.applicable[positions],
            self.passed[positions],
            self.worst[positions],
        )

    @property
    def failed(self) -> np.ndarray:
        return self.judged & self.applicable & ~self.passed

    @property
    def values(self) -> np.ndarray:
        """Each run's worst value; a failure without a bound (a fault never detected) is +inf;
        NaN where the requirement did not apply (or held with no value)."""
        applies = self.judged & self.applicable
        unbounded = applies & np.isnan(self.worst) & ~self.passed
        return np.where(unbounded, math.inf, np.where(applies, self.worst, math.nan))


@dataclass(frozen=True, slots=True)
class ScenarioRuns:
    """A scenario's runs, a column each, in run order."""

    index: np.ndarray
    seed: np.ndarray
    worst_true_deviation_m: np.ndarray
    requirements: Mapping[str, RequirementRuns]

    def __len__(self) -> int:
        return len(self.index)

    def take(self, positions: np.ndarray) -> ScenarioRuns:
        return ScenarioRuns(
            self.index[positions],
            self.seed[positions],
            self.worst_true_deviation_m[positions],
            {name: r.take(positions) for name, r in self.requirements.items()},
        )

    def judged_by(self) -> set[str]:
        """The requirements that judged at least one of the runs."""
        return {name for name, r in self.requirements.items() if r.judged.any()}

    def failed(self, requirement: str) -> np.ndarray:
        judged = self.requirements.get(requirement)
        return np.zeros(len(self), dtype=bool) if judged is None else judged.failed

    def values(self, requirement: str) -> np.ndarray:
        judged = self.requirements.get(requirement)
        return np.full(len(self), math.nan) if judged is None else judged.values

    def applicable(self, requirement: str) -> np.ndarray:
        judged = self.requirements.get(requirement)
        if judged is None:
            return np.zeros(len(self), dtype=bool)
        return judged.judged & judged.applicable

    @classmethod
    def of_dicts(cls, runs: Sequence[Mapping[str, Any]]) -> ScenarioRuns:
        """From a baseline of schema 2's runs (a dictionary each)."""
        names = sorted({name for run in runs for name in run.get("verdicts", {})})
        size = len(runs)
        requirements = {}
        for name in names:
            judged, applicable, passed = (np.zeros(size, dtype=bool) for _ in range(3))
            worst = np.full(size, math.nan)
            for position, run in enumerate(runs):
                verdict = run["verdicts"].get(name)
                if verdict is None:
                    continue
                judged[position] = True
                applicable[position] = bool(verdict["applicable"])
                passed[position] = bool(verdict["passed"])
                if verdict.get("worst") is not None:
                    worst[position] = float(verdict["worst"])
            requirements[name] = RequirementRuns(judged, applicable, passed, worst)
        return cls(
            index=np.array([run["index"] for run in runs], dtype=np.int64),
            seed=np.array([run["seed"] for run in runs], dtype=np.int64),
            worst_true_deviation_m=np.array(
                [run.get("worst_true_deviation_m") for run in runs], dtype=float
            ),
            requirements=requirements,
        )


def _array(values: np.ndarray, dtype: str) -> dict[str, Any]:
    data = np.ascontiguousarray(values, dtype=dtype).tobytes()
    return {"dtype": dtype, "zlib_base64": base64.b64encode(zlib.compress(data, 6)).decode()}


def _read(entry: Any, size: int, where: str) -> np.ndarray:
    try:
        data = zlib.decompress(base64.b64decode(entry["zlib_base64"], validate=True))
        values = np.frombuffer(data, dtype=np.dtype(entry["dtype"]))
    except (KeyError, TypeError, ValueError, zlib.error) as error:
        raise ReportError(where, f"is not an encoded array ({error})") from None
    if len(values) != size:
        raise ReportError(where, f"holds {len(values)} values, the runs are {size}")
    return values


_FLAGS = ("judged", "applicable", "passed")


def encode_runs(runs: ScenarioRuns) -> dict[str, Any]:
    """The runs as a baseline of schema 3 stores them."""
    return {
        "count": len(runs),
        "index": _array(runs.index, "<i8"),
        "seed": _array(runs.seed, "<i8"),
        "worst_true_deviation_m": _array(runs.worst_true_deviation_m, "<f8"),
        "requirements": {
            name: {
                **{flag: _array(getattr(r, flag), "u1") for flag in _FLAGS},
                "worst": _array(r.worst, "<f8"),
            }
            for name, r in sorted(runs.requirements.items())
        },
    }


def decode_runs(entry: Any, where: str) -> ScenarioRuns:
    """What :func:`encode_runs` wrote (``where``: the field, for errors)."""
    if not isinstance(entry, Mapping) or not isinstance(entry.get("count"), int):
        raise ReportError(where, "missing or not encoded runs (count, index, seed, ...)")
    size = entry["count"]
    requirements = {}
    for name, columns in (entry.get("requirements") or {}).items():
        if not isinstance(columns, Mapping):
            raise ReportError(f"{where}.requirements.{name}", "not a table")
        flags = [_read(columns.get(f), size, f"{where}.requirements.{name}.{f}") for f in _FLAGS]
        worst = _read(columns.get("worst"), size, f"{where}.requirements.{name}.worst")
        requirements[name] = RequirementRuns(*(f.astype(bool) for f in flags), worst.copy())
    return ScenarioRuns(
        index=_read(entry.get("index"), size, f"{where}.index").astype(np.int64),
        seed=_read(entry.get("seed"), size, f"{where}.seed").astype(np.int64),
        worst_true_deviation_m=_read(
            entry.get("worst_true_deviation_m"), size, f"{where}.worst_true_deviation_m"
        ).copy(),
        requirements=requirements,
    )
