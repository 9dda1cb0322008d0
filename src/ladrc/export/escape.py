"""User text in generated C: one function for comments, one for identifiers.

Everything of the user's that reaches an exported C file (a scenario's ``name`` and
``description``, controller names, the robot's and joints' names of a URDF) goes through
:func:`c_comment_line` (inside a ``/* ... */`` comment) or :func:`c_identifier` (as a name in
code); nothing else writes user text into C. The rules, stated in ``docs/embedded.md``:

* **Comments** (:func:`c_comment_line`): one line of printable ASCII. Every other character (a
  newline, a tab, any control or non-ASCII character) and the backslash become ``<U+XXXX>`` (its
  code point), so no line can be continued or spliced; ``*/`` becomes ``* /`` and ``/*`` becomes
  ``/ *``, so the comment can neither be closed nor seem to nest (``-Wcomment``); ``??`` becomes
  ``? ?``, so no trigraph (``??/`` is a backslash in C99) can form.
* **Identifiers** (:func:`c_identifier`): ASCII letters and digits are kept (``case`` chooses
  lower or upper case throughout), every other character becomes ``_``; a name that would start
  with a digit or an underscore, or be empty, gets the prefix ``x``; a C keyword gets ``_`` appended.
  ``ladrc-cascade`` becomes ``ladrc_cascade``.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["c_comment_line", "c_comment_lines", "c_identifier"]

_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while""".split())


def c_comment_line(text: object) -> str:
    """``text`` as one line that is safe inside a C block comment (module doc's rules)."""
    out = []
    for ch in str(text):
        o = ord(ch)
        if ch == "\\" or not 0x20 <= o < 0x7F:
            out.append(f"<U+{o:04X}>")
        else:
            out.append(ch)
    s = "".join(out)
    # '*/' closes, '/*' nests; after a replacement a new pair cannot form ('* /' and '/ *' end or start in a space)
    while "*/" in s or "/*" in s:
        s = s.replace("*/", "* /").replace("/*", "/ *")
    while "??" in s:
        s = s.replace("??", "? ?")
    return s


def c_comment_lines(lines: list[str]) -> list[str]:
    """:func:`c_comment_line` of every line."""
    return [c_comment_line(line) for line in lines]


def c_identifier(name: object, case: Literal["lower", "upper", "keep"] = "lower") -> str:
    """``name`` as a C identifier by the module doc's mapping (e.g. ``"ladrc-cascade"`` -> ``"ladrc_cascade"``)."""
    chars = []
    for ch in str(name):
        chars.append(ch if ch.isascii() and ch.isalnum() else "_")
    s = "".join(chars)
    if case == "lower":
        s = s.lower()
    elif case == "upper":
        s = s.upper()
    if not s or not s[0].isalpha():
        s = "x" + s
    if s in _KEYWORDS:
        s += "_"
    return s
