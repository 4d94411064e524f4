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
slowed by load is not a fault) for longer than ``latency_s``, or at once when a motor commanded
to hold strays more than ``hold_tolerance_m`` from where its hold began.

The five motors are independent; one 5-state filter with diagonal matrices is exactly five
per-motor filters, at a fifth of the Python overhead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from safety_core.validation import require_positive

MOTORS = 5


def _diagonal_inverse(matrix: np.ndarray) -> np.ndarray:
    return np.diag(1.0 / np.diagonal(matrix))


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
    """Stick-slip motors hold position unpowered: a motor commanded to hold that strays this
    far from where its hold began has slipped or runs away, at whatever speed."""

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
    """How far each holding motor is from where its hold began (0 for moving motors)."""

    @property
    def tripped(self) -> bool:
        return bool(self.tripped_motors)


class MotionConsistencyMonitor:
    """One filter over the five motors; :meth:`reset` re-anchors it at measured positions."""

    __slots__ = ("_beyond_s", "_eye", "_filter", "_hold_anchor", "_last_worst", "_zeros", "params")

    def __init__(self, params: MotionConsistencyParams | None = None) -> None:
        self.params = params or MotionConsistencyParams()
        self._eye = np.eye(MOTORS)
        self._zeros = np.zeros(MOTORS)
        kf = KalmanFilter(dim_x=MOTORS, dim_z=MOTORS, dim_u=MOTORS)
        kf.F = self._eye.copy()
        kf.H = self._eye.copy()
        kf.B = self._eye.copy()
        kf.R = self._eye * self.params.measurement_noise_m**2
        # Every matrix is diagonal, so the innovation covariance is too: invert it as such
        # (filterpy lets the inverse be replaced; a general 5x5 inverse is half its update).
        kf.inv = _diagonal_inverse
        self._filter = kf
        self._beyond_s = np.zeros(MOTORS)
        self._hold_anchor = np.full(MOTORS, np.nan)
        self._last_worst = 0.0
        self._filter.x = None  # type: ignore[assignment]

    @property
    def anchored(self) -> bool:
        return self._filter.x is not None

    def reset(self, measured_m: np.ndarray) -> None:
        """Anchor the filter at ``measured_m`` with no accumulated disagreement."""
        kf = self._filter
        kf.x = np.asarray(measured_m, dtype=float).copy()
        kf.P = self._eye * self.params.measurement_noise_m**2
        self._beyond_s[:] = 0.0
        self._hold_anchor[:] = np.nan

    @property
    def worst_innovation_m(self) -> float:
        """The largest |measured - predicted| of the last update (0 before any)."""
        return self._last_worst

    def update(
        self, measured_m: np.ndarray, expected_displacement_m: np.ndarray, dt_s: float
    ) -> ConsistencyCheck:
        """Predict by the displacement the last command asked for over ``dt_s``, correct with
        ``measured_m``."""
        params = self.params
        measured = np.asarray(measured_m, dtype=float)
        if not self.anchored:
            self.reset(measured)
            return ConsistencyCheck(
                self._zeros.copy(), self._beyond_s.copy(), (), self._zeros.copy()
            )
        kf = self._filter
        displacement = np.asarray(expected_displacement_m, dtype=float)
        kf.Q = self._eye * (params.process_noise_m_per_sqrt_s**2 * dt_s)
        kf.predict(u=displacement)
        innovation = measured - kf.x
        kf.update(measured)
        gain = np.diagonal(kf.K)
        limit = params.innovation_limit_m + params.shortfall_fraction * np.abs(displacement) / gain
        beyond = np.abs(innovation) > limit
        self._beyond_s = np.where(beyond, self._beyond_s + dt_s, 0.0)
        holding = displacement == 0.0
        self._hold_anchor = np.where(
            holding, np.where(np.isnan(self._hold_anchor), measured, self._hold_anchor), np.nan
        )
        drift = np.where(holding, np.abs(measured - self._hold_anchor), 0.0)
        tripped_mask = (self._beyond_s >= params.latency_s) | (drift > params.hold_tolerance_m)
        tripped = tuple(int(i) for i in np.flatnonzero(tripped_mask))
        self._last_worst = float(np.max(np.abs(innovation)))
        return ConsistencyCheck(innovation, self._beyond_s.copy(), tripped, drift)
