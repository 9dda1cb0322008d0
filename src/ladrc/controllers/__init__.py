"""Joint controllers: LADRC (with its discrete LESO) and PID.

Every controller has gains fixed at construction and the contract
``reset(q0, v0)`` / ``update(t, q, q_ref, v_ref, a_ref) -> tau``.
"""

from .b0 import model_b0
from .ladrc import LADRC, bandwidth_pd_gains, leso_gains, leso_matrices
from .pid import PID

__all__ = ["LADRC", "PID", "leso_gains", "leso_matrices", "bandwidth_pd_gains", "model_b0"]
