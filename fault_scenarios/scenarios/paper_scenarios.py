"""The paper's experiments as built-in scenarios (issue 4; the command line comes with issue 5).

* ``paper-pivot-v1``: the 30-degree pivot of Figs. 9-10 (``lambda``, ``speed_deg_s``,
  ``method`` = proposed | paper | reference, ``trocar_drag`` = true | false).
* ``paper-vessel-tracking-v1``: 90 s of vessel tracking on the eye (Fig. 11), ``operator`` =
  robot (the closed loop, pivots below 6 deg/s, trocar drag) | human (the free-hand surgeon).
* ``paper-loop-time-v1``: the loop-time test of Fig. 8 (``load`` = idle | busy): 50,000 modelled
  loop times, and the real compute time of our safety core over ``measured_loops`` loops.
* ``paper-insertion-v1``: the OCT depth-tracking insertion of Figs. 13-14 (``tissue`` = phantom
  | pig-eye), ex vivo (the eye does not breathe), through the trocar; the paper ran three of
  each (``rcm-bench run paper-insertion-sweep-v1 --runs 3``).

The paper's pivots (Figs. 9-10) were filmed in free air, a needle pivoting about a point in
space, so ``trocar_drag`` defaults to false; true adds the trocar and sclera of the eye. The
vessel tracking was ex vivo: trocar and drag, but the eye does not breathe; the fault scenarios
of issue 5 switch eye motion on.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fault_scenarios.scenarios.requirements import INSERTION_REQUIREMENTS
from fault_scenarios.simulation.closed_loop import (
    PlantParams,
    SimulationResult,
    SimulationSpec,
    simulate,
)
from fault_scenarios.simulation.insertion_phase import InsertionTask
from plant_models.eye_motion import EyeMotionParams
from plant_models.loop_timing import LoopTimingParams, sample_compute_times, sample_loop_periods
from plant_models.surgeon import (
    FreeHandParams,
    FreeHandSurgeon,
    PivotProfile,
    PivotProfileParams,
    VesselTrackingParams,
    VesselTrackingProfile,
)
from plant_models.tissue import TISSUES
from plant_models.trocar import TrocarParams
from safety_core.encoder_monitor import EncoderReading
from safety_core.kinematics import RobotModel
from safety_core.safety_states import Command
from safety_core.supervisor import LoopInput, SafetySupervisor, SupervisorParams

EX_VIVO_EYE = EyeMotionParams(scale=0.0)
NO_DRAG = TrocarParams(
    lateral_stiffness_n_per_m=0.0,
    axial_coulomb_n=0.0,
    axial_static_n=0.0,
    spike_force_n=0.0,
    tilt_stiffness_n_m_per_rad=0.0,
)
VESSEL_TRACKING_LAMBDA = 0.7


def _supervisor(method: str) -> SupervisorParams:
    return SupervisorParams.for_method(method)


@dataclass(frozen=True, slots=True)
class PaperPivot:
    lambda_ratio: float
    speed_deg_s: float
    method: str
    trocar_drag: bool

    def simulation_spec(self, seed: int) -> SimulationSpec:
        plant = PlantParams(eye=EX_VIVO_EYE, trocar=TrocarParams() if self.trocar_drag else NO_DRAG)
        return SimulationSpec(
            supervisor=_supervisor(self.method),
            plant=plant,
            lambda_ratio=self.lambda_ratio,
            setup="register",
            seed=seed,
        )

    @property
    def profile(self) -> PivotProfile:
        return PivotProfile(PivotProfileParams(rate_deg_s=self.speed_deg_s))

    def run(self, seed: int) -> SimulationResult:
        return simulate(self.simulation_spec(seed), self.profile)


INSERTION_LAMBDA = 0.7
"""The needle 9 mm into the eye before the insertion phase (the model puts the retina just
ahead of the tip, so the depth of the RCM changes only how long the run takes)."""


@dataclass(frozen=True, slots=True)
class PaperInsertion:
    tissue: str

    @property
    def requirements(self) -> tuple[str, ...]:
        return INSERTION_REQUIREMENTS

    def simulation_spec(self, seed: int) -> SimulationSpec:
        return SimulationSpec(
            plant=PlantParams(eye=EX_VIVO_EYE), lambda_ratio=INSERTION_LAMBDA, seed=seed
        )

    @property
    def task(self) -> InsertionTask:
        return InsertionTask(tissue=TISSUES[self.tissue])

    def run(self, seed: int) -> SimulationResult:
        return simulate(self.simulation_spec(seed), self.task)


@dataclass(frozen=True, slots=True)
class FreeHandResult:
    """The human baseline: the needle's lateral offset at the trocar, held by hand."""

    worst_true_deviation_m: float
    worst_time_s: float
    simulated_s: float


@dataclass(frozen=True, slots=True)
class PaperVesselTracking:
    operator: str
    duration_s: float = 90.0

    def run(self, seed: int) -> SimulationResult | FreeHandResult:
        if self.operator == "human":
            rng = np.random.default_rng(np.random.SeedSequence(seed))
            surgeon = FreeHandSurgeon(FreeHandParams(), rng)
            times = np.arange(0.0, self.duration_s, 0.002)
            offsets = np.linalg.norm(surgeon.offsets_m(times), axis=1)
            worst = int(np.argmax(offsets))
            return FreeHandResult(float(offsets[worst]), float(times[worst]), self.duration_s)
        plant = PlantParams(eye=EX_VIVO_EYE)
        spec = SimulationSpec(plant=plant, lambda_ratio=VESSEL_TRACKING_LAMBDA, seed=seed)
        profile_rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        profile = VesselTrackingProfile(
            VesselTrackingParams(duration_s=self.duration_s), profile_rng
        )
        return simulate(spec, profile)


@dataclass(frozen=True, slots=True)
class LoopTimeResult:
    load: str
    modelled_compute_s: np.ndarray
    modelled_periods_s: np.ndarray
    measured_compute_s: np.ndarray = field(compare=False)
    """Real wall-clock compute time of our safety core (machine-dependent, not replayable)."""
    worst_true_deviation_m: float = field(default=math.nan, compare=False)
    """Not a closed-loop run: no deviation (NaN)."""

    def figures_ms(self) -> dict[str, float]:
        def stats(values: np.ndarray) -> tuple[float, float, float]:
            return (
                float(np.percentile(values, 50)) * 1e3,
                float(np.percentile(values, 99)) * 1e3,
                float(values.max()) * 1e3,
            )

        model = stats(self.modelled_compute_s)
        real = stats(self.measured_compute_s)
        return {
            "modelled_p50_ms": model[0],
            "modelled_p99_ms": model[1],
            "modelled_max_ms": model[2],
            "measured_p50_ms": real[0],
            "measured_p99_ms": real[1],
            "measured_max_ms": real[2],
            "period_min_ms": float(self.modelled_periods_s.min()) * 1e3,
            "period_max_ms": float(self.modelled_periods_s.max()) * 1e3,
        }


@dataclass(frozen=True, slots=True)
class PaperLoopTime:
    load: str
    loops: int = 50_000
    measured_loops: int = 2_000

    def run(self, seed: int) -> LoopTimeResult:
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        params = LoopTimingParams()
        compute = sample_compute_times(self.load, self.loops, rng, params)
        periods = sample_loop_periods(self.loops, rng, params)
        return LoopTimeResult(self.load, compute, periods, self._measure())

    def _measure(self) -> np.ndarray:
        """Time our supervisor's loop on this machine: still stick (idle) or a pivot (busy)."""
        model = RobotModel.nominal()
        supervisor = SafetySupervisor(model)
        motors = model.transmission.motors_from_joints(model.home_q)
        period = LoopTimingParams().period_s
        master = (0.0, 0.0, 0.0, 0.0, 0.2 if self.load == "busy" else 0.0)
        durations = np.empty(self.measured_loops)
        now = 0.0
        for index in range(-2, self.measured_loops):
            command = {-2: Command.ENABLE, -1: Command.REGISTER}.get(index)
            readings = [EncoderReading(float(p), now) for p in motors]
            loop = LoopInput(
                time_s=now,
                encoders=readings,
                master=master if index >= 0 else (0.0,) * 5,
                loop_time_s=period,
                command=command,
            )
            start = time.perf_counter()
            record = supervisor.step(loop)
            elapsed = time.perf_counter() - start
            motors = record.command.targets_m
            now += period
            if index >= 0:
                durations[index] = elapsed
            if index == self.measured_loops // 2:
                master = tuple(-v for v in master)
        return durations


# The registry's entry points (fault_scenarios.scenarios.catalogue names them by string); the
# parameters arrive checked and with the registry's names, ``lambda`` among them.


def paper_pivot(**p: Any) -> PaperPivot:
    return PaperPivot(p["lambda"], p["speed_deg_s"], p["method"], p["trocar_drag"])


def paper_vessel_tracking(**p: Any) -> PaperVesselTracking:
    return PaperVesselTracking(p["operator"])


def paper_insertion(**p: Any) -> PaperInsertion:
    return PaperInsertion(p["tissue"])


def paper_loop_time(**p: Any) -> PaperLoopTime:
    return PaperLoopTime(p["load"])
