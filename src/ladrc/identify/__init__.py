"""System identification from logs (``ladrc identify``): per joint the input gain ``b`` (1/effective
inertia), viscous and Coulomb friction, a gravity offset and the delay, with 95 % intervals; an
excitation scenario whose log identifies well and stays within the arm's limits; the checks that say when a
log is outside the method; and the stable ``b/b0`` interval of a controller."""

from .design import stable_ratio_interval
from .estimate import (JointEstimate, Log, excited_joints, identify_joint, measured_log, method_checks, read_log,
                       write_log)
from .excite import EXCITE_NAME, Excitation, excitation_scenario

__all__ = ["JointEstimate", "Log", "identify_joint", "excited_joints", "read_log", "write_log", "measured_log",
           "method_checks",
           "stable_ratio_interval", "excitation_scenario", "Excitation", "EXCITE_NAME"]
