"""The campaign commands of ``rcm-bench``: ``scenarios``, ``run`` and ``replay``.

Argument parsing and rendering only: the work is in :mod:`fault_scenarios.campaigns` (the
plan, the runner, the store). Exit codes: 0 every requirement holds and every target set is
shown (replay: the run reproduced: bit-identical on the platform that recorded it, within the
stated tolerance on another), 1 some requirement fails or a target is exceeded (replay: it did
not reproduce), 2 bad input, 4 a target is neither shown nor exceeded (more runs would tell),
128 + the signal when interrupted (Ctrl-C, SIGTERM, SIGHUP).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fault_scenarios.campaigns.campaign import (
    INSERTION_CHANNELS,
    RunRecord,
    RunSpec,
    ScenarioRef,
    check_stated_alike,
    execute_run,
    plan,
    requirements_of,
    resolve_scenario,
    resolve_scenarios,
)
from fault_scenarios.campaigns.claims import check_targets_checked, parse_claims
from fault_scenarios.campaigns.interruption import interrupts_as_keyboard
from fault_scenarios.campaigns.reproducibility import describe_platform, replay_check
from fault_scenarios.campaigns.runner import (
    CampaignConfig,
    resume_extends,
    run_campaign,
    summarise,
    write_summary,
)
from fault_scenarios.campaigns.store import CampaignStore
from fault_scenarios.faults.taxonomy import FAULT_TYPES
from fault_scenarios.scenarios.registry import scenario_ids, spec
from fault_scenarios.scenarios.requirements import REQUIREMENTS
from fault_scenarios.scenarios.suites import DEFAULT_SUITE, SUITES
from fault_scenarios.simulation.closed_loop import SimulationResult
from reports.campaign_results import scenario_epsilon_mm
from reports.evidence import joint_confidence, percent
from reports.units import format_mm, format_value
from safety_core.validation import ConfigError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INCONCLUSIVE = 0, 1, 2, 4
OUTCOME_EXITS = {"pass": EXIT_OK, "fail": EXIT_FAILED, "inconclusive": EXIT_INCONCLUSIVE}


# -- scenarios --------------------------------------------------------------------------------


def _scenarios(args: argparse.Namespace) -> int:
    listing = []
    for scenario_id in scenario_ids():
        entry = spec(scenario_id)
        listing.append(
            {
                "id": scenario_id,
                "doc": entry.doc,
                "tags": list(entry.tags),
                "parameters": {
                    name: {
                        "default": p.default,
                        "allowed": list(p.allowed),
                        "range": p.is_range,
                        "doc": p.doc,
                    }
                    for name, p in entry.parameters.items()
                },
            }
        )
    suites = [
        {
            "id": suite.id,
            "doc": suite.doc,
            "members": [{"scenario": m, "overrides": dict(o)} for m, o in suite.members],
        }
        for suite in SUITES.values()
    ]
    if args.json:
        print(json.dumps({"scenarios": listing, "suites": suites}, indent=2))
        return EXIT_OK
    width = max(len(s["id"]) for s in listing + suites)
    for item in listing:
        print(f"{item['id']:<{width}}  {item['doc']}")
    print("\nsuites (run as one campaign):")
    for item in suites:
        print(f"{item['id']:<{width}}  {item['doc']} ({len(item['members'])} scenarios)")
    print(
        f"\n{len(listing)} scenarios, {len(suites)} suites; `rcm-bench scenarios --json` lists "
        "their parameters and members."
    )
    return EXIT_OK


# -- run --------------------------------------------------------------------------------------


def parse_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``key=value`` pairs; a value is read as a TOML scalar (0.6, true, "x"), else a string."""
    overrides: dict[str, Any] = {}
    for pair in pairs:
        key, equals, text = pair.partition("=")
        if not equals or not key:
            raise ConfigError("--set", f"expects KEY=VALUE, got {pair!r}")
        try:
            value = tomllib.loads(f"value = {text}")["value"]
        except tomllib.TOMLDecodeError:
            value = text
        overrides[key.strip()] = value
    return overrides


class _ProgressBar:
    """A tqdm bar on stderr when it is a terminal, plain periodic lines otherwise; drawn from
    the first finished run on (bad input draws nothing)."""

    def __init__(self, total: int, already: int = 0, quiet: bool = False) -> None:
        self.total, self.already, self.quiet = total, already, quiet
        self.worst_mm = 0.0
        self._bar: Any = None

    def __call__(self, record: RunRecord, done: int, total: int) -> None:
        if self.quiet:
            return
        if math.isfinite(record.worst_true_deviation_m):
            self.worst_mm = max(self.worst_mm, record.worst_true_deviation_m * 1e3)
        if not sys.stderr.isatty():
            # A pipe or a CI log: a plain line every tenth of the runs, no carriage returns.
            step = max(1, self.total // 10)
            if done == self.total or (done - self.already) % step == 0:
                print(
                    f"{done}/{self.total} runs, worst true deviation {self.worst_mm:.3f} mm",
                    file=sys.stderr,
                    flush=True,
                )
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                initial=self.already,
                unit="run",
                file=sys.stderr,
                dynamic_ncols=True,
            )
        self._bar.n = done
        self._bar.set_postfix_str(f"worst true deviation {self.worst_mm:.3f} mm", refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _summarise_interrupted(directory: str) -> int:
    """Write the summary of what an interrupted campaign stored (marked incomplete); the
    number of runs stored."""
    store = CampaignStore(directory)
    if not store.exists():
        return 0
    with store.open():
        done = len(store.stored_run_ids())
        summary = summarise(store) if done else None
    if summary is not None:
        write_summary(directory, summary)
    return done


def _announce_compilation(args: argparse.Namespace, refs: Sequence[ScenarioRef]) -> None:
    """The kernel-compilation notice, once the command's input has been checked, for the
    kernels the controllers of ``refs`` run."""
    announce = getattr(args, "announce_compilation", None)
    if announce is not None:
        announce(_controllers(refs))


def _controllers(refs: Sequence[ScenarioRef]) -> set[str]:
    """The controller methods the scenarios run (a ``--set`` or suite's, else the scenario's)."""
    methods = set()
    for ref in refs:
        method = ref.overrides.get("method")
        if method is None:
            scenario = ref.build()
            method = (getattr(scenario, "settings", None) or {}).get("method") or getattr(
                scenario, "method", "proposed"
            )
        methods.add(str(method))
    return methods


def _run(args: argparse.Namespace) -> int:
    overrides = parse_overrides(args.overrides)
    names = args.scenarios or [DEFAULT_SUITE]
    refs = resolve_scenarios(names, overrides)
    claims = parse_claims(args.targets, args.confidence)
    built = [ref.build() for ref in refs]
    check_stated_alike(built)
    if claims.targets:
        check_targets_checked(claims, [requirements_of(scenario) for scenario in built])
    config = CampaignConfig(
        refs,
        args.runs,
        args.seed,
        args.workers,
        args.scheduler,
        requested=tuple(names),
        claims=claims,
    )
    store = CampaignStore(args.out)
    already = 0
    if args.resume and store.exists():
        with store.open():
            if not resume_extends(store, config):
                store.check_same_campaign(config.config_hash)
            already = len(store.stored_run_ids())
    total = args.runs * len(refs)
    _announce_compilation(args, refs)
    bar = _ProgressBar(total, already, args.quiet)
    with interrupts_as_keyboard() as interruption:
        try:
            outcome = run_campaign(
                config, args.out, resume=args.resume, progress=bar, traces=args.traces
            )
        except KeyboardInterrupt:
            bar.close()
            done = _summarise_interrupted(args.out)
            print(
                f"rcm-bench run: interrupted ({interruption.name}); {done} of {total} runs are "
                f"stored in {args.out} with a summary marked incomplete: `rcm-bench run ... "
                "--resume` runs the rest",
                file=sys.stderr,
            )
            return interruption.exit_code
        finally:
            bar.close()
    if args.json:
        print(json.dumps(outcome.summary, indent=2, sort_keys=True))
    else:
        print(render_summary(outcome.summary, args.out))
    return campaign_exit(outcome.summary)


def campaign_exit(summary: dict[str, Any]) -> int:
    """0 pass, 1 a requirement fails or a target is exceeded, 4 a target not yet shown (a
    summary written before outcomes were kept: by ``passed``)."""
    outcome = summary.get("outcome") or ("pass" if summary["passed"] else "fail")
    return OUTCOME_EXITS[outcome]


def unseen_fault_notes(summary: dict[str, Any]) -> list[str]:
    """Per scenario, the runs whose faults never became visible to the monitors: FAULT-ESTOP
    tested nothing in them (the table's "untested" column), and why, by fault type."""
    lines = []
    for key, s in summary["scenarios"].items():
        runs = s.get("runs_with_unseen_faults")
        if not runs:
            continue
        by_type = s.get("unseen_faults") or {}
        why = "; ".join(
            f"{name} in {count}: "
            + (FAULT_TYPES[name].unseen_reason if name in FAULT_TYPES else "never visible")
            for name, count in by_type.items()
        )
        lines.append(
            f"note: in {runs} of {s['runs']} run(s) of {key} a fault never became visible to "
            f"the monitors, so FAULT-ESTOP tested nothing there ({why or 'never visible'}); "
            "RCM-TRUE and the other requirements judged those runs as usual"
        )
    return lines


def controller_fault_notes(summary: dict[str, Any]) -> list[str]:
    """Per scenario, the runs whose RCM controller faulted and was held and e-stopped."""
    return [
        f"note: the RCM controller faulted in {s['controller_fault_runs']} of {s['runs']} "
        f"run(s) of {key} and was held and e-stopped (first: {s['controller_fault_first']})"
        for key, s in summary["scenarios"].items()
        if s.get("controller_fault_runs")
    ]


def render_summary(summary: dict[str, Any], directory: str) -> str:
    width = max([28, *(len(key) for key in summary["scenarios"])])
    confidence = _campaign_confidence(summary)
    mixed = confidence is None and any(
        entry.get("evidence")
        for s in summary["scenarios"].values()
        for entry in s["requirements"].values()
    )
    bound = f"P ≤ ({percent(confidence)})" if confidence is not None else "P ≤"
    lines = [
        f"campaign {directory}: seed {summary['seed']}, config {summary['config_hash']}, "
        f"rcm-bench {summary['package_version']} ({summary['git_revision'] or 'no git'})",
        f"{summary['runs']} runs, {summary['simulated_s']:.0f} s simulated in "
        f"{summary['wall_s']:.1f} s wall",
        overrides_line(summary),
        f"{'scenario':<{width}} {'runs':>4} {'worst mm':>9} {'p50 mm':>7} {'p99 mm':>7} "
        f"{'e-stops':>7} {'untested':>8} {bound:>13}  verdict",
    ]
    for key, s in summary["scenarios"].items():
        requirements = s["requirements"].items()
        failed = [r for r, v in requirements if _outcome(v) == "fail"]
        accepted = [r for r, v in requirements if _outcome(v) == "accepted"]
        unshown = [r for r, v in requirements if _outcome(v) == "inconclusive"]
        verdict = "pass" if not failed else "FAIL " + ", ".join(failed)
        if unshown:
            verdict += ("; " if failed else " but ") + "target not shown: " + ", ".join(unshown)
        if accepted:
            verdict += " (accepted residual risk: " + ", ".join(accepted) + ")"
        worst = s["worst_true_deviation_mm"]
        epsilon = scenario_epsilon_mm(summary, key)
        lines.append(
            f"{key:<{width}} {s['runs']:>4} {format_mm(worst, epsilon):>9} "
            f"{format_mm(s['p50_true_deviation_mm'], epsilon):>7} "
            f"{format_mm(s['p99_true_deviation_mm'], epsilon):>7} {s['estop_count']:>7} "
            f"{s.get('runs_with_unseen_faults', 0):>8} {_weakest_bound(s, mixed):>13}  {verdict}"
        )
    lines.extend(unseen_fault_notes(summary))
    lines.extend(controller_fault_notes(summary))
    lines.extend(target_lines(summary))
    risks = summary.get("residual_risks", [])
    if risks:
        lines.append(
            "accepted residual risks (hazards the robot cannot sense, declared in the scenario "
            "files):"
        )
        lines.extend(f"  {line}" for line in (residual_risk_line(r) for r in risks))
    lines.append(evidence_line(summary))
    outcome = summary.get("outcome") or ("pass" if summary["passed"] else "fail")
    if outcome == "fail":
        lines.append("some requirement FAILS (exit 1)")
    elif outcome == "inconclusive":
        needed = runs_to_show_targets(summary)
        lines.append(
            "no requirement fails, but a target is not shown yet (exit 4)"
            + (
                ""
                if needed is None
                else f": --resume with --runs {needed:,} would show the targets if the "
                "further runs have no failure and the requirements apply as often as so far"
            )
        )
    elif any(r["runs_failed"] for r in risks):
        lines.append("no requirement fails but the accepted residual risks above")
    else:
        lines.append("no requirement failed in any run")
    lines.append(f"summary: {Path(directory) / 'summary.json'}")
    return "\n".join(lines)


def _outcome(entry: dict[str, Any]) -> str:
    """A requirement's outcome (a summary written before outcomes were kept: from passed)."""
    if "outcome" in entry:
        return str(entry["outcome"])
    if entry["passed"]:
        return "pass"
    return "accepted" if entry.get("residual_risk") else "fail"


def _campaign_confidence(summary: dict[str, Any]) -> float | None:
    """The confidence of the summary's claims when they share one (None: none, or mixed)."""
    levels = {
        entry["evidence"]["confidence"]
        for s in summary["scenarios"].values()
        for entry in s["requirements"].values()
        if entry.get("evidence")
    }
    return levels.pop() if len(levels) == 1 else None


def _weakest_bound(scenario: dict[str, Any], mixed: bool = False) -> str:
    """The largest one-sided upper bound of the scenario's requirements (the weakest claim),
    with its confidence when the campaign's claims have several."""
    judged = [
        entry["evidence"]
        for entry in scenario["requirements"].values()
        if entry.get("evidence") and entry["evidence"]["runs"]
    ]
    if not judged:
        return "-"
    weakest = max(judged, key=lambda e: e["upper"])
    bound = percent(weakest["upper"], "up")
    return f"{bound} @{percent(weakest['confidence'])}" if mixed else bound


def target_lines(summary: dict[str, Any]) -> list[str]:
    """Each scenario x requirement with a target: the evidence and the target's verdict."""
    lines = []
    for key, s in summary["scenarios"].items():
        for name, entry in s["requirements"].items():
            evidence = entry.get("evidence") or {}
            if evidence.get("target") is not None:
                lines.append(f"  {key} {name}: {evidence['statement']}")
    return ["targets (one-sided exact Clopper-Pearson bounds):", *lines] if lines else []


def evidence_line(summary: dict[str, Any]) -> str:
    """What the campaign's runs show, in one line: the campaign's weakest claim, and its
    targets with the confidence at which they hold together."""
    judged = [
        (key, name, entry["evidence"])
        for key, s in summary["scenarios"].items()
        for name, entry in s["requirements"].items()
        if entry.get("evidence") and entry["evidence"]["runs"]
    ]
    if not judged:
        return "evidence: none (a search's runs are chosen, not drawn: no probability is shown)"
    key, name, weakest = max(judged, key=lambda item: item[2]["upper"])
    targets = [
        entry["evidence"]
        for s in summary["scenarios"].values()
        for entry in s["requirements"].values()
        if (entry.get("evidence") or {}).get("target") is not None
    ]
    claim = (
        f"evidence: the weakest claim is {key} {name}: {weakest['statement']} "
        "(one-sided exact bound; runs of one scenario independent, each with its own seed)"
    )
    if not targets:
        return claim + "; no target set (--target P, or a target in the scenario file)"
    shown = sum(1 for e in targets if e["target_verdict"] == "shown")
    together = joint_confidence([e["confidence"] for e in targets])
    jointly = (
        f", all of them together at {percent(together)} or more (Bonferroni)"
        if len(targets) > 1 and together > 0
        else ""
    )
    return claim + f"; {shown} of {len(targets)} target(s) shown, each at its confidence{jointly}"


def runs_to_show_targets(summary: dict[str, Any]) -> int | None:
    """The runs per scenario that would show every target not shown yet, if the further runs
    have no failure and the requirements apply as often as so far (None: none can be
    estimated)."""
    needed = [
        s["runs"] + (e["more_scenario_runs"] if e.get("more_scenario_runs") else e["more_runs"])
        for s in summary["scenarios"].values()
        for entry in s["requirements"].values()
        if (e := entry.get("evidence") or {}).get("target_verdict") == "not shown"
        and e.get("more_runs") is not None
    ]
    return max(needed) if needed else None


def overrides_line(summary: dict[str, Any]) -> str:
    """The ``--set`` overrides the campaign ran under, or that there were none."""
    overrides = (summary.get("configuration") or {}).get("overrides") or {}
    if not overrides:
        return "overrides: none (every scenario at its own settings)"
    return "overrides (--set): " + ", ".join(f"{k}={v}" for k, v in overrides.items())


def residual_risk_line(risk: dict[str, Any]) -> str:
    """One residual risk with its measured figures: how often and how badly it was violated."""
    requirement = risk["requirement"]
    worst = risk.get("worst")
    figure = "-" if worst is None else _in_unit(worst, requirement)
    violated = (
        f"violated in {risk['runs_failed']} of {risk['runs_applicable']} runs, worst {figure} "
        f"(run {risk['witness_run']})"
        if risk["runs_failed"]
        else f"not violated in {risk['runs_applicable']} runs (worst {figure})"
    )
    return (
        f"{risk['scenario']} {requirement}: {violated}; why: {risk['reason']}; mitigation: "
        f"{risk['mitigation']}"
    )


# -- search ---------------------------------------------------------------------------------


def _search(args: argparse.Namespace) -> int:
    from fault_scenarios.campaigns.worst_case_search import robustness_of, run_search, score

    ref = resolve_scenario(args.scenario, parse_overrides(args.overrides))
    if args.workers < 1:
        raise ConfigError("--workers", f"must be at least 1, got {args.workers}")
    _announce_compilation(args, [ref])
    bar = _ProgressBar(args.budget, quiet=args.quiet)
    with interrupts_as_keyboard() as interruption:
        try:
            outcome = run_search(
                ref,
                args.budget,
                args.seed,
                args.out,
                args.workers,
                progress=bar,
                objective=args.objective,
                optimizer=args.optimizer,
            )
        except KeyboardInterrupt:
            bar.close()
            done = _summarise_interrupted(args.out)
            print(
                f"rcm-bench search: interrupted ({interruption.name}); the {done} runs so far "
                f"are stored in {args.out} with a summary marked incomplete (a search does not "
                "resume: its next generation depends on all of the last one)",
                file=sys.stderr,
            )
            return interruption.exit_code
        finally:
            bar.close()
    best = outcome.best
    if args.json:
        worst_case = {
            "run_id": best.run_id,
            "objective": outcome.objective,
            "score": score(best, outcome.objective),
            "robustness": None
            if outcome.objective == "deviation"
            else robustness_of(best, outcome.objective),
            "first_falsified_run": outcome.first_falsified,
            "worst_true_deviation_m": best.worst_true_deviation_m,
            "point": best.parameters.get("search_point", {}),
            "replay": f"rcm-bench replay {args.out} {best.run_id}",
        }
        print(json.dumps({**outcome.summary, "worst_case": worst_case}, indent=2, sort_keys=True))
        return EXIT_OK if outcome.summary["passed"] else EXIT_FAILED
    print(render_summary(outcome.summary, args.out))
    point = ", ".join(
        f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
        for k, v in best.parameters.get("search_point", {}).items()
    )
    if outcome.objective == "deviation":
        found = f"true deviation {best.worst_true_deviation_m * 1e3:.3f} mm"
    else:
        found = f"{outcome.objective} robustness {_robustness_text(best, outcome)}"
    falsified = (
        "no run falsified it"
        if outcome.first_falsified is None
        else f"first falsified by run {outcome.first_falsified}"
    )
    print(
        f"worst case: run {best.run_id}, {found} at {point}; {falsified}; replay: rcm-bench "
        f"replay {args.out} {best.run_id}"
    )
    return EXIT_OK if outcome.summary["passed"] else EXIT_FAILED


def _in_unit(value: float, requirement: str) -> str:
    unit = REQUIREMENTS[requirement].unit if requirement in REQUIREMENTS else ""
    # Deviations in mm, as the paper gives them (eps = 1 mm); depths and lateral motion in µm.
    reference = 1e-3 if requirement == "RCM-TRUE" else 1e-5
    return format_value(value, unit, reference=reference)


def _robustness_text(best: Any, outcome: Any) -> str:
    """The worst run's robustness in its formula's unit (mm for RCM-TRUE, as the paper gives
    deviations; other lengths in µm)."""
    from fault_scenarios.campaigns.worst_case_search import robustness_of

    value = robustness_of(best, outcome.objective)
    unit = (
        outcome.summary.get("requirements", {})
        .get(outcome.objective, {})
        .get("robustness_unit", "")
    )
    if unit == "m":
        reference = 1e-3 if outcome.objective == "RCM-TRUE" else 1e-5
        return format_value(value, "m", reference=reference)
    return f"{value:.4g} {unit}".strip()


# -- estimate ---------------------------------------------------------------------------------


def _estimate(args: argparse.Namespace) -> int:
    from fault_scenarios.campaigns.rare_event import (
        EstimateConfig,
        check_estimable,
        run_estimate,
    )

    ref = resolve_scenario(args.scenario, parse_overrides(args.overrides))
    config = EstimateConfig(
        scenario=ref,
        requirement=args.requirement,
        budget=args.budget,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        requested=(args.scenario,),
    )
    check_estimable(config)
    _announce_compilation(args, [ref])
    bar = _ProgressBar(2 * args.budget, quiet=args.quiet)
    with interrupts_as_keyboard() as interruption:
        try:
            result = run_estimate(config, args.out, resume=args.resume, progress=bar)
        except KeyboardInterrupt:
            bar.close()
            done = _summarise_interrupted(args.out)
            print(
                f"rcm-bench estimate: interrupted ({interruption.name}); {done} runs are stored "
                f"in {args.out} with a summary marked incomplete: `rcm-bench estimate ... "
                "--resume` finishes it",
                file=sys.stderr,
            )
            return interruption.exit_code
        finally:
            bar.close()
    data = result.as_dict()
    if args.json:
        print(json.dumps({**data, "directory": args.out}, indent=2, sort_keys=True))
    else:
        print(render_estimate(data, args.out))
    return EXIT_OK if result.trustworthy else EXIT_FAILED


def _probability(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def render_estimate(data: dict[str, Any], directory: str) -> str:
    """An estimate's result in a few lines: both methods, the diagnostics, the verdict."""
    diagnostics = data["diagnostics"]
    check = data["cross_check"]
    check_figures = check["diagnostics"]
    lines = [
        f"estimate {directory}: P({data['scenario']} violates {data['requirement']}), seed "
        f"{data['seed']}, budget {data['budget']} runs per method",
        f"  importance sampling: {_probability(data['probability'])} (95 % "
        f"[{_probability(data['ci_low'])}, {_probability(data['ci_high'])}]) in {data['runs']} "
        f"runs, {diagnostics['failures']} failing; {diagnostics['stages']} stages fitted the "
        f"proposal in {diagnostics['adaptation_runs']} runs; effective failing runs "
        f"{diagnostics['ess_failures']:.1f}, largest weight "
        f"{100 * diagnostics['max_weight_share']:.1f} % of the estimate"
        + ("; WEIGHTS DEGENERATE: the interval is not to be trusted" if data["degenerate"] else ""),
        *(
            [
                "  final runs by choice (stratified): "
                + ", ".join(
                    " ".join(f"{k}={v}" for k, v in cell["choices"].items()) + f": {cell['runs']}"
                    for cell in diagnostics["allocation"]
                )
            ]
            if len(diagnostics.get("allocation", [])) > 1
            else []
        ),
        f"  subset simulation (cross-check): {_probability(check['probability'])} (95 % "
        f"[{_probability(check['ci_low'])}, {_probability(check['ci_high'])}]) in "
        f"{check['runs']} runs, {len(check_figures['level_fractions'])} levels"
        + ("" if check_figures["reached_failure_level"] else "; did not reach a failing run"),
        "  the two intervals " + ("overlap" if data["agree"] else "DO NOT overlap"),
        f"  randomised: {data['randomised']}",
    ]
    lines.extend(f"  assumes: {text}" for text in data["assumptions"])
    if data["failing_runs"]:
        lines.append(
            f"replay a failing run: rcm-bench replay {directory} {data['failing_runs'][0]}"
        )
    lines.append(
        "no check objected (exit 0): the weights did not degenerate and the cross-check "
        "agrees, which does not rule out a failure region the proposal missed"
        if data["trustworthy"]
        else "NOT trustworthy (exit 1): "
        + ("degenerate weights" if data["degenerate"] else "")
        + ("; " if data["degenerate"] and not data["agree"] else "")
        + ("the cross-check does not agree" if not data["agree"] else "")
    )
    lines.append(f"summary: {Path(directory) / 'summary.json'}")
    return "\n".join(lines)


# -- replay -----------------------------------------------------------------------------------


def _replay(args: argparse.Namespace) -> int:
    store = CampaignStore(args.directory)
    if not store.exists():
        raise ConfigError("DIR", f"{args.directory} holds no campaign ({store.path} missing)")
    with store.open():
        identity = store.identity()
        stored = store.record(args.run_id)
    if stored is None:
        raise ConfigError("RUN_ID", f"run {args.run_id} is not stored in {args.directory}")
    refs = [ScenarioRef.from_dict(s) for s in identity["scenarios"]]
    if identity.get("kind") in ("search", "estimate"):
        point = stored.parameters.get("search_point")
        run = RunSpec(stored.run_id, refs[0], stored.index, stored.seed, point)
    else:
        runs = plan(refs, identity["runs_per_scenario"], identity["seed"])
        run = next(r for r in runs if r.run_id == args.run_id)
    _announce_compilation(args, [run.scenario])
    record, result = execute_run(run, keep_result=True)  # type: ignore[misc]
    check = replay_check(stored, record)
    if args.trace:
        if not isinstance(result, SimulationResult):
            raise ConfigError("--trace", f"{run.scenario.key} has no per-loop trace")
        write_trace_csv(result, args.trace)
    if args.json:
        print(
            json.dumps(
                {
                    "run_id": run.run_id,
                    "scenario": run.scenario.label,
                    "index": run.index,
                    "seed": run.seed,
                    "identical": check.comparison.identical,
                    "within_tolerance": check.comparison.within_tolerance,
                    "same_platform": check.same_platform,
                    "reproduced": check.reproduced,
                    "verdict": check.verdict,
                    "relative_tolerance": check.comparison.relative_tolerance,
                    "differences": [
                        {
                            "figure": d.path,
                            "stored": d.expected,
                            "replayed": d.actual,
                            "relative": None if math.isinf(d.relative) else d.relative,
                        }
                        for d in (*check.comparison.mismatches, *check.comparison.differences)
                    ],
                    "recorded_on": stored.platform,
                    "replayed_on": record.platform,
                    "replayed": record.as_dict(),
                    "stored": stored.as_dict(),
                    "trace": args.trace,
                },
                indent=2,
                default=str,
            )
        )
        return EXIT_OK if check.reproduced else EXIT_FAILED
    print(
        f"run {run.run_id} ({run.scenario.key} #{run.index}, seed {run.seed}): worst true "
        f"deviation {record.worst_true_deviation_m * 1e3:.6f} mm (stored "
        f"{stored.worst_true_deviation_m * 1e3:.6f}), e-stop "
        f"{_seconds(record.estop_time_s)} (stored {_seconds(stored.estop_time_s)}): "
        + check.verdict
    )
    if not check.same_platform:
        print(
            f"recorded on {describe_platform(stored.platform)}; replayed on "
            f"{describe_platform(record.platform)}"
        )
    if args.trace:
        print(f"trace: {args.trace} ({len(result.trace.time_s)} loops)")
    return EXIT_OK if check.reproduced else EXIT_FAILED


def _seconds(value: float | None) -> str:
    return "none" if value is None else f"{value:.4f} s"


def write_trace_csv(result: SimulationResult, path: str | Path) -> None:
    """The per-loop trace in mm (deviations, motors) and, for an insertion, its depth channels
    in um."""
    trace = result.trace
    header = [
        "time_s",
        "mode",
        "level",
        "measured_deviation_mm",
        "true_deviation_mm",
        "vmax_scale",
        *(f"commanded_motor{i + 1}_mm" for i in range(5)),
        *(f"measured_motor{i + 1}_mm" for i in range(5)),
        *(f"true_motor{i + 1}_mm" for i in range(5)),
        "trocar_force_n",
        "operating",
    ]
    insertion = result.insertion
    if insertion is not None:
        header += [f"{name.removesuffix('_m')}_um" for name in INSERTION_CHANNELS] + [
            "oct_age_s",
            "insertion_phase",
        ]
    temporary = Path(f"{path}.tmp")
    with temporary.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for i in range(len(trace.time_s)):
            writer.writerow(
                [
                    repr(float(trace.time_s[i])),
                    trace.mode[i],
                    trace.level[i],
                    repr(float(trace.measured_deviation_m[i]) * 1e3),
                    repr(float(trace.true_deviation_m[i]) * 1e3),
                    repr(float(trace.vmax_scale[i])),
                    *(repr(float(v) * 1e3) for v in trace.commanded_motors_m[i]),
                    *(repr(float(v) * 1e3) for v in trace.measured_motors_m[i]),
                    *(repr(float(v) * 1e3) for v in trace.true_motors_m[i]),
                    repr(float(trace.trocar_force_n[i])),
                    int(trace.operating[i]),
                    *(
                        []
                        if insertion is None
                        else [
                            *(
                                repr(float(getattr(insertion, name)[i]) * 1e6)
                                for name in INSERTION_CHANNELS
                            ),
                            repr(float(insertion.oct_age_s[i])),
                            insertion.phase[i],
                        ]
                    ),
                ]
            )
    temporary.replace(path)


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "scenarios": _scenarios,
    "run": _run,
    "replay": _replay,
    "search": _search,
    "estimate": _estimate,
}
LOGGER = logging.getLogger(__name__)
