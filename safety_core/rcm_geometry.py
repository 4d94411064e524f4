"""RCM geometry of a straight needle: e_rcm (eq. 10), p_rcm and d_rcm (eq. 13), and lambda (eq. 7).

``lambda`` is the ratio with ``lambda * (x_base - x_tip) = x_base - x_rcm``: 1 puts the RCM at the
tip (needle just entering the trocar), smaller values mean a deeper needle.

* ``e_rcm`` is the distance of ``x_rcm`` from the needle *line*, used for step-size control.
* ``d_rcm`` is the distance of ``x_rcm`` from ``p_rcm``, the point at fraction ``lambda`` along the
  needle from the base, used by the safety monitor: it also sees axial slip of the needle through
  the trocar, which ``e_rcm`` cannot.

Written with scalar arithmetic on 3-vectors and compiled (numba, the ``*_kernel`` functions):
these run several times per control loop, inside Algorithm 1's compiled step and, through the
public functions, from Python (the monitors), one definition for both. The public functions
take any three real numbers per point (a list, a tuple, an array); the kernels float arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from safety_core.compiled import kernel

Vector = Sequence[float]


@kernel
def rcm_line_error_kernel(x_rcm: Vector, x_tip: Vector, x_base: Vector) -> float:
    """:func:`rcm_line_error` on float arrays."""
    ax, ay, az = x_rcm[0] - x_tip[0], x_rcm[1] - x_tip[1], x_rcm[2] - x_tip[2]
    bx, by, bz = x_tip[0] - x_base[0], x_tip[1] - x_base[1], x_tip[2] - x_base[2]
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    length = math.sqrt(bx * bx + by * by + bz * bz)
    return math.sqrt(cx * cx + cy * cy + cz * cz) / length


@kernel
def rcm_point_kernel(lambda_ratio: float, x_tip: Vector, x_base: Vector) -> tuple:
    """:func:`rcm_point` on float arrays."""
    return (
        x_base[0] - lambda_ratio * (x_base[0] - x_tip[0]),
        x_base[1] - lambda_ratio * (x_base[1] - x_tip[1]),
        x_base[2] - lambda_ratio * (x_base[2] - x_tip[2]),
    )


@kernel
def rcm_deviation_kernel(x_rcm: Vector, lam: float, x_tip: Vector, x_base: Vector) -> float:
    """:func:`rcm_deviation` on float arrays."""
    px, py, pz = rcm_point_kernel(lam, x_tip, x_base)
    return math.sqrt((x_rcm[0] - px) ** 2 + (x_rcm[1] - py) ** 2 + (x_rcm[2] - pz) ** 2)


def lambda_of_projection(x_rcm: Vector, x_tip: Vector, x_base: Vector) -> float:
    """The lambda of the point on the needle line nearest ``x_rcm``.

    Used to register the RCM and as a check; the controller tracks lambda from commanded motion
    (eq. 8), so that ``d_rcm`` also reports slip along the needle.
    """
    bx, by, bz = x_base[0] - x_tip[0], x_base[1] - x_tip[1], x_base[2] - x_tip[2]
    rx, ry, rz = x_base[0] - x_rcm[0], x_base[1] - x_rcm[1], x_base[2] - x_rcm[2]
    return (rx * bx + ry * by + rz * bz) / (bx * bx + by * by + bz * bz)


def _point(values: Vector) -> np.ndarray:
    if type(values) is np.ndarray and values.dtype == np.float64 and values.shape == (3,):
        return values  # the common case: the loop's own arrays
    return np.array([float(values[0]), float(values[1]), float(values[2])])


def rcm_line_error(x_rcm: Vector, x_tip: Vector, x_base: Vector) -> float:
    """e_rcm (eq. 10): |(x_rcm - x_tip) x (x_tip - x_base)| / |x_tip - x_base|, in metres."""
    return rcm_line_error_kernel(_point(x_rcm), _point(x_tip), _point(x_base))


def rcm_point(lambda_ratio: float, x_tip: Vector, x_base: Vector) -> tuple[float, float, float]:
    """p_rcm: the point at fraction ``lambda`` along the needle from the base (eq. 7 solved)."""
    return rcm_point_kernel(float(lambda_ratio), _point(x_tip), _point(x_base))


def rcm_deviation(x_rcm: Vector, lambda_ratio: float, x_tip: Vector, x_base: Vector) -> float:
    """d_rcm (eq. 13): |x_rcm - p_rcm| with p_rcm from the (measured) needle points, in metres."""
    return rcm_deviation_kernel(_point(x_rcm), float(lambda_ratio), _point(x_tip), _point(x_base))
