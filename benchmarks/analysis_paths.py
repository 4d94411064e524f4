"""How fast a stored campaign's runs read for analysis, by each path a user or the bench has:
the figures behind keeping SQLite as the record and offering Parquet export (docs/reports.md,
"At certification scale").

On one campaign directory (``benchmarks/scale.py --work DIR`` leaves ``DIR/runs-100000``), the
best of three of:

- the bench's own column read (:class:`reports.campaign_results.CampaignResults`: the runs
  table and every requirement's packed verdicts into numpy), what report, baseline and compare do;
- one aggregate in SQL on the store: RCM-TRUE's failures and lowest margin per scenario;
- ``rcm-bench export DIR --format parquet`` (once, timed in this process), then the same
  aggregate with the 99th percentile of the worst deviation, in DuckDB on the Parquet files,
  when DuckDB is installed (``pip install duckdb``; it is no dependency of the bench).

It compares; it has no bar, and exits 0 (2 when DIR is not a campaign).

    python benchmarks/analysis_paths.py DIR
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from reports.campaign_results import load_campaign, read_only
from reports.errors import ReportError
from reports.table_export import export_tables

AGGREGATE = (
    "SELECT r.scenario, SUM(CASE WHEN v.applicable AND NOT v.passed THEN 1 ELSE 0 END), "
    "MIN(v.margin){extra} FROM {verdicts} v JOIN {runs} r USING (run_id) "
    "WHERE v.requirement = 'RCM-TRUE' GROUP BY r.scenario"
)


def best_of(work: Callable[[], Any], repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return min(times)


def bench_columns(directory: Path) -> dict[str, int]:
    """RCM-TRUE's failures per scenario, as the reports read them (the first verdict read
    reads every requirement's packed column)."""
    results = load_campaign(directory)
    table, failed = results.table, results.verdicts("RCM-TRUE").failed
    return {name: int(np.count_nonzero(failed[table.of(name)])) for name in table.names}


def sqlite_aggregate(directory: Path) -> list[tuple]:
    connection = read_only(directory / "campaign.sqlite")
    try:
        sql = AGGREGATE.format(extra="", verdicts="verdicts", runs="runs")
        return connection.execute(sql).fetchall()
    finally:
        connection.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory", type=Path)
    args = parser.parse_args(argv)
    try:
        runs = len(load_campaign(args.directory).table)
    except ReportError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{runs} runs in {args.directory}")
    print(f"{'the bench reads its columns (runs, packed verdicts)':58} "
          f"{best_of(lambda: bench_columns(args.directory)):7.3f} s")  # fmt: skip
    print(f"{'SQL on the store: RCM-TRUE failures, lowest margin':58} "
          f"{best_of(lambda: sqlite_aggregate(args.directory)):7.3f} s")  # fmt: skip
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        export_tables(load_campaign(args.directory), Path(out), "parquet")
        exported = time.perf_counter() - started
        size = sum(p.stat().st_size for p in Path(out).iterdir()) / 2**20
        print(f"{'export --format parquet (once)':58} {exported:7.3f} s  ({size:.1f} MB)")
        try:
            import duckdb
        except ImportError:
            print("DuckDB on the Parquet export: skipped (pip install duckdb)")
            return 0
        sql = AGGREGATE.format(
            extra=", quantile_cont(r.worst_true_deviation_m, 0.99)",
            verdicts=f"'{out}/verdicts.parquet'",
            runs=f"'{out}/runs.parquet'",
        )
        elapsed = best_of(lambda: duckdb.sql(sql).fetchall())
        print(f"{f'DuckDB {duckdb.__version__} on the export, the same and p99':58} "
              f"{elapsed:7.3f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
