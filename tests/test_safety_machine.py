"""The mode and safety-level machines: the command table, the exhaustive abstract graph, docs."""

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

# An abstract state: (mode, level, x_rcm registered).
State = tuple[Mode, SafetyLevel, bool]
INITIAL: State = (Mode.IDLE, SafetyLevel.NORMAL, False)
EVENTS = ("trip", "limit_speed", "restore_speed")


def _machine_in(mode: Mode, level: SafetyLevel) -> SafetyStateMachine:
    machine = SafetyStateMachine()
    machine.restore(mode, level)
    return machine


@pytest.mark.parametrize("command", list(Command))
@pytest.mark.parametrize("mode", list(Mode))
@pytest.mark.parametrize("level", list(SafetyLevel))
def test_every_command_obeys_the_table_in_every_state(
    command: Command, mode: Mode, level: SafetyLevel
) -> None:
    rule = COMMAND_TABLE[command]
    for facts in ALL_FACTS:
        machine = _machine_in(mode, level)
        result = machine.apply(command, facts)
        guard_ok = rule.guard is None or facts[rule.guard]
        expected = rule.valid_in(mode, level) and guard_ok
        assert result.accepted is expected, (command, mode, level, facts, result.reason)
        if not expected:
            assert (machine.mode, machine.level) == (mode, level), "a refusal changed the state"
            assert result.reason and "\n" not in result.reason
            assert command.value in result.reason
            continue
        if rule.dest_mode is not None:
            assert machine.mode is rule.dest_mode
            assert machine.level is level
        elif command is Command.ESTOP:
            assert (machine.mode, machine.level) == (mode, SafetyLevel.ESTOP)
        elif command is Command.RESET:
            assert (machine.mode, machine.level) == (mode, SafetyLevel.NORMAL)


def test_estop_latches_against_monitor_events() -> None:
    machine = _machine_in(Mode.RCM, SafetyLevel.ESTOP)
    assert not machine.set_speed_limited(True)
    assert not machine.set_speed_limited(False)
    assert not machine.trip()
    assert machine.level is SafetyLevel.ESTOP


def _successors(state: State) -> list[tuple[str, State]]:
    """Every state one command (under every guard outcome) or monitor event leads to."""
    mode, level, registered = state
    found = []
    for command in Command:
        for facts in ALL_FACTS:
            machine = _machine_in(mode, level)
            if not machine.apply(command, facts).accepted:
                continue
            now_registered = registered
            if command is Command.REGISTER:
                now_registered = True
            elif command in (Command.TO_UNCONSTRAINED, Command.DISABLE):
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
        registered = cells[4] == "yes"
        for level, cell in zip(SafetyLevel, cells[1:4], strict=True):
            if cell == "yes":
                documented.add((mode, level, registered))
    return documented


def test_reachable_set_is_what_the_docs_say() -> None:
    documented = _documented_reachable()
    assert len(documented) == 12
    assert set(GRAPH) == documented


def test_estop_is_reachable_from_every_state() -> None:
    for state, edges in GRAPH.items():
        mode, _, registered = state
        assert (mode, SafetyLevel.ESTOP, registered) in {dest for _, dest in edges}, state


def test_insertion_is_never_reached_without_registration() -> None:
    for state, edges in GRAPH.items():
        for label, (mode, _, registered) in edges:
            if mode is Mode.INSERTION:
                assert registered, (state, label)
                assert state[0] in (Mode.RCM, Mode.INSERTION), "insertion only from RCM"


def test_every_state_can_get_back_to_idle() -> None:
    can_idle = {s for s in GRAPH if s[0] is Mode.IDLE}
    changed = True
    while changed:
        changed = False
        for state, edges in GRAPH.items():
            if state not in can_idle and any(dest in can_idle for _, dest in edges):
                can_idle.add(state)
                changed = True
    assert can_idle == set(GRAPH)


def test_every_state_gets_back_to_idle_even_if_no_guard_ever_holds() -> None:
    """Causes that never clear (a reset always refused) must not trap the robot: the paths
    back to idle that need no guard at all (monitor events and guard-free commands)."""
    guard_free = {c.value for c, rule in COMMAND_TABLE.items() if rule.guard is None}
    can_idle = {s for s in GRAPH if s[0] is Mode.IDLE}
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


def test_mermaid_lists_every_transition_of_the_table() -> None:
    mode_diagram, level_diagram = state_machine_mermaid()
    for command, rule in COMMAND_TABLE.items():
        if rule.dest_mode is None:
            continue
        for source in rule.modes:
            assert re.search(
                rf"{source.value} --> {rule.dest_mode.value}: {command.value}\b", mode_diagram
            )
    assert "estop --> normal: reset_estop" in level_diagram
    assert mode_diagram.startswith("---\ntitle: Mode\n---\nstateDiagram-v2")
