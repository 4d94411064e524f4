"""Tissue under the needle tip: surface deformation, puncture and depth (SPEC §7, paper IV-B).

One dimension, along the needle: ``z`` is the tip's position relative to the *undeformed*
tissue surface (positive = beyond it, deeper), ``surface`` where the surface at the needle is
now (positive = pushed down). The tissue is a spring of compliance ``C`` (m/N): retina 2.0 mm/N,
phantom (40 % fat cheese) 0.67 mm/N [paper].

* **Before puncture** the tip, once it touches, carries the surface with it (``surface = z``),
  pressing with ``F = surface / C``; motor advance is not depth (the paper's point). At
  ``F >= F_puncture`` the tip cuts through.
* **After puncture** the tissue grips the shaft: advancing drags the surface down with the
  needle (stick) until the spring's pull ``surface / C`` exceeds the grip; then the tissue slips
  back to a residual deflection (kinetic friction), each grip and each residual drawn anew. The
  depth below the surface, ``z - surface``, therefore rises with the advance in a sawtooth around
  a line, whose teeth grow with ``C``: noisier in the compliant retina than in the phantom, as
  Figs. 13-14 show. At puncture the surface springs back from ``C x F_puncture`` to the residual:
  the depth jumps (the hazard the depth limit guards against).

Each run draws its tissue (compliance, puncture force, grip) around the nominal values from the
run's generator; :func:`tissue_step` is a pure step ``(state, tip z, rng, params) -> state``.
The force on the needle (tens of mN) is far below the slider's 1.5 N stall: it is reported, not
fed back to the motor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from safety_core.validation import (
    ConfigError,
    require_in_range,
    require_non_negative,
    require_positive,
)


@dataclass(frozen=True, kw_only=True, slots=True)
class TissueParams:
    """One tissue; :data:`TISSUES` holds the paper's two."""

    compliance_m_per_n: float = 2.0e-3
    """Elastic constant: retina about 2.0 mm/N [paper, ref. 34]."""
    puncture_force_n: float = 15.0e-3
    """Force at which the tip cuts through the surface [assumed: retinal puncture forces of
    the order of 10-20 mN are reported for vessel cannulation]."""
    grip_force_n: float = 10.0e-3
    """Largest pull the tissue's grip on the shaft holds before it slips [assumed: of the order
    of the puncture force]."""
    residual_force_n: float = 1.0e-3
    """The pull left after a slip (kinetic friction) [assumed]."""
    spread: float = 0.3
    """Relative standard deviation of each run's compliance and puncture force, and of every
    grip and residual (stochastic tissue) [assumed]."""

    def __post_init__(self) -> None:
        require_positive("compliance_m_per_n", self.compliance_m_per_n)
        require_positive("puncture_force_n", self.puncture_force_n)
        require_positive("grip_force_n", self.grip_force_n)
        require_non_negative("residual_force_n", self.residual_force_n)
        if self.residual_force_n > self.grip_force_n:
            raise ConfigError("residual_force_n", "must not exceed grip_force_n")
        require_in_range("spread", self.spread, 0.0, 0.5)

    def scaled(self, stiffness_factor: float) -> TissueParams:
        """The tissue ``stiffness_factor`` times stiffer (a tissue fault): compliance divided."""
        return replace(self, compliance_m_per_n=self.compliance_m_per_n / stiffness_factor)


TISSUES: dict[str, TissueParams] = {
    "pig-eye": TissueParams(),
    "phantom": TissueParams(
        compliance_m_per_n=0.67e-3,  # [paper, ref. 35]
        puncture_force_n=40.0e-3,
        grip_force_n=8.0e-3,
        residual_force_n=3.0e-3,
        spread=0.1,
    ),
}
"""The paper's tissues (section IV-B); the forces are [assumed], the compliances [paper]."""


@dataclass(frozen=True, slots=True)
class TissueState:
    compliance_m_per_n: float
    puncture_force_n: float
    """This run's tissue (drawn by :func:`sample_tissue`)."""
    tip_z_m: float = -math.inf
    """Where the tip was at the last step (m beyond the undeformed surface)."""
    surface_m: float = 0.0
    """Where the surface at the needle is (positive = pushed down from rest)."""
    punctured: bool = False
    grip_limit_m: float = math.inf
    """After puncture: the surface deflection at which the grip slips next."""

    @property
    def depth_m(self) -> float:
        """The tip's depth below the (deformed) surface: 0 until puncture."""
        return max(0.0, self.tip_z_m - self.surface_m) if self.punctured else 0.0

    @property
    def distance_to_surface_m(self) -> float:
        """Signed tip-to-surface distance along the needle, positive above (what OCT sees)."""
        return self.surface_m - self.tip_z_m if self.punctured else max(0.0, -self.tip_z_m)

    @property
    def force_n(self) -> float:
        """The tissue's push on the needle."""
        return abs(self.surface_m) / self.compliance_m_per_n


def _varied(value: float, spread: float, rng: np.random.Generator) -> float:
    return value * float(np.clip(1.0 + spread * rng.standard_normal(), 0.3, 3.0))


def sample_tissue(params: TissueParams, rng: np.random.Generator) -> TissueState:
    """This run's tissue: compliance and puncture force varied by ``spread``."""
    return TissueState(
        compliance_m_per_n=_varied(params.compliance_m_per_n, params.spread, rng),
        puncture_force_n=_varied(params.puncture_force_n, params.spread, rng),
    )


def tissue_step(
    state: TissueState,
    tip_z_m: float,
    rng: np.random.Generator,
    params: TissueParams,
    stiffness_factor: float = 1.0,
) -> TissueState:
    """The tissue after the tip moved to ``tip_z_m`` (m beyond the undeformed surface);
    ``stiffness_factor`` > 1 makes it stiffer (a tissue fault)."""
    compliance = state.compliance_m_per_n / stiffness_factor
    if not state.punctured:
        surface = max(0.0, tip_z_m)  # in contact the surface goes where the tip goes
        if surface / compliance < state.puncture_force_n:
            return replace(state, tip_z_m=tip_z_m, surface_m=surface)
        residual, grip = _grip(params, compliance, rng)
        return replace(
            state, tip_z_m=tip_z_m, surface_m=residual, punctured=True, grip_limit_m=grip
        )
    # Punctured: the grip drags the surface with the tip (the depth holds) up to its limit.
    moved = 0.0 if math.isinf(state.tip_z_m) else tip_z_m - state.tip_z_m
    surface = state.surface_m + moved
    if abs(surface) <= state.grip_limit_m:
        return replace(state, tip_z_m=tip_z_m, surface_m=surface)
    residual, grip = _grip(params, compliance, rng)
    return replace(
        state, tip_z_m=tip_z_m, surface_m=math.copysign(residual, surface), grip_limit_m=grip
    )


def _grip(params: TissueParams, compliance: float, rng: np.random.Generator) -> tuple[float, float]:
    """A new (residual deflection, grip limit) pair, the residual never beyond the grip."""
    residual = _varied(params.residual_force_n, params.spread, rng) * compliance
    grip = _varied(params.grip_force_n, params.spread, rng) * compliance
    return min(residual, grip), grip
