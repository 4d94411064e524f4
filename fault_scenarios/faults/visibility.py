"""When a fault that acts on motion becomes visible to the safety core: the visible-motion rule.

A stalled motor (or a frozen encoder) shows only while its motor is commanded to move: a motor
told to hold that holds looks like a healthy one. But "commanded to move" is not "given a speed
above zero" nor "given a new target": Algorithm 1 recomputes every motor's target from the
measured pose each loop and motor-speed planning gives every motor a speed for its share of the
Newton correction, so in a pivot about y the motors of the x axes (2 and 3) get a new target and
a positive speed in every loop, for sub-micrometre corrections. A stall of such a motor gives the
monitors nothing to see, and judging the safety core on it tests nothing.

What the monitors see of one loop's command is its **commanded displacement**, the ``u`` of
``safety_core/following_error.py`` and ``safety_core/motion_consistency.py``: the servo drives
each motor towards its target at its commanded speed, so the displacement the command asks for
is ``clip(target - origin, +-speed * period)``, ``origin`` the measured position the command was
computed from and ``period`` how long the command ran (what the next loop measures as its
period). The safety core computes exactly this in ``safety_core/loop_measurements.py`` before
both monitors read it. Neither the change of target (which in a pivot carries the last loop's
lag and the corrections, non-zero for every motor in every loop) nor the speed alone (the reach,
not the distance) is what the monitors compare the encoders with.

The following-error monitor's "does not follow" rule is the most sensitive reading of ``u`` for
a motor that does not move (its hazard budget at the RCM point and the Kalman consistency check
wait for errors of about 100 um): a motor is astray in a loop when ``|d - u| > follow_fraction
* |u| + floor_m``, and a stalled motor's measured displacement ``d`` is 0, so its stall is
visible in a loop iff ``|u| > follow_fraction * |u| + floor_m``, that is ``|u| > floor_m / (1 -
follow_fraction)`` (1 um a loop with the defaults; never when ``follow_fraction >= 1``).
:func:`visibly_commanded` applies it in the monitor's own form, with the run's own
:class:`FollowingErrorParams`; the injector (a fault's effective onset) and the FAULT-ESTOP
requirement (the time it is held to) both read it from here.
"""

from __future__ import annotations

import math

import numpy as np

from safety_core.following_error import FollowingErrorParams


def commanded_displacement_m(
    targets_m: np.ndarray,
    origin_m: np.ndarray,
    speeds_m_s: np.ndarray,
    period_s: float | np.ndarray,
) -> np.ndarray:
    """The displacement each motor's command asks for over its loop, as the monitors measure
    it: ``clip(target - origin, +-speed * period)``. Works on one loop (vectors of the five
    motors, a scalar period) or on a trace (loops x motors, one period per loop). A motor with
    no speed is asked for nothing, whatever its origin (a loop without valid readings commands
    no motion, and its origin may be NaN)."""
    targets = np.asarray(targets_m, dtype=float)
    reach = np.asarray(speeds_m_s, dtype=float) * np.asarray(period_s, dtype=float)[..., None]
    wanted = targets - np.asarray(origin_m, dtype=float)
    clipped = np.minimum(np.maximum(wanted, -reach), reach)
    return np.where(reach > 0.0, clipped, 0.0)


def visible_motion_threshold_m(following: FollowingErrorParams) -> float:
    """The commanded displacement beyond which a motor that does not move is astray for the
    following-error monitor: ``floor_m / (1 - follow_fraction)`` (inf: never)."""
    if following.follow_fraction >= 1.0:
        return math.inf
    return following.floor_m / (1.0 - following.follow_fraction)


def visibly_commanded(displacement_m: np.ndarray, following: FollowingErrorParams) -> np.ndarray:
    """Where a commanded displacement would make a motor that does not move astray: the
    following-error rule with a measured displacement of 0, in the monitor's own arithmetic."""
    size = np.abs(np.asarray(displacement_m, dtype=float))
    return size > following.follow_fraction * size + following.floor_m


def describe_visible_motion(following: FollowingErrorParams) -> str:
    """The rule in words, for notes and verdicts."""
    threshold = visible_motion_threshold_m(following)
    if not math.isfinite(threshold):
        return "never (follow_fraction >= 1: a motor that does not move is never astray)"
    return f"more than {threshold * 1e6:.3g} um in a loop"
