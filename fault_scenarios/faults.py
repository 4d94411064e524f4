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
distributions (:mod:`fault_scenarios.distributions`). :meth:`FaultSpec.sample` draws one run's
:class:`SampledFault` from the run's generator; the closed loop applies it
(:mod:`fault_scenarios.fault_injection`) and records when it actually was active.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fault_scenarios.distributions import (
    Choice,
    Distribution,
    Fixed,
    Normal,
    Uniform,
    parse_distribution,
)
from safety_core.validation import ConfigError

MOTOR_CHANNELS = ("encoder", "motor")
"""Channels with one instance per motor, chosen by the ``motor`` parameter (0-4)."""
TRIGGER_KINDS = ("time_s", "mode", "progress")
TRIGGER_MODES = ("unconstrained", "rcm", "insertion")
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

    @property
    def key(self) -> str:
        return f"{self.channel}.{self.type}"

    @property
    def family(self) -> str:
        """The PX4 failure type this is a case of (bias, scale and drift are all "wrong")."""
        return WRONG.get(self.type, self.type)

    @property
    def detectable(self) -> bool:
        return self.detection_bound_s is not None


def _p(default: float, low: float, high: float, doc: str) -> ParameterDoc:
    return ParameterDoc(default, low, high, doc)


_TYPES = [
    # Encoders: the readings the safety core sees (the motor itself is unaffected).
    FaultType("encoder", "off", "no reading at all", {}, 0.05),
    FaultType("encoder", "stuck", "the value freezes, its time stamps still advance", {}, 0.3),
    FaultType(
        "encoder",
        "garbage",
        "Gaussian noise on the value",
        {"noise_m": _p(50e-6, 0.0, 10e-3, "standard deviation")},
        0.05,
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
        0.1,
    ),
    # Motors: what the plant does.
    FaultType("motor", "stall", "the motor does not move", {}, 0.5),
    FaultType(
        "motor",
        "slip_burst",
        "the motor slides backwards at a speed",
        {"speed_m_s": _p(2e-3, 0.0, 20e-3, "slip speed")},
        0.3,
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
        0.3,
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
        0.1,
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
            trigger_value = trigger_value.sample(rng)
        trigger = Trigger(self.trigger.kind, trigger_value, self.trigger.delay_s)
        duration = float(self.duration_s.sample(rng))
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

    def as_dict(self) -> dict[str, Any]:
        return {
            "fault": self.label,
            "type": self.key,
            "values": dict(self.values),
            "start_s": self.start_s,
            "end_s": self.end_s,
            "detectable": self.detectable,
            "detection_bound_s": self.detection_bound_s,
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
        _check_support(motor, f"{field}.motor", 0, 4, source, integer=True)
        parameters["motor"] = motor
    elif "motor" in table:
        raise ConfigError(f"{field}.motor", f"only for {', '.join(MOTOR_CHANNELS)}", source)
    for name, doc in fault_type.parameters.items():
        if name in table:
            distribution = parse_distribution(table[name], f"{field}.{name}", source)
            _check_support(distribution, f"{field}.{name}", doc.low, doc.high, source)
            parameters[name] = distribution
    if "duration_s" in table:
        duration = parse_distribution(table["duration_s"], f"{field}.duration_s", source)
        _check_support(duration, f"{field}.duration_s", 0.0, 1e6, source)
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
    if not isinstance(delay, int | float) or isinstance(delay, bool) or delay < 0.0:
        raise ConfigError(f"{field}.delay_s", f"must be a number >= 0, got {delay!r}", source)
    if kind == "mode":
        if value["mode"] not in TRIGGER_MODES:
            raise ConfigError(
                f"{field}.mode",
                f"must be one of {', '.join(TRIGGER_MODES)}, got {value['mode']!r}",
                source,
            )
        return Trigger("mode", value["mode"], float(delay))
    distribution = parse_distribution(value[kind], f"{field}.{kind}", source)
    high = 1.0 if kind == "progress" else math.inf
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
        bound = (
            "not meant to be detected"
            if fault.detection_bound_s is None
            else (f"{fault.detection_bound_s:g} s")
        )
        lines.append(
            f"| {fault.channel} | `{fault.type}` | {fault.family} | {fault.doc} "
            f"| {parameters or '-'} | {bound} |"
        )
    return "\n".join(lines)
