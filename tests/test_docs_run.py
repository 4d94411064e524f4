"""Every command block of README.md and docs/*.md runs as written, in order, in a fresh clone.

A runnable block is fenced as ``sh``; a synopsis (``[--option]``) is fenced as ``text`` and not
run; a block after ``<!-- docs-test: skip (reason) -->`` is not run, for the reason given (the
mutation run takes hours). Each command line (``\\`` continues it) runs in one fresh clone of
the repository, README first, then docs/ in name order, so a command may use what an earlier
one wrote, as a reader following the docs would. A command must exit 0, or the code its comment
names (``# ... exit 1``). ``python -m pip install ... && X`` runs only X: the package is already
installed in this environment, and reinstalling it from a temporary clone would point the
environment at a directory about to be deleted (``.ci/run`` runs the install itself, and the
README's test command, which this test leaves to it). A command
ending in ``&`` starts a background process, stopped when its block ends.

Run with ``-s`` it prints each command's wall time, to keep the documents' timings true.
Slow (about 10 minutes on two cores): deselected by default, run with
``python -m pytest -m slow tests/test_docs_run.py``.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FENCE = re.compile(r"^```(\w*)\s*$")
SKIP = re.compile(r"<!-- docs-test: skip \((.+)\) -->")
INSTALL = re.compile(r"^python -m pip install [^&]*&&\s*")
EXPECTED_EXIT = re.compile(r"#.*\bexits? (\d)\b")
CHECKED_BY_CI = "python -m pytest"
"""The README's test command: ``.ci/run`` runs it (install included) on a clean clone."""
DOCUMENTS = ("README.md", *sorted(p.relative_to(ROOT).as_posix() for p in ROOT.glob("docs/*.md")))


def command_blocks(text: str) -> list[tuple[int, list[str]]]:
    """The ``sh`` blocks of a Markdown text not marked skip: (first line number, commands)."""
    blocks, lines = [], text.split("\n")
    index, skip = 0, False
    while index < len(lines):
        if SKIP.search(lines[index]):
            skip = True
        opening = FENCE.match(lines[index])
        if opening and opening.group(1):
            end = next(j for j in range(index + 1, len(lines)) if lines[j].startswith("```"))
            if opening.group(1) == "sh" and not skip:
                blocks.append((index + 1, _commands(lines[index + 1 : end])))
            skip = False
            index = end
        index += 1
    return blocks


def _commands(lines: list[str]) -> list[str]:
    commands, current = [], ""
    for line in lines:
        current += line.strip() if current else line.rstrip()
        if current.endswith("\\"):
            current = current[:-1].rstrip() + " "
            continue
        if current.strip():
            commands.append(current.strip())
        current = ""
    return commands


def test_blocks_are_found_and_synopses_skipped() -> None:
    text = (
        "```sh\nrcm-bench run --runs 2 \\\n    --out x   # two runs\n```\n"
        "```text\nrcm-bench report DIR [--out OUTDIR]\n```\n"
        "<!-- docs-test: skip (hours) -->\n```sh\nmutmut run\n```\n"
    )
    assert command_blocks(text) == [(1, ["rcm-bench run --runs 2 --out x   # two runs"])]
    assert EXPECTED_EXIT.search("rcm-bench compare a --baseline b  # the gate: exit 1").group(1)


@pytest.mark.slow
def test_every_documented_command_runs_as_written(tmp_path: Path) -> None:
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    failures = []
    for document in DOCUMENTS:
        for line, commands in command_blocks((clone / document).read_text(encoding="utf-8")):
            background: list[subprocess.Popen] = []
            try:
                for command in commands:
                    failure = _run(command, clone, background)
                    if failure:
                        failures.append(f"{document}:{line}: {command}\n{failure}")
                        break
            finally:
                for process in background:
                    process.send_signal(signal.SIGTERM)
                    try:
                        process.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        process.kill()
    # What the commands wrote lands in folders git ignores (runs/), never among the sources.
    stray = subprocess.run(
        ["git", "status", "--porcelain"], cwd=clone, capture_output=True, text=True, check=True
    ).stdout
    shutil.rmtree(clone, ignore_errors=True)
    assert not failures, "\n\n".join(failures)
    assert not stray, f"documented commands left files git does not ignore:\n{stray}"


def _run(command: str, cwd: Path, background: list[subprocess.Popen]) -> str | None:
    runnable = INSTALL.sub("", command)
    if runnable.startswith(CHECKED_BY_CI):
        return None
    expected = EXPECTED_EXIT.search(command)
    code = int(expected.group(1)) if expected else 0
    if runnable.rstrip().endswith("&"):
        background.append(
            subprocess.Popen(
                ["bash", "-c", runnable.rstrip().rstrip("&")],
                cwd=cwd,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        time.sleep(1)
        return None
    started = time.perf_counter()
    done = subprocess.run(
        ["bash", "-c", runnable], cwd=cwd, capture_output=True, text=True, timeout=3600
    )
    print(f"{time.perf_counter() - started:7.1f} s  {runnable}")  # shown with -s: the timings
    if done.returncode == code:
        return None
    return f"exit {done.returncode}, expected {code}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
