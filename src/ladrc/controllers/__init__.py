"""Joint controllers: LADRC (with its discrete LESO) and PID.

Every controller has gains fixed at construction and the contract
``reset(q0, v0)`` / ``update(t, q, q_ref, v_ref, a_ref) -> tau``. The types are
registered in :mod:`.registry`.
"""

from .b0 import model_b0
from .ladrc import DEFAULT_WO_RATIO, LADRC, bandwidth_pd_gains, leso_gains, leso_matrices
from .pid import PID
from .declaration import ControllerType, SweepKey, Tunable, TuneHooks
from .registry import controller_type, controller_types, register, type_named, type_of_spec

__all__ = ["LADRC", "PID", "leso_gains", "leso_matrices", "bandwidth_pd_gains", "model_b0", "DEFAULT_WO_RATIO",
           "ControllerType", "Tunable", "TuneHooks", "SweepKey", "controller_type", "controller_types", "register",
           "type_named", "type_of_spec"]
