"""What the active faults do to the plant for one loop: motor speeds, a runaway motor, trocar
drag and stiffness, eye amplitude, a late command, tissue stiffness.

The fault injector produces these and the closed loop applies them; the type lives with the
faults so that the simulation depends on the faults and never the other way round.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plant_models import trocar as trocar_model

NO_FORCE = np.full(5, np.nan)
NO_FORCE.setflags(write=False)


@dataclass(frozen=True, slots=True)
class PlantOverrides:
    """What the active faults do to the plant for one loop."""

    speed_factor: np.ndarray = field(default_factory=lambda: np.ones(5))
    """Multiplies each motor's step speed (0: stalled)."""
    forced_velocity_m_s: np.ndarray = field(default_factory=lambda: NO_FORCE.copy())
    """A motor moving whatever it is told (NaN: none)."""
    trocar_drag_factor: float = 1.0
    trocar_stiffness_factor: float = 1.0
    eye_amplitude_factor: float = 1.0
    late_by_s: float = 0.0
    """The command reaches the servo this late; until then the previous one runs."""
    tissue_stiffness_factor: float = 1.0
    """The tissue under the tip this many times stiffer (insertion)."""

    def trocar(self, constants: np.ndarray) -> np.ndarray:
        if self.trocar_drag_factor == 1.0 and self.trocar_stiffness_factor == 1.0:
            return constants
        changed = constants.copy()
        for index in (trocar_model.COULOMB, trocar_model.STATIC, trocar_model.SPIKE_FORCE):
            changed[index] *= self.trocar_drag_factor
        for index in (trocar_model.LATERAL, trocar_model.TILT):
            changed[index] *= self.trocar_stiffness_factor
        return changed
