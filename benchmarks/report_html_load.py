"""How big a ``report.html`` is and how long headless Chromium takes to make it interactive.

    python benchmarks/report_html_load.py results/paper/report.html [--repeat 3] [--all]

Loads the page from disk in Debian's ``chromium`` (driven by playwright, as the tests do) and
prints, per load:

* ``interactive``: seconds from the start of navigation until the page's script says it is ready
  (``window.ladrcReport.ready``: plotly.js unpacked and run, the arrays unpacked, every figure
  near the first screen drawn), and the browser then answers a script call;
* ``first input``: seconds a click on the first scenario's play button takes to move its cursor;
* with ``--all``: seconds until every figure of the page is drawn (as a reader scrolling through
  would have them drawn one by one);
* the Content-Security-Policy violations and console errors seen (there should be none).

Timings depend on the machine and its load: say which machine, and how loaded, with any number
quoted from here.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

_WATCH = """
window.__ladrcViolations = [];
document.addEventListener("securitypolicyviolation",
  e => window.__ladrcViolations.push(e.violatedDirective + " " + e.blockedURI));
"""


def _chromium() -> str:
    for name in (os.environ.get("LADRC_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    sys.exit("no Chromium on PATH (Debian: apt-get install chromium; or set LADRC_CHROMIUM)")


def load_once(browser, page_path: Path, draw_all: bool) -> dict:
    page = browser.new_page(viewport={"width": 1500, "height": 1100})
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.add_init_script(_WATCH)
    t0 = time.perf_counter()
    page.goto(page_path.resolve().as_uri(), wait_until="commit", timeout=120000)
    page.wait_for_function("() => window.ladrcReport !== undefined && window.ladrcReport.ready !== false",
                           timeout=300000, polling=50)  # a page without `ready` draws everything first
    page.evaluate("() => 1")
    out = {"interactive": time.perf_counter() - t0}
    sections = page.evaluate("() => window.ladrcReport.sections()")
    if sections:
        sid = sections[0]
        page.evaluate(f"() => window.ladrcReport.setFrame('{sid}', 0)")
        t1 = time.perf_counter()
        page.click(f"#{sid}-player button")
        page.wait_for_function(f"() => +document.querySelector('#{sid}-player input').value > 0", timeout=60000, polling=20)
        out["first input"] = time.perf_counter() - t1
        page.click(f"#{sid}-player button")
    if draw_all:
        page.evaluate("() => window.ladrcReport.drawAll ? window.ladrcReport.drawAll().then(() => true) : true")
        out["all drawn"] = time.perf_counter() - t0
    out["timings"] = page.evaluate("() => window.ladrcReport.timings ? window.ladrcReport.timings() : []")
    out["csp violations"] = page.evaluate("() => window.__ladrcViolations")
    out["console errors"] = errors
    page.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", type=Path)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--timings", action="store_true", help="print the page's own marks (ms after navigation)")
    parser.add_argument("--all", action="store_true", help="also time drawing every figure")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    size = args.page.stat().st_size
    print(f"{args.page}: {size / 1e6:.2f} MB ({size} bytes)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), headless=True,
                                    args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        for k in range(args.repeat):
            r = load_once(browser, args.page, args.all)
            times = ", ".join(f"{key} {r[key]:.2f} s" for key in ("interactive", "first input", "all drawn") if key in r)
            print(f"load {k + 1}: {times}; CSP violations: {len(r['csp violations'])}; "
                  f"console errors: {len(r['console errors'])}")
            if args.timings:
                print("  page: " + ", ".join(f"{what} {ms / 1000:.2f} s" for what, ms in r["timings"]))
            for line in r["csp violations"] + r["console errors"]:
                print(f"  {line}")
        browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
