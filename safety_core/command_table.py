"""The command-validity table: which operator command is valid in which state, and what it does.

This table is data and the single source of truth: the ``transitions`` state machines are built
from it (:mod:`safety_core.safety_machine`), the docs render it (``docs/state_machine.md``), and
the tests check the machine against their own reading of SPEC §5. A state is the mode, the
safety level and whether an incision point ``x_rcm`` is registered (the needle may be in the
eye). A command is valid where one of its clauses matches the state and that clause's guards
hold; the clause says where the command leads. A command valid nowhere, or whose guard does not
hold, is refused with a reason and changes nothing.

In e-stop only commands that cannot move the needle are valid (SPEC §5): ``estop``, ``reset``,
``disable`` (power down, x_rcm and every latched cause kept), re-``register`` at the current
pose, and ``rebaseline`` of the encoders in idle. No command clears a latched cause: each
cause clears only when the condition the safety core measures for it holds
(:mod:`safety_core.cause_clearing`), and ``reset`` waits for that.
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
    ENCODERS_READABLE = "encoders_readable"
    """Every encoder reading is present, finite, fresh and within its motor's stroke (what a
    new baseline needs; plausibility against the old baseline is what it replaces)."""
    TIP_NEAR_RETINA = "tip_near_retina"
    """A fresh, confirmed OCT estimate from at least two agreeing volumes puts the tip within
    the insertion distance of the retina (0.5 mm) and not past the hard limit."""
    NEEDLE_OUT_OF_EYE = "needle_out_of_eye"
    """The measured tip is back at the trocar entrance (at most 50 um past x_rcm along the
    needle)."""
    CAUSES_CLEARED = "causes_cleared"
    """Every latched e-stop cause's clearing condition holds this loop."""


ALL_MODES = frozenset(Mode)
ALL_LEVELS = frozenset(SafetyLevel)
MOVING_LEVELS = frozenset({SafetyLevel.NORMAL, SafetyLevel.SPEED_LIMITED})
ESTOP_ONLY = frozenset({SafetyLevel.ESTOP})


class LevelEffect(StrEnum):
    """What a safety-level command does to the level."""

    TRIP = "trip"
    RESET = "reset"


@dataclass(frozen=True, kw_only=True, slots=True)
class Clause:
    """One way a command is valid: in these modes and levels, with x_rcm registered or not
    (None: either), when these guards hold; it leads to ``dest_mode`` (None: the mode stays)."""

    modes: frozenset[Mode]
    levels: frozenset[SafetyLevel]
    registered: bool | None = None
    guards: tuple[Guard, ...] = ()
    dest_mode: Mode | None = None
    effect: str

    def matches(self, mode: Mode, level: SafetyLevel, registered: bool) -> bool:
        return (
            mode in self.modes
            and level in self.levels
            and (self.registered is None or self.registered is registered)
        )

    def where(self) -> str:
        """Where the clause applies, in words (for refusals and the docs)."""
        modes = ", ".join(m.value for m in Mode if m in self.modes)
        levels = ", ".join(s.value for s in SafetyLevel if s in self.levels)
        text = f"{modes} at {levels}"
        if self.registered is not None:
            text += " with x_rcm registered" if self.registered else " without x_rcm"
        return text


@dataclass(frozen=True, kw_only=True, slots=True)
class CommandRule:
    clauses: tuple[Clause, ...]
    level_effect: LevelEffect | None = None

    def clause_for(self, mode: Mode, level: SafetyLevel, registered: bool) -> Clause | None:
        """The clause that applies in this state (clauses never overlap)."""
        for clause in self.clauses:
            if clause.matches(mode, level, registered):
                return clause
        return None

    @property
    def source_modes(self) -> frozenset[Mode]:
        return frozenset().union(*(c.modes for c in self.clauses))


_ENABLE_EFFECT = "power the motors; free motion outside the eye"
COMMAND_TABLE: MappingProxyType[Command, CommandRule] = MappingProxyType(
    {
        Command.ENABLE: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.IDLE}),
                    levels=MOVING_LEVELS,
                    registered=False,
                    guards=(Guard.ENCODERS_VALID,),
                    dest_mode=Mode.UNCONSTRAINED,
                    effect=_ENABLE_EFFECT,
                ),
                Clause(
                    modes=frozenset({Mode.IDLE}),
                    levels=MOVING_LEVELS,
                    registered=True,
                    guards=(Guard.ENCODERS_VALID,),
                    dest_mode=Mode.RCM,
                    effect="power the motors with the needle in the eye: RCM motion about the "
                    "registered x_rcm",
                ),
            )
        ),
        Command.DISABLE: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.UNCONSTRAINED, Mode.RCM, Mode.INSERTION}),
                    levels=ALL_LEVELS,
                    dest_mode=Mode.IDLE,
                    effect="stop commanding the motors (they hold unpowered); x_rcm and every "
                    "latched cause are kept",
                ),
            )
        ),
        Command.REGISTER: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.UNCONSTRAINED}),
                    levels=frozenset({SafetyLevel.NORMAL}),
                    registered=False,
                    guards=(Guard.ENCODERS_VALID,),
                    dest_mode=Mode.RCM,
                    effect="register the measured tip as x_rcm with lambda = 1; RCM motion",
                ),
                Clause(
                    modes=frozenset({Mode.IDLE, Mode.RCM, Mode.INSERTION}),
                    levels=ESTOP_ONLY,
                    registered=True,
                    guards=(Guard.ENCODERS_VALID,),
                    effect="re-register x_rcm at the needle's current pose (lambda kept); "
                    "clears rcm_deviation",
                ),
            )
        ),
        Command.TO_UNCONSTRAINED: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.RCM}),
                    levels=MOVING_LEVELS,
                    guards=(Guard.NEEDLE_OUT_OF_EYE,),
                    dest_mode=Mode.UNCONSTRAINED,
                    effect="forget x_rcm; free motion",
                ),
            )
        ),
        Command.TO_RCM: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.INSERTION}),
                    levels=MOVING_LEVELS,
                    dest_mode=Mode.RCM,
                    effect="leave insertion, keep x_rcm and lambda; RCM motion",
                ),
            )
        ),
        Command.TO_INSERTION: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.RCM}),
                    levels=frozenset({SafetyLevel.NORMAL}),
                    guards=(Guard.TIP_NEAR_RETINA,),
                    dest_mode=Mode.INSERTION,
                    effect="latch motors 1-4; only the slider (q5) moves",
                ),
            )
        ),
        Command.ESTOP: CommandRule(
            clauses=(
                Clause(
                    modes=ALL_MODES,
                    levels=ALL_LEVELS,
                    effect="operator emergency stop (latched)",
                ),
            ),
            level_effect=LevelEffect.TRIP,
        ),
        Command.RESET: CommandRule(
            clauses=(
                Clause(
                    modes=ALL_MODES,
                    levels=ESTOP_ONLY,
                    guards=(Guard.CAUSES_CLEARED,),
                    effect="leave the emergency stop once every latched cause has cleared",
                ),
            ),
            level_effect=LevelEffect.RESET,
        ),
        Command.REBASELINE: CommandRule(
            clauses=(
                Clause(
                    modes=frozenset({Mode.IDLE}),
                    levels=ESTOP_ONLY,
                    guards=(Guard.ENCODERS_READABLE,),
                    effect="take every encoder's current reading as its baseline (motors "
                    "unpowered); the encoder causes clear once the readings stay steady",
                ),
            )
        ),
    }
)


def command_table_markdown() -> str:
    """The table as Markdown, for docs/state_machine.md: one row per clause."""
    lines = [
        "| command | valid in modes | at levels | x_rcm | guard | leads to | effect |",
        "|---|---|---|---|---|---|---|",
    ]
    for command, rule in COMMAND_TABLE.items():
        for clause in rule.clauses:
            modes = ", ".join(m.value for m in Mode if m in clause.modes)
            levels = ", ".join(s.value for s in SafetyLevel if s in clause.levels)
            registered = {None: "either", True: "registered", False: "none"}[clause.registered]
            guards = ", ".join(g.value for g in clause.guards) or "—"
            if clause.dest_mode is not None:
                dest = clause.dest_mode.value
            elif rule.level_effect is not None:
                dest = f"(level: {rule.level_effect.value})"
            else:
                dest = "(mode unchanged)"
            lines.append(
                f"| `{command.value}` | {modes} | {levels} | {registered} | {guards} | {dest} "
                f"| {clause.effect} |"
            )
    return "\n".join(lines)
