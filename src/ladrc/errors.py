"""The package's error hierarchy.

Every error subclasses a builtin so that callers can catch what they expect
(``ValueError`` for bad input, ``RuntimeError`` for a run that went wrong).
Messages name the field and the offending value, e.g.
``controllers.LADRC.wc: expected 6 values, got 5``. A message quotes at most
:data:`MAX_QUOTED_CHARS` characters of the user's input: :func:`clip_message` (applied to every
:class:`InputError`, and by the CLI to every line it prints) keeps the head that names the field
and the tail that says what to change, and cuts the middle.
"""

from __future__ import annotations


#: The most characters of an error line taken from the user's input (the head and tail of a longer
#: message are kept, :func:`clip_message`).
MAX_QUOTED_CHARS = 200
#: Characters kept at the end of a clipped message (its advice).
_TAIL_CHARS = 60


def clip_message(message: str, limit: int = MAX_QUOTED_CHARS + _TAIL_CHARS) -> str:
    """``message`` on one line, at most about ``limit`` characters: a longer one keeps its first
    ``limit - 60`` and last 60 characters, with the number of characters cut between them.

    Parameters
    ----------
    message : str
    limit : int
        Longest message returned unchanged (characters).
    """
    text = " ".join(str(message).split())
    if len(text) <= limit:
        return text
    head, tail = text[:limit - _TAIL_CHARS], text[-_TAIL_CHARS:]
    return f"{head} ...[{len(text) - len(head) - len(tail)} characters cut]... {tail}"


class LadrcError(Exception):
    """Base class of every error raised on purpose by this package."""


class InputError(LadrcError, ValueError):
    """Invalid user input (scenario, URDF, arguments). The CLI exits with status 2.

    The message is stored clipped (:func:`clip_message`): one line, at most about 260 characters."""

    def __init__(self, message: str = "", *args: object) -> None:
        super().__init__(clip_message(message), *args)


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
