"""Faults: the taxonomy (what a fault is, its parameters' distributions, its sampled and applied
values) and the injector that makes a run's faults act on the encoders, the OCT, the master
input, the loop and the plant. Knows nothing of the closed loop that calls it."""
