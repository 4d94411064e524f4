"""The named signals of one run: what a requirement in signal temporal logic is a formula over.

One sample per control loop (an STL formula's time counts loops: ``eventually[0:7]`` is
"within seven loops", 105 ms at the default 15 ms period). Values are SI; modes, safety levels
and other facts are indicators, 1 when true and 0 when not, so that a formula tests them with
``> 0.5`` (a robustness of +-0.5, far outside any deviation in metres, so that the deviation,
not the indicator, sets the robustness where both count). A few signals are constants of the
run (the tolerance ``eps``, the insertion's hard depth limit), so that a formula names a limit
instead of repeating its number.

Two signals carry what STL cannot state by itself, an accumulation: ``fault_clock`` (how long a
detectable fault has acted, by the visibility rule of :mod:`fault_scenarios.faults.visibility`,
until the e-stop) and ``stop_travel`` (how far a motor has moved since the e-stop settled).
They are computed by the same functions as the Python checks of
:mod:`fault_scenarios.scenarios.requirements`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fault_scenarios.faults.taxonomy import FAULT_TYPES, STRAY_M
from fault_scenarios.faults.visibility import visibly_commanded
from fault_scenarios.scenarios.requirements import (
    FORCED_MOTION_FAULTS,
    LATERAL_LIMIT_M,
    STOP_SETTLE_LOOPS,
    STOP_TOLERANCE_M,
    TARGET_TOLERANCE_M,
    excused_motion,
    stray_m,
    to_nanosecond,
)
from fault_scenarios.simulation.closed_loop import SimulationResult
from safety_core.safety_states import Mode, SafetyLevel
from safety_core.supervisor import SupervisorParams


@dataclass(frozen=True, slots=True)
class Signal:
    name: str
    unit: str
    meaning: str


SIGNALS: dict[str, Signal] = {
    s.name: s
    for s in (
        Signal("true_dev", "m", "true RCM deviation (the worst within the loop)"),
        Signal("d_rcm", "m", "RCM deviation the safety core measured (0 when it has none)"),
        Signal("vmax", "1", "Vmax scale commanded in the loop"),
        Signal(
            "vmax_floored", "0/1", "the Vmax scale in force at the loop's start is at its floor"
        ),
        Signal("speed", "m/s", "fastest commanded motor speed"),
        Signal("trocar_force", "N", "force of the trocar on the needle"),
        Signal("idle", "0/1", "mode idle"),
        Signal("unconstrained", "0/1", "mode unconstrained"),
        Signal("rcm", "0/1", "mode RCM"),
        Signal("insertion", "0/1", "mode insertion"),
        Signal("normal", "0/1", "safety level normal"),
        Signal("speed_limited", "0/1", "safety level speed-limited"),
        Signal("estop", "0/1", "safety level e-stop"),
        Signal("operating", "0/1", "the operator's phase (after registration and insertion)"),
        Signal("fault", "0/1", "an injected fault is active"),
        Signal(
            "fault_clock",
            "s",
            "how long the detectable fault nearest its bound has acted by the visibility rule "
            "(from its effective onset; for a fault on a motor, only while the motor was "
            "commanded visibly), frozen at its e-stop",
        ),
        Signal("fault_bound", "s", "that fault's stated e-stop time (inf: no such fault)"),
        Signal(
            "stop_travel",
            "m",
            "farthest any motor has moved since the e-stop settled (two loops), leaving out "
            "motion a mechanical fault forced; 0 outside the first e-stop",
        ),
        Signal("q14_step", "m", "largest change of the commanded q1..q4 since the last loop"),
        Signal("depth", "m", "true tip depth below the retina's surface (0: none, or above it)"),
        Signal("touching", "0/1", "the tip is in contact with the tissue"),
        Signal("lateral", "m", "tip motion across the needle since contact (0 before)"),
        Signal(
            "oct_age", "s", "age of the newest OCT volume in insertion (inf: none yet; 0 outside)"
        ),
        Signal("ended_done", "0/1", "the last loop of a run whose insertion program ended done"),
        Signal("eps", "m", "constant: the RCM tolerance eps"),
        Signal("kappa_eps", "m", "constant: kappa eps, where Vmax is lowered"),
        Signal("loop_period", "s", "constant: the nominal control period"),
        Signal("stop_tolerance", "m", "constant: motion allowed after an e-stop (20 µm)"),
        Signal("depth_limit", "m", "constant: the insertion's hard depth limit (inf: none)"),
        Signal("target_depth", "m", "constant: the insertion's target depth (0: none)"),
        Signal("target_tolerance", "m", "constant: depth accuracy of an injection (25 µm)"),
        Signal("lateral_limit", "m", "constant: lateral tip motion allowed (25 µm)"),
        Signal("oct_max_age", "s", "constant: the oldest OCT volume the safety core accepts"),
    )
}


def run_signals(result: SimulationResult, supervisor: SupervisorParams) -> dict[str, np.ndarray]:
    """Every signal of :data:`SIGNALS` for ``result``, one float sample per loop."""
    trace = result.trace
    loops = len(trace.time_s)
    deviation = supervisor.deviation
    previous_scale = np.concatenate(([1.0], trace.vmax_scale[:-1]))
    commanded = trace.commanded_motors_m
    q14_step = np.zeros(loops)
    if loops > 1:
        q14_step[1:] = np.max(np.abs(np.diff(commanded[:, :4], axis=0)), axis=1)
    signals: dict[str, np.ndarray] = {
        "true_dev": np.asarray(trace.true_deviation_m, dtype=float),
        "d_rcm": np.nan_to_num(trace.measured_deviation_m, nan=0.0, posinf=0.0, neginf=0.0),
        "vmax": np.asarray(trace.vmax_scale, dtype=float),
        "vmax_floored": _indicator(previous_scale <= deviation.floor_scale),
        "speed": np.max(np.abs(trace.commanded_speeds_m_s), axis=1) if loops else np.zeros(0),
        "trocar_force": _norm(trace.trocar_force_n, loops),
        "operating": _indicator(trace.operating),
        "fault": _fault_active(result),
        "q14_step": q14_step,
        **_fault_clock(result, supervisor),
        "stop_travel": _stop_travel(result),
        **_insertion_signals(result, supervisor),
    }
    for mode in Mode:
        signals[mode.value] = _indicator([m == mode.value for m in trace.mode])
    for level in SafetyLevel:
        signals[level.value] = _indicator([lv == level.value for lv in trace.level])
    constants = {
        "eps": deviation.tolerance_m,
        "kappa_eps": deviation.kappa * deviation.tolerance_m,
        "loop_period": supervisor.loop_period_s,
        "stop_tolerance": STOP_TOLERANCE_M,
        "target_tolerance": TARGET_TOLERANCE_M,
        "lateral_limit": LATERAL_LIMIT_M,
        "oct_max_age": supervisor.oct.max_age_s,
    }
    for name, value in constants.items():
        signals[name] = np.full(loops, float(value))
    assert set(signals) == set(SIGNALS), set(signals) ^ set(SIGNALS)
    return signals


def _indicator(values: object) -> np.ndarray:
    return np.asarray(values, dtype=bool).astype(float)


def _norm(values: np.ndarray, loops: int) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 2:
        return np.linalg.norm(array, axis=1)
    return np.abs(array) if array.size else np.zeros(loops)


def _fault_active(result: SimulationResult) -> np.ndarray:
    times = result.trace.time_s
    active = np.zeros(len(times), dtype=bool)
    for fault in result.applied_faults:
        if fault.start_s is None:
            continue
        end = fault.end_s if fault.end_s is not None else math.inf
        active |= (times >= fault.start_s) & (times < end)
    return active.astype(float)


def _fault_clock(result: SimulationResult, supervisor: SupervisorParams) -> dict[str, np.ndarray]:
    """Per loop, the clock and bound of the detectable fault with the least slack, each clock
    counted as FAULT-ESTOP counts its fault's latency."""
    trace = result.trace
    times = trace.time_s
    clock = np.zeros(len(times))
    bound = np.full(len(times), math.inf)
    estops = times[np.array([lv == SafetyLevel.ESTOP.value for lv in trace.level], dtype=bool)]
    for fault in result.applied_faults:
        start = fault.detection_start_s
        if not fault.detectable or start is None or not fault.seen:
            continue
        after = estops[estops >= start - supervisor.loop_period_s]
        end = fault.end_s if fault.end_s is not None else math.inf
        motor = int(fault.values.get("motor", 0))
        if (
            fault.key in FORCED_MOTION_FAULTS
            and not len(after)
            and stray_m(trace, motor, start, end) < STRAY_M
        ):
            continue  # moved its motor as commanded: nothing to tell it from health
        stop = max(float(after[0]), start) if len(after) else math.inf
        if FAULT_TYPES[fault.key].acts_on_motion:
            # FAULT-ESTOP's latency, accumulated loop by loop: the periods of the loops from
            # the onset to the e-stop (or the fault's end) that commanded its motor visibly.
            visible = visibly_commanded(
                trace.commanded_displacement_m[:, motor], supervisor.following
            )
            counted = visible & (times >= start) & (times < min(stop, end))
            own = np.round(np.cumsum(np.where(counted, trace.period_s, 0.0)), 9)
        else:
            own = np.array([to_nanosecond(max(min(t, stop) - start, 0.0)) for t in times])
        assert fault.detection_bound_s is not None
        slack_now = bound - clock
        own_slack = fault.detection_bound_s - own
        nearer = own_slack < slack_now
        clock = np.where(nearer, own, clock)
        bound = np.where(nearer, fault.detection_bound_s, bound)
    return {"fault_clock": clock, "fault_bound": bound}


def _stop_travel(result: SimulationResult) -> np.ndarray:
    """ESTOP-STOPS' accumulation, per loop: from the first e-stop, once settled, to its reset."""
    trace = result.trace
    levels = [lv == SafetyLevel.ESTOP.value for lv in trace.level]
    travel = np.zeros(len(levels))
    if not any(levels):
        return travel
    first = levels.index(True) + STOP_SETTLE_LOOPS
    motors = trace.true_motors_m
    excused = excused_motion(result.applied_faults, trace.time_s)
    travelled = np.zeros(motors.shape[1])
    for i in range(first + 1, len(levels)):
        if not levels[i]:
            break
        step = np.abs(motors[i] - motors[i - 1])
        step[excused[i] | excused[i - 1]] = 0.0
        travelled += step
        travel[i] = travelled.max()
    return travel


def _insertion_signals(
    result: SimulationResult, supervisor: SupervisorParams
) -> dict[str, np.ndarray]:
    loops = len(result.trace.time_s)
    insertion = result.insertion
    if insertion is None:
        zeros = np.zeros(loops)
        return {
            "depth": zeros,
            "touching": zeros,
            "lateral": zeros,
            "oct_age": zeros,
            "ended_done": zeros,
            "depth_limit": np.full(loops, math.inf),
            "target_depth": zeros,
        }
    in_insertion = np.array([m == Mode.INSERTION.value for m in result.trace.mode], dtype=bool)
    touching = in_insertion & np.isfinite(insertion.lateral_tip_m)
    ended_done = np.zeros(loops)
    if insertion.final_phase == "done" and loops:
        ended_done[-1] = 1.0
    depth = np.nan_to_num(np.asarray(insertion.tip_depth_m, dtype=float), nan=0.0)
    return {
        "depth": depth,
        "touching": touching.astype(float),
        "lateral": np.where(touching, np.nan_to_num(insertion.lateral_tip_m, nan=0.0), 0.0),
        # inf before the first volume stays inf (nan_to_num would make it 1.8e308).
        "oct_age": np.where(in_insertion, np.asarray(insertion.oct_age_s, dtype=float), 0.0),
        "ended_done": ended_done,
        "depth_limit": np.full(loops, float(insertion.hard_limit_m)),
        "target_depth": np.full(loops, float(insertion.target_depth_m)),
    }
