"""Exporting controllers to run outside this toolkit: portable C99 modules.

``c_module(controller)`` / ``c_module_for(setup, name)`` return a :class:`CModule`
(header and source text); only the command line writes files
(``ladrc export-c SCENARIO --controller NAME --out DIR [--float]``).
"""

from .c import PRECISIONS, CModule, Precision, c_module, c_module_for

__all__ = ["CModule", "Precision", "PRECISIONS", "c_module", "c_module_for"]
