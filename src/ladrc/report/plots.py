"""Figures of simulation results.

Every function draws on Matplotlib ``Figure`` objects made directly (no
``pyplot``, no global state), takes an optional axes to draw into and returns
the figure. Nothing here shows or saves a figure: the command-line layer does.

Joints are numbered from 1 in every argument, title and label.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..analysis.metrics import SETTLING_BAND, overshoot_pct, settling_time
from ..simulation import SimulationResult
from ..simulation.result import time_text

#: Line style of the reference in every figure.
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.2, "zorder": 3}
#: Colour of the divergence note.
DIVERGED_COLOR = "tab:red"


def _joint_index(n: int, joint: int) -> int:
    """0-based index of the 1-based ``joint`` of an ``n``-joint result; ValueError if out of range."""
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 1 <= joint <= n:
        raise ValueError(f"joint: expected an integer in 1..{n}, got {joint!r}")
    return int(joint) - 1


def _joint_list(n: int, joints: Sequence[int] | int | None) -> list[int]:
    """The 1-based joints to draw (all for ``None``), validated."""
    if joints is None:
        return list(range(1, n + 1))
    if isinstance(joints, (int, np.integer)) and not isinstance(joints, bool):
        joints = [int(joints)]
    out = [_joint_index(n, j) + 1 for j in joints]
    if not out:
        raise ValueError("joints: expected at least one joint, got none")
    return out


def _axes_list(axes: Axes | Sequence[Axes] | np.ndarray, count: int, name: str = "axes") -> list[Axes]:
    """``axes`` as a flat list of ``count`` Axes; ValueError if the number differs."""
    if isinstance(axes, Axes):
        flat = [axes]
    else:
        flat = list(np.asarray(axes, dtype=object).ravel())
    if len(flat) != count:
        raise ValueError(f"{name}: expected {count} axes, got {len(flat)}")
    return flat


def divergence_time(result: SimulationResult) -> float | None:
    """When a diverged run diverged (s): the simulator's :attr:`~ladrc.simulation.SimulationResult.diverged_time`
    (the first state found out of bounds; the log ends one logged sample before it), else its last logged
    time; ``None`` for a complete run or one that logged nothing."""
    if result.diverged is None:
        return None
    if result.diverged_time is not None:
        return float(result.diverged_time)
    return float(result.t[-1]) if result.t.size else None


def divergence_note(result: SimulationResult) -> str | None:
    """A short note for a diverged result (``None`` for a complete one).

    Returns
    -------
    str or None
        ``"<controller> diverged at t = <time> s"``, the time of :func:`divergence_time` written by
        :func:`ladrc.simulation.result.time_text`, as in the divergence message itself.
    """
    if result.diverged is None:
        return None
    time = divergence_time(result)
    if time is None:
        return f"{result.controller} diverged before the first sample"
    return f"{result.controller} diverged at t = {time_text(time)} s"


def _mark_diverged(ax: Axes, results: Sequence[SimulationResult]) -> None:
    """Write a red note in the axes for each diverged result."""
    notes = [note for note in (divergence_note(r) for r in results) if note is not None]
    if notes:
        ax.text(0.02, 0.04, "\n".join(notes), transform=ax.transAxes, color=DIVERGED_COLOR,
                fontweight="bold", ha="left", va="bottom",
                bbox={"facecolor": "white", "edgecolor": DIVERGED_COLOR, "alpha": 0.85})


def _new_figure(rows: int, cols: int = 1, *, width: float = 8.0, row_height: float = 2.4,
                sharex: bool = True, height_ratios: Sequence[float] | None = None) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, max(3.0, row_height * rows)), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False, height_ratios=height_ratios)
    return fig, axes


def plot_tracking(result: SimulationResult, joints: Sequence[int] | int | None = None,
                  axes: Axes | Sequence[Axes] | None = None) -> Figure:
    """Joint angle against its reference, one subplot per joint.

    Parameters
    ----------
    result : SimulationResult
        ``t`` shape (N,) s; ``q_ref`` and ``q`` shape (N, n) rad.
    joints : int or sequence of int, optional
        1-based joints to draw (default: all ``n``).
    axes : Axes or sequence of Axes, optional
        One axes per joint to draw into; default: a new figure with a column of subplots.

    Returns
    -------
    Figure
        Each axes holds two lines: ``q_ref`` (dashed) and ``q``.

    Raises
    ------
    ValueError
        A joint outside 1..n, or a number of axes different from the number of joints.
    """
    js = _joint_list(result.n, joints)
    if axes is None:
        fig, grid = _new_figure(len(js), row_height=2.2)
        ax_list = list(grid[:, 0])
    else:
        ax_list = _axes_list(axes, len(js))
        fig = ax_list[0].figure
    for ax, j in zip(ax_list, js):
        ax.plot(result.t, result.q_ref[:, j - 1], label="reference $q_{ref}$", **REFERENCE_STYLE)
        ax.plot(result.t, result.q[:, j - 1], label=f"{result.controller} $q$")
        ax.set_ylabel(f"joint {j} (rad)")
        ax.grid(True, alpha=0.3)
        _mark_diverged(ax, [result])
    ax_list[0].set_title(f"{result.controller}: joint angle vs reference")
    ax_list[0].legend(loc="upper right", fontsize="small")
    ax_list[-1].set_xlabel("time t (s)")
    return fig


def plot_joint_comparison(results: dict[str, SimulationResult], joint: int, ax: Axes | None = None,
                          title: str | None = None, legend: bool = True) -> Figure:
    """One joint under several controllers on shared axes: reference and each ``q``, then ``|e|`` on a log scale.

    The overview of Qiao et al. Figs 3–8 (the paper's own layout, one panel per controller, is
    :func:`plot_tracking_panels`). The reference is drawn last, dashed, so that a controller
    that tracks it closely does not hide it; the error panel is ``|e| = |q_ref − q|`` on a log
    scale, so that errors a hundred times apart are all readable.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Controller name to result, all of the same reference (``q_ref``, ``q`` shape (N, n), rad).
    joint : int
        1-based joint.
    ax : Axes, optional
        Draw only the angle panel into it. Default: a new figure with the angle panel on top
        and ``|e|`` (rad, log scale) of each controller below.
    title : str, optional
        Title of the angle panel (default ``"Joint <j>: tracking"``).
    legend : bool
        Draw a legend right of the panels (outside the data).

    Returns
    -------
    Figure
        Angle panel: ``len(results)`` lines, then the reference; error panel: ``len(results)`` lines.

    Raises
    ------
    ValueError
        No results, or a joint outside 1..n.
    """
    if not results:
        raise ValueError("results: expected at least one result, got none")
    first = next(iter(results.values()))
    j = _joint_index(first.n, joint)
    for r in results.values():
        _joint_index(r.n, joint)
    if ax is None:
        fig, grid = _new_figure(2, width=9.5, row_height=2.6, height_ratios=[2.0, 1.3])
        top, bottom = grid[0, 0], grid[1, 0]
    else:
        fig, top, bottom = ax.figure, ax, None
    longest = max(results.values(), key=lambda r: r.t.size)
    for name, r in results.items():
        line, = top.plot(r.t, r.q[:, j], label=name, linewidth=1.6, alpha=0.9)
        if bottom is not None:
            bottom.plot(r.t, np.abs(r.q_ref[:, j] - r.q[:, j]), label=name, color=line.get_color(), linewidth=1.0)
    top.plot(longest.t, longest.q_ref[:, j], label="reference $q_{ref}$", **{**REFERENCE_STYLE, "zorder": 5})
    top.set_title(title if title is not None else f"Joint {joint}: tracking")
    top.set_ylabel(f"$q_{{{joint}}}$ (rad)")
    top.grid(True, alpha=0.3)
    if legend:
        top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)
    _mark_diverged(top, list(results.values()))
    if bottom is not None:
        bottom.set_yscale("log")
        _floor_log_axis(bottom)
        bottom.set_ylabel(f"$|e_{{{joint}}}|$ (rad, log)")
        bottom.set_xlabel("time t (s)")
        bottom.grid(True, which="major", alpha=0.3)
    else:
        top.set_xlabel("time t (s)")
    return fig


def _floor_log_axis(ax: Axes, decades: float = 6.0) -> None:
    """Keep a log axis to ``decades`` decades below its top (zero crossings of e would pull it to 1e-16)."""
    ys = np.concatenate([np.asarray(line.get_ydata(), float) for line in ax.lines]) if ax.lines else np.array([])
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size:
        top = float(np.max(ys)) * 2.0
        low = max(float(np.percentile(ys, 1.0)) / 2.0, top * 10.0 ** -decades)
        ax.set_ylim(low, top)


def plot_tracking_panels(results: dict[str, SimulationResult], joint: int, title: str | None = None) -> Figure:
    """One joint, one column per controller (the layout of Qiao et al. Figs 3–8), with the overview on top.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Controller name to result (``q_ref``, ``q`` shape (N, n), rad).
    joint : int
        1-based joint.
    title : str, optional
        Figure title (default ``"Joint <j>: tracking"``).

    Returns
    -------
    Figure
        Top, across all columns: :func:`plot_joint_comparison`'s angle panel (every controller).
        Then per controller (column ``c``): its ``q`` against ``q_ref``, and below its error
        ``e = q_ref − q`` (rad) on a scale of its own (a start-up peak that would flatten the
        rest is clipped, and a note gives it).

    Raises
    ------
    ValueError
        No results, or a joint outside 1..n.
    """
    if not results:
        raise ValueError("results: expected at least one result, got none")
    j = _joint_index(next(iter(results.values())).n, joint)
    k = len(results)
    fig = Figure(figsize=(max(8.0, 4.6 * k), 8.6), layout="constrained")
    spec = fig.add_gridspec(3, k, height_ratios=[1.5, 1.3, 1.0])
    overview = fig.add_subplot(spec[0, :])
    plot_joint_comparison(results, joint, ax=overview, title="all controllers (overview)", legend=False)
    colors = [line.get_color() for line in overview.lines[:k]]
    overview.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize="small", borderaxespad=0.0)
    first_angle = None
    for c, ((name, r), color) in enumerate(zip(results.items(), colors)):
        angle = fig.add_subplot(spec[1, c], sharey=first_angle, sharex=overview)
        first_angle = first_angle or angle
        error = fig.add_subplot(spec[2, c], sharex=angle)
        angle.plot(r.t, r.q[:, j], color=color, linewidth=1.5, label=name)
        angle.plot(r.t, r.q_ref[:, j], **{**REFERENCE_STYLE, "zorder": 5})
        e = r.q_ref[:, j] - r.q[:, j]
        error.plot(r.t, e, color=color, linewidth=1.1)
        error.axhline(0.0, color="0.5", linewidth=0.6)
        _clip_peak(error, e, r.t, "rad")
        angle.set_title(f"({chr(ord('a') + c)}) {name}", fontsize="medium")
        angle.grid(True, alpha=0.3)
        error.grid(True, alpha=0.3)
        error.set_xlabel("time t (s)")
        error.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        if c == 0:
            angle.set_ylabel(f"$q_{{{joint}}}$ (rad)")
            error.set_ylabel(f"$e_{{{joint}}}$ (rad)")
        _mark_diverged(angle, [r])
    fig.suptitle(title if title is not None else f"Joint {joint}: tracking")
    return fig


def plot_step_response(result: SimulationResult, joint: int, ax: Axes | None = None,
                       title: str | None = None, legend: bool = True, t_max: float | None = None) -> Figure:
    """Step target against ``q`` for one joint, with the ±2 % band and the settling time.

    The band is ``q_ref(end) ± 2 % · |q_ref(end) - q(0)|`` and the settling time is
    :func:`ladrc.analysis.metrics.settling_time`, as in the metrics. The style of
    Qiao et al. Figs 9–14 and 22–27.

    Parameters
    ----------
    result : SimulationResult
        ``t`` shape (N,) s; ``q_ref``, ``q`` shape (N, n) rad.
    joint : int
        1-based joint.
    ax : Axes, optional
        Axes to draw into (default: a new figure).
    title : str, optional
        Default ``"<controller>, joint <j>: step response"``.
    legend : bool
        Draw a legend right of the axes (outside the data).
    t_max : float, s, optional
        Show only ``0 <= t <= t_max`` (a zoom on the response), the y-axis fitted to it.

    Returns
    -------
    Figure
        The axes holds the target (dashed), ``q``, and a dotted vertical line at the
        settling time when the response settles; the band is a shaded patch.

    Raises
    ------
    ValueError
        A joint outside 1..n.
    """
    j = _joint_index(result.n, joint)
    if ax is None:
        fig = Figure(figsize=(7.5, 4.2), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    t, q, q_ref = result.t, result.q[:, j], result.q_ref[:, j]
    ax.plot(t, q_ref, label="target $q_{ref}$", **REFERENCE_STYLE)
    ax.plot(t, q, label=f"{result.controller} $q$", linewidth=1.4)
    info = []
    falling = bool(t.size) and q_ref[-1] < q[0]  # put the note where the response is not
    if t.size:
        target, step = float(q_ref[-1]), abs(float(q_ref[-1] - q[0]))
        if step > 0.0:
            half = SETTLING_BAND * step
            ax.axhspan(target - half, target + half, color="tab:green", alpha=0.18,
                       label=f"±{100 * SETTLING_BAND:g} % band")
            ts = settling_time(t, q, q_ref)
            if np.isfinite(ts):
                ax.axvline(ts, color="tab:green", linestyle=":", linewidth=1.5,
                           label=f"settling time {ts:.3g} s")
                info.append(f"settling time {ts:.3g} s")
            else:
                info.append("not settled (outside the band in the last 10 % of the run)")
            info.append(f"overshoot {overshoot_pct(q, q_ref):.3g} %")
        else:
            info.append("zero step: no band")
    if info:
        ax.text(0.98, 0.96 if falling else 0.04, "\n".join(info), transform=ax.transAxes, ha="right",
                va="top" if falling else "bottom", fontsize="small",
                bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.85})
    ax.set_title(title if title is not None else f"{result.controller}, joint {joint}: step response")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(f"$q_{{{joint}}}$ (rad)")
    ax.grid(True, alpha=0.3)
    if t_max is not None and t.size:
        ax.set_xlim(float(t[0]), t_max)
    if legend:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)
    _mark_diverged(ax, [result])
    return fig


def step_zoom_time(results: Sequence[SimulationResult], joint: int, factor: float = 1.6) -> float | None:
    """The end of a time axis that shows where the step responses of ``joint`` live.

    ``factor`` times the longest settling time over ``results`` (at least 20 samples), or
    ``None`` when a response does not settle or the zoom would cover most of the run.

    Returns
    -------
    float or None, s
    """
    j = joint - 1
    times, end, h = [], 0.0, np.inf
    for r in results:
        if r.t.size < 2:
            return None
        times.append(settling_time(r.t, r.q[:, j], r.q_ref[:, j]))
        end, h = max(end, float(r.t[-1])), min(h, float(r.t[1] - r.t[0]))
    if not times or not np.all(np.isfinite(times)):
        return None
    t_max = max(factor * max(times), 20 * h)
    return t_max if t_max < 0.6 * end else None


def plot_torque(results: dict[str, SimulationResult], joint: int, ax: Axes | None = None,
                torque_limit: np.ndarray | None = None, title: str | None = None) -> Figure:
    """One joint's torque under each controller: applied ``tau`` (solid) and commanded ``tau_cmd`` (dotted).

    Parameters
    ----------
    results : dict of str to SimulationResult
        ``tau`` and (with limits) ``tau_cmd`` shape (N, n), N·m.
    joint : int
        1-based joint.
    ax : Axes, optional
        Axes to draw into (default: a new figure).
    torque_limit : ndarray, shape (n,), N·m, optional
        Drawn as red dashed lines at ``±torque_limit[j]`` where finite.
    title : str, optional
        Default ``"Joint <j>: torque"``.

    Returns
    -------
    Figure
        One solid line per controller, one dotted line per controller that has ``tau_cmd``,
        and the two limit lines. When a start-up peak would flatten the rest, the y-axis shows
        the bulk of the data (and the limits) and a note gives the peak.
    """
    if not results:
        raise ValueError("results: expected at least one result, got none")
    j = _joint_index(next(iter(results.values())).n, joint)
    if ax is None:
        fig = Figure(figsize=(7.5, 3.6), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    values = []
    for name, r in results.items():
        line, = ax.plot(r.t, r.tau[:, j], label=f"{name} applied", linewidth=1.2)
        values.append(r.tau[:, j])
        if r.tau_cmd is not None:
            ax.plot(r.t, r.tau_cmd[:, j], linestyle=":", color=line.get_color(), linewidth=1.2,
                    label=f"{name} commanded")
            values.append(r.tau_cmd[:, j])
    limit = None if torque_limit is None else float(np.asarray(torque_limit, float)[j])
    if limit is not None and np.isfinite(limit):
        for sign in (1.0, -1.0):
            ax.axhline(sign * limit, color=DIVERGED_COLOR, linestyle="--", linewidth=1.0,
                       label="torque limit ±tau_max" if sign > 0 else None)
    both = np.concatenate(values)
    limits = robust_limits(both)
    if limits is not None:
        lo, hi = limits
        if limit is not None and np.isfinite(limit) and limit < 3 * max(abs(lo), abs(hi)):
            lo, hi = min(lo, -1.08 * limit), max(hi, 1.08 * limit)
        ax.set_ylim(lo, hi)
        at = int(np.nanargmax(np.abs(both)))
        ax.text(0.98, 0.04, f"y-axis clipped: peak {both[at]:.3g} N·m", transform=ax.transAxes, ha="right",
                va="bottom", fontsize="small", bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.85})
    has_limit = limit is not None and np.isfinite(limit)
    ax.set_title(title if title is not None else
                 f"Joint {joint}: torque" + (f" (limit ±{limit:g} N·m)" if has_limit else ""))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(f"$\\tau_{{{joint}}}$ (N·m)")
    ax.grid(True, alpha=0.3)
    _mark_diverged(ax, list(results.values()))
    return fig


def _clip_peak(ax: Axes, values: np.ndarray, t: np.ndarray, unit: str) -> None:
    """Limit ``ax``'s y-axis to the bulk of ``values`` when a short peak would flatten it; note the peak."""
    limits = robust_limits(values)
    if limits is None:
        return
    ax.set_ylim(*limits)
    at = int(np.nanargmax(np.abs(values)))
    ax.text(0.98, 0.04, f"y clipped: peak {values[at]:.3g} {unit} at t = {t[at]:.3g} s", transform=ax.transAxes,
            ha="right", va="bottom", fontsize="x-small", bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.85})


def robust_limits(values: np.ndarray, spread: float = 3.0) -> tuple[float, float] | None:
    """Y-limits that ignore a short initial peak, or ``None`` when the full range is readable.

    The limits are the 0.5–99.5 percentile range with a 15 % margin, used only when the
    full range exceeds ``spread`` times it.
    """
    finite = values[np.isfinite(values)]
    if finite.size < 10:
        return None
    lo, hi = np.percentile(finite, [0.5, 99.5])
    span = max(hi - lo, 1e-12)
    lo, hi = lo - 0.15 * span, hi + 0.15 * span
    if finite.max() - finite.min() <= spread * (hi - lo):
        return None
    return float(lo), float(hi)


def plot_disturbance_estimate(result: SimulationResult, joint: int, ax: Axes | None = None,
                              title: str | None = None, tau_d: np.ndarray | None = None,
                              t_from: float | None = None, legend: bool = True) -> Figure:
    """LESO estimate ``z3_j`` against the true total disturbance ``f_j`` (Qiao et al. Figs 15–20).

    Parameters
    ----------
    result : SimulationResult
        An LADRC result: ``z`` shape (N, 3, n) and ``f`` shape (N, n), rad/s².
    joint : int
        1-based joint.
    ax : Axes, optional
        Axes to draw into (default: a new figure).
    title : str, optional
        Default ``"<controller>, joint <j>: LESO disturbance estimate"``.
    tau_d : ndarray, shape (N,), N·m, optional
        The external disturbance torque on this joint at ``result.t``, drawn on a right-hand axis.
    t_from : float, s, optional
        Show only ``t >= t_from`` (a zoom after the start-up transient), the y-axes fitted to it.
    legend : bool
        Draw a legend below the axes (outside the data).

    Returns
    -------
    Figure
        The axes holds two lines: ``f_j`` (true) and ``z3_j`` (estimate); with ``tau_d`` a twin
        axes holds it. Over the whole run, when a short peak (e.g. the start-up transient) would
        flatten the rest, the y-axis is limited to the bulk of the data and a note gives the peak value.

    Raises
    ------
    ValueError
        ``result.z`` or ``result.f`` is ``None`` (not an LADRC result), or a joint outside 1..n.
    """
    if result.z is None or result.f is None:
        raise ValueError(f"result: {result.controller!r} ({result.kind}) has no LESO state z or "
                         "disturbance f; only LADRC results do")
    j = _joint_index(result.n, joint)
    if ax is None:
        fig = Figure(figsize=(7.5, 4.2), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    t, f, z3 = result.t, result.f[:, j], result.z[:, 2, j]
    ax.plot(t, f, label=f"true total disturbance $f_{{{joint}}}$", color="black", linewidth=1.6)
    ax.plot(t, z3, label=f"LESO estimate $z_{{3,{joint}}}$", color="tab:orange", linestyle="--", linewidth=1.3)
    window = np.ones(t.size, bool) if t_from is None else t >= t_from
    both = np.concatenate([f[window], z3[window]])
    limits = robust_limits(both) if t_from is None else _fit(both)
    twin = None
    if tau_d is not None:
        twin = ax.twinx()
        twin.plot(t, tau_d, color="tab:purple", linewidth=1.0, alpha=0.8,
                  label=f"disturbance torque $\\tau_{{d,{joint}}}$ (right axis)")
        ax.set_zorder(twin.get_zorder() + 1)  # f and z3 in front of the disturbance torque
        ax.patch.set_visible(False)
        twin.set_ylabel("$\\tau_d$ (N·m)", color="tab:purple")
        twin.tick_params(axis="y", colors="tab:purple")
        fit = _fit(np.asarray(tau_d, float)[window], margin=0.35)  # drawn smaller: f stays visible beside it
        if fit is not None:
            twin.set_ylim(*fit)
    if t_from is not None and t.size:
        ax.set_xlim(t_from, float(t[-1]))
        if limits is not None:
            ax.set_ylim(*limits)
    elif limits is not None:
        ax.set_ylim(*limits)
        at = int(np.nanargmax(np.abs(both)))
        peak, k = both[at], at % t.size
        ax.text(0.98, 0.04, f"y-axis clipped: peak {peak:.3g} rad/s² at t = {t[k]:.3g} s", transform=ax.transAxes,
                ha="right", va="bottom", fontsize="small",
                bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.85})
    ax.set_title(title if title is not None else f"{result.controller}, joint {joint}: LESO disturbance estimate")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("disturbance (rad/s²)")
    ax.grid(True, alpha=0.3)
    if legend:
        handles = ax.get_legend_handles_labels()[0] + ([] if twin is None else twin.get_legend_handles_labels()[0])
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=3, fontsize="small",
                  frameon=False)
    _mark_diverged(ax, [result])
    return fig


def _fit(values: np.ndarray, margin: float = 0.12) -> tuple[float, float] | None:
    """Limits that fit ``values`` with a margin (``None`` without finite values)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    lo, hi = float(v.min()), float(v.max())
    span = max(hi - lo, 1e-9 * max(1.0, abs(hi)))
    return lo - margin * span, hi + margin * span


def plot_overview(results: dict[str, SimulationResult], joints: Sequence[int] | int | None = None,
                  axes: Axes | Sequence[Axes] | None = None, title: str | None = None) -> Figure:
    """Every joint at a glance: reference and each controller's ``q``, one subplot per joint.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Controller name to result (``q_ref``, ``q`` shape (N, n), rad).
    joints : int or sequence of int, optional
        1-based joints (default: all).
    axes : Axes or sequence of Axes, optional
        One axes per joint; default: a new figure, two columns of subplots.
    title : str, optional
        Figure title.

    Returns
    -------
    Figure
        Each joint's axes holds ``1 + len(results)`` lines (the reference last, on top); a diverged
        run ends in a × and its legend entry says when it diverged (:func:`divergence_note`), so no
        note covers the data. For
        step references the shared time axis ends where the slowest joint's response has
        settled (:func:`step_zoom_time` of each joint, the longest), and the title says so.
    """
    if not results:
        raise ValueError("results: expected at least one result, got none")
    first = next(iter(results.values()))
    js = _joint_list(first.n, joints)
    if axes is None:
        cols = 1 if len(js) == 1 else 2
        rows = -(-len(js) // cols)
        fig, grid = _new_figure(rows, cols, width=11.0, row_height=2.5)
        ax_list = list(grid.ravel())
        for extra in ax_list[len(js):]:
            extra.set_visible(False)
        ax_list = ax_list[:len(js)]
    else:
        ax_list = _axes_list(axes, len(js))
        fig = ax_list[0].figure
    longest = max(results.values(), key=lambda r: r.t.size)
    for ax, j in zip(ax_list, js):
        for name, r in results.items():
            note = divergence_note(r)  # in the legend, not in a box over the data
            line, = ax.plot(r.t, r.q[:, j - 1], label=name if note is None else f"{note} (×)", linewidth=1.4,
                            alpha=0.9)
            if note is not None and r.t.size:
                ax.plot([r.t[-1]], [r.q[-1, j - 1]], marker="x", color=line.get_color(), markersize=8,
                        markeredgewidth=2.0, linestyle="none", zorder=6)
        ax.plot(longest.t, longest.q_ref[:, j - 1], label="reference", **{**REFERENCE_STYLE, "zorder": 5})
        ax.set_title(f"joint {j}", fontsize="medium")
        ax.set_ylabel(f"$q_{{{j}}}$ (rad)")
        ax.grid(True, alpha=0.3)
    for ax in ax_list[-2:] if len(ax_list) > 1 else ax_list:
        ax.set_xlabel("time t (s)")
    if axes is None:  # our constrained-layout figure: one legend below all panels
        handles, labels = ax_list[0].get_legend_handles_labels()
        wide = sum(len(label) for label in labels) > 100  # long divergence notes: two rows
        fig.legend(handles, labels, loc="outside lower center", ncols=-(-len(labels) // 2) if wide else len(labels),
                   fontsize="small")
    else:
        ax_list[0].legend(loc="upper right", fontsize="small")
    if all(r.reference_kind == "step" for r in results.values()):
        zooms = [step_zoom_time(list(results.values()), j) for j in js]
        if zooms and all(z is not None for z in zooms):
            end = max(float(r.t[-1]) for r in results.values())
            for ax in ax_list:
                ax.set_xlim(0.0, max(zooms))
            title = (title + ", " if title else "") + f"first {max(zooms):.3g} s of {end:g} s"
    if title is not None:
        fig.suptitle(title)
    return fig
