"""A scenario file made runnable: its task, plant, controller and faults in the closed loop.

``FaultScenario(file).run(seed)`` samples the faults' distributions from the seed, simulates the
closed loop with them injected and returns the :class:`SimulationResult`, whose
``applied_faults`` say which faults were actually active and when. The scenario also knows its
safety-core settings and the requirements its runs are judged by.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fault_scenarios.faults.injection import FaultInjector
from fault_scenarios.faults.taxonomy import SampledFault
from fault_scenarios.scenarios.paper_scenarios import NO_DRAG
from fault_scenarios.scenarios.scenario_file import ScenarioFile
from fault_scenarios.simulation.closed_loop import (
    PlantParams,
    SimulationResult,
    SimulationSpec,
    simulate,
)
from fault_scenarios.simulation.insertion_phase import InsertionTask
from plant_models.eye_motion import EyeMotionParams
from plant_models.surgeon import (
    MasterProfile,
    PivotProfile,
    PivotProfileParams,
    VesselTrackingParams,
    VesselTrackingProfile,
)
from plant_models.tissue import TISSUES
from safety_core.input_shaping import SpeedLimits
from safety_core.insertion_workflow import InsertionWorkflowParams
from safety_core.supervisor import SupervisorParams

FAULT_STREAM = 2
"""The run's faults draw from SeedSequence([seed, FAULT_STREAM]) (the plant's streams are the
children of SeedSequence(seed); the vessel-tracking path draws from [seed, 1])."""
PROFILE_STREAM = 1


@dataclass(frozen=True, slots=True)
class FaultScenario:
    file: ScenarioFile

    @property
    def id(self) -> str:
        return self.file.id

    @property
    def requirements(self) -> tuple[str, ...]:
        return self.file.requirements

    @property
    def settings(self) -> Mapping[str, Any]:
        return self.file.settings

    def supervisor_params(self) -> SupervisorParams:
        s = self.file.settings
        base = SupervisorParams.for_method(s["method"])
        deviation = dataclasses.replace(
            base.deviation, tolerance_m=s["epsilon_m"], kappa=s["kappa"]
        )
        limits = dataclasses.replace(
            SpeedLimits(),
            vmax_rotation_rad_s=math.radians(s["vmax_rotation_deg_s"]),
            vmax_translation_m_s=s["vmax_translation_m_s"],
        )
        return dataclasses.replace(base, deviation=deviation, limits=limits)

    def simulation_spec(self, seed: int) -> SimulationSpec:
        s = self.file.settings
        plant = PlantParams(
            eye=EyeMotionParams() if s["eye_motion"] else EyeMotionParams(scale=0.0),
            **({} if s["trocar_drag"] else {"trocar": NO_DRAG}),
            substep_hz=s["substep_hz"],
        )
        return SimulationSpec(
            supervisor=self.supervisor_params(),
            plant=plant,
            lambda_ratio=s["lambda"],
            setup=s["setup"],
            seed=seed,
        )

    def profile(self, seed: int) -> MasterProfile | InsertionTask:
        s = self.file.settings
        if s["profile"] == "insertion":
            return InsertionTask(
                tissue=TISSUES[s["tissue"]],
                workflow=InsertionWorkflowParams(target_depth_m=s["target_depth_m"]),
            )
        if s["profile"] == "pivot":
            return PivotProfile(
                PivotProfileParams(
                    rate_deg_s=s["speed_deg_s"], amplitude_deg=s["amplitude_deg"], axis=s["axis"]
                )
            )
        rng = np.random.default_rng(np.random.SeedSequence([seed, PROFILE_STREAM]))
        return VesselTrackingProfile(VesselTrackingParams(duration_s=s["duration_s"]), rng)

    def sample_faults(self, seed: int) -> tuple[SampledFault, ...]:
        rng = np.random.default_rng(np.random.SeedSequence([seed, FAULT_STREAM]))
        return tuple(fault.sample(rng, i) for i, fault in enumerate(self.file.faults))

    def run(self, seed: int, faults: tuple[SampledFault, ...] | None = None) -> SimulationResult:
        """One run; ``faults`` replaces the sampled ones (a search chooses its own values)."""
        profile = self.profile(seed)
        sampled = self.sample_faults(seed) if faults is None else faults
        injector = FaultInjector(sampled, profile.duration_s)
        return simulate(self.simulation_spec(seed), profile, injector=injector)
