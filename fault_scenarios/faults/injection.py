"""Applying a run's sampled faults to the closed loop, loop by loop, and recording when.

:class:`FaultInjector` sits between the plant and the safety core. Each loop the closed loop
tells it the time, the operator's start and the mode and level the supervisor left, and asks it
to transform what crosses each channel: the encoder readings and the master input on their way
to the safety core, the motor command and the loop period on their way to the plant, and the
plant's own behaviour (:class:`PlantOverrides`). Onsets resolve at run time: a ``time_s``
trigger counts from the operator's start, ``progress`` is a fraction of the operator's profile,
``mode`` waits for the supervisor to enter that mode. Random parts of a fault (directions,
dropouts) draw from the fault's own generator, seeded by its sampled entropy, so a run replays
bit-identically.

An e-stop cuts the motors' power: a runaway driver stops with it (a slipping motor does not).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fault_scenarios.faults.plant_overrides import PlantOverrides
from fault_scenarios.faults.taxonomy import AppliedFault, SampledFault
from plant_models.oct_imaging import VolumeFault
from safety_core.encoder_monitor import EncoderFrame, EncoderReading

HISTORY = 256
"""Loops of encoder samples kept for slow and delayed encoders (3.8 s at 15 ms)."""


@dataclass(slots=True)
class _Active:
    fault: SampledFault
    rng: np.random.Generator
    start_s: float | None = None
    end_s: float | None = None
    held_reading: EncoderReading | None = None
    held_master: tuple[float, ...] | None = None
    loops: int = 0
    seen: bool = False
    """Whether any loop was affected (a 5 ms fault between two loops is not)."""
    effective_start_s: float | None = None
    """For a fault that acts on motion: the first loop after onset commanding its motor to move
    visibly; for one that acts when drawn, its first draw; for a timing fault, the first loop
    it lengthened or shortened."""

    def on(self, now: float) -> bool:
        return self.start_s is not None and self.start_s <= now < self.end_s  # type: ignore[operator]


class FaultInjector:
    """The faults of one run, applied to its closed loop."""

    def __init__(self, faults: Sequence[SampledFault], profile_duration_s: float) -> None:
        self._faults = [
            _Active(f, np.random.default_rng(np.random.SeedSequence(f.entropy))) for f in faults
        ]
        self._profile_duration_s = profile_duration_s
        self._history: deque[EncoderFrame] = deque(maxlen=HISTORY)
        self._estop = False

    @property
    def faults(self) -> tuple[SampledFault, ...]:
        return tuple(a.fault for a in self._faults)

    # -- timing ---------------------------------------------------------------------------------

    def update(
        self, now: float, operator_start_s: float | None, mode: str, estop: bool
    ) -> list[SampledFault]:
        """Resolve onsets at loop time ``now`` given the mode the supervisor is in; returns the
        faults that start now (for their one-off effects, such as an eye jerk)."""
        self._estop = estop
        started = []
        for active in self._faults:
            if active.start_s is not None:
                continue
            trigger = active.fault.trigger
            onset: float | None = None
            if trigger.kind == "mode":
                if mode == trigger.value:
                    onset = now + trigger.delay_s
            elif operator_start_s is not None:
                offset = (
                    float(trigger.value)
                    if trigger.kind == "time_s"
                    else float(trigger.value) * self._profile_duration_s
                )
                candidate = operator_start_s + offset + trigger.delay_s
                if now >= candidate:
                    onset = candidate
            if onset is not None:
                active.start_s = onset
                active.end_s = onset + active.fault.duration_s
                started.append(active.fault)
        return started

    def start_now(self, fault: SampledFault, now: float) -> None:
        """Start ``fault`` at ``now`` for good, whatever its trigger and duration (a
        registration offset: present from the start)."""
        active = next(a for a in self._faults if a.fault is fault)
        active.start_s, active.end_s, active.seen = now, math.inf, True

    def mark_permanent(self, fault: SampledFault) -> None:
        """A one-off fault that has taken effect and stays (an eye jerk: the eye stays put)."""
        active = next(a for a in self._faults if a.fault is fault)
        active.end_s, active.seen = math.inf, True

    def _on(self, channel: str, now: float) -> list[_Active]:
        active = [a for a in self._faults if a.fault.channel == channel and a.on(now)]
        for a in active:
            a.seen = True
        return active

    def set_estop(self, estop: bool) -> None:
        """The level the supervisor just left: an e-stop cuts the motors' power this loop."""
        self._estop = estop

    def awaits_motion(self, now: float) -> bool:
        """Whether a fault that acts on motion is on at ``now`` and has not yet had its motor
        commanded visibly (the closed loop then works out what this loop's command asks)."""
        return any(
            a.fault.fault_type.acts_on_motion and a.effective_start_s is None and a.on(now)
            for a in self._faults
        )

    def note_command(self, now: float, visible: np.ndarray) -> None:
        """Which motors the command of the loop at ``now`` asks to move visibly (per motor,
        :func:`fault_scenarios.faults.visibility.visibly_commanded` of its commanded
        displacement): a fault that acts on motion takes effect in the first loop after its
        onset that commands its motor to move by more than the following-error monitor can
        tell from a healthy hold. Sub-micrometre corrections of an undriven motor are not that:
        a stall of it gives the monitors nothing to see."""
        for active in self._faults:
            fault = active.fault
            if (
                fault.fault_type.acts_on_motion
                and active.effective_start_s is None
                and active.on(now)
                and bool(visible[fault.motor])
            ):
                active.effective_start_s = now

    # -- what crosses each channel ------------------------------------------------------------

    def readings(
        self, frame: EncoderFrame, now: float
    ) -> EncoderFrame | list[EncoderReading | None]:
        """The encoder readings the safety core receives: the plant's ``frame`` itself while
        no encoder fault acts, else one reading per channel with the faults applied."""
        self._history.append(frame)
        faults = self._on("encoder", now)
        if not faults:
            return frame
        readings = frame.readings()
        out: list[EncoderReading | None] = list(readings)
        for active in faults:
            fault, motor = active.fault, active.fault.motor
            true = readings[motor]
            kind, values = fault.type, fault.values
            if active.held_reading is None:
                active.held_reading = true
            onset = active.held_reading
            if kind == "off":
                out[motor] = None
            elif kind == "stuck":
                out[motor] = EncoderReading(onset.position_m, true.timestamp_s)
            elif kind == "garbage":
                noise = float(active.rng.normal(0.0, values["noise_m"]))
                out[motor] = EncoderReading(true.position_m + noise, true.timestamp_s)
            elif kind == "bias":
                out[motor] = EncoderReading(true.position_m + values["offset_m"], true.timestamp_s)
            elif kind == "scale":
                moved = true.position_m - onset.position_m
                position = onset.position_m + moved * (1.0 + values["scale"])
                out[motor] = EncoderReading(position, true.timestamp_s)
            elif kind == "drift":
                drift = values["rate_m_s"] * (now - active.start_s)  # type: ignore[operator]
                out[motor] = EncoderReading(true.position_m + drift, true.timestamp_s)
            elif kind == "slow":
                if active.loops % max(1, round(values["divisor"])) == 0:
                    active.held_reading = true
                out[motor] = active.held_reading
            elif kind == "delayed":
                out[motor] = self._delayed(motor, true, values["delay_s"])
            elif kind == "intermittent" and active.rng.random() < values["dropout_probability"]:
                out[motor] = None
                if active.effective_start_s is None:
                    active.effective_start_s = now
            active.loops += 1
        return out

    def _delayed(self, motor: int, true: EncoderReading, delay_s: float) -> EncoderReading:
        wanted = true.timestamp_s - delay_s
        chosen = self._history[0]
        for past in reversed(self._history):
            if past.timestamps_s[motor] <= wanted:
                chosen = past
                break
        return EncoderReading(float(chosen.positions_m[motor]), float(chosen.timestamps_s[motor]))

    def master(self, master: Sequence[float], now: float) -> tuple[float, ...]:
        """The joystick input the safety core receives."""
        out = tuple(float(v) for v in master)
        for active in self._on("master", now):
            fault = active.fault
            if fault.type == "spike":
                if active.loops == 0:
                    axis = min(4, max(0, round(fault.values["axis"])))
                    spiked = list(out)
                    spiked[axis] += fault.values["magnitude"]
                    out = tuple(spiked)
            elif fault.type == "stuck":
                if active.held_master is None:
                    active.held_master = out
                out = active.held_master
            elif fault.type == "garbage":
                noise = active.rng.normal(0.0, fault.values["noise"], len(out))
                out = tuple(float(v + n) for v, n in zip(out, noise, strict=True))
            active.loops += 1
        return out

    def period(self, period_s: float, now: float) -> float:
        """The host loop's actual period (what the watchdog will measure next loop)."""
        for active in self._on("timing", now):
            if active.effective_start_s is None:
                # A loop overruns as a whole: the fault begins with the first loop it
                # lengthens, not at its trigger between two loop starts (which would add up
                # to a loop of waiting to its e-stop latency, a sawtooth in the onset).
                active.effective_start_s = now
            if active.fault.type == "overrun":
                period_s *= active.fault.values["factor"]
            elif active.fault.type == "jitter":
                jitter = float(active.rng.normal(0.0, active.fault.values["jitter_s"]))
                period_s = max(1e-3, period_s + jitter)
        return period_s

    def command_lost(self, now: float) -> bool:
        """Whether this loop's command never reaches the servo."""
        return any(
            a.fault.type == "intermittent" and a.rng.random() < a.fault.values["loss_probability"]
            for a in self._on("link", now)
        )

    def plant(self, now: float) -> PlantOverrides | None:
        """What the active faults do to the plant over the loop starting at ``now``."""
        active = [
            a
            for a in self._faults
            if a.on(now) and a.fault.channel in ("motor", "trocar", "eye", "link", "tissue")
        ]
        if not active:
            return None
        for a in active:
            a.seen = True
        speed = np.ones(5)
        forced = np.full(5, np.nan)
        drag = stiffness = amplitude = tissue = 1.0
        late = 0.0
        for a in active:
            fault, values = a.fault, a.fault.values
            if fault.channel == "motor":
                if fault.type == "stall":
                    speed[fault.motor] = 0.0
                elif fault.type == "step_loss":
                    speed[fault.motor] *= 1.0 - values["loss"]
                elif fault.type == "slip_burst":
                    forced[fault.motor] = -values["speed_m_s"]
                elif fault.type == "runaway" and not self._estop:
                    forced[fault.motor] = values["speed_m_s"]
            elif fault.key == "trocar.drag":
                drag *= values["factor"]
            elif fault.key == "trocar.stiffness":
                stiffness *= values["factor"]
            elif fault.key == "eye.amplitude":
                amplitude *= values["factor"]
            elif fault.key == "link.delayed":
                late = max(late, values["delay_s"])
            elif fault.key == "tissue.stiffness":
                tissue *= values["factor"]
        return PlantOverrides(
            speed_factor=speed,
            forced_velocity_m_s=forced,
            trocar_drag_factor=drag,
            trocar_stiffness_factor=stiffness,
            eye_amplitude_factor=amplitude,
            late_by_s=late,
            tissue_stiffness_factor=tissue,
        )

    def oct_delivering(self, now: float) -> bool:
        """False while the OCT is off: nothing scanned or in processing arrives."""
        return not any(a.fault.type == "off" for a in self._on("oct", now))

    def oct_volume(self, now: float) -> VolumeFault:
        """What the active OCT faults do to the volume that starts scanning at ``now``."""
        lost, outlier, latency = False, 0.0, 0.0
        for active in self._on("oct", now):
            fault, values = active.fault, active.fault.values
            if fault.type == "off":
                lost = True
            elif fault.type == "intermittent":
                lost |= bool(active.rng.random() < values["dropout_probability"])
            elif fault.type == "garbage":
                # Each outlier its own size (a quarter of outlier_m up to all of it) and sign:
                # failed segmentations do not repeat each other.
                draw = active.rng.random(3)
                if draw[0] < values["outlier_probability"]:
                    size = values["outlier_m"] * (0.25 + 0.75 * draw[2])
                    outlier += size * (1.0 if draw[1] < 0.5 else -1.0)
            elif fault.type == "delayed":
                latency += values["delay_s"]
        return VolumeFault(lost=lost, outlier_m=outlier, extra_latency_s=latency)

    def random_direction(
        self, fault: SampledFault, perpendicular_to: np.ndarray | None = None
    ) -> np.ndarray:
        """A unit vector from the fault's generator (perpendicular to a given axis if any)."""
        active = next(a for a in self._faults if a.fault is fault)
        vector = active.rng.standard_normal(3)
        if perpendicular_to is not None:
            axis = perpendicular_to / np.linalg.norm(perpendicular_to)
            vector = vector - (vector @ axis) * axis
        return vector / np.linalg.norm(vector)

    # -- the record -----------------------------------------------------------------------------

    def applied(self, end_s: float) -> tuple[AppliedFault, ...]:
        """Every fault with the interval it was actually active (None if it never started)."""
        records = []
        for active in self._faults:
            fault = active.fault
            start = active.start_s
            end = None if start is None else min(active.end_s, end_s)  # type: ignore[type-var]
            if start is not None and start > end_s:
                start = end = None
            bound = fault.fault_type.bound_for(fault.values, fault.duration_s)
            records.append(
                AppliedFault(
                    label=fault.label,
                    key=fault.key,
                    values=dict(fault.values),
                    start_s=start,
                    end_s=end if end is None or math.isfinite(end) else end_s,
                    detectable=bound is not None,
                    detection_bound_s=bound,
                    seen=active.seen
                    and (
                        not (fault.fault_type.acts_on_motion or fault.fault_type.acts_when_drawn)
                        or active.effective_start_s is not None
                    ),
                    effective_start_s=active.effective_start_s,
                )
            )
        return tuple(records)
