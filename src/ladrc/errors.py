"""The package's error hierarchy.

Every error subclasses a builtin so that callers can catch what they expect
(``ValueError`` for bad input, ``RuntimeError`` for a run that went wrong).
Messages name the field and the offending value, e.g.
``controllers.LADRC.wc: expected 6 values, got 5``. A message quotes at most about
:data:`MAX_QUOTED_CHARS` characters of the user's input at a time: :func:`clip_message` (applied
to every :class:`InputError`, and by the CLI to every line it prints) cuts the middle of a longer
quoted segment and of a message longer than :data:`MAX_MESSAGE_CHARS`.
"""

from __future__ import annotations

import re


#: The most characters of the user's input one error message quotes at a time: a longer quoted
#: segment (``'...'``, ``"..."``, ``[...]``) or word keeps its first 60 and last 20 (:func:`clip_message`).
MAX_QUOTED_CHARS = 120
#: The longest message kept whole; a longer one keeps its head and its last 100 characters (its advice).
MAX_MESSAGE_CHARS = 400
_TAIL_CHARS = 100
_QUOTED = re.compile(r"'[^']{%d,}'|\"[^\"]{%d,}\"|\[[^\[\]]{%d,}\]|\S{%d,}" % ((MAX_QUOTED_CHARS,) * 4))
_HEAD, _TAIL = 60, 20


def _cut(segment: str) -> str:
    return f"{segment[:_HEAD]}...[{len(segment) - _HEAD - _TAIL} characters]...{segment[-_TAIL:]}"


def clip_message(message: str) -> str:
    """``message`` on one line, with every quoted segment or word of more than :data:`MAX_QUOTED_CHARS`
    characters cut to its first 60 and last 20 (the count of those cut between them), and the
    whole at most about :data:`MAX_MESSAGE_CHARS` characters (head and tail kept).

    This is the one place error messages are bounded: :class:`InputError` applies it to its
    message, the command line to every error line it prints.
    """
    text = _QUOTED.sub(lambda m: _cut(m.group(0)), " ".join(str(message).split()))
    if len(text) <= MAX_MESSAGE_CHARS:
        return text
    head, tail = text[:MAX_MESSAGE_CHARS - _TAIL_CHARS], text[-_TAIL_CHARS:]
    return f"{head} ...[{len(text) - len(head) - len(tail)} characters cut]... {tail}"


class LadrcError(Exception):
    """Base class of every error raised on purpose by this package."""


class InputError(LadrcError, ValueError):
    """Invalid user input (scenario, URDF, arguments). The CLI exits with status 2.

    The message is stored clipped (:func:`clip_message`): one line, at most about 430 characters."""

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
