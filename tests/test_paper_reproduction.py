"""The calibrated plant reproduces the shape of the paper's RCM results (SPEC §8, issue 4).

Orderings and bounds on a few seeds; the full sweeps and the numbers beside the paper's are
printed by ``benchmarks/paper_reproduction.py``.
"""

from __future__ import annotations

import functools

import pytest

from fault_scenarios.scenarios.registry import make

SEEDS = (0, 1)


@functools.cache
def _pivot_mm(method: str, lam: float, speed: float, drag: bool = False) -> float:
    """Worst true deviation over SEEDS, mm; asserts no run e-stopped."""
    worst = 0.0
    for seed in SEEDS:
        pivot = make(
            "paper-pivot-v1", method=method, speed_deg_s=speed, trocar_drag=drag, **{"lambda": lam}
        )
        summary = pivot.run(seed).summary
        if method == "proposed" or not drag:
            assert summary.estop_time_s is None, (method, lam, speed, drag, summary)
        worst = max(worst, summary.worst_true_deviation_m * 1e3)
    return worst


def test_reference_method_leaves_the_rcm_by_several_mm_at_12_deg_s() -> None:
    """Paper: 5.5 mm worst at 12 deg/s (Fig. 9), larger with larger lambda."""
    by_lambda = [_pivot_mm("reference", lam, 12.0) for lam in (1.0, 0.8, 0.6)]
    assert by_lambda[0] > by_lambda[1] > by_lambda[2], by_lambda
    assert 3.0 <= by_lambda[0] <= 10.0, by_lambda


def test_reference_deviation_rises_with_pivot_speed() -> None:
    by_speed = [_pivot_mm("reference", 1.0, speed) for speed in (3.0, 6.0, 9.0, 12.0)]
    assert by_speed[0] < 0.1 and by_speed[1] < 0.1, by_speed
    assert by_speed[1] < by_speed[2] < by_speed[3], by_speed


@pytest.mark.parametrize("drag", [False, True], ids=["free-air", "eye"])
def test_proposed_method_stays_within_one_millimetre_at_every_lambda(drag: bool) -> None:
    for lam in (1.0, 0.8, 0.6):
        assert _pivot_mm("proposed", lam, 12.0, drag) <= 1.0, lam


@pytest.mark.parametrize("method", ["proposed", "reference"])
def test_slow_pivots_without_trocar_drag_stay_under_a_tenth_of_a_millimetre(method: str) -> None:
    for lam in (1.0, 0.6):
        assert _pivot_mm(method, lam, 3.0) < 0.1, lam


def test_proposed_method_beats_the_reference_where_the_reference_fails() -> None:
    for lam in (1.0, 0.8, 0.6):
        assert _pivot_mm("proposed", lam, 12.0) < 0.2 * _pivot_mm("reference", lam, 12.0)


def test_vessel_tracking_robot_a_few_tenths_against_about_two_mm_by_hand() -> None:
    """Paper: 0.39 mm robot, 2.11 mm human (Fig. 11). The robot's deviation is the eye turning
    under the cannula's moment: the encoders do not see it."""
    for seed in SEEDS:
        robot = make("paper-vessel-tracking-v1", operator="robot").run(seed)
        human = make("paper-vessel-tracking-v1", operator="human").run(seed)
        assert 0.15e-3 <= robot.worst_true_deviation_m <= 0.8e-3, seed
        assert 1.5e-3 <= human.worst_true_deviation_m <= 3.0e-3, seed
        assert robot.summary.worst_measured_deviation_m < 0.05 * robot.worst_true_deviation_m
        assert robot.summary.estop_time_s is None
