"""Every exit path of the command line keeps what is finished, through the real CLI.

Subprocesses and signals: SIGTERM or SIGHUP to a campaign with two workers behaves as Ctrl-C
(workers stopped and reaped, a message, the finished runs stored, a summary marked incomplete that
``report`` and ``--resume`` accept); an unwritable path is one line and exit 2; a corrupt,
foreign or newer store is exit 2 for every command that reads it; a directory of other files
is refused untouched; readers leave no SQLite side files; progress in a pipe is plain lines.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from reports.campaign_results import STORE_VERSION
from tests.store_versions import as_version_3

CLI = [sys.executable, "-m", "fault_scenarios.cli"]


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("campaign") / "pivot"
    done = _cli("run", "paper-pivot-v1", "--runs", "2", "--out", str(directory))
    assert done.returncode == 0, done.stderr
    return directory


def test_version_names_the_package() -> None:
    done = _cli("--version")
    assert done.returncode == 0 and done.stdout.startswith("rcm-bench ")


def _children(pid: int) -> set[int]:
    listed = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return {int(p) for p in listed.stdout.split()}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return status.exists() and status.read_text().split()[2] != "Z"


@pytest.mark.parametrize("signal_number", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
def test_a_signal_stops_a_two_worker_campaign_and_keeps_its_runs(
    signal_number: int, tmp_path: Path
) -> None:
    name = signal.Signals(signal_number).name
    out = tmp_path / "stall"
    argv = [*CLI, "run", "motor-stall-v1", "--runs", "60", "--workers", "2", "--out", str(out)]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    database = out / "campaign.sqlite"
    deadline = time.monotonic() + 300
    stored, workers = 0, set()
    while time.monotonic() < deadline and stored < 2:
        time.sleep(0.5)
        workers |= _children(process.pid)
        if database.exists():
            try:
                with sqlite3.connect(f"file:{database}?mode=ro", uri=True) as connection:
                    stored = connection.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            except sqlite3.Error:
                stored = 0
    assert stored >= 2, "the campaign never stored a run"
    process.send_signal(signal_number)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 128 + signal_number
    assert f"interrupted ({name})" in stderr and "--resume" in stderr
    assert "Traceback" not in stderr
    time.sleep(1)
    assert workers and not any(_alive(pid) for pid in workers), "orphaned workers"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["runs"] >= stored
    assert _cli("report", str(out), "--format", "md").returncode == 0
    resumed = _cli("run", "motor-stall-v1", "--runs", "60", "--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((out / "summary.json").read_text())["complete"] is True


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "paper-pivot-v1", "--runs", "1", "--out", "{file}/campaign"],
        ["replay", "{campaign}", "0", "--trace", "{file}/trace.csv"],
        ["baseline", "{campaign}", "--write", "{file}/baseline.json"],
        ["report", "{campaign}", "--out", "{file}/reports"],
    ],
)
def test_a_path_that_cannot_be_written_is_one_line_and_exit_two(
    argv: list[str], campaign: Path, tmp_path: Path
) -> None:
    regular = tmp_path / "a-file"
    regular.write_text("not a directory\n")
    filled = [a.format(file=regular, campaign=campaign) for a in argv]
    done = _cli(*filled)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert regular.read_text() == "not a directory\n"


def _copy(campaign: Path, to: Path) -> Path:
    to.mkdir()
    for name in ("campaign.sqlite", "summary.json"):
        (to / name).write_bytes((campaign / name).read_bytes())
    return to


@pytest.mark.parametrize("damage", ["garbage", "pages", "newer"])
def test_a_corrupt_or_newer_store_is_exit_two_for_every_reader(
    damage: str, campaign: Path, tmp_path: Path
) -> None:
    """Everything after the header overwritten, or only pages 2-3 (the header intact, so
    SQLite opens the file and only reading those pages finds them malformed), or a newer
    version: every command that reads the store answers one line and exit 2, and leaves the
    store as it was."""
    directory = _copy(campaign, tmp_path / "copy")
    database = directory / "campaign.sqlite"
    if damage in ("garbage", "pages"):
        data = bytearray(database.read_bytes())
        start, end = (100, len(data)) if damage == "garbage" else (4096, 12288)
        assert len(data) >= end, "the store has more pages than the damage"
        data[start:end] = b"\x5a" * (end - start)
        database.write_bytes(bytes(data))
    else:
        with sqlite3.connect(database) as connection:
            connection.execute("PRAGMA user_version = 99")
    damaged = database.read_bytes()
    good_baseline = tmp_path / "good.json"
    assert _cli("baseline", str(campaign), "--write", str(good_baseline)).returncode == 0
    for argv in (
        ["report", str(directory), "--out", str(tmp_path / "r")],
        ["baseline", str(directory), "--write", str(tmp_path / "b.json")],
        ["run", "paper-pivot-v1", "--runs", "2", "--out", str(directory), "--resume"],
        ["replay", str(directory), "0"],
        ["compare", str(directory), "--baseline", str(good_baseline)],
    ):
        done = _cli(*argv)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "b.json").exists()
    assert database.read_bytes() == damaged, "a reader wrote to the damaged store"


def test_a_directory_of_other_files_is_refused_and_left_untouched(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text('{"mine": true}\n')
    (tmp_path / "notes.txt").write_text("keep me\n")
    for argv in (
        ["run", "paper-pivot-v1", "--runs", "1", "--out", str(tmp_path)],
        ["search", "encoder-drift-window-v1", "--budget", "4", "--out", str(tmp_path)],
    ):
        done = _cli(*argv)
        assert done.returncode == 2 and "not a campaign" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "summary.json"]
    assert (tmp_path / "summary.json").read_text() == '{"mine": true}\n'


def test_the_store_is_versioned_and_readers_leave_no_side_files(
    campaign: Path, tmp_path: Path
) -> None:
    with sqlite3.connect(f"file:{campaign / 'campaign.sqlite'}?mode=ro", uri=True) as connection:
        assert connection.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION
    assert _cli("report", str(campaign), "--out", str(tmp_path)).returncode == 0
    assert _cli("baseline", str(campaign), "--write", str(tmp_path / "b.json")).returncode == 0
    leftovers = {p.name for p in campaign.iterdir()} & {
        "campaign.sqlite-wal",
        "campaign.sqlite-shm",
    }
    assert not leftovers


def test_an_unversioned_store_is_migrated_on_resume(campaign: Path, tmp_path: Path) -> None:
    directory = _copy(campaign, tmp_path / "old")
    as_version_3(directory / "campaign.sqlite")
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        connection.execute("PRAGMA user_version = 0")
    done = _cli("run", "paper-pivot-v1", "--runs", "2", "--out", str(directory), "--resume")
    assert done.returncode == 0, done.stderr
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        assert connection.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION


def _stored_runs(directory: Path) -> list[tuple]:
    with sqlite3.connect(directory / "campaign.sqlite") as connection:
        return connection.execute(
            "SELECT run_id, scenario, run_index, seed, worst_true_deviation_m, verdicts "
            "FROM runs ORDER BY run_id"
        ).fetchall()


def test_resume_with_more_runs_extends_the_campaign_to_what_a_fresh_one_gives(
    tmp_path: Path,
) -> None:
    """The runs already stored keep their seeds and results; the extended campaign equals one
    run with the larger --runs from the start (run ids, seeds, deviations, verdicts), and a
    renumbered run still replays identically."""
    scenarios = ["motor-stall-v1", "encoder-stuck-v1"]
    grown, fresh = tmp_path / "grown", tmp_path / "fresh"
    assert _cli("run", *scenarios, "--runs", "2", "--out", str(grown)).returncode == 0
    before = {(row[1], row[2]): row[3:] for row in _stored_runs(grown)}
    extended = _cli("run", *scenarios, "--runs", "3", "--out", str(grown), "--resume", "--json")
    assert extended.returncode == 0, extended.stderr
    summary = json.loads(extended.stdout)
    assert summary["runs"] == 6 and summary["complete"] and summary["extended_from"] == [2]
    assert _cli("run", *scenarios, "--runs", "3", "--out", str(fresh)).returncode == 0
    assert _stored_runs(grown) == _stored_runs(fresh)
    after = {(row[1], row[2]): row[3:] for row in _stored_runs(grown)}
    assert all(after[key] == value for key, value in before.items())
    # encoder-stuck #1 was run 3 of the 2-run campaign and is run 4 of the 3-run one
    replayed = _cli("replay", str(grown), "4", "--json")
    assert replayed.returncode == 0 and json.loads(replayed.stdout)["identical"] is True
    shrunk = _cli("run", *scenarios, "--runs", "1", "--out", str(grown), "--resume")
    assert shrunk.returncode == 2 and "--runs" in shrunk.stderr
    assert shrunk.stderr.count("\n") == 1 and "Traceback" not in shrunk.stderr


def test_progress_in_a_pipe_is_plain_lines(tmp_path: Path) -> None:
    done = _cli("run", "paper-pivot-v1", "--runs", "2", "--out", str(tmp_path / "c"))
    assert "\r" not in done.stderr
    assert "2/2 runs, worst true deviation" in done.stderr


def test_progress_on_a_terminal_is_a_bar(tmp_path: Path) -> None:
    """On a terminal (a pseudo-terminal here) progress is tqdm's bar, redrawn with carriage
    returns, instead of the plain lines a pipe gets."""
    import fcntl
    import pty
    import struct
    import termios

    out = str(tmp_path / "t")
    argv = [*CLI, "run", "paper-pivot-v1", "--runs", "2", "--out", out]
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    process = subprocess.Popen(argv, stdin=follower, stdout=follower, stderr=follower)
    os.close(follower)
    captured = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the terminal closes when the process exits
            break
        if not chunk:
            break
        captured += chunk
    os.close(leader)
    assert process.wait(timeout=600) == 0
    text = captured.decode(errors="replace")
    assert "2/2 [" in text and "\r" in text.replace("\r\n", "")  # redrawn in place
    assert "2/2 runs, worst true deviation" not in text  # not the plain lines


def test_the_shared_options_work_after_the_subcommand_too(tmp_path: Path) -> None:
    after = _cli("run", "paper-pivot-v1", "--runs", "1", "--out", str(tmp_path / "a"), "-q")
    before = _cli("-q", "run", "paper-pivot-v1", "--runs", "1", "--out", str(tmp_path / "b"))
    assert after.returncode == before.returncode == 0
    assert "runs, worst true deviation" not in after.stderr + before.stderr  # no progress
    out = str(tmp_path / "c")
    verbose = _cli(
        "--log-level",
        "ERROR",
        "run",
        "paper-pivot-v1",
        "--runs",
        "1",
        "--out",
        out,
        "--log-level",
        "INFO",
    )
    assert verbose.returncode == 0 and "INFO" in verbose.stderr  # the later one wins


@pytest.mark.parametrize(
    "command",
    ["pivot", "scenarios", "run", "search", "estimate", "replay", "report", "baseline", "compare"],
)
def test_every_subcommand_has_help_with_defaults_and_an_example(command: str) -> None:
    done = _cli(command, "--help")
    assert done.returncode == 0
    assert "\nexample: rcm-bench " + command in done.stdout
    assert "-q, --quiet" in done.stdout and "--log-level" in done.stdout
    if command == "run":
        assert "(default: rcm-campaign)" in done.stdout


def test_every_result_command_prints_json_when_asked(campaign: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    ran = _cli("run", "paper-pivot-v1", "--runs", "2", "--out", str(out), "--json")
    assert ran.returncode == 0 and json.loads(ran.stdout)["runs"] == 2
    replayed = _cli("replay", str(campaign), "1", "--json")
    assert replayed.returncode == 0 and json.loads(replayed.stdout)["identical"] is True
    baseline = tmp_path / "b.json"
    assert _cli("baseline", str(campaign), "--write", str(baseline)).returncode == 0
    compared = _cli("compare", str(out), "--baseline", str(baseline), "--json")
    # Two pairs detect nothing with 80 % power: inconclusive, exit 4, never a pass.
    verdict = json.loads(compared.stdout)
    assert compared.returncode == 4 and verdict["paired"] is True
    assert verdict["verdict"] == "inconclusive" and verdict["runs_needed"] == 16
    written = _cli("baseline", str(campaign), "--write", str(tmp_path / "c.json"), "--json")
    assert json.loads(written.stdout)["baseline"] == str(tmp_path / "c.json")
    reported = _cli("report", str(out), "--format", "md,json", "--json")
    files = json.loads(reported.stdout)["written"]
    assert reported.returncode == 0 and sorted(files) == ["json", "md"]
    assert all(Path(path).is_file() for path in files.values())


def test_search_prints_its_summary_and_worst_case_as_json(tmp_path: Path) -> None:
    out = tmp_path / "worst"
    done = _cli("search", "encoder-stuck-v1", "--budget", "4", "--out", str(out), "--json")
    assert done.returncode in (0, 1), done.stderr
    result = json.loads(done.stdout)
    assert result["kind"] == "search" and result["runs"] == 4
    worst = result["worst_case"]
    assert worst["replay"] == f"rcm-bench replay {out} {worst['run_id']}"
    assert worst["objective"] == "deviation" and worst["score"] == worst["worst_true_deviation_m"]


def test_the_first_run_announces_the_kernel_compilation_once(tmp_path: Path) -> None:
    """An empty numba cache (NUMBA_CACHE_DIR) is a fresh install: the first run prints one
    line with the expected time before it compiles; the next run, cached, prints none. Bad
    input on a fresh install is still one line: the notice waits until the input is checked."""
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}

    def run(out: str, *more: str) -> subprocess.CompletedProcess[str]:
        arguments = ["run", "paper-pivot-v1", "--runs", "1", "--out", str(tmp_path / out)]
        return subprocess.run(
            [*CLI, *arguments, *more], capture_output=True, text=True, env=environment, timeout=600
        )

    bad = run("bad", "--set", "lambda=7")
    assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1, bad.stderr
    assert "lambda" in bad.stderr and "compiling" not in bad.stderr
    first, second = run("a"), run("b")
    assert first.returncode == second.returncode == 0, first.stderr
    notices = [line for line in first.stderr.splitlines() if "compiling" in line]
    assert len(notices) == 1 and "numerical kernels for first use (about" in notices[0]
    assert first.stderr.index("compiling") < first.stderr.index("1/1 runs")
    assert "compiling" not in second.stderr


def test_help_loads_nothing_of_the_simulator() -> None:
    """`rcm-bench --help` and a subcommand's help are parser work only: numpy, Pinocchio,
    filterpy, scipy and matplotlib stay unloaded (their import took 1.9 s of 1.95)."""
    heavy = ("numpy", "pinocchio", "filterpy", "scipy", "matplotlib", "numba")
    for argv in (["--help"], ["run", "--help"], ["compare", "--help"]):
        code = (
            "import sys\n"
            "from fault_scenarios.cli import main\n"
            "try:\n"
            f"    main({argv!r})\n"
            "except SystemExit:\n"
            "    pass\n"
            f"print(sorted(m for m in {heavy!r} if m in sys.modules))\n"
        )
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip().splitlines()[-1] == "[]", (argv, done.stdout[-200:])
