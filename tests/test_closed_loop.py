"""The closed loop of plant and safety core: determinism, fidelity against the 10 kHz
reference, and the paper's pivot shape."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fault_scenarios.scenarios.registry import make
from fault_scenarios.simulation.closed_loop import (
    REFERENCE_SUBSTEP_HZ,
    PlantParams,
    SimulationSpec,
    simulate,
)
from plant_models.surgeon import PivotProfile, PivotProfileParams
from safety_core.supervisor import SupervisorParams

PIVOT = PivotProfile(PivotProfileParams(rate_deg_s=12.0, settle_s=0.3))
METHODS = {"proposed": SupervisorParams(), "reference": SupervisorParams.reference_configuration()}


def _run(method: str, lam: float, seed: int, substep_hz: float | None = None):
    plant = PlantParams() if substep_hz is None else PlantParams(substep_hz=substep_hz)
    spec = SimulationSpec(supervisor=METHODS[method], plant=plant, lambda_ratio=lam, seed=seed)
    return simulate(spec, PIVOT)


def test_same_seed_gives_a_bit_identical_trace() -> None:
    first, again = _run("proposed", 0.9, seed=11), _run("proposed", 0.9, seed=11)
    for name in (
        "time_s",
        "measured_deviation_m",
        "true_deviation_m",
        "vmax_scale",
        "commanded_motors_m",
        "measured_motors_m",
        "trocar_force_n",
    ):
        np.testing.assert_array_equal(
            getattr(first.trace, name), getattr(again.trace, name), err_msg=name
        )
    assert first.trace.level == again.trace.level
    assert first.summary == again.summary
    other = _run("proposed", 0.9, seed=12)
    assert not np.array_equal(other.trace.true_deviation_m, first.trace.true_deviation_m)


@pytest.mark.parametrize("method", ["proposed", "reference"])
@pytest.mark.parametrize("lam", [1.0, 0.8, 0.6])
@pytest.mark.parametrize("trocar_drag", [False, True], ids=["free-air", "eye"])
def test_default_fidelity_agrees_with_the_10_khz_reference(
    method: str, lam: float, trocar_drag: bool
) -> None:
    """The paper's pivot cases (12 deg/s): worst true deviation within 10 % of the FPGA-rate
    integration, same seed (issue 4)."""
    pivot = make("paper-pivot-v1", method=method, trocar_drag=trocar_drag, **{"lambda": lam})
    spec = pivot.simulation_spec(seed=1)
    default = simulate(spec, pivot.profile).summary
    fine = dataclasses.replace(
        spec, plant=dataclasses.replace(spec.plant, substep_hz=REFERENCE_SUBSTEP_HZ)
    )
    reference = simulate(fine, pivot.profile).summary
    assert default.worst_true_deviation_m == pytest.approx(
        reference.worst_true_deviation_m, rel=0.10
    )


@pytest.mark.parametrize("method", ["proposed", "reference"])
def test_default_fidelity_agrees_with_the_10_khz_reference_on_a_breathing_eye(
    method: str,
) -> None:
    """Inserted through the trocar of a breathing eye (the fault scenarios' setting)."""
    default = _run(method, 0.8, seed=1).summary.worst_true_deviation_m
    reference = _run(method, 0.8, seed=1, substep_hz=REFERENCE_SUBSTEP_HZ)
    assert default == pytest.approx(reference.summary.worst_true_deviation_m, rel=0.10)


def test_proposed_method_keeps_the_paper_pivot_within_one_millimetre() -> None:
    for lam in (1.0, 0.8, 0.6):
        summary = _run("proposed", lam, seed=2).summary
        assert summary.worst_true_deviation_m <= 1.0e-3, (lam, summary)
        assert summary.estop_time_s is None
        assert summary.final_mode == "rcm"


def test_reference_method_deviates_more_than_the_proposed() -> None:
    """Worst over a few runs (unit-to-unit motor variation decides whether a motor saturates
    in a given run)."""

    def worst(method: str) -> float:
        return max(_run(method, 0.8, seed).summary.worst_true_deviation_m for seed in (1, 2, 3))

    assert worst("reference") > 1.2 * worst("proposed")
