"""``report.html``: the page's data, and the page itself in a real (headless) Chromium.

The browser tests need Debian's ``chromium`` (``.ci/run`` installs it) and the ``playwright``
Python package (the ``test`` extra), which drives that system browser through
``executable_path``; without either they skip and say why.
"""

from __future__ import annotations

import base64
import dataclasses
import gzip
import hashlib
import io
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ladrc.report.html import (DISPLAY_POINTS, HtmlScenario, arm_replay, chain_points, content_security_policy,
                               decimate_minmax, joint_figure, report_html)
from ladrc.report.paper import PaperRun, paper_figure_names, paper_report_markdown
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup


# --------------------------------------------------------------------------- data, no browser


def test_decimate_minmax_keeps_extremes_and_ends():
    t = np.linspace(0.0, 10.0, 20001)
    y = np.sin(3 * t) + 0.001 * t
    y[7777] = 50.0  # a one-sample spike
    td, yd = decimate_minmax(t, y, 400)
    assert td.size <= 401 and np.all(np.diff(td) > 0)
    assert yd.max() == 50.0 and yd.min() == y.min()
    assert td[0] == t[0] and td[-1] == t[-1]
    np.testing.assert_array_equal(yd, y[np.searchsorted(t, td)])  # samples of the input, not averages
    short_t, short_y = decimate_minmax(t[:100], y[:100], 400)
    assert short_t.size == 100


def test_chain_points_are_pinocchio_frames_and_rigid(paper_arm):
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, size=(5, paper_arm.n))
    pts = chain_points(paper_arm, q)
    assert pts.shape == (5, paper_arm.n + 2, 3)
    data = paper_arm.urdf_model.createData()
    pin.forwardKinematics(paper_arm.urdf_model, data, q[2])
    np.testing.assert_allclose(pts[2, 3], data.oMi[3].translation, atol=1e-12)
    # links are rigid: the distance between consecutive points does not depend on q
    lengths = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), atol=1e-12)
    assert np.all(pts[:, 0] == 0.0)


def short_scenario(name: str, duration: float) -> HtmlScenario:
    text = builtin_text(name).replace("duration = 20.0", f"duration = {duration}")
    setup = build(load_scenario_text(text, name, Path.cwd()))
    return HtmlScenario(name, setup, run_setup(setup))


@pytest.fixture(scope="module")
def scenarios():
    """Short real runs: the tracking scenario (three controllers) and the experiment (limits, flexible)."""
    return [short_scenario("paper-tracking", 0.6), short_scenario("paper-experiment", 0.4)]


def small_study():
    """A robustness study written by hand: two controllers, a payload sweep and a stiffness sweep with rigid."""
    from ladrc.studies.robustness import RobustnessPoint, RobustnessStudy

    points = [RobustnessPoint(p, v, {"LADRC": e1, "PID": e2}, {"LADRC": None, "PID": None})
              for p, v, e1, e2 in (("payload_mass", 0.0, 1.0, 5.0), ("payload_mass", 5.0, 1.3, 5.4),
                                   ("stiffness", 1e4, 1.2, 5.1), ("stiffness", float("inf"), 1.0, 5.0))]
    return RobustnessStudy("paper-tracking", 10.0, ("LADRC", "PID"), True, points)


@pytest.fixture(scope="module")
def page_file(scenarios, tmp_path_factory):
    runs = {s.name: PaperRun.from_setup(s.setup, s.results) for s in scenarios}
    md = paper_report_markdown(runs, paper_figure_names(runs))
    path = tmp_path_factory.mktemp("html") / "report.html"
    path.write_text(report_html(scenarios, md, title="ladrc test report", robustness=small_study(), frame_rate=50.0))
    return path


def test_joint_figure_rows_and_limits(scenarios):
    tracking, experiment = scenarios
    fig = joint_figure(tracking, 2)
    names = [tr.name for tr in fig.data]
    assert names[0] == "reference q_ref" and {"LADRC", "LADRC-FF", "PID"} <= set(names)
    assert {"LADRC z3", "LADRC f", "PID tau", "PID |e|"} <= set(names)
    e = next(tr for tr in fig.data if tr.name == "PID |e|")
    r = tracking.results["PID"]
    np.testing.assert_allclose(np.asarray(e.y, float), np.abs(r.q_ref[:, 1] - r.q[:, 1]).astype(np.float32))
    assert fig.layout.yaxis2.type == "log"
    low, top = fig.layout.yaxis2.range
    for tr in fig.data:  # every controller's error is inside the log axis, not squashed below it
        if tr.name.endswith(" |e|"):
            assert low < np.log10(np.median(np.asarray(tr.y, float))) < top, tr.name
    # the experiment has drive limits: drawn as two horizontal lines at ±limit, and tau_cmd traces
    fig = joint_figure(experiment, 1)
    limit = float(experiment.setup.torque_limit[0])
    ys = sorted(s.y0 for s in fig.layout.shapes if s.type == "line" and s.y0 == s.y1)
    assert ys == [-limit, limit]
    band = [s for s in fig.layout.shapes if s.type == "rect"]  # the step's ±2 % band around the target
    r = experiment.results["LADRC"]
    target, step = r.q_ref[-1, 0], abs(r.q_ref[-1, 0] - r.q[0, 0])
    assert len(band) == 1 and (band[0].y0, band[0].y1) == pytest.approx((target - 0.02 * step, target + 0.02 * step))
    assert any(tr.name == "LADRC tau_cmd" for tr in fig.data)


def test_arm_replay_frames_follow_q(scenarios):
    sc = scenarios[0]
    fig, frames = arm_replay(sc, frame_rate=20.0)
    t = np.asarray(frames["t"])
    assert t[0] == 0.0 and t[-1] <= sc.results["LADRC"].t[-1] + 1e-9 and np.allclose(np.diff(t), 0.05)
    assert len(frames["arms"]) == 1 + len(sc.results) and len(fig.data) == 1 + len(sc.results)
    r = sc.results["PID"]
    k = 7
    row = int(np.argmin(np.abs(r.t - t[k])))
    np.testing.assert_allclose(frames["arms"][3][k], chain_points(sc.setup.robot, r.q[row:row + 1])[0], atol=1e-4)


def test_page_is_self_contained(page_file):
    text = page_file.read_text()
    packed = text.split('<script type="application/octet-stream" id="ladrc-plotly">')[1].split("</script>")[0]
    library = gzip.decompress(base64.b64decode(packed)).decode()
    assert library.count("* plotly.js v") == 1 and text.count('id="ladrc-plotly"') == 1  # the library inlined once
    assert content_security_policy() in text.replace("&#x27;", "'")  # allowed by its hash, as the glue is
    assert _csp_source(library) in content_security_policy()
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", text)  # nothing loaded from elsewhere
    assert "decimated" in text and str(DISPLAY_POINTS) in text
    assert "What these simulations assume" in text and "<table>" in text


def test_page_arrays_unpack_to_the_figures_values(page_file, scenarios):
    """The packed arrays (float32 bit patterns differenced, byte planes, gzip) read back exactly, as the glue does."""
    import json

    text = page_file.read_text()
    block = lambda name: text.split(f'id="{name}">')[1].split("</script>")[0]  # noqa: E731
    pack = gzip.decompress(base64.b64decode(block("ladrc-arrays")))
    meta = json.loads(block("ladrc-figures"))

    def floats(ref):
        off, n = ref["ladrcArray"]
        planes = [np.frombuffer(pack, np.uint8, n, off + b * n).astype(np.uint64) << np.uint64(8 * b) for b in range(4)]
        return (np.cumsum(sum(planes)) % (1 << 32)).astype(np.uint32).view(np.float32)

    fig = joint_figure(scenarios[1], 3)
    spec = meta["figures"]["s1-j3"]
    assert [t["name"] for t in spec["data"]] == [t.name for t in fig.data]
    for tr, packed in zip(fig.data, spec["data"]):
        np.testing.assert_array_equal(floats(packed["x"]), np.asarray(tr.x, np.float32))
        np.testing.assert_array_equal(floats(packed["y"]), np.asarray(tr.y, np.float32))
    arm = np.asarray(arm_replay(scenarios[0], frame_rate=50.0)[1]["arms"][2], np.float32)  # [frame][point][xyz]
    got = floats(meta["replay"]["s0"]["arms"][2]).reshape(arm.shape[1], 3, arm.shape[0])  # [point][xyz][frame]
    np.testing.assert_array_equal(got.transpose(2, 0, 1), arm)


def _csp_source(script: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(script.encode()).digest()).decode() + "'"


# --------------------------------------------------------------------------- in Chromium


def _chromium() -> str | None:
    for name in (os.environ.get("LADRC_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="module")
def browser_page(page_file):
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package (test extra) is not "
                                   "installed: pip install '.[test]'")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; or set LADRC_CHROMIUM)")
    log = {"console": [], "requests": []}
    with sync_api.sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=exe, headless=True,
                                        args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        except Exception as exc:  # a browser that cannot start here is an environment problem
            pytest.skip(f"Chromium at {exe} did not start: {str(exc).splitlines()[0]}")
        page = browser.new_page(viewport={"width": 1500, "height": 1100})
        page.on("console", lambda m: log["console"].append((m.type, m.text)))
        page.on("pageerror", lambda e: log["console"].append(("pageerror", str(e))))
        page.on("request", lambda r: log["requests"].append(r.url))
        page.goto(page_file.as_uri(), timeout=180000)  # a loaded 2-core machine takes its time
        page.wait_for_function("() => window.ladrcReport !== undefined && window.ladrcReport.ready", timeout=60000)
        page.evaluate("() => window.ladrcReport.drawAll().then(() => true)")  # figures are drawn as they come into view
        page.wait_for_timeout(1500)
        yield page, log
        browser.close()


def _pixels(page, selector: str) -> np.ndarray:
    from PIL import Image

    loc = page.locator(selector)
    loc.scroll_into_view_if_needed()
    return np.asarray(Image.open(io.BytesIO(loc.screenshot())).convert("RGB")).astype(int)


def _count_color(img: np.ndarray, hex_color: str, tol: int = 40) -> int:
    rgb = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.all(np.abs(img - rgb) <= tol, axis=2)))


@pytest.mark.slow
def test_browser_no_console_errors_no_network(browser_page, page_file):
    page, log = browser_page
    errors = [m for m in log["console"] if m[0] in ("error", "pageerror")]
    assert errors == []
    assert log["requests"] == [page_file.as_uri()]  # the page itself, nothing else


@pytest.mark.slow
def test_browser_every_plot_and_arm_renders(browser_page, scenarios):
    page, _ = browser_page
    ids = page.evaluate("() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => d.id)")
    expected = [f"s{i}-{part}" for i, sc in enumerate(scenarios)
                for part in ["arm"] + [f"j{j}" for j in range(1, sc.setup.n + 1)]] + ["robustness-plot"]
    assert sorted(ids) == sorted(expected)
    for pid in expected:
        if pid.endswith("arm"):
            continue
        drawn = page.evaluate(f"() => document.getElementById('{pid}').querySelectorAll('.scatterlayer .trace path.js-line')"
                              ".length")
        assert drawn >= 4, pid
        img = _pixels(page, f"#{pid}")
        assert _count_color(img, "#1f77b4") > 200, pid  # LADRC's line is on screen
    for i, sc in enumerate(scenarios):
        img = _pixels(page, f"#s{i}-arm")
        assert img.std() > 10
        for c, color in zip(sc.results, ("#1f77b4", "#ff7f0e", "#2ca02c")):
            assert _count_color(img, color) > 50, (sc.name, c)  # each controller's arm is drawn (WebGL)


@pytest.mark.slow
def test_browser_play_advances_the_cursor(browser_page):
    page, _ = browser_page
    page.evaluate("() => window.ladrcReport.setFrame('s1', 0)")
    button = page.locator("#s1-player button")
    button.click()
    page.wait_for_function("() => +document.querySelector('#s1-player input').value > 0", timeout=20000)
    button.click()  # pause: the cursor stops
    page.wait_for_timeout(200)
    held = page.evaluate("() => +document.querySelector('#s1-player input').value")
    page.wait_for_timeout(500)
    assert page.evaluate("() => +document.querySelector('#s1-player input').value") == held
    assert "play" in button.inner_text()


@pytest.mark.slow
def test_browser_time_cursor_moves_the_arm(browser_page, scenarios):
    page, _ = browser_page
    sc = scenarios[0]
    before = _pixels(page, "#s0-arm")
    k = page.evaluate("() => window.ladrcReport.frames('s0')") - 1
    page.evaluate(f"""() => {{ const s = document.querySelector('#s0-player input');
                        s.value = {k}; s.dispatchEvent(new Event('input')); }}""")
    page.wait_for_timeout(500)
    t_k = page.evaluate("() => document.getElementById('s0-j1').layout.shapes[0].x0")
    assert t_k == pytest.approx(k / 50.0)
    assert "t = " + f"{t_k:.3f}" in page.inner_text("#s0-player .time")
    r = sc.results["PID"]
    row = int(np.argmin(np.abs(r.t - t_k)))
    want = chain_points(sc.setup.robot, r.q[row:row + 1])[0]
    got = np.array(page.evaluate("() => ['x','y','z'].map(a => Array.from(document.getElementById('s0-arm').data[3][a]))")).T
    np.testing.assert_allclose(got, want, atol=1e-4)
    after = _pixels(page, "#s0-arm")
    assert before.shape == after.shape and np.mean(np.any(before != after, axis=2)) > 0.002  # the picture moved


@pytest.mark.slow
def test_cli_run_writes_report_md_and_html(tmp_path):
    from ladrc.cli.main import main

    scenario = tmp_path / "short.toml"
    scenario.write_text(builtin_text("paper-experiment").replace("duration = 20.0", "duration = 0.2"))
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--engine", "pinocchio"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"report.md", "report.html", "tracking.png", "torque.png", "LADRC_leso.png", "LADRC.csv"} <= names
    page = (out / "report.html").read_text()
    assert 'id="s0-arm"' in page and 'id="s0-j6"' in page and "ladrc run: paper-experiment" in page
    assert "## paper-experiment" in (out / "report.md").read_text()


def test_page_of_a_diverged_run_says_so_and_keeps_its_rows(scenarios):
    sc = scenarios[0]
    msg = "joint 2 left |v| <= 100 rad/s at t = 0.2 s"
    cut = sc.results["PID"].truncated(200)
    broken = HtmlScenario(sc.name, sc.setup, {"LADRC": sc.results["LADRC"],
                                              "PID": dataclasses.replace(cut, diverged=msg)})
    _, frames = arm_replay(broken, frame_rate=20.0)
    pid = np.asarray(frames["arms"][2])
    np.testing.assert_allclose(pid[-1], pid[4], atol=1e-4)  # after its last row (t = 0.199 s) it stays put
    page = report_html([broken], "# t\n", title="t")
    assert msg.replace("<", "&lt;") in page
