"""The rcm-bench command line as a user runs it: help, the pivot job, one-line bad-input errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fault_scenarios.cli import main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fault_scenarios.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_console_script_help_works() -> None:
    executable = shutil.which("rcm-bench")
    if executable is None:
        pytest.skip("rcm-bench is not installed on PATH (pip install -e . installs it)")
    done = subprocess.run([executable, "--help"], capture_output=True, text=True, check=False)
    assert done.returncode == 0
    assert "pivot" in done.stdout


def test_pivot_prints_worst_deviation_for_the_paper_lambdas() -> None:
    done = _run("pivot")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith(("proposed", "reference"))]
    assert len(rows) == 6
    assert all(" yes " in row for row in rows)
    assert "worst RCM deviation:" in done.stdout
    assert done.stderr == ""


def test_pivot_json_is_one_object_with_every_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pivot", "--json", "--method", "proposed", "--lambda", "0.7"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["passed"] is True
    (run,) = payload["results"]
    assert run["spec"]["lambda_ratio"] == 0.7
    assert run["completed"] is True
    assert run["worst_rcm_error_mid_m"] <= 1e-6


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("pivot", "--lambda", "1.5"), "lambda: must be in [0.05, 1.0]"),
        (("pivot", "--method", "fastest"), "invalid choice: 'fastest'"),
        (("pivot", "--speed-deg-s", "fast"), "invalid float value: 'fast'"),
        (("pivot", "--robot", "/nonexistent/robot.toml"), "/nonexistent/robot.toml"),
        (("launch",), "invalid choice: 'launch'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: tuple[str, ...], needle: str) -> None:
    done = _run(*args)
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert needle in lines[0]
    assert "Traceback" not in done.stderr


def test_bad_robot_file_names_file_and_field(tmp_path: Path) -> None:
    robot = tmp_path / "robot.toml"
    robot.write_text("schema_version = 1\nname = 'x'\nspeed = 3\n")
    done = _run("pivot", "--robot", str(robot))
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"rcm-bench pivot: error: {robot}: speed: unknown key (allowed: schema_version, name, "
        "transmission, needle, home, joints, motors)"
    )
