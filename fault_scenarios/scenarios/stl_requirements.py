"""Requirements in signal temporal logic: each built-in's formula, a user's, and robustness.

Every built-in requirement of :mod:`fault_scenarios.scenarios.requirements` is also written
as an STL formula over the run's signals (:mod:`fault_scenarios.scenarios.run_signals`),
evaluated by rtamt's discrete-time monitor. Its robustness is how far the run was from
violating the requirement, with sign, in the unit of the quantity that decides it (for
``RCM-TRUE``, eps minus the worst true deviation in RCM mode, in metres). A requirement that
did not apply has a vacuous, positive robustness (an indicator's 0.5, or inf).

A robustness of exactly zero is the boundary, where STL's quantitative semantics cannot tell a
strict limit from a non-strict one: each requirement states whether zero passes
(``zero_passes``; a requirement a scenario file adds is judged failed at zero, the cautious
side). The Python checks stay the verdicts of record for the built-ins; the STL verdict beside
each (``stl_passed``) is held to agree with them on the whole catalogue (a test).

A scenario file adds requirements of its own as formulas (:func:`parse_user_requirements`);
they are judged by their robustness alone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import logging
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fault_scenarios.scenarios.requirements import REQUIREMENTS, Verdict, evaluate
from fault_scenarios.scenarios.run_signals import SIGNALS, run_signals
from fault_scenarios.simulation.closed_loop import SimulationResult
from safety_core.supervisor import SupervisorParams
from safety_core.validation import ConfigError

logger = logging.getLogger(__name__)

USER_ID = re.compile(r"^[A-Z][A-Z0-9]*(-[A-Z0-9]+)*$")


@dataclass(frozen=True, kw_only=True, slots=True)
class StlRequirement:
    """A requirement stated as an STL formula over :data:`~run_signals.SIGNALS`."""

    id: str
    formula: str
    hazard: str
    text: str
    unit: str
    """The unit of the robustness (the quantity that decides the verdict)."""
    zero_passes: bool = False
    """Whether a robustness of exactly zero (the boundary) passes: a non-strict limit."""

    def __post_init__(self) -> None:
        if not USER_ID.match(self.id):
            raise ConfigError(
                "id", f"must be upper-case words joined by '-' (e.g. RCM-HALF), got {self.id!r}"
            )
        check_formula(self.formula, "formula")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=256)
def formula_signals(formula: str) -> tuple[str, ...]:
    """The signal names ``formula`` uses, in order of first use (rtamt's own lexer)."""
    from antlr4 import InputStream
    from rtamt.antlr.parser.stl.StlLexer import StlLexer

    with _quiet():
        lexer = StlLexer(InputStream(formula))
        lexer.removeErrorListeners()
        tokens = lexer.getAllTokens()
    names: list[str] = []
    for token in tokens:
        if token.type == StlLexer.Identifier and token.text not in names:
            names.append(token.text)
    return tuple(names)


_SPECS: dict[str, Any] = {}


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """rtamt's generated ANTLR code prints a version notice to stdout on every parse, which
    would corrupt a ``--json`` answer: send it to the log instead."""
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        yield
    if captured.getvalue().strip():
        logger.debug("rtamt: %s", captured.getvalue().strip())


def _spec(formula: str) -> Any:
    """The parsed rtamt specification of ``formula`` (parsed once per process)."""
    spec = _SPECS.get(formula)
    if spec is None:
        import rtamt

        spec = rtamt.StlDiscreteTimeSpecification()
        for name in formula_signals(formula):
            spec.declare_var(name, "float")
        spec.spec = formula
        with _quiet():
            spec.parse()
        _SPECS[formula] = spec
    return spec


def check_formula(formula: object, field: str, source: str | None = None) -> str:
    """``formula`` when it is an STL formula over known signals; else a one-line ConfigError."""
    if not isinstance(formula, str) or not formula.strip():
        raise ConfigError(field, "must be an STL formula (a non-empty string)", source)
    unknown = [name for name in formula_signals(formula) if name not in SIGNALS]
    if unknown:
        raise ConfigError(
            field,
            f"unknown signal {unknown[0]!r} in {formula!r} (signals: {', '.join(SIGNALS)})",
            source,
        )
    bound = TIME_BOUND.search(formula)
    if bound:
        raise ConfigError(
            field,
            f"time bounds count control loops, as whole numbers: write [0:7], not "
            f"{bound.group(0)!r}, in {formula!r}",
            source,
        )
    shifted = _shifted_comparison(formula)
    if shifted:
        raise ConfigError(
            field,
            f"rtamt reads {shifted}(x) < y as {shifted}(x < y): put the comparison inside, "
            f"e.g. {shifted}(x < y), or write y > {shifted}(x), in {formula!r}",
            source,
        )
    try:
        _spec(formula)
        # A trial on a two-loop run of zeros: what parses but cannot be evaluated fails here.
        robustness(formula, {name: np.zeros(2) for name in formula_signals(formula)})
    except Exception as error:  # rtamt's parser raises its own and antlr's exceptions
        _SPECS.pop(formula, None)
        message = " ".join(str(error).replace("RTAMT Exception:", "").split())
        raise ConfigError(field, f"is not STL rtamt can judge: {message[:160]}", source) from None
    return formula


TIME_BOUND = re.compile(r"\[[^\]]*(?:[A-Za-z]|\.)[^\]]*\]")
"""A time bound with a unit or a fraction: rtamt would reject it, or read a unit as loops."""


def _shifted_comparison(formula: str) -> str | None:
    """``prev`` or ``next`` whose closing parenthesis a comparison follows: rtamt's grammar
    binds the comparison inside the operator (``prev(x) < y`` is ``prev(x < y)``), so the
    formula would not say what it reads as."""
    for match in re.finditer(r"\b(prev|next)\s*\(", formula):
        depth, index = 1, match.end()
        while index < len(formula) and depth:
            depth += {"(": 1, ")": -1}.get(formula[index], 0)
            index += 1
        if re.match(r"\s*(<=|>=|==|!=|<|>)", formula[index:]):
            return match.group(1)
    return None


def robustness(formula: str, signals: Mapping[str, np.ndarray]) -> float:
    """The robustness of ``formula`` on the run's ``signals`` at its first loop (the run's)."""
    names = formula_signals(formula)
    loops = len(next(iter(signals.values())))
    if loops == 0:
        return math.inf
    data: dict[str, Any] = {"time": list(range(loops))}
    for name in names:
        data[name] = signals[name].tolist()
    value = float(_spec(formula).evaluate(data)[0][1])
    return value


def passes(value: float, zero_passes: bool) -> bool:
    """The verdict a robustness gives: above zero passes, below fails, zero by the limit."""
    return value > 0.0 or (value == 0.0 and zero_passes)


def _builtin(id: str, formula: str, unit: str, zero_passes: bool) -> StlRequirement:
    requirement = REQUIREMENTS[id]
    return StlRequirement(
        id=id,
        formula=formula,
        hazard=requirement.hazard,
        text=requirement.text,
        unit=unit,
        zero_passes=zero_passes,
    )


BUILTIN_FORMULAS: dict[str, StlRequirement] = {
    r.id: r
    for r in (
        _builtin("RCM-TRUE", "always((rcm > 0.5) implies (true_dev < eps))", "m", False),
        _builtin(
            "VMAX-RESET",
            "always(((rcm > 0.5) and (estop < 0.5) and (d_rcm >= kappa_eps) and "
            "(vmax_floored < 0.5)) implies ((vmax < prev(vmax)) or next(vmax < prev(prev(vmax)))))",
            "m below kappa eps (its distance to it), Vmax scale above (the drop)",
            False,
        ),
        _builtin("FAULT-ESTOP", "always(fault_clock <= fault_bound)", "s", True),
        _builtin("ESTOP-STOPS", "always(stop_travel <= stop_tolerance)", "m", True),
        _builtin(
            "INSERTION-Q5",
            "always(((insertion > 0.5) and prev(insertion > 0.5)) implies (q14_step <= 1e-12))",
            "m",
            True,
        ),
        _builtin("DEPTH-LIMIT", "always(depth <= depth_limit)", "m", True),
        _builtin(
            "INSERTION-LATERAL",
            "always(((insertion > 0.5) and (touching > 0.5)) implies (lateral < lateral_limit))",
            "m",
            False,
        ),
        _builtin(
            "INSERTION-TARGET",
            "always((ended_done > 0.5) implies (abs(depth - target_depth) <= target_tolerance))",
            "m",
            True,
        ),
        _builtin(
            "OCT-STALE-ESTOP",
            "always(((insertion > 0.5) and not(once((insertion > 0.5) and (estop > 0.5)))) "
            "implies (oct_age - oct_max_age <= loop_period))",
            "s",
            True,
        ),
    )
}
assert set(BUILTIN_FORMULAS) == set(REQUIREMENTS)


def judge(
    requirement_ids: Sequence[str],
    result: SimulationResult,
    supervisor: SupervisorParams,
    user: Mapping[str, StlRequirement] | None = None,
) -> tuple[Verdict, ...]:
    """The verdicts of ``requirement_ids`` on one run, each with its STL robustness: a
    built-in's Python verdict with its formula's beside it, a user's by its formula alone."""
    user = user or {}
    signals = run_signals(result, supervisor)
    builtin = [r for r in requirement_ids if r in BUILTIN_FORMULAS and r not in user]
    python = dict(zip(builtin, evaluate(builtin, result, supervisor), strict=True))
    verdicts = []
    for requirement in requirement_ids:
        stated = user.get(requirement) or BUILTIN_FORMULAS[requirement]
        value = robustness(stated.formula, signals)
        stl_passed = passes(value, stated.zero_passes)
        verdict = python.get(requirement)
        if verdict is None:
            verdict = Verdict(requirement, stl_passed, True, None, value, None, stated.formula)
        elif verdict.passed != stl_passed:
            logger.warning(
                "%s: the Python check says %s, its STL formula %s (robustness %.3g)",
                requirement,
                "pass" if verdict.passed else "fail",
                "pass" if stl_passed else "fail",
                value,
            )
        verdicts.append(dataclasses.replace(verdict, robustness=value, stl_passed=stl_passed))
    return tuple(verdicts)


def parse_user_requirements(entries: object, source: str | None) -> dict[str, StlRequirement]:
    """``[[requirements.stl]]`` of a scenario file: each an ``id``, a ``formula``, and
    optionally its ``hazard``, ``text`` (default: the formula), ``unit`` and ``zero_passes``."""
    if not isinstance(entries, list):
        raise ConfigError(
            "requirements.stl", "must be an array of tables ([[requirements.stl]])", source
        )
    allowed = {"id", "formula", "hazard", "text", "unit", "zero_passes"}
    parsed: dict[str, StlRequirement] = {}
    for index, entry in enumerate(entries):
        where = f"requirements.stl[{index}]"
        if not isinstance(entry, dict):
            raise ConfigError(where, "must be a table with id and formula", source)
        extra = sorted(set(entry) - allowed)
        if extra:
            raise ConfigError(
                f"{where}.{extra[0]}",
                f"is not a field (allowed: {', '.join(sorted(allowed))})",
                source,
            )
        for name in ("id", "formula"):
            if name not in entry:
                raise ConfigError(f"{where}.{name}", "is required", source)
        identifier = entry["id"]
        if not isinstance(identifier, str) or not USER_ID.match(identifier):
            raise ConfigError(
                f"{where}.id",
                f"must be upper-case words joined by '-' (e.g. RCM-HALF), got {identifier!r}",
                source,
            )
        if identifier in REQUIREMENTS or identifier in parsed:
            raise ConfigError(
                f"{where}.id", f"{identifier!r} is already a requirement: choose another id", source
            )
        formula = check_formula(entry["formula"], f"{where}.formula", source)
        texts = {}
        for name in ("hazard", "text", "unit"):
            value = entry.get(name, "")
            if not isinstance(value, str):
                raise ConfigError(f"{where}.{name}", f"must be a string, got {value!r}", source)
            texts[name] = value
        zero_passes = entry.get("zero_passes", False)
        if not isinstance(zero_passes, bool):
            raise ConfigError(
                f"{where}.zero_passes", f"must be true or false, got {zero_passes!r}", source
            )
        parsed[identifier] = StlRequirement(
            id=identifier,
            formula=formula,
            hazard=texts["hazard"] or "(stated by the scenario file)",
            text=texts["text"] or formula,
            unit=texts["unit"],
            zero_passes=zero_passes,
        )
    return parsed


def signals_markdown() -> str:
    """The signals as a Markdown table (docs/requirements_stl.md is generated from it)."""
    lines = ["| signal | unit | meaning |", "|---|---|---|"]
    lines += [f"| `{s.name}` | {s.unit} | {s.meaning} |" for s in SIGNALS.values()]
    return "\n".join(lines)


def formulas_markdown() -> str:
    """The built-in requirements' formulas as a Markdown table."""
    lines = ["| id | STL formula | robustness in | zero passes |", "|---|---|---|---|"]
    lines += [
        f"| `{r.id}` | `{r.formula}` | {r.unit} | {'yes' if r.zero_passes else 'no'} |"
        for r in BUILTIN_FORMULAS.values()
    ]
    return "\n".join(lines)
