"""The package's error hierarchy.

Every error subclasses a builtin so that callers can catch what they expect
(``ValueError`` for bad input, ``RuntimeError`` for a run that went wrong).
Messages name the field and the offending value, e.g.
``controllers.LADRC.wc: expected 6 values, got 5``.
"""

from __future__ import annotations


class LadrcError(Exception):
    """Base class of every error raised on purpose by this package."""


class InputError(LadrcError, ValueError):
    """Invalid user input (scenario, URDF, arguments). The CLI exits with status 2."""


class ScenarioError(InputError):
    """A scenario file or value that does not validate."""


class RobotModelError(InputError):
    """A URDF or robot model this package cannot use."""


class DivergenceError(LadrcError, RuntimeError):
    """A simulation left its sane region (non-finite state or excessive speed).

    Attributes
    ----------
    time : float
        Simulated time (s) of the last sample at which the state was still checked.
    joint : int
        1-based index of the first joint found out of bounds.
    result : object or None
        The partial result (rows simulated before the divergence), when available.
    """

    def __init__(self, message: str, time: float, joint: int, result: object | None = None):
        super().__init__(message)
        self.time = time
        self.joint = joint
        self.result = result
