"""The fault taxonomy: fault types on channels, their parameters, triggers and durations.

After PX4's failure injection, the generic types are ``off``, ``stuck``, ``garbage`` (noise),
``wrong`` (bias, scale, drift), ``slow`` (a lower update rate), ``delayed`` (latency) and
``intermittent`` (dropouts); channels add their own (a motor stalls, slips, loses steps or runs
away; the master input spikes; the loop overruns; the trocar drags; the eye jerks). Each
(channel, type) pair in :data:`FAULT_TYPES` documents its parameters with defaults and ranges,
whether the safety core is meant to detect it, and the detection time it is held to: the
requirement "every detectable fault reaches e-stop within its stated time" reads that bound.
A fault the monitors are *not* meant to see (an encoder that is wrong but plausible) is marked
undetectable; the bench judges what it does to the true deviation instead.

A :class:`FaultSpec` is a fault as a scenario file writes it: its parameters may be
distributions (:mod:`fault_scenarios.faults.distributions`). :meth:`FaultSpec.sample` draws
one run's :class:`SampledFault` from the run's generator; the closed loop applies it
(:mod:`fault_scenarios.faults.injection`) and records when it actually was active.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fault_scenarios.faults.distributions import (
    Choice,
    Distribution,
    Fixed,
    Normal,
    Uniform,
    parse_distribution,
)
from fault_scenarios.faults.visibility import visible_motion_threshold_m
from safety_core.following_error import FollowingErrorParams
from safety_core.oct_monitor import OctMonitorParams
from safety_core.validation import ConfigError

MOTOR_CHANNELS = ("encoder", "motor")
"""Channels with one instance per motor, chosen by the ``motor`` parameter (0-4)."""
TRIGGER_KINDS = ("time_s", "mode", "progress")
TRIGGER_MODES = ("unconstrained", "rcm", "insertion")
MAX_TIME_S = 1.0e4
"""Trigger times, delays and durations beyond this (about three hours) are refused."""
MAX_PROGRESS = 0.999
PERMANENT = {"registration.offset": ("trigger", "duration_s"), "eye.jerk": ("duration_s",)}
"""Faults that, once present, stay: the registration is off from the start; a jerked eye stays
where it jumped to."""
WRONG = {"bias": "wrong", "scale": "wrong", "drift": "wrong"}


@dataclass(frozen=True, slots=True)
class ParameterDoc:
    default: float
    low: float
    high: float
    doc: str


@dataclass(frozen=True, slots=True)
class FaultType:
    """One (channel, type) pair of the taxonomy."""

    channel: str
    type: str
    doc: str
    parameters: Mapping[str, ParameterDoc] = field(default_factory=dict)
    detection_bound_s: float | None = None
    """The e-stop time the safety core is held to after onset; None: not meant to be detected."""
    bound_rule: Callable[[Mapping[str, Any], float], float | None] | None = None
    """When the bound depends on the fault's size: the bound for its values and duration, None
    where a fault that small is not meant to be detected (a 1 um noise is no fault)."""
    bound_doc: str = ""
    acts_on_motion: bool = False
    """The fault shows only while its motor is commanded to move (a stalled motor that is
    told to hold is holding): it becomes visible in the first loop after onset that commands
    its motor to move by more than the following-error monitor can tell from a hold, and its
    detection time counts only the loops that do
    (:mod:`fault_scenarios.faults.visibility`); a run in which none came tested nothing."""
    acts_when_drawn: bool = False
    """The fault does something only in the loops its random draw picks (a dropout): its
    detection time counts from the first such loop, and a run in which none came tested
    nothing. (Counted from onset, the bound would be a quantile of the first draw's time,
    which some runs of any large campaign exceed by chance.)"""

    def bound_for(self, values: Mapping[str, Any], duration_s: float) -> float | None:
        """The e-stop time a fault with ``values`` is held to (None: not meant to be seen)."""
        if self.bound_rule is not None:
            return self.bound_rule(values, duration_s)
        return self.detection_bound_s

    @property
    def key(self) -> str:
        return f"{self.channel}.{self.type}"

    @property
    def unseen_reason(self) -> str:
        """Why a fault of this type that never became visible tested nothing."""
        if self.acts_on_motion:
            return (
                "its motor was never commanded to move more than the following-error monitor "
                "can tell from a hold"
            )
        if self.acts_when_drawn:
            return "no dropout was drawn"
        return "it reached no control loop (check its trigger and duration)"

    @property
    def family(self) -> str:
        """The PX4 failure type this is a case of (bias, scale and drift are all "wrong")."""
        return WRONG.get(self.type, self.type)

    @property
    def detectable(self) -> bool:
        return self.detection_bound_s is not None or self.bound_rule is not None

    def describe_bound(self) -> str:
        if self.bound_doc:
            text = self.bound_doc
        elif self.detection_bound_s is None:
            return "not meant to be detected"
        else:
            text = f"{self.detection_bound_s:g} s"
        if self.acts_on_motion:
            text += f" of visibly commanded motion of its motor ({VISIBLE_MOTION_DOC})"
        return text


VISIBLE_MOTION_DOC = (
    f"more than {visible_motion_threshold_m(FollowingErrorParams()) * 1e6:g} um a loop with the "
    "default following-error settings"
)
"""What "visibly commanded" means with the defaults (:mod:`fault_scenarios.faults.visibility`)."""
LOOP_S = 0.015
"""The host loop: a monitor sees a fault at the earliest in the loop after it starts."""
STRAY_M = 0.2e-3
"""A motor moving on its own must be stopped within 0.3 s or before it has strayed this far
(a fifth of the clinical tolerance): a slow runaway is caught later, but harmlessly."""


OCT_STALE_BOUND_S = OctMonitorParams().max_age_s + 0.05
"""The OCT monitor's maximum age plus a few loops: an OCT that stops delivering (volumes in
flight are lost with it) is stale at most that long after onset."""


def _stray_bound(speed_m_s: float) -> float | None:
    speed = abs(speed_m_s)
    if speed < 0.05e-3:
        return None  # slower than a drift: the monitors are not meant to see it within a run
    return max(0.3, STRAY_M / speed + 0.1)


def _p(default: float, low: float, high: float, doc: str) -> ParameterDoc:
    return ParameterDoc(default, low, high, doc)


_TYPES = [
    # Encoders: the readings the safety core sees (the motor itself is unaffected).
    FaultType("encoder", "off", "no reading at all", {}, 0.05),
    FaultType(
        "encoder",
        "stuck",
        "the value freezes, its time stamps still advance",
        {},
        0.3,
        acts_on_motion=True,
    ),
    FaultType(
        "encoder",
        "garbage",
        "Gaussian noise on the value",
        {"noise_m": _p(50e-6, 0.0, 10e-3, "standard deviation")},
        None,
        lambda v, d: 0.1 if v["noise_m"] >= 50e-6 else None,
        "0.1 s when noise_m >= 50 um (beyond the plausibility allowance)",
    ),
    FaultType(
        "encoder",
        "bias",
        "a constant offset from onset (wrong)",
        {"offset_m": _p(10e-6, -10e-3, 10e-3, "offset added to the value")},
        None,
    ),
    FaultType(
        "encoder",
        "scale",
        "the displacement since onset scaled (wrong)",
        {"scale": _p(0.05, -0.9, 10.0, "relative error of the displacement")},
        None,
    ),
    FaultType(
        "encoder",
        "drift",
        "an offset growing at a rate (wrong)",
        {"rate_m_s": _p(0.2e-3, -10e-3, 10e-3, "drift rate")},
        None,
    ),
    FaultType(
        "encoder",
        "slow",
        "the sample updates only every few loops (value and stamp held)",
        {"divisor": _p(5.0, 1.0, 100.0, "one new sample per this many loops")},
        None,
    ),
    FaultType(
        "encoder",
        "delayed",
        "extra sample latency (honestly stamped)",
        {"delay_s": _p(0.03, 0.0, 1.0, "added latency")},
        None,
    ),
    FaultType(
        "encoder",
        "intermittent",
        "readings drop out at random",
        {"dropout_probability": _p(0.2, 0.0, 1.0, "per loop")},
        0.05,
        None,
        "0.05 s after the first dropout",
        acts_when_drawn=True,
    ),
    # Motors: what the plant does.
    FaultType("motor", "stall", "the motor does not move", {}, 0.5, acts_on_motion=True),
    FaultType(
        "motor",
        "slip_burst",
        "the motor slides backwards at a speed",
        {"speed_m_s": _p(2e-3, 0.0, 20e-3, "slip speed")},
        None,
        lambda v, d: _stray_bound(v["speed_m_s"]) if v["speed_m_s"] * d >= STRAY_M else None,
        "0.3 s, or before the motor strays 0.2 mm (slips of 0.2 mm or more)",
    ),
    FaultType(
        "motor",
        "step_loss",
        "a fraction of the steps is lost",
        {"loss": _p(0.5, 0.0, 1.0, "fraction of steps lost")},
        None,
    ),
    FaultType(
        "motor",
        "runaway",
        "the driver moves the motor at a speed whatever it is commanded (until e-stop cuts the "
        "power)",
        {"speed_m_s": _p(2e-3, -20e-3, 20e-3, "runaway velocity")},
        None,
        lambda v, d: _stray_bound(v["speed_m_s"]),
        "0.3 s, or before the motor strays 0.2 mm (from 0.05 mm/s on)",
    ),
    # Master input.
    FaultType(
        "master",
        "spike",
        "one loop's input jumps on an axis",
        {
            "axis": _p(3.0, 0.0, 4.0, "0-2 translation, 3-4 rotation"),
            "magnitude": _p(1.0, -1e3, 1e3, "added input (full scale 1)"),
        },
        None,
    ),
    FaultType("master", "stuck", "the input freezes at its value at onset", {}, None),
    FaultType(
        "master",
        "garbage",
        "noise on every axis",
        {"noise": _p(0.2, 0.0, 10.0, "standard deviation (full scale 1)")},
        None,
    ),
    # The host loop.
    FaultType(
        "timing",
        "overrun",
        "loops take longer than their period",
        {"factor": _p(3.0, 1.0, 20.0, "period multiplier")},
        None,
        lambda v, d: LOOP_S * v["factor"] + 0.05 if v["factor"] >= 2.2 else None,
        "the overrun loop plus 0.05 s, for loops beyond 2.2 periods (the 30 ms watchdog)",
    ),
    FaultType(
        "timing",
        "jitter",
        "extra period jitter",
        {"jitter_s": _p(2e-3, 0.0, 0.05, "standard deviation added to each period")},
        None,
    ),
    # Host -> servo link.
    FaultType(
        "link",
        "intermittent",
        "commands are lost: the servo keeps the previous one",
        {"loss_probability": _p(0.3, 0.0, 1.0, "per loop")},
        None,
    ),
    FaultType(
        "link",
        "delayed",
        "each command reaches the servo late in its loop",
        {"delay_s": _p(5e-3, 0.0, 0.015, "delay within the loop")},
        None,
    ),
    # Trocar and tissue.
    FaultType(
        "trocar",
        "drag",
        "axial drag multiplied",
        {"factor": _p(3.0, 0.0, 50.0, "drag multiplier")},
        None,
    ),
    FaultType(
        "trocar",
        "stiffness",
        "sclera stiffness (lateral and tilt) multiplied",
        {"factor": _p(3.0, 0.0, 50.0, "stiffness multiplier")},
        None,
    ),
    # The eye.
    FaultType(
        "eye",
        "amplitude",
        "breathing and heartbeat amplitude multiplied",
        {"factor": _p(3.0, 0.0, 50.0, "amplitude multiplier")},
        None,
    ),
    FaultType(
        "eye",
        "jerk",
        "a sudden step of the eye (the patient moves)",
        {"magnitude_m": _p(0.5e-3, 0.0, 10e-3, "step size, random direction")},
        None,
    ),
    # The OCT (insertion): faults act per volume.
    FaultType(
        "oct",
        "off",
        "no volume arrives from onset",
        {},
        OCT_STALE_BOUND_S,
        None,
        f"{OCT_STALE_BOUND_S:g} s in insertion mode (the OCT monitor's maximum age plus a few "
        "loops)",
    ),
    FaultType(
        "oct",
        "intermittent",
        "volumes are lost at random (segmentation failed)",
        {"dropout_probability": _p(0.3, 0.0, 1.0, "per volume")},
        None,
    ),
    FaultType(
        "oct",
        "garbage",
        "a volume's tip prediction is an outlier",
        {
            "outlier_probability": _p(0.3, 0.0, 1.0, "per volume"),
            "outlier_m": _p(100e-6, 0.0, 5e-3, "largest error (each 25-100 % of it, random sign)"),
        },
        None,
    ),
    FaultType(
        "oct",
        "delayed",
        "each volume arrives late (processing stalls)",
        {"delay_s": _p(1.0, 0.0, 30.0, "added latency")},
        None,
    ),
    FaultType(
        "tissue",
        "stiffness",
        "the tissue under the tip is stiffer (factor > 1) or softer (< 1) than nominal",
        {"factor": _p(2.0, 0.05, 20.0, "stiffness multiplier (compliance divided)")},
        None,
    ),
    # Registration.
    FaultType(
        "registration",
        "offset",
        "the trocar is not where the RCM was registered (from the start)",
        {"magnitude_m": _p(0.3e-3, 0.0, 5e-3, "offset size, random lateral direction")},
        None,
    ),
]
FAULT_TYPES: dict[str, FaultType] = {t.key: t for t in _TYPES}
CHANNELS = tuple(dict.fromkeys(t.channel for t in _TYPES))


@dataclass(frozen=True, slots=True)
class Trigger:
    """When a fault starts: ``time_s`` after the operator starts, on entering ``mode`` (plus
    ``delay_s``), or at a ``progress`` fraction of the operator's profile."""

    kind: str = "time_s"
    value: Any = 0.0
    delay_s: float = 0.0

    def describe(self) -> dict[str, Any]:
        described: dict[str, Any] = {self.kind: self.value}
        if self.delay_s:
            described["delay_s"] = self.delay_s
        return described


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """A fault as a scenario writes it; parameters may be distributions."""

    channel: str
    type: str
    trigger: Trigger
    duration_s: Distribution
    parameters: Mapping[str, Distribution]

    @property
    def fault_type(self) -> FaultType:
        return FAULT_TYPES[f"{self.channel}.{self.type}"]

    def sample(self, rng: np.random.Generator, index: int) -> SampledFault:
        """This run's values; every draw comes from ``rng`` in a fixed order."""
        values: dict[str, Any] = {}
        for name, distribution in self.parameters.items():
            values[name] = distribution.sample(rng)
        for name, doc in self.fault_type.parameters.items():
            values.setdefault(name, doc.default)
            if name != "motor":
                values[name] = float(min(max(float(values[name]), doc.low), doc.high))
        trigger_value = self.trigger.value
        if isinstance(trigger_value, Fixed | Uniform | Normal | Choice):
            high = MAX_PROGRESS if self.trigger.kind == "progress" else MAX_TIME_S
            trigger_value = min(max(float(trigger_value.sample(rng)), 0.0), high)
        trigger = Trigger(self.trigger.kind, trigger_value, self.trigger.delay_s)
        # A normal draw may fall outside its support: durations are never negative.
        duration = max(0.0, float(self.duration_s.sample(rng)))
        # Directions and dropouts of random faults come from their own generator, seeded here.
        entropy = int(rng.integers(2**63))
        return SampledFault(index, self.channel, self.type, trigger, duration, values, entropy)

    def describe(self) -> dict[str, Any]:
        return {
            "channel": self.channel,
            "type": self.type,
            "trigger": {k: _describe(v) for k, v in self.trigger.describe().items()},
            "duration_s": self.duration_s.describe(),
            **{name: d.describe() for name, d in self.parameters.items()},
        }


def _describe(value: Any) -> Any:
    return value.describe() if hasattr(value, "describe") else value


@dataclass(frozen=True, slots=True)
class SampledFault:
    """One run's fault: every parameter a value."""

    index: int
    channel: str
    type: str
    trigger: Trigger
    duration_s: float
    values: Mapping[str, Any]
    entropy: int

    @property
    def fault_type(self) -> FaultType:
        return FAULT_TYPES[f"{self.channel}.{self.type}"]

    @property
    def key(self) -> str:
        return f"{self.channel}.{self.type}"

    @property
    def motor(self) -> int:
        return int(self.values.get("motor", 0))

    @property
    def label(self) -> str:
        where = f"[{self.motor}]" if self.channel in MOTOR_CHANNELS else ""
        return f"{self.channel}{where}.{self.type}"


@dataclass(frozen=True, slots=True)
class AppliedFault:
    """What a run did with a fault: when it was active (None: never triggered)."""

    label: str
    key: str
    values: Mapping[str, Any]
    start_s: float | None
    end_s: float | None
    detectable: bool
    detection_bound_s: float | None
    """The e-stop time this fault, with its values, is held to (None: not meant to be seen)."""
    seen: bool = True
    """Whether the fault became visible to the monitors: it affected a control loop and, for
    a fault that acts on motion, its motor was commanded visibly (for one that acts when
    drawn, a dropout came). A fault that never did tested nothing for FAULT-ESTOP; every other
    requirement judges the run as usual."""
    effective_start_s: float | None = None
    """When the fault first had something to act on (for a fault that acts on motion, the
    first loop after onset commanding its motor to move visibly; for one that acts when drawn,
    its first dropout; for a timing fault, the first loop it changed the period of; None:
    never); its detection time counts from here."""

    @property
    def detection_start_s(self) -> float | None:
        """When the e-stop clock starts: the effective onset where there is one."""
        return self.start_s if self.effective_start_s is None else self.effective_start_s

    def as_dict(self) -> dict[str, Any]:
        return {
            "fault": self.label,
            "type": self.key,
            "values": dict(self.values),
            "start_s": self.start_s,
            "end_s": self.end_s,
            "detectable": self.detectable,
            "detection_bound_s": self.detection_bound_s,
            "seen": self.seen,
            "effective_start_s": self.effective_start_s,
        }


_FAULT_KEYS = ("channel", "type", "trigger", "duration_s", "motor")


def parse_fault(table: object, field: str, source: str | None = None) -> FaultSpec:
    """One ``[[faults]]`` table of a scenario file."""
    if not isinstance(table, Mapping):
        raise ConfigError(field, f"must be a table, got {table!r}", source)
    channel = table.get("channel")
    if channel not in CHANNELS:
        raise ConfigError(
            f"{field}.channel", f"must be one of {', '.join(CHANNELS)}, got {channel!r}", source
        )
    types = [t.type for t in _TYPES if t.channel == channel]
    kind = table.get("type")
    if kind not in types:
        raise ConfigError(
            f"{field}.type",
            f"for channel {channel!r} must be one of {', '.join(types)}, got {kind!r}",
            source,
        )
    fault_type = FAULT_TYPES[f"{channel}.{kind}"]
    allowed = set(_FAULT_KEYS) | set(fault_type.parameters)
    for key in table:
        if key not in allowed:
            names = ", ".join(sorted(allowed))
            raise ConfigError(f"{field}.{key}", f"unknown key (allowed: {names})", source)
    parameters: dict[str, Distribution] = {}
    if channel in MOTOR_CHANNELS:
        motor = parse_distribution(table.get("motor", 0), f"{field}.motor", source)
        if not isinstance(motor, Fixed | Choice):
            raise ConfigError(
                f"{field}.motor", "must be a motor index 0-4 or {choice = [...]} of them", source
            )
        _check_support(motor, f"{field}.motor", 0, 4, source, integer=True)
        parameters["motor"] = motor
    elif "motor" in table:
        raise ConfigError(f"{field}.motor", f"only for {', '.join(MOTOR_CHANNELS)}", source)
    for name, doc in fault_type.parameters.items():
        if name in table:
            distribution = parse_distribution(table[name], f"{field}.{name}", source)
            _check_support(distribution, f"{field}.{name}", doc.low, doc.high, source)
            parameters[name] = distribution
    for key in PERMANENT.get(fault_type.key, ()):
        if key in table:
            raise ConfigError(
                f"{field}.{key}",
                f"{fault_type.key} is present for the rest of the run: no {key}",
                source,
            )
    if "duration_s" in table:
        duration = parse_distribution(table["duration_s"], f"{field}.duration_s", source)
        _check_support(duration, f"{field}.duration_s", 0.0, MAX_TIME_S, source)
    else:
        duration = Fixed(math.inf)  # until the end of the run
    return FaultSpec(
        channel,
        kind,
        _parse_trigger(table.get("trigger", {"time_s": 0.0}), f"{field}.trigger", source),
        duration,
        parameters,
    )


def _parse_trigger(value: object, field: str, source: str | None) -> Trigger:
    if not isinstance(value, Mapping):
        raise ConfigError(field, f"must be a table like {{time_s = 1.0}}, got {value!r}", source)
    kinds = [k for k in value if k in TRIGGER_KINDS]
    for key in value:
        if key not in (*TRIGGER_KINDS, "delay_s"):
            raise ConfigError(
                f"{field}.{key}",
                f"unknown key (allowed: {', '.join(TRIGGER_KINDS)}, delay_s)",
                source,
            )
    if len(kinds) != 1:
        raise ConfigError(
            field, f"needs exactly one of {', '.join(TRIGGER_KINDS)}, got {dict(value)!r}", source
        )
    kind = kinds[0]
    delay = value.get("delay_s", 0.0)
    if (
        not isinstance(delay, int | float)
        or isinstance(delay, bool)
        or not 0.0 <= delay <= MAX_TIME_S
    ):
        raise ConfigError(
            f"{field}.delay_s", f"must be a number in [0, {MAX_TIME_S:g}], got {delay!r}", source
        )
    if kind == "mode":
        if value["mode"] not in TRIGGER_MODES:
            raise ConfigError(
                f"{field}.mode",
                f"must be one of {', '.join(TRIGGER_MODES)}, got {value['mode']!r}",
                source,
            )
        return Trigger("mode", value["mode"], float(delay))
    distribution = parse_distribution(value[kind], f"{field}.{kind}", source)
    # At progress 1 the operator's profile has ended: the fault could never start.
    high = MAX_PROGRESS if kind == "progress" else MAX_TIME_S
    _check_support(distribution, f"{field}.{kind}", 0.0, high, source)
    return Trigger(kind, distribution, float(delay))


def _check_support(
    distribution: Distribution,
    field: str,
    low: float,
    high: float,
    source: str | None,
    integer: bool = False,
) -> None:
    """Every value the distribution can give must lie in [low, high] (normal: its mean)."""
    described = distribution.describe()
    if isinstance(described, dict):
        kind, arguments = next(iter(described.items()))
        values = arguments if kind != "normal" else arguments[:1]
    else:
        values = [described]
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(field, f"must be numbers, got {value!r}", source)
        if integer and value != int(value):
            raise ConfigError(field, f"must be whole numbers, got {value!r}", source)
        if not low <= value <= high:
            raise ConfigError(field, f"must lie in [{low:g}, {high:g}], got {value!r}", source)


def fault_taxonomy_markdown() -> str:
    """The taxonomy as a Markdown table (docs/scenarios.md is generated from it)."""
    lines = [
        "| channel | type | PX4 family | what it does | parameters (default, range) "
        "| e-stop within |",
        "|---|---|---|---|---|---|",
    ]
    for fault in _TYPES:
        parameters = "; ".join(
            f"`{name}` {doc.default:g} in [{doc.low:g}, {doc.high:g}]: {doc.doc}"
            for name, doc in fault.parameters.items()
        )
        if fault.channel in MOTOR_CHANNELS:
            parameters = "`motor` 0-4" + ("; " + parameters if parameters else "")
        bound = fault.describe_bound()
        lines.append(
            f"| {fault.channel} | `{fault.type}` | {fault.family} | {fault.doc} "
            f"| {parameters or '-'} | {bound} |"
        )
    return "\n".join(lines)
