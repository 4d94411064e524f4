"""The scenario registry's public face: ``make``, ``spec`` and ``scenario_ids`` over the built-in
scenarios, as Gymnasium's ``gymnasium.make``. The registry itself is
:mod:`fault_scenarios.scenarios.registry`; the built-ins are in
:mod:`fault_scenarios.scenarios.catalogue`."""

from fault_scenarios.scenarios.registry import (
    Parameter,
    ScenarioSpec,
    make,
    register,
    scenario_ids,
    spec,
)

__all__ = ["Parameter", "ScenarioSpec", "make", "register", "scenario_ids", "spec"]
