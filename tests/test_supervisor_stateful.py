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
10. no commanded motor speed above the motor's unloaded speed.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from safety_core.encoder_monitor import EncoderReading
from safety_core.oct_monitor import OctReading
from safety_core.safety_states import Command, Mode, SafetyLevel
from safety_core.supervisor import LoopRecord
from tests.exact_plant import NOMINAL, Bench, Readings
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

    return corrupt


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.bench = Bench()
        self.master: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.previous: LoopRecord | None = None
        self.latched: np.ndarray | None = None
        self.loops = 0

    # -- driving ----------------------------------------------------------------------------

    def _loop(self, **kwargs: object) -> None:
        record = self.bench.loop(self.master, **kwargs)  # type: ignore[arg-type]
        self._check(record)
        self.previous = record
        self.loops += 1

    @initialize()
    def start(self) -> None:
        self._loop()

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

    @rule(distance=st.floats(0.0, 0.5e-3))
    def into_insertion(self, distance: float) -> None:
        self.bench.oct = OctReading(distance, self.bench.plant.time_s)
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
        for _ in range(loops):
            self._loop()
        self.bench.corrupt = None

    @rule(motor=st.integers(0, 4), distance=st.floats(-40e-6, 40e-6), loops=st.integers(1, 40))
    def plant_drift(self, motor: int, distance: float, loops: int) -> None:
        for _ in range(loops):
            self.bench.plant.shove(motor, distance)
            self._loop()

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
        # 3. RCM motion only with x_rcm
        if record.mode in (Mode.RCM, Mode.INSERTION):
            assert record.registered
        else:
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
        # 10. motors never asked for more than they can do
        assert np.all(speeds <= MAX_MOTOR_SPEEDS * (1 + SLACK))

    @invariant()
    def plant_stays_finite(self) -> None:
        assert np.all(np.isfinite(self.bench.plant.motors_m))


# Example counts come from the hypothesis profile (tests/conftest.py); each example runs up to
# 30 rules of up to 25 loops.
TestSupervisorInvariants = SupervisorMachine.TestCase
TestSupervisorInvariants.settings = settings(stateful_step_count=30)
