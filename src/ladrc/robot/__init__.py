"""Robot models (URDF via Pinocchio) and their rigid-body dynamics."""

from .dynamics import (forward_dynamics, gravity_torque, inverse_dynamics, inverse_inertia_diagonal,
                       mass_matrix, nonlinear_effects)
from .model import BUILTIN_MODELS, Robot, builtin_urdf_text, load_builtin, load_urdf, load_urdf_string

__all__ = ["Robot", "BUILTIN_MODELS", "load_urdf", "load_urdf_string", "load_builtin", "builtin_urdf_text",
           "mass_matrix", "gravity_torque", "nonlinear_effects", "inverse_dynamics", "forward_dynamics",
           "inverse_inertia_diagonal"]
