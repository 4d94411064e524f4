"""The simulated world: motors, servo, encoders, trocar and eye, tissue, OCT, surgeon input.

May use safety_core's robot model, nothing else of rcm-bench's. Built in issue 4.
"""
