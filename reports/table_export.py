"""A campaign's runs and verdicts as tables for users' own analysis: Parquet or CSV.

``runs``: a row per run (its id, scenario, index, seed, figures, e-stop, final mode and level,
whether it passed, its controller fault, and its faults and parameters as JSON text);
``verdicts``: a row per run and requirement (applicable, passed, worst, margin, STL robustness,
whether the formula held, when, detail). The SQLite store stays the record (its writes are
crash-safe, one transaction a run); these tables are a copy for notebooks: pandas, polars and
DuckDB read Parquet directly. Rows are read and written in batches of :data:`BATCH_ROWS`, so
memory stays bounded whatever the campaign's size; a table is written to a temporary file and
moved into place when whole. Parquet needs pyarrow (``pip install 'rcm-bench[export]'``).
"""

from __future__ import annotations

import csv
import sqlite3
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

from reports.campaign_results import DATABASE, VERDICT_FIELDS, CampaignResults, read_only
from reports.errors import ReportError

FORMATS = ("parquet", "csv")
BATCH_ROWS = 50_000
RUN_COLUMNS = (
    "run_id",
    "scenario",
    "run_index",
    "seed",
    "worst_true_deviation_m",
    "worst_measured_deviation_m",
    "estop_time_s",
    "final_mode",
    "final_level",
    "simulated_s",
    "wall_s",
    "passed",
    "controller_fault",
    "faults",
    "parameters",
)
VERDICT_COLUMNS = ("run_id", *VERDICT_FIELDS)


def _batches(connection: sqlite3.Connection, sql: str) -> Iterator[list[tuple]]:
    cursor = connection.execute(sql)
    while rows := cursor.fetchmany(BATCH_ROWS):
        yield rows


def _queries(results: CampaignResults) -> dict[str, tuple[tuple[str, ...], str]]:
    if results.version < 4:
        raise ReportError(
            DATABASE,
            f"store version {results.version} keeps verdicts as JSON: resume it with the "
            "rcm-bench of this version (rcm-bench run ... --resume migrates it), then export",
            str(results.directory),
        )
    return {
        "runs": (RUN_COLUMNS, f"SELECT {', '.join(RUN_COLUMNS)} FROM runs ORDER BY run_id"),
        "verdicts": (
            VERDICT_COLUMNS,
            f"SELECT {', '.join(VERDICT_COLUMNS)} FROM verdicts ORDER BY run_id, position",
        ),
    }


def export_tables(results: CampaignResults, out: Path, table_format: str) -> dict[str, Path]:
    """Write the campaign's ``runs`` and ``verdicts`` tables into ``out``; their paths."""
    if table_format not in FORMATS:
        raise ReportError("--format", f"must be one of {', '.join(FORMATS)}, got {table_format!r}")
    queries = _queries(results)
    writer = _write_parquet if table_format == "parquet" else _write_csv
    if table_format == "parquet":
        _pyarrow()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReportError("--out", f"cannot be created ({error.strerror})", str(out)) from None
    written = {}
    database = results.directory / DATABASE
    with closing(read_only(database)) as connection:
        for name, (columns, sql) in queries.items():
            path = out / f"{name}.{table_format}"
            temporary = path.with_name(path.name + ".tmp")
            writer(temporary, columns, _batches(connection, sql))
            temporary.replace(path)
            written[name] = path
    return written


def _pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise ReportError(
            "--format",
            "parquet needs pyarrow: pip install 'rcm-bench[export]' (or --format csv)",
        ) from None
    return pyarrow


INTEGERS = {"run_id", "run_index", "seed"}
BOOLEANS = {"passed", "applicable", "stl_passed"}
TEXTS = {
    "scenario",
    "final_mode",
    "final_level",
    "controller_fault",
    "faults",
    "parameters",
    "requirement",
    "detail",
}


def _write_parquet(path: Path, columns: tuple[str, ...], batches: Iterator[list[tuple]]) -> None:
    pyarrow = _pyarrow()

    def kind(column: str):
        if column in INTEGERS:
            return pyarrow.int64()
        if column in BOOLEANS:
            return pyarrow.bool_()
        return pyarrow.string() if column in TEXTS else pyarrow.float64()

    schema = pyarrow.schema([(c, kind(c)) for c in columns])
    with pyarrow.parquet.ParquetWriter(str(path), schema) as writer:
        for rows in batches:
            arrays = [
                pyarrow.array(
                    [None if row[i] is None else bool(row[i]) for row in rows]
                    if c in BOOLEANS
                    else [row[i] for row in rows],
                    type=schema.field(c).type,
                )
                for i, c in enumerate(columns)
            ]
            writer.write_table(pyarrow.Table.from_arrays(arrays, schema=schema))


def _write_csv(path: Path, columns: tuple[str, ...], batches: Iterator[list[tuple]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for rows in batches:
            writer.writerows(rows)
