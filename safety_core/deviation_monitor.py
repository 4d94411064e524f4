"""RCM deviation monitor and online Vmax reset (paper eq. 13-14, SPEC §4).

``d_rcm`` (eq. 13) from the encoder-measured joints is compared with the clinical tolerance
``eps`` (1 mm) and the safety coefficient ``kappa`` (0.8) [paper]:

* ``d_rcm >= eps`` is an emergency-stop cause (unless disabled, as in the paper's reference
  configuration).
* The printed Vmax rule (``Vmax = max(m)`` when ``d_rcm >= kappa*eps``) cannot slow anything
  down as written. We adopt (SPEC §4): while ``d_rcm >= kappa*eps`` the Vmax scale is multiplied
  by ``decrease_factor`` every loop, floored at ``floor_scale``; once ``d_rcm`` falls below
  ``restore_fraction * kappa * eps`` (hysteresis) it is restored by ``restore_per_s`` of full
  scale per second. In between it holds.

The update is a pure function of (scale, d_rcm, dt, params) so it can be tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from safety_core.validation import ConfigError, require_in_range, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class DeviationSafetyParams:
    """Tolerance, safety coefficient and Vmax-reset dynamics. Defaults: the paper's method."""

    tolerance_m: float = 1.0e-3
    """eps: clinical tolerance on d_rcm [paper]."""
    kappa: float = 0.8
    """Safety coefficient: Vmax is lowered from kappa * eps on [paper]."""
    deviation_estop: bool = True
    """d_rcm >= eps trips the e-stop. The paper's reference configuration runs without it."""
    vmax_reset: bool = True
    """Online Vmax reset. The paper's reference method runs without it."""
    decrease_factor: float = 0.5
    floor_scale: float = 0.05
    restore_fraction: float = 0.8
    """Hysteresis: restore only once d_rcm < restore_fraction * kappa * eps."""
    restore_per_s: float = 1.0
    """Restore rate in full scales per second (1.0: from the floor to full in about 1 s)."""

    def __post_init__(self) -> None:
        require_positive("tolerance_m", self.tolerance_m)
        require_in_range("kappa", self.kappa, 1e-6, 1.0)
        for name in ("deviation_estop", "vmax_reset"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, "must be true or false")
        require_in_range("decrease_factor", self.decrease_factor, 1e-6, 1.0 - 1e-6)
        require_in_range("floor_scale", self.floor_scale, 0.0, 1.0)
        require_in_range("restore_fraction", self.restore_fraction, 0.0, 1.0)
        require_positive("restore_per_s", self.restore_per_s)

    @property
    def limit_threshold_m(self) -> float:
        return self.kappa * self.tolerance_m

    @property
    def restore_threshold_m(self) -> float:
        return self.restore_fraction * self.kappa * self.tolerance_m

    @classmethod
    def reference_configuration(cls) -> DeviationSafetyParams:
        """The paper's reference: no Vmax reset and no d_rcm e-stop (SPEC §3)."""
        return cls(deviation_estop=False, vmax_reset=False)


def update_vmax_scale(
    scale: float, d_rcm_m: float, dt_s: float, params: DeviationSafetyParams
) -> float:
    """The next Vmax scale in [floor, 1] for deviation ``d_rcm_m`` over a loop of ``dt_s``.

    A non-finite ``d_rcm_m`` counts as above the threshold: an unknown deviation is not small.
    """
    if not params.vmax_reset:
        return 1.0
    if not math.isfinite(d_rcm_m) or d_rcm_m >= params.limit_threshold_m:
        return max(params.floor_scale, scale * params.decrease_factor)
    if d_rcm_m < params.restore_threshold_m:
        return min(1.0, scale + params.restore_per_s * dt_s)
    return scale
