"""Faults, scenarios and their registry, closed-loop simulation, campaigns, search, the CLI.

The top level is the package's public face: :mod:`fault_scenarios.registry` (``make``,
``spec``, ``scenario_ids``) and the ``rcm-bench`` command (:mod:`fault_scenarios.cli`). The
work lives in one subpackage per concern, each importing only those before it (see
docs/architecture.md): ``faults`` (the taxonomy and its injection), ``simulation`` (the closed
loop of plant and safety core), ``scenarios`` (files, registry, the paper's and the built-in
scenarios, suites, requirements), ``campaigns`` (runner, store, worst-case search) and ``cli``.
"""
