"""Section III of Silveira & Malis (2012): nonmetric control errors, laws, path planning.

Public surface: ``Controller(K_hat, p_star, options=ControllerOptions(...))`` (what the closed loop
calls), the error registry ``CONTROL_ERRORS``
and the individual pieces for tests and teaching.
"""

from dvs_core.control.control_point import choose_control_point, image_position
from dvs_core.control.controller import Controller, ControlOutput, converged
from dvs_core.control.errors import (
    CONTROL_ERRORS,
    ControlErrorSpec,
    Normalised,
    modified_error,
    modified_from,
    nonmetric_error,
    nonmetric_from,
    normalise,
    plane_error,
    plane_from,
    pose_error,
)
from dvs_core.control.laws import proportional, saturate, time_varying, variable_gain
from dvs_core.control.options import ControllerOptions, ErrorName, LawName
from dvs_core.control.planning import PlannedPath

__all__ = [
    "CONTROL_ERRORS",
    "ControlErrorSpec",
    "ControlOutput",
    "Controller",
    "ControllerOptions",
    "ErrorName",
    "LawName",
    "Normalised",
    "PlannedPath",
    "choose_control_point",
    "converged",
    "image_position",
    "modified_error",
    "modified_from",
    "nonmetric_error",
    "nonmetric_from",
    "normalise",
    "plane_error",
    "plane_from",
    "pose_error",
    "proportional",
    "saturate",
    "time_varying",
    "variable_gain",
]
