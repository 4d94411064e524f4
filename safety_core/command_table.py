"""The command-validity table: which operator command is valid in which mode and safety level.

This table is data and the single source of truth: the ``transitions`` state machines are built
from it (:mod:`safety_core.safety_machine`), the docs render it (``docs/state_machine.md``), and
the tests check the machine against it. A command outside its listed modes and levels, or whose
guard does not hold, is refused with a reason and changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType

from safety_core.safety_states import Command, Mode, SafetyLevel


class Guard(StrEnum):
    """Facts a command may require, evaluated by the supervisor from the loop's measurements."""

    ENCODERS_VALID = "encoders_valid"
    """Every encoder reading is present, finite, fresh and plausible this loop."""
    TIP_NEAR_RETINA = "tip_near_retina"
    """A fresh OCT reading puts the tip within the insertion distance of the retina (0.5 mm)."""
    NEEDLE_OUT_OF_EYE = "needle_out_of_eye"
    """The tip is back at the trocar entrance (inside by at most the out-of-eye depth)."""
    CAUSES_CLEARED = "causes_cleared"
    """Every e-stop cause other than the operator's has cleared this loop."""


ALL_MODES = frozenset(Mode)
ALL_LEVELS = frozenset(SafetyLevel)
MOVING_LEVELS = frozenset({SafetyLevel.NORMAL, SafetyLevel.SPEED_LIMITED})


@dataclass(frozen=True, kw_only=True, slots=True)
class CommandRule:
    """Where a command is valid, what it requires, and the mode it leads to.

    A command is valid in every (mode, level) of ``modes`` x ``levels``, and also in every mode
    of ``estop_modes`` at the e-stop level (the recovery paths out of a latched stop).
    """

    modes: frozenset[Mode]
    levels: frozenset[SafetyLevel]
    estop_modes: frozenset[Mode] = frozenset()
    guard: Guard | None
    dest_mode: Mode | None
    """The mode the command switches to; None for the safety-level commands."""
    effect: str

    def valid_in(self, mode: Mode, level: SafetyLevel) -> bool:
        return (mode in self.modes and level in self.levels) or (
            level is SafetyLevel.ESTOP and mode in self.estop_modes
        )

    @property
    def source_modes(self) -> frozenset[Mode]:
        return self.modes | self.estop_modes


COMMAND_TABLE: MappingProxyType[Command, CommandRule] = MappingProxyType(
    {
        Command.ENABLE: CommandRule(
            modes=frozenset({Mode.IDLE}),
            levels=MOVING_LEVELS,
            guard=Guard.ENCODERS_VALID,
            dest_mode=Mode.UNCONSTRAINED,
            effect="power the motors; free motion outside the eye",
        ),
        Command.DISABLE: CommandRule(
            modes=frozenset({Mode.UNCONSTRAINED}),
            levels=ALL_LEVELS,
            estop_modes=frozenset({Mode.RCM, Mode.INSERTION}),
            guard=None,
            dest_mode=Mode.IDLE,
            effect="stop commanding the motors (they hold unpowered); in e-stop also from RCM or "
            "insertion: power down for manual withdrawal, x_rcm forgotten, e-stop stays latched",
        ),
        Command.REGISTER: CommandRule(
            modes=frozenset({Mode.UNCONSTRAINED}),
            levels=frozenset({SafetyLevel.NORMAL}),
            guard=Guard.ENCODERS_VALID,
            dest_mode=Mode.RCM,
            effect="register the measured tip as x_rcm with lambda = 1; RCM motion",
        ),
        Command.TO_UNCONSTRAINED: CommandRule(
            modes=frozenset({Mode.RCM}),
            levels=MOVING_LEVELS,
            guard=Guard.NEEDLE_OUT_OF_EYE,
            dest_mode=Mode.UNCONSTRAINED,
            effect="forget x_rcm; free motion",
        ),
        Command.TO_RCM: CommandRule(
            modes=frozenset({Mode.INSERTION}),
            levels=ALL_LEVELS,
            guard=None,
            dest_mode=Mode.RCM,
            effect="leave insertion, keep x_rcm and lambda; RCM motion",
        ),
        Command.TO_INSERTION: CommandRule(
            modes=frozenset({Mode.RCM}),
            levels=frozenset({SafetyLevel.NORMAL}),
            guard=Guard.TIP_NEAR_RETINA,
            dest_mode=Mode.INSERTION,
            effect="latch motors 1-4; only the slider (q5) moves",
        ),
        Command.ESTOP: CommandRule(
            modes=ALL_MODES,
            levels=ALL_LEVELS,
            guard=None,
            dest_mode=None,
            effect="operator emergency stop (latched)",
        ),
        Command.RESET: CommandRule(
            modes=ALL_MODES,
            levels=frozenset({SafetyLevel.ESTOP}),
            guard=Guard.CAUSES_CLEARED,
            dest_mode=None,
            effect="leave the emergency stop once every cause has cleared",
        ),
    }
)


def command_table_markdown() -> str:
    """The table as Markdown, for docs/state_machine.md."""
    mode_order = list(Mode)
    level_order = list(SafetyLevel)
    lines = [
        "| command | valid in modes | valid at levels | guard | leads to | effect |",
        "|---|---|---|---|---|---|",
    ]
    for command, rule in COMMAND_TABLE.items():
        modes = ", ".join(m.value for m in mode_order if m in rule.modes)
        levels = ", ".join(level.value for level in level_order if level in rule.levels)
        if rule.estop_modes:
            extra = ", ".join(m.value for m in mode_order if m in rule.estop_modes)
            modes += f"; {extra}"
            levels += "; estop"
        guard = rule.guard.value if rule.guard else "—"
        dest = rule.dest_mode.value if rule.dest_mode else "(safety level)"
        lines.append(
            f"| `{command.value}` | {modes} | {levels} | {guard} | {dest} | {rule.effect} |"
        )
    return "\n".join(lines)
