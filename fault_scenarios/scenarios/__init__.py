"""Scenarios: what a run is. Scenario files, the registry of scenario ids and its built-in
catalogue, the paper's experiments, the fault scenarios made runnable, suites of scenarios, the
requirements a run is judged by and the residual risks accepted against them.

Importing this package registers the built-in scenarios (:mod:`.catalogue`); registering imports
nothing heavy, every factory is a ``"module:attr"`` string imported on first use.
"""

from fault_scenarios.scenarios import catalogue as catalogue
