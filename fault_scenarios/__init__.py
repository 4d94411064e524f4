"""Faults, scenarios and their registry, closed-loop simulation, campaigns, search, the CLI."""
