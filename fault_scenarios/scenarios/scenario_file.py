"""Scenario files: TOML, loaded into frozen dataclasses, every bad value named by file and field.

Schema (``schema_version = 1``; every key but ``id`` optional, defaults as shown)::

    schema_version = 1
    id = "encoder-stuck-v1"          # versioned id: name-of-it-vN
    description = "..."
    tags = ["fault", "encoder"]

    [task]                            # what the operator does
    profile = "pivot"                 # pivot | vessel-tracking | insertion
    lambda = 0.8                      # RCM ratio when the operator starts
    setup = "insert"                  # insert (through the trocar) | register (at lambda)
    speed_deg_s = 6.0                 # pivot rate
    amplitude_deg = 30.0              # pivot sweep
    axis = "y"                        # pivot axis
    duration_s = 30.0                 # vessel tracking
    tissue = "pig-eye"                # insertion: pig-eye | phantom
    target_depth_m = 150.0e-6         # insertion: where the program stops (10-175 um)

    [plant]
    trocar_drag = true                # trocar spring and drag on the needle
    eye_motion = true                 # breathing and heartbeat (false: ex vivo)
    substep_hz = 2000.0               # servo integration rate (10000: the reference)

    [controller]
    method = "proposed"               # proposed | paper | reference | closed-loop-dk | module:attr
    epsilon_m = 1.0e-3                # eps: d_rcm e-stop tolerance
    kappa = 0.8                       # Vmax is lowered from kappa * eps
    vmax_rotation_deg_s = 12.0
    vmax_translation_m_s = 1.0e-3

    [[faults]]                        # any number; see fault_scenarios/faults/taxonomy.py
    channel = "encoder"
    type = "stuck"
    motor = { choice = [0, 1] }
    trigger = { progress = { uniform = [0.2, 0.6] } }
    duration_s = 1.0

    [requirements]                    # default: the five below; for an insertion also
    check = ["RCM-TRUE", "VMAX-RESET", "FAULT-ESTOP", "ESTOP-STOPS", "INSERTION-Q5"]
                                      # DEPTH-LIMIT, INSERTION-LATERAL, OCT-STALE-ESTOP
                                      # (and not VMAX-RESET)
    target = { RCM-TRUE = 1.0e-3 }    # optional: the failure probability a campaign must
    confidence = 0.95                 # show (one-sided exact bound at this confidence)

    [[requirements.stl]]              # any number: a requirement of the file's own, an STL
    id = "RCM-HALF-EPS"               # formula over the run's signals (docs/requirements_stl.md)
    formula = "always((rcm > 0.5) implies (true_dev < 0.5 * eps))"
    hazard = "..."                    # optional, as are text, unit and zero_passes

    [[residual_risks]]                # a hazard the robot cannot sense (fault_scenarios/
    requirement = "RCM-TRUE"          # residual_risk.py): judged and reported, accepted
    reason = "..."                    # the physical reason
    mitigation = "..."                # the mitigation outside the robot

The ``task``, ``plant`` and ``controller`` keys are the scenario's parameters: ``--set
speed_deg_s=9`` overrides one (names are unique across the three tables).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fault_scenarios.faults.taxonomy import FaultSpec, parse_fault
from fault_scenarios.scenarios.registry import SCENARIO_ID
from fault_scenarios.scenarios.requirements import (
    DEFAULT_REQUIREMENTS,
    INSERTION_REQUIREMENTS,
    REQUIREMENTS,
)
from fault_scenarios.scenarios.residual_risk import ResidualRisk, parse_residual_risks
from fault_scenarios.scenarios.stl_requirements import StlRequirement, parse_user_requirements
from fault_scenarios.scenarios.suites import PIVOT_AXES
from reports.evidence import check_confidence, check_target
from safety_core.controller_methods import METHODS, check_method
from safety_core.validation import ConfigError

SCHEMA_VERSION = 1
PROFILES = ("pivot", "vessel-tracking", "insertion")
TISSUE_NAMES = ("pig-eye", "phantom")
SETUPS = ("insert", "register")


@dataclass(frozen=True, slots=True)
class Setting:
    """One scenario parameter: its table, default, allowed values and meaning."""

    table: str
    default: Any
    allowed: tuple[Any, ...] | tuple[float, float]
    doc: str
    is_range: bool = False
    checker: Callable[[Any, str], Any] | None = None
    """Checks the value instead of ``allowed`` (the controller's ``method``, which also takes
    a user's ``"module:attr"``)."""

    def check(self, name: str, value: Any, source: str | None) -> Any:
        field_name = f"{self.table}.{name}"
        if self.checker is not None:
            try:
                return self.checker(value, field_name)
            except ConfigError as error:
                raise ConfigError(field_name, error.problem, source) from None
        if self.is_range:
            low, high = self.allowed
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
                or not low <= value <= high
            ):
                raise ConfigError(
                    field_name, f"must be a number in [{low:g}, {high:g}], got {value!r}", source
                )
            return float(value)
        if value not in self.allowed or type(value) is not type(self.default):
            choices = ", ".join(repr(a) for a in self.allowed)
            raise ConfigError(field_name, f"must be one of {choices}, got {value!r}", source)
        return value


SETTINGS: dict[str, Setting] = {
    "profile": Setting("task", "pivot", PROFILES, "what the operator does"),
    "lambda": Setting("task", 0.8, (0.05, 1.0), "RCM ratio when the operator starts", True),
    "setup": Setting("task", "insert", SETUPS, "insert through the trocar, or register at lambda"),
    "speed_deg_s": Setting("task", 6.0, (0.5, 30.0), "pivot rate", True),
    "amplitude_deg": Setting("task", 30.0, (1.0, 60.0), "pivot sweep", True),
    "axis": Setting("task", "y", PIVOT_AXES, "pivot axis"),
    "duration_s": Setting("task", 30.0, (1.0, 3600.0), "vessel-tracking session length", True),
    "tissue": Setting("task", "pig-eye", TISSUE_NAMES, "insertion: the tissue under the tip"),
    "target_depth_m": Setting(
        "task",
        150.0e-6,
        (10.0e-6, 175.0e-6),
        "insertion: target depth below the surface (25 um short of the 200 um hard limit)",
        True,
    ),
    "trocar_drag": Setting("plant", True, (True, False), "trocar spring and drag on the needle"),
    "eye_motion": Setting("plant", True, (True, False), "breathing and heartbeat"),
    "substep_hz": Setting("plant", 2000.0, (500.0, 100_000.0), "servo integration rate", True),
    "method": Setting(
        "controller",
        "proposed",
        METHODS,
        "paper: Algorithm 1 as printed; reference: the paper's reference config; "
        "closed-loop-dk: closed-loop differential kinematics; or 'module:attr', a user's",
        checker=check_method,
    ),
    "epsilon_m": Setting("controller", 1.0e-3, (1e-5, 0.01), "d_rcm e-stop tolerance", True),
    "kappa": Setting("controller", 0.8, (0.01, 1.0), "Vmax lowered from kappa * eps", True),
    "vmax_rotation_deg_s": Setting("controller", 12.0, (0.1, 60.0), "pivot speed limit", True),
    "vmax_translation_m_s": Setting(
        "controller", 1.0e-3, (1e-5, 0.01), "translation speed limit", True
    ),
}
TABLES = ("task", "plant", "controller")
TOP_KEYS = (
    "schema_version",
    "id",
    "description",
    "tags",
    *TABLES,
    "faults",
    "requirements",
    "residual_risks",
)


@dataclass(frozen=True, slots=True)
class ScenarioFile:
    """A loaded scenario: its settings resolved, faults parsed, requirements named."""

    id: str
    description: str
    settings: Mapping[str, Any]
    faults: tuple[FaultSpec, ...]
    requirements: tuple[str, ...]
    tags: tuple[str, ...] = ()
    source: str | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False)
    """The file's content as read (for the campaign record)."""
    residual_risks: tuple[ResidualRisk, ...] = ()
    """Requirements whose hazard the robot cannot sense, accepted with a reason."""
    targets: Mapping[str, float] = field(default_factory=dict)
    """Per requirement, the failure probability a campaign of this scenario must show
    (:mod:`reports.evidence`)."""
    confidence: float | None = None
    """The confidence of those claims (None: the default, 95 %)."""
    stl_requirements: Mapping[str, StlRequirement] = field(default_factory=dict)
    """The file's own requirements, as STL formulas (``[[requirements.stl]]``)."""

    def with_overrides(self, overrides: Mapping[str, Any]) -> ScenarioFile:
        """The scenario with ``--set`` overrides applied, each checked."""
        settings = dict(self.settings)
        for name, value in overrides.items():
            if name not in SETTINGS:
                known = ", ".join(SETTINGS)
                raise ConfigError(name, f"unknown parameter (allowed: {known})", self.id)
            settings[name] = SETTINGS[name].check(name, value, self.id)
        return dataclasses.replace(self, settings=settings)


def load_scenario_file(path: str | Path) -> ScenarioFile:
    """Read and validate a scenario file; any problem is a one-line :class:`ConfigError`."""
    path = Path(path)
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("file", "no such file", source) from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError("file", f"cannot be read ({error})", source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError("file", f"is not valid TOML ({error})", source) from None
    return parse_scenario(data, source)


def parse_scenario(data: Mapping[str, Any], source: str | None = None) -> ScenarioFile:
    for key in data:
        if key not in TOP_KEYS:
            raise ConfigError(key, f"unknown key (allowed: {', '.join(TOP_KEYS)})", source)
    version = data.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise ConfigError("schema_version", f"must be {SCHEMA_VERSION}, got {version!r}", source)
    scenario_id = data.get("id")
    if not isinstance(scenario_id, str) or not SCENARIO_ID.match(scenario_id):
        raise ConfigError(
            "id", f"must be a versioned id like 'name-of-it-v1', got {scenario_id!r}", source
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError("description", "must be a string", source)
    tags = data.get("tags", [])
    if not isinstance(tags, list) or not all(isinstance(t, str) for t in tags):
        raise ConfigError("tags", f"must be a list of strings, got {tags!r}", source)
    settings = {name: setting.default for name, setting in SETTINGS.items()}
    for table in TABLES:
        values = data.get(table, {})
        if not isinstance(values, Mapping):
            raise ConfigError(table, f"must be a table, got {values!r}", source)
        for name, value in values.items():
            setting = SETTINGS.get(name)
            if setting is None or setting.table != table:
                allowed = ", ".join(n for n, s in SETTINGS.items() if s.table == table)
                raise ConfigError(f"{table}.{name}", f"unknown key (allowed: {allowed})", source)
            settings[name] = setting.check(name, value, source)
    faults_data = data.get("faults", [])
    if not isinstance(faults_data, list):
        raise ConfigError("faults", "must be an array of tables ([[faults]])", source)
    faults = tuple(parse_fault(f, f"faults[{i}]", source) for i, f in enumerate(faults_data))
    table = data.get("requirements", {})
    user = parse_user_requirements(
        table.get("stl", []) if isinstance(table, Mapping) else [], source
    )
    requirements = _requirements(table, source, settings["profile"] == "insertion", user)
    risks = parse_residual_risks(data.get("residual_risks", []), requirements, source)
    targets, confidence = _claims(data.get("requirements", {}), requirements, source)
    return ScenarioFile(
        scenario_id,
        description,
        settings,
        faults,
        requirements,
        tuple(tags),
        source,
        dict(data),
        risks,
        targets,
        confidence,
        user,
    )


REQUIREMENT_KEYS = ("check", "target", "confidence", "stl")


def _claims(
    table: Mapping[str, Any], requirements: tuple[str, ...], source: str | None
) -> tuple[dict[str, float], float | None]:
    """The ``target`` table and ``confidence`` of ``[requirements]``: each target a
    probability in (0, 1) for a requirement the scenario checks."""
    targets = table.get("target", {})
    if not isinstance(targets, Mapping):
        raise ConfigError(
            "requirements.target",
            f"must be a table of requirement = probability, e.g. {{ RCM-TRUE = 1.0e-3 }}, got "
            f"{targets!r}",
            source,
        )
    checked: dict[str, float] = {}
    for requirement, value in targets.items():
        field_name = f"requirements.target.{requirement}"
        if requirement not in requirements:
            raise ConfigError(
                field_name,
                f"{requirement!r} is not a requirement this scenario checks "
                f"({', '.join(requirements)})",
                source,
            )
        try:
            checked[requirement] = check_target(value, field_name)
        except ValueError as error:
            raise ConfigError(field_name, str(error).split(": ", 1)[1], source) from None
    confidence = table.get("confidence")
    if confidence is not None:
        try:
            confidence = check_confidence(confidence, "requirements.confidence")
        except ValueError as error:
            raise ConfigError(
                "requirements.confidence", str(error).split(": ", 1)[1], source
            ) from None
    return checked, confidence


def _requirements(
    table: object, source: str | None, insertion: bool, user: Mapping[str, StlRequirement]
) -> tuple[str, ...]:
    """The ids ``check`` names (default: the profile's), then the file's own STL requirements
    it does not name (a requirement a file states is always checked)."""
    if not isinstance(table, Mapping):
        raise ConfigError("requirements", "must be a table", source)
    for key in table:
        if key not in REQUIREMENT_KEYS:
            raise ConfigError(
                f"requirements.{key}",
                f"unknown key (allowed: {', '.join(REQUIREMENT_KEYS)})",
                source,
            )
    check = table.get("check", list(INSERTION_REQUIREMENTS if insertion else DEFAULT_REQUIREMENTS))
    if not isinstance(check, list) or not check:
        raise ConfigError("requirements.check", "must be a non-empty list of ids", source)
    for requirement in check:
        if not isinstance(requirement, str) or (
            requirement not in REQUIREMENTS and requirement not in user
        ):
            known = ", ".join((*REQUIREMENTS, *user))
            raise ConfigError(
                "requirements.check",
                f"unknown requirement {requirement!r} (known: {known})",
                source,
            )
    return (*check, *(r for r in user if r not in check))


def declared_claims(scenario: object) -> tuple[Mapping[str, float], float | None]:
    """The targets and confidence a built scenario's file declares (none for the paper's
    scenarios)."""
    file = getattr(scenario, "file", None)
    return dict(getattr(file, "targets", {}) or {}), getattr(file, "confidence", None)
