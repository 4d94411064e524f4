"""The robot description: kinematic chain, limits, needle points and motors, as validated data.

The geometry is data, not code (SPEC §1): a TOML file, shipped as ``safety_core/data/
nominal_robot.toml`` and replaceable by the user's own, is loaded into the frozen dataclasses
below. Loading rejects unknown keys, wrong types and out-of-range values with one line naming the
file and the field. The chain's *structure* is fixed by the robot (two parallel units and a
slider, see :mod:`safety_core.transmission`); its numbers are free.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from safety_core.transmission import Transmission
from safety_core.validation import (
    ConfigError,
    prefixed,
    reject_unknown_keys,
    require_choice,
    require_finite,
    require_int_in_range,
    require_positive,
    require_str,
    require_table,
    require_vector,
)

JOINT_KINDS = ("prismatic", "revolute")
# The structure the transmission implies: unit A (q1 translation, q2 rotation), unit B (q3, q4),
# and the needle slider q5.
EXPECTED_JOINT_KINDS = ("prismatic", "revolute", "prismatic", "revolute", "prismatic")
JOINT_COUNT = 5
SCHEMA_VERSION = 1
NOMINAL_DESCRIPTION = "nominal_robot.toml"


@dataclass(frozen=True, kw_only=True, slots=True)
class JointSpec:
    """One joint: its kind, unit axis, origin offset from the previous joint, and limits."""

    name: str
    kind: str
    axis: tuple[float, float, float]
    origin_m: tuple[float, float, float]
    lower: float
    upper: float

    def __post_init__(self) -> None:
        require_str("name", self.name)
        require_choice("kind", self.kind, JOINT_KINDS)
        norm = math.sqrt(sum(a * a for a in self.axis))
        if abs(norm - 1.0) > 1e-9:
            raise ConfigError("axis", f"must be a unit vector, got norm {norm!r}")
        require_finite("lower", self.lower)
        require_finite("upper", self.upper)
        if not self.lower < self.upper:
            raise ConfigError("upper", f"must be > lower ({self.lower!r}), got {self.upper!r}")
        if self.kind == "revolute" and not (-math.pi / 2 < self.lower and self.upper < math.pi / 2):
            raise ConfigError("lower", "a unit's rotation must stay inside (-pi/2, pi/2) rad")


@dataclass(frozen=True, kw_only=True, slots=True)
class NeedleSpec:
    """Needle tip and "base" points in the slider joint's frame (the two-point scheme, eq. 4-6)."""

    tip_m: tuple[float, float, float]
    base_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.operative_length_m < 1e-4:
            raise ConfigError("base_m", "must lie at least 0.1 mm from tip_m")

    @property
    def operative_length_m(self) -> float:
        return math.dist(self.tip_m, self.base_m)


@dataclass(frozen=True, kw_only=True, slots=True)
class MotorSpec:
    """One stick-slip piezo motor with its optical encoder."""

    name: str
    lower_m: float
    upper_m: float
    unloaded_speed_m_s: float
    stall_force_n: float
    holding_force_ratio: float
    encoder_resolution_m: float

    def __post_init__(self) -> None:
        require_str("name", self.name)
        require_finite("lower_m", self.lower_m)
        require_finite("upper_m", self.upper_m)
        if not self.lower_m < self.upper_m:
            raise ConfigError(
                "upper_m", f"must be > lower_m ({self.lower_m!r}), got {self.upper_m!r}"
            )
        require_positive("unloaded_speed_m_s", self.unloaded_speed_m_s)
        require_positive("stall_force_n", self.stall_force_n)
        require_positive("holding_force_ratio", self.holding_force_ratio)
        require_positive("encoder_resolution_m", self.encoder_resolution_m)


@dataclass(frozen=True, kw_only=True, slots=True)
class RobotDescription:
    """Everything the kinematic model and the plant need to know about the robot's build."""

    name: str
    unit_spacing_m: float
    joints: tuple[JointSpec, ...]
    needle: NeedleSpec
    motors: tuple[MotorSpec, ...]
    home_q: tuple[float, ...]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        require_str("name", self.name)
        require_positive("transmission.unit_spacing_m", self.unit_spacing_m)
        if len(self.joints) != JOINT_COUNT:
            raise ConfigError(
                "joints", f"must list exactly {JOINT_COUNT} joints, got {len(self.joints)}"
            )
        for index, (joint, kind) in enumerate(zip(self.joints, EXPECTED_JOINT_KINDS, strict=True)):
            if joint.kind != kind:
                raise ConfigError(
                    f"joints[{index}].kind",
                    f"must be {kind!r} (units A and B are prismatic+revolute, q5 the slider)",
                )
        for kind, names in (
            ("joints", [j.name for j in self.joints]),
            ("motors", [m.name for m in self.motors]),
        ):
            duplicates = sorted({n for n in names if names.count(n) > 1})
            if duplicates:
                raise ConfigError(kind, f"names must be unique, {duplicates[0]!r} repeats")
        if len(self.motors) != JOINT_COUNT:
            raise ConfigError(
                "motors", f"must list exactly {JOINT_COUNT} motors, got {len(self.motors)}"
            )
        if len(self.home_q) != JOINT_COUNT:
            raise ConfigError("home.q", f"must be a list of {JOINT_COUNT} numbers")
        home = np.asarray(self.home_q)
        for index, joint in enumerate(self.joints):
            if not joint.lower <= home[index] <= joint.upper:
                raise ConfigError(
                    f"home.q[{index}]",
                    f"must lie within joint limits [{joint.lower!r}, {joint.upper!r}]",
                )
        # q1, q3 and q5 are motor positions (eq. 1): their limits cannot exceed those strokes.
        for index in (0, 2, 4):
            joint, motor = self.joints[index], self.motors[index]
            if joint.lower < motor.lower_m or joint.upper > motor.upper_m:
                raise ConfigError(
                    f"joints[{index}].lower",
                    f"limits [{joint.lower!r}, {joint.upper!r}] must lie within motor "
                    f"{motor.name}'s stroke [{motor.lower_m!r}, {motor.upper_m!r}]",
                )
        home_motors = self.transmission.motors_from_joints(home)
        for index, motor in enumerate(self.motors):
            if not motor.lower_m <= home_motors[index] <= motor.upper_m:
                raise ConfigError(
                    "home.q",
                    f"puts motor {motor.name} at {home_motors[index]!r} m, outside "
                    f"[{motor.lower_m!r}, {motor.upper_m!r}]",
                )

    @property
    def fingerprint(self) -> str:
        """A hash of the build (every field but where it was read from): two campaigns on
        robots with the same fingerprint ran the same robot."""
        build = {k: v for k, v in dataclasses.asdict(self).items() if k != "source"}
        canonical = json.dumps(build, sort_keys=True, default=repr)
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]

    @property
    def transmission(self) -> Transmission:
        return Transmission(unit_spacing_m=self.unit_spacing_m)

    @property
    def joint_lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def joint_upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def motor_lower_m(self) -> np.ndarray:
        return np.array([m.lower_m for m in self.motors])

    @property
    def motor_upper_m(self) -> np.ndarray:
        return np.array([m.upper_m for m in self.motors])


_TOP_KEYS = ("schema_version", "name", "transmission", "needle", "home", "joints", "motors")
_JOINT_KEYS = ("name", "kind", "axis", "origin_m", "lower", "upper")
_MOTOR_KEYS = (
    "name",
    "lower_m",
    "upper_m",
    "unloaded_speed_m_s",
    "stall_force_n",
    "holding_force_ratio",
    "encoder_resolution_m",
)


def _required(table: dict[str, Any], key: str, field: str) -> Any:
    if key not in table:
        raise ConfigError(f"{field}.{key}" if field else key, "is required")
    return table[key]


def _parse_joint(raw: Any, field: str) -> JointSpec:
    table = require_table(field, raw)
    reject_unknown_keys(field, table, _JOINT_KEYS)
    try:
        return JointSpec(
            name=require_str(f"{field}.name", _required(table, "name", field)),
            kind=require_choice(f"{field}.kind", _required(table, "kind", field), JOINT_KINDS),
            axis=require_vector(f"{field}.axis", _required(table, "axis", field), 3),
            origin_m=require_vector(f"{field}.origin_m", _required(table, "origin_m", field), 3),
            lower=require_finite(f"{field}.lower", _required(table, "lower", field)),
            upper=require_finite(f"{field}.upper", _required(table, "upper", field)),
        )
    except ConfigError as error:
        raise error if error.field.startswith(field) else prefixed(error, field) from None


def _parse_motor(raw: Any, field: str) -> MotorSpec:
    table = require_table(field, raw)
    reject_unknown_keys(field, table, _MOTOR_KEYS)
    values = {key: _required(table, key, field) for key in _MOTOR_KEYS}
    require_str(f"{field}.name", values["name"])
    for key in _MOTOR_KEYS[1:]:
        require_finite(f"{field}.{key}", values[key])
    try:
        return MotorSpec(**{k: (v if k == "name" else float(v)) for k, v in values.items()})
    except ConfigError as error:
        raise prefixed(error, field) from None


def parse_robot_description(document: dict[str, Any], source: str) -> RobotDescription:
    """Build a :class:`RobotDescription` from a parsed TOML document, naming ``source`` on error."""
    try:
        reject_unknown_keys("", document, _TOP_KEYS)
        require_int_in_range(
            "schema_version",
            _required(document, "schema_version", ""),
            SCHEMA_VERSION,
            SCHEMA_VERSION,
        )
        transmission = require_table("transmission", _required(document, "transmission", ""))
        reject_unknown_keys("transmission", transmission, ("unit_spacing_m",))
        needle = require_table("needle", _required(document, "needle", ""))
        reject_unknown_keys("needle", needle, ("tip_m", "base_m"))
        home = require_table("home", _required(document, "home", ""))
        reject_unknown_keys("home", home, ("q",))
        joints_raw = _required(document, "joints", "")
        motors_raw = _required(document, "motors", "")
        if not isinstance(joints_raw, list):
            raise ConfigError("joints", "must be an array of tables ([[joints]])")
        if not isinstance(motors_raw, list):
            raise ConfigError("motors", "must be an array of tables ([[motors]])")
        joints = tuple(_parse_joint(j, f"joints[{i}]") for i, j in enumerate(joints_raw))
        motors = tuple(_parse_motor(m, f"motors[{i}]") for i, m in enumerate(motors_raw))
        try:
            needle_spec = NeedleSpec(
                tip_m=require_vector("needle.tip_m", _required(needle, "tip_m", "needle"), 3),
                base_m=require_vector("needle.base_m", _required(needle, "base_m", "needle"), 3),
            )
        except ConfigError as error:
            raise error if error.field.startswith("needle") else prefixed(error, "needle") from None
        home_q = require_vector("home.q", _required(home, "q", "home"), JOINT_COUNT)
        return RobotDescription(
            name=require_str("name", _required(document, "name", "")),
            unit_spacing_m=require_positive(
                "transmission.unit_spacing_m",
                _required(transmission, "unit_spacing_m", "transmission"),
            ),
            joints=joints,
            needle=needle_spec,
            motors=motors,
            home_q=home_q,
            source=source,
        )
    except ConfigError as error:
        raise error.in_source(source) from None


def load_robot_description(path: str | Path | None = None) -> RobotDescription:
    """Load and validate a robot description file; ``None`` gives the shipped nominal robot."""
    if path is None:
        return nominal_robot_description()
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError("", f"cannot read robot description ({error.strerror})", source) from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError("", f"not valid TOML ({error})", source) from None
    return parse_robot_description(document, source)


@cache
def nominal_robot_description() -> RobotDescription:
    """The shipped nominal robot of SPEC §1 (parsed once per process)."""
    resource = resources.files("safety_core") / "data" / NOMINAL_DESCRIPTION
    document = tomllib.loads(resource.read_text(encoding="utf-8"))
    return parse_robot_description(document, f"<package>/safety_core/data/{NOMINAL_DESCRIPTION}")


__all__ = [
    "JointSpec",
    "MotorSpec",
    "NeedleSpec",
    "RobotDescription",
    "load_robot_description",
    "nominal_robot_description",
    "parse_robot_description",
]
