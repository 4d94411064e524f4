"""The built-in fault scenarios: the TOML files in ``fault_scenarios/data/scenarios``, registered
by their ids (at least one per fault type on each channel where it makes sense).

Each file's ``task``, ``plant`` and ``controller`` settings become the registered scenario's
parameters, with the file's values as defaults, so ``make("encoder-stuck-v1", lambda_=...)``
and ``--set`` work as for the paper's scenarios.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from fault_scenarios.fault_scenario import FaultScenario
from fault_scenarios.registry import Parameter, ScenarioSpec, register
from fault_scenarios.scenario_file import SETTINGS, ScenarioFile, load_scenario_file

SCENARIO_DIRECTORY = "data/scenarios"


def scenario_parameters(file: ScenarioFile) -> dict[str, Parameter]:
    """The registry's view of a scenario file's settings (its values as defaults)."""
    return {
        name: Parameter(file.settings[name], setting.allowed, setting.doc, setting.is_range)
        for name, setting in SETTINGS.items()
    }


def scenario_from_file(file: ScenarioFile) -> ScenarioSpec:
    def build(**values: Any) -> FaultScenario:
        return FaultScenario(file.with_overrides(values))

    return ScenarioSpec(
        id=file.id,
        entry_point=build,
        parameters=scenario_parameters(file),
        doc=file.description,
        tags=file.tags,
    )


def _builtin_files() -> list[Path]:
    directory = resources.files("fault_scenarios").joinpath(SCENARIO_DIRECTORY)
    return sorted(Path(str(p)) for p in directory.iterdir() if str(p).endswith(".toml"))


for _path in _builtin_files():
    register(scenario_from_file(load_scenario_file(_path)))


def builtin_scenarios_markdown() -> str:
    """The registered scenarios as a Markdown table (docs/scenarios.md is generated from it)."""
    from fault_scenarios.registry import scenario_ids, spec

    lines = ["| id | what it is |", "|---|---|"]
    for scenario_id in scenario_ids():
        lines.append(f"| `{scenario_id}` | {spec(scenario_id).doc} |")
    return "\n".join(lines)
