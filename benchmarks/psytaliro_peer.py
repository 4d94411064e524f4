"""PSY-TaLiRo as a peer falsifier: its optimizers minimising a black-box cost at a fixed budget.

Owns one thing: running PSY-TaLiRo's own optimizers, through PSY-TaLiRo's own driver, on a cost
``evaluate(x)`` over a box, with at most ``budget`` calls of ``evaluate``, and handing back the
values in call order, so a benchmark can set our falsifier against PSY-TaLiRo's at the same budget.
It does not know about scenarios, campaigns or our search: the caller passes the cost function.

Written against PSY-TaLiRo 3.2.0 (``pip install psy-taliro==3.2.0``, import name ``staliro``; not
a project dependency, so it is imported only when ``run_peer`` runs). The 3.x API differs from
1.x: the driver is ``staliro.staliro(cost_fn, optimizer, options)`` (or the equivalent
``staliro.test``), where ``cost_fn`` is a ``staliro.CostFunc`` whose ``evaluate(inputs)`` returns a
``staliro.Result(value, extra)``; that cost function stands in for the model and specification
pair, and its value is the cost the optimizer minimises. ``staliro.TestOptions`` holds the input
space (one ``static_inputs`` interval per dimension, named ``x0``, ``x1``, ... in order), the budget
(``iterations``, PSY-TaLiRo's name for the number of samples in a run), ``runs=1`` and the seed.
The optimizer picks every point; this module only passes it on (as a copy, clipped to the bounds,
which is a no-op guard against floating-point rounding at an upper bound) and records the cost.

Methods (``PEER_METHODS``):

- ``uniform-random``: ``staliro.optimizers.UniformRandom()`` with no ``min_cost``, so it never stops
  early: it draws all ``budget`` points up front, uniformly in the box from
  ``numpy.random.default_rng(run_seed)``, and evaluates them in order, exactly ``budget`` calls.
- ``dual-annealing``: ``staliro.optimizers.DualAnnealing()`` with no ``min_cost``: SciPy's
  ``scipy.optimize.dual_annealing`` as PSY-TaLiRo 3.2 configures it, with ``maxfun=budget``,
  ``rng=run_seed``, ``no_local_search=True`` (plain generalised simulated annealing: no L-BFGS-B
  local search, so no evaluations spent on finite-difference gradients) and SciPy's defaults
  otherwise: ``maxiter=1000``, ``initial_temp=5230``, ``restart_temp_ratio=2e-5``,
  ``visit=2.62``, ``accept=-5.0``, random start point. One call goes to the start point; then
  each "iteration" is one strategy chain of ``2 * dim`` evaluations (the first ``dim`` visits move
  every coordinate, the next ``dim`` one coordinate each), and SciPy stops as soon as its call count
  reaches ``maxfun``, so a run makes exactly ``budget`` calls (as long as ``budget`` is at least 2
  and at most ``1 + 2 * dim * 1000``; beyond that SciPy ends at ``maxiter`` with fewer). If the
  start point's cost is not finite SciPy redraws it, up to 1000 times, without looking at
  ``maxfun``: each redraw is a call and counts against the budget.

Seeds: ``TestOptions`` requires a seed > 0, so ``seed`` (>= 0) is passed as ``seed + 1``; the
driver then draws the run's seed as ``default_rng(seed + 1).integers(0, 2**32 - 1)`` and gives it to
the optimizer. Same arguments (and a deterministic ``evaluate``), same points, same list.

Exact budget: calls are counted here. The optimizers above never ask for more than ``budget``
except in SciPy's corners (``budget == 1``; redraws of a non-finite start point); if one asks for
call ``budget + 1``, ``evaluate`` is not called: the run is stopped by raising a private exception
out of the optimizer, caught here, and the values so far (exactly ``budget``) are returned. So the
list has at most ``budget`` entries and ``evaluate`` is never called more than that.

Single process and quiet: ``processes`` and ``threads`` are left unset (no worker pool; every call
runs in this thread, in order), PSY-TaLiRo prints nothing, and its loggers (``staliro.*``, debug
messages only) are set to WARNING unless the caller has set a level on ``staliro`` already.

Overhead: PSY-TaLiRo adds about 0.15 ms per call (measured here at budgets 40 to 4000, 3-D, both
methods), two thirds of it its formatting of each sample for a debug message that is built even
when that log is off; plus about 1 s to import it the first time. Nothing against 0.25 s calls.

    python benchmarks/psytaliro_peer.py    # self-check: both methods, 3-D quadratic, budget 40
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

PEER_METHODS = ("uniform-random", "dual-annealing")

PSY_TALIRO_VERSION = "3.2.0"


class _BudgetExhausted(Exception):
    """Raised through PSY-TaLiRo's optimizer when it asks for a call beyond the budget."""


def _import_staliro() -> Any:
    try:
        import staliro
        import staliro.optimizers
    except ImportError as exc:  # pragma: no cover - depends on the machine
        raise ImportError(
            f"the PSY-TaLiRo peer needs psy-taliro {PSY_TALIRO_VERSION} "
            f"(pip install psy-taliro=={PSY_TALIRO_VERSION})"
        ) from exc
    logger = logging.getLogger("staliro")
    if logger.level == logging.NOTSET:
        logger.setLevel(logging.WARNING)
    return staliro


def run_peer(
    method: str,
    bounds: Sequence[tuple[float, float]],
    evaluate: Callable[[np.ndarray], float],
    budget: int,
    seed: int,
) -> list[float]:
    """Run PSY-TaLiRo's `method` optimizer minimising `evaluate(x)` (x: a float vector inside
    `bounds`, one interval per dimension) with at most `budget` calls of `evaluate`; return
    the values `evaluate` returned, in call order."""
    if method not in PEER_METHODS:
        raise ValueError(f"unknown PSY-TaLiRo method {method!r}; expected one of {PEER_METHODS}")
    if budget < 0:
        raise ValueError(f"budget must be >= 0, got {budget}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    lower = np.array([float(lo) for lo, _ in bounds])
    upper = np.array([float(hi) for _, hi in bounds])
    if lower.size == 0 or not np.all(np.isfinite(lower) & np.isfinite(upper) & (lower < upper)):
        raise ValueError(f"bounds must be one finite interval (lo < hi) per dimension: {bounds}")
    if budget == 0:
        return []

    staliro = _import_staliro()
    names = [f"x{i}" for i in range(lower.size)]
    values: list[float] = []

    class _Cost(staliro.CostFunc):
        """The cost PSY-TaLiRo minimises: `evaluate` at the point its optimizer chose."""

        def evaluate(self, inputs: Any) -> Any:
            if len(values) >= budget:
                raise _BudgetExhausted
            x = np.clip(np.array([inputs.static[name] for name in names]), lower, upper)
            cost = float(evaluate(x))
            values.append(cost)
            return staliro.Result(cost, None)

    if method == "uniform-random":
        optimizer = staliro.optimizers.UniformRandom()
    else:
        optimizer = staliro.optimizers.DualAnnealing()
    options = staliro.TestOptions(
        static_inputs={name: (lo, hi) for name, lo, hi in zip(names, lower, upper, strict=True)},
        iterations=budget,
        runs=1,
        seed=seed + 1,
    )
    with contextlib.suppress(_BudgetExhausted):
        staliro.staliro(_Cost(), optimizer, options)
    return values


class _Quadratic:
    """sum((x - 0.3)**2), checking each point is in [0, 1]^3 and timing the calls themselves."""

    def __init__(self) -> None:
        self.calls = 0
        self.seconds = 0.0

    def __call__(self, x: np.ndarray) -> float:
        start = time.perf_counter()
        self.calls += 1
        if x.shape != (3,) or np.any(x < 0.0) or np.any(x > 1.0):
            raise AssertionError(f"point outside the bounds: {x}")
        value = float(np.sum((x - 0.3) ** 2))
        self.seconds += time.perf_counter() - start
        return value


def _self_check() -> int:
    """Both methods on sum((x - 0.3)**2) over [0, 1]^3, budget 40, seeds 0 and 1."""
    bounds = [(0.0, 1.0)] * 3
    budget = 40
    _import_staliro()  # so that the first run's timing leaves out the import (about 1 s)
    ok = True
    for method in PEER_METHODS:
        for seed in (0, 1):
            func = _Quadratic()
            start = time.perf_counter()
            first = run_peer(method, bounds, func, budget, seed)
            overhead_us = (time.perf_counter() - start - func.seconds) / budget * 1e6
            second = run_peer(method, bounds, _Quadratic(), budget, seed)
            same = first == second
            exact = len(first) == budget == func.calls
            print(
                f"{method:15s} seed {seed}: best {min(first):.6f} in {func.calls} calls, "
                f"deterministic {same}, PSY-TaLiRo overhead {overhead_us:.0f} us/call"
            )
            ok = ok and same and exact
    # SciPy's dual annealing would make 2 calls at maxfun=1; the budget guard stops it at 1.
    edge = _Quadratic()
    edge_values = run_peer("dual-annealing", bounds, edge, 1, 0)
    print(f"dual-annealing budget 1: {edge.calls} call, {len(edge_values)} value")
    ok = ok and edge.calls == len(edge_values) == 1
    print("self-check", "passed" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(_self_check())
