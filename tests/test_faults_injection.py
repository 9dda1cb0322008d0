"""User text in generated files stays text: the payloads of a fault campaign, in every artifact.

A scenario ``description``, the URDF's robot and joint names, a scenario or controller name
that reaches a page by another road, a page title: each holds markup, script, a ``javascript:``
link, a ``</script>``, U+2028 or quotes. Every artifact of a run (``report.html``, ``report.md``,
``scenario.toml``, ``metrics.json``, the CSV headers) is checked at the string level: the
payload shows as itself and adds no element, attribute, link, key or column. One test loads a
page holding every payload in Chromium and checks that nothing injected exists in its DOM, that
no injected script ran and that its Content-Security-Policy reported nothing.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
import tomllib
from collections import Counter
from html.parser import HTMLParser
from importlib import resources
from pathlib import Path
from xml.sax.saxutils import quoteattr

import markdown
import pytest

from ladrc import escaping
from ladrc.cli.outputs import metrics_of, write_run, write_run_report
from ladrc.report.html import HtmlScenario, content_security_policy, report_html
from ladrc.robot.model import BUILTIN_MODELS
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup

#: What an attacker or a careless user writes: each would run, add an element or a link, or end a
#: string or a script, if it went through unescaped. Each sets ``window.__ladrcInjected`` if it runs.
PAYLOADS = {
    "script": "<script>window.__ladrcInjected = 'script'</script>",
    "img-onerror": '<img src=x onerror="window.__ladrcInjected = \'img\'">',
    "iframe": '<iframe srcdoc="<script>parent.__ladrcInjected = \'iframe\'</script>"></iframe>',
    "meta-refresh": '<meta http-equiv="refresh" content="0; url=data:text/html,injected">',
    "javascript-link": "[click me](javascript:window.__ladrcInjected='link') <javascript:alert(1)>",
    "close-script": "</script><script>window.__ladrcInjected = 'close'</script><!--",
    "u2028": "line\u2028separator\u2029paragraph",
    "quotes": "\"'><svg onload=\"window.__ladrcInjected='svg'\"></svg>",
    "markdown": "\n\n# heading\n\n| a | b |\n|---|---|\n![x](data:text/html,x) [r][1]\n\n[1]: vbscript:msgbox",
}

class _Tags(HTMLParser):
    """Start tags, attributes and text of an HTML document (script and style bodies are raw text)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: Counter = Counter()
        self.attrs: list[tuple[str, str, str]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags[tag] += 1
        self.attrs += [(tag, k, v or "") for k, v in attrs]

    def handle_data(self, data):
        self.text.append(data)


def parse(text: str) -> _Tags:
    p = _Tags()
    p.feed(text)
    p.close()
    return p


def visible(text: str) -> str:
    """White space as one space (what a reader sees of the payload)."""
    return " ".join(text.split())


def urdf_with_names(robot_name: str, joint_prefix: str) -> str:
    """The paper arm's URDF with the robot named ``robot_name`` and every joint's name prefixed (XML-escaped)."""
    text = resources.files("ladrc.robot").joinpath("data", BUILTIN_MODELS["paper-arm"]).read_text()
    text = re.sub(r'<robot name="[^"]*"', f"<robot name={quoteattr(robot_name)}", text, count=1)
    return re.sub(r'<joint name="([^"]*)"', lambda m: f"<joint name={quoteattr(joint_prefix + m.group(1))}", text)


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    """One short run of paper-tracking on a URDF whose robot and joint names hold every payload."""
    folder = tmp_path_factory.mktemp("urdf")
    every = " ".join(PAYLOADS.values())
    (folder / "arm.urdf").write_text(urdf_with_names(every, "j<b>\"'"))
    text = builtin_text("paper-tracking").replace("duration = 20.0", "duration = 0.05")
    text = text.replace('model = "paper-arm"', 'urdf = "arm.urdf"')
    setup = build(load_scenario_text(text, "paper-tracking", folder))
    assert setup.robot.name == every  # the URDF's name reached the model as written
    return setup, run_setup(setup, engine="pinocchio")


def with_text(setup, text: str):
    """``setup`` with ``text`` as its description and its robot's name."""
    scenario = setup.scenario.model_copy(update={"description": text})
    return dataclasses.replace(setup, scenario=scenario, robot=dataclasses.replace(setup.robot, name=text))


@pytest.fixture(scope="module")
def plain_artifacts(base_run, tmp_path_factory):
    setup, results = base_run
    return write_all(tmp_path_factory.mktemp("plain"), with_text(setup, "plain words"), results)


def write_all(out: Path, setup, results) -> Path:
    write_run(out, setup, results, metrics_of(results))
    write_run_report(out, setup, results, ["tracking.png"])
    return out


@pytest.fixture(scope="module", params=list(PAYLOADS), ids=list(PAYLOADS))
def payload_artifacts(request, base_run, tmp_path_factory):
    setup, results = base_run
    payload = PAYLOADS[request.param]
    return payload, write_all(tmp_path_factory.mktemp(request.param), with_text(setup, payload), results)


# --------------------------------------------------------------------------- every artifact of a run


def test_report_html_has_only_its_own_elements(payload_artifacts, plain_artifacts):
    payload, out = payload_artifacts
    page = (out / "report.html").read_text()
    got, plain = parse(page), parse((plain_artifacts / "report.html").read_text())
    assert got.tags == plain.tags  # the same elements as the page of a plain description
    assert not [a for a in got.attrs if a[1].startswith("on")]
    assert not [a for a in got.attrs if "javascript:" in a[2].lower() or a[2].lower().startswith("data:")]
    shown = visible("".join(got.text))
    assert visible(payload) in shown  # the description, shown as written ...
    assert shown.count(visible(payload)) >= 2  # ... and again as the robot's name in the tables


def test_report_html_script_blocks_are_inert_and_round_trip(payload_artifacts):
    payload, out = payload_artifacts
    page = (out / "report.html").read_text()
    blocks = page.split("<script")[1:]
    assert len(blocks) == 4  # plotly.js and the arrays (base64), the figures (JSON), the glue
    for block in blocks:
        body = block.partition(">")[2].partition("</script>")[0]
        assert "<!--" not in body and "</" not in body and "\u2028" not in body and "\u2029" not in body
    figures = page.split('id="ladrc-figures">')[1].split("</script>")[0]
    json.loads(figures)  # valid JSON after the escaping


def test_report_md_renders_to_no_markup(payload_artifacts, plain_artifacts):
    """report.md through a renderer that lets raw HTML through (as many do): still only our markup."""
    payload, out = payload_artifacts
    render = lambda p: markdown.markdown((p / "report.md").read_text(), extensions=["tables"])  # noqa: E731
    got, plain = parse(render(out)), parse(render(plain_artifacts))
    assert got.tags == plain.tags
    assert not [a for a in got.attrs if a[1].startswith("on") or ":" in a[2].split("/")[0]]
    assert visible(payload).replace("|", "") in visible("".join(got.text)).replace("|", "")


def test_scenario_toml_round_trips_the_text(payload_artifacts, plain_artifacts):
    payload, out = payload_artifacts
    got = tomllib.loads((out / "scenario.toml").read_text())
    plain = tomllib.loads((plain_artifacts / "scenario.toml").read_text())
    assert got["description"] == payload  # a string, exactly; no key or table of its own
    assert got.keys() == plain.keys() and got["robot"] == plain["robot"]


def test_metrics_json_and_csv_headers_are_unchanged(payload_artifacts, plain_artifacts):
    _, out = payload_artifacts
    assert json.loads((out / "metrics.json").read_text()) == json.loads((plain_artifacts / "metrics.json").read_text())
    for csv_file in sorted(plain_artifacts.glob("*.csv")):
        header = (out / csv_file.name).read_text().partition("\n")[0]
        assert header == csv_file.read_text().partition("\n")[0]


# --------------------------------------------------------------------------- each escaping function


@pytest.mark.parametrize("payload", list(PAYLOADS.values()), ids=list(PAYLOADS))
def test_escaping_functions_keep_the_payload_inert(payload):
    for text in (escaping.html_text(payload), escaping.html_attribute(payload), escaping.plotly_text(payload)):
        assert not set(text) & set("<>\"'") and parse(f'<p title="{text}">{text}</p>').tags == Counter({"p": 1})
    rendered = escaping.markdown_html(escaping.markdown_text(payload))
    assert parse(rendered).tags == Counter({"p": 1})
    assert visible("".join(parse(rendered).text)) == visible(payload)
    code = escaping.markdown_html(escaping.markdown_code(payload))
    assert parse(code).tags == Counter({"p": 1, "code": 1})
    assert visible("".join(parse(code).text)) == visible(payload)
    as_json = escaping.script_json(json.dumps({"k": payload}, ensure_ascii=False))
    assert not any(s in as_json for s in ("</", "<!--", "\u2028", "\u2029")) and json.loads(as_json) == {"k": payload}
    row = next(csv.reader(io.StringIO(escaping.csv_header(["t", payload, "q_1"]))))
    assert len(row) == 3 and row[0] == "t" and row[2] == "q_1" and not row[1].startswith(("=", "+", "-", "@"))
    comment = escaping.toml_comment(payload)
    assert tomllib.loads(comment + "\nx = 1\n") == {"x": 1}
    assert tomllib.loads(escaping.toml_document({"description": payload}))["description"] == payload


@pytest.mark.parametrize("url", ["javascript:alert(1)", "JaVaScRiPt:alert(1)", " java\tscript:alert(1)",
                                 "&#106;avascript:alert(1)", "data:text/html,x", "vbscript:msgbox", "file:///etc/passwd"])
def test_markdown_html_drops_unsafe_links_and_images(url):
    page = escaping.markdown_html(f"[text]({url}) ![alt]({url}) <{url}>\n\n[ref][1]\n\n[1]: {url}")
    assert not [a for a in parse(page).attrs if a[1] in ("href", "src")], page
    assert "text" in page and "ref" in page  # a dropped link keeps its text
    kept = escaping.markdown_html("[a](https://example.org/x) [b](figure.png) [c](#s0) [d](mailto:a@b.c)")
    assert [v for _, k, v in parse(kept).attrs if k == "href"] == ["https://example.org/x", "figure.png", "#s0",
                                                                   "mailto:a@b.c"]


def test_markdown_html_shows_raw_html_as_text():
    page = escaping.markdown_html("<div onclick=x>a</div>\n\n<!-- c --> <b>b</b> <?php x ?>\n\n| a |\n|---|\n| <i>c</i> |")
    assert parse(page).tags == Counter({"p": 2, "table": 1, "thead": 1, "tr": 2, "th": 1, "tbody": 1, "td": 1})
    assert "<b>b</b>" in "".join(parse(page).text)


def test_csv_header_neutralizes_formulas_and_quotes():
    assert escaping.csv_header(["t", "q_1", "controllers.LADRC.wc[2]"]) == "t,q_1,controllers.LADRC.wc[2]"
    row = next(csv.reader(io.StringIO(escaping.csv_header(["=HYPERLINK(\"x\")", "a,b", "+1", "@x", "-2"]))))
    assert row == ["'=HYPERLINK(\"x\")", "a,b", "'+1", "'@x", "'-2"]


def test_csp_allows_only_the_page_scripts():
    csp = content_security_policy()
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    assert directives["default-src"] == "'none'"
    sources = directives["script-src"].split()
    assert len(sources) == 2 and all(s.startswith("'sha256-") for s in sources)  # no unsafe-inline, no unsafe-eval


# --------------------------------------------------------------------------- names that reach a page by another road


def payload_page(base_run) -> str:
    """One page holding every payload: description, robot name, scenario name, note, title, report text."""
    setup, results = base_run
    every = " ".join(PAYLOADS.values())
    setup = with_text(setup, every)
    md = "# t\n\n" + "\n\n".join(PAYLOADS.values())  # raw, as if a report section forgot to escape
    name = every.replace("\n", " ")
    return report_html([HtmlScenario(name, setup, results, note=every)], md, title=every, frame_rate=20.0)


def test_page_with_every_payload_everywhere(base_run):
    got = parse(payload_page(base_run))
    assert not {"img", "iframe", "svg", "object", "embed"} & set(got.tags)
    assert got.tags["script"] == 4 and got.tags["meta"] == 3  # charset, CSP, viewport
    assert not [a for a in got.attrs if a[1].startswith("on")]
    assert all(v.startswith("#") for t, k, v in got.attrs if k in ("href", "src"))
    assert got.tags["a"] == len([1 for t, k, v in got.attrs if t == "a" and k == "href"])  # our links only


# --------------------------------------------------------------------------- in Chromium


@pytest.mark.slow
def test_browser_page_with_every_payload_runs_none(base_run, tmp_path):
    from test_html_report import _chromium

    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package (test extra) is not installed")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; or set LADRC_CHROMIUM)")
    path = tmp_path / "report.html"
    path.write_text(payload_page(base_run))
    log = []
    with sync_api.sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=exe, headless=True,
                                        args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        except Exception as exc:
            pytest.skip(f"Chromium at {exe} did not start: {str(exc).splitlines()[0]}")
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.on("console", lambda m: log.append((m.type, m.text)))
        page.on("pageerror", lambda e: log.append(("pageerror", str(e))))
        page.add_init_script("""window.__violations = [];
            document.addEventListener('securitypolicyviolation', e => window.__violations.push(e.violatedDirective));""")
        page.goto(path.as_uri(), timeout=180000)
        ran = page.evaluate("() => window.__ladrcInjected === undefined ? null : String(window.__ladrcInjected)")
        assert ran is None, f"an injected script ran: {ran}"
        page.wait_for_function("() => window.ladrcReport !== undefined && window.ladrcReport.ready === true",
                               timeout=120000)
        page.evaluate("() => window.ladrcReport.drawAll().then(() => true)")
        page.wait_for_timeout(500)
        state = page.evaluate("""() => ({
            injected: window.__ladrcInjected === undefined ? null : String(window.__ladrcInjected),
            violations: window.__violations,
            url: location.href,
            scripts: document.scripts.length,
            bad: Array.from(document.querySelectorAll('iframe, img, object, embed, meta[http-equiv=refresh], body svg > script'))
                      .map(e => e.outerHTML.slice(0, 80)),
            handlers: Array.from(document.querySelectorAll('*')).flatMap(e => Array.from(e.attributes))
                      .filter(a => a.name.startsWith('on')).map(a => a.name),
            links: Array.from(document.querySelectorAll('a[href]')).map(a => a.getAttribute('href'))
                      .filter(h => !h.startsWith('#')),
            drawn: document.querySelectorAll('.js-plotly-plot').length,
            figures: window.ladrcReport.figures().length,
            description: document.querySelector('section.scenario p').textContent})""")
        browser.close()
    assert state["injected"] is None  # no injected script ran
    assert state["violations"] == []  # and the CSP had nothing to block: the escaping held on its own
    assert state["url"] == path.as_uri()  # no refresh navigated away
    assert state["bad"] == [] and state["handlers"] == [] and state["links"] == []
    assert state["scripts"] == 5  # the page's four and plotly.js, which its glue unpacked
    assert state["drawn"] == state["figures"] > 0  # and the page still works
    assert visible(PAYLOADS["script"]) in visible(state["description"])
    assert [m for m in log if m[0] in ("error", "pageerror")] == []
