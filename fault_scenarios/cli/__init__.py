"""The ``rcm-bench`` command line: its parser (which loads nothing of the simulator, so that
``--help`` is fast), the dispatch and exit codes, and the campaign and report commands.

``fault_scenarios.cli:main`` is the console script's entry point (pyproject.toml).
"""

from fault_scenarios.cli.command_line import main

__all__ = ["main"]
