"""Fault-injection campaigns: a plan of runs, executed anywhere, judged run by run.

A campaign is scenarios x runs under one seed. Every run's seed derives from the campaign seed,
the scenario and the run's index through ``np.random.SeedSequence``, so a run's result does not
depend on which worker ran it, in which order, or how many workers there were. :func:`execute_run`
is the unit of work (a pure function of a :class:`RunSpec`, picklable for process pools and Dask
workers): it builds the scenario, runs it, judges its requirements and returns a
:class:`RunRecord`. Storage, progress and summaries are elsewhere (:mod:`.store`,
:mod:`.runner`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fault_scenarios.campaigns.reproducibility import platform_identity
from fault_scenarios.faults.taxonomy import SampledFault
from fault_scenarios.scenarios.fault_scenario import FaultScenario
from fault_scenarios.scenarios.registry import make, scenario_ids
from fault_scenarios.scenarios.scenario_file import ScenarioFile, load_scenario_file, parse_scenario
from fault_scenarios.scenarios.stl_requirements import StlRequirement, judge
from fault_scenarios.scenarios.suites import expand
from fault_scenarios.simulation.closed_loop import SimulationResult
from reports.run_sketch import RunSummary
from safety_core.controller_methods import controller_source, is_entry_point
from safety_core.validation import ConfigError

PAPER_REQUIREMENTS = ("RCM-TRUE", "VMAX-RESET", "FAULT-ESTOP", "ESTOP-STOPS")


@dataclass(frozen=True, slots=True)
class ScenarioRef:
    """A scenario as a campaign names it: a registered id, or a file's content (so that a
    stored campaign replays even after the file changed)."""

    key: str
    """The scenario id (a file's own id)."""
    overrides: Mapping[str, Any] = field(default_factory=dict)
    file_content: Mapping[str, Any] | None = None
    file_path: str | None = None
    variant: Mapping[str, Any] = field(default_factory=dict)
    """The settings that name a suite's member (part of ``overrides``; ``--set`` is not)."""

    @property
    def label(self) -> str:
        """The id with the settings of its suite variant, ``paper-pivot-v1[lambda=0.6,
        method=reference,speed_deg_s=12.0]``: what a campaign's results are grouped by. A
        ``--set`` does not rename a scenario, so that a campaign under other settings (a
        controller change) compares with its baseline scenario by scenario. Runs of one id share
        their seeds whatever the settings (common random numbers)."""
        if not self.variant:
            return self.key
        settings = ",".join(f"{k}={self.variant[k]}" for k in sorted(self.variant))
        return f"{self.key}[{settings}]"

    def build(self) -> Any:
        if self.file_content is not None:
            file = parse_scenario(self.file_content, self.file_path)
            return FaultScenario(file.with_overrides(self.overrides))
        return make(self.key, **self.overrides)

    def as_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "overrides": dict(self.overrides),
            "file_content": self.file_content,
            "file_path": self.file_path,
            "variant": dict(self.variant),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ScenarioRef:
        return cls(
            data["key"],
            data["overrides"],
            data["file_content"],
            data["file_path"],
            data.get("variant", {}),
        )


def resolve_scenarios(
    names: Sequence[str], overrides: Mapping[str, Any]
) -> tuple[ScenarioRef, ...]:
    """Scenario ids, ``.toml`` files and suites (:mod:`fault_scenarios.scenarios.suites`) as
    the refs a campaign runs."""
    return tuple(
        dataclasses.replace(resolve_scenario(name, settings), variant=variant)
        for name, variant, settings in expand(names, overrides)
    )


def resolve_scenario(name: str, overrides: Mapping[str, Any]) -> ScenarioRef:
    """``name`` is a registered id or a path to a ``.toml`` file; checks it builds."""
    registered = name in scenario_ids()
    if not registered and (name.endswith(".toml") or Path(name).is_file()):
        file: ScenarioFile = load_scenario_file(name)
        ref = ScenarioRef(file.id, dict(overrides), dict(file.raw), name)
    else:
        ref = ScenarioRef(name, dict(overrides))
    ref.build()  # any bad id, file or override fails here, before anything runs
    return ref


@dataclass(frozen=True, slots=True)
class RunSpec:
    run_id: int
    """The run's index in the whole campaign (scenario-major)."""
    scenario: ScenarioRef
    index: int
    """The run's index within its scenario."""
    seed: int
    point: Mapping[str, Any] | None = None
    """Fault values chosen by a search instead of sampled (``"<fault>.<name>"`` -> value)."""


def run_seed(campaign_seed: int, scenario_key: str, index: int) -> int:
    """The seed of run ``index`` of ``scenario_key``: independent of workers and order."""
    sequence = np.random.SeedSequence([campaign_seed, zlib.crc32(scenario_key.encode()), index])
    return int(sequence.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def plan(scenarios: Sequence[ScenarioRef], runs: int, seed: int) -> list[RunSpec]:
    specs, run_id = [], 0
    for scenario in scenarios:
        for index in range(runs):
            specs.append(RunSpec(run_id, scenario, index, run_seed(seed, scenario.key, index)))
            run_id += 1
    return specs


def config_hash(scenarios: Sequence[ScenarioRef], runs: int, seed: int) -> str:
    """What makes two campaigns the same campaign (a resume must match it)."""
    # A file is identified by its content, not by how its path was typed.
    named = [{k: v for k, v in s.as_dict().items() if k != "file_path"} for s in scenarios]
    content: dict[str, Any] = {"scenarios": named, "runs": runs, "seed": seed}
    # A user's controller is code outside the package: its file's digest is part of the
    # campaign, so a resume after the file changed is refused (built-in controllers are in
    # the code version the summary records).
    users = sorted(
        {m for s in scenarios if is_entry_point(m := _method_of(s))}  # type: ignore[arg-type]
    )
    if users:
        content["controllers"] = [controller_source(m) for m in users]
    canonical = json.dumps(content, sort_keys=True, default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def _method_of(scenario: ScenarioRef) -> object:
    """The controller ``method`` a scenario's overrides or file set (None: its default)."""
    if "method" in scenario.overrides:
        return scenario.overrides["method"]
    controller = (scenario.file_content or {}).get("controller") or {}
    return controller.get("method") if isinstance(controller, Mapping) else None


@dataclass(frozen=True, slots=True)
class RunRecord:
    """One finished run, as stored (one row per run)."""

    run_id: int
    scenario: str
    index: int
    seed: int
    parameters: Mapping[str, Any]
    faults: Sequence[Mapping[str, Any]]
    verdicts: Sequence[Mapping[str, Any]]
    worst_true_deviation_m: float
    worst_measured_deviation_m: float | None
    estop_time_s: float | None
    final_mode: str | None
    final_level: str | None
    simulated_s: float
    wall_s: float
    trace: bytes | None = field(default=None, compare=False, repr=False)
    """The run's compact per-loop trace for reports (:func:`encode_trace`), stored apart."""
    platform: Mapping[str, Any] | None = field(default=None, compare=False, repr=False)
    """What computed the run's figures (:func:`platform_identity`; None: not recorded)."""
    controller_fault: str | None = None
    """The RCM controller's first fault in the run, with its time (None: none)."""
    summary: RunSummary | None = field(default=None, compare=False, repr=False)
    """What the reports read instead of the trace: its sketches and insertion figures, kept
    whether or not the trace is (None: a record read back from the store)."""

    @property
    def passed(self) -> bool:
        return all(v["passed"] for v in self.verdicts)

    def as_dict(self) -> dict[str, Any]:
        return {
            name: getattr(self, name)
            for name in self.__dataclass_fields__
            if name not in ("trace", "platform", "controller_fault", "summary")
        }


TRACE_CHANNELS = ("time_s", "true_deviation_m", "measured_deviation_m", "vmax_scale")
INSERTION_CHANNELS = (
    "slider_advance_m",
    "tip_depth_m",
    "tip_distance_m",
    "estimated_distance_m",
    "oct_distance_m",
    "lateral_tip_m",
)


def encode_trace(result: Any) -> bytes | None:
    """What a report plots of a run (:func:`trace_arrays`), as compressed ``.npz`` bytes
    (self-describing: the reports read it with numpy alone); float32: about 10 kB a run."""
    return _encode(trace_arrays(result))


def _encode(arrays: dict[str, np.ndarray] | None) -> bytes | None:
    if arrays is None:
        return None
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def trace_arrays(result: Any) -> dict[str, np.ndarray] | None:
    """What a report plots of a run: per loop the time, the true and measured deviation, the
    Vmax scale, the mode and the level, and for an insertion its depth channels
    (``insertion.<name>``); for the loop-time test its modelled and measured compute times
    (None: a run of neither kind)."""
    arrays: dict[str, np.ndarray] = {}
    if isinstance(result, SimulationResult):
        trace = result.trace
        for name in TRACE_CHANNELS:
            arrays[name] = np.asarray(getattr(trace, name), dtype=np.float32)
        arrays["mode"] = np.asarray(trace.mode, dtype="U16")
        arrays["level"] = np.asarray(trace.level, dtype="U16")
        arrays["operating"] = np.asarray(trace.operating, dtype=bool)
        if result.insertion is not None:
            insertion = result.insertion
            for name in INSERTION_CHANNELS:
                arrays[f"insertion.{name}"] = np.asarray(getattr(insertion, name), dtype=np.float32)
            arrays["insertion.target_depth_m"] = np.array([insertion.target_depth_m])
            arrays["insertion.hard_limit_m"] = np.array([insertion.hard_limit_m])
            arrays["insertion.done"] = np.array([1.0 if insertion.final_phase == "done" else 0.0])
            for name in ("punctured_advance_m", "assumed_puncture_advance_m"):
                value = getattr(insertion, name)
                arrays[f"insertion.{name}"] = np.array([np.nan if value is None else value])
    elif hasattr(result, "modelled_compute_s"):
        arrays["modelled_compute_s"] = np.asarray(result.modelled_compute_s, dtype=np.float32)
        arrays["measured_compute_s"] = np.asarray(result.measured_compute_s, dtype=np.float32)
        arrays["modelled_periods_s"] = np.asarray(result.modelled_periods_s, dtype=np.float32)
    else:
        return None
    return arrays


def user_requirements_of(scenario: Any) -> Mapping[str, StlRequirement]:
    """The STL requirements a built scenario's file states of its own (none: a built-in's)."""
    return dict(getattr(getattr(scenario, "file", None), "stl_requirements", {}) or {})


def check_stated_alike(scenarios: Sequence[Any]) -> None:
    """Scenario files of one campaign that state an STL requirement of one id must state the
    same formula (a report names a requirement once): bad input otherwise."""
    stated: dict[str, tuple[str, str]] = {}
    for scenario in scenarios:
        label = getattr(scenario, "id", None) or getattr(getattr(scenario, "file", None), "id", "")
        for requirement in user_requirements_of(scenario).values():
            first = stated.setdefault(requirement.id, (requirement.formula, str(label)))
            if first[0] != requirement.formula:
                raise ConfigError(
                    "requirements.stl",
                    f"{requirement.id} is stated as {first[0]!r} by {first[1]} and as "
                    f"{requirement.formula!r} by {label}: give one of them another id",
                )


def requirements_of(scenario: Any) -> tuple[str, ...]:
    """The requirements a built scenario's runs are judged by (a paper scenario that names
    none: the paper's)."""
    return tuple(getattr(scenario, "requirements", PAPER_REQUIREMENTS))


def execute_run(run: RunSpec, keep_result: bool = False) -> RunRecord | tuple[RunRecord, Any]:
    """Run one campaign run and judge it (``keep_result``: also return the raw result)."""
    start = time.perf_counter()
    scenario = run.scenario.build()
    if run.point is None:
        result = scenario.run(run.seed)
    else:
        if not isinstance(scenario, FaultScenario):
            raise ConfigError("scenario", f"{run.scenario.key} has no fault parameters to choose")
        result = scenario.run(run.seed, faults=apply_point(scenario, run.seed, run.point))
    wall = time.perf_counter() - start
    record = dataclasses.replace(_record(run, scenario, result, wall), platform=platform_identity())
    return (record, result) if keep_result else record


def apply_point(
    scenario: FaultScenario, seed: int, point: Mapping[str, Any]
) -> tuple[SampledFault, ...]:
    """The run's sampled faults with the values of ``point`` put in: ``"<i>.<parameter>"``,
    ``"<i>.trigger"`` or ``"<i>.duration_s"`` for fault ``i``."""
    faults = list(scenario.sample_faults(seed))
    for key, value in point.items():
        index_text, _, name = key.partition(".")
        index = int(index_text)
        fault = faults[index]
        if name == "trigger":
            faults[index] = dataclasses.replace(
                fault, trigger=dataclasses.replace(fault.trigger, value=value)
            )
        elif name == "duration_s":
            faults[index] = dataclasses.replace(fault, duration_s=float(value))
        else:
            faults[index] = dataclasses.replace(fault, values={**fault.values, name: value})
    return tuple(faults)


def _record(run: RunSpec, scenario: Any, result: Any, wall: float) -> RunRecord:
    parameters: dict[str, Any] = dict(getattr(scenario, "settings", {}) or {})
    if run.point is not None:
        parameters["search_point"] = dict(run.point)
    if not parameters and hasattr(scenario, "__dataclass_fields__"):
        parameters = {
            k: getattr(scenario, k)
            for k in scenario.__dataclass_fields__
            if isinstance(getattr(scenario, k), int | float | str | bool)
        }
    common = (run.run_id, run.scenario.label, run.index, run.seed, parameters)
    arrays = trace_arrays(result)
    kept = {"summary": RunSummary.of_trace(arrays)}
    if not isinstance(result, SimulationResult):
        # Not a closed-loop run (the free-hand surgeon, the loop-time test): no verdicts.
        worst = float(getattr(result, "worst_true_deviation_m", math.nan))
        simulated = float(getattr(result, "simulated_s", 0.0))
        return RunRecord(
            *common, [], [], worst, None, None, None, None, simulated, wall, _encode(arrays), **kept
        )
    summary = result.summary
    requirements = requirements_of(scenario)
    judged = judge(requirements, result, result.spec.supervisor, user_requirements_of(scenario))
    verdicts = [v.as_dict() for v in judged]
    return RunRecord(
        *common,
        [f.as_dict() for f in result.applied_faults],
        verdicts,
        summary.worst_true_deviation_m,
        summary.worst_measured_deviation_m,
        summary.estop_time_s,
        summary.final_mode,
        summary.final_level,
        summary.simulated_s,
        wall,
        _encode(arrays),
        controller_fault=summary.controller_fault,
        **kept,
    )
