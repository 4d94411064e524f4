"""The mode and safety-level machines: every command in every state, the abstract graph, docs.

Expectations are this file's own reading of SPEC §5 and the paper's modes (``_expected``), not
the command table read back: a wrong entry in the table fails here, not only in the docs check.
"""

from __future__ import annotations

import itertools
import re
from collections import deque
from pathlib import Path

import pytest

from safety_core.command_table import COMMAND_TABLE, Guard, command_table_markdown
from safety_core.safety_machine import SafetyStateMachine, state_machine_mermaid
from safety_core.safety_states import Command, Mode, SafetyLevel

DOCS = Path(__file__).resolve().parent.parent / "docs" / "state_machine.md"
ALL_FACTS = [
    dict(zip(Guard, values, strict=True))
    for values in itertools.product([False, True], repeat=len(Guard))
]
IDLE, UNCONSTRAINED, RCM, INSERTION = Mode.IDLE, Mode.UNCONSTRAINED, Mode.RCM, Mode.INSERTION
NORMAL, LIMITED, ESTOP = SafetyLevel.NORMAL, SafetyLevel.SPEED_LIMITED, SafetyLevel.ESTOP
MOVING = (NORMAL, LIMITED)

# An abstract state: (mode, level, x_rcm registered).
State = tuple[Mode, SafetyLevel, bool]
INITIAL: State = (IDLE, NORMAL, False)
EVENTS = ("trip", "limit_speed", "restore_speed")


def _expected(
    command: Command, mode: Mode, level: SafetyLevel, registered: bool, facts: dict[Guard, bool]
) -> tuple[Mode, SafetyLevel] | None:
    """Where ``command`` leads from (mode, level, registered) under ``facts``; None: refused.

    SPEC §5: in e-stop only commands that cannot move the needle, and reset, are valid; the
    paper's modes are entered in order (free motion, RCM once the tip is registered at the
    trocar, insertion near the retina); powering down keeps x_rcm, so enabling with the needle
    in the eye resumes RCM motion and free motion needs the needle out of the eye.
    """
    valid = facts[Guard.ENCODERS_VALID]
    if command is Command.ESTOP:
        return mode, ESTOP
    if command is Command.RESET:
        return (mode, NORMAL) if level is ESTOP and facts[Guard.CAUSES_CLEARED] else None
    if command is Command.DISABLE:
        return (IDLE, level) if mode is not IDLE else None
    if command is Command.ENABLE:
        if mode is IDLE and level in MOVING and valid:
            return (RCM if registered else UNCONSTRAINED), level
        return None
    if command is Command.REGISTER:
        if mode is UNCONSTRAINED and level is NORMAL and not registered and valid:
            return RCM, level
        if level is ESTOP and registered and valid and mode is not UNCONSTRAINED:
            return mode, level  # re-registration at the current pose, nothing moves
        return None
    if command is Command.TO_UNCONSTRAINED:
        ok = mode is RCM and level in MOVING and facts[Guard.NEEDLE_OUT_OF_EYE]
        return (UNCONSTRAINED, level) if ok else None
    if command is Command.TO_RCM:
        return (RCM, level) if mode is INSERTION and level in MOVING else None
    if command is Command.TO_INSERTION:
        ok = mode is RCM and level is NORMAL and facts[Guard.TIP_NEAR_RETINA]
        return (INSERTION, level) if ok else None
    if command is Command.REBASELINE:
        ok = mode is IDLE and level is ESTOP and facts[Guard.ENCODERS_READABLE]
        return (mode, level) if ok else None
    raise AssertionError(f"no expectation for {command}")


def _machine_in(mode: Mode, level: SafetyLevel) -> SafetyStateMachine:
    machine = SafetyStateMachine()
    machine.restore(mode, level)
    return machine


@pytest.mark.parametrize("command", list(Command))
@pytest.mark.parametrize("mode", list(Mode))
@pytest.mark.parametrize("level", list(SafetyLevel))
@pytest.mark.parametrize("registered", [False, True])
def test_every_command_does_what_spec_says_in_every_state(
    command: Command, mode: Mode, level: SafetyLevel, registered: bool
) -> None:
    for facts in ALL_FACTS:
        machine = _machine_in(mode, level)
        result = machine.apply(command, facts, registered)
        expected = _expected(command, mode, level, registered, facts)
        assert result.accepted is (expected is not None), (command, mode, level, facts, result)
        if expected is None:
            assert (machine.mode, machine.level) == (mode, level), "a refusal changed the state"
            assert result.reason and "\n" not in result.reason
            assert command.value in result.reason
            continue
        assert (machine.mode, machine.level) == expected


def test_estop_accepts_only_commands_that_cannot_move_the_needle() -> None:
    accepted = {
        command
        for command, mode, registered, facts in itertools.product(
            Command, Mode, [False, True], ALL_FACTS
        )
        if _machine_in(mode, ESTOP).apply(command, facts, registered).accepted
    }
    assert accepted == {
        Command.ESTOP,
        Command.RESET,
        Command.DISABLE,
        Command.REGISTER,
        Command.REBASELINE,
    }


def test_a_refusal_names_the_guard_and_its_explanation() -> None:
    machine = _machine_in(RCM, ESTOP)
    facts = dict.fromkeys(Guard, False)
    result = machine.apply(
        Command.RESET, facts, True, {Guard.CAUSES_CLEARED: "rcm_deviation latched (clears ...)"}
    )
    assert result.reason == (
        "reset refused: guard causes_cleared does not hold: rcm_deviation latched (clears ...)"
    )


def test_estop_latches_against_monitor_events() -> None:
    assert _machine_in(RCM, NORMAL).trip(), "tripping from normal enters the e-stop"
    machine = _machine_in(RCM, ESTOP)
    assert not machine.set_speed_limited(True)
    assert not machine.set_speed_limited(False)
    assert not machine.trip()
    assert machine.level is ESTOP


def _successors(state: State) -> list[tuple[str, State]]:
    """Every state one command (under every guard outcome) or monitor event leads to."""
    mode, level, registered = state
    found = []
    for command in Command:
        for facts in ALL_FACTS:
            machine = _machine_in(mode, level)
            if not machine.apply(command, facts, registered).accepted:
                continue
            now_registered = registered
            if command is Command.REGISTER:
                now_registered = True
            elif command is Command.TO_UNCONSTRAINED:
                now_registered = False
            found.append((command.value, (machine.mode, machine.level, now_registered)))
    for event in EVENTS:
        machine = _machine_in(mode, level)
        if event == "trip":
            machine.trip()
        else:
            machine.set_speed_limited(event == "limit_speed")
        found.append((event, (machine.mode, machine.level, registered)))
    return found


def _explore() -> dict[State, list[tuple[str, State]]]:
    graph: dict[State, list[tuple[str, State]]] = {}
    queue = deque([INITIAL])
    while queue:
        state = queue.popleft()
        if state in graph:
            continue
        graph[state] = _successors(state)
        queue.extend(dest for _, dest in graph[state] if dest not in graph)
    return graph


GRAPH = _explore()


def _documented_reachable() -> set[State]:
    """Parse the 'Reachable states' table of docs/state_machine.md."""
    text = DOCS.read_text(encoding="utf-8")
    section = text.split("## Reachable states", 1)[1].split("##", 1)[0]
    documented: set[State] = set()
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or cells[0] not in {m.value for m in Mode}:
            continue
        mode = Mode(cells[0])
        registered = cells[1] == "registered"
        for level, cell in zip(SafetyLevel, cells[2:5], strict=True):
            if cell == "yes":
                documented.add((mode, level, registered))
    return documented


def test_reachable_set_is_what_the_docs_say() -> None:
    documented = _documented_reachable()
    assert len(documented) == 15
    assert set(GRAPH) == documented


def test_free_motion_is_never_reached_with_the_needle_in_the_eye() -> None:
    for mode, _, registered in GRAPH:
        if mode is UNCONSTRAINED:
            assert not registered
        if mode in (RCM, INSERTION):
            assert registered


def test_estop_is_reachable_from_every_state() -> None:
    for state, edges in GRAPH.items():
        mode, _, registered = state
        assert (mode, ESTOP, registered) in {dest for _, dest in edges}, state


def test_estop_is_left_only_by_reset_and_only_disable_changes_the_mode_in_it() -> None:
    for (mode, level, _), edges in GRAPH.items():
        if level is not ESTOP:
            continue
        for label, (dest_mode, dest_level, _) in edges:
            if dest_level is not ESTOP:
                assert label == "reset"
            if dest_mode is not mode:
                assert (label, dest_mode) == ("disable", IDLE)


def test_insertion_is_never_reached_without_registration() -> None:
    for state, edges in GRAPH.items():
        for label, (mode, _, registered) in edges:
            if mode is INSERTION:
                assert registered, (state, label)
                assert state[0] in (RCM, INSERTION), "insertion only from RCM"


def test_every_state_gets_back_to_idle_even_if_no_guard_ever_holds() -> None:
    """A cause that never clears (a reset always refused) must not trap the robot powered:
    the paths back to idle that need no guard at all (monitor events and guard-free
    commands)."""
    guard_free = {
        c.value for c, rule in COMMAND_TABLE.items() if all(not k.guards for k in rule.clauses)
    }
    can_idle = {s for s in GRAPH if s[0] is IDLE}
    changed = True
    while changed:
        changed = False
        for state, edges in GRAPH.items():
            if state in can_idle:
                continue
            if any(
                (label in guard_free or label in EVENTS) and dest in can_idle
                for label, dest in edges
            ):
                can_idle.add(state)
                changed = True
    assert can_idle == set(GRAPH)


def test_docs_show_the_current_command_table_and_diagrams() -> None:
    text = DOCS.read_text(encoding="utf-8")
    message = "docs/state_machine.md is out of date: run python tools/update_docs.py"
    assert command_table_markdown() in text, message
    for diagram in state_machine_mermaid():
        assert f"```mermaid\n{diagram.rstrip()}\n```" in text, message


def test_mermaid_lists_every_mode_change_spec_allows() -> None:
    mode_diagram, level_diagram = state_machine_mermaid()
    for source, dest, label in (
        ("idle", "unconstrained", "enable"),
        ("idle", "rcm", "enable"),
        ("unconstrained", "rcm", "register"),
        ("rcm", "insertion", "to_insertion"),
        ("insertion", "rcm", "to_rcm"),
        ("rcm", "unconstrained", "to_unconstrained"),
        ("rcm", "idle", "disable"),
        ("insertion", "idle", "disable"),
        ("unconstrained", "idle", "disable"),
    ):
        assert re.search(rf"{source} --> {dest}: {label}\b", mode_diagram), (source, dest)
    assert "estop --> normal: reset_estop" in level_diagram
    assert mode_diagram.startswith("---\ntitle: Mode\n---\nstateDiagram-v2")
