"""Compiled forward kinematics and Jacobians of a serial chain, for the per-loop hot paths.

The robot's model is defined by Pinocchio (:mod:`safety_core.kinematics`); this module evaluates
the same chain with numba-compiled code, because on a five-joint chain Pinocchio's Python-binding
overhead (several calls per evaluation) costs far more than the arithmetic. The closed-loop plant
evaluates its true geometry up to 10,000 times per simulated second and the Newton solver the
nominal one several times per loop; both use these kernels, and the tests hold them to Pinocchio.

A chain is two flat arrays (:class:`ChainArrays`): a joint table, one row per joint of its origin
in the parent joint's frame at q = 0 (placements are pure translations, as the robot description
allows), its unit axis and its kind; and the needle's tip and base points in the last joint's
frame. Few arguments matter: numba's dispatch costs about half a microsecond per array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.compiled import kernel

PRISMATIC = 0
REVOLUTE = 1


@dataclass(frozen=True, slots=True)
class ChainArrays:
    """A serial chain as the kernels take it (read-only arrays)."""

    joints: np.ndarray
    """(n, 7): origin (m, parent joint frame), unit axis (joint frame), kind."""
    needle_m: np.ndarray
    """(2, 3): the needle tip and base in the last joint's frame."""

    @classmethod
    def build(
        cls,
        origins_m: np.ndarray,
        axes: np.ndarray,
        kinds: np.ndarray,
        tip_m: np.ndarray,
        base_m: np.ndarray,
    ) -> ChainArrays:
        joints = np.column_stack([origins_m, axes, kinds.astype(float)])
        chain = cls(np.ascontiguousarray(joints), np.array([tip_m, base_m], dtype=float))
        chain.joints.setflags(write=False)
        chain.needle_m.setflags(write=False)
        return chain


@kernel
def needle_points_and_jacobian_into(
    q: np.ndarray,
    joints: np.ndarray,
    needle: np.ndarray,
    frames: np.ndarray,
    points: np.ndarray,
    jacobian: np.ndarray,
) -> None:
    """Fill ``points`` (2, 3) with the needle tip and base in the world frame at joints ``q`` and
    ``jacobian`` (6, n) with their stacked translational Jacobian [J_tip; J_base] in the world
    frame (Pinocchio's LOCAL_WORLD_ALIGNED); ``frames`` (n, 6) is scratch (each joint's world
    origin and axis). Allocation-free: the plant calls it at servo rate."""
    n = joints.shape[0]
    # The running rotation (row-major) and position of the current joint frame.
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    for i in range(n):
        ox, oy, oz = joints[i, 0], joints[i, 1], joints[i, 2]
        px += r00 * ox + r01 * oy + r02 * oz
        py += r10 * ox + r11 * oy + r12 * oz
        pz += r20 * ox + r21 * oy + r22 * oz
        x, y, z = joints[i, 3], joints[i, 4], joints[i, 5]
        ax = r00 * x + r01 * y + r02 * z
        ay = r10 * x + r11 * y + r12 * z
        az = r20 * x + r21 * y + r22 * z
        frames[i, 0], frames[i, 1], frames[i, 2] = px, py, pz
        frames[i, 3], frames[i, 4], frames[i, 5] = ax, ay, az
        if joints[i, 6] == PRISMATIC:
            px += q[i] * ax
            py += q[i] * ay
            pz += q[i] * az
        else:
            # Rodrigues' rotation about the joint's own axis, composed on the right.
            c, s = math.cos(q[i]), math.sin(q[i])
            v = 1.0 - c
            m00, m01, m02 = c + x * x * v, x * y * v - z * s, x * z * v + y * s
            m10, m11, m12 = y * x * v + z * s, c + y * y * v, y * z * v - x * s
            m20, m21, m22 = z * x * v - y * s, z * y * v + x * s, c + z * z * v
            r00, r01, r02 = (
                r00 * m00 + r01 * m10 + r02 * m20,
                r00 * m01 + r01 * m11 + r02 * m21,
                r00 * m02 + r01 * m12 + r02 * m22,
            )
            r10, r11, r12 = (
                r10 * m00 + r11 * m10 + r12 * m20,
                r10 * m01 + r11 * m11 + r12 * m21,
                r10 * m02 + r11 * m12 + r12 * m22,
            )
            r20, r21, r22 = (
                r20 * m00 + r21 * m10 + r22 * m20,
                r20 * m01 + r21 * m11 + r22 * m21,
                r20 * m02 + r21 * m12 + r22 * m22,
            )
    for k in range(2):
        x, y, z = needle[k, 0], needle[k, 1], needle[k, 2]
        points[k, 0] = px + r00 * x + r01 * y + r02 * z
        points[k, 1] = py + r10 * x + r11 * y + r12 * z
        points[k, 2] = pz + r20 * x + r21 * y + r22 * z
    for i in range(n):
        ax, ay, az = frames[i, 3], frames[i, 4], frames[i, 5]
        for k in range(2):
            row = 3 * k
            if joints[i, 6] == PRISMATIC:
                jacobian[row, i], jacobian[row + 1, i], jacobian[row + 2, i] = ax, ay, az
            else:
                d0 = points[k, 0] - frames[i, 0]
                d1 = points[k, 1] - frames[i, 1]
                d2 = points[k, 2] - frames[i, 2]
                jacobian[row, i] = ay * d2 - az * d1
                jacobian[row + 1, i] = az * d0 - ax * d2
                jacobian[row + 2, i] = ax * d1 - ay * d0


def needle_points_and_jacobian(
    q: np.ndarray, chain: ChainArrays
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tip, base, J) at ``q``: :func:`needle_points_and_jacobian_into` with fresh arrays."""
    n = chain.joints.shape[0]
    points, jacobian = np.empty((2, 3)), np.empty((6, n))
    needle_points_and_jacobian_into(
        np.asarray(q, dtype=float), chain.joints, chain.needle_m, np.empty((n, 6)), points, jacobian
    )
    return points[0], points[1], jacobian
