"""Random sequences of commands, inputs, faults and timings; the invariants after every loop.

A hypothesis ``RuleBasedStateMachine`` drives the supervisor on an exact plant with operator
commands, master inputs (NaN, +-inf, huge and zero included), encoder faults, plant shoves (so
that d_rcm grows), OCT readings and loop timings, and checks after *every* loop (SPEC §5):

1. no motor motion in e-stop (or idle);
2. in insertion the commands for motors 1-4 are exactly those latched on entry, at zero speed;
3. RCM and insertion motion only with a registered x_rcm;
4. shaped speed <= current Vmax on every axis;
5. change of shaped speed <= Amax * dt, except a stop (e-stop, idle, bad input) or a cut to a
   just-lowered Vmax, which may brake faster;
6. no non-finite value in any command, no negative speed;
7. the e-stop stays latched until a reset accepted in that loop;
8. d_rcm >= eps => e-stop in the same loop;
9. d_rcm >= kappa * eps => Vmax lowered in the same loop;
10. no commanded motor speed above the motor's unloaded speed;

and, against the plant itself: no motor moves over a loop commanded in e-stop or idle, motors
1-4 do not move over a loop commanded in insertion, and a reset is never accepted while a fault
is being injected.

11. no command sequence clears a latched cause whose condition has not cleared: every cause
    latched since the e-stop stays reported until a reset, and a reset is accepted only when
    this file's own reading of each latched cause's condition (SPEC §5) holds: re-registered
    or out of the eye for a deviation, the tip above the retina or out of the eye for a depth,
    a fresh volume for a stale OCT, three loops of honest readings for an encoder cause (a
    shove of the plant is no encoder fault), three loops on time for a timing cause, three
    clean loops for a motion cause.

12. a reading moves its baseline only by commanded motion or ``rebaseline``: once the motion of
    a motor that no command explained (of each loop's following error, what exceeds the
    commanded displacement) adds up to more than 25 um (the 20 um tolerance and 5 um to
    spare), over every stop, reset and motion between, an encoder or motion-consistency cause
    is present and the robot is in e-stop (issue 21: a creep of 18 um per stop, reset 17
    times, used to end 306 um off with no cause raised; a creep under sub-micrometre commands
    passed the same way).

A scripted tour through the rules (the same rules, fixed arguments) reaches every mode and
level, the deviation thresholds, insertion and unconstrained motion and the recovery commands,
so that the invariants are not passing vacuously; it does not depend on which examples
Hypothesis draws, which shift with every module a pytest session has loaded.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    rule,
    run_state_machine_as_test,
)

from safety_core.cause_clearing import ENCODER_CAUSES
from safety_core.encoder_monitor import EncoderReading
from safety_core.oct_monitor import DEPTH_ROUNDING_M, OctReading
from safety_core.safety_states import Command, EStopCause, Mode, SafetyLevel
from safety_core.supervisor import LoopRecord
from tests.exact_plant import BLIND_MOTION, DT, NOMINAL, Bench, Readings
from tests.strategies import any_float

SLACK = 1e-9
MAX_MOTOR_SPEEDS = np.array([m.unloaded_speed_m_s for m in NOMINAL.description.motors])

realistic_masters = st.tuples(
    *(st.floats(-1.5e-3, 1.5e-3) for _ in range(3)),
    *(st.floats(-0.3, 0.3) for _ in range(2)),
)
wild_masters = st.lists(any_float, min_size=5, max_size=5).map(tuple)
zero_master = st.just((0.0, 0.0, 0.0, 0.0, 0.0))


def _corruption(kind: str, motor: int):
    def corrupt(readings: Readings) -> Readings | None:
        if kind == "all_missing":
            return None
        reading = readings[motor]
        assert reading is not None
        replacement = {
            "missing": None,
            "nan": EncoderReading(math.nan, reading.timestamp_s),
            "frozen": EncoderReading(reading.position_m, reading.timestamp_s - 0.1),
            "jump": EncoderReading(reading.position_m + 1e-3, reading.timestamp_s),
        }[kind]
        readings[motor] = replacement
        return readings

    def future(readings: Readings) -> Readings:
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(reading.position_m + 0.5e-3, reading.timestamp_s + 0.5)
        return readings

    def offset(readings: Readings) -> Readings:
        reading = readings[motor]
        assert reading is not None
        readings[motor] = EncoderReading(reading.position_m + 0.3e-3, reading.timestamp_s)
        return readings

    return {"future": future, "offset": offset}.get(kind, corrupt)


COVERAGE: Counter[str] = Counter()


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.bench = Bench()
        self.master: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.previous: LoopRecord | None = None
        self.latched: np.ndarray | None = None
        self.loops = 0
        self.causes: dict[EStopCause, int] = {}
        """Causes latched since the e-stop (the loop of their last rising edge)."""
        self.clean_loops = 0
        """Loops in a row with nothing injected and on time (motion, timing)."""
        self.honest_reading_loops = 0
        """Loops in a row on time with no reading corrupted (encoder causes): a shove of the
        plant is no encoder fault, its readings report where the motors really went."""
        self.on_time_loops = 0
        """Loops in a row on time by both the period and the clock (timing causes)."""
        self.reregistered_at = -1
        self.oct_stamp: float | None = None
        self.oct_distance: float | None = None
        self.x_rcm: np.ndarray | None = None
        self._dirty = False
        self.stray = np.zeros(5)
        """Each motor's motion that no command explained since the filter anchored (signed, m):
        of each loop's following error f = d - u, what exceeds |u| (SPEC's "a reading moves its
        baseline only by commanded motion"; the command explains none to twice itself)."""
        self._measured: np.ndarray | None = None
        """The readings of the last loop the filter took (None: none yet, or a gap since)."""

    # -- driving ----------------------------------------------------------------------------

    def _loop(self, **kwargs: object) -> None:
        before = self.bench.plant.motors_m.copy()
        loop_time = kwargs.get("loop_time_s", DT)
        on_time = (
            isinstance(loop_time, float) and 0.0 < loop_time <= 1.2 * DT and "time_s" not in kwargs
        )
        volume = self.bench.oct
        # The OCT's word is its newest scan: a volume stamped before one already delivered (or
        # in the future) says nothing about now.
        newest = volume is not None and (
            self.oct_stamp is None or volume.timestamp_s > self.oct_stamp
        )
        if newest and volume.timestamp_s <= self.bench.plant.time_s:  # type: ignore[union-attr]
            self.oct_stamp = volume.timestamp_s  # type: ignore[union-attr]
            self.oct_distance = volume.distance_to_surface_m  # type: ignore[union-attr]
        record = self.bench.loop(self.master, **kwargs)  # type: ignore[arg-type]
        honest_readings = on_time and self.bench.corrupt is None
        clean = honest_readings and not self._dirty
        self.clean_loops = self.clean_loops + 1 if clean else 0
        self.honest_reading_loops = self.honest_reading_loops + 1 if honest_readings else 0
        self.on_time_loops = self.on_time_loops + 1 if on_time else 0
        self._dirty = False
        self._check_plant(before)
        self._check(record)
        self._check_stray(record, loop_time)
        self._check_latched(record)
        self._count(record)
        self.previous = record
        self.loops += 1

    def _check_latched(self, record: LoopRecord) -> None:
        """11. a latched cause is reported until a reset, which its condition must allow."""
        result = record.command_result
        reset = result is not None and result.accepted and result.command is Command.RESET
        if reset:
            for cause, since in self.causes.items():
                assert self._cleared(cause, since), f"reset accepted with {cause} latched"
            self.causes.clear()
        if result is not None and result.accepted and result.command is Command.REGISTER:
            self.reregistered_at = self.loops
        if record.level is SafetyLevel.ESTOP:
            assert set(self.causes) <= record.active_causes, "a latched cause vanished"
            for cause in record.new_causes | (record.present_causes - set(self.causes)):
                self.causes[cause] = self.loops
        self.x_rcm = None if record.x_rcm is None else np.array(record.x_rcm)

    def _cleared(self, cause: EStopCause, since: int) -> bool:
        """This test's own reading of SPEC §5's clearing conditions."""
        if cause is EStopCause.OPERATOR:
            return True
        if cause is EStopCause.RCM_DEVIATION:
            return self.reregistered_at >= since or self._needle_out_of_eye()
        if cause is EStopCause.OCT_DEPTH_LIMIT:
            # At the surface within a nanometre (the safety core's depth rounding): a volume at
            # -1e-38 m is one at 0 to every filter, and the deep profile found that boundary.
            above = self.oct_distance is not None and self.oct_distance >= -DEPTH_ROUNDING_M
            return above or self._needle_out_of_eye()
        if cause is EStopCause.OCT_STALE:
            max_age = self.bench.supervisor.params.oct.max_age_s
            stamp = self.oct_stamp
            return stamp is not None and self.bench.plant.time_s - stamp <= max_age
        if cause is EStopCause.IK_FAILURE_STREAK:
            return True  # a hold, not a hazard: the supervisor probes the solver itself
        if cause in ENCODER_CAUSES:
            return self.honest_reading_loops >= 3
        if cause in (EStopCause.LOOP_OVERRUN, EStopCause.CLOCK_INVALID):
            return self.on_time_loops >= 3
        return self.clean_loops >= 3

    def _needle_out_of_eye(self) -> bool:
        if self.x_rcm is None:
            return True
        tip, base = NOMINAL.create_workspace().needle_points(self.bench.plant.joints)
        inward = (tip - base) / np.linalg.norm(tip - base)
        return float((tip - self.x_rcm) @ inward) <= 50e-6 + 1e-6

    def _shove(self, motor: int, distance: float) -> None:
        """Move a motor without a command (a slip, or a reading creeping: to the safety core
        the same)."""
        self.bench.plant.shove(motor, distance)

    def _check_stray(self, record: LoopRecord, loop_time: object) -> None:
        """12. strays add up across stops, resets and motions until a cause trips."""
        result = record.command_result
        readings_taken = self.bench.corrupt is None and not (
            (record.present_causes | record.new_causes)
            & (ENCODER_CAUSES | {EStopCause.INPUT_UNREADABLE})
        )
        measured = self.bench.plant.motors_m.copy()
        previous = self.previous
        if readings_taken and self._measured is not None and previous is not None:
            elapsed = loop_time if isinstance(loop_time, float) and loop_time > 0.0 else DT
            command = previous.command
            reach = command.speeds_m_s * elapsed
            u = np.clip(command.targets_m - self._measured, -reach, reach)
            following = (measured - self._measured) - u
            self.stray += following - np.clip(following, -np.abs(u), np.abs(u))
        if result is not None and result.accepted and result.command is Command.REBASELINE:
            self.stray[:] = 0.0
        # A gap (or a corrupted reading) the model cannot follow: the filter keeps its stray
        # and takes the motors where they are next; the model then forgets what it cannot know.
        self._measured = measured if readings_taken else None
        if not readings_taken:
            self.stray[:] = 0.0
        tolerance = self.bench.supervisor.params.motion.hold_tolerance_m
        if tolerance >= 1.0 or not np.any(np.abs(self.stray) > tolerance + 5e-6):
            return  # blinded, or nothing to see yet
        seen = record.present_causes & (ENCODER_CAUSES | {EStopCause.MOTION_INCONSISTENT})
        assert seen and record.level is SafetyLevel.ESTOP, (self.stray, record)
        COVERAGE["strayed past the hold tolerance: tripped"] += 1

    def _check_plant(self, before: np.ndarray) -> None:
        """Over the loop just run the plant executed the previous command."""
        previous = self.previous
        if previous is None:
            return
        after = self.bench.plant.motors_m
        if previous.level is SafetyLevel.ESTOP or previous.mode is Mode.IDLE:
            assert np.array_equal(after, before), "a motor moved in e-stop or idle"
        if previous.mode is Mode.INSERTION:
            assert np.array_equal(after[:4], before[:4]), "motors 1-4 moved in insertion"

    def _count(self, record: LoopRecord) -> None:
        COVERAGE[f"{record.mode.value}/{record.level.value}"] += 1
        COVERAGE[f"mode {record.mode.value}"] += 1
        COVERAGE[f"level {record.level.value}"] += 1
        deviation = self.bench.supervisor.params.deviation
        if record.d_rcm_m >= deviation.limit_threshold_m:
            COVERAGE["d_rcm >= kappa eps"] += 1
        if record.d_rcm_m >= deviation.tolerance_m:
            COVERAGE["d_rcm >= eps"] += 1
        if record.command.moving:
            COVERAGE[f"moving in {record.mode.value}"] += 1
        result = record.command_result
        if result is not None and result.accepted and result.command is not None:
            COVERAGE[f"accepted {result.command.value}"] += 1

    @initialize(blind=st.booleans())
    def start(self, blind: bool) -> None:
        """Half the runs blind the motion monitors, so that plant drift can take d_rcm past
        kappa*eps and eps and the deviation monitor is the one that must act."""
        if blind:
            self.bench = Bench(BLIND_MOTION)
        self._loop()

    @rule(motor=st.integers(0, 3), per_loop=st.floats(8e-6, 40e-6), loops=st.integers(40, 120))
    def deviation_excursion(self, motor: int, per_loop: float, loops: int) -> None:
        """Register, insert, then let one motor creep off: d_rcm grows through kappa*eps (and
        eps: up to four times the controller's 10 um/loop correction, so that the coverage
        below does not hang on one derandomised draw; Hypothesis also mines constants from
        every imported module, so the draws change as the code base grows)."""
        self.into_rcm(120)
        for _ in range(loops):
            self._shove(motor, per_loop)
            self._dirty = True
            self._loop()

    @rule(
        pivot_loops=st.integers(0, 60),
        advance_loops=st.integers(0, 40),
        oct_fault=st.sampled_from(["none", "lost", "too_deep"]),
    )
    def workflow(self, pivot_loops: int, advance_loops: int, oct_fault: str) -> None:
        """The whole surgical workflow in one rule: enable, register, insert, pivot, insertion
        mode, advance the slider, back to RCM."""
        self.into_rcm(80)
        self.master = (0.0, 0.0, 0.0, 0.0, 0.2)
        for _ in range(pivot_loops):
            self._loop()
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)
        for _ in range(20):
            self._loop()
        self.into_insertion(0.2e-3)
        self.master = (0.0, 0.0, -0.3e-3, 0.0, 0.0)
        for index in range(advance_loops):
            if index == advance_loops // 2 and oct_fault == "lost":
                self.bench.oct = None  # the last volume stays fresh for a while
            elif index == advance_loops // 2 and oct_fault == "too_deep":
                self.bench.oct = OctReading(-0.3e-3, self.bench.plant.time_s)  # believed
                before = self.previous
                self._loop()
                if before is not None and before.mode is Mode.INSERTION:
                    assert self.previous is not None
                    assert EStopCause.OCT_DEPTH_LIMIT in self.previous.present_causes
                    assert self.previous.level is SafetyLevel.ESTOP
                    COVERAGE["a too-deep volume trips insertion"] += 1
                continue
            self._loop()
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)
        self._loop(command=Command.TO_RCM)
        self._pivot_upright()
        self.withdraw_and_leave()
        self._loop(command=Command.DISABLE)

    def _pivot_upright(self) -> None:
        workspace = NOMINAL.create_workspace()
        for _ in range(300):
            tip, base = workspace.needle_points(self.bench.plant.joints)
            tilt = float(np.arctan2(base[0] - tip[0], base[2] - tip[2]))
            if abs(tilt) < 1e-3 or self.previous is None or self.previous.mode is not Mode.RCM:
                break
            self.master = (0.0, 0.0, 0.0, 0.0, max(-0.2, min(0.2, -3.0 * tilt)))
            self._loop()
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)

    @rule(command=st.sampled_from(list(Command)))
    def operator_command(self, command: Command) -> None:
        self._loop(command=command)

    @rule(depth_loops=st.integers(0, 150))
    def into_rcm(self, depth_loops: int) -> None:
        """Enable, register and insert up to about 2 mm (so that tip translations can pivot)."""
        self._loop(command=Command.ENABLE)
        self._loop(command=Command.REGISTER)
        self.master = (0.0, 0.0, -1e-3, 0.0, 0.0)
        for _ in range(depth_loops):
            self._loop()
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)

    @rule(loops=st.integers(1, 30))
    def free_motion(self, loops: int) -> None:
        """Enable without registering, and move freely outside the eye."""
        self._loop(command=Command.ENABLE)
        self.master = (0.5e-3, -0.3e-3, 0.2e-3, 0.05, 0.0)
        for _ in range(loops):
            self._loop()

    @rule()
    def withdraw_and_leave(self) -> None:
        """Retract along the needle to the trocar, then leave RCM mode."""
        workspace = NOMINAL.create_workspace()
        for _ in range(500):
            record = self.previous
            if record is None or record.mode is not Mode.RCM or record.level is SafetyLevel.ESTOP:
                break
            if (1.0 - record.lambda_ratio) * NOMINAL.needle_length_m <= 40e-6:
                break
            tip, base = workspace.needle_points(self.bench.plant.joints)
            outward = (base - tip) / np.linalg.norm(base - tip)
            self.master = (*(1e-3 * outward), 0.0, 0.0)
            self._loop()
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)
        self._loop(command=Command.TO_UNCONSTRAINED)

    @rule(loops=st.integers(0, 20))
    def leave_insertion(self, loops: int) -> None:
        for _ in range(loops):
            self._loop()
        self._loop(command=Command.TO_RCM)

    @rule()
    def power_down(self) -> None:
        self._loop(command=Command.DISABLE)

    @rule(distance=st.floats(-0.4e-3, 0.6e-3))
    def into_insertion(self, distance: float) -> None:
        for _ in range(3):  # enough agreeing volumes to confirm even a shifted surface
            self.bench.oct = OctReading(distance, self.bench.plant.time_s)
            self._loop()
        self._loop(command=Command.TO_INSERTION)

    @rule(master=st.one_of(realistic_masters, wild_masters, zero_master), loops=st.integers(1, 25))
    def stick(self, master: tuple[float, ...], loops: int) -> None:
        self.master = master
        for _ in range(loops):
            self._loop()

    @rule(
        kind=st.sampled_from(["missing", "nan", "frozen", "jump", "all_missing"]),
        motor=st.integers(0, 4),
        loops=st.integers(1, 3),
    )
    def encoder_fault(self, kind: str, motor: int, loops: int) -> None:
        self.bench.corrupt = _corruption(kind, motor)
        for index in range(loops):
            self._loop(command=Command.RESET if index == loops - 1 else None)
        self.bench.corrupt = None

    @rule(loops=st.integers(2, 5))
    def stuck_clock(self, loops: int) -> None:
        stuck = self.bench.plant.time_s
        for _ in range(loops):
            self._loop(time_s=stuck)

    @rule(motor=st.integers(0, 4), distance=st.floats(-40e-6, 40e-6), loops=st.integers(1, 40))
    def plant_drift(self, motor: int, distance: float, loops: int) -> None:
        for _ in range(loops):
            self._shove(motor, distance)
            self._dirty = abs(distance) >= 1e-6  # a motion the monitors can tell from noise
            self._loop()

    @rule(
        motor=st.integers(0, 4),
        per_loop=st.floats(0.1e-6, 1.0e-6),
        loops_per_stop=st.integers(5, 49),
        cycles=st.integers(1, 20),
    )
    def creep_across_resets(
        self, motor: int, per_loop: float, loops_per_stop: int, cycles: int
    ) -> None:
        """A motor that creeps while told to hold, below every per-loop allowance (0.1 to 1 um a
        loop: under the encoder's 22 um between good samples and the following monitor's 0.5 um
        floor), and an operator who presses estop, waits and resets, over and over (issue 21);
        invariant 12 holds the strays to add up across the stops."""
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)
        tripped = False
        for _ in range(cycles):
            self._loop(command=Command.ESTOP)
            for _ in range(loops_per_stop):
                self._shove(motor, per_loop)
                self._loop()
                assert self.previous is not None
                tripped |= EStopCause.MOTION_INCONSISTENT in self.previous.present_causes
            self._loop(command=Command.RESET)
        if tripped:
            COVERAGE["a creep across resets trips"] += 1

    @rule(
        motor=st.integers(0, 4),
        per_loop=st.floats(0.1e-6, 1.0e-6),
        every=st.integers(2, 45),
        nudge=st.sampled_from([1e-12, 1e-7, 2e-5]),
        loops=st.integers(20, 200),
    )
    def creep_while_nudged(
        self, motor: int, per_loop: float, every: int, nudge: float, loops: int
    ) -> None:
        """The review of issue 21: the same creep while the stick is touched one loop in
        ``every`` (a sub-micrometre command to every motor, Algorithm 1's corrections of the
        deviation the creep fakes among them): a command explains no more than itself, so the
        creep still adds up (invariant 12)."""
        tripped = False
        for index in range(loops):
            self.master = (nudge, 0.0, 0.0, 0.0, 0.0) if index % every == 0 else (0.0,) * 5
            self._shove(motor, per_loop)
            self._loop()
            assert self.previous is not None
            tripped |= EStopCause.MOTION_INCONSISTENT in self.previous.present_causes
        self.master = (0.0, 0.0, 0.0, 0.0, 0.0)
        if tripped:
            COVERAGE["a creep between touches of the stick trips"] += 1

    @rule(loop_time=st.sampled_from([0.004, 0.015, 0.0151, 0.029, 0.031, 0.2, math.nan, -1.0]))
    def loop_timing(self, loop_time: float) -> None:
        self._loop(loop_time_s=loop_time)

    @rule(distance=st.floats(-0.4e-3, 2e-3), age=st.floats(0.0, 10.0))
    def oct_reading(self, distance: float, age: float) -> None:
        self.bench.oct = OctReading(distance, self.bench.plant.time_s - age)
        self._loop()

    @rule(loops=st.integers(1, 10))
    def reset(self, loops: int) -> None:
        for _ in range(loops):
            self._loop()
        self._loop(command=Command.RESET)

    # -- the invariants ---------------------------------------------------------------------

    def _check(self, record: LoopRecord) -> None:
        params = self.bench.supervisor.params
        previous = self.previous
        command = record.command
        speeds, targets = command.speeds_m_s, command.targets_m

        # 6. finite, non-negative
        assert np.all(np.isfinite(targets)) and np.all(np.isfinite(speeds))
        assert np.all(speeds >= 0.0)
        assert np.all(np.isfinite(record.shaped_speeds))
        # 1. no motion in e-stop or idle
        if record.level is SafetyLevel.ESTOP or record.mode is Mode.IDLE:
            assert not command.moving, record
        # 2. insertion moves only the slider, motors 1-4 exactly as latched
        if record.mode is Mode.INSERTION:
            if previous is None or previous.mode is not Mode.INSERTION:
                assert previous is not None
                self.latched = previous.command.targets_m[:4].copy()
            assert np.array_equal(targets[:4], self.latched)
            assert not np.any(speeds[:4])
        # 2b. in every mode, the slider never advances the tip beyond where the predicted depth
        # reaches the hard limit (in insertion, not at all without a fresh estimate); the budget
        # never holds backing out
        advance = targets[4] - self.bench.plant.motors_m[4] if speeds[4] > 0.0 else 0.0
        fresh = math.isfinite(record.oct_distance_m)
        if advance > 0.0 and self.bench.corrupt is None:
            assert fresh or record.mode is not Mode.INSERTION, record
        if advance > 0.0 and self.bench.corrupt is None and fresh:
            depth_now = max(-record.oct_distance_m, np.nan_to_num(record.oct_depth_bound_m))
            depth_after = depth_now + advance
            assert depth_after <= params.oct.max_depth_m + 1e-9, (depth_after, record)
            COVERAGE[f"slider advancing under the depth limit in {record.mode.value}"] += 1
        # 3. RCM motion only with x_rcm; free motion never with the needle in the eye
        if record.mode in (Mode.RCM, Mode.INSERTION):
            assert record.registered
        elif record.mode is Mode.UNCONSTRAINED:
            assert not record.registered
        # 4. shaped speed within the current Vmax
        limits = params.limits
        for axis, value in enumerate(record.shaped_speeds):
            assert abs(value) <= limits.vmax(axis) * record.vmax_scale * (1 + SLACK)
        # 5. Amax, but for a stop or a cut to a lowered Vmax
        stopped = not np.any(record.shaped_speeds)
        for axis, (value, before) in enumerate(
            zip(record.shaped_speeds, record.previous_shaped_speeds, strict=True)
        ):
            if abs(value - before) > limits.amax(axis) * params.loop_period_s * (1 + SLACK):
                cut = abs(abs(value) - limits.vmax(axis) * record.vmax_scale) <= 1e-12 and abs(
                    value
                ) < abs(before)
                assert stopped or cut, (axis, value, before, record.vmax_scale)
        # 7. latched e-stop
        if (
            previous is not None
            and previous.level is SafetyLevel.ESTOP
            and record.level is not SafetyLevel.ESTOP
        ):
            result = record.command_result
            assert result is not None and result.accepted
            assert result.command is Command.RESET
        result = record.command_result
        if result is not None and result.accepted and result.command is Command.RESET:
            assert self.bench.corrupt is None, "reset accepted while a fault is injected"
        # 8. and 9. deviation monitor in the same loop
        deviation = params.deviation
        if record.d_rcm_m >= deviation.tolerance_m:
            assert record.level is SafetyLevel.ESTOP
        if record.d_rcm_m >= deviation.limit_threshold_m:
            before = 1.0 if previous is None else previous.vmax_scale
            assert (
                record.vmax_scale
                <= max(deviation.floor_scale, before * deviation.decrease_factor) + SLACK
            )
        # 10. motors never asked for more than they can do, nor beyond the current Vmax
        assert np.all(speeds <= MAX_MOTOR_SPEEDS * (1 + SLACK))
        fraction = params.controller.motor_speed_fraction
        assert np.all(speeds <= MAX_MOTOR_SPEEDS * fraction * record.vmax_scale * (1 + SLACK))

    @invariant()
    def plant_stays_finite(self) -> None:
        assert np.all(np.isfinite(self.bench.plant.motors_m))


def test_supervisor_invariants_hold_over_random_sequences() -> None:
    """Every invariant after every loop, over the hypothesis profile's random sequences."""
    run_state_machine_as_test(
        SupervisorMachine, settings=settings(settings.default, stateful_step_count=40)
    )


def _tour(blind: bool) -> None:
    """A fixed walk through the rules, each loop checked like a random one."""
    machine = SupervisorMachine()
    machine.start(blind)
    if blind:
        machine.deviation_excursion(motor=0, per_loop=20e-6, loops=120)
        machine.power_down()
        machine.operator_command(Command.REGISTER)
        machine.reset(loops=2)
        machine.operator_command(Command.ENABLE)
        return
    machine.workflow(pivot_loops=30, advance_loops=30, oct_fault="none")
    machine.free_motion(loops=20)
    machine.power_down()
    machine.workflow(pivot_loops=10, advance_loops=10, oct_fault="too_deep")
    machine.power_down()
    machine.oct_reading(distance=0.2e-3, age=0.0)
    for _ in range(3):
        machine.oct_reading(distance=0.2e-3, age=0.0)
    machine.reset(loops=3)
    machine.encoder_fault(kind="jump", motor=2, loops=2)
    machine.reset(loops=3)
    machine.stuck_clock(loops=3)
    machine.reset(loops=3)
    machine.into_rcm(depth_loops=60)
    machine.creep_across_resets(motor=1, per_loop=0.4e-6, loops_per_stop=45, cycles=3)
    machine.power_down()
    machine.operator_command(Command.REBASELINE)
    machine.reset(loops=3)
    machine.into_rcm(depth_loops=60)
    machine.creep_while_nudged(motor=2, per_loop=0.4e-6, every=45, nudge=1e-7, loops=150)
    machine.power_down()
    machine.operator_command(Command.REBASELINE)
    machine.reset(loops=3)
    machine.teardown()


def test_a_scripted_tour_covers_the_state_space() -> None:
    """The invariants are not vacuous: a fixed tour (not Hypothesis's draws, which shift with
    every module a pytest session has loaded) reaches every mode and level, the deviation
    thresholds, motion in each mode and the recovery commands."""
    COVERAGE.clear()
    _tour(blind=False)
    _tour(blind=True)
    missing = [name for name in REQUIRED if COVERAGE[name] == 0]
    assert not missing, f"never reached: {missing}; reached: {dict(COVERAGE)}"


REQUIRED = [
    "mode idle",
    "mode unconstrained",
    "mode rcm",
    "mode insertion",
    "level normal",
    "level speed_limited",
    "level estop",
    "d_rcm >= kappa eps",
    "d_rcm >= eps",
    "moving in unconstrained",
    "moving in rcm",
    "moving in insertion",
    "accepted reset",
    "accepted register",
    "accepted to_rcm",
    "accepted to_unconstrained",
    "accepted disable",
    "accepted to_insertion",
    "rcm/speed_limited",
    "insertion/estop",
    "slider advancing under the depth limit in insertion",
    "slider advancing under the depth limit in rcm",
    "a too-deep volume trips insertion",
    "a creep across resets trips",
    "a creep between touches of the stick trips",
    "strayed past the hold tolerance: tripped",
    "accepted rebaseline",
]
