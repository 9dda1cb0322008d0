"""User text made inert in every generated file: one escaping function per target.

User text is anything the user wrote: a scenario's ``name`` and ``description``, controller
names, the URDF's robot, link and joint names, column names, a study's text, a file path. It
reaches generated files that people open and share, so it goes through the function of the
target it lands in, never straight into the file:

* :func:`html_text` and :func:`html_attribute`: text and quoted attribute values of an HTML page;
* :func:`plotly_text`: a label of a Plotly figure (titles, trace names, hover templates), which
  Plotly renders as a small subset of HTML;
* :func:`markdown_text` and :func:`markdown_code`: text placed into a Markdown file, as prose or as
  a code span; it can start no heading, list, table, link, image or raw HTML;
* :func:`markdown_html`: a Markdown document rendered into HTML with raw HTML off and only
  ``http``, ``https``, ``mailto`` and relative links kept;
* :func:`script_json`: JSON text placed inside a ``<script>`` element;
* :func:`csv_header`: the header line of a CSV file;
* :func:`toml_document` and :func:`toml_comment`: a TOML file written back, and a ``#`` comment
  line above its tables.

The C export has its own mapping of names to identifiers and comment text
(:mod:`ladrc.export`).
"""

from __future__ import annotations

import html
import re
from collections.abc import Mapping, Sequence
from xml.etree import ElementTree

#: URL schemes a link or image of a rendered Markdown document may use (plus relative URLs).
SAFE_URL_SCHEMES = frozenset({"http", "https", "mailto"})

_SPACES = re.compile(r"\s+")
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def _one_line(text: str) -> str:
    """``text`` on one line: control characters dropped, every run of white space (line breaks,
    U+2028/U+2029 included) one space, ends stripped."""
    return _SPACES.sub(" ", _CONTROL.sub("", str(text))).strip()


# --------------------------------------------------------------------------- HTML


def html_text(text: str) -> str:
    """``text`` as the content of an HTML element: ``&``, ``<``, ``>`` (and quotes) as character references.

    The result creates no element, comment or character reference of its own: it shows as the
    characters of ``text``.
    """
    return html.escape(str(text), quote=True)


def html_attribute(text: str) -> str:
    """``text`` as the value of an HTML attribute written between double quotes (``name="…"``).

    ``&``, ``<``, ``>``, ``"`` and ``'`` become character references, so the value cannot end the
    attribute or the tag. It does not make a URL safe: attributes that take URLs get fixed
    values here (``href="#s0"``), never user text.
    """
    return html.escape(str(text), quote=True)


def plotly_text(text: str) -> str:
    """``text`` as a label of a Plotly figure (title, trace name, annotation, hover template).

    Plotly renders ``<br>``, ``<b>``, ``<a href>``, ``<span style>`` and a few more tags in its
    labels and decodes character references: ``&``, ``<`` and ``>`` as references show as
    themselves and make no tag. Line breaks become spaces.
    """
    return html.escape(_one_line(text), quote=True)


# --------------------------------------------------------------------------- Markdown

# Characters with an inline meaning in Markdown that Python-Markdown and CommonMark both take
# backslash-escaped: code spans, emphasis, links and images, table cells.
_MARKDOWN_INLINE = re.compile(r"([\\`*_\[\]|])")
# What starts a block when it opens a line: heading, list item, thematic break, setext underline,
# written as a character reference there (``1.`` as ``1\.``).
_MARKDOWN_BLOCK_START = re.compile(r"^(?:([#+=-])|\d+(?=[.)]))")


def markdown_text(text: str) -> str:
    """``text`` as prose in a Markdown file: it reads as itself and makes no markup.

    On one line (line breaks, U+2028 and U+2029 become spaces); ``&``, ``<`` and ``>`` as HTML
    character references (no raw HTML, no autolink, no block quote); the characters of code
    spans, emphasis, links, images and table cells backslash-escaped; a leading ``#``, ``-``,
    ``+``, ``=`` or ``1.`` escaped so it starts no heading or list.
    """
    out = html.escape(_one_line(text), quote=False)
    out = _MARKDOWN_INLINE.sub(r"\\\1", out)
    m = _MARKDOWN_BLOCK_START.match(out)
    if m and m.group(1):
        out = f"&#{ord(m.group(1))};" + out[1:]
    elif m:
        out = out[:m.end()] + "\\" + out[m.end():]
    return out


def markdown_code(text: str) -> str:
    """``text`` as a Markdown code span (shown literally, in a monospace font).

    The fence is one backtick longer than the longest run of backticks in ``text``, so the
    span cannot be closed early; inside a code span nothing is markup. For prose, not for a
    table cell (where GitHub's renderer would still split the cell at a ``|``).
    """
    body = _one_line(text)
    runs = [len(r) for r in re.findall(r"`+", body)]
    fence = "`" * (max(runs, default=0) + 1)
    pad = " " if body.startswith("`") or body.endswith("`") else ""
    return f"{fence}{pad}{body}{pad}{fence}" if body else "` `"


def _safe_url(url: str) -> bool:
    """True for a relative URL or one whose scheme is in :data:`SAFE_URL_SCHEMES`."""
    plain = re.sub(r"[\x00-\x20\x7f]", "", html.unescape(url))
    scheme = re.match(r"([^/?#]*?):", plain)
    return scheme is None or scheme.group(1).lower() in SAFE_URL_SCHEMES


def _sanitize_links(root: ElementTree.Element) -> None:
    """Unwrap every ``<a>`` whose ``href`` is not :func:`_safe_url` (its text stays) and drop every
    ``<img>`` whose ``src`` is not; drop every ``on*`` attribute."""
    for parent in root.iter():
        for i, child in reversed(list(enumerate(parent))):
            for attr in [a for a in child.attrib if a.lower().startswith("on")]:
                del child.attrib[attr]
            if child.tag == "img" and not _safe_url(child.get("src", "")):
                tail = child.tail or ""
                parent.remove(child)
                _append_text(parent, i, tail)
            elif child.tag == "a" and not _safe_url(child.get("href", "")):
                child.attrib.pop("href", None)
                child.tag = "span"


def _append_text(parent: ElementTree.Element, index: int, text: str) -> None:
    if not text:
        return
    if index == 0:
        parent.text = (parent.text or "") + text
    else:
        prev = parent[index - 1]
        prev.tail = (prev.tail or "") + text


def markdown_html(text: str) -> str:
    """A Markdown document rendered into HTML (Python-Markdown, tables), with no way to inject markup.

    Raw HTML in ``text`` (blocks and inline tags, comments, processing instructions) is shown as
    text, not passed through. A link or image whose URL has a scheme other than ``http``,
    ``https`` or ``mailto`` (``javascript:``, ``data:``, ``vbscript:``, …, however spelled) is
    dropped: a link keeps its text, an image goes.

    Parameters
    ----------
    text : str
        Markdown.

    Returns
    -------
    str
        An HTML fragment.
    """
    import markdown
    from markdown.treeprocessors import Treeprocessor

    class _Links(Treeprocessor):
        def run(self, root):
            _sanitize_links(root)

    md = markdown.Markdown(extensions=["tables"], output_format="html")
    md.preprocessors.deregister("html_block")
    md.inlinePatterns.deregister("html")
    md.treeprocessors.register(_Links(md), "ladrc_links", 1)  # after the inline patterns made the links
    return md.convert(text)


# --------------------------------------------------------------------------- JSON in <script>

_SCRIPT_JSON = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def script_json(json_text: str) -> str:
    """JSON text made safe as the content of a ``<script>`` element.

    ``<``, ``>`` and ``&`` (so ``</script>`` and ``<!--``) and U+2028/U+2029 become ``\\uXXXX``
    escapes. They can only occur inside JSON strings, where the escape means the same character:
    ``JSON.parse`` (or a JavaScript parser) reads back the identical value.

    Parameters
    ----------
    json_text : str
        Valid JSON (e.g. from ``json.dumps``).
    """
    return re.sub("[<>&\u2028\u2029]", lambda m: _SCRIPT_JSON[m.group(0)], json_text)


# --------------------------------------------------------------------------- CSV

_CSV_FORMULA = ("=", "+", "-", "@", "\t", "\r")


def csv_header(names: Sequence[str]) -> str:
    """The header line of a CSV file (no line end) for the column ``names``.

    Each name on one line; one that a spreadsheet would take as a formula (starting with
    ``=``, ``+``, ``-`` or ``@``) gets a leading ``'``; one holding ``,`` or ``"`` is quoted
    (RFC 4180, ``"`` doubled). Plain names (``t``, ``q_1``, ``controllers.LADRC.wc[2]``) are
    written as they are.
    """
    cells = []
    for name in names:
        cell = _one_line(name)
        if cell.startswith(_CSV_FORMULA):
            cell = "'" + cell
        if any(c in cell for c in ',"'):
            cell = '"' + cell.replace('"', '""') + '"'
        cells.append(cell)
    return ",".join(cells)


# --------------------------------------------------------------------------- TOML


def toml_document(data: Mapping) -> str:
    """``data`` as a TOML document (``tomli_w``: every key and string quoted and escaped).

    Parameters
    ----------
    data : mapping
        TOML-representable values (str, int, float, bool, lists, tables).
    """
    import tomli_w

    return tomli_w.dumps(dict(data))


def toml_comment(text: str) -> str:
    """``text`` as one ``#`` comment line of a TOML file (with the ``#``, no line end).

    Line breaks (and U+2028/U+2029) become spaces and control characters go, so the comment
    cannot end early and start a key or a table.
    """
    return "# " + _one_line(text)
