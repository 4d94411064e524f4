"""A campaign's summary, read from its stored columns, states each figure as the summary
defines it, for any runs stored.

The reference below is the summary's definition written out run by run (docs/scenarios.md,
"Campaign directories"): a requirement fails in a scenario when a run it applied to failed; its
witness is the first run (by run id) of the lowest margin among the runs it applied to, a margin
stored as None (not finite: a failure without bound) the lowest there is; its lowest STL
robustness is over every run it judged, a vacuous one (stored as None) never lowest, and an
unbounded violation (None, the formula failed) is flagged; a disagreement is a run the formula
judged otherwise than the Python check. The runs are drawn by hypothesis, including every
edge the definition names.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fault_scenarios.campaigns.campaign import RunRecord
from fault_scenarios.campaigns.runner import summarise
from fault_scenarios.campaigns.store import CampaignStore
from tests.store_versions import as_version_3

REQUIREMENTS = ("RCM-TRUE", "FAULT-ESTOP", "USER-1")
FAULT_TYPES = ("encoder_stuck", "motor_stall")
reals = st.sampled_from([0.0, 1e-4, 2e-4, -1e-4, 3.5e-3, math.inf])
optional_reals = st.none() | reals


@st.composite
def verdicts(draw: st.DrawFn) -> list[dict[str, Any]]:
    names = draw(st.permutations(REQUIREMENTS))[: draw(st.integers(0, len(REQUIREMENTS)))]
    return [
        {
            "requirement": name,
            "applicable": draw(st.booleans()),
            "passed": draw(st.booleans()),
            "worst": draw(optional_reals),
            "margin": draw(st.none() | st.sampled_from([0.0, 1e-4, -2e-4, 5e-4])),
            "robustness": draw(optional_reals),
            "stl_passed": draw(st.none() | st.booleans()),
            "when_s": None,
            "detail": "",
        }
        for name in names
    ]


@st.composite
def runs(draw: st.DrawFn) -> list[RunRecord]:
    count = draw(st.integers(1, 9))
    records = []
    for run_id in range(count):
        faults = []
        for _ in range(draw(st.integers(0, 2))):
            fault: dict[str, Any] = {"type": draw(st.sampled_from(FAULT_TYPES))}
            seen = draw(st.sampled_from([True, False, None, "missing"]))
            if seen != "missing":  # a store from before visibility was kept has no "seen"
                fault["seen"] = seen
            faults.append(fault)
        records.append(
            RunRecord(
                run_id=run_id,
                scenario=draw(st.sampled_from(["a-v1", "b-v1"])),
                index=run_id,
                seed=run_id + 10,
                parameters={},
                faults=faults,
                verdicts=draw(verdicts()),
                worst_true_deviation_m=draw(st.none() | st.sampled_from([1e-5, 3e-5, 2e-5])),
                worst_measured_deviation_m=draw(
                    st.none() | st.sampled_from([0.0, -1e-5, 1e-5, 4e-5])
                ),
                estop_time_s=draw(st.none() | st.just(1.25)),
                final_mode="idle",
                final_level="ok",
                simulated_s=draw(st.sampled_from([0.1, 0.2, 0.3])),
                wall_s=0.0,
                controller_fault=draw(st.none() | st.just("") | st.just("t=1.0 s: raised")),
            )
        )
    return records


def _stored_margin(verdict: dict[str, Any]) -> float:
    return -math.inf if verdict["margin"] is None else verdict["margin"]


def expected_requirement(runs: Sequence[RunRecord], name: str) -> dict[str, Any]:
    judged = [(r.run_id, v) for r in runs for v in r.verdicts if v["requirement"] == name]
    applicable = [(run_id, v) for run_id, v in judged if v["applicable"]]
    entry: dict[str, Any] = {
        "runs_applicable": len(applicable),
        "runs_failed": sum(not v["passed"] for _, v in applicable),
        "stl_disagreements": sum(
            v["stl_passed"] is not None and v["stl_passed"] != v["passed"] for _, v in judged
        ),
        "witness_run": None,
        "worst_margin": None,
        "worst": None,
        "worst_robustness": None,
        "robustness_run": None,
    }
    entry["passed"] = entry["runs_failed"] == 0
    if applicable:
        lowest = min(_stored_margin(v) for _, v in applicable)
        run_id, verdict = next((i, v) for i, v in applicable if _stored_margin(v) == lowest)
        entry.update(witness_run=run_id, worst_margin=verdict["margin"], worst=verdict["worst"])
    bounded = [(run_id, v["robustness"]) for run_id, v in judged if v["robustness"] is not None]
    if bounded:
        lowest = min(value for _, value in bounded)
        entry["worst_robustness"] = lowest
        entry["robustness_run"] = next(i for i, value in bounded if value == lowest)
    if any(v["robustness"] is None and v["stl_passed"] is False for _, v in judged):
        entry["robustness_unbounded"] = True
    return entry


@given(runs(), st.booleans())
def test_the_summary_states_each_figure_as_defined_for_any_stored_runs(
    stored: list[RunRecord], as_written_by_version_3: bool
) -> None:
    """Of a store of today, or of the same runs as version 3 stored them (verdicts as JSON)."""
    with tempfile.TemporaryDirectory() as directory:
        store = CampaignStore(Path(directory) / "c", "none")
        with store.open():
            store.write_identity({"seed": 1, "config_hash": "h", "scenarios": []})
            for record in stored:
                store.add(record)
        if as_written_by_version_3:
            as_version_3(store.path)
        with store.open():
            assert store.version() == (3 if as_written_by_version_3 else 4)
            summary = summarise(store)
    assert summary["runs"] == len(stored)
    total = 0.0
    for record in stored:
        total += record.simulated_s
    assert summary["simulated_s"] == total
    labels = list(dict.fromkeys(r.scenario for r in stored))
    assert list(summary["scenarios"]) == labels
    for label in labels:
        mine = [r for r in stored if r.scenario == label]
        scenario = summary["scenarios"][label]
        assert scenario["runs"] == len(mine)
        assert scenario["estop_count"] == sum(r.estop_time_s is not None for r in mine)
        deviations = [r.worst_true_deviation_m for r in mine if r.worst_true_deviation_m]
        if deviations:
            assert scenario["worst_true_deviation_mm"] == max(deviations) * 1e3
            worst = max(deviations)
            assert scenario["worst_run"] == next(
                r.run_id for r in mine if r.worst_true_deviation_m == worst
            )
            values = [r.worst_true_deviation_m * 1e3 for r in mine if r.worst_true_deviation_m]
            assert scenario["p50_true_deviation_mm"] == float(np.percentile(values, 50))
            assert scenario["p99_true_deviation_mm"] == float(np.percentile(values, 99))
        else:
            assert scenario["worst_true_deviation_mm"] is None
        measured = [r.worst_measured_deviation_m for r in mine if r.worst_measured_deviation_m]
        expected_measured = max(measured) * 1e3 if measured else None
        assert scenario["worst_measured_deviation_mm"] == expected_measured
        faulted = [r for r in mine if r.controller_fault]
        assert scenario.get("controller_fault_runs", 0) == len(faulted)
        if faulted:
            first = faulted[0]
            assert (
                scenario["controller_fault_first"]
                == f"run {first.run_id}, {first.controller_fault}"
            )
        unseen = [{f["type"] for f in r.faults if not f.get("seen", True)} for r in mine]
        assert scenario["runs_with_unseen_faults"] == sum(bool(types) for types in unseen)
        assert scenario["unseen_faults"] == {
            kind: sum(kind in types for types in unseen)
            for kind in sorted(FAULT_TYPES)
            if any(kind in types for types in unseen)
        }
        order = list(dict.fromkeys(v["requirement"] for r in mine for v in r.verdicts))
        assert list(scenario["requirements"]) == order
        for name in order:
            entry = scenario["requirements"][name]
            expected = expected_requirement(mine, name)
            assert {key: entry.get(key) for key in expected} == expected, name
            assert ("robustness_unbounded" in entry) == ("robustness_unbounded" in expected)
