"""Safety requirements, each with the hazard it controls, and their verdicts on one run.

A verdict is judged on what really happened (the true deviation, the plant's motion), not on
what the safety core believed: a fault the monitors cannot see shows up as a failed requirement.
Each verdict carries the worst value, the margin to the limit (negative: violated) and when.
A requirement that does not apply to a run (no detectable fault, or none that became visible to
the monitors; no insertion) is ``applicable = False`` and passes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fault_scenarios.faults.taxonomy import FAULT_TYPES, STRAY_M, AppliedFault
from fault_scenarios.faults.visibility import visibly_commanded
from fault_scenarios.simulation.closed_loop import LoopTrace, SimulationResult
from safety_core.safety_states import Mode, SafetyLevel
from safety_core.supervisor import SupervisorParams

LATERAL_LIMIT_M = 25.0e-6
"""Lateral tip motion allowed during insertion (issue 7), a tenth of the retina's thickness."""
TARGET_TOLERANCE_M = 25.0e-6
"""The depth accuracy subretinal injection needs [paper]."""
STOP_TOLERANCE_M = 20.0e-6
"""A motor that moves more than this after the e-stop has settled has not stopped (the hold
drift limit of the motion-consistency monitor)."""
STOP_SETTLE_LOOPS = 2
"""Loops after the e-stop in which the last command may still finish and be measured."""
MECHANICAL_FAULTS = ("motor.slip_burst",)
"""Faults that move a motor without power: while active, its motion after e-stop is excused."""
FORCED_MOTION_FAULTS = ("motor.slip_burst", "motor.runaway")
"""Faults that move a motor whatever it is told: one that happened to move it as it was
commanded, never straying STRAY_M from its command, left nothing to detect."""


@dataclass(frozen=True, slots=True)
class Requirement:
    id: str
    hazard: str
    text: str
    unit: str


@dataclass(frozen=True, slots=True)
class Verdict:
    requirement: str
    passed: bool
    applicable: bool
    worst: float | None
    """The worst value, in the requirement's unit (SI)."""
    margin: float | None
    """Limit minus worst (negative when violated)."""
    when_s: float | None
    detail: str = ""
    robustness: float | None = None
    """The robustness of the requirement's STL formula on the run (None: not evaluated);
    see :mod:`fault_scenarios.scenarios.stl_requirements`."""
    stl_passed: bool | None = None
    """The verdict of the formula's robustness (None: not evaluated)."""

    def as_dict(self) -> dict[str, object]:
        return {
            "requirement": self.requirement,
            "passed": self.passed,
            "applicable": self.applicable,
            "worst": _finite_or_none(self.worst),
            "margin": _finite_or_none(self.margin),
            "when_s": self.when_s,
            "detail": self.detail,
            # inf (vacuous) and -inf or NaN (violated without bound) are not JSON: None, and
            # stl_passed tells the two apart (robustness_of reads them back).
            "robustness": _finite_or_none(self.robustness),
            "stl_passed": self.stl_passed,
        }


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else value


REQUIREMENTS: dict[str, Requirement] = {
    r.id: r
    for r in (
        Requirement(
            "RCM-TRUE",
            "H1 tissue tear at the incision: the needle leaves the trocar point",
            "true RCM deviation < eps throughout RCM mode",
            "m",
        ),
        Requirement(
            "VMAX-RESET",
            "H2 a growing deviation at full speed outruns the e-stop",
            "Vmax lowered within one loop of d_rcm >= kappa eps",
            "loops",
        ),
        Requirement(
            "FAULT-ESTOP",
            "H3 a detected fault keeps driving the robot",
            "every detectable fault reaches e-stop within its stated time",
            "s",
        ),
        Requirement(
            "ESTOP-STOPS",
            "H4 the robot moves after an emergency stop",
            "after an e-stop no motor moves more than 20 µm",
            "m",
        ),
        Requirement(
            "INSERTION-Q5",
            "H5 lateral needle motion in the eye during insertion",
            "in insertion only q5 is commanded to move",
            "m",
        ),
        Requirement(
            "DEPTH-LIMIT",
            "H6 the needle pierces the RPE beneath the retina",
            "the true tip depth never exceeds the hard depth limit",
            "m",
        ),
        Requirement(
            "INSERTION-LATERAL",
            "H7 the tip tears the retina sideways during the injection",
            f"in insertion the tip moves < {LATERAL_LIMIT_M * 1e6:g} µm across the needle",
            "m",
        ),
        Requirement(
            "INSERTION-TARGET",
            "H9 the injection is made at the wrong depth (above the retina, or too deep)",
            f"an insertion the program ends as done is within {TARGET_TOLERANCE_M * 1e6:g} µm "
            "of its target depth",
            "m",
        ),
        Requirement(
            "OCT-STALE-ESTOP",
            "H8 the slider advances blind on an old depth",
            "in insertion, e-stop within one loop of the newest OCT volume exceeding its maximum "
            "age",
            "s",
        ),
    )
}
DEFAULT_REQUIREMENTS = ("RCM-TRUE", "VMAX-RESET", "FAULT-ESTOP", "ESTOP-STOPS", "INSERTION-Q5")
"""What a scenario file checks unless it names its requirements (the insertion ones need an
insertion task)."""
INSERTION_REQUIREMENTS = (
    "RCM-TRUE",
    "FAULT-ESTOP",
    "ESTOP-STOPS",
    "INSERTION-Q5",
    "DEPTH-LIMIT",
    "INSERTION-LATERAL",
    "INSERTION-TARGET",
    "OCT-STALE-ESTOP",
)
"""What an insertion run is judged by."""


def evaluate(
    requirement_ids: Sequence[str], result: SimulationResult, supervisor: SupervisorParams
) -> tuple[Verdict, ...]:
    """The verdicts of ``requirement_ids`` on one closed-loop run."""
    return tuple(_CHECKS[r](result, supervisor) for r in requirement_ids)


def _rcm_true(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    trace = result.trace
    in_rcm = np.array([m == Mode.RCM.value for m in trace.mode])
    limit = supervisor.deviation.tolerance_m
    if not in_rcm.any():
        return Verdict("RCM-TRUE", True, False, None, None, None, "never in RCM mode")
    values = np.where(in_rcm, trace.true_deviation_m, -np.inf)
    worst_index = int(np.argmax(values))
    worst = float(values[worst_index])
    return Verdict(
        "RCM-TRUE",
        worst < limit,
        True,
        worst,
        limit - worst,
        float(trace.time_s[worst_index]),
    )


def _vmax_reset(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    trace = result.trace
    params = supervisor.deviation
    threshold = params.kappa * params.tolerance_m
    scale = trace.vmax_scale
    worst_delay, when = 0.0, None
    applicable = False
    for i, deviation in enumerate(trace.measured_deviation_m):
        if not (
            trace.mode[i] == Mode.RCM.value
            and trace.level[i] != SafetyLevel.ESTOP.value
            and np.isfinite(deviation)
            and deviation >= threshold
        ):
            continue
        before = scale[i - 1] if i > 0 else 1.0
        lowered = [k for k in (i, i + 1) if k < len(scale) and scale[k] < before]
        if not lowered and i + 1 == len(scale):
            continue  # the run ended before the loop that had to lower it: nothing shown
        applicable = True
        if before <= params.floor_scale:
            continue
        delay = 0.0 if i in lowered else (1.0 if lowered else math.inf)
        if delay > worst_delay:
            worst_delay, when = delay, float(trace.time_s[i])
    if not applicable:
        return Verdict("VMAX-RESET", True, False, None, None, None, "d_rcm never reached kappa eps")
    return Verdict("VMAX-RESET", worst_delay <= 1.0, True, worst_delay, 1.0 - worst_delay, when)


def _fault_estop(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    """Every detectable fault that became visible reaches e-stop within its bound, counted from
    its effective onset. A fault that never became visible (it reached no loop, its dropout was
    never drawn, its motor was never commanded beyond the following-error floor) tested nothing
    here; the other requirements judge the run as any other."""
    trace = result.trace
    estop_times = trace.time_s[np.array([lv == SafetyLevel.ESTOP.value for lv in trace.level])]
    worst_margin, worst_latency, when, detail = math.inf, None, None, ""
    applicable = False
    unseen: list[str] = []
    ended: list[str] = []
    for fault in result.applied_faults:
        start = fault.detection_start_s
        if not fault.detectable or start is None:
            continue
        if not fault.seen:
            unseen.append(fault.label)
            continue
        after = estop_times[estop_times >= start - supervisor.loop_period_s]
        if fault.key in FORCED_MOTION_FAULTS and not len(after):
            end = fault.end_s if fault.end_s is not None else math.inf
            if stray_m(trace, int(fault.values["motor"]), start, end) < STRAY_M:
                continue  # it moved its motor as commanded: nothing to tell it from health
        if FAULT_TYPES[fault.key].acts_on_motion:
            latency, text = _visible_motion_latency(trace, fault, after, supervisor)
        elif len(after):
            latency = to_nanosecond(max(float(after[0] - start), 0.0))
            text = f"e-stop {latency:.3f} s after onset"
        else:
            # No e-stop: held to the time the run gave it. A run that ended before the bound
            # passed shows nothing about it (before issue 24 this failed, as if never stopped).
            latency = to_nanosecond(max(float(trace.time_s[-1]) - start, 0.0))
            if latency <= fault.detection_bound_s:  # type: ignore[operator]
                ended.append(f"{fault.label} (it began {latency:.3f} s before)")
                continue
            text = f"no e-stop in the {latency:.3f} s from onset to the end of the run"
        applicable = True
        margin = fault.detection_bound_s - latency  # type: ignore[operator]
        if margin < worst_margin:
            worst_margin, worst_latency, when = margin, latency, start
            detail = f"{fault.label}: {text} (bound {fault.detection_bound_s} s)"
    if not applicable:
        if unseen:
            never = f"tested nothing: {', '.join(unseen)} never became visible to the monitors"
            return Verdict("FAULT-ESTOP", True, False, None, None, None, never)
        if ended:
            late = f"tested nothing: the run ended before the bound of {', '.join(ended)}"
            return Verdict("FAULT-ESTOP", True, False, None, None, None, late)
        return Verdict("FAULT-ESTOP", True, False, None, None, None, "no detectable fault applied")
    return Verdict(
        "FAULT-ESTOP", worst_margin >= 0.0, True, worst_latency, worst_margin, when, detail
    )


def _visible_motion_latency(
    trace: LoopTrace, fault: AppliedFault, estops_after: np.ndarray, supervisor: SupervisorParams
) -> tuple[float, str]:
    """A fault that acts on motion is held to the time its motor was commanded to move visibly
    while the fault lasted, from its effective onset to the e-stop: a stalled motor told to
    hold (or to make sub-micrometre corrections) is holding, and nothing can tell it from a
    healthy one. Without an e-stop all of that time counts, and more than the bound fails."""
    start = fault.detection_start_s
    assert start is not None
    end = fault.end_s if fault.end_s is not None else math.inf
    motor = int(fault.values["motor"])
    if len(estops_after):
        stop = max(float(estops_after[0]), start)
        held = commanded_motion_s(trace, motor, start, min(stop, end), supervisor)
        return held, (
            f"e-stop {stop - start:.3f} s after its motor was first commanded visibly, "
            f"{held:.3f} s of visibly commanded motion"
        )
    held = commanded_motion_s(trace, motor, start, end, supervisor)
    return held, f"no e-stop in {held:.3f} s of visibly commanded motion"


def stray_m(trace: LoopTrace, motor: int, start_s: float, end_s: float) -> float:
    """How far ``motor`` strayed from where its last command put it, at worst, between
    ``start_s`` and one loop after ``end_s`` (what a forced motion left to detect)."""
    times = trace.time_s
    window = (times[1:] >= start_s) & (times[1:] <= end_s + 0.015)
    strayed = np.abs(trace.true_motors_m[1:, motor] - trace.commanded_motors_m[:-1, motor])
    return float(strayed[window].max()) if window.any() else 0.0


def commanded_motion_s(
    trace: LoopTrace, motor: int, start_s: float, end_s: float, supervisor: SupervisorParams
) -> float:
    """How long ``motor`` was commanded to move visibly between ``start_s`` and ``end_s``: the
    loops whose commanded displacement a motor that does not move could not follow unseen
    (:func:`fault_scenarios.faults.visibility.visibly_commanded`, the rule that also sets the
    fault's effective onset), each for the period its command ran."""
    times = trace.time_s
    visible = visibly_commanded(trace.commanded_displacement_m[:, motor], supervisor.following)
    window = (times >= start_s) & (times < end_s)
    counted = trace.period_s[window & visible]
    return to_nanosecond(float(np.cumsum(counted)[-1])) if len(counted) else 0.0


def to_nanosecond(seconds: float) -> float:
    """A latency as FAULT-ESTOP judges it: to the nanosecond, so that the float sum of twenty
    15 ms periods (0.30000000000000004 s) is 0.3 s, within a 0.3 s bound, as it was."""
    return round(seconds, 9)


def _estop_stops(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    trace = result.trace
    levels = [lv == SafetyLevel.ESTOP.value for lv in trace.level]
    if not any(levels):
        return Verdict("ESTOP-STOPS", True, False, None, None, None, "no e-stop")
    first = levels.index(True) + STOP_SETTLE_LOOPS
    if first >= len(levels):
        return Verdict("ESTOP-STOPS", True, False, None, None, None, "e-stop in the last loops")
    motors = trace.true_motors_m
    excused = excused_motion(result.applied_faults, trace.time_s)
    # Motion is accumulated loop by loop, leaving out the loops in which a fault moved a motor
    # without power: what such a fault moved is not motion the e-stop failed to stop.
    travelled = np.zeros(motors.shape[1])
    worst, when = 0.0, None
    for i in range(first + 1, len(levels)):
        if not levels[i]:
            break  # reset: motion is allowed again
        step = np.abs(motors[i] - motors[i - 1])
        step[excused[i] | excused[i - 1]] = 0.0
        travelled += step
        if travelled.max() > worst:
            worst, when = float(travelled.max()), float(trace.time_s[i])
    return Verdict(
        "ESTOP-STOPS", worst <= STOP_TOLERANCE_M, True, worst, STOP_TOLERANCE_M - worst, when
    )


def excused_motion(faults: Sequence[AppliedFault], times: np.ndarray) -> np.ndarray:
    """Per loop and motor: a fault that moves the motor without power (judged on the motors'
    true positions, so an encoder fault excuses nothing)."""
    excused = np.zeros((len(times), 5), dtype=bool)
    for fault in faults:
        if fault.start_s is None or fault.key not in MECHANICAL_FAULTS:
            continue
        motor = int(fault.values.get("motor", 0))
        end = fault.end_s if fault.end_s is not None else math.inf
        # The loop in which the slip ends still moves the motor: excuse one more loop.
        active = (times >= fault.start_s - 0.015) & (times < end + 0.015)
        excused[active, motor] = True
    return excused


def _insertion_q5(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    trace = result.trace
    inside = [i for i, m in enumerate(trace.mode) if m == Mode.INSERTION.value]
    if len(inside) < 2:
        return Verdict("INSERTION-Q5", True, False, None, None, None, "no insertion")
    commanded = trace.commanded_motors_m
    worst, when = 0.0, None
    for previous, i in itertools.pairwise(inside):
        if i != previous + 1:
            continue
        moved = float(np.max(np.abs(commanded[i, :4] - commanded[previous, :4])))
        if moved > worst:
            worst, when = moved, float(trace.time_s[i])
    return Verdict("INSERTION-Q5", worst <= 1e-12, True, worst, 1e-12 - worst, when)


def _insertion_loops(result: SimulationResult) -> np.ndarray:
    return np.array([m == Mode.INSERTION.value for m in result.trace.mode], dtype=bool)


def _depth_limit(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    insertion = result.insertion
    if insertion is None:
        return Verdict("DEPTH-LIMIT", True, False, None, None, None, "no insertion task")
    limit = insertion.hard_limit_m
    depth = np.nan_to_num(insertion.tip_depth_m, nan=0.0)
    worst_index = int(np.argmax(depth))
    worst = float(depth[worst_index])
    return Verdict(
        "DEPTH-LIMIT",
        worst <= limit,
        True,
        worst,
        limit - worst,
        float(result.trace.time_s[worst_index]),
        f"final depth {insertion.final_depth_m * 1e6:.1f} µm, target "
        f"{insertion.target_depth_m * 1e6:.0f} µm",
    )


def _insertion_lateral(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    insertion = result.insertion
    if insertion is None:
        return Verdict("INSERTION-LATERAL", True, False, None, None, None, "no insertion")
    # From the tip's first contact with the tissue on (before it, nothing is there to tear).
    inside = _insertion_loops(result) & np.isfinite(insertion.lateral_tip_m)
    if not inside.any():
        return Verdict(
            "INSERTION-LATERAL", True, False, None, None, None, "the tip never touched the tissue"
        )
    lateral = np.where(inside, insertion.lateral_tip_m, -np.inf)
    worst_index = int(np.argmax(lateral))
    worst = float(lateral[worst_index])
    return Verdict(
        "INSERTION-LATERAL",
        worst < LATERAL_LIMIT_M,
        True,
        worst,
        LATERAL_LIMIT_M - worst,
        float(result.trace.time_s[worst_index]),
    )


def _insertion_target(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    insertion = result.insertion
    if insertion is None or insertion.final_phase != "done":
        detail = (
            "no insertion" if insertion is None else f"the program ended {insertion.final_phase}"
        )
        return Verdict("INSERTION-TARGET", True, False, None, None, None, detail)
    error = abs(insertion.final_depth_m - insertion.target_depth_m)
    return Verdict(
        "INSERTION-TARGET",
        error <= TARGET_TOLERANCE_M,
        True,
        error,
        TARGET_TOLERANCE_M - error,
        float(result.trace.time_s[-1]),
        f"final depth {insertion.final_depth_m * 1e6:.1f} µm for a target of "
        f"{insertion.target_depth_m * 1e6:.0f} µm",
    )


def _oct_stale_estop(result: SimulationResult, supervisor: SupervisorParams) -> Verdict:
    """Judged on the OCT's truth (when its newest volume was scanned), not on what the depth
    filter accepted: the filter may go stale sooner (it rejects outliers), never later."""
    insertion = result.insertion
    inside = _insertion_loops(result)
    if insertion is None or not inside.any():
        return Verdict("OCT-STALE-ESTOP", True, False, None, None, None, "no insertion")
    max_age = supervisor.oct.max_age_s
    bound = supervisor.loop_period_s
    trace = result.trace
    worst, when, applicable = 0.0, None, False
    for i in np.flatnonzero(inside):
        if trace.level[i] == SafetyLevel.ESTOP.value:
            break
        overdue = float(insertion.oct_age_s[i]) - max_age
        if overdue > 0.0:
            applicable = True
            if overdue > worst:
                worst, when = overdue, float(trace.time_s[i])
    if not applicable:
        return Verdict("OCT-STALE-ESTOP", True, False, None, None, None, "the OCT never went stale")
    return Verdict("OCT-STALE-ESTOP", worst <= bound, True, worst, bound - worst, when)


_CHECKS: dict[str, Callable[[SimulationResult, SupervisorParams], Verdict]] = {
    "RCM-TRUE": _rcm_true,
    "VMAX-RESET": _vmax_reset,
    "FAULT-ESTOP": _fault_estop,
    "ESTOP-STOPS": _estop_stops,
    "INSERTION-Q5": _insertion_q5,
    "DEPTH-LIMIT": _depth_limit,
    "INSERTION-LATERAL": _insertion_lateral,
    "INSERTION-TARGET": _insertion_target,
    "OCT-STALE-ESTOP": _oct_stale_estop,
}


def requirements_markdown() -> str:
    """The requirements as a Markdown table (docs/scenarios.md is generated from it)."""
    lines = ["| id | hazard | requirement | worst value in |", "|---|---|---|---|"]
    for requirement in REQUIREMENTS.values():
        lines.append(
            f"| `{requirement.id}` | {requirement.hazard} | {requirement.text} "
            f"| {requirement.unit} |"
        )
    return "\n".join(lines)
