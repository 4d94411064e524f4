"""Simulation: one run of the closed loop, where the stochastic plant (plant_models) and the
safety core (safety_core) meet, loop by loop, with a run's faults injected; and the insertion
task's plant side (tissue, OCT) that the loop drives during an insertion."""
