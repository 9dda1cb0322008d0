"""Exporting controllers to run outside this toolkit: portable C99 modules, generated from the Python source.

``c_module(controller)`` / ``c_module_for(setup, name)`` return a :class:`CModule`
(header and source text) for a controller of any registered type; only the command line writes
files (``ladrc export-c SCENARIO --controller NAME --out DIR [--float]``).
``chain_dynamics_c(chain, prefix, real)`` / ``dynamics_c_module(chain)`` generate the
rigid-body dynamics (RNEA, CRBA, gravity) of a serial chain as C99. Both are emitted from the
per-sample functions' Python source by :mod:`.emit_c`; user text reaches the files only through
:mod:`.escape`.
"""

from .c import PRECISIONS, CModule, Precision, c_module, c_module_for
from .dynamics_c import chain_dynamics_c, dynamics_c_module, nominal_chain
from .escape import c_comment_line, c_identifier

__all__ = ["CModule", "Precision", "PRECISIONS", "c_module", "c_module_for", "chain_dynamics_c", "dynamics_c_module",
           "nominal_chain", "c_comment_line", "c_identifier"]
