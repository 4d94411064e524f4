"""What a run's figures were computed on, and how two computations of the same run compare.

Reproducibility, as it is:

* **the same platform** (CPU model and features as numba compiles for them, the versions of
  Python, numpy, numba, llvmlite, scipy and Pinocchio, the C library, the kernels' build
  options): every run is bit-identical, with any number of workers;
* **another platform**: the same seeds, run order, verdicts and counts, and every figure within
  :data:`RELATIVE_TOLERANCE` of the other's. numba compiles the kernels for the host CPU, glibc
  picks its maths routines by CPU, and numpy's own routines change between versions
  (``np.percentile`` between 1.26 and 2.x, for one), so the last bits of a figure may differ.

:func:`platform_identity` describes this process's platform, with a short fingerprint; every
stored run records the fingerprint of the platform that computed it (the store keeps the
descriptions). :func:`compare_figures` compares two results of the same computation (a stored
run and its replay, a summary and its pinned copy): what is discrete (verdicts, counts, seeds,
names, modes) exactly, each floating-point figure within the tolerance, and says whether the
two are bit-identical, within tolerance, or which figures differ and by how much.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import platform
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from reports.campaign_results import describe_platform
from safety_core.compiled import KERNEL_BUILD

__all__ = [
    "ABSOLUTE_TOLERANCE",
    "RELATIVE_TOLERANCE",
    "FigureComparison",
    "FigureDifference",
    "ReplayCheck",
    "compare_figures",
    "describe_platform",
    "platform_identity",
    "replay_check",
    "tolerance_record",
]

RELATIVE_TOLERANCE = 1.0e-5
"""How far a figure may move between platforms, relative to the larger of the two values.
Sized by ``benchmarks/cross_build.py``: the fault catalogue (330 runs) compiled with and without
floating-point contraction moved no verdict and no discrete outcome, and every figure by at
most 1.2e-7 relative (p99 7e-11); the tolerance is the power of ten at least ten times that."""
ABSOLUTE_TOLERANCE = 1.0e-15
"""Below this (metres, seconds: a femtometre) two figures are the same whatever their ratio:
a deviation of 1e-18 m on one platform and 0 on another is no difference."""
UNCOMPARED_FIELDS = frozenset({"detail", "when_s"})
"""Compared for bit-identity only, not across platforms: a verdict's ``detail`` is text rendered
from figures (a last digit may differ; the figures it renders are compared), and its ``when_s``
is the time its worst value was reached, an argmax: where the signal is flat to 1e-14 (12 of
the 330 cross-build runs, OCT and tissue runs) the last bits choose another loop.
The worst value itself is compared."""

_PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "pin", "rtamt")


def tolerance_record() -> dict[str, float]:
    """The tolerance figures are compared to between platforms, as summaries record it."""
    return {"relative": RELATIVE_TOLERANCE, "absolute": ABSOLUTE_TOLERANCE}


@functools.cache
def platform_identity() -> dict[str, Any]:
    """This process's platform, as the figures depend on it, with its ``id`` (a fingerprint of
    the rest)."""
    identity: dict[str, Any] = {
        "cpu": _cpu_model(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "libc": " ".join(platform.libc_ver()).strip() or None,
        **{name: _version(name) for name in _PACKAGES},
        **_compile_target(),
        "kernel_build": KERNEL_BUILD.name,
    }
    text = json.dumps(identity, sort_keys=True)
    identity["id"] = hashlib.sha256(text.encode()).hexdigest()[:12]
    return identity


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or None


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _compile_target() -> dict[str, Any]:
    """The CPU numba compiles the kernels for: its name and a fingerprint of its features (as
    LLVM reports them, or as NUMBA_CPU_NAME and NUMBA_CPU_FEATURES override them)."""
    from llvmlite import binding
    from numba.core import config  # importing numba initialises LLVM's native target

    name = config.CPU_NAME or binding.get_host_cpu_name()
    features = config.CPU_FEATURES
    if features is None:
        features = binding.get_host_cpu_features().flatten()
    digest = hashlib.sha256(str(features).encode()).hexdigest()[:12]
    return {"numba_cpu": name, "numba_cpu_features": digest}


# -- comparing two computations of the same thing ------------------------------------------------


@dataclass(frozen=True, slots=True)
class FigureDifference:
    """One figure that differs: where, the two values, and how far apart relative to the
    larger (inf where one is missing or not finite)."""

    path: str
    expected: Any
    actual: Any
    relative: float

    def describe(self) -> str:
        relative = "" if math.isinf(self.relative) else f" (relative {self.relative:.2g})"
        return f"{self.path}: {self.expected!r} -> {self.actual!r}{relative}"


@dataclass(frozen=True, slots=True)
class FigureComparison:
    """Two computations of the same thing, compared."""

    identical: bool
    """Every value equal, to the last bit."""
    mismatches: tuple[FigureDifference, ...]
    """Discrete values that differ (a verdict, a count, a name), or structure."""
    differences: tuple[FigureDifference, ...]
    """Floating-point figures that differ at all, beyond the tolerance or not."""
    relative_tolerance: float

    @property
    def beyond_tolerance(self) -> tuple[FigureDifference, ...]:
        return tuple(d for d in self.differences if d.relative > self.relative_tolerance)

    @property
    def within_tolerance(self) -> bool:
        """The same discrete values, and every figure within the tolerance."""
        return not self.mismatches and not self.beyond_tolerance

    @property
    def largest(self) -> FigureDifference | None:
        return max(self.differences, key=lambda d: d.relative, default=None)

    def verdict(self) -> str:
        """``bit-identical``, ``within tolerance`` or ``DIFFERENT``, in words."""
        if self.identical:
            return "bit-identical"
        if self.within_tolerance:
            largest = self.largest
            if largest is None:
                return (
                    "within tolerance (every figure equal; only a worst value's time or a "
                    "verdict's text differs)"
                )
            return (
                f"within tolerance (every figure within {self.relative_tolerance:g} relative; "
                f"the largest difference {largest.relative:.2g}, {largest.path})"
            )
        shown = [*self.mismatches, *self.beyond_tolerance]
        listed = "; ".join(d.describe() for d in shown[:3])
        more = f"; and {len(shown) - 3} more" if len(shown) > 3 else ""
        return f"DIFFERENT: {listed}{more}"


def compare_figures(
    expected: Any,
    actual: Any,
    relative_tolerance: float = RELATIVE_TOLERANCE,
    absolute_tolerance: float = ABSOLUTE_TOLERANCE,
    ignore: Callable[[str], bool] | None = None,
) -> FigureComparison:
    """Compare two JSON-like structures (mappings, sequences, scalars): booleans, integers,
    strings and None exactly (verdicts, counts, seeds, run order, names), floats within
    ``relative_tolerance`` of the larger of the two, or ``absolute_tolerance`` apart. Keys in
    :data:`UNCOMPARED_FIELDS` count only for bit-identity; paths ``ignore`` names not at all."""
    mismatches: list[FigureDifference] = []
    differences: list[FigureDifference] = []
    identical = [True]

    def visit(path: str, a: Any, b: Any) -> None:
        if ignore is not None and ignore(path):
            return
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            for key in sorted(set(a) | set(b), key=str):
                if key in UNCOMPARED_FIELDS:
                    identical[0] = identical[0] and a.get(key) == b.get(key)
                    continue
                where = f"{path}.{key}" if path else str(key)
                if key not in a or key not in b:
                    identical[0] = False
                    mismatches.append(FigureDifference(where, a.get(key), b.get(key), math.inf))
                else:
                    visit(where, a[key], b[key])
            return
        if _is_sequence(a) and _is_sequence(b):
            if len(a) != len(b):
                identical[0] = False
                mismatches.append(FigureDifference(path, len(a), len(b), math.inf))
                return
            for index, (x, y) in enumerate(zip(a, b, strict=True)):
                visit(f"{path}[{index}]", x, y)
            return
        if _is_figure(a) and _is_figure(b):
            if _same_bits(a, b):
                return
            identical[0] = False
            relative = _relative(float(a), float(b), absolute_tolerance)
            differences.append(FigureDifference(path, a, b, relative))
            return
        if type(a) is not type(b) or a != b:
            identical[0] = False
            mismatches.append(FigureDifference(path, a, b, math.inf))

    visit("", expected, actual)
    return FigureComparison(
        identical=identical[0],
        mismatches=tuple(mismatches),
        differences=tuple(differences),
        relative_tolerance=relative_tolerance,
    )


def _is_sequence(value: Any) -> bool:
    return isinstance(value, Sequence) and not isinstance(value, str | bytes)


def _is_figure(value: Any) -> bool:
    """A floating-point figure (integers are counts, compared exactly)."""
    return isinstance(value, float)


def _same_bits(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _relative(a: float, b: float, absolute_tolerance: float) -> float:
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    gap = abs(a - b)
    if gap <= absolute_tolerance:
        return 0.0
    return gap / max(abs(a), abs(b))


@dataclass(frozen=True, slots=True)
class ReplayCheck:
    """A stored run against its replay: the figures compared, whether both were computed on
    one platform, and what that asks of them."""

    comparison: FigureComparison
    same_platform: bool

    @property
    def reproduced(self) -> bool:
        """Bit-identical on the platform that recorded the run; elsewhere, the same verdicts
        and counts and every figure within tolerance."""
        if self.same_platform:
            return self.comparison.identical
        return self.comparison.within_tolerance

    @property
    def verdict(self) -> str:
        words = self.comparison.verdict()
        if self.same_platform and not self.comparison.identical:
            return (
                f"DIFFERENT on the platform that recorded it (it should be bit-identical): {words}"
            )
        return words


def replay_check(stored: Any, replayed: Any) -> ReplayCheck:
    """Every figure of a stored run beside its replay (its wall time apart): two
    :class:`~fault_scenarios.campaigns.campaign.RunRecord` of one run."""
    comparison = compare_figures(
        stored.as_dict(), replayed.as_dict(), ignore=lambda path: path == "wall_s"
    )
    same = stored.platform is not None and replayed.platform is not None
    same = same and stored.platform["id"] == replayed.platform["id"]  # type: ignore[index]
    return ReplayCheck(comparison, same)
