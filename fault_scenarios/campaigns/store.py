"""A campaign directory's SQLite store: one row per finished run, written as runs finish.

Each run is committed on its own (WAL journal), so an interrupted campaign, by Ctrl-C or
``kill -9``, keeps every run that finished; ``--resume`` reads which runs are stored and runs
only the rest. The campaign's identity (seed, configuration and its hash, package version, git
revision) is stored with the runs, and a resume into a directory holding a different campaign
is refused.

Tables (store version 4): ``runs``, a row of fixed size per run (its figures, its faults and
parameters as JSON, and its report summary: the quantile sketches of :mod:`reports.run_sketch`
and an insertion's figures); ``verdicts``, a row per run and requirement, so that the reports
and the gate read one requirement's column with one query; ``traces``, the per-loop traces the
campaign keeps (:mod:`fault_scenarios.campaigns.trace_retention`); ``campaign``, its identity.
A store of an older version is read as it is, and migrated only by the first write to it (a
resume's first run, an extension's renumbering): its runs' verdicts are moved from their JSON
column into ``verdicts``, and their summaries computed from their stored traces, in one
transaction. A resume refused, a replay or a summary leaves it as the rcm-bench that wrote it
can still read and resume it.
"""

from __future__ import annotations

import contextlib
import json
import math
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from fault_scenarios.campaigns.campaign import RunRecord
from fault_scenarios.campaigns.trace_retention import (
    DEFAULT_TRACES,
    TRACE_POLICIES,
    WitnessTracker,
    tracker_of,
)
from reports.campaign_results import STORE_VERSION, decode_trace, store_damage
from reports.run_sketch import RunSummary
from reports.verdict_pack import pack_verdicts
from safety_core.validation import ConfigError

DATABASE = "campaign.sqlite"
# The store's schema version (PRAGMA user_version), one definition with its reader's. Version 0,
# a store written before the version was kept, has the same tables and is migrated by stamping
# it; a newer one is refused.

_COLUMNS = (
    ("run_id", "INTEGER PRIMARY KEY"),
    ("scenario", "TEXT NOT NULL"),
    ("run_index", "INTEGER NOT NULL"),
    ("seed", "INTEGER NOT NULL"),
    ("parameters", "TEXT NOT NULL"),
    ("faults", "TEXT NOT NULL"),
    ("verdicts", "TEXT NOT NULL"),
    ("worst_true_deviation_m", "REAL"),
    ("worst_measured_deviation_m", "REAL"),
    ("estop_time_s", "REAL"),
    ("final_mode", "TEXT"),
    ("final_level", "TEXT"),
    ("simulated_s", "REAL"),
    ("wall_s", "REAL"),
    ("passed", "INTEGER NOT NULL"),
    ("platform", "TEXT"),
    ("controller_fault", "TEXT"),
    ("deviation_sketch", "BLOB"),
    ("modelled_loop_sketch", "BLOB"),
    ("measured_loop_sketch", "BLOB"),
    ("insertion", "TEXT"),
    ("requirements", "TEXT"),
    ("verdict_pack", "BLOB"),
)
"""The runs table. ``platform`` (store version 2) is the fingerprint of what computed the run
(:func:`fault_scenarios.campaigns.reproducibility.platform_identity`); the campaign's
``platforms`` entry describes each one. A store of version 1 is migrated by adding the column
(its runs' platforms unrecorded). ``controller_fault`` (version 3) is the RCM controller's first
fault in the run; a store of version 2 is migrated likewise (its runs had none: a user's
controller could not run before). Version 4 adds the report summary (``deviation_sketch`` to
``insertion``), moves ``verdicts`` into their own table (its column holds ``""`` for a run
whose verdicts are there) and keeps them packed beside the run too (``requirements``,
``verdict_pack``: :mod:`reports.verdict_pack`), for reading by column."""

_VERDICT_COLUMNS = (
    ("run_id", "INTEGER NOT NULL"),
    ("position", "INTEGER NOT NULL"),
    ("requirement", "TEXT NOT NULL"),
    ("applicable", "INTEGER NOT NULL"),
    ("passed", "INTEGER NOT NULL"),
    ("worst", "REAL"),
    ("margin", "REAL"),
    ("robustness", "REAL"),
    ("stl_passed", "INTEGER"),
    ("when_s", "REAL"),
    ("detail", "TEXT"),
    ("extra", "TEXT"),
)
"""One row per run and requirement, in the run's order of requirements (``position``);
``extra``: any other key of the verdict, as JSON (none today)."""
_VERDICT_KEYS = tuple(name for name, _ in _VERDICT_COLUMNS[2:-1])
_BOOLEAN_KEYS = ("applicable", "passed", "stl_passed")


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=_jsonable)


def _jsonable(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)


class CampaignStore:
    """The runs of one campaign directory; ``traces``: which runs' traces it keeps
    (:data:`~fault_scenarios.campaigns.trace_retention.TRACE_POLICIES`)."""

    def __init__(self, directory: str | Path, traces: str = DEFAULT_TRACES) -> None:
        if traces not in TRACE_POLICIES:
            raise ConfigError(
                "--traces", f"must be one of {', '.join(TRACE_POLICIES)}, got {traces!r}"
            )
        self.directory = Path(directory)
        self.path = self.directory / DATABASE
        self.traces = traces
        self._connection: sqlite3.Connection | None = None
        self._platforms: dict[str, Any] = {}
        """The platforms the stored runs were computed on, by fingerprint."""
        self._witnesses: WitnessTracker | None = None
        self._stored_version = STORE_VERSION

    def exists(self) -> bool:
        return self.path.exists()

    def check_free(self, option: str = "--out") -> None:
        """A new campaign goes into a directory that does not exist, is empty, or holds a
        campaign (then it is a resume's to decide): files that are not a campaign's are left
        untouched, and the command refused."""
        if self.exists() or not self.directory.exists():
            return
        if not self.directory.is_dir():
            raise ConfigError(option, f"{self.directory} exists and is not a directory")
        foreign = sorted(p.name for p in self.directory.iterdir())
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise ConfigError(
                option,
                f"{self.directory} holds files that are not a campaign ({shown}): nothing was "
                "touched; choose a new or empty directory",
            )

    def open(self) -> CampaignStore:
        existed = self.exists()
        self.directory.mkdir(parents=True, exist_ok=True)
        connection = sqlite3.connect(self.path)
        try:
            version = connection.execute("PRAGMA user_version").fetchone()[0]
            if version > STORE_VERSION:
                raise ConfigError(
                    DATABASE,
                    f"store version {version} is newer than this rcm-bench's {STORE_VERSION}: "
                    "use the rcm-bench that wrote it",
                    str(self.directory),
                )
            if existed:
                # Before anything is read or written: a damaged page anywhere is found here,
                # not halfway through a resume.
                damage = store_damage(connection)
                if damage is not None:
                    raise sqlite3.DatabaseError(damage)
            connection.execute("PRAGMA journal_mode=WAL")
            connection.execute("PRAGMA synchronous=NORMAL")
            tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master")}
            # A store of an older version is read as it is, and upgraded only when this
            # rcm-bench first writes to it (:meth:`_upgrade`): a resume refused, a replay or a
            # summary leaves it as the rcm-bench that wrote it can still read and resume it.
            self._stored_version = version if "runs" in tables else STORE_VERSION
            if self._stored_version >= STORE_VERSION:
                _create_tables(connection, migrate_from=None)
        except sqlite3.DatabaseError as error:
            connection.close()
            raise ConfigError(
                DATABASE,
                f"is damaged: not a readable campaign store ({error})",
                str(self.directory),
            ) from None
        except BaseException:
            connection.close()
            raise
        self._connection = connection
        self._platforms = dict(self.identity().get("platforms") or {})
        return self

    def _upgrade(self) -> None:
        """Bring an older store to this version before its first write: its missing columns
        and tables, its runs' verdicts and summaries (:func:`_migrate_to_version_4`), in one
        transaction (an interruption leaves the old store)."""
        if self._stored_version >= STORE_VERSION:
            return
        _create_tables(self.connection, migrate_from=self._stored_version)
        self._stored_version = STORE_VERSION

    def close(self) -> None:
        if self._connection is not None:
            # Back to a single file: readers (the reports) then leave no -wal or -shm behind.
            with contextlib.suppress(sqlite3.DatabaseError):  # a reader holds it: keep WAL
                self._connection.execute("PRAGMA journal_mode=DELETE")
            self._connection.close()
            self._connection = None

    def __enter__(self) -> CampaignStore:
        return self.open() if self._connection is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connection(self) -> sqlite3.Connection:
        if self._connection is None:
            raise RuntimeError("the store is not open")
        return self._connection

    def version(self) -> int:
        """The open store's schema version: older than this rcm-bench's until its first write
        here upgrades it."""
        self.connection  # noqa: B018 - open, or the error that says it is not
        return self._stored_version

    # -- the campaign's identity --------------------------------------------------------------

    def write_identity(self, identity: Mapping[str, Any]) -> None:
        self._upgrade()
        with self.connection:
            for key, value in identity.items():
                self.connection.execute(
                    "INSERT OR REPLACE INTO campaign (key, value) VALUES (?, ?)",
                    (key, _json(value)),
                )

    def identity(self) -> dict[str, Any]:
        rows = self.connection.execute("SELECT key, value FROM campaign").fetchall()
        return {key: json.loads(value) for key, value in rows}

    def check_same_campaign(
        self, config_hash: str, package_version: str | None = None, git_revision: str | None = None
    ) -> None:
        """A resume must be the same campaign, run by the same code (else the stored runs and
        the new ones would not be one campaign)."""
        identity = self.identity()
        stored = identity.get("config_hash")
        if stored is not None and stored != config_hash:
            raise ConfigError(
                "--resume",
                f"{self.directory} holds another campaign (config hash {stored}, this one "
                f"{config_hash}): use another --out or the same scenarios, runs, seed and --set",
            )
        self.check_same_code(package_version, git_revision)

    def check_same_code(
        self, package_version: str | None = None, git_revision: str | None = None
    ) -> None:
        """A resume, an extension included, must be run by the code that ran the stored runs;
        checked before anything is written (a refused resume leaves the store as it was)."""
        identity = self.identity()
        stored = identity.get("config_hash")
        for key, current in (("package_version", package_version), ("git_revision", git_revision)):
            previous = identity.get(key)
            if stored is not None and current is not None and previous != current:
                raise ConfigError(
                    "--resume",
                    f"{self.directory} was run by {key} {previous}, this is {current}: resume "
                    "with that code, or start a new campaign",
                )

    # -- runs ------------------------------------------------------------------------------------

    def add(self, record: RunRecord) -> None:
        """Store one finished run, committed at once: its row, its verdicts, its platform and,
        as the store's trace policy says, its trace (and drop the traces no longer needed)."""
        self._upgrade()
        summary = record.summary or RunSummary()
        values = (
            record.run_id,
            record.scenario,
            record.index,
            record.seed,
            _json(record.parameters),
            _json(list(record.faults)),
            "",  # in the verdicts table
            record.worst_true_deviation_m,
            record.worst_measured_deviation_m,
            record.estop_time_s,
            record.final_mode,
            record.final_level,
            record.simulated_s,
            record.wall_s,
            int(record.passed),
            None if record.platform is None else record.platform["id"],
            record.controller_fault,
            summary.deviation,
            summary.modelled_compute,
            summary.measured_compute,
            None if summary.insertion is None else _json(summary.insertion),
            *pack_verdicts(record.verdicts),
        )
        names = ", ".join(name for name, _ in _COLUMNS)
        marks = ", ".join("?" for _ in _COLUMNS)
        connection = self.connection
        with connection:  # the run, its verdicts, its platform and its trace in one transaction
            connection.execute(f"INSERT OR REPLACE INTO runs ({names}) VALUES ({marks})", values)
            _write_verdicts(connection, record.run_id, record.verdicts)
            platform = record.platform
            if platform is not None and platform["id"] not in self._platforms:
                self._platforms[platform["id"]] = dict(platform)
                connection.execute(
                    "INSERT OR REPLACE INTO campaign (key, value) VALUES (?, ?)",
                    ("platforms", _json(self._platforms)),
                )
            keep = self.traces == "all"
            if self.traces == "witness":
                if self._witnesses is None:  # at the first run added: a resume's stored runs
                    self._witnesses = tracker_of(
                        (r.run_id, r.scenario, r.index, r.worst_true_deviation_m, r.verdicts)
                        for r in self.records()
                        if r.run_id != record.run_id
                    )
                dropped = self._witnesses.add(
                    record.run_id,
                    record.scenario,
                    record.index,
                    record.worst_true_deviation_m,
                    record.verdicts,
                )
                keep = self._witnesses.kept(record.run_id)
                connection.executemany(
                    "DELETE FROM traces WHERE run_id = ?", [(r,) for r in dropped]
                )
            if keep and record.trace is not None:
                connection.execute(
                    "INSERT OR REPLACE INTO traces VALUES (?, ?)", (record.run_id, record.trace)
                )

    def renumber_runs(self, new_ids: Mapping[int, int], identity: Mapping[str, Any]) -> None:
        """Give stored runs new run ids (an extended campaign's plan numbers them anew) and
        write ``identity``, in one transaction: an interruption leaves the old campaign or the
        extended one, never a mixture. ``new_ids`` must not lower any id (it never does when
        a scenario-major plan grows), so moving the highest first never collides."""
        if any(new < old for old, new in new_ids.items()):
            raise ValueError("renumbering may only raise run ids")
        self._upgrade()
        with self.connection:
            for old in sorted(new_ids, reverse=True):
                new = new_ids[old]
                if new != old:
                    for table in ("runs", "traces", "verdicts"):
                        self.connection.execute(
                            f"UPDATE {table} SET run_id = ? WHERE run_id = ?", (new, old)
                        )
            for key, value in identity.items():
                self.connection.execute(
                    "INSERT OR REPLACE INTO campaign (key, value) VALUES (?, ?)",
                    (key, _json(value)),
                )

    def stored_run_ids(self) -> set[int]:
        return {row[0] for row in self.connection.execute("SELECT run_id FROM runs")}

    def records(self) -> Iterator[RunRecord]:
        """Every stored run, in run-id order (streamed: one run in memory at a time)."""
        names = [name for name, _ in _COLUMNS]
        # A store not yet upgraded lacks the newer columns (read as NULL) and the verdicts table.
        present = {row[1] for row in self.connection.execute("PRAGMA table_info(runs)")}
        selected = ", ".join(name if name in present else "NULL" for name in names)
        verdicts = _verdicts_by_run(self.connection) if self._stored_version >= 4 else iter(())
        pending = next(verdicts, None)
        rows = self.connection.execute(f"SELECT {selected} FROM runs ORDER BY run_id")
        for row in rows:
            data = dict(zip(names, row, strict=True))
            judged: list[dict[str, Any]] = []
            while pending is not None and pending[0] <= data["run_id"]:
                if pending[0] == data["run_id"]:
                    judged = pending[1]
                pending = next(verdicts, None)
            yield RunRecord(
                run_id=data["run_id"],
                scenario=data["scenario"],
                index=data["run_index"],
                seed=data["seed"],
                parameters=json.loads(data["parameters"]),
                faults=json.loads(data["faults"]),
                verdicts=json.loads(data["verdicts"]) if data["verdicts"] else judged,
                worst_true_deviation_m=data["worst_true_deviation_m"],
                worst_measured_deviation_m=data["worst_measured_deviation_m"],
                estop_time_s=data["estop_time_s"],
                final_mode=data["final_mode"],
                final_level=data["final_level"],
                simulated_s=data["simulated_s"],
                wall_s=data["wall_s"],
                platform=self._platforms.get(data["platform"]),
                controller_fault=data["controller_fault"],
            )

    def record(self, run_id: int) -> RunRecord | None:
        return next((r for r in self.records() if r.run_id == run_id), None)


def _create_tables(connection: sqlite3.Connection, migrate_from: int | None) -> None:
    """This version's tables and columns, created where missing, and the store stamped with
    this version, in one transaction; ``migrate_from``: the version of an existing store whose
    rows are to be migrated (None: a new or current store)."""
    connection.execute("BEGIN")
    try:
        columns = ", ".join(f"{name} {kind}" for name, kind in _COLUMNS)
        connection.execute(f"CREATE TABLE IF NOT EXISTS runs ({columns})")
        present = {row[1] for row in connection.execute("PRAGMA table_info(runs)")}
        for name, kind in _COLUMNS:
            if name not in present:  # an older store: the column it did not have yet
                connection.execute(f"ALTER TABLE runs ADD COLUMN {name} {kind}")
        connection.execute("CREATE TABLE IF NOT EXISTS campaign (key TEXT PRIMARY KEY, value TEXT)")
        connection.execute(
            "CREATE TABLE IF NOT EXISTS traces (run_id INTEGER PRIMARY KEY, data BLOB NOT NULL)"
        )
        verdict_columns = ", ".join(f"{name} {kind}" for name, kind in _VERDICT_COLUMNS)
        connection.execute(
            f"CREATE TABLE IF NOT EXISTS verdicts ({verdict_columns}, "
            "PRIMARY KEY (run_id, position)) WITHOUT ROWID"
        )
        if migrate_from is not None and migrate_from < 4:
            _migrate_to_version_4(connection)
        connection.execute(f"PRAGMA user_version = {STORE_VERSION}")
        connection.commit()
    except BaseException:
        connection.rollback()
        raise


def _write_verdicts(
    connection: sqlite3.Connection, run_id: int, verdicts: Sequence[Mapping[str, Any]]
) -> None:
    connection.execute("DELETE FROM verdicts WHERE run_id = ?", (run_id,))
    rows = []
    for position, verdict in enumerate(verdicts):
        extra = {k: v for k, v in verdict.items() if k not in _VERDICT_KEYS}
        rows.append(
            (
                run_id,
                position,
                *(
                    None
                    if verdict.get(k) is None
                    else int(verdict[k])
                    if k in _BOOLEAN_KEYS
                    else verdict.get(k)
                    for k in _VERDICT_KEYS
                ),
                _json(extra) if extra else None,
            )
        )
    marks = ", ".join("?" for _ in _VERDICT_COLUMNS)
    connection.executemany(f"INSERT INTO verdicts VALUES ({marks})", rows)


def _verdicts_by_run(connection: sqlite3.Connection) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """(run id, its verdicts as dictionaries) for every run with verdict rows, by run id."""
    keys = ", ".join(_VERDICT_KEYS)
    rows = connection.execute(
        f"SELECT run_id, {keys}, extra FROM verdicts ORDER BY run_id, position"
    )
    current: int | None = None
    judged: list[dict[str, Any]] = []
    for row in rows:
        if row[0] != current:
            if current is not None:
                yield current, judged
            current, judged = row[0], []
        verdict = dict(zip(_VERDICT_KEYS, row[1:-1], strict=True))
        for key in _BOOLEAN_KEYS:
            if verdict[key] is not None:
                verdict[key] = bool(verdict[key])
        if row[-1]:
            verdict.update(json.loads(row[-1]))
        judged.append(verdict)
    if current is not None:
        yield current, judged


def _migrate_to_version_4(connection: sqlite3.Connection) -> None:
    """An older store, opened for writing: its runs' verdicts into the verdicts table and
    their report summaries from their stored traces (a run without a trace has none), in the
    transaction of :meth:`CampaignStore.open`."""
    rows = connection.execute("SELECT run_id, verdicts FROM runs WHERE verdicts != ''").fetchall()
    for run_id, text in rows:
        verdicts = json.loads(text)
        _write_verdicts(connection, run_id, verdicts)
        connection.execute(
            "UPDATE runs SET requirements = ?, verdict_pack = ? WHERE run_id = ?",
            (*pack_verdicts(verdicts), run_id),
        )
        trace = connection.execute("SELECT data FROM traces WHERE run_id = ?", (run_id,)).fetchone()
        summary = RunSummary.of_trace(None if trace is None else decode_trace(trace[0]))
        connection.execute(
            "UPDATE runs SET verdicts = '', deviation_sketch = ?, modelled_loop_sketch = ?, "
            "measured_loop_sketch = ?, insertion = ? WHERE run_id = ?",
            (
                summary.deviation,
                summary.modelled_compute,
                summary.measured_compute,
                None if summary.insertion is None else _json(summary.insertion),
                run_id,
            ),
        )
