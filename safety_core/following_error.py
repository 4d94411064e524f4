"""Following-error monitor: commanded against measured motor motion, sized by the hazard.

Each loop every motor was asked to move by ``u`` (its command: towards the target at the
commanded speed over the elapsed loop, from where it was measured) and moved by ``d`` (measured
now minus measured then). Its following error is ``f = d - u``. Two rules read it:

* **A motor that does not follow.** ``|f| > follow_fraction * |u| + floor_m`` means the motor
  missed more than half of its commanded displacement, moved while told to hold, or moved
  further than told: a stall, lost steps, a runaway, or an encoder that froze (its reading
  stops while the motor is commanded on). ``streak_loops`` such loops in a row trip, at any
  speed: the fraction scales with the speed commanded, the floor (ten encoder counts) only
  keeps quantisation and noise out. Healthy motors miss 7 % of their displacement to the
  servo's lag, and up to 22 % under a sclera ten times stiffer (measured on the bench's plant).
* **The hazard budget.** The motor errors are mapped onto the needle's *guarded point*, the
  RCM point (or, unregistered and in insertion, the tip), across the needle:
  ``e = G f`` with ``G`` the point's lateral motion per metre of each motor (from the
  Jacobian at the measured pose). Falling behind along the commanded path is slowness, not a
  hazard (every motor lags alike), so the part of ``e`` that lags along the commanded motion
  ``G u`` is excused, up to ``lag_fraction`` of that motion; what leaves the path, runs ahead
  of it, or lags further accumulates. The RCM point is commanded across the needle only
  Algorithm 1's correction (at most 10 um a loop), so a fault that moves it slower than the
  correction can follow is not this monitor's to see: it shows in d_rcm, which lowers Vmax at
  kappa eps and stops at eps. The sum leaks
  ``leak_m`` per loop, what the controller's own correction removes of small residuals, and
  trips when waiting one more loop at this loop's error could take it past the budget
  (``|A| + |e| >= budget``): ``budget_fraction`` of eps at the trocar, ``insertion_budget_m``
  at the tip in insertion. So the faster a fault moves the needle, the sooner it trips, and a
  fault that moves the point by a full budget in one loop trips in that loop.

Healthy pivots on the plant move the guarded point off its path by at most 0.4 um a loop; a
stalled motor at 6 deg/s by 120 um.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.array_checks import motor_vector
from safety_core.compiled import kernel
from safety_core.transmission import joint_jacobian_of
from safety_core.validation import (
    ConfigError,
    require_in_range,
    require_int_in_range,
    require_non_negative,
    require_positive,
)

MOTORS = 5
MIN_PATH_M = 1.0e-6
"""Below this commanded motion of the guarded point there is no path to lag along."""


@dataclass(frozen=True, kw_only=True, slots=True)
class FollowingErrorParams:
    follow_fraction: float = 0.5
    """A motor missing more than this fraction of its commanded displacement does not follow."""
    floor_m: float = 0.5e-6
    """Ten encoder counts: quantisation and noise never make a following error this large."""
    streak_loops: int = 3
    """Loops in a row a motor may fail to follow before the e-stop (45 ms)."""
    budget_fraction: float = 0.1
    """How far motor errors may move the RCM point across the needle before the e-stop, as a
    fraction of eps: a tenth, so that what the encoders cannot see (the eye turning under the
    cannula, up to 0.6 mm in the fault scenarios) and the budget stay under eps."""
    insertion_budget_m: float = 20.0e-6
    """In insertion: how far motor errors may move the tip across the needle, under the 25 um
    of lateral motion the retina tolerates (a tenth of its thickness)."""
    lag_fraction: float = 1.0
    """How much of the guarded point's commanded motion a lag along it may miss and still be
    slowness. The whole of it: across the needle, the RCM point is commanded only Algorithm 1's
    correction, and at 9 deg/s the trocar's load makes unit A's motors lag 7 % and 11 %, a
    differential lag that undoes the correction every loop on a healthy robot (a quarter of
    it e-stopped 6 of 100 healthy pivots). A fault that moves the point slower than the
    correction can follow is left to the d_rcm monitors (Vmax lowered at kappa eps, the
    e-stop at eps)."""
    leak_m: float = 2.0e-6
    """Per loop, what the accumulated error forgets: five times the 0.4 um a healthy loop
    moves the guarded point off its path."""
    guard_point: bool = True
    """The hazard budget at the guarded point, a deviation stop in all but name: the paper's
    reference configuration runs without it, as it runs without the d_rcm stop (SPEC §3)."""

    def __post_init__(self) -> None:
        require_positive("follow_fraction", self.follow_fraction)
        require_non_negative("floor_m", self.floor_m)
        require_int_in_range("streak_loops", self.streak_loops, 1, 1_000_000)
        require_positive("budget_fraction", self.budget_fraction)
        require_positive("insertion_budget_m", self.insertion_budget_m)
        require_non_negative("leak_m", self.leak_m)
        require_in_range("lag_fraction", self.lag_fraction, 0.0, 1.0)
        if not isinstance(self.guard_point, bool):
            raise ConfigError("guard_point", "must be true or false")


@dataclass(frozen=True, slots=True)
class FollowingCheck:
    error_m: np.ndarray
    """Each motor's following error this loop (zeros when re-anchored)."""
    not_following: tuple[int, ...]
    """Motors whose error is beyond their allowance this loop."""
    accumulated_m: float
    """The guarded point's accumulated uncommanded lateral motion."""
    tripped: bool

    @property
    def following(self) -> bool:
        return not self.not_following


class FollowingErrorMonitor:
    """Per-motor following errors and their accumulated effect on the guarded point."""

    __slots__ = ("_accumulated", "_anchored", "_previous", "_settings", "_streaks", "params")

    def __init__(self, params: FollowingErrorParams | None = None) -> None:
        self.params = params or FollowingErrorParams()
        p = self.params
        self._settings = np.array(
            [
                p.follow_fraction,
                p.floor_m,
                float(p.streak_loops),
                p.lag_fraction,
                p.leak_m,
                1.0 if p.guard_point else 0.0,
            ]
        )
        self._previous = np.zeros(MOTORS)
        self._anchored = False
        self._streaks = np.zeros(MOTORS, dtype=np.int64)
        self._accumulated = np.zeros(3)

    def reset(self) -> None:
        """Forget everything: the next update only anchors (a gap in the readings, a reset)."""
        self._anchored = False
        self._streaks[:] = 0
        self._accumulated[:] = 0.0

    def skip(self) -> None:
        """This loop had no valid readings: the next displacement spans a gap, so re-anchor."""
        self._anchored = False

    def anchor(self, measured_m: np.ndarray) -> None:
        """Measure the next displacement from ``measured_m`` (what an update does when the
        monitor has no previous readings)."""
        self._previous[:] = motor_vector(measured_m, "measured_m", MOTORS)
        self._anchored = True

    @property
    def accumulated_m(self) -> float:
        return math.hypot(*self._accumulated.tolist())

    @property
    def anchored(self) -> bool:
        """Whether the last update had readings to measure the next displacement from."""
        return self._anchored

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(previous readings, streaks, accumulated error, settings) as
        :func:`following_update_kernel` and the supervisor's loop kernel
        (:mod:`safety_core.loop_measurements`) update them in place, once :attr:`anchored`."""
        return self._previous, self._streaks, self._accumulated, self._settings

    def update(
        self,
        measured_m: np.ndarray,
        expected_displacement_m: np.ndarray,
        sensitivity: np.ndarray,
        budget_m: float,
    ) -> FollowingCheck:
        """One loop: ``measured_m`` now, the displacement the last command asked for, the
        guarded point's lateral motion per metre of each motor (3 x 5) and the budget."""
        measured = motor_vector(measured_m, "measured_m", MOTORS)
        commanded = motor_vector(expected_displacement_m, "expected_displacement_m", MOTORS)
        sensitivity = np.asarray(sensitivity, dtype=float)
        if sensitivity.shape != (3, MOTORS):
            raise ValueError(f"sensitivity: 3 x {MOTORS}, got shape {sensitivity.shape}")
        if not self._anchored:
            self.anchor(measured)
            return FollowingCheck(np.zeros(MOTORS), (), self.accumulated_m, False)
        error, astray = np.empty(MOTORS), np.zeros(MOTORS, dtype=np.bool_)
        accumulated, tripped = following_update_kernel(
            self._previous,
            self._streaks,
            self._accumulated,
            measured,
            commanded,
            sensitivity,
            float(budget_m),
            self._settings,
            error,
            astray,
        )
        not_following = tuple(int(i) for i in np.flatnonzero(astray)) if astray.any() else ()
        return FollowingCheck(error, not_following, accumulated, tripped)


@kernel
def following_update_kernel(
    previous: np.ndarray,
    streaks: np.ndarray,
    accumulated: np.ndarray,
    measured: np.ndarray,
    commanded: np.ndarray,
    sensitivity: np.ndarray,
    budget_m: float,
    settings: np.ndarray,
    error: np.ndarray,
    astray: np.ndarray,
) -> tuple[float, bool]:
    """One loop of both rules, in place (``previous`` becomes ``measured``; ``streaks`` and
    ``accumulated`` advance). ``settings``: follow fraction, floor, streak loops, lag
    fraction, leak, guard point (0/1). Fills ``error`` and ``astray``; returns the accumulated
    error at the guarded point and whether the monitor trips."""
    follow, floor, streak_loops = settings[0], settings[1], settings[2]
    lag, leak, guard = settings[3], settings[4], settings[5] != 0.0
    long_streak = False
    for i in range(measured.shape[0]):
        error[i] = (measured[i] - previous[i]) - commanded[i]
        previous[i] = measured[i]
        astray[i] = abs(error[i]) > follow * abs(commanded[i]) + floor
        streaks[i] = streaks[i] + 1 if astray[i] else 0
        long_streak = long_streak or streaks[i] >= streak_loops
    point_error = sensitivity @ error
    path = sensitivity @ commanded
    path_norm = _norm3(path)
    if path_norm > MIN_PATH_M:
        along = float(point_error @ path) / path_norm
        if along < 0.0:
            # Falling behind along the commanded path is slow, not astray, as far as healthy
            # motors lag; a motor that fails to deliver (the correction, say) is not excused.
            excused = max(along, -lag * path_norm)
            point_error = point_error - (excused / path_norm) * path
    total = accumulated + point_error
    size = _norm3(total)
    keep = max(0.0, size - leak)
    accumulated[:] = total * (keep / size) if size > 0.0 else total
    point_size = _norm3(point_error)
    tripped = long_streak or (guard and keep + point_size >= budget_m)
    if tripped:
        # The e-stop latches the cause; the monitor starts over, so that in the hold that
        # follows only new errors count.
        streaks[:] = 0
        accumulated[:] = 0.0
    return keep, tripped


@kernel
def _norm3(v: np.ndarray) -> float:
    """|v| with math.hypot's rules: infinite if any component is, even beside a NaN."""
    return math.hypot(math.hypot(v[0], v[1]), v[2])


@kernel
def lateral_sensitivity(
    point_jacobian: np.ndarray, joint_jacobian: np.ndarray, needle_axis: np.ndarray
) -> np.ndarray:
    """The guarded point's motion across the needle per metre of each motor (3 x 5), from its
    joint-space Jacobian (3 x 5), the transmission's dq/dL and the needle's unit axis."""
    across = np.eye(3) - np.outer(needle_axis, needle_axis)
    return (across @ point_jacobian) @ joint_jacobian


@kernel
def guarded_point_sensitivity(
    jacobian: np.ndarray,
    tip: np.ndarray,
    base: np.ndarray,
    motors: np.ndarray,
    unit_spacing_m: float,
    tip_weight: float,
) -> np.ndarray:
    """:func:`lateral_sensitivity` of the point ``tip_weight`` of the way from the base to the
    tip (1: the tip; lambda: the RCM point), from the stacked needle Jacobian [J_tip; J_base]
    (6 x 5) at the measured pose and motors."""
    axis = base - tip
    axis = axis / math.sqrt(float(axis @ axis))  # as np.linalg.norm
    if tip_weight == 1.0:
        point = jacobian[:3].copy()
    else:
        point = tip_weight * jacobian[:3] + (1.0 - tip_weight) * jacobian[3:]
    return lateral_sensitivity(point, joint_jacobian_of(motors, unit_spacing_m), axis)
