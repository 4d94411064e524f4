"""The robot's kinematic model, built with Pinocchio from a :class:`RobotDescription`.

Pinocchio's split is kept: :class:`RobotModel` is immutable (the ``pin.Model``, the needle frames,
limits and transmission) and may be shared; :class:`KinematicsWorkspace` holds the mutable
``pin.Data`` one caller computes in. Everything here is in SI units: metres and radians.

The two-point needle scheme (paper eq. 4-6) needs the needle tip and base positions and their
stacked translational Jacobian ``J = [J_tip; J_base]`` (6x5).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from safety_core.chain_kinematics import PRISMATIC, REVOLUTE, ChainArrays
from safety_core.robot_description import JointSpec, RobotDescription, nominal_robot_description
from safety_core.transmission import Transmission
from safety_core.validation import ConfigError

TIP_FRAME = "needle_tip"
BASE_FRAME = "needle_base"

_ALIGNED_PRISMATIC = {
    (1.0, 0.0, 0.0): pin.JointModelPX,
    (0.0, 1.0, 0.0): pin.JointModelPY,
    (0.0, 0.0, 1.0): pin.JointModelPZ,
}
_ALIGNED_REVOLUTE = {
    (1.0, 0.0, 0.0): pin.JointModelRX,
    (0.0, 1.0, 0.0): pin.JointModelRY,
    (0.0, 0.0, 1.0): pin.JointModelRZ,
}


def _joint_model(joint: JointSpec) -> pin.JointModel:
    axis = tuple(float(a) for a in joint.axis)
    if joint.kind == "prismatic":
        aligned = _ALIGNED_PRISMATIC.get(axis)
        return aligned() if aligned else pin.JointModelPrismaticUnaligned(np.array(axis))
    aligned = _ALIGNED_REVOLUTE.get(axis)
    return aligned() if aligned else pin.JointModelRevoluteUnaligned(np.array(axis))


class RobotModel:
    """Immutable kinematic model of one robot build (nominal, or a perturbed true geometry)."""

    __slots__ = (
        "base_frame_id",
        "chain",
        "description",
        "joint_lower",
        "joint_upper",
        "motor_lower_m",
        "motor_upper_m",
        "needle_length_m",
        "pin_model",
        "tip_frame_id",
        "transmission",
    )

    def __init__(self, description: RobotDescription) -> None:
        model = pin.Model()
        model.name = description.name
        parent = 0
        for joint in description.joints:
            placement = pin.SE3(np.eye(3), np.array(joint.origin_m, dtype=float))
            parent = model.addJoint(parent, _joint_model(joint), placement, joint.name)
            model.lowerPositionLimit[parent - 1] = joint.lower
            model.upperPositionLimit[parent - 1] = joint.upper
        needle = description.needle
        self.tip_frame_id = model.addFrame(
            pin.Frame(
                TIP_FRAME,
                parent,
                0,
                pin.SE3(np.eye(3), np.array(needle.tip_m)),
                pin.FrameType.OP_FRAME,
            )
        )
        self.base_frame_id = model.addFrame(
            pin.Frame(
                BASE_FRAME,
                parent,
                0,
                pin.SE3(np.eye(3), np.array(needle.base_m)),
                pin.FrameType.OP_FRAME,
            )
        )
        self.pin_model = model
        self.chain = ChainArrays.build(
            origins_m=np.array([j.origin_m for j in description.joints], dtype=float),
            axes=np.array([j.axis for j in description.joints], dtype=float),
            kinds=np.array(
                [PRISMATIC if j.kind == "prismatic" else REVOLUTE for j in description.joints],
                dtype=np.int64,
            ),
            tip_m=np.array(needle.tip_m, dtype=float),
            base_m=np.array(needle.base_m, dtype=float),
        )
        """The same chain as flat arrays, for the compiled kernels (:mod:`chain_kinematics`)."""
        self.description = description
        self.transmission: Transmission = description.transmission
        self.needle_length_m = needle.operative_length_m
        self.joint_lower = description.joint_lower
        self.joint_upper = description.joint_upper
        self.motor_lower_m = description.motor_lower_m
        self.motor_upper_m = description.motor_upper_m
        for array in (self.joint_lower, self.joint_upper, self.motor_lower_m, self.motor_upper_m):
            array.setflags(write=False)
        self._check_regular_at_home()

    def _check_regular_at_home(self) -> None:
        """Refuse a chain whose two-point Jacobian is (near) singular at the home pose."""
        singular = np.linalg.svd(
            self.create_workspace().stacked_jacobian(self.home_q), compute_uv=False
        )
        if singular[-1] < 1e-6 * singular[0]:
            raise ConfigError(
                "joints",
                f"the chain is singular at the home pose (singular values {singular[0]:.3g} .. "
                f"{singular[-1]:.3g}): check the joint axes",
                self.description.source,
            )

    @classmethod
    def nominal(cls) -> RobotModel:
        return cls(nominal_robot_description())

    @property
    def home_q(self) -> np.ndarray:
        return np.array(self.description.home_q)

    def create_workspace(self) -> KinematicsWorkspace:
        return KinematicsWorkspace(self)

    def joints_within_limits(self, q: np.ndarray) -> bool:
        return bool((q >= self.joint_lower).all() and (q <= self.joint_upper).all())

    def motors_within_limits(self, motors_m: np.ndarray) -> bool:
        return bool(
            (motors_m >= self.motor_lower_m).all() and (motors_m <= self.motor_upper_m).all()
        )


class KinematicsWorkspace:
    """Mutable scratch for one caller: Pinocchio's ``Data`` and the last stacked Jacobian."""

    __slots__ = ("_base", "_data", "_model", "_pin", "_tip", "jacobian", "model")

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self._pin = model.pin_model
        self._data = model.pin_model.createData()
        self._tip = model.tip_frame_id
        self._base = model.base_frame_id
        self.jacobian = np.zeros((6, 5))

    def needle_points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: (tip, base) positions in the world frame for joints ``q``."""
        data = self._data
        pin.forwardKinematics(self._pin, data, q)
        tip = pin.updateFramePlacement(self._pin, data, self._tip).translation
        base = pin.updateFramePlacement(self._pin, data, self._base).translation
        return tip.copy(), base.copy()

    def needle_points_and_jacobian(
        self, q: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tip, base, J) at ``q``, J the stacked 6x5 translational Jacobian [J_tip; J_base].

        The returned J is the workspace's own buffer, overwritten by the next call.
        """
        model, data = self._pin, self._data
        pin.computeJointJacobians(model, data, q)
        tip = pin.updateFramePlacement(model, data, self._tip).translation.copy()
        base = pin.updateFramePlacement(model, data, self._base).translation.copy()
        jac = self.jacobian
        jac[:3] = pin.getFrameJacobian(model, data, self._tip, pin.LOCAL_WORLD_ALIGNED)[:3]
        jac[3:] = pin.getFrameJacobian(model, data, self._base, pin.LOCAL_WORLD_ALIGNED)[:3]
        return tip, base, jac

    def stacked_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A fresh copy of the stacked 6x5 translational Jacobian at ``q``."""
        return self.needle_points_and_jacobian(q)[2].copy()
