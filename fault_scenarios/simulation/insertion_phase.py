"""The insertion experiment's operator phase: OCT, tissue and the programmed insertion.

After the closed loop has registered the RCM and inserted the needle to lambda, an
:class:`InsertionTask` replaces the joystick profile: the retina lies a little ahead of the tip
(``approach_gap_m``, across the needle), the OCT scans a volume, the operator switches to
insertion mode once it has arrived, and the :class:`~safety_core.insertion_workflow.
InsertionWorkflow` drives the slider in 20 um steps with a volume after each. Each loop, after
the plant has run, the *true* tip (the plant's perturbed kinematics) is placed against the
tissue, which moves with the eye: its position along the needle steps the tissue model
(deformation, puncture, grip), its distance to the (deformed) surface is what the OCT scans, and
its motion across the needle is the lateral tip motion the requirements bound.

:class:`InsertionTrace` keeps, per loop, the true depth and tip-to-surface distance, the depth
filter's estimate, the slider's advance, the lateral tip motion, the age of the newest delivered
OCT volume and the program's phase: what Figs. 13-14 plot and the insertion requirements judge.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant_models.oct_imaging import NO_FAULT, OctParams, OctScanner
from plant_models.tissue import TISSUES, TissueParams, TissueState, sample_tissue, tissue_step
from safety_core.insertion_workflow import InsertionWorkflow, InsertionWorkflowParams, Phase
from safety_core.oct_monitor import OctReading
from safety_core.safety_states import Command, Mode, SafetyLevel
from safety_core.validation import ConfigError, require_positive

SLIDER = 4


@dataclass(frozen=True, kw_only=True, slots=True)
class InsertionTask:
    """The paper's depth-tracking insertion (section IV-B) as the operator phase of a run."""

    tissue: TissueParams = field(default_factory=lambda: TISSUES["pig-eye"])
    oct: OctParams = field(default_factory=OctParams)
    workflow: InsertionWorkflowParams = field(default_factory=InsertionWorkflowParams)
    approach_gap_m: tuple[float, float] = (0.25e-3, 0.40e-3)
    """The tip's distance above the retina when insertion begins, drawn uniformly per run
    (insertion is allowed within 0.5 mm [paper])."""
    max_duration_s: float = 600.0
    """A bound on the phase (the paper's insertions took about 5 minutes)."""
    hold_after_s: float = 1.0
    """Loops run on after the program ends, so that what follows it is seen."""

    def __post_init__(self) -> None:
        low, high = self.approach_gap_m
        if not 0.0 < low <= high:
            raise ConfigError(
                "approach_gap_m", f"must be (low, high), 0 < low <= high, got {low, high}"
            )
        require_positive("max_duration_s", self.max_duration_s)
        require_positive("hold_after_s", self.hold_after_s)

    @property
    def duration_s(self) -> float:
        """For progress triggers: the bound on the phase."""
        return self.max_duration_s


@dataclass(frozen=True, slots=True)
class InsertionTrace:
    """Per loop of the whole run (NaN before the insertion phase), and the run's outcome."""

    tip_depth_m: np.ndarray
    """True depth of the tip below the (deformed) surface; 0 before puncture."""
    tip_distance_m: np.ndarray
    """True signed tip-to-surface distance, positive above (what a perfect OCT would say)."""
    estimated_distance_m: np.ndarray
    """The safety core's filtered distance (NaN without a fresh estimate)."""
    oct_distance_m: np.ndarray
    """The newest OCT volume's reading, as delivered (NaN before the first): the points of the
    paper's Figs. 13-14."""
    slider_advance_m: np.ndarray
    """The slider's true advance since insertion mode was entered (the motor advance)."""
    lateral_tip_m: np.ndarray
    """The tip's motion across the needle relative to the tissue since it first touched it
    (NaN before)."""
    oct_age_s: np.ndarray
    """Age of the newest OCT volume delivered (inf before the first)."""
    phase: list[str]
    target_depth_m: float
    hard_limit_m: float
    punctured_advance_m: float | None
    """The slider advance at which the tissue really was punctured (None: never)."""
    assumed_puncture_advance_m: float | None
    """The advance at which the program assumed puncture (predicted distance < 20 um)."""
    final_phase: str
    volumes: int
    """OCT volumes delivered."""

    @property
    def final_depth_m(self) -> float:
        values = self.tip_depth_m[np.isfinite(self.tip_depth_m)]
        return float(values[-1]) if len(values) else 0.0


class InsertionPhase:
    """The mutable insertion world of one run (tissue, OCT, program) around the closed loop."""

    def __init__(
        self,
        task: InsertionTask,
        plant: Any,
        supervisor_params: Any,
        rng_tissue: np.random.Generator,
        rng_oct: np.random.Generator,
        injector: Any,
    ) -> None:
        self.task = task
        self.plant = plant
        self.injector = injector
        self.scanner = OctScanner(task.oct, rng_oct)
        self._rng = rng_tissue
        self.tissue: TissueState = sample_tissue(task.tissue, rng_tissue)
        gap = float(rng_tissue.uniform(*task.approach_gap_m))
        tip, base = self._true_needle()
        self.inward = (tip - base) / np.linalg.norm(tip - base)
        # The retina: a plane across the needle, ``gap`` ahead of the tip, fixed to the eye.
        self._surface_rest = tip + gap * self.inward - plant.eye.offset_m(plant.time_s)
        self._lateral_origin: np.ndarray | None = None
        self._slider_origin: float | None = None
        self._true_puncture: float | None = None
        self.workflow = InsertionWorkflow(
            task.workflow, self.inward, supervisor_params.loop_period_s
        )
        self.hard_limit_m = supervisor_params.oct.max_depth_m
        self.rows: dict[str, list[float] | list[str]] = {
            name: []
            for name in (
                "tip_depth_m",
                "tip_distance_m",
                "estimated_distance_m",
                "oct_distance_m",
                "slider_advance_m",
                "lateral_tip_m",
                "oct_age_s",
                "phase",
            )
        }
        self._relative = self._tip_relative(plant.time_s)
        self.tissue = tissue_step(self.tissue, self._tip_z(), rng_tissue, task.tissue)

    # -- geometry -------------------------------------------------------------------------------

    def _true_needle(self) -> tuple[np.ndarray, np.ndarray]:
        plant = self.plant
        q = plant.model.transmission.joints_from_motors(plant.motors)
        return plant.workspace.needle_points(q)

    def _surface_point(self, time_s: float, eye_amplitude_factor: float) -> np.ndarray:
        return self._surface_rest + eye_amplitude_factor * self.plant.eye.offset_m(time_s)

    def _tip_relative(self, time_s: float, eye_amplitude_factor: float = 1.0) -> np.ndarray:
        tip, _ = self._true_needle()
        return tip - self._surface_point(time_s, eye_amplitude_factor)

    def _tip_z(self) -> float:
        return float(self._relative @ self.inward)

    # -- the loop -------------------------------------------------------------------------------

    def reading(self) -> OctReading | None:
        latest = self.scanner.latest()
        return None if latest is None else OctReading(latest[0], latest[1])

    def request_volume(self, now_s: float) -> None:
        if self.scanner.busy:
            return
        fault = NO_FAULT if self.injector is None else self.injector.oct_volume(now_s)
        self.scanner.request(now_s, fault)

    def after_loop(self, record: Any, in_insertion: bool, overrides: Any) -> None:
        """The plant has run one loop (under the faults' ``overrides``): move the tissue, let
        the OCT see, record the row."""
        plant = self.plant
        now = plant.time_s
        amplitude = 1.0 if overrides is None else overrides.eye_amplitude_factor
        self._relative = self._tip_relative(now, amplitude)
        stiffness = 1.0 if overrides is None else overrides.tissue_stiffness_factor
        was_punctured = self.tissue.punctured
        self.tissue = tissue_step(
            self.tissue, self._tip_z(), self._rng, self.task.tissue, stiffness
        )
        delivering = True if self.injector is None else self.injector.oct_delivering(now)
        self.scanner.observe(now, self.tissue.distance_to_surface_m, delivering)
        slider = float(plant.motors[SLIDER])
        if in_insertion and self._slider_origin is None:
            self._slider_origin = slider
        if (
            in_insertion
            and self._lateral_origin is None
            and self.tissue.distance_to_surface_m <= 0.0
        ):
            self._lateral_origin = self._lateral()  # from first contact: the tip is in tissue
        advance = math.nan if self._slider_origin is None else slider - self._slider_origin
        if self.tissue.punctured and not was_punctured:
            self._true_puncture = advance
        lateral = (
            math.nan
            if self._lateral_origin is None
            else float(np.linalg.norm(self._lateral() - self._lateral_origin))
        )
        rows = self.rows
        rows["tip_depth_m"].append(self.tissue.depth_m)  # type: ignore[arg-type]
        rows["tip_distance_m"].append(self.tissue.distance_to_surface_m)  # type: ignore[arg-type]
        rows["estimated_distance_m"].append(record.oct_distance_m)
        latest = self.scanner.latest()
        rows["oct_distance_m"].append(math.nan if latest is None else latest[0])  # type: ignore[arg-type]
        rows["slider_advance_m"].append(advance)  # type: ignore[arg-type]
        rows["lateral_tip_m"].append(lateral)  # type: ignore[arg-type]
        rows["oct_age_s"].append(self.scanner.age_s(now))  # type: ignore[arg-type]
        rows["phase"].append(self.workflow.phase.value)  # type: ignore[arg-type]

    def _lateral(self) -> np.ndarray:
        return self._relative - self._tip_z() * self.inward

    def run(
        self,
        loop: Callable[..., Any],
        state: dict[str, Any],
        measured_slider: Callable[[], float],
    ) -> None:
        """Drive the phase: a volume, the switch to insertion, the program, a short hold."""
        plant = self.plant
        start = plant.time_s
        zero = (0.0,) * 5
        record = state["record"]
        # Two volumes, with the needle still, so that the switch is allowed (the insertion
        # guard wants a depth two volumes agree on).
        while self.scanner.volumes_delivered < 2 and plant.time_s - start < 20.0:
            self.request_volume(plant.time_s)
            record = loop(zero, None, True, self.reading())
            self.after_loop(record, False, state["overrides"])
        record = loop(zero, Command.TO_INSERTION, True, self.reading())
        self.after_loop(record, record.mode is Mode.INSERTION, state["overrides"])
        end: float | None = None if record.mode is Mode.INSERTION else plant.time_s
        while plant.time_s - start < self.task.max_duration_s:
            output = self.workflow.step(
                plant.time_s,
                record.mode,
                record.level,
                record.oct_distance_m,
                record.oct_readings_accepted,
                measured_slider(),
                record.oct_scan_time_s,
                record.oct_confirmed,
            )
            if output.request_volume:
                self.request_volume(plant.time_s)
            record = loop(output.master, None, True, self.reading())
            self.after_loop(record, record.mode is Mode.INSERTION, state["overrides"])
            finished = output.phase in (Phase.DONE, Phase.ABORTED)
            if end is None and (finished or record.level is SafetyLevel.ESTOP):
                end = plant.time_s
            if end is not None and plant.time_s - end >= self.task.hold_after_s:
                break

    def trace(self, loops_before: int) -> InsertionTrace:
        """The rows padded to the whole run (NaN for the loops before the phase)."""

        def padded(name: str) -> np.ndarray:
            return np.concatenate(
                [np.full(loops_before, np.nan), np.array(self.rows[name], dtype=float)]
            )

        return InsertionTrace(
            tip_depth_m=padded("tip_depth_m"),
            tip_distance_m=padded("tip_distance_m"),
            estimated_distance_m=padded("estimated_distance_m"),
            oct_distance_m=padded("oct_distance_m"),
            slider_advance_m=padded("slider_advance_m"),
            lateral_tip_m=padded("lateral_tip_m"),
            oct_age_s=padded("oct_age_s"),
            phase=[Phase.WAITING.value] * loops_before + list(self.rows["phase"]),  # type: ignore[arg-type]
            target_depth_m=self.task.workflow.target_depth_m,
            hard_limit_m=self.hard_limit_m,
            punctured_advance_m=self._true_puncture,
            assumed_puncture_advance_m=(
                None
                if self.workflow.puncture_slider_m is None or self._slider_origin is None
                else self.workflow.puncture_slider_m - self._slider_origin
            ),
            final_phase=self.workflow.phase.value,
            volumes=self.scanner.volumes_delivered,
        )
