"""Which runs' per-loop traces a campaign keeps: ``--traces none|witness|all``.

A trace is about 10 kB a run; everything else a run stores is under 2 kB. The report reads its
distributions from every run's fixed-size summary (:mod:`reports.run_sketch`) and decodes a trace
only for what it plots run by run: each requirement's witness, each scenario's worst run, and the
first runs of each scenario (the insertion figure's lines). Any other run is replayed
bit-identically on the same build when its trace is wanted (``rcm-bench replay DIR RUN --trace
FILE``). So:

* ``witness`` (the default): the traces of the runs the report plots, and no others: a
  certification-scale campaign stays kilobytes a run, and its report loses no figure;
* ``all``: every run's trace (a small campaign whose every run a user wants to plot);
* ``none``: no trace (the report's per-run plots name the replay command instead).

Which run is a witness is known only when every run is in, and runs finish in any order on any
number of workers. :class:`WitnessTracker` therefore keeps, as runs arrive, the runs that are
witnesses of what has been stored so far, by the summary's own rules (the lowest margin of each
scenario x requirement, first run on ties; the lowest STL robustness, likewise; the highest true
deviation), and reports which stored traces stopped being needed. Its witnesses after the last
run are the summary's, whatever the order the runs came in, so the kept traces are the same for
any number of workers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

TRACE_POLICIES = ("witness", "all", "none")
DEFAULT_TRACES = "witness"
FIRST_RUNS_KEPT = 5
"""Runs of each scenario (by index) whose traces ``witness`` keeps: the insertion figure's."""


class WitnessTracker:
    """The runs whose traces ``witness`` keeps, as stored runs arrive in any order."""

    def __init__(self) -> None:
        self._best: dict[tuple[str, ...], tuple[float, int]] = {}
        self._holds: dict[int, int] = {}
        """Run id -> how many witness keys it holds (first runs hold one of their own)."""

    def kept(self, run_id: int) -> bool:
        return self._holds.get(run_id, 0) > 0

    def add(
        self,
        run_id: int,
        scenario: str,
        index: int,
        worst_true_deviation_m: float | None,
        verdicts: Sequence[Mapping[str, Any]],
    ) -> list[int]:
        """Take one run into account; returns the runs that stopped being kept (their traces
        may go). The run itself is kept when :meth:`kept` says so afterwards."""
        dropped: list[int] = []
        if index < FIRST_RUNS_KEPT:
            self._hold(run_id)
        worst = worst_true_deviation_m
        finite = worst is not None and math.isfinite(worst)
        self._offer(("worst", scenario), -worst if finite else math.inf, run_id, dropped)  # type: ignore[operator]
        for verdict in verdicts:
            name = str(verdict["requirement"])
            if verdict["applicable"]:
                margin = verdict.get("margin")
                value = -math.inf if margin is None else float(margin)
                self._offer(("margin", scenario, name), value, run_id, dropped)
            robustness = verdict.get("robustness")
            if robustness is not None:
                self._offer(("robustness", scenario, name), float(robustness), run_id, dropped)
        return [r for r in dropped if not self.kept(r)]

    def _offer(self, key: tuple[str, ...], value: float, run_id: int, dropped: list[int]) -> None:
        current = self._best.get(key)
        if current is not None and current <= (value, run_id):
            return
        self._best[key] = (value, run_id)
        self._hold(run_id)
        if current is not None:
            self._holds[current[1]] -= 1
            dropped.append(current[1])

    def _hold(self, run_id: int) -> None:
        self._holds[run_id] = self._holds.get(run_id, 0) + 1


def tracker_of(
    rows: Iterable[tuple[int, str, int, float | None, Sequence[Mapping]]],
) -> WitnessTracker:
    """A tracker that has seen ``rows`` (run id, scenario, index, worst true deviation,
    verdicts): a resumed campaign's stored runs."""
    tracker = WitnessTracker()
    for row in rows:
        tracker.add(*row)
    return tracker
