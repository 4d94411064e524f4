"""The ``rcm-bench`` command line. Parses arguments, calls the library, renders its results.

Bad input (an unknown option, a value out of range, an invalid robot file) is one line on stderr
naming what is wrong and what is allowed, with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Collection, Sequence
from dataclasses import asdict
from typing import TYPE_CHECKING

from fault_scenarios.cli.parsers import build_parser
from reports.errors import ReportError
from safety_core.controller_methods import METHODS
from safety_core.validation import ConfigError

if TYPE_CHECKING:
    from fault_scenarios.scenarios.ideal_pivot import PivotResult

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 3
EXIT_INCONCLUSIVE = 4
"""The regression gate could neither pass nor fail the candidate: too few runs to detect the
minimum effect (or to show non-inferiority); the verdict names the runs needed."""
PAPER_LAMBDAS = (1.0, 0.8, 0.6)
JUDGED_PIVOT_METHODS = ("proposed", "closed-loop-dk", "qp-rcm")
"""The controllers ``pivot`` holds to eps2 (the paper's and its reference are reported)."""
LOGGER = logging.getLogger("rcm-bench")
CAMPAIGN_COMMANDS = ("scenarios", "run", "search", "estimate", "replay")
"""Handled by :mod:`fault_scenarios.cli.campaign_commands`, imported only when one runs."""
SIMULATING_COMMANDS = ("run", "search", "estimate", "replay")
"""Commands that run the compiled kernels (announced before they first compile)."""
REPORT_COMMANDS = ("report", "baseline", "compare", "export")
"""Handled by :mod:`fault_scenarios.cli.report_commands`, likewise."""
PLAN_COMMANDS = ("plan",)
"""Handled by :mod:`fault_scenarios.cli.plan_command`: arithmetic, no store, no simulation."""


def _render_pivot_table(results: Sequence[PivotResult], robot_name: str) -> str:
    spec = results[0].spec
    lines = [
        f"{spec.amplitude_deg:g}° pivot at {spec.speed_deg_s:g} °/s about {spec.axis}, ideal plant "
        f"(motors reach targets exactly), robot {robot_name}",
        f"{'method':<14} {'λ':>4} {'done':>5} {'swept °':>8} {'loops':>6} {'°/s':>6} "
        f"{'e_rcm end µm':>13} {'e_rcm mid µm':>13} {'d_rcm µm':>9} {'halvings':>9}",
    ]
    for r in results:
        lines.append(
            f"{r.spec.method:<14} {r.spec.lambda_ratio:>4.2f} {'yes' if r.completed else 'NO':>5} "
            f"{r.swept_deg:>8.2f} {r.loops:>6d} {r.reached_deg_s:>6.2f} "
            f"{r.worst_rcm_error_end_m * 1e6:>13.4f} "
            f"{r.worst_rcm_error_mid_m * 1e6:>13.4f} {r.worst_rcm_deviation_m * 1e6:>9.4f} "
            f"{r.halvings:>9d}" + (f"  stopped: {r.stopped_by}" if r.stopped_by else "")
        )
    worst = max(results, key=lambda r: r.worst_rcm_deviation_m)
    lines.append(
        f"worst RCM deviation: {worst.worst_rcm_deviation_m * 1e6:.4f} µm "
        f"({worst.worst_rcm_deviation_m * 1e3:.6f} mm; {worst.spec.method}, "
        f"λ = {worst.spec.lambda_ratio:g})"
    )
    return "\n".join(lines)


def _run_pivot(args: argparse.Namespace) -> int:
    from fault_scenarios.scenarios.ideal_pivot import PivotSpec, run_ideal_pivot
    from safety_core.kinematics import RobotModel
    from safety_core.robot_description import load_robot_description

    description = load_robot_description(args.robot)
    model = RobotModel(description)
    methods = _pivot_methods(args)
    lambdas = tuple(args.lambdas) if args.lambdas else PAPER_LAMBDAS
    results = []
    for method in methods:
        for lam in lambdas:
            spec = PivotSpec(
                lambda_ratio=lam,
                speed_deg_s=args.speed_deg_s,
                amplitude_deg=args.amplitude_deg,
                axis=args.axis,
                method=method,
            )
            results.append(run_ideal_pivot(spec, model))
    tolerance = results[0].spec.controller_params.rcm_tolerance_m
    # The reference method is reported, not judged: without the bench's correction it keeps
    # every loop's Newton residual, which adds up over a pivot (SPEC §3 as printed).
    ok = all(r.completed for r in results) and all(
        r.worst_rcm_error_mid_m <= tolerance and r.worst_rcm_error_end_m <= tolerance
        for r in results
        if r.spec.method in JUDGED_PIVOT_METHODS
    )
    if args.json:
        payload = {
            "robot": description.name,
            "robot_source": description.source,
            "passed": ok,
            "results": [
                {
                    **{k: v for k, v in asdict(r).items() if k != "spec"},
                    "reached_deg_s": r.reached_deg_s,
                    "spec": asdict(r.spec),
                }
                for r in results
            ],
        }
        print(json.dumps(payload, indent=2))
    else:
        print(_render_pivot_table(results, description.name))
    return EXIT_OK if ok else EXIT_FAILED


def _pivot_methods(args: argparse.Namespace) -> tuple[str, ...]:
    return METHODS if args.method in ("all", "both") else (args.method,)


def _announce_compilation(args: argparse.Namespace, methods: Collection[str]) -> None:
    from fault_scenarios.cli.kernel_cache import compile_notice, uncompiled_kernels

    notice = compile_notice(uncompiled_kernels(methods))
    if notice is not None and not args.quiet:
        print(notice, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    quiet = args.command in CAMPAIGN_COMMANDS
    level = args.log_level or (
        "ERROR" if args.quiet else "INFO" if args.verbose else "ERROR" if quiet else "WARNING"
    )
    args.log_level = level
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if args.command is None:
        parser.print_help()
        return EXIT_OK
    try:
        if args.command == "pivot":
            import fault_scenarios.scenarios.ideal_pivot  # noqa: F401  (its kernels, for the notice)

            _announce_compilation(args, _pivot_methods(args))
            return _run_pivot(args)
        if args.command in CAMPAIGN_COMMANDS:
            from fault_scenarios.cli import campaign_commands

            if args.command in SIMULATING_COMMANDS:
                # Announced by the command once its input is valid: bad input stays one line.
                args.announce_compilation = lambda methods: _announce_compilation(args, methods)
            return campaign_commands.COMMANDS[args.command](args)
        if args.command in REPORT_COMMANDS:
            from fault_scenarios.cli import report_commands

            return report_commands.COMMANDS[args.command](args)
        if args.command in PLAN_COMMANDS:
            from fault_scenarios.cli import plan_command

            return plan_command.COMMANDS[args.command](args)
    except (ConfigError, ReportError) as error:
        print(f"rcm-bench {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as error:  # a path that cannot be written or read: bad input, one line
        where = f"{error.filename}: " if error.filename else ""
        print(
            f"rcm-bench {args.command}: error: {where}{error.strerror or error} (finished runs "
            "are kept)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except Exception as error:  # a defect, not a finding: never exit 1 ("a requirement fails")
        LOGGER.debug("internal error", exc_info=True)
        print(
            f"rcm-bench {args.command}: internal error: {type(error).__name__}: {error} "
            "(finished runs are kept; --log-level DEBUG shows the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL_ERROR
    parser.error(f"unknown command {args.command!r}")
