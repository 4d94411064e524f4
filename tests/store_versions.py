"""Campaign stores as older versions of rcm-bench wrote them, made from a store of today.

Version 3 (the last before the report summaries) kept each run's verdicts as JSON in the runs
table, had no verdicts table, no sketches, no packed verdicts, and every run's trace: this
rewrites a version-4 store so, run by run, from its own rows (verdicts in the order and with
the keys the run had).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from reports.campaign_results import VERDICT_FIELDS

VERSION_4_COLUMNS = (
    "deviation_sketch",
    "modelled_loop_sketch",
    "measured_loop_sketch",
    "insertion",
    "requirements",
    "verdict_pack",
)
VERDICT_KEYS = VERDICT_FIELDS


def as_version_3(database: Path) -> None:
    """Rewrite the store at ``database`` as version 3 wrote it."""
    with sqlite3.connect(database) as connection:
        by_run: dict[int, list[dict]] = {}
        rows = connection.execute(
            f"SELECT run_id, {', '.join(VERDICT_KEYS)} FROM verdicts ORDER BY run_id, position"
        )
        for row in rows:
            verdict = dict(zip(VERDICT_KEYS, row[1:], strict=True))
            for key in ("applicable", "passed", "stl_passed"):
                if verdict[key] is not None:
                    verdict[key] = bool(verdict[key])
            by_run.setdefault(row[0], []).append(verdict)
        for run_id, verdicts in by_run.items():
            connection.execute(
                "UPDATE runs SET verdicts = ? WHERE run_id = ?",
                (json.dumps(verdicts, sort_keys=True), run_id),
            )
        connection.execute("UPDATE runs SET verdicts = '[]' WHERE verdicts = ''")
        for column in VERSION_4_COLUMNS:
            connection.execute(f"ALTER TABLE runs DROP COLUMN {column}")
        connection.execute("DROP TABLE verdicts")
        connection.execute("PRAGMA user_version = 3")
    with sqlite3.connect(database) as connection:
        connection.execute("VACUUM")


def copy_campaign(directory: Path, to: Path) -> Path:
    """A copy of the campaign directory ``directory`` (its store and summary) at ``to``."""
    to.mkdir()
    for name in ("campaign.sqlite", "summary.json"):
        (to / name).write_bytes((directory / name).read_bytes())
    return to
