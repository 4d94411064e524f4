"""What would run on the robot: robot model, RCM controller, input shaping, safety logic.

Imports none of rcm-bench's other packages (the layout rule in README.md); SI units throughout.
"""

import importlib

# The names load on first use (PEP 562), so that importing one light module of the package
# (safety_core.validation, safety_core.controller_methods) does not load Pinocchio and filterpy.
_EXPORTS = {
    "ConfigError": "safety_core.validation",
    "KinematicsWorkspace": "safety_core.kinematics",
    "NeedleMotion": "safety_core.needle_motion",
    "RcmController": "safety_core.rcm_controller",
    "RcmControllerParams": "safety_core.rcm_controller",
    "RobotDescription": "safety_core.robot_description",
    "RobotModel": "safety_core.kinematics",
    "ShapedInput": "safety_core.input_shaping",
    "ShapingReason": "safety_core.input_shaping",
    "SpeedLimits": "safety_core.input_shaping",
    "StepOutcome": "safety_core.needle_motion",
    "StepResult": "safety_core.needle_motion",
    "Transmission": "safety_core.transmission",
    "load_robot_description": "safety_core.robot_description",
    "nominal_robot_description": "safety_core.robot_description",
    "rcm_deviation": "safety_core.rcm_geometry",
    "rcm_line_error": "safety_core.rcm_geometry",
    "rcm_point": "safety_core.rcm_geometry",
    "shape_master_input": "safety_core.input_shaping",
}


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'safety_core' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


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
