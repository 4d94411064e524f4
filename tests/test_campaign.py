"""Fault scenarios and campaigns: files, faults, verdicts, storage, resume, replay, Dask."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fault_scenarios.campaigns.campaign import plan, resolve_scenario, run_seed
from fault_scenarios.campaigns.runner import CampaignConfig, run_campaign
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.cli import main
from fault_scenarios.faults.taxonomy import FAULT_TYPES
from fault_scenarios.scenarios.registry import make, scenario_ids, spec
from fault_scenarios.scenarios.scenario_file import load_scenario_file
from safety_core.validation import ConfigError

FAULT_SCENARIOS = [s for s in scenario_ids() if "fault" in spec(s).tags]
VOLATILE = ("wall_s", "created_utc", "machine")


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


MINIMAL = """
schema_version = 1
id = "my-fault-v1"
[task]
profile = "pivot"
speed_deg_s = 6.0
amplitude_deg = 10.0
"""


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("colour = 3", "colour"),
        ("[plant]\nsubstep_hz = 'fast'", "plant.substep_hz"),
        ("[plant]\nwobble = 1", "plant.wobble"),
        ("[controller]\nmethod = 'best'", "controller.method"),
        ("[[faults]]\nchannel = 'encoder'\ntype = 'melted'", "faults[0].type"),
        ("[[faults]]\nchannel = 'radio'\ntype = 'off'", "faults[0].channel"),
        ("[[faults]]\nchannel = 'encoder'\ntype = 'off'\nmotor = 7", "faults[0].motor"),
        (
            "[[faults]]\nchannel = 'encoder'\ntype = 'garbage'\nnoise_m = { uniform = [2, 1] }",
            "faults[0].noise_m.uniform",
        ),
        (
            "[[faults]]\nchannel = 'motor'\ntype = 'stall'\ntrigger = { when = 3 }",
            "faults[0].trigger.when",
        ),
        ("[requirements]\ncheck = ['FAST']", "requirements.check"),
    ],
)
def test_a_bad_scenario_file_names_the_file_and_the_field(
    tmp_path: Path, extra: str, field: str
) -> None:
    # A top-level key goes before the first table; a table goes at the end.
    text = MINIMAL + extra if extra.startswith("[") else f"{extra}\n{MINIMAL}"
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as raised:
        load_scenario_file(path)
    message = str(raised.value)
    assert str(path) in message and field in message, message
    assert "\n" not in message


def test_the_cli_refuses_bad_input_in_one_line_with_exit_code_two(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _write(tmp_path, MINIMAL + "[task]\n", "bad.toml")  # a table defined twice
    out = tmp_path / "out"
    for argv in (
        ["run", str(bad), "--out", str(out)],
        ["run", "paper-pivot-v1", "--set", "speed=3", "--out", str(out)],
        ["run", "paper-pivot-v1", "--set", "lambda=7", "--out", str(out)],
        ["run", "no-such-v1", "--out", str(out)],
        ["run", "paper-pivot-v1", "--runs", "0", "--out", str(out)],
        ["replay", str(tmp_path / "nowhere"), "0"],
    ):
        assert main(argv) == 2, argv
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and "Traceback" not in error, (argv, error)
    assert not out.exists(), "nothing half-written"


def test_every_fault_type_has_a_builtin_scenario() -> None:
    covered = {
        f"{fault.channel}.{fault.type}" for s in FAULT_SCENARIOS for fault in make(s).file.faults
    }
    assert covered == set(FAULT_TYPES)


@pytest.mark.parametrize("scenario_id", FAULT_SCENARIOS)
def test_each_fault_scenario_applies_its_fault_within_its_ranges(scenario_id: str) -> None:
    result = make(scenario_id).run(seed=3)
    assert result.applied_faults, scenario_id
    for applied in result.applied_faults:
        assert applied.start_s is not None, f"{scenario_id}: {applied.label} never started"
        for name, doc in FAULT_TYPES[applied.key].parameters.items():
            assert doc.low <= applied.values[name] <= doc.high


@pytest.mark.parametrize("scenario_id", ["encoder-off-v1", "motor-stall-v1", "loop-overrun-v1"])
def test_detectable_faults_reach_estop_within_their_bound(scenario_id: str) -> None:
    record = _run_one(scenario_id, seed=5)
    verdict = next(v for v in record.verdicts if v["requirement"] == "FAULT-ESTOP")
    assert verdict["applicable"] and verdict["passed"], verdict
    assert record.estop_time_s is not None
    stops = next(v for v in record.verdicts if v["requirement"] == "ESTOP-STOPS")
    assert stops["passed"], stops


def test_a_plausible_wrong_fault_shows_up_as_a_failed_requirement(tmp_path: Path) -> None:
    """A registration 1.5 mm off the trocar: the encoders see nothing, the verdict does."""
    path = _write(
        tmp_path,
        MINIMAL + "[[faults]]\nchannel = 'registration'\ntype = 'offset'\nmagnitude_m = 1.5e-3\n",
    )
    record = _run_one(str(path), seed=1)
    assert record.estop_time_s is None, "invisible to the monitors"
    rcm = next(v for v in record.verdicts if v["requirement"] == "RCM-TRUE")
    assert not rcm["passed"] and rcm["margin"] < 0.0, rcm
    assert record.worst_measured_deviation_m < 0.1e-3


def _run_one(name: str, seed: int):  # type: ignore[no-untyped-def]
    from fault_scenarios.campaigns.campaign import RunSpec, execute_run

    return execute_run(RunSpec(0, resolve_scenario(name, {}), 0, seed))


def test_run_seeds_depend_on_campaign_seed_scenario_and_index_only() -> None:
    refs = [resolve_scenario("encoder-off-v1", {}), resolve_scenario("motor-stall-v1", {})]
    first = plan(refs, 3, seed=11)
    assert [r.seed for r in first] == [run_seed(11, r.scenario.key, r.index) for r in first]
    assert len({r.seed for r in first}) == 6
    assert [r.seed for r in plan(refs[1:], 3, seed=11)] == [r.seed for r in first[3:]]


def _summary(directory: Path) -> dict:
    summary = json.loads((directory / "summary.json").read_text())
    return {k: v for k, v in summary.items() if k not in VOLATILE}


SMALL = ("encoder-off-v1", "motor-runaway-v1")


def test_same_seed_gives_the_same_summary_with_one_or_two_workers(tmp_path: Path) -> None:
    refs = tuple(resolve_scenario(s, {}) for s in SMALL)
    run_campaign(CampaignConfig(refs, 3, 4, workers=1), tmp_path / "one")
    run_campaign(CampaignConfig(refs, 3, 4, workers=2), tmp_path / "two")
    assert _summary(tmp_path / "one") == _summary(tmp_path / "two")
    summary = _summary(tmp_path / "one")
    assert summary["complete"] and summary["runs"] == 6
    for key in ("seed", "config_hash", "package_version", "git_revision", "simulated_s"):
        assert summary[key] is not None
    scenario = summary["scenarios"]["encoder-off-v1"]
    for key in (
        "runs",
        "worst_true_deviation_mm",
        "worst_run",
        "p50_true_deviation_mm",
        "p99_true_deviation_mm",
        "estop_count",
        "requirements",
    ):
        assert key in scenario


def test_an_interrupted_campaign_keeps_its_runs_and_resume_finishes_it(tmp_path: Path) -> None:
    refs = tuple(resolve_scenario(s, {}) for s in SMALL)
    config = CampaignConfig(refs, 3, 9)

    def interrupt(record, done, total):  # type: ignore[no-untyped-def]
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(config, tmp_path / "cut", progress=interrupt)
    with CampaignStore(tmp_path / "cut").open() as store:
        assert len(store.stored_run_ids()) == 2
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(config, tmp_path / "cut")
    resumed = run_campaign(config, tmp_path / "cut", resume=True)
    assert resumed.ran == 4
    run_campaign(config, tmp_path / "whole")
    assert _summary(tmp_path / "cut") == _summary(tmp_path / "whole")


def _campaign_arguments(out: Path, runs: int, seed: int, workers: int = 1) -> list[str]:
    return [
        "run",
        *SMALL,
        "--runs",
        str(runs),
        "--seed",
        str(seed),
        "--workers",
        str(workers),
        "--out",
        str(out),
        "--quiet",
    ]


def _start_and_wait_for_runs(arguments: list[str], out: Path, runs: int) -> subprocess.Popen:
    """Start the campaign in a process group of its own; return once ``runs`` are stored."""
    process = subprocess.Popen(
        [sys.executable, "-m", "fault_scenarios.cli", *arguments],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # As a terminal starts it: a suite launched in the background (bash without job control)
        # inherits Ctrl-C ignored, and so would the campaign, which then never sees it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    database = out / "campaign.sqlite"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if database.exists():
            with sqlite3.connect(database) as connection:
                try:
                    if connection.execute("SELECT COUNT(*) FROM runs").fetchone()[0] >= runs:
                        break
                except sqlite3.OperationalError:
                    pass
        time.sleep(0.05)
    return process


def _finish_and_compare(arguments: list[str], out: Path, whole: Path) -> None:
    """Resume ``out``; it must equal the same campaign run without interruption."""
    resumed = subprocess.run([sys.executable, "-m", "fault_scenarios.cli", *arguments, "--resume"])
    assert resumed.returncode in (0, 1)
    assert main([*arguments[:-3], "--out", str(whole), "--quiet"]) in (0, 1)
    assert _summary(out) == _summary(whole)


def test_a_campaign_killed_with_sigkill_resumes_to_the_same_result(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    arguments = _campaign_arguments(out, runs=4, seed=2)
    process = _start_and_wait_for_runs(arguments, out, runs=2)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate()
    with CampaignStore(out).open() as store:
        assert len(store.stored_run_ids()) >= 2
    _finish_and_compare(arguments, out, tmp_path / "whole")


def test_replay_reproduces_a_stored_run_and_writes_its_trace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "c"
    assert main(["run", "motor-stall-v1", "--runs", "2", "--out", str(out), "--quiet"]) in (0, 1)
    capsys.readouterr()
    trace = tmp_path / "trace.csv"
    assert main(["replay", str(out), "1", "--trace", str(trace)]) == 0
    assert "identical" in capsys.readouterr().out
    lines = trace.read_text().splitlines()
    assert lines[0].startswith("time_s,mode,level,measured_deviation_mm,true_deviation_mm")
    assert len(lines) > 100


def test_runs_go_to_a_real_dask_cluster_on_loopback_with_the_same_result(
    tmp_path: Path,
) -> None:
    distributed = pytest.importorskip("distributed")
    refs = tuple(resolve_scenario(s, {}) for s in SMALL)
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        run_campaign(
            CampaignConfig(refs, 2, 6, scheduler=cluster.scheduler_address), tmp_path / "dask"
        )
    run_campaign(CampaignConfig(refs, 2, 6), tmp_path / "local")
    assert _summary(tmp_path / "dask") == _summary(tmp_path / "local")


def test_ctrl_c_with_two_workers_stores_what_finished_and_resume_completes(
    tmp_path: Path,
) -> None:
    """Ctrl-C reaches the whole process group: the workers leave it to the parent."""
    out = tmp_path / "cut"
    arguments = _campaign_arguments(out, runs=12, seed=3, workers=2)
    process = _start_and_wait_for_runs(arguments, out, runs=3)
    os.killpg(process.pid, signal.SIGINT)
    _, error = process.communicate(timeout=60)
    if process.returncode != 130:
        pytest.skip(
            f"the campaign finished before the interrupt reached it (exit {process.returncode}, "
            f"stderr {error.strip()[-300:]!r})"
        )
    assert error.strip().count("\n") == 0 and "interrupted" in error and "Traceback" not in error
    _finish_and_compare(arguments, out, tmp_path / "whole")


def test_suites_expand_to_labelled_members_sharing_seeds_across_a_sweep() -> None:
    from fault_scenarios.campaigns.campaign import resolve_scenarios
    from fault_scenarios.scenarios.suites import SUITES

    refs = resolve_scenarios(["paper-pivot-sweep-v1"], {"trocar_drag": True})
    # Figs. 9-10: 3 lambdas x 4 pivot rates, for the proposed, paper and reference methods.
    assert len(refs) == 36 == len(SUITES["paper-pivot-sweep-v1"].members)
    labels = {r.label for r in refs}
    assert len(labels) == 36
    assert "paper-pivot-v1[lambda=1.0,method=paper,speed_deg_s=9.0]" in labels
    assert "paper-pivot-v1[lambda=0.6,method=reference,speed_deg_s=12.0]" in labels, (
        "--set is no variant"
    )
    runs = plan(list(refs), 2, seed=5)
    assert {r.seed for r in runs if r.index == 0} == {run_seed(5, "paper-pivot-v1", 0)}
    with pytest.raises(ConfigError, match="swept by suite"):
        resolve_scenarios(["paper-pivot-sweep-v1"], {"lambda": 0.5})
    with pytest.raises(ConfigError, match="named twice"):
        CampaignConfig((refs[0], refs[0]), 1, 0)


@pytest.mark.parametrize(
    ("fault", "field"),
    [
        ("channel = 'encoder'\ntype = 'off'\nmotor = { normal = [4, 2] }", "faults[0].motor"),
        (
            "channel = 'encoder'\ntype = 'off'\ntrigger = { time_s = 1.0, delay_s = nan }",
            "faults[0].trigger.delay_s",
        ),
        (
            "channel = 'encoder'\ntype = 'off'\ntrigger = { time_s = inf }",
            "faults[0].trigger.time_s",
        ),
        (
            "channel = 'encoder'\ntype = 'off'\ntrigger = { progress = 1.0 }",
            "faults[0].trigger.progress",
        ),
        (
            "channel = 'registration'\ntype = 'offset'\ntrigger = { time_s = 5.0 }",
            "faults[0].trigger",
        ),
        ("channel = 'eye'\ntype = 'jerk'\nduration_s = 1.0", "faults[0].duration_s"),
    ],
)
def test_faults_that_could_never_apply_or_index_nothing_are_refused(
    tmp_path: Path, fault: str, field: str
) -> None:
    path = _write(tmp_path, MINIMAL + "[[faults]]\n" + fault + "\n")
    with pytest.raises(ConfigError) as raised:
        load_scenario_file(path)
    assert field in str(raised.value) and str(path) in str(raised.value)


def test_requirement_ids_must_be_strings(tmp_path: Path) -> None:
    path = _write(tmp_path, MINIMAL + "[requirements]\ncheck = [['RCM-TRUE']]\n")
    with pytest.raises(ConfigError, match=r"requirements\.check"):
        load_scenario_file(path)


def test_a_yes_no_parameter_takes_only_true_or_false() -> None:
    with pytest.raises(ConfigError, match="trocar_drag"):
        make("paper-pivot-v1", trocar_drag=1)


def test_a_fault_that_no_loop_saw_is_not_judged_and_is_reported(tmp_path: Path) -> None:
    """5 ms of a missing encoder between two 15 ms loops tests nothing: not a pass of FAULT-ESTOP
    by luck, not a failure either, but a note in the summary."""
    path = _write(
        tmp_path,
        MINIMAL + "[[faults]]\nchannel = 'encoder'\ntype = 'off'\nmotor = 1\n"
        "trigger = { time_s = 1.003 }\nduration_s = 0.001\n",
    )
    ref = resolve_scenario(str(path), {})
    outcome = run_campaign(CampaignConfig((ref,), 1, 0), tmp_path / "c")
    (fault,) = next(iter(CampaignStore(tmp_path / "c").open().records())).faults
    assert fault["seen"] is False
    scenario = outcome.summary["scenarios"]["my-fault-v1"]
    assert scenario["runs_with_unseen_faults"] == 1
    assert scenario["requirements"]["FAULT-ESTOP"]["runs_applicable"] == 0


def test_a_slip_still_going_at_the_estop_is_not_motion_the_estop_failed_to_stop(
    tmp_path: Path,
) -> None:
    path = _write(
        tmp_path,
        MINIMAL + "[[faults]]\nchannel = 'motor'\ntype = 'slip_burst'\nmotor = 0\n"
        "trigger = { progress = 0.4 }\nduration_s = 0.4\nspeed_m_s = 3.0e-3\n",
    )
    record = _run_one(str(path), seed=2)
    assert record.estop_time_s is not None
    verdicts = {v["requirement"]: v for v in record.verdicts}
    assert verdicts["ESTOP-STOPS"]["passed"], verdicts["ESTOP-STOPS"]
    assert verdicts["FAULT-ESTOP"]["passed"], verdicts["FAULT-ESTOP"]


def test_a_registered_id_wins_over_a_directory_of_that_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "encoder-off-v1").mkdir()
    assert resolve_scenario("encoder-off-v1", {}).file_content is None


def test_a_defect_during_a_run_is_an_internal_error_not_a_failed_requirement(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from fault_scenarios.scenarios import fault_scenario

    def broken(self, seed, faults=None):  # type: ignore[no-untyped-def]
        raise RuntimeError("simulated defect")

    monkeypatch.setattr(fault_scenario.FaultScenario, "run", broken)
    code = main(["run", "encoder-off-v1", "--runs", "1", "--out", str(tmp_path / "c"), "--quiet"])
    assert code == 3
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "internal error" in error and "simulated defect" in error


def test_a_dropout_fault_is_timed_from_its_first_dropout_not_its_onset() -> None:
    """encoder.intermittent does something only in the loops its draw picks: its e-stop clock
    starts at the first reading that drops out, and the e-stop follows within 0.05 s (the
    encoder monitor trips on a missing reading in that loop). Counted from onset, the bound
    was a 99 % quantile of the first draw's time, which run 24 of a 30-run campaign at seed
    31337 exceeded (first dropout 19 loops after onset at p = 0.34)."""
    from fault_scenarios.campaigns.campaign import ScenarioRef

    seed = run_seed(31337, ScenarioRef("encoder-dropout-v1", {}).key, 24)
    result = make("encoder-dropout-v1").run(seed=seed)
    (fault,) = result.applied_faults
    motor = int(fault.values["motor"])
    trace = result.trace
    measured = np.array([row[motor] for row in trace.measured_motors_m])
    first_dropout = float(trace.time_s[np.flatnonzero(np.isnan(measured))[0]])
    assert fault.seen and fault.effective_start_s == first_dropout
    assert first_dropout - fault.start_s > 0.25  # a late first draw: the case that failed
    record = _run_one("encoder-dropout-v1", seed=seed)
    verdict = next(v for v in record.verdicts if v["requirement"] == "FAULT-ESTOP")
    assert verdict["applicable"] and verdict["passed"] and verdict["worst"] <= 0.05, verdict


def test_a_dropout_fault_that_never_drew_a_dropout_tested_nothing(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        MINIMAL + "[[faults]]\nchannel = 'encoder'\ntype = 'intermittent'\nmotor = 1\n"
        "dropout_probability = 1e-9\n",
    )
    record = _run_one(str(path), seed=2)
    (fault,) = record.faults
    assert fault["seen"] is False and fault["effective_start_s"] is None
    verdict = next(v for v in record.verdicts if v["requirement"] == "FAULT-ESTOP")
    assert not verdict["applicable"], verdict
