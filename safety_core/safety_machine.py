"""The mode and safety-level state machines, built once with ``transitions``.

Two machines share one model object: the *mode* machine (idle, unconstrained, RCM, insertion),
whose transitions are generated from :data:`safety_core.command_table.COMMAND_TABLE`, and the
*safety-level* machine (normal, speed-limited, latched e-stop). :class:`SafetyStateMachine`
checks each command against the table (modes, levels, guard) before firing anything, so a refused
command changes nothing and says why. Transitions fire only on change; reading the state is an
attribute access.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from transitions import Machine

from safety_core.command_table import COMMAND_TABLE, Guard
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
    """The mode machine's transitions, one per mode-changing command of the table."""
    order = list(Mode)
    return tuple(
        {
            "trigger": command.value,
            "source": [m.value for m in order if m in rule.modes],
            "dest": rule.dest_mode.value,
        }
        for command, rule in COMMAND_TABLE.items()
        if rule.dest_mode is not None
    )


@dataclass(frozen=True, slots=True)
class CommandResult:
    """Whether a command was accepted, and if not, why (one line)."""

    command: Command
    accepted: bool
    reason: str


class _States:
    """The model both ``transitions`` machines write their state into."""

    mode: str
    level: str


def _build(model: object) -> tuple[Machine, Machine]:
    mode_machine = Machine(
        model=model,
        states=[m.value for m in Mode],
        transitions=list(mode_transitions()),
        initial=Mode.IDLE.value,
        auto_transitions=False,
        model_attribute="mode",
    )
    level_machine = Machine(
        model=model,
        states=[s.value for s in SafetyLevel],
        transitions=list(LEVEL_TRANSITIONS),
        initial=SafetyLevel.NORMAL.value,
        auto_transitions=False,
        model_attribute="level",
    )
    return mode_machine, level_machine


class SafetyStateMachine:
    """Mode and safety level, changed only through table-checked commands and monitor events."""

    __slots__ = ("_level_machine", "_mode_machine", "_states")

    def __init__(self) -> None:
        self._states = _States()
        self._mode_machine, self._level_machine = _build(self._states)

    @property
    def mode(self) -> Mode:
        return Mode(self._states.mode)

    @property
    def level(self) -> SafetyLevel:
        return SafetyLevel(self._states.level)

    def check(self, command: Command, facts: Mapping[Guard, bool]) -> CommandResult:
        """Whether ``command`` would be accepted now, without changing anything."""
        rule = COMMAND_TABLE[command]
        mode, level = self.mode, self.level
        if mode not in rule.modes:
            valid = ", ".join(m.value for m in Mode if m in rule.modes)
            return CommandResult(
                command, False, f"{command.value} is valid only in mode {valid}, not {mode.value}"
            )
        if level not in rule.levels:
            valid = ", ".join(s.value for s in SafetyLevel if s in rule.levels)
            return CommandResult(
                command, False, f"{command.value} is valid only at level {valid}, not {level.value}"
            )
        if rule.guard is not None and not facts.get(rule.guard, False):
            return CommandResult(
                command, False, f"{command.value} refused: guard {rule.guard.value} does not hold"
            )
        return CommandResult(command, True, "accepted")

    def apply(self, command: Command, facts: Mapping[Guard, bool]) -> CommandResult:
        """Apply ``command`` if the table allows it in the current state and its guard holds."""
        result = self.check(command, facts)
        if not result.accepted:
            return result
        rule = COMMAND_TABLE[command]
        if rule.dest_mode is not None:
            getattr(self._states, command.value)()
        elif command is Command.ESTOP:
            self.trip()
        elif command is Command.RESET:
            getattr(self._states, LEVEL_RESET)()
        LOGGER.info(
            "command %s accepted: mode %s, level %s",
            command.value,
            self._states.mode,
            self._states.level,
        )
        return result

    def trip(self) -> bool:
        """Enter the latched emergency stop; False if already there."""
        if self._states.level == SafetyLevel.ESTOP.value:
            return False
        getattr(self._states, LEVEL_TRIP)()
        return True

    def set_speed_limited(self, limited: bool) -> bool:
        """Follow the Vmax reset between normal and speed-limited; never leaves the e-stop."""
        level = self._states.level
        if limited and level == SafetyLevel.NORMAL.value:
            getattr(self._states, LEVEL_LIMIT)()
            return True
        if not limited and level == SafetyLevel.SPEED_LIMITED.value:
            getattr(self._states, LEVEL_RESTORE)()
            return True
        return False

    def restore(self, mode: Mode, level: SafetyLevel) -> None:
        """Put the machine in a given state (for replays and the exhaustive graph check)."""
        self._mode_machine.set_state(mode.value, model=self._states)
        self._level_machine.set_state(level.value, model=self._states)


def state_machine_mermaid() -> str:
    """Both machines as Mermaid ``stateDiagram-v2`` text, in their initial states."""
    from transitions.extensions import GraphMachine

    diagrams = []
    for title, states, transitions, initial, attribute in (
        ("Mode", [m.value for m in Mode], list(mode_transitions()), Mode.IDLE.value, "mode"),
        (
            "Safety level",
            [s.value for s in SafetyLevel],
            list(LEVEL_TRANSITIONS),
            SafetyLevel.NORMAL.value,
            "level",
        ),
    ):
        model = _States()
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
        diagrams.append(model.get_graph().draw(None))  # type: ignore[attr-defined]
    return "\n".join(diagrams)
