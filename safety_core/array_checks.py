"""Compiled checks of small arrays the control loop makes every loop (numpy's ``isfinite(a)
.all()`` costs a microsecond and a half on five elements, this a fifth of that)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def all_finite(values: np.ndarray) -> bool:
    """Whether every element of the float array ``values`` is finite."""
    for value in values.flat:  # noqa: SIM110 (a generator in all() does not compile)
        if not math.isfinite(value):
            return False
    return True


@njit(cache=True, error_model="numpy")
def all_non_negative(values: np.ndarray) -> bool:
    """Whether every element of the float array ``values`` is finite and at least zero."""
    for value in values.flat:  # noqa: SIM110 (a generator in all() does not compile)
        if not (math.isfinite(value) and value >= 0.0):
            return False
    return True
