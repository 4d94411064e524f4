"""A stored campaign, read back for reporting: its summary and its runs, never re-simulated.

Reads ``DIR/summary.json`` and ``DIR/campaign.sqlite`` (read-only) as the campaign commands
wrote them, stores of every version; a directory that is not a campaign is a
:class:`ReportError`. A campaign's runs are read by column (:class:`RunTable`,
:class:`VerdictColumn`, :class:`FaultTable`), so that reading 100,000 runs takes seconds and
megabytes.
"""

from __future__ import annotations

import io
import json
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reports.errors import ReportError
from reports.run_sketch import RunSummary, Sketch, merge, merge_encoded
from reports.verdict_pack import APPLICABLE, PASSED, STL_JUDGED, STL_PASSED, unpack_verdicts

SUMMARY = "summary.json"
DATABASE = "campaign.sqlite"
STORE_VERSION = 4
"""The newest campaign store this package reads (``PRAGMA user_version``; 0: written before
the version was kept, the same tables; 2 added each run's platform; 3 its controller fault;
4 its report summary, and the verdicts table)."""


@dataclass(frozen=True, slots=True)
class StoredRun:
    run_id: int
    scenario: str
    index: int
    seed: int
    parameters: Mapping[str, Any]
    faults: Sequence[Mapping[str, Any]]
    verdicts: Sequence[Mapping[str, Any]]
    worst_true_deviation_m: float | None
    worst_measured_deviation_m: float | None
    estop_time_s: float | None
    final_mode: str | None
    final_level: str | None
    simulated_s: float
    wall_s: float
    controller_fault: str | None = None
    """The RCM controller's first fault in the run (None: none, or a store before version 3)."""

    def verdict(self, requirement: str) -> Mapping[str, Any] | None:
        return next((v for v in self.verdicts if v["requirement"] == requirement), None)


@dataclass(frozen=True, slots=True)
class RunTable:
    """Every run's scalar figures, a column each, in run-id order (None is NaN)."""

    run_id: np.ndarray
    scenario: np.ndarray
    """Each run's scenario, as a position in ``names``."""
    names: tuple[str, ...]
    index: np.ndarray
    seed: np.ndarray
    worst_true_deviation_m: np.ndarray
    worst_measured_deviation_m: np.ndarray
    estop_time_s: np.ndarray
    simulated_s: np.ndarray
    wall_s: np.ndarray

    def __len__(self) -> int:
        return len(self.run_id)

    def of(self, scenario: str) -> np.ndarray:
        """The rows of ``scenario``'s runs."""
        if scenario not in self.names:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.scenario == self.names.index(scenario))

    @classmethod
    def of_rows(cls, rows: Sequence[tuple]) -> RunTable:
        """From (run id, scenario, index, seed, worst true, worst measured, e-stop, simulated,
        wall) rows in run-id order."""
        names: dict[str, int] = {}
        codes = np.fromiter(
            (names.setdefault(row[1], len(names)) for row in rows), dtype=np.int32, count=len(rows)
        )

        def column(position: int, kind: type = float) -> np.ndarray:
            values = [row[position] for row in rows]
            if kind is float:
                return np.array(values, dtype=float) if values else np.zeros(0)
            return np.array(values, dtype=np.int64) if values else np.zeros(0, dtype=np.int64)

        return cls(
            run_id=column(0, int),
            scenario=codes,
            names=tuple(names),
            index=column(2, int),
            seed=column(3, int),
            worst_true_deviation_m=column(4),
            worst_measured_deviation_m=column(5),
            estop_time_s=column(6),
            simulated_s=np.nan_to_num(column(7)),
            wall_s=np.nan_to_num(column(8)),
        )


@dataclass(frozen=True, slots=True)
class VerdictColumn:
    """One requirement's verdict in every run, aligned with the :class:`RunTable`."""

    judged: np.ndarray
    """Whether the run was judged by the requirement at all."""
    applicable: np.ndarray
    passed: np.ndarray
    worst: np.ndarray
    margin: np.ndarray
    robustness: np.ndarray
    """The STL robustness (NaN: none stored, as for a vacuous or an unbounded one)."""
    stl_judged: np.ndarray
    """Whether the requirement's STL formula judged the run."""
    stl_passed: np.ndarray

    @property
    def failed(self) -> np.ndarray:
        return self.judged & self.applicable & ~self.passed

    @classmethod
    def of_rows(cls, positions: np.ndarray, rows: np.ndarray, size: int) -> VerdictColumn:
        """From ``rows`` of (applicable, passed, worst, margin, robustness, STL verdict: 1
        passed, 0 failed, NaN not judged) at table rows ``positions``."""
        judged = np.zeros(size, dtype=bool)
        applicable, passed = np.zeros(size, dtype=bool), np.ones(size, dtype=bool)
        worst, margin, robustness = (np.full(size, np.nan) for _ in range(3))
        stl_judged, stl_passed = np.zeros(size, dtype=bool), np.zeros(size, dtype=bool)
        if len(positions):
            judged[positions] = True
            applicable[positions] = rows[:, 0] != 0
            passed[positions] = rows[:, 1] != 0
            worst[positions] = rows[:, 2]
            margin[positions] = rows[:, 3]
            robustness[positions] = rows[:, 4]
            stl_judged[positions] = ~np.isnan(rows[:, 5])
            stl_passed[positions] = rows[:, 5] == 1
        return cls(judged, applicable, passed, worst, margin, robustness, stl_judged, stl_passed)


@dataclass(frozen=True, slots=True)
class FaultTable:
    """Every fault of every run, a row each: which run (its row in the :class:`RunTable`),
    its type, whether it became visible, its onset and effective onset, and whether the
    monitors can detect it."""

    row: np.ndarray
    type: tuple[str, ...]
    seen: np.ndarray
    start_s: np.ndarray
    effective_start_s: np.ndarray
    detectable: np.ndarray

    @property
    def detection_start_s(self) -> np.ndarray:
        """When each fault's e-stop clock starts: its effective onset where it has one."""
        return np.where(np.isnan(self.effective_start_s), self.start_s, self.effective_start_s)

    @classmethod
    def of_faults(cls, per_run: Iterable[Sequence[Mapping[str, Any]]]) -> FaultTable:
        rows, types, seen, start, effective, detectable = [], [], [], [], [], []
        for position, faults in enumerate(per_run):
            for fault in faults:
                rows.append(position)
                types.append(str(fault["type"]))
                seen.append(bool(fault.get("seen", True)))
                start.append(fault.get("start_s"))
                effective.append(fault.get("effective_start_s"))
                detectable.append(bool(fault.get("detectable")))
        return cls(
            row=np.array(rows, dtype=np.int64),
            type=tuple(types),
            seen=np.array(seen, dtype=bool),
            start_s=np.array(start, dtype=float),
            effective_start_s=np.array(effective, dtype=float),
            detectable=np.array(detectable, dtype=bool),
        )


_RUN_FIGURES = (
    "run_id, scenario, run_index, seed, worst_true_deviation_m, worst_measured_deviation_m, "
    "estop_time_s, simulated_s, wall_s"
)


class CampaignResults:
    """A stored campaign: its summary, and its runs read by column, one query per figure.

    The reports read the runs' scalar figures (:attr:`table`), one requirement's verdicts
    (:meth:`verdicts`), the faults (:attr:`faults`) and the runs' sketches as columns, so that
    100,000 runs take megabytes, not gigabytes; whole runs (:meth:`run`, :meth:`runs_of`) and
    traces (:meth:`trace`) only where a report shows one run. Built on ``runs`` instead of a
    store (a test's), it reads them the same way.
    """

    def __init__(
        self,
        directory: Path,
        summary: Mapping[str, Any],
        runs: Sequence[StoredRun] | None = None,
        version: int = STORE_VERSION,
    ) -> None:
        self.directory = Path(directory)
        self.summary = summary
        self.version = version
        self._runs = None if runs is None else tuple(runs)
        self._table: RunTable | None = None
        self._verdicts: dict[str, VerdictColumn] = {}
        self._faults: FaultTable | None = None
        self._old_verdicts: list[list[Mapping[str, Any]]] | None = None
        self._pooled: dict[str, dict[str, Sketch]] = {}

    # -- reading ---------------------------------------------------------------------------

    def _connect(self) -> sqlite3.Connection:
        return read_only(self.directory / DATABASE)

    def _query(self, sql: str, parameters: Sequence[Any] = ()) -> list[tuple]:
        with closing(self._connect()) as connection:
            return connection.execute(sql, parameters).fetchall()

    @property
    def table(self) -> RunTable:
        if self._table is None:
            if self._runs is not None:
                rows: Sequence[tuple] = [
                    (
                        r.run_id,
                        r.scenario,
                        r.index,
                        r.seed,
                        r.worst_true_deviation_m,
                        r.worst_measured_deviation_m,
                        r.estop_time_s,
                        r.simulated_s,
                        r.wall_s,
                    )
                    for r in self._runs
                ]
                self._table = RunTable.of_rows(rows)
            else:
                self._table = self._read_table()
        return self._table

    def _read_table(self) -> RunTable:
        """The runs table's figures in one scan, split into homogeneous blocks (integers,
        reals, labels) that numpy converts at once."""
        rows = self._query(f"SELECT {_RUN_FIGURES} FROM runs ORDER BY run_id")
        ints = np.array([row[0:4:3] + row[2:3] for row in rows], dtype=np.int64).reshape(-1, 3)
        values = np.array([row[4:] for row in rows], dtype=float).reshape(-1, 5)
        names: dict[str, int] = {}
        codes = np.fromiter(
            (names.setdefault(row[1], len(names)) for row in rows), dtype=np.int32, count=len(rows)
        )
        return RunTable(
            run_id=ints[:, 0].copy(),
            scenario=codes,
            names=tuple(names),
            index=ints[:, 2].copy(),
            seed=ints[:, 1].copy(),
            worst_true_deviation_m=values[:, 0].copy(),
            worst_measured_deviation_m=values[:, 1].copy(),
            estop_time_s=values[:, 2].copy(),
            simulated_s=np.nan_to_num(values[:, 3]),
            wall_s=np.nan_to_num(values[:, 4]),
        )

    def _stored_verdicts(self) -> list[list[Mapping[str, Any]]]:
        """Every run's verdicts as dictionaries: from runs given, or a store before version 4
        (their JSON column)."""
        if self._old_verdicts is None:
            if self._runs is not None:
                self._old_verdicts = [list(r.verdicts) for r in self._runs]
            else:
                self._old_verdicts = [
                    json.loads(text)
                    for (text,) in self._query("SELECT verdicts FROM runs ORDER BY run_id")
                ]
        return self._old_verdicts

    def verdicts(self, requirement: str) -> VerdictColumn:
        """``requirement``'s verdict in every run (a store of version 4: every requirement's,
        read in one pass at the first call)."""
        if self._runs is None and self.version >= 4:
            if not self._verdicts:
                self._read_verdicts()
            return self._verdicts.get(requirement) or VerdictColumn.of_rows(
                np.zeros(0, dtype=np.int64), np.zeros((0, 6)), len(self.table)
            )
        if requirement not in self._verdicts:
            found = [
                (position, v)
                for position, judged in enumerate(self._stored_verdicts())
                for v in judged
                if v["requirement"] == requirement
            ]
            array = np.array(
                [
                    (
                        v["applicable"],
                        v["passed"],
                        v.get("worst"),
                        v.get("margin"),
                        v.get("robustness"),
                        v.get("stl_passed"),
                    )
                    for _, v in found
                ],
                dtype=float,
            ).reshape(-1, 6)
            positions = np.array([p for p, _ in found], dtype=np.int64)
            self._verdicts[requirement] = VerdictColumn.of_rows(positions, array, len(self.table))
        return self._verdicts[requirement]

    def _read_verdicts(self) -> None:
        """Every requirement's column, from the runs' packed verdicts in one pass
        (:mod:`reports.verdict_pack`): the runs of one set of requirements as one array."""
        size = len(self.table)
        groups: dict[str, tuple[list[int], list[bytes]]] = {}
        rows = self._query("SELECT requirements, verdict_pack FROM runs ORDER BY run_id")
        for position, (names, blob) in enumerate(rows):
            positions, blobs = groups.setdefault(names or "", ([], []))
            positions.append(position)
            blobs.append(blob or b"")
        columns: dict[str, dict[str, np.ndarray]] = {}
        for names, (positions, blobs) in groups.items():
            requirements, packed = unpack_verdicts(names, blobs)
            at = np.array(positions, dtype=np.int64)
            for j, name in enumerate(requirements):
                column = columns.setdefault(
                    name,
                    {
                        "judged": np.zeros(size, dtype=bool),
                        "flags": np.zeros(size, dtype=np.uint8),
                        "worst": np.full(size, np.nan),
                        "margin": np.full(size, np.nan),
                        "robustness": np.full(size, np.nan),
                    },
                )
                column["judged"][at] = True
                for field in ("flags", "worst", "margin", "robustness"):
                    column[field][at] = packed[field][:, j]
        for name, column in columns.items():
            flags = column["flags"]
            self._verdicts[name] = VerdictColumn(
                judged=column["judged"],
                applicable=(flags & APPLICABLE) != 0,
                passed=((flags & PASSED) != 0) | ~column["judged"],
                worst=column["worst"],
                margin=column["margin"],
                robustness=column["robustness"],
                stl_judged=(flags & STL_JUDGED) != 0,
                stl_passed=(flags & STL_PASSED) != 0,
            )

    def requirement_order(self, scenario: str) -> tuple[str, ...]:
        """The requirements that judged the scenario's runs, in the order they first appear:
        by run id, then in each run's own order."""
        if self._runs is None and self.version >= 4:
            lists = [
                names
                for names, _ in self._query(
                    "SELECT requirements, MIN(run_id) FROM runs WHERE scenario = ? "
                    "GROUP BY requirements ORDER BY MIN(run_id)",
                    (scenario,),
                )
            ]
            named = (name for names in lists if names for name in names.split(","))
        else:
            judged = self._stored_verdicts()
            named = (v["requirement"] for row in self.table.of(scenario) for v in judged[int(row)])
        return tuple(dict.fromkeys(named))

    def controller_faults(self) -> dict[int, str]:
        """The RCM controller's first fault of each run that had one, by run id (a store
        before version 3 had none)."""
        if self._runs is not None:
            return {r.run_id: r.controller_fault for r in self._runs if r.controller_fault}
        try:
            rows = self._query(
                "SELECT run_id, controller_fault FROM runs WHERE controller_fault IS NOT NULL "
                "AND controller_fault != ''"
            )
        except sqlite3.OperationalError:
            return {}  # no such column: stored before controller faults were kept
        return dict(rows)

    @property
    def faults(self) -> FaultTable:
        if self._faults is None:
            if self._runs is not None:
                self._faults = FaultTable.of_faults(r.faults for r in self._runs)
            else:
                try:
                    self._faults = self._read_faults()
                except sqlite3.OperationalError:  # JSON SQLite does not read (a NaN in it)
                    self._faults = FaultTable.of_faults(
                        json.loads(text)
                        for (text,) in self._query("SELECT faults FROM runs ORDER BY run_id")
                    )
        return self._faults

    def _read_faults(self) -> FaultTable:
        """The faults, taken apart by SQLite's JSON functions (in C: a row per fault, not a
        JSON document per run to parse in Python)."""
        value = "json_extract(f.value, '$.{}')".format
        extract = ", ".join(
            (
                value("type"),
                # A fault without "seen" was seen (stored before visibility was kept); one
                # whose "seen" is null was not, as FaultTable.of_faults reads it.
                f"coalesce({value('seen')}, json_type(f.value, '$.seen') IS NULL)",
                value("start_s"),
                value("effective_start_s"),
                value("detectable"),
            )
        )
        rows = self._query(
            # No ORDER BY: each fault is placed by its run id, and SQLite need not sort.
            f"SELECT runs.run_id, {extract} FROM runs, json_each(runs.faults) AS f"
        )
        run_ids = np.array([row[0] for row in rows], dtype=np.int64)
        seen = np.array([bool(row[2]) for row in rows], dtype=bool)
        return FaultTable(
            row=np.searchsorted(self.table.run_id, run_ids),
            type=tuple(str(row[1]) for row in rows),
            seen=seen,
            start_s=np.array([row[3] for row in rows], dtype=float),
            effective_start_s=np.array([row[4] for row in rows], dtype=float),
            detectable=np.array([bool(row[5]) for row in rows], dtype=bool),
        )

    @property
    def scenarios(self) -> Mapping[str, Mapping[str, Any]]:
        """The scenarios in the order the campaign planned them (a suite's order: 3 deg/s
        before 12 deg/s), not the summary file's alphabetical one."""
        table = self.table
        first_run: dict[str, int] = {}
        if len(table):
            codes, first = np.unique(table.scenario, return_index=True)
            first_run = {
                table.names[c]: int(table.run_id[i]) for c, i in zip(codes, first, strict=True)
            }
        stored = self.summary["scenarios"]
        return {
            name: stored[name]
            for name in sorted(stored, key=lambda n: (first_run.get(n, len(table)), n))
        }

    # -- whole runs, for what shows one run ----------------------------------------------

    def run(self, run_id: int) -> StoredRun | None:
        runs = self._stored_runs("WHERE run_id = ?", (run_id,))
        return runs[0] if runs else None

    def runs_of(self, scenario: str) -> list[StoredRun]:
        """The scenario's whole runs (a search's, or a small campaign's: the reports of a
        campaign read columns instead)."""
        return self._stored_runs("WHERE scenario = ?", (scenario,))

    @property
    def runs(self) -> tuple[StoredRun, ...]:
        return tuple(self._stored_runs("", ()))

    def _stored_runs(self, where: str, parameters: Sequence[Any]) -> list[StoredRun]:
        if self._runs is not None:
            keep = {"WHERE run_id = ?": "run_id", "WHERE scenario = ?": "scenario"}.get(where)
            return [r for r in self._runs if keep is None or getattr(r, keep) == parameters[0]]
        with closing(self._connect()) as connection:
            return read_runs(connection, self.version, where, parameters)

    # -- the runs' summaries and traces -------------------------------------------------

    def trace_ids(self) -> set[int]:
        """The runs whose traces are stored."""
        if self._runs is not None:
            return set()
        try:
            return {r for (r,) in self._query("SELECT run_id FROM traces")}
        except sqlite3.OperationalError:
            return set()  # a campaign stored before traces were kept

    def trace(self, run_id: int) -> dict[str, np.ndarray] | None:
        """The run's stored per-loop trace (None when the run has none)."""
        if self._runs is not None:
            return None
        try:
            rows = self._query("SELECT data FROM traces WHERE run_id = ?", (run_id,))
        except sqlite3.OperationalError:
            return None  # a campaign stored before traces were kept
        return decode_trace(rows[0][0]) if rows else None

    def sketches(self, column: str, scenario: str | None = None) -> list[tuple[int, Sketch]]:
        """(run id, sketch) of each run that has one: ``column`` is ``deviation_sketch``,
        ``modelled_loop_sketch`` or ``measured_loop_sketch``. A store before version 4 has no
        sketches: they are computed from its traces (as slow as its traces are many)."""
        if self._runs is not None:
            return []
        if self.version >= 4:
            where = "" if scenario is None else " AND scenario = ?"
            rows = self._query(
                f"SELECT run_id, {column} FROM runs WHERE {column} IS NOT NULL{where} "
                "ORDER BY run_id",
                () if scenario is None else (scenario,),
            )
            return [(run_id, Sketch.decode(data)) for run_id, data in rows]
        found = []
        for run_id in self._trace_runs(scenario):
            summary = RunSummary.of_trace(self.trace(run_id))
            data = getattr(summary, _SUMMARY_FIELDS[column])
            if data is not None:
                found.append((run_id, Sketch.decode(data)))
        return found

    def pooled_sketch(self, column: str, scenario: str) -> Sketch:
        """The sketch of all of a scenario's runs' values of ``column`` (see :meth:`sketches`),
        merged from the stored sketches (every scenario's in one pass, at the first call)."""
        if self._runs is None and self.version >= 4:
            if column not in self._pooled:
                by_scenario: dict[str, list[bytes]] = {}
                for label, data in self._query(
                    f"SELECT scenario, {column} FROM runs WHERE {column} IS NOT NULL"
                ):
                    by_scenario.setdefault(label, []).append(data)
                self._pooled[column] = {k: merge_encoded(v) for k, v in by_scenario.items()}
            return self._pooled[column].get(scenario) or merge(())
        return merge(sketch for _, sketch in self.sketches(column, scenario))

    def insertions(self, scenario: str) -> list[tuple[int, Mapping[str, Any]]]:
        """(run id, insertion figures) of each of the scenario's runs with an insertion."""
        if self._runs is not None:
            return []
        if self.version >= 4:
            rows = self._query(
                "SELECT run_id, insertion FROM runs WHERE insertion IS NOT NULL AND scenario = ? "
                "ORDER BY run_id",
                (scenario,),
            )
            return [(run_id, json.loads(text)) for run_id, text in rows]
        found = []
        for run_id in self._trace_runs(scenario):
            figures = RunSummary.of_trace(self.trace(run_id)).insertion
            if figures is not None:
                found.append((run_id, figures))
        return found

    def loads(self) -> dict[int, str]:
        """The load (``parameters.load``, else the scenario) of each run with loop times."""
        if self._runs is not None:
            return {}
        where = " WHERE modelled_loop_sketch IS NOT NULL" if self.version >= 4 else ""
        rows = self._query(f"SELECT run_id, scenario, parameters FROM runs{where}")
        return {
            run_id: str(json.loads(parameters).get("load", scenario))
            for run_id, scenario, parameters in rows
        }

    def _trace_runs(self, scenario: str | None) -> list[int]:
        table = self.table
        rows = np.arange(len(table)) if scenario is None else table.of(scenario)
        stored = self.trace_ids()
        return [int(r) for r in table.run_id[rows] if int(r) in stored]

    def replay_command(self, run_id: int) -> str:
        return f"rcm-bench replay {self.directory} {run_id} --trace run{run_id}.csv"


_SUMMARY_FIELDS = {
    "deviation_sketch": "deviation",
    "modelled_loop_sketch": "modelled_compute",
    "measured_loop_sketch": "measured_compute",
}


def read_only(database: str | Path) -> sqlite3.Connection:
    """A read-only connection to a store: its path as a ``file:`` URI, percent-encoded, so
    that a directory named with ``#``, ``?`` or ``%`` opens the store it names."""
    return sqlite3.connect(f"{Path(database).resolve().as_uri()}?mode=ro", uri=True)


def decode_trace(data: bytes) -> dict[str, np.ndarray]:
    """A stored trace's arrays (an ``.npz`` archive)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
        return {name: arrays[name] for name in arrays.files}


def read_runs(
    connection: sqlite3.Connection, version: int, where: str = "", parameters: Sequence = ()
) -> list[StoredRun]:
    """Whole stored runs (``where``: an SQL condition on the runs table), in run-id order."""
    columns = {row[1] for row in connection.execute("PRAGMA table_info(runs)")}
    # A store before version 3 has no controller_fault column (and had no faults).
    fault = "controller_fault" if "controller_fault" in columns else "NULL"
    rows = connection.execute(
        "SELECT run_id, scenario, run_index, seed, parameters, faults, verdicts, "
        "worst_true_deviation_m, worst_measured_deviation_m, estop_time_s, final_mode, "
        f"final_level, simulated_s, wall_s, {fault} FROM runs {where} ORDER BY run_id",
        parameters,
    ).fetchall()
    judged: dict[int, list[dict[str, Any]]] = {}
    if version >= 4 and rows:
        ids = [row[0] for row in rows]
        verdict_rows = connection.execute(
            "SELECT run_id, requirement, applicable, passed, worst, margin, robustness, "
            "stl_passed, when_s, detail, extra FROM verdicts WHERE run_id BETWEEN ? AND ? "
            "ORDER BY run_id, position",
            (min(ids), max(ids)),
        )
        for row in verdict_rows:
            verdict = dict(zip(VERDICT_FIELDS, row[1:-1], strict=True))
            for key in ("applicable", "passed", "stl_passed"):
                if verdict[key] is not None:
                    verdict[key] = bool(verdict[key])
            if row[-1]:
                verdict.update(json.loads(row[-1]))
            judged.setdefault(row[0], []).append(verdict)
    return [
        StoredRun(
            run_id=row[0],
            scenario=row[1],
            index=row[2],
            seed=row[3],
            parameters=json.loads(row[4]),
            faults=json.loads(row[5]),
            verdicts=json.loads(row[6]) if row[6] else judged.get(row[0], []),
            worst_true_deviation_m=row[7],
            worst_measured_deviation_m=row[8],
            estop_time_s=row[9],
            final_mode=row[10],
            final_level=row[11],
            simulated_s=row[12] or 0.0,
            wall_s=row[13] or 0.0,
            controller_fault=row[14],
        )
        for row in rows
    ]


def stored_rows(connection: sqlite3.Connection) -> list[dict[str, Any]]:
    """Every runs-table row as a dictionary of its columns, ``verdicts`` as the JSON text of
    the run's verdicts whatever the store's version (version 4 keeps them in their own table):
    for tools that compare two stores column by column."""
    version = connection.execute("PRAGMA user_version").fetchone()[0]
    cursor = connection.execute("SELECT * FROM runs ORDER BY run_id")
    names = [column[0] for column in cursor.description]
    rows = [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]
    if version >= 4:
        whole = {run.run_id: run for run in read_runs(connection, version)}
        for row in rows:
            if not row["verdicts"]:
                verdicts = list(whole[row["run_id"]].verdicts)
                row["verdicts"] = json.dumps(verdicts, sort_keys=True)
    return rows


VERDICT_FIELDS = (
    "requirement",
    "applicable",
    "passed",
    "worst",
    "margin",
    "robustness",
    "stl_passed",
    "when_s",
    "detail",
)
"""A verdict's fields as the verdicts table stores them (store version 4), in its order."""


def describe_platform(identity: Mapping[str, Any] | None) -> str:
    """One line: the CPU a run's figures were computed on, and what compiled and computed
    them (a platform as :func:`fault_scenarios.campaigns.reproducibility.platform_identity`
    records it)."""
    if not identity:
        return "an unrecorded platform (stored before platforms were kept)"
    build = identity.get("kernel_build")
    built = f", kernels built {build}" if build and build != "default" else ""
    return (
        f"{identity.get('cpu') or identity.get('machine')} (compiled for "
        f"{identity.get('numba_cpu')}{built}), numpy {identity.get('numpy')}, numba "
        f"{identity.get('numba')}, Python {identity.get('python')} [platform {identity.get('id')}]"
    )


def store_damage(connection: sqlite3.Connection) -> str | None:
    """SQLite's first complaint about a campaign store's pages, or None when every page is
    sound. ``PRAGMA quick_check`` reads every b-tree page and record in time linear in the
    store's size (``integrity_check`` adds index-against-table checks these readers do not rely
    on); every reader and ``run --resume`` ask it before trusting a store."""
    problems = [row[0] for row in connection.execute("PRAGMA quick_check")]
    if problems == ["ok"]:
        return None
    return problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")


def scenario_configuration(summary: Mapping[str, Any], scenario: str) -> Mapping[str, Any]:
    """A scenario's stored configuration (empty for a campaign stored before it was kept)."""
    return ((summary.get("configuration") or {}).get("scenarios") or {}).get(scenario) or {}


def scenario_epsilon_mm(summary: Mapping[str, Any], scenario: str) -> float | None:
    """The scenario's eps in mm: the limit its deviations are read against."""
    epsilon = (scenario_configuration(summary, scenario).get("safety") or {}).get("epsilon_m")
    return None if epsilon is None else float(epsilon) * 1e3


def load_campaign(directory: str | Path) -> CampaignResults:
    directory = Path(directory)
    summary_path, database = directory / SUMMARY, directory / DATABASE
    if not summary_path.is_file() or not database.is_file():
        raise ReportError(
            "DIR", f"{directory} is not a campaign directory (needs {SUMMARY} and {DATABASE})"
        )
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise ReportError(SUMMARY, f"cannot be read ({error})", str(directory)) from None
    for key in ("scenarios", "seed", "config_hash"):
        if key not in summary:
            raise ReportError(key, "missing: not a campaign summary", str(summary_path))
    try:
        with closing(read_only(database)) as connection:
            version = connection.execute("PRAGMA user_version").fetchone()[0]
            if version > STORE_VERSION:
                raise ReportError(
                    DATABASE,
                    f"store version {version} is newer than this rcm-bench reads ({STORE_VERSION})",
                    str(directory),
                )
            damage = store_damage(connection)
            if damage is not None:
                raise ReportError(DATABASE, f"is damaged ({damage})", str(directory))
            tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master")}
            if "runs" not in tables:
                raise sqlite3.OperationalError("no such table: runs")
    except sqlite3.Error as error:
        raise ReportError(DATABASE, f"cannot be read ({error})", str(directory)) from None
    results = CampaignResults(directory, summary, version=version)
    try:
        results.table  # noqa: B018 - read now: a store that cannot be read is bad input here
    except sqlite3.Error as error:
        raise ReportError(DATABASE, f"cannot be read ({error})", str(directory)) from None
    return results
