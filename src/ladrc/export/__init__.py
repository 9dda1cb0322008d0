"""Exporting controllers to run outside this toolkit: portable C99 modules.

``c_module(controller)`` / ``c_module_for(setup, name)`` return a :class:`CModule`
(header and source text); only the command line writes files
(``ladrc export-c SCENARIO --controller NAME --out DIR [--float]``).
``chain_dynamics_c(chain, prefix, real)`` / ``dynamics_c_module(chain)`` generate the
rigid-body dynamics (RNEA, CRBA, gravity) of a serial revolute chain as C99.
"""

from .c import PRECISIONS, CModule, Precision, c_module, c_module_for
from .dynamics_c import chain_dynamics_c, dynamics_c_module, nominal_chain

__all__ = ["CModule", "Precision", "PRECISIONS", "c_module", "c_module_for", "chain_dynamics_c", "dynamics_c_module",
           "nominal_chain"]
