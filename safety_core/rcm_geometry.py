"""RCM geometry of a straight needle: e_rcm (eq. 10), p_rcm and d_rcm (eq. 13), and lambda (eq. 7).

``lambda`` is the ratio with ``lambda * (x_base - x_tip) = x_base - x_rcm``: 1 puts the RCM at the
tip (needle just entering the trocar), smaller values mean a deeper needle.

* ``e_rcm`` is the distance of ``x_rcm`` from the needle *line*, used for step-size control.
* ``d_rcm`` is the distance of ``x_rcm`` from ``p_rcm``, the point at fraction ``lambda`` along the
  needle from the base, used by the safety monitor: it also sees axial slip of the needle through
  the trocar, which ``e_rcm`` cannot.

Written with scalar arithmetic on 3-vectors and compiled (numba): these run several times per
control loop, from Python (the monitors) and inside Algorithm 1's compiled step, one definition
for both. Points are 3-element arrays or tuples of floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from numba import njit

Vector = Sequence[float]


@njit(cache=True)
def rcm_line_error(x_rcm: Vector, x_tip: Vector, x_base: Vector) -> float:
    """e_rcm (eq. 10): |(x_rcm - x_tip) x (x_tip - x_base)| / |x_tip - x_base|, in metres."""
    ax, ay, az = x_rcm[0] - x_tip[0], x_rcm[1] - x_tip[1], x_rcm[2] - x_tip[2]
    bx, by, bz = x_tip[0] - x_base[0], x_tip[1] - x_base[1], x_tip[2] - x_base[2]
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    length = math.sqrt(bx * bx + by * by + bz * bz)
    return math.sqrt(cx * cx + cy * cy + cz * cz) / length


@njit(cache=True)
def rcm_point(lambda_ratio: float, x_tip: Vector, x_base: Vector) -> tuple[float, float, float]:
    """p_rcm: the point at fraction ``lambda`` along the needle from the base (eq. 7 solved)."""
    return (
        x_base[0] - lambda_ratio * (x_base[0] - x_tip[0]),
        x_base[1] - lambda_ratio * (x_base[1] - x_tip[1]),
        x_base[2] - lambda_ratio * (x_base[2] - x_tip[2]),
    )


@njit(cache=True)
def rcm_deviation(x_rcm: Vector, lambda_ratio: float, x_tip: Vector, x_base: Vector) -> float:
    """d_rcm (eq. 13): |x_rcm - p_rcm| with p_rcm from the (measured) needle points, in metres."""
    px, py, pz = rcm_point(lambda_ratio, x_tip, x_base)
    return math.sqrt((x_rcm[0] - px) ** 2 + (x_rcm[1] - py) ** 2 + (x_rcm[2] - pz) ** 2)


def lambda_of_projection(x_rcm: Vector, x_tip: Vector, x_base: Vector) -> float:
    """The lambda of the point on the needle line nearest ``x_rcm``.

    Used to register the RCM and as a check; the controller tracks lambda from commanded motion
    (eq. 8), so that ``d_rcm`` also reports slip along the needle.
    """
    bx, by, bz = x_base[0] - x_tip[0], x_base[1] - x_tip[1], x_base[2] - x_tip[2]
    rx, ry, rz = x_base[0] - x_rcm[0], x_base[1] - x_rcm[1], x_base[2] - x_rcm[2]
    return (rx * bx + ry * by + rz * bz) / (bx * bx + by * by + bz * bz)
