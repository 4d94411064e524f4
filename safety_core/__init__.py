"""What would run on the robot: robot model, RCM controller, input shaping, safety logic.

Imports none of rcm-bench's other packages (the layout rule in README.md); SI units throughout.
"""

from safety_core.input_shaping import ShapedInput, ShapingReason, SpeedLimits, shape_master_input
from safety_core.kinematics import KinematicsWorkspace, RobotModel
from safety_core.needle_motion import NeedleMotion, StepOutcome, StepResult
from safety_core.rcm_controller import RcmController, RcmControllerParams
from safety_core.rcm_geometry import rcm_deviation, rcm_line_error, rcm_point
from safety_core.robot_description import (
    RobotDescription,
    load_robot_description,
    nominal_robot_description,
)
from safety_core.transmission import Transmission
from safety_core.validation import ConfigError

__all__ = [
    "ConfigError",
    "KinematicsWorkspace",
    "NeedleMotion",
    "RcmController",
    "RcmControllerParams",
    "RobotDescription",
    "RobotModel",
    "ShapedInput",
    "ShapingReason",
    "SpeedLimits",
    "StepOutcome",
    "StepResult",
    "Transmission",
    "load_robot_description",
    "nominal_robot_description",
    "rcm_deviation",
    "rcm_line_error",
    "rcm_point",
    "shape_master_input",
]
