"""What one loop's accepted motor readings say, in one compiled call.

The supervisor's monitors all start from the same accepted readings: the joints they map to, the
measured needle and its Jacobian, and the motion the last command allowed the motors since the
previous loop. From those, the motion-consistency filter and the following-error monitor update,
and d_rcm and e_rcm are measured. :func:`measure_loop_kernel` runs that chain inside one
compiled call, because as a dozen small Python calls it cost several times its arithmetic.

It holds no rule of its own: each step is the kernel of the module that owns it (the
transmission, the chain kinematics, :mod:`safety_core.motion_consistency`,
:mod:`safety_core.following_error`, :mod:`safety_core.rcm_geometry`), on the monitors' own state
arrays (their ``kernel_arrays``), so that the monitors' public updates and this kernel are one
implementation; a test holds the two to each other.
"""

from __future__ import annotations

import math

import numpy as np

from safety_core.chain_kinematics import needle_points_and_jacobian_into
from safety_core.compiled import kernel
from safety_core.following_error import following_update_kernel, guarded_point_sensitivity
from safety_core.motion_consistency import consistency_update_kernel
from safety_core.rcm_geometry import rcm_deviation_kernel, rcm_line_error_kernel
from safety_core.transmission import joints_from_motors_into

FIGURES = (
    "worst_innovation_m",
    "consistency_tripped",
    "following_error_m",
    "following_tripped",
    "all_following",
    "d_rcm_m",
    "e_rcm_m",
)
"""The order of the kernel's ``figures`` output (flags as 0 or 1; d_rcm and e_rcm NaN when
not registered; a monitor's figures NaN and no trip when it was not updated)."""


@kernel
def measure_loop_kernel(
    motors: np.ndarray,
    targets: np.ndarray,
    command_origin: np.ndarray,
    speeds: np.ndarray,
    elapsed_s: float,
    unit_spacing_m: float,
    chain_joints: np.ndarray,
    needle: np.ndarray,
    consistency_state: np.ndarray,
    consistency_settings: np.ndarray,
    following_previous: np.ndarray,
    following_streaks: np.ndarray,
    following_accumulated: np.ndarray,
    following_settings: np.ndarray,
    tip_weight: float,
    budget_m: float,
    update_consistency: bool,
    update_following: bool,
    registered: bool,
    x_rcm: np.ndarray,
    lambda_ratio: float,
    q: np.ndarray,
    points: np.ndarray,
    jacobian: np.ndarray,
    figures: np.ndarray,
) -> None:
    """One loop's measurements from the accepted ``motors``, into ``q``, ``points`` (tip,
    base), ``jacobian`` ([J_tip; J_base]) and ``figures`` (:data:`FIGURES`). Each monitor with
    its ``update_*`` flag set (it must be anchored) advances its state in place; the other is
    left as it is (NaN and no trip in its figures), for the caller to anchor. The motion the
    last command allowed is its ``targets`` less the positions it was computed from
    (``command_origin``), each motor at most its commanded speed times ``elapsed_s``. The
    guarded point is ``tip_weight`` of the way from the base to the tip, with ``budget_m``."""
    n = q.shape[0]
    joints_from_motors_into(motors, unit_spacing_m, q)
    needle_points_and_jacobian_into(q, chain_joints, needle, np.empty((n, 6)), points, jacobian)
    reach = speeds * elapsed_s
    expected = np.minimum(np.maximum(targets - command_origin, -reach), reach)

    figures[:] = math.nan
    figures[1], figures[3], figures[4] = 0.0, 0.0, 1.0
    if update_consistency:
        innovation, drift = np.empty(n), np.empty(n)
        tripped = np.zeros(n, dtype=np.bool_)
        figures[0] = consistency_update_kernel(
            consistency_state,
            motors,
            expected,
            elapsed_s,
            consistency_settings,
            innovation,
            drift,
            tripped,
        )
        figures[1] = 1.0 if tripped.any() else 0.0

    tip, base = points[0], points[1]
    if update_following:
        sensitivity = guarded_point_sensitivity(
            jacobian, tip, base, motors, unit_spacing_m, tip_weight
        )
        error, astray = np.empty(n), np.zeros(n, dtype=np.bool_)
        figures[2], following_tripped = following_update_kernel(
            following_previous,
            following_streaks,
            following_accumulated,
            motors,
            expected,
            sensitivity,
            budget_m,
            following_settings,
            error,
            astray,
        )
        figures[3] = 1.0 if following_tripped else 0.0
        figures[4] = 0.0 if astray.any() else 1.0
    if registered:
        figures[5] = rcm_deviation_kernel(x_rcm, lambda_ratio, tip, base)
        figures[6] = rcm_line_error_kernel(x_rcm, tip, base)
