"""What a sweep's results say: pass/fail against the tolerance, percentiles, influence.

Definitions (also in ``docs/sweeps.md``):

* A **joint passes** when its run completed (status ``ok``) and every metric named
  in ``[sweep] tolerance`` is finite and ``<=`` its bound for that joint; a
  **sample passes** (for a controller) when every joint does.
* The **margin** of a sample is ``max over joints and bounded metrics of
  metric / bound`` (``+inf`` for a diverged or failed run, or an undefined
  metric): the sample passes exactly when ``margin <= 1``.
* The **influence** of a varied quantity is the correlation ratio ``η`` (0 … 1) of
  the failure indicator (1 = the sample fails) over the quantity's bins: ten bins
  of equal counts (a grid's values, or any quantity with at most ten distinct
  values, are their own bins); ``η² = Σ_b n_b (f_b − f)² / Σ_s (f_s − f)²``, the
  share of the failures' variance explained by the bin. It is the normalized
  spread of the pass-share curve along the quantity, catches non-monotonic
  effects (a ``b0`` too small diverges, too large lags), and is 0 for a quantity
  without effect (up to sampling noise, about ``sqrt(9 / S)`` for ``S`` samples).
  When every sample passes or every one fails, the margin's ranks take the place
  of the failure indicator. The pass/fail map is drawn over the two most
  influential quantities.
* Percentiles are over the samples whose run completed (diverged ones are
  counted apart, in ``diverged_share``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..analysis import METRIC_NAMES
from .store import SweepResults

#: The metrics of the summary table (median and 95th percentile).
TABLE_METRICS = ("rms_error", "settling_time", "overshoot_pct")


@dataclass(frozen=True)
class ControllerSamples:
    """One controller's samples of a sweep, one entry per sample (``S`` samples, ``n`` joints).

    Attributes
    ----------
    controller : str
    sample : ndarray, shape (S,), int
    values : ndarray, shape (S, P)
    status : ndarray, shape (S,), str: ``"ok"``, ``"diverged"`` or ``"error"``
    metrics : ndarray, shape (S, n, len(METRIC_NAMES)), ``nan`` where undefined
    joint_pass : ndarray, shape (S, n), bool
    margin : ndarray, shape (S,)
        See the module docstring; ``<= 1`` passes.
    """

    controller: str
    sample: np.ndarray
    values: np.ndarray
    status: np.ndarray
    metrics: np.ndarray
    joint_pass: np.ndarray
    margin: np.ndarray

    @property
    def passed(self) -> np.ndarray:
        """Samples where every joint passes, shape (S,), bool."""
        return self.margin <= 1.0

    @property
    def diverged(self) -> np.ndarray:
        """shape (S,), bool."""
        return self.status == "diverged"

    @property
    def failed(self) -> np.ndarray:
        """Samples whose build or run raised, shape (S,), bool."""
        return self.status == "error"

    def metric(self, name: str) -> np.ndarray:
        """One metric, shape (S, n)."""
        return self.metrics[:, :, METRIC_NAMES.index(name)]


def _ratios(metrics: np.ndarray, tolerance: dict[str, list[float]]) -> np.ndarray:
    """metric / bound per sample, joint and bounded metric, shape (S, n, K); inf where undefined."""
    S, n, _ = metrics.shape
    out = np.zeros((S, n, max(1, len(tolerance))))
    for k, (name, bounds) in enumerate(tolerance.items()):
        m = metrics[:, :, METRIC_NAMES.index(name)]
        b = np.asarray(bounds, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(np.isinf(b), 0.0, np.where(b > 0, m / np.where(b > 0, b, 1.0), np.where(m <= 0, 0.0, np.inf)))
        out[:, :, k] = np.where(np.isnan(r), np.inf, r)
    return out


def controller_samples(results: SweepResults, controller: str,
                       tolerance: dict[str, list[float]] | None = None) -> ControllerSamples:
    """Gather one controller's rows into per-sample arrays and judge them (tolerance default: the study's)."""
    tol = results.info["tolerance"] if tolerance is None else tolerance
    n = int(results.info["n"])
    rows = np.flatnonzero(results.controller == controller)
    samples, first = np.unique(results.sample[rows], return_index=True)
    pos = np.searchsorted(samples, results.sample[rows])
    metrics = np.full((samples.size, n, len(METRIC_NAMES)), np.nan)
    metrics[pos, results.joint[rows] - 1, :] = results.metrics[rows]
    status = results.status[rows][first].astype(str)
    values = results.values[rows][first]
    ratios = _ratios(metrics, tol)
    ok = (status == "ok")[:, None]
    joint_pass = ok & np.all(ratios <= 1.0, axis=2)
    margin = np.where(status == "ok", ratios.max(axis=(1, 2)), np.inf)
    return ControllerSamples(controller, samples, values, status, metrics, joint_pass, margin)


def _rank(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties sharing their average rank (``inf`` ranks last)."""
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    return ((ends - counts + 1 + ends) / 2.0)[inverse.reshape(-1)]


#: Bins of a continuous quantity for the influence and the pass-share figure.
INFLUENCE_BINS = 10


def quantity_bins(values: np.ndarray, bins: int = INFLUENCE_BINS) -> np.ndarray:
    """Bin index of each sample, shape (S,): ``bins`` bins of equal counts, or one bin per
    distinct value when there are at most ``bins`` of them (a grid). Equal values share a bin."""
    levels, inverse = np.unique(values, return_inverse=True)
    inverse = inverse.reshape(-1)
    if levels.size <= bins:
        return inverse
    # equal-count bins on the ranks of the distinct values, weighted by their counts
    counts = np.bincount(inverse, minlength=levels.size)
    first_rank = np.cumsum(counts) - counts          # samples below each distinct value
    return np.minimum((first_rank * bins) // values.size, bins - 1)[inverse]


def _eta(y: np.ndarray, groups: np.ndarray) -> float:
    """Correlation ratio of ``y`` over ``groups`` (0 when ``y`` is constant)."""
    total = float(np.sum((y - y.mean()) ** 2))
    if total <= 0:
        return 0.0
    sums = np.bincount(groups, weights=y)
    counts = np.bincount(groups)
    keep = counts > 0
    between = float(np.sum(counts[keep] * (sums[keep] / counts[keep] - y.mean()) ** 2))
    return float(np.sqrt(min(1.0, between / total)))


def influence(cs: ControllerSamples) -> np.ndarray:
    """The influence ``η`` of each varied quantity on failing (module docstring), shape (P,)."""
    P = cs.values.shape[1]
    out = np.zeros(P)
    if cs.sample.size < 3:
        return out
    y = (~cs.passed).astype(float)
    if np.ptp(y) == 0:
        y = _rank(cs.margin)
    for k in range(P):
        out[k] = _eta(y, quantity_bins(cs.values[:, k]))
    return out


def most_influential(cs: ControllerSamples, count: int = 2) -> list[int]:
    """Indices of the ``count`` most influential quantities (ties: study order)."""
    inf = influence(cs)
    order = sorted(range(inf.size), key=lambda k: (-inf[k], k))
    return order[:count]


@dataclass(frozen=True)
class SummaryRow:
    """One line of the summary table: a controller and a joint (``joint = None``: the whole arm).

    Attributes
    ----------
    controller : str
    joint : int or None, 1-based
    samples : int
    percentiles : dict of str to (float, float)
        Median and 95th percentile of each :data:`TABLE_METRICS` over the completed
        runs (``nan`` where undefined); for ``joint = None`` the metrics are
        summed (rms_error) or maximized (the others) over the joints.
    pass_share, diverged_share, error_share : float, in [0, 1]
    """

    controller: str
    joint: int | None
    samples: int
    percentiles: dict[str, tuple[float, float]]
    pass_share: float
    diverged_share: float
    error_share: float


def _pcts(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (np.nan, np.nan)
    return (float(np.percentile(x, 50)), float(np.percentile(x, 95)))


def summarize(results: SweepResults, tolerance: dict[str, list[float]] | None = None) -> list[SummaryRow]:
    """The summary table: per controller, each joint and then the whole arm."""
    rows: list[SummaryRow] = []
    for c in results.controllers:
        cs = controller_samples(results, c, tolerance)
        S = cs.sample.size
        if S == 0:
            continue
        ok = cs.status == "ok"
        div, err = float(np.mean(cs.diverged)), float(np.mean(cs.failed))
        for j in range(cs.metrics.shape[1]):
            pc = {m: _pcts(cs.metric(m)[ok, j]) for m in TABLE_METRICS}
            rows.append(SummaryRow(c, j + 1, S, pc, float(np.mean(cs.joint_pass[:, j])), div, err))
        with np.errstate(all="ignore"):
            whole = {"rms_error": np.sum(cs.metric("rms_error")[ok], axis=1),
                     "settling_time": np.max(cs.metric("settling_time")[ok], axis=1),
                     "overshoot_pct": np.max(cs.metric("overshoot_pct")[ok], axis=1)}
        rows.append(SummaryRow(c, None, S, {m: _pcts(whole[m]) for m in TABLE_METRICS},
                               float(np.mean(cs.passed)), div, err))
    return rows
