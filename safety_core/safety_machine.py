"""The mode and safety-level state machines, built once with ``transitions``.

Two machines: the *mode* machine (idle, unconstrained, RCM, insertion), whose transitions are
generated from :data:`safety_core.command_table.COMMAND_TABLE`, and the *safety-level* machine
(normal, speed-limited, latched e-stop). :class:`SafetyStateMachine` checks each command against
the table (the clause for this mode, level and registration, and its guards) before firing
anything, so a refused command changes nothing and says why. Transitions fire only on change;
reading the state is an attribute access.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from transitions import Machine

from safety_core.command_table import COMMAND_TABLE, Guard, LevelEffect
from safety_core.safety_states import Command, Mode, SafetyLevel

LOGGER = logging.getLogger(__name__)

LEVEL_TRIP = "trip"
LEVEL_RESET = "reset_estop"
LEVEL_LIMIT = "limit_speed"
LEVEL_RESTORE = "restore_speed"

LEVEL_TRANSITIONS: tuple[dict[str, Any], ...] = (
    {
        "trigger": LEVEL_TRIP,
        "source": [SafetyLevel.NORMAL.value, SafetyLevel.SPEED_LIMITED.value],
        "dest": SafetyLevel.ESTOP.value,
    },
    {"trigger": LEVEL_RESET, "source": SafetyLevel.ESTOP.value, "dest": SafetyLevel.NORMAL.value},
    {
        "trigger": LEVEL_LIMIT,
        "source": SafetyLevel.NORMAL.value,
        "dest": SafetyLevel.SPEED_LIMITED.value,
    },
    {
        "trigger": LEVEL_RESTORE,
        "source": SafetyLevel.SPEED_LIMITED.value,
        "dest": SafetyLevel.NORMAL.value,
    },
)


def mode_transitions() -> tuple[dict[str, Any], ...]:
    """The mode machine's transitions, one per mode-changing clause of the table. A command
    with clauses for a registered and an unregistered x_rcm (``enable``) gets a condition on
    each, so the machine itself picks the clause's destination."""
    order = list(Mode)
    transitions = []
    for command, rule in COMMAND_TABLE.items():
        for clause in rule.clauses:
            if clause.dest_mode is None:
                continue
            transition: dict[str, Any] = {
                "trigger": command.value,
                "source": [m.value for m in order if m in clause.modes],
                "dest": clause.dest_mode.value,
            }
            if clause.registered is not None:
                transition["conditions"] = (
                    "x_rcm_registered" if clause.registered else "x_rcm_unregistered"
                )
            transitions.append(transition)
    return tuple(transitions)


@dataclass(frozen=True, slots=True)
class CommandResult:
    """Whether a command was accepted, and if not, why (one line)."""

    command: Command | None
    """None when the request named no known command."""
    accepted: bool
    reason: str


class _ModeState:
    """The model the mode machine writes its state into (and binds its triggers to)."""

    mode: str
    registered = False
    """Whether x_rcm is registered, for the transitions' conditions (set before each fire)."""

    def x_rcm_registered(self) -> bool:
        return self.registered

    def x_rcm_unregistered(self) -> bool:
        return not self.registered


class _LevelState:
    """The model the safety-level machine writes its state into."""

    level: str


def _build(mode_model: object, level_model: object) -> tuple[Machine, Machine]:
    mode_machine = Machine(
        model=mode_model,
        states=[m.value for m in Mode],
        transitions=list(mode_transitions()),
        initial=Mode.IDLE.value,
        auto_transitions=False,
        model_attribute="mode",
    )
    level_machine = Machine(
        model=level_model,
        states=[s.value for s in SafetyLevel],
        transitions=list(LEVEL_TRANSITIONS),
        initial=SafetyLevel.NORMAL.value,
        auto_transitions=False,
        model_attribute="level",
    )
    return mode_machine, level_machine


_MODES = {mode.value: mode for mode in Mode}
_LEVELS = {level.value: level for level in SafetyLevel}
"""The machines' state names to their enums (a lookup: the loop asks several times a loop)."""


class SafetyStateMachine:
    """Mode and safety level, changed only through table-checked commands and monitor events."""

    __slots__ = ("_level", "_level_machine", "_mode", "_mode_machine")

    def __init__(self) -> None:
        self._mode = _ModeState()
        self._level = _LevelState()
        self._mode_machine, self._level_machine = _build(self._mode, self._level)

    @property
    def mode(self) -> Mode:
        return _MODES[self._mode.mode]

    @property
    def level(self) -> SafetyLevel:
        return _LEVELS[self._level.level]

    def check(
        self,
        command: Command,
        facts: Mapping[Guard, bool],
        registered: bool = False,
        explanations: Mapping[Guard, str] | None = None,
    ) -> CommandResult:
        """Whether ``command`` would be accepted now (x_rcm ``registered`` or not), without
        changing anything. ``explanations`` say why a guard does not hold, for the reason."""
        rule = COMMAND_TABLE[command]
        mode, level = self.mode, self.level
        clause = rule.clause_for(mode, level, registered)
        if clause is None:
            where = " or ".join(c.where() for c in rule.clauses)
            state = f"{mode.value} at {level.value}"
            if any(c.registered is not None for c in rule.clauses):
                state += " with x_rcm registered" if registered else " without x_rcm"
            return CommandResult(
                command, False, f"{command.value} is valid only in {where}, not in {state}"
            )
        for guard in clause.guards:
            if not facts.get(guard, False):
                why = (explanations or {}).get(guard)
                reason = f"{command.value} refused: guard {guard.value} does not hold"
                return CommandResult(command, False, f"{reason}: {why}" if why else reason)
        return CommandResult(command, True, "accepted")

    def apply(
        self,
        command: Command,
        facts: Mapping[Guard, bool],
        registered: bool = False,
        explanations: Mapping[Guard, str] | None = None,
    ) -> CommandResult:
        """Apply ``command`` if a clause of the table allows it in the current state and its
        guards hold."""
        result = self.check(command, facts, registered, explanations)
        if not result.accepted:
            return result
        rule = COMMAND_TABLE[command]
        clause = rule.clause_for(self.mode, self.level, registered)
        if clause is not None and clause.dest_mode is not None:
            self._mode.registered = registered
            getattr(self._mode, command.value)()
        elif rule.level_effect is LevelEffect.TRIP:
            self.trip()
        elif rule.level_effect is LevelEffect.RESET:
            getattr(self._level, LEVEL_RESET)()
        LOGGER.info(
            "command %s accepted: mode %s, level %s",
            command.value,
            self._mode.mode,
            self._level.level,
        )
        return result

    def trip(self) -> bool:
        """Enter the latched emergency stop; False if already there."""
        if self._level.level == SafetyLevel.ESTOP.value:
            return False
        getattr(self._level, LEVEL_TRIP)()
        return True

    def set_speed_limited(self, limited: bool) -> bool:
        """Follow the Vmax reset between normal and speed-limited; never leaves the e-stop."""
        level = self._level.level
        if limited and level == SafetyLevel.NORMAL.value:
            getattr(self._level, LEVEL_LIMIT)()
            return True
        if not limited and level == SafetyLevel.SPEED_LIMITED.value:
            getattr(self._level, LEVEL_RESTORE)()
            return True
        return False

    def restore(self, mode: Mode, level: SafetyLevel) -> None:
        """Put the machine in a given state (for replays and the exhaustive graph check)."""
        self._mode_machine.set_state(mode.value, model=self._mode)
        self._level_machine.set_state(level.value, model=self._level)


def state_machine_mermaid() -> tuple[str, str]:
    """The mode and the safety-level machines as Mermaid ``stateDiagram-v2`` text, each in its
    initial state."""
    from transitions.extensions import GraphMachine

    diagrams = []
    for title, states, transitions, initial, attribute, model in (
        (
            "Mode",
            [m.value for m in Mode],
            list(mode_transitions()),
            Mode.IDLE.value,
            "mode",
            _ModeState(),
        ),
        (
            "Safety level",
            [s.value for s in SafetyLevel],
            list(LEVEL_TRANSITIONS),
            SafetyLevel.NORMAL.value,
            "level",
            _LevelState(),
        ),
    ):
        GraphMachine(
            model=model,
            states=states,
            transitions=transitions,
            initial=initial,
            auto_transitions=False,
            model_attribute=attribute,
            graph_engine="mermaid",
            title=title,
        )
        text = model.get_graph().draw(None)  # type: ignore[attr-defined]
        diagrams.append(_normalise_mermaid(text, title))
    return diagrams[0], diagrams[1]


def _normalise_mermaid(text: str, title: str) -> str:
    """Mermaid's documented syntax: a ``title:`` front matter key and lowercase ``class``."""
    lines = [line.rstrip() for line in text.splitlines()]
    if lines[:3] == ["---", title, "---"]:
        lines[1] = f"title: {title}"
    lines = [("  class " + line[8:]) if line.startswith("  Class ") else line for line in lines]
    return "\n".join(lines) + "\n"
