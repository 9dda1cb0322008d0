"""``report.html``: one self-contained page of interactive plots, tables and a 3D replay of the arm.

The page holds, per scenario, one Plotly figure per joint (rows: ``q`` against
``q_ref``; the tracking error ``|e| = |q_ref − q|`` on a log scale; the torque applied ``tau`` and
commanded ``tau_cmd`` with the drive limits; for LADRC, the LESO estimate ``z3``
against the true total disturbance ``f``; the external disturbance ``tau_d``), a 3D
view of the arm replaying each controller's ``q`` through the URDF's forward
kinematics (Pinocchio), and the text of ``report.md`` (metrics tables,
assumptions). A time cursor (play, pause, scrub, speed) moves the arm and a
vertical line on every plot of its scenario; a click on a plot moves the cursor.

Everything is inline and the page loads nothing over the network: plotly.js once, gzip-packed
(base64), which the page's one script unpacks (``DecompressionStream``) and runs as an inline
script; the figures' arrays, losslessly packed the same way (float32, :class:`_Pack`); the
figures' traces and layouts as JSON (:func:`ladrc.escaping.script_json`). Each figure is drawn
when it comes within 600 px of the viewport (``IntersectionObserver``), one at a time, so the
page is interactive once plotly.js runs and the first screen is drawn. For display each trace is
decimated to at most :data:`DISPLAY_POINTS` points (the minimum and maximum of each bucket, at
their own times, so peaks survive); the CSV files keep every sample.

User text reaches the page only through :mod:`ladrc.escaping`, and the page's
Content-Security-Policy (:func:`content_security_policy`) allows two scripts, by their hashes:
its own and plotly.js. Lines are SVG (``scatter``), not WebGL (``scattergl``): a page of 36
figures would need 36 WebGL contexts beside the 3D views', and browsers keep about 16 alive
(older ones go blank); at 1000 points a trace SVG draws fast enough.

This module builds text; it writes no file.
"""

from __future__ import annotations

import base64
import functools
import gzip
import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import plotly.graph_objects as go
import plotly.io as pio
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from ..analysis.metrics import SETTLING_BAND
from ..escaping import html_attribute, html_text, markdown_html, plotly_text, script_json
from ..robot.model import Robot
from ..scenario import Setup
from ..simulation import SimulationResult
from .plots import robust_limits

#: At most this many points per trace on the page (min/max per bucket; the CSVs keep every sample).
DISPLAY_POINTS = 1000

#: Frames per second of simulated time in the 3D replay (the arm's pose is sampled at these times).
ARM_FRAME_RATE = 25.0

#: Colours of the controllers, in scenario order (matplotlib's tab10, as in the PNG figures).
CONTROLLER_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")

#: Colour of the reference in every view.
REFERENCE_COLOR = "#222222"


@dataclass(frozen=True)
class HtmlScenario:
    """One scenario of the page: its setup and each controller's result.

    Attributes
    ----------
    name : str
        Scenario name (section title, element ids are derived from its position).
    setup : Setup
        Supplies the robot (kinematics), drive limits and disturbance.
    results : dict of str to SimulationResult
        Controller name to result, in the scenario's order.
    note : str
        A sentence shown under the scenario's description (e.g. how a variant differs).
    """

    name: str
    setup: Setup
    results: dict[str, SimulationResult]
    note: str = ""


# --------------------------------------------------------------------------- data for display


def decimate_minmax(t: np.ndarray, y: np.ndarray, max_points: int = DISPLAY_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Keep the minimum and the maximum of each of ``max_points // 2`` buckets (and the last sample).

    Parameters
    ----------
    t : ndarray, shape (N,)
    y : ndarray, shape (N,)
    max_points : int
        At least 4.

    Returns
    -------
    t_d, y_d : ndarray, shape (M,), M <= max_points + 1
        Samples of the input, in time order; the input itself when ``N <= max_points``.
    """
    t, y = np.asarray(t), np.asarray(y)
    n = t.size
    if n <= max_points:
        return t, y
    buckets = max(2, max_points // 2)
    size = -(-n // buckets)
    count = -(-n // size)
    padded = np.full(count * size, np.nan)
    padded[:n] = y
    padded = padded.reshape(count, size)
    finite = np.isfinite(padded)
    lo = np.where(finite, padded, np.inf).argmin(axis=1)
    hi = np.where(finite, padded, -np.inf).argmax(axis=1)
    base = np.arange(count) * size
    idx = np.unique(np.clip(np.concatenate([base + lo, base + hi, [n - 1]]), 0, n - 1))
    return t[idx], y[idx]


def chain_points(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Base, every joint origin and the tool point of ``robot`` at each row of ``q``.

    Forward kinematics of the URDF model (Pinocchio's ``forwardKinematics``), the
    points the 3D view joins with straight links.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (m, n), rad

    Returns
    -------
    ndarray, shape (m, n + 2, 3), m
        Row ``k``: the world origin, joint 1..n origins, the tool point
        (:attr:`Robot.flange_point`, the flange's origin in the last joint's frame).
    """
    model = robot.urdf_model
    data = model.createData()
    q = np.atleast_2d(np.asarray(q, dtype=float))
    out = np.empty((q.shape[0], robot.n + 2, 3))
    tool = pin.SE3(np.eye(3), np.asarray(robot.flange_point, dtype=float))
    for k, row in enumerate(q):
        pin.forwardKinematics(model, data, row)
        out[k, 0] = 0.0
        for i in range(1, model.njoints):
            out[k, i] = data.oMi[i].translation
        out[k, -1] = (data.oMi[model.njoints - 1] * tool).translation
    return out


def _frame_rows(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the sample of ``t`` nearest each of ``times`` (the run's last sample past its end)."""
    if t.size == 0:
        return np.zeros(times.size, dtype=int)
    right = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    return np.where(np.abs(t[left] - times) <= np.abs(t[right] - times), left, right)


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


# --------------------------------------------------------------------------- figures


def _color(i: int) -> str:
    return CONTROLLER_COLORS[i % len(CONTROLLER_COLORS)]


def _line(t, y, name, color, group, *, show, dash=None, width=1.4, max_points=DISPLAY_POINTS, hover=None):
    td, yd = decimate_minmax(t, y, max_points)
    return go.Scatter(x=_f32(td), y=_f32(yd), mode="lines", name=name, legendgroup=group, showlegend=show,
                      line={"color": color, "dash": dash, "width": width}, hovertemplate=hover)


def joint_figure(scenario: HtmlScenario, joint: int, max_points: int = DISPLAY_POINTS) -> go.Figure:
    """The interactive figure of one joint of one scenario.

    A start-up peak that would flatten the rest of the torque or LESO row is left out of
    that row's initial y-range (:func:`ladrc.report.plots.robust_limits`; double-click
    the row to see all).

    Rows (shared time axis): ``q`` with ``q_ref`` (rad; for a step, the ±2 % settling band); ``|e| = |q_ref − q|`` on a log scale
    (rad: every controller's error readable, even a hundred times apart); ``tau``
    applied (solid), ``tau_cmd`` commanded (dotted) with the drive limits (N·m); when the
    scenario has an LADRC, ``z3`` against ``f`` (rad/s²); when it has one, the external
    disturbance ``tau_d`` (N·m). Clicking a legend entry toggles a controller in every row.

    Parameters
    ----------
    scenario : HtmlScenario
    joint : int
        1-based joint.
    max_points : int
        Display decimation (see :func:`decimate_minmax`).

    Returns
    -------
    plotly Figure
        ``layout.shapes[0]`` is the time cursor (a vertical line at ``x0 = x1 = t``).
    """
    results = scenario.results
    j = joint - 1
    leso = [name for name, r in results.items() if r.z is not None and r.f is not None]
    longest = max(results.values(), key=lambda r: r.t.size)
    tau_d = scenario.setup.disturbance.evaluate_many(longest.t)[:, j]
    titles = [f"q{joint} and reference (rad)", f"tracking error |e{joint}| = |q_ref − q| (rad, log scale)",
              f"torque tau{joint} (N·m): applied solid, commanded dotted"]
    heights = [0.34, 0.22, 0.24]
    if leso:
        titles.append(f"LESO z3 (dashed) against the total disturbance f{joint} (rad/s²)")
        heights.append(0.2)
    if np.any(tau_d != 0.0):
        titles.append(f"external disturbance torque tau_d{joint} (N·m)")
        heights.append(0.12)
    rows = len(titles)
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.045, subplot_titles=titles,
                        row_heights=[h / sum(heights) for h in heights])
    fig.add_shape(type="line", xref="x", yref="paper", x0=0.0, x1=0.0, y0=0.0, y1=1.0,  # the time cursor: first
                  line={"color": "rgba(200,0,0,0.55)", "width": 1.5})
    ref_hover = "t = %{x:.4g} s<br>q_ref = %{y:.5g} rad"
    fig.add_trace(_line(longest.t, longest.q_ref[:, j], "reference q_ref", REFERENCE_COLOR, "reference", show=True,
                        dash="dash", width=1.6, max_points=max_points, hover=ref_hover), row=1, col=1)
    limit = scenario.setup.torque_limit
    for i, (key, r) in enumerate(results.items()):
        c, name = _color(i), plotly_text(key)
        fig.add_trace(_line(r.t, r.q[:, j], name, c, key, show=True, max_points=max_points,
                            hover=f"{name}<br>q = %{{y:.5g}} rad<extra></extra>"), row=1, col=1)
        fig.add_trace(_line(r.t, np.abs(r.q_ref[:, j] - r.q[:, j]), f"{name} |e|", c, key, show=False,
                            max_points=max_points, hover=f"{name}<br>|e| = %{{y:.3e}} rad<extra></extra>"), row=2, col=1)
        fig.add_trace(_line(r.t, r.tau[:, j], f"{name} tau", c, key, show=False, max_points=max_points,
                            hover=f"{name}<br>tau = %{{y:.4g}} N·m<extra></extra>"), row=3, col=1)
        if r.tau_cmd is not None:
            fig.add_trace(_line(r.t, r.tau_cmd[:, j], f"{name} tau_cmd", c, key, show=False, dash="dot", width=1.0,
                                max_points=max_points, hover=f"{name}<br>tau_cmd = %{{y:.4g}} N·m<extra></extra>"),
                          row=3, col=1)
        if key in leso:
            fig.add_trace(_line(r.t, r.f[:, j], f"{name} f", c, key, show=False, max_points=max_points,
                                hover=f"{name}<br>f = %{{y:.4g}} rad/s²<extra></extra>"), row=4, col=1)
            fig.add_trace(_line(r.t, r.z[:, 2, j], f"{name} z3", c, key, show=False, dash="dash", width=1.0,
                                max_points=max_points, hover=f"{name}<br>z3 = %{{y:.4g}} rad/s²<extra></extra>"),
                          row=4, col=1)
    if np.any(tau_d != 0.0):
        fig.add_trace(_line(longest.t, tau_d, "disturbance tau_d", "#7f3fbf", "disturbance", show=True,
                            width=1.2, max_points=max_points, hover="tau_d = %{y:.4g} N·m<extra></extra>"),
                      row=rows, col=1)
    if longest.reference_kind == "step" and longest.t.size:  # the ±2 % band of the settling time
        target, step = float(longest.q_ref[-1, j]), abs(float(longest.q_ref[-1, j] - longest.q[0, j]))
        if step > 0.0:
            fig.add_hrect(y0=target - SETTLING_BAND * step, y1=target + SETTLING_BAND * step, row=1, col=1,
                          fillcolor="rgba(44,160,44,0.15)", line_width=0, layer="below",
                          annotation_text=f"±{100 * SETTLING_BAND:g} % band", annotation_position="bottom right",
                          annotation_font_size=10)
    if limit is not None and np.isfinite(limit[j]):
        for sign in (1.0, -1.0):
            fig.add_hline(y=sign * float(limit[j]), row=3, col=1, line={"color": "#c00000", "dash": "dash", "width": 1},
                          annotation_text=f"limit ±{limit[j]:g} N·m" if sign > 0 else None,
                          annotation_position="top left", annotation_font_size=10)
    errors = np.concatenate([np.asarray(tr.y, dtype=float) for tr in fig.data if tr.name.endswith(" |e|")])
    errors = errors[np.isfinite(errors) & (errors > 0)]
    if errors.size:  # zero crossings of e would pull a log axis down to 1e-16: the bulk, at most nine decades
        top = float(np.log10(errors.max())) + 0.3
        low = max(float(np.log10(np.percentile(errors, 5.0))) - 0.7, top - 9.0)
        fig.update_yaxes(type="log", range=[low, top], dtick=1, exponentformat="power", row=2, col=1)
    for row, key in ((3, "tau"), (4, "f")):  # a start-up peak would flatten the rest: show the bulk first
        traces = [tr for tr in fig.data if tr.name.endswith(f" {key}") or (key == "f" and tr.name.endswith(" z3"))]
        if row <= rows and traces:
            limits = robust_limits(np.concatenate([np.asarray(tr.y, dtype=float) for tr in traces]))
            if limits is not None:
                fig.update_yaxes(range=list(limits), row=row, col=1)
    fig.update_layout(
        height=250 + int(900 * sum(heights)), margin={"l": 70, "r": 20, "t": 95, "b": 40},
        title={"text": f"{plotly_text(scenario.name)}: joint {joint}", "x": 0.01, "y": 0.995, "yanchor": "top",
               "font": {"size": 15}},
        legend={"orientation": "h", "yanchor": "bottom", "y": 1.04, "x": 0.0, "font": {"size": 11}},
        hovermode="x", template="plotly_white", uirevision="keep")
    fig.update_xaxes(title_text="time t (s)", row=rows, col=1)
    fig.update_annotations(font_size=12)
    return fig


def _chain_trace(points: np.ndarray, name: str, color: str, *, dash=None, width=7, opacity=1.0) -> go.Scatter3d:
    return go.Scatter3d(x=points[:, 0], y=points[:, 1], z=points[:, 2], mode="lines+markers", name=name,
                        line={"color": color, "width": width, "dash": dash}, opacity=opacity,
                        marker={"size": 3.5, "color": color}, hovertemplate=f"{name}<br>(%{{x:.3f}}, %{{y:.3f}}, "
                        "%{z:.3f}) m<extra></extra>")


def arm_replay(scenario: HtmlScenario, frame_rate: float = ARM_FRAME_RATE) -> tuple[go.Figure, dict]:
    """The 3D view of the arm and the poses it replays.

    Parameters
    ----------
    scenario : HtmlScenario
    frame_rate : float, 1/s of simulated time

    Returns
    -------
    figure : plotly Figure
        Trace 0: the reference pose (``q_ref``, grey, dashed); trace ``1 + i``: controller ``i``,
        all at ``t = 0``.
    frames : dict
        ``{"t": [frame times, s], "arms": [[frame][point][xyz] for each trace]}``, rounded to 0.1 mm.
    """
    results = scenario.results
    robot = scenario.setup.robot
    longest = max(results.values(), key=lambda r: r.t.size)
    end = float(longest.t[-1]) if longest.t.size else 0.0
    times = np.round(np.arange(int(np.floor(end * frame_rate + 1e-9)) + 1) / frame_rate, 9)
    q0 = np.broadcast_to(scenario.setup.q0, (times.size, robot.n))
    at = lambda r, arr: arr[_frame_rows(r.t, times)] if r.t.size else q0  # noqa: E731
    poses = [chain_points(robot, at(longest, longest.q_ref))]
    for r in results.values():  # a diverged run stays at its last logged pose (at q0 if it logged none)
        poses.append(chain_points(robot, at(r, r.q)))
    fig = go.Figure()
    fig.add_trace(_chain_trace(poses[0][0], "reference q_ref", "#999999", width=4, opacity=0.8))
    for i, name in enumerate(results):
        fig.add_trace(_chain_trace(poses[1 + i][0], plotly_text(name), _color(i)))
    allp = np.concatenate([p.reshape(-1, 3) for p in poses])
    center = 0.5 * (allp.max(axis=0) + allp.min(axis=0))
    half = 0.55 * float(np.max(allp.max(axis=0) - allp.min(axis=0))) or 0.5
    axis = lambda k, label: {"range": [center[k] - half, center[k] + half], "title": label,  # noqa: E731
                             "backgroundcolor": "#f4f6f8", "showspikes": False}
    fig.update_layout(height=460, margin={"l": 0, "r": 0, "t": 30, "b": 0}, uirevision="keep",
                      title={"text": "arm (forward kinematics of the URDF)", "x": 0.02, "font": {"size": 13}},
                      legend={"x": 0.0, "y": 0.98, "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
                      scene={"xaxis": axis(0, "x (m)"), "yaxis": axis(1, "y (m)"), "zaxis": axis(2, "z (m)"),
                             "aspectmode": "cube", "camera": {"eye": {"x": 1.5, "y": -1.5, "z": 0.9}}})
    frames = {"t": np.round(times, 6).tolist(),
              "arms": [np.round(p, 4).tolist() for p in poses]}
    return fig, frames


def robustness_figure(study) -> go.Figure:
    """Summed rms_error of each controller against each plant change (see :mod:`ladrc.report.robustness`).

    Parameters
    ----------
    study : RobustnessStudy

    Returns
    -------
    plotly Figure
        One panel per varied parameter, log y; an infinite stiffness (the rigid nominal plant)
        is a dotted horizontal line, not a point on the axis.
    """
    from .robustness import PARAMETER_LABELS

    params = study.parameters
    fig = make_subplots(rows=1, cols=len(params), subplot_titles=[PARAMETER_LABELS.get(p, (p, ""))[0] for p in params],
                        horizontal_spacing=0.07)
    for k, param in enumerate(params, start=1):
        _, scale = PARAMETER_LABELS.get(param, (param, "linear"))
        for i, key in enumerate(study.controllers):
            values, errs = study.series(param, key)
            c = plotly_text(key)
            finite_x = np.isfinite(values) & np.isfinite(errs)
            fig.add_trace(go.Scatter(x=values[finite_x], y=errs[finite_x], mode="lines+markers", name=c,
                                     legendgroup=key, showlegend=k == 1, line={"color": _color(i)},
                                     hovertemplate=f"{c}<br>%{{x:.4g}}: Σ rms_error %{{y:.4g}} rad<extra></extra>"),
                          row=1, col=k)
            rigid = ~np.isfinite(values) & np.isfinite(errs)
            for e in errs[rigid]:  # the label's y in log10 units: plotly places annotations so on a log axis
                fig.add_hline(y=float(e), row=1, col=k, line={"color": _color(i), "dash": "dot", "width": 1})
                fig.add_annotation(x=1.0, xref=f"x{k if k > 1 else ''} domain", y=float(np.log10(e)),
                                   yref=f"y{k if k > 1 else ''}", text=f"{c}, rigid", showarrow=False,
                                   xanchor="right", yanchor="bottom", font={"size": 10, "color": _color(i)})
        fig.update_xaxes(type="log" if scale == "log" else "linear", row=1, col=k)
        fig.update_yaxes(type="log", row=1, col=k)
    fig.update_yaxes(title_text="Σ rms_error over joints (rad)", row=1, col=1)
    fig.update_layout(height=420, template="plotly_white", margin={"l": 70, "r": 20, "t": 60, "b": 40},
                      legend={"orientation": "h", "y": 1.12, "x": 0.0})
    return fig


# --------------------------------------------------------------------------- page


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0; color: #1b1b1b; background: #fff; }
header { padding: 14px 24px; border-bottom: 1px solid #ddd; background: #fafafa; }
header h1 { font-size: 20px; margin: 0 0 6px 0; }
header p { margin: 4px 0; font-size: 13px; color: #444; max-width: 1100px; }
nav a { margin-right: 14px; font-size: 13px; }
section.scenario { padding: 8px 24px 24px 24px; border-bottom: 1px solid #eee; }
section h2 { font-size: 18px; }
.layout { display: grid; grid-template-columns: minmax(330px, 32%) 1fr; gap: 16px; align-items: start; }
.side { position: sticky; top: 0; background: #fff; padding-top: 6px; }
.player { display: flex; flex-wrap: wrap; gap: 8px; align-items: center; font-size: 13px; margin: 6px 0; }
.player input[type=range] { flex: 1 1 180px; }
.player .time { font-variant-numeric: tabular-nums; min-width: 95px; }
.plots > div { margin-bottom: 10px; }
.figure:empty { background: repeating-linear-gradient(-45deg, #fafafa 0 12px, #f3f3f3 12px 24px); }
.report { padding: 8px 24px 40px 24px; max-width: 1300px; font-size: 14px; }
.report table { border-collapse: collapse; margin: 8px 0 14px 0; font-size: 12.5px; }
.report th, .report td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
.report th:first-child, .report td:first-child { text-align: left; }
.report code { background: #f3f3f3; padding: 0 3px; }
.note { font-size: 12px; color: #555; }
#ladrc-status { color: #c00000; }
"""

# The page's only script. It unpacks plotly.js (gzip, base64) and runs it as an inline script that
# the page's Content-Security-Policy allows by its hash; unpacks the figures' arrays (float32, bytes
# grouped by significance, gzip, base64); draws each figure when it comes near the viewport
# (IntersectionObserver), one at a time; and wires the time cursor of each scenario to its arm
# (Plotly.restyle) and to a line on its plots (Plotly.relayout); a click on a plot moves the cursor.
_GLUE = r"""
(function () {
  "use strict";
  const META = JSON.parse(document.getElementById("ladrc-figures").textContent);
  const status = document.getElementById("ladrc-status");
  function bytesOf(id) {
    const s = atob(document.getElementById(id).textContent.trim()), b = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) b[i] = s.charCodeAt(i);
    return b;
  }
  async function inflate(id) {
    const stream = new Blob([bytesOf(id)]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }
  let PACK = null;
  function floats(ref) {  // [byte offset, count]: float32 bit patterns, differenced, byte plane by byte plane
    const off = ref[0], n = ref[1], p0 = PACK.subarray(off, off + n), p1 = PACK.subarray(off + n, off + 2 * n),
          p2 = PACK.subarray(off + 2 * n, off + 3 * n), p3 = PACK.subarray(off + 3 * n, off + 4 * n);
    const bits = new Uint32Array(n);
    let acc = 0;
    for (let i = 0; i < n; i++) {
      acc = (acc + (p0[i] | (p1[i] << 8) | (p2[i] << 16) | (p3[i] << 24))) >>> 0;
      bits[i] = acc;
    }
    return new Float32Array(bits.buffer);
  }
  function resolve(node) {
    if (Array.isArray(node)) return node.map(resolve);
    if (node === null || typeof node !== "object") return node;
    if (Object.prototype.hasOwnProperty.call(node, "ladrcArray")) return floats(node.ladrcArray);
    const out = {};
    for (const k of Object.keys(node)) out[k] = resolve(node[k]);
    return out;
  }
  const cursor = {}, drawn = {}, owner = {}, state = {}, replay = {}, timings = [];
  function mark(what) { timings.push([what, Math.round(performance.now())]); }
  function drawOne(id) {
    const spec = META.figures[id], el = document.getElementById(id);
    const layout = resolve(spec.layout);
    layout.template = META.templates[spec.template];
    const sid = owner[id];
    if (sid !== undefined && layout.shapes && layout.shapes.length && !id.endsWith("-arm")) {
      const t = cursor[sid] || 0; layout.shapes[0].x0 = t; layout.shapes[0].x1 = t;
    }
    const data = resolve(spec.data);
    if (sid !== undefined && id.endsWith("-arm")) {
      const k = state[sid].frame;
      data.forEach(function (tr, i) { const p = armPoints(sid, i, k); tr.x = p[0]; tr.y = p[1]; tr.z = p[2]; });
    }
    return Plotly.newPlot(el, data, layout, META.config).then(function () {
      mark("drew " + id);
      if (sid !== undefined && !id.endsWith("-arm")) {
        el.on("plotly_click", function (ev) {
          if (ev.points && ev.points.length) setFrame(sid, nearest(replay[sid].t, +ev.points[0].x), false);
        });
      }
      return el;
    });
  }
  let queue = Promise.resolve();
  const idle = window.requestIdleCallback ? (f => window.requestIdleCallback(f, {timeout: 500}))
                                          : (f => setTimeout(f, 0));
  function draw(id) {  // one figure at a time, each once the browser has answered pending input
    if (drawn[id]) return drawn[id];
    const p = queue.then(() => new Promise(r => idle(() => r()))).then(() => drawOne(id));
    queue = p.catch(() => null);
    drawn[id] = p;
    return p;
  }
  function nearest(ts, t) {
    let lo = 0, hi = ts.length - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid - 1; }
    if (lo + 1 < ts.length && ts[lo + 1] - t < t - ts[lo]) lo += 1;
    return lo;
  }
  function armPoints(sid, i, k) {  // arms[i][(3 * point + xyz) * frames + k]
    const d = replay[sid], a = d.arms[i], p = d.points, f = d.t.length, xs = [], ys = [], zs = [];
    for (let j = 0; j < p; j++) { const o = 3 * j * f + k; xs.push(a[o]); ys.push(a[o + f]); zs.push(a[o + 2 * f]); }
    return [xs, ys, zs];
  }
  function isDrawn(id) { return document.getElementById(id).classList.contains("js-plotly-plot"); }
  function setFrame(sid, k, fromPlayer) {
    const d = replay[sid], s = state[sid];
    k = Math.max(0, Math.min(d.t.length - 1, k | 0));
    s.frame = k;
    const t = d.t[k];
    cursor[sid] = t;
    if (isDrawn(d.arm)) {
      const xs = [], ys = [], zs = [], idx = [];
      d.arms.forEach(function (arm, i) {
        const p = armPoints(sid, i, k); xs.push(p[0]); ys.push(p[1]); zs.push(p[2]); idx.push(i);
      });
      Plotly.restyle(d.arm, {x: xs, y: ys, z: zs}, idx);
    }
    d.plots.forEach(function (pid) { if (isDrawn(pid)) Plotly.relayout(pid, {"shapes[0].x0": t, "shapes[0].x1": t}); });
    s.slider.value = k;
    s.label.textContent = "t = " + t.toFixed(3) + " s";
    if (!fromPlayer) s.simTime = t;
  }
  function tick(sid, now) {
    const s = state[sid], d = replay[sid];
    if (!s.playing) return;
    if (s.last !== null) s.simTime += (now - s.last) / 1000 * s.speed;
    s.last = now;
    const end = d.t[d.t.length - 1];
    if (s.simTime > end) s.simTime = 0;
    const k = nearest(d.t, s.simTime);
    if (k !== s.frame) setFrame(sid, k, true);
    requestAnimationFrame(n => tick(sid, n));
  }
  async function start() {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser cannot unpack the page (it needs DecompressionStream: Chrome 80, " +
                      "Firefox 113, Safari 16.4 or later)");
    }
    mark("start");
    const lib = await inflate("ladrc-plotly");
    mark("unpacked plotly.js");
    const script = document.createElement("script");  // allowed by its hash in the page's Content-Security-Policy
    script.textContent = new TextDecoder().decode(lib);
    document.head.appendChild(script);
    if (typeof Plotly === "undefined") throw new Error("plotly.js did not load");
    mark("ran plotly.js");
    PACK = await inflate("ladrc-arrays");
    mark("unpacked the arrays");
    Object.keys(META.replay).forEach(function (sid) {
      const r = META.replay[sid], t = new Float64Array(r.frames);
      for (let k = 0; k < r.frames; k++) t[k] = Math.round(k / r.rate * 1e6) / 1e6;
      replay[sid] = {arm: r.arm, plots: r.plots, points: r.points, t: t, arms: r.arms.map(resolve)};
      owner[r.arm] = sid; r.plots.forEach(pid => { owner[pid] = sid; });
      const root = document.getElementById(sid + "-player");
      const s = state[sid] = {frame: 0, simTime: 0, playing: false, last: null, speed: 1,
        slider: root.querySelector("input"), label: root.querySelector(".time")};
      const button = root.querySelector("button"), speed = root.querySelector("select");
      s.slider.max = r.frames - 1;
      s.slider.addEventListener("input", () => setFrame(sid, +s.slider.value, false));
      speed.addEventListener("change", () => { s.speed = +speed.value; });
      button.addEventListener("click", function () {
        s.playing = !s.playing; s.last = null;
        button.textContent = s.playing ? "❚❚ pause" : "▶ play";
        if (s.playing) requestAnimationFrame(n => tick(sid, n));
      });
    });
    const ids = Object.keys(META.figures);
    const visible = [];
    const seen = new Promise(function (done) {
      const observer = new IntersectionObserver(function (entries) {
        entries.forEach(function (e) {
          if (!e.isIntersecting) return;
          observer.unobserve(e.target);
          const drawing = draw(e.target.id), box = e.boundingClientRect;
          if (box.top < window.innerHeight && box.bottom > 0) visible.push(drawing);  // on the first screen
        });
        done();
      }, {rootMargin: "600px 0px"});
      ids.forEach(id => observer.observe(document.getElementById(id)));
    });
    window.ladrcReport = {
      setFrame: (sid, k) => setFrame(sid, k, false), frames: sid => replay[sid].t.length,
      sections: () => Object.keys(replay), figures: () => ids.slice(), draw: draw,
      drawAll: () => Promise.all(ids.map(draw)), timings: () => timings.slice(), ready: false};
    await seen;
    await Promise.all(visible);
    window.ladrcReport.ready = true;
    mark("ready");
    status.textContent = "";
  }
  start().catch(function (err) { status.textContent = "The plots could not be drawn: " + err.message; throw err; });
})();
"""

#: Plotly's configuration of every figure on the page.
_CONFIG = {"displaylogo": False, "responsive": True, "scrollZoom": False}


class _Pack:
    """The page's float32 arrays, one after another, losslessly packed for gzip: each array's bit
    patterns as differences to the previous value (uint32, wrapping), stored byte plane by byte
    plane (the four bytes grouped by significance). gzip makes this about 45 % smaller than the
    plain floats (measured on ``ladrc paper``'s page)."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0

    def add(self, values) -> dict:
        a = np.ascontiguousarray(np.asarray(values, dtype="<f4").ravel())
        ref = {"ladrcArray": [self.size, int(a.size)]}
        bits = a.view("<u4")
        delta = np.diff(bits, prepend=np.uint32(0)).astype("<u4")  # uint32 arithmetic wraps
        planes = delta.view(np.uint8).reshape(-1, 4).T.tobytes()
        self.parts.append(planes)
        self.size += len(planes)
        return ref

    def payload(self) -> str:
        return _gzip_base64(b"".join(self.parts))


def _gzip_base64(data: bytes) -> str:
    """``data`` gzip-compressed (level 9, no time stamp: the same input gives the same page), base64."""
    return base64.b64encode(gzip.compress(data, 9, mtime=0)).decode("ascii")


@functools.lru_cache(maxsize=1)
def _plotly_bundle() -> tuple[str, str]:
    """plotly.js packed for the page (gzip, base64) and the CSP source of its text (``'sha256-…'``)."""
    text = get_plotlyjs().encode("utf-8")
    return _gzip_base64(text), _csp_hash(text)


def _csp_hash(script: bytes) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(script).digest()).decode("ascii") + "'"


def content_security_policy() -> str:
    """The page's Content-Security-Policy: scripts only by the hashes of its own glue and of plotly.js.

    Nothing is loaded from anywhere (``default-src 'none'``); no inline script other than those
    two runs, whatever a page's text holds; ``eval`` is not allowed. Styles may be inline
    (Plotly sets them); images only from ``data:`` and ``blob:`` URLs (Plotly's own).
    """
    return ("default-src 'none'; script-src " + _csp_hash(_GLUE.encode("utf-8")) + " " + _plotly_bundle()[1]
            + "; style-src 'unsafe-inline'; img-src data: blob:; font-src data:; base-uri 'none'; "
            "form-action 'none'")


def _figure_spec(fig: go.Figure, pack: _Pack, templates: list) -> dict:
    """One figure for the page: its traces and layout as JSON-ready dicts, every array in ``pack``,
    the template shared with the page's other figures."""
    data = []
    for tr in fig.data:
        arrays = {k: getattr(tr, k) for k in ("x", "y", "z") if getattr(tr, k, None) is not None}
        spec = tr.to_plotly_json()
        for k, v in arrays.items():
            spec[k] = pack.add(v)
        data.append(spec)
    layout = fig.layout.to_plotly_json()
    template = layout.pop("template", None)
    key = pio.json.to_json_plotly(template)
    if key not in templates:
        templates.append(key)
    return {"data": data, "layout": layout, "template": templates.index(key)}


def _figure_div(fig: go.Figure, div_id: str, figures: dict, pack: _Pack, templates: list) -> str:
    figures[div_id] = _figure_spec(fig, pack, templates)
    height = int(fig.layout.height or 450)
    return f'<div class="figure" id="{html_attribute(div_id)}" style="height:{height}px; width:100%"></div>'


def _markdown_body(text: str) -> str:
    """``report.md`` as HTML (:func:`ladrc.escaping.markdown_html`), without its image embeds (the PNGs
    are files beside the page, not in it) and its first heading."""
    text = re.sub(r"^!\[[^\]]*\]\([^)]*\)\s*$", "", text, flags=re.M)
    return re.sub(r"<h1>.*?</h1>", "", markdown_html(text), count=1, flags=re.S)


def report_html(scenarios: Sequence[HtmlScenario], report_markdown: str, *, title: str,
                robustness=None, max_points: int = DISPLAY_POINTS, frame_rate: float = ARM_FRAME_RATE) -> str:
    """The text of ``report.html``.

    User text (scenario names and descriptions, controller names, ``report_markdown``'s text,
    ``title``) goes through :mod:`ladrc.escaping`; the page's Content-Security-Policy
    (:func:`content_security_policy`) runs no script but its own.

    Parameters
    ----------
    scenarios : sequence of HtmlScenario
        In page order.
    report_markdown : str
        The text of ``report.md`` (rendered at the end of the page: tables, assumptions).
    title : str
    robustness : RobustnessStudy, optional
        Adds its interactive figure.
    max_points : int
        Display decimation of each trace.
    frame_rate : float, 1/s
        Poses per second of simulated time in the 3D replay.

    Returns
    -------
    str
        A complete HTML document with every script and style inline.
    """
    parts, replay, nav = [], {}, []
    figures, templates, pack = {}, [], _Pack()
    for s_i, sc in enumerate(scenarios):
        sid = f"s{s_i}"
        nav.append(f'<a href="#{sid}">{html_text(sc.name)}</a>')
        arm_fig, frames = arm_replay(sc, frame_rate)
        plot_ids = [f"{sid}-j{j}" for j in range(1, sc.setup.n + 1)]
        replay[sid] = {"arm": f"{sid}-arm", "plots": plot_ids, "rate": frame_rate, "frames": len(frames["t"]),
                       "points": sc.setup.n + 2,  # each pose along time: [point][xyz][frame]
                       "arms": [pack.add(np.asarray(a, dtype=float).transpose(1, 2, 0)) for a in frames["arms"]]}
        desc = sc.setup.scenario.description
        controllers = ", ".join(html_text(c) for c in sc.results)
        diverged = "".join(f'<p class="note" style="color:#c00000">{html_text(r.diverged)}</p>'
                           for r in sc.results.values() if r.diverged)
        plots = "\n".join(_figure_div(joint_figure(sc, j, max_points), pid, figures, pack, templates)
                          for j, pid in zip(range(1, sc.setup.n + 1), plot_ids))
        parts.append(f"""
<section class="scenario" id="{sid}">
<h2>{html_text(sc.name)}</h2>
<p>{html_text(desc)} Controllers: {controllers}.{" " + html_text(sc.note) if sc.note else ""}</p>{diverged}
<div class="layout">
<div class="side">
{_figure_div(arm_fig, f"{sid}-arm", figures, pack, templates)}
<div class="player" id="{sid}-player">
<button type="button">▶ play</button>
<input type="range" min="0" max="0" step="1" value="0" aria-label="time cursor">
<span class="time">t = 0.000 s</span>
<label>speed <select>
<option value="0.1">0.1×</option><option value="0.25">0.25×</option><option value="0.5">0.5×</option>
<option value="1" selected>1×</option><option value="2">2×</option><option value="4">4×</option>
</select></label>
</div>
<p class="note">Drag the cursor, or click a plot, to put every controller's arm at that time; the red line on
the plots follows. Poses every {1.0 / frame_rate:g} s. Drag the view to turn it; click a legend entry to hide a
controller (in the plots: in every row of that joint).</p>
</div>
<div class="plots">
{plots}
</div>
</div>
</section>""")
    if robustness is not None:
        nav.append('<a href="#robustness">robustness</a>')
        parts.append(f'<section class="scenario" id="robustness"><h2>Robustness to plant changes</h2>'
                     f'{_figure_div(robustness_figure(robustness), "robustness-plot", figures, pack, templates)}'
                     '</section>')
    nav.append('<a href="#report">tables and assumptions</a>')
    meta = {"figures": figures, "templates": [json.loads(t) for t in templates], "replay": replay, "config": _CONFIG}
    plotly_js, _ = _plotly_bundle()
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{html_attribute(content_security_policy())}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html_text(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header>
<h1>{html_text(title)}</h1>
<p>Interactive view of the results: drag to zoom (double-click to reset), hover for values, click a legend entry to
hide a controller. Each plot is drawn when it scrolls into view. For display every trace is decimated to at most
{max_points} points (the minimum and maximum of each time bucket, so peaks are kept); the CSV files beside this
page hold every sample.</p>
<p id="ladrc-status">Unpacking the plots…</p>
<nav>{" ".join(nav)}</nav>
</header>
{"".join(parts)}
<section class="report" id="report">
<h2>Tables and assumptions (the text of report.md)</h2>
{_markdown_body(report_markdown)}
</section>
<script type="application/octet-stream" id="ladrc-plotly">{plotly_js}</script>
<script type="application/octet-stream" id="ladrc-arrays">{pack.payload()}</script>
<script type="application/json" id="ladrc-figures">{script_json(pio.json.to_json_plotly(meta))}</script>
<script>{_GLUE}</script>
</body>
</html>
"""
