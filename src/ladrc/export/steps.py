"""The glue the exported C runs around the per-sample functions, itself in the Numba subset.

:mod:`ladrc.export.emit_c` translates these with everything they call; nothing here is written
in C. Each is a sequence of calls of the functions that own the computation (the controllers'
steps in :mod:`ladrc.controllers`, the serial-chain dynamics of :mod:`ladrc.compiled.dynamics`),
with the scratch arrays a C function keeps on its stack (``np.zeros`` of a constant shape).

* :func:`ladrc_model_sample`: one sample of a LADRC that carries its nominal model
  (``model = "gravity"``/``"inverse-dynamics"`` or ``b0 = "scheduled"``), the sequence of the
  compiled engine's controller branch (:func:`ladrc.compiled.kernel.closed_loop`) and of
  :meth:`ladrc.controllers.LADRC.update`;
* :func:`nominal_rnea`, :func:`nominal_crba`, :func:`add_viscous`: the exported dynamics API.
"""

from __future__ import annotations

import numpy as np

from ..compiled.dynamics import crba, rnea
from ..compiled.model import WS_COLS
from ..controllers.ladrc import MODEL, MODEL_GRAVITY, MODEL_NONE, SCHEDULED, Z2, ladrc_law, ladrc_observe, \
    ladrc_schedule_b0

__all__ = ["ladrc_model_sample", "nominal_rnea", "nominal_crba", "add_viscous"]


def nominal_rnea(chain, q, v, a, out):
    """``out = D(q) a + C(q, v) v + G(q)`` (N·m) of the packed chain (:func:`~ladrc.compiled.dynamics.rnea`)."""
    ws = np.zeros((q.shape[0], WS_COLS))
    rnea(chain, q, v, a, ws, out)


def nominal_crba(chain, q, M):
    """``M = D(q)`` (n, n), kg·m², of the packed chain (:func:`~ladrc.compiled.dynamics.crba`)."""
    ws = np.zeros((q.shape[0], WS_COLS))
    crba(chain, q, ws, M)


def add_viscous(viscous, v, out):
    """``out += F_v v`` (N·m): the viscous friction ``viscous`` (N·m·s/rad) at the velocity ``v`` (rad/s)."""
    for j in range(out.shape[0]):
        out[j] = out[j] + viscous[j] * v[j]


def ladrc_model_sample(par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd, chain, viscous,
                       tau_model):
    """One LADRC sample with its nominal model: the observer, the scheduled ``b0`` (``par`` row ``SCHEDULED``),
    the model terms at the measured ``y`` and the observer's ``z2`` (``par`` row ``MODEL``; into
    ``tau_model``, N·m, with the viscous friction ``viscous``), then the law. Arguments as
    :func:`ladrc.controllers.ladrc.ladrc_sample`, plus ``chain`` (the nominal model packed by
    :func:`ladrc.compiled.model.chain_array`), ``viscous`` (n,) and ``tau_model`` (n,), out."""
    n = y.shape[0]
    ws = np.zeros((n, WS_COLS))
    D = np.zeros((n, n))
    scratch = np.zeros((n + 1, n))
    zero = np.zeros(n)
    ladrc_observe(par, h, state, started, y)
    if par[SCHEDULED, 0] != 0.0:
        crba(chain, y, ws, D)
        ladrc_schedule_b0(par, h, D, scratch)
    if par[MODEL, 0] != MODEL_NONE:
        if par[MODEL, 0] == MODEL_GRAVITY:
            rnea(chain, y, zero, zero, ws, tau_model)
        else:
            rnea(chain, y, state[Z2], zero, ws, tau_model)
            crba(chain, y, ws, D)
        for j in range(n):
            tau_model[j] = tau_model[j] + viscous[j] * state[Z2, j]
    ladrc_law(par, limits, limited, h, state, q_ref, v_ref, a_ref, tau_model, D, tau, tau_cmd)
