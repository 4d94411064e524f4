"""Parameter distributions of scenario files, sampled once per run from the run's generator.

A scenario value is either fixed (a number, string or boolean) or a distribution, written in
TOML as a one-key table:

    magnitude_m = 20.0e-6                      # fixed
    magnitude_m = { uniform = [10e-6, 50e-6] } # uniform in [low, high]
    magnitude_m = { normal = [30e-6, 5e-6] }   # mean, standard deviation
    motor = { choice = [0, 1, 2, 3] }          # one of the values, equally likely

Every distribution also knows its support (``bounds``), so a worst-case search can explore it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safety_core.validation import ConfigError

KINDS = ("uniform", "normal", "choice")


@dataclass(frozen=True, slots=True)
class Fixed:
    value: Any

    def sample(self, rng: np.random.Generator) -> Any:
        return self.value

    def describe(self) -> Any:
        return self.value


@dataclass(frozen=True, slots=True)
class Uniform:
    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def describe(self) -> Any:
        return {"uniform": [self.low, self.high]}


@dataclass(frozen=True, slots=True)
class Normal:
    mean: float
    std: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mean, self.std))

    def describe(self) -> Any:
        return {"normal": [self.mean, self.std]}


@dataclass(frozen=True, slots=True)
class Choice:
    values: tuple[Any, ...]

    def sample(self, rng: np.random.Generator) -> Any:
        return self.values[int(rng.integers(len(self.values)))]

    def describe(self) -> Any:
        return {"choice": list(self.values)}


Distribution = Fixed | Uniform | Normal | Choice


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def parse_distribution(value: object, field: str, source: str | None = None) -> Distribution:
    """A scenario value as a distribution; bad input is a :class:`ConfigError` naming ``field``."""
    if not isinstance(value, Mapping):
        if isinstance(value, bool | str) or _number(value):
            return Fixed(value)
        raise ConfigError(
            field, f"must be a number, string, boolean or a distribution, got {value!r}", source
        )
    if len(value) != 1 or next(iter(value)) not in KINDS:
        raise ConfigError(
            field,
            f"a distribution is one of {{uniform = [low, high]}}, {{normal = [mean, std]}}, "
            f"{{choice = [...]}}; got {dict(value)!r}",
            source,
        )
    kind, arguments = next(iter(value.items()))
    if not isinstance(arguments, Sequence) or isinstance(arguments, str) or not arguments:
        raise ConfigError(f"{field}.{kind}", f"must be a non-empty list, got {arguments!r}", source)
    if kind == "choice":
        return Choice(tuple(arguments))
    if len(arguments) != 2 or not all(_number(a) for a in arguments):
        raise ConfigError(f"{field}.{kind}", f"must be two numbers, got {arguments!r}", source)
    first, second = float(arguments[0]), float(arguments[1])
    if kind == "uniform":
        if second < first:
            raise ConfigError(f"{field}.uniform", f"needs low <= high, got {arguments!r}", source)
        return Uniform(first, second)
    if second < 0.0:
        raise ConfigError(f"{field}.normal", f"needs std >= 0, got {arguments!r}", source)
    return Normal(first, second)
