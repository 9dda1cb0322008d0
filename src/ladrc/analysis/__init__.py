"""Metrics of simulation results."""

from .metrics import METRIC_NAMES, Metrics, compute_metrics, overshoot_pct, rms_error, settling_time

__all__ = ["Metrics", "METRIC_NAMES", "compute_metrics", "rms_error", "settling_time", "overshoot_pct"]
