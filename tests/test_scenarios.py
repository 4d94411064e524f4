"""Built-in scenarios: the registry's checks and same-seed determinism of every scenario."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fault_scenarios.scenarios.registry import make, scenario_ids, spec
from safety_core.validation import ConfigError


def _assert_identical(first: object, second: object, path: str = "result") -> None:
    """Field by field, arrays exactly; fields declared compare=False (wall-clock) skipped."""
    if dataclasses.is_dataclass(first):
        assert type(first) is type(second), path
        for item in dataclasses.fields(first):
            if item.compare:
                _assert_identical(
                    getattr(first, item.name), getattr(second, item.name), f"{path}.{item.name}"
                )
    elif isinstance(first, np.ndarray):
        np.testing.assert_array_equal(first, second, err_msg=path)
    else:
        assert first == second, path


def test_the_paper_scenarios_are_registered() -> None:
    assert {"paper-pivot-v1", "paper-vessel-tracking-v1", "paper-loop-time-v1"} <= set(
        scenario_ids()
    )
    assert set(spec("paper-pivot-v1").parameters) == {
        "lambda",
        "speed_deg_s",
        "method",
        "trocar_drag",
    }


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"speed": 3.0}, "speed"),
        ({"method": "fast"}, "method"),
        ({"lambda": 1.5}, "lambda"),
        ({"trocar_drag": "yes"}, "trocar_drag"),
    ],
)
def test_bad_parameters_name_the_scenario_and_field(overrides: dict, field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        make("paper-pivot-v1", **overrides)
    assert str(caught.value).startswith(f"paper-pivot-v1: {field}: ")


def test_unknown_scenario_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"known: .*paper-pivot-v1"):
        make("paper-pivot-v9")


@pytest.mark.parametrize("scenario_id", scenario_ids())
def test_every_scenario_is_deterministic_for_a_seed(scenario_id: str) -> None:
    """Every registered scenario run twice with its defaults; the paper's with every choice
    (the fault scenarios share one set of settings, whose choices the paper's cover)."""
    entry = spec(scenario_id)
    choices = [{}]
    for name, parameter in entry.parameters.items():
        if not parameter.is_range and "paper" in entry.tags:
            choices += [{name: value} for value in parameter.allowed if value != parameter.default]
    for overrides in choices:
        first = make(scenario_id, **overrides).run(seed=7)
        second = make(scenario_id, **overrides).run(seed=7)
        _assert_identical(first, second, f"{scenario_id}{overrides}")
