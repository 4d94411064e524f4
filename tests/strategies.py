"""Hypothesis strategies shared by the tests: joint vectors within limits, master inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from safety_core.kinematics import RobotModel

NOMINAL = RobotModel.nominal()


def _box(lows: np.ndarray, highs: np.ndarray, margin: float) -> st.SearchStrategy[np.ndarray]:
    """Vectors inside the box [lows, highs] shrunk by ``margin`` (a fraction of each side)."""
    pad = (highs - lows) * margin
    return st.tuples(
        *(
            st.floats(float(lo + p), float(hi - p), allow_nan=False)
            for lo, hi, p in zip(lows, highs, pad, strict=True)
        )
    ).map(np.array)


def joint_vectors(
    model: RobotModel = NOMINAL, margin: float = 0.0
) -> st.SearchStrategy[np.ndarray]:
    """Joint vectors inside the joint box shrunk by ``margin``."""
    return _box(model.joint_lower, model.joint_upper, margin)


def motor_vectors(
    model: RobotModel = NOMINAL, margin: float = 0.0
) -> st.SearchStrategy[np.ndarray]:
    """Motor positions inside the strokes shrunk by ``margin``."""
    return _box(model.motor_lower_m, model.motor_upper_m, margin)


def reachable_joint_vectors(
    model: RobotModel = NOMINAL, margin: float = 0.05
) -> st.SearchStrategy[np.ndarray]:
    """Joint vectors whose motors are inside their strokes and joints inside their limits,
    both with ``margin`` to spare (drawn in motor space, where the strokes are a box)."""
    span = model.joint_upper - model.joint_lower
    lower, upper = model.joint_lower + span * margin, model.joint_upper - span * margin
    return (
        motor_vectors(model, margin)
        .map(model.transmission.joints_from_motors)
        .filter(lambda q: bool(np.all(q >= lower) and np.all(q <= upper)))
    )


any_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-308, float("nan"), float("inf"), -float("inf")]),
)
