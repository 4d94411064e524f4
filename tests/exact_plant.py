"""A test double of the plant: motors do exactly what they are told, encoders report it.

``Bench`` steps the supervisor and the plant together: each loop, the plant first runs the
previous command for the loop's period, then its encoders are read (stamped with its clock) and
the supervisor decides the next command.

Each loop every motor moves towards its target by at most its speed x the loop time (so the
supervisor's synchronised speeds bring all of them to their targets at the loop's end), and the
encoders report the positions, stamped with the loop's time. Faults are injected by the tests:
a motor can be shoved (slip), stalled, slowed (lost steps) or driven at a speed whatever it is
told (runaway), an encoder can be overridden, and the plant's period can differ from the loop
time the host reports.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safety_core.encoder_monitor import EncoderReading
from safety_core.following_error import FollowingErrorParams
from safety_core.kinematics import RobotModel
from safety_core.motion_consistency import MotionConsistencyParams
from safety_core.oct_monitor import OctReading
from safety_core.safety_states import Command, Mode
from safety_core.supervisor import (
    LoopInput,
    LoopRecord,
    MotorCommand,
    SafetySupervisor,
    SupervisorParams,
)

DT = 0.015
NOMINAL = RobotModel.nominal()
Readings = list[EncoderReading | None]
BLIND_MOTION = SupervisorParams(
    motion=MotionConsistencyParams(innovation_limit_m=1.0, hold_tolerance_m=1.0),
    following=FollowingErrorParams(budget_fraction=100.0, streak_loops=10_000),
)
"""Motion monitors blinded, so that a test's shoves reach the deviation monitor."""


class ExactPlant:
    def __init__(self, model: RobotModel, q: np.ndarray | None = None) -> None:
        self.model = model
        self.motors_m = model.transmission.motors_from_joints(model.home_q if q is None else q)
        self.time_s = 0.0
        self.step_fraction = np.ones(5)
        """Of its commanded motion each motor delivers this much (0: stalled)."""
        self.runaway_m_s = np.full(5, np.nan)
        """A motor moving at this velocity whatever it is told (NaN: none)."""

    def readings(self) -> list[EncoderReading | None]:
        return [EncoderReading(float(p), self.time_s) for p in self.motors_m]

    def apply(self, command: MotorCommand, dt_s: float) -> None:
        reach = command.speeds_m_s * dt_s
        step = np.clip(command.targets_m - self.motors_m, -reach, reach)
        # Arrive exactly where the arithmetic says (no rounding drift past the target).
        arrived = (reach > 0.0) & (np.abs(command.targets_m - self.motors_m) <= reach * (1 + 1e-12))
        moved = np.where(arrived, command.targets_m, self.motors_m + step)
        if not np.all(self.step_fraction == 1.0):
            moved = self.motors_m + self.step_fraction * (moved - self.motors_m)
        running = np.isfinite(self.runaway_m_s)
        self.motors_m = np.where(running, self.motors_m + self.runaway_m_s * dt_s, moved)
        self.time_s += dt_s

    def shove(self, motor: int, distance_m: float) -> None:
        self.motors_m[motor] += distance_m

    @property
    def joints(self) -> np.ndarray:
        return self.model.transmission.joints_from_motors(self.motors_m)


class Bench:
    """Supervisor and exact plant stepped together, with hooks to corrupt what is measured."""

    def __init__(self, params: SupervisorParams | None = None) -> None:
        self.supervisor = SafetySupervisor(NOMINAL, params)
        self.plant = ExactPlant(NOMINAL)
        self.corrupt: Callable[[Readings], Readings | None] | None = None
        self.oct: OctReading | None = None
        self.records: list[LoopRecord] = []

    def loop(
        self,
        master=(0.0, 0.0, 0.0, 0.0, 0.0),
        command=None,
        loop_time_s=DT,
        time_s: float | None = None,
        period_s: float | None = None,
    ) -> LoopRecord:
        """One loop; the plant first runs the previous command for ``period_s`` (default: the
        reported ``loop_time_s`` when it is a sensible number, else 15 ms)."""
        if self.records:
            period = period_s
            if period is None:
                sensible = isinstance(loop_time_s, float) and 0.0 < loop_time_s < 1.0
                period = loop_time_s if sensible else DT
            self.plant.apply(self.records[-1].command, period)
        readings: Readings | None = self.plant.readings()
        if self.corrupt is not None:
            readings = self.corrupt(readings)
        record = self.supervisor.step(
            LoopInput(
                time_s=self.plant.time_s if time_s is None else time_s,
                encoders=readings,
                master=master,
                loop_time_s=loop_time_s,
                oct=self.oct,
                command=command,
            )
        )
        self.records.append(record)
        return record

    def run(self, loops: int, master=(0.0, 0.0, 0.0, 0.0, 0.0)) -> LoopRecord:
        record = self.records[-1] if self.records else None
        for _ in range(loops):
            record = self.loop(master)
        assert record is not None
        return record

    def scan(self, distance_m: float, volumes: int = 2) -> LoopRecord:
        """OCT volumes agreeing on ``distance_m``, one a loop (the insertion guard needs two)."""
        for _ in range(volumes):
            self.oct = OctReading(distance_m, self.plant.time_s)
            record = self.loop()
        return record

    def into_rcm(self, insert_m: float = 0.0) -> LoopRecord:
        assert self.loop(command=Command.ENABLE).mode is Mode.UNCONSTRAINED
        assert self.loop(command=Command.REGISTER).mode is Mode.RCM
        if insert_m:
            self.run(int(insert_m / (1e-3 * DT)) + 20, (0.0, 0.0, -1e-3, 0.0, 0.0))
        return self.run(1)
