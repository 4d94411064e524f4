"""The plant's true geometry: the nominal robot perturbed by manufacturing error (SPEC §1).

Parts are machined within 5 um [paper]: every length of the description (joint origins, needle
tip and base points) is perturbed by Gaussian noise of ``sigma_m`` per component. The controller
keeps the nominal model; the plant moves the true one, so the two disagree as they would on the
real robot.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from safety_core.kinematics import RobotModel
from safety_core.robot_description import NeedleSpec, RobotDescription

MANUFACTURING_SIGMA_M = 5.0e-6


def perturbed_description(
    nominal: RobotDescription, rng: np.random.Generator, sigma_m: float = MANUFACTURING_SIGMA_M
) -> RobotDescription:
    """``nominal`` with every length component varied by N(0, sigma_m)."""

    def jitter(vector: tuple[float, float, float]) -> tuple[float, float, float]:
        noise = sigma_m * rng.standard_normal(3)
        return (vector[0] + noise[0], vector[1] + noise[1], vector[2] + noise[2])

    joints = tuple(dataclasses.replace(j, origin_m=jitter(j.origin_m)) for j in nominal.joints)
    needle = NeedleSpec(tip_m=jitter(nominal.needle.tip_m), base_m=jitter(nominal.needle.base_m))
    return dataclasses.replace(
        nominal, joints=joints, needle=needle, name=f"{nominal.name} (perturbed)"
    )


def true_model(
    nominal: RobotDescription, rng: np.random.Generator, sigma_m: float = MANUFACTURING_SIGMA_M
) -> RobotModel:
    return RobotModel(perturbed_description(nominal, rng, sigma_m))
