"""Motion-consistency monitor: measured motor motion against commanded motion (SPEC §5).

As dVRK compares potentiometers with encoders, this monitor compares each motor's encoder with
what its commands say it should have done. A Kalman filter (``filterpy``) predicts each motor's
position by adding the displacement the last command asked for (the servo drives a motor
towards its target at the commanded speed: ``clip(target - origin, +-speed*dt)``, ``origin``
the position the command was computed from) and corrects it with the encoder. The filter trusts
the commands more than a single sample (small process noise), so the shortfall of a stalled or
slipping motor, or the motion of a runaway one, accumulates in the innovation instead of being
forgiven loop by loop. The monitor trips when a motor's innovation stays beyond its limit
(``innovation_limit_m``, widened in proportion to the commanded displacement so that a motor
slowed by load is not a fault) for longer than ``latency_s``, or at once when a motor's
reading strays more than ``hold_tolerance_m`` from its *anchor*, where its commands have taken
it.

The anchor is the motor's baseline, and a reading moves it only by commanded motion (or the
operator's ``rebaseline``, which re-anchors every motor): each loop it moves by the commanded
displacement ``u`` and by as much of the loop's following error as the command explains, up to
``|u|`` either way (a motor slowed by load, a stall, an overshoot: the innovation and the
following-error monitor judge how well a motor follows). What no command explains (a reading
that moves while its motor holds, or moves more than its sub-micrometre corrections allow, a
slip) stays between the reading and the anchor and adds up, across every stop, ``reset`` and
motion, until it trips; ``reset`` keeps the anchor and the estimates. Issue 21: a creep of
0.4 um a loop, under every per-loop allowance, ended 306 um off when each reset re-anchored;
a hold anchor that restarted at every commanded motion, however small (a 1.5 nm touch of the
stick, Algorithm 1's own sub-micrometre corrections of the deviation the creep fakes), let it
pass the same way, to a true deviation past eps with no cause raised. Where a motor is
commanded to move faster than a reading creeps, the creep hides inside the motion: that is an
encoder drift during motion, which the fault taxonomy does not hold the monitors to see.

The five motors are independent: the filter of record is filterpy's ``KalmanFilter`` with
F = H = B = I and diagonal Q, R and P (:func:`reference_filter`), which is exactly five scalar
filters. The loop runs those scalar equations, with the limits, timers and anchors, in one
compiled kernel (:func:`consistency_update_kernel`): the same arithmetic as filterpy's
``predict`` and ``update`` (Joseph form), without its per-call matrix allocations.
``tests/test_motion_consistency.py`` holds the kernel to filterpy on the same inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from safety_core.array_checks import motor_vector
from safety_core.compiled import kernel
from safety_core.validation import require_positive

MOTORS = 5


@dataclass(frozen=True, kw_only=True, slots=True)
class MotionConsistencyParams:
    innovation_limit_m: float = 100.0e-6
    """A tenth of the clinical tolerance: well above encoder noise and 10 % step-to-step noise
    accumulated over the filter's memory, well below a millimetre."""
    latency_s: float = 0.1
    """About seven 15 ms loops: long enough to ride out a stick-slip hiccup."""
    process_noise_m_per_sqrt_s: float = 1.0e-6
    measurement_noise_m: float = 1.0e-6
    """Q and R set the filter's memory (steady gain K about sqrt(Q dt / R), 0.12 at 15 ms), not
    just the sensors' noise: a motor that falls short of its commanded displacement by ``s``
    every loop settles at an innovation of about ``s / K``, eight loops' worth of shortfall."""

    shortfall_fraction: float = 0.3
    """The limit grows by this fraction of the innovation a steady shortfall of the commanded
    displacement would give (``|u| / K``): a motor slowed by load (step size falls with load,
    SPEC §6) is not a fault, a motor that delivers less than 70 % of its steps is."""
    hold_tolerance_m: float = 20.0e-6
    """Stick-slip motors hold position unpowered and move only as driven: a reading this far
    from where the commands have taken the motor (its anchor) means a slip, a runaway or an
    encoder that creeps, at whatever speed it came."""

    def __post_init__(self) -> None:
        require_positive("innovation_limit_m", self.innovation_limit_m)
        require_positive("shortfall_fraction", self.shortfall_fraction)
        require_positive("hold_tolerance_m", self.hold_tolerance_m)
        require_positive("latency_s", self.latency_s)
        require_positive("process_noise_m_per_sqrt_s", self.process_noise_m_per_sqrt_s)
        require_positive("measurement_noise_m", self.measurement_noise_m)


@dataclass(frozen=True, slots=True)
class ConsistencyCheck:
    innovation_m: np.ndarray
    """Measured minus predicted position per motor, this loop."""
    beyond_s: np.ndarray
    """How long each motor's innovation has stayed beyond the limit."""
    tripped_motors: tuple[int, ...]
    hold_drift_m: np.ndarray
    """How far each motor's reading is from its anchor, where its commands have taken it."""

    @property
    def tripped(self) -> bool:
        return bool(self.tripped_motors)


def reference_filter(params: MotionConsistencyParams, anchor_m: np.ndarray) -> Any:
    """The filter of record: filterpy's ``KalmanFilter`` over the five motors, anchored at
    ``anchor_m``, as the monitor's kernel runs it (its ``Q`` is set per loop from dt)."""
    from filterpy.kalman import KalmanFilter

    eye = np.eye(MOTORS)
    kf = KalmanFilter(dim_x=MOTORS, dim_z=MOTORS, dim_u=MOTORS)
    kf.F, kf.H, kf.B = eye.copy(), eye.copy(), eye.copy()
    kf.R = eye * params.measurement_noise_m**2
    kf.x = np.asarray(anchor_m, dtype=float).copy()
    kf.P = eye * params.measurement_noise_m**2
    return kf


@kernel
def consistency_update_kernel(
    state: np.ndarray,
    measured: np.ndarray,
    displacement: np.ndarray,
    dt_s: float,
    settings: np.ndarray,
    innovation: np.ndarray,
    drift: np.ndarray,
    tripped: np.ndarray,
) -> float:
    """One loop of the monitor, in place. ``state`` (5, 5): the estimate x, its variance P,
    the time beyond the limit, the anchor (where the commands have taken the motor; NaN
    anchors it at this reading) and the last measured position. ``settings``: process variance rate,
    measurement variance, innovation limit, shortfall fraction, latency, stray tolerance.
    Fills ``innovation`` (measured - predicted), ``drift`` (measured - anchor, in size) and
    ``tripped``; returns the largest |innovation|.

    Per motor, filterpy's predict (x += u; P = F P F' + Q) and update (y = z - x; S = P + R;
    K = P / S; x += K y; P = (1 - K) P (1 - K) + K R K), then the limit on y widened by the
    shortfall a steady loss of the commanded displacement gives (|u| / K). The anchor moves by
    the commanded displacement ``u`` and by as much of this loop's following error ``f = d - u``
    (``d`` the measured displacement) as the command explains, up to ``|u|`` either way (a
    motor may deliver anything from none to twice its command: lag and stalls are the
    innovation's and the following-error monitor's to judge); what is left of ``f`` stays
    between the reading and the anchor and adds up, loop after loop, while holding (``u = 0``:
    nothing is explained) as while moving."""
    q_variance = settings[0] * dt_s
    r_variance, limit_m, shortfall, latency_s, hold_tolerance_m = (
        settings[1],
        settings[2],
        settings[3],
        settings[4],
        settings[5],
    )
    worst = 0.0
    undefined = False
    for i in range(state.shape[1]):
        u = displacement[i]
        x = state[0, i] + u
        p = state[1, i] + q_variance
        y = measured[i] - x
        k = p / (p + r_variance)
        state[0, i] = x + k * y
        state[1, i] = (1.0 - k) * p * (1.0 - k) + k * r_variance * k
        innovation[i] = y
        if abs(y) > limit_m + shortfall * abs(u) / k:
            state[2, i] += dt_s
        else:
            state[2, i] = 0.0
        if math.isnan(state[3, i]):
            state[3, i] = measured[i]
        elif math.isnan(state[4, i]):
            state[3, i] += measured[i]  # after a gap: the stray it held, from here (skip)
        else:
            following = (measured[i] - state[4, i]) - u
            explained = abs(u)
            state[3, i] += u + min(max(following, -explained), explained)
        state[4, i] = measured[i]
        drift[i] = abs(measured[i] - state[3, i])
        tripped[i] = state[2, i] >= latency_s or drift[i] > hold_tolerance_m
        worst = max(worst, abs(y))
        undefined = undefined or math.isnan(y)  # NaN wins, as in np.max
    return math.nan if undefined else worst


class MotionConsistencyMonitor:
    """One filter over the five motors; :meth:`reset` re-anchors it at measured positions."""

    __slots__ = ("_anchored", "_settings", "_state", "_worst", "params")

    def __init__(self, params: MotionConsistencyParams | None = None) -> None:
        self.params = params or MotionConsistencyParams()
        p = self.params
        self._settings = np.array(
            [
                p.process_noise_m_per_sqrt_s**2,
                p.measurement_noise_m**2,
                p.innovation_limit_m,
                p.shortfall_fraction,
                p.latency_s,
                p.hold_tolerance_m,
            ]
        )
        self._state = np.zeros((5, MOTORS))
        self._anchored = False
        self._worst = np.zeros(1)

    @property
    def anchored(self) -> bool:
        return self._anchored

    def reset(self, measured_m: np.ndarray) -> None:
        """Anchor the filter at ``measured_m`` with no accumulated disagreement."""
        state = self._state
        state[0] = np.asarray(measured_m, dtype=float)
        state[1] = self.params.measurement_noise_m**2
        state[2] = 0.0
        state[3] = state[0]  # the stray is measured from here on
        state[4] = state[0]
        self._anchored = True

    def skip(self) -> None:
        """This loop had no valid readings: the next displacement spans a gap whose command is
        not known here, so the next update takes the motors where they are then, keeping the
        stray each had (the gap may hide one loop's creep; it is an encoder cause itself)."""
        if self._anchored and not np.isnan(self._state[4]).any():
            self._state[3] -= self._state[4]  # minus the stray, until the next reading
            self._state[4] = np.nan

    @property
    def worst_innovation_m(self) -> float:
        """The largest |measured - predicted| of the last update (0 before any)."""
        return float(self._worst[0])

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(state, settings, last worst innovation) as :func:`consistency_update_kernel` and
        the supervisor's loop kernel (:mod:`safety_core.loop_measurements`) update them in
        place, once :attr:`anchored`."""
        return self._state, self._settings, self._worst

    def update(
        self, measured_m: np.ndarray, expected_displacement_m: np.ndarray, dt_s: float
    ) -> ConsistencyCheck:
        """Predict by the displacement the last command asked for over ``dt_s``, correct with
        ``measured_m``."""
        measured = motor_vector(measured_m, "measured_m")
        displacement = motor_vector(expected_displacement_m, "expected_displacement_m")
        if not self._anchored:
            self.reset(measured)
            return ConsistencyCheck(np.zeros(MOTORS), np.zeros(MOTORS), (), np.zeros(MOTORS))
        innovation, drift = np.empty(MOTORS), np.empty(MOTORS)
        tripped = np.zeros(MOTORS, dtype=np.bool_)
        self._worst[0] = consistency_update_kernel(
            self._state,
            measured,
            displacement,
            float(dt_s),
            self._settings,
            innovation,
            drift,
            tripped,
        )
        motors = tuple(int(i) for i in np.flatnonzero(tripped)) if tripped.any() else ()
        return ConsistencyCheck(innovation, self._state[2].copy(), motors, drift)
