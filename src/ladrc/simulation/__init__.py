"""Sampled-data closed-loop simulation of an arm under a joint controller."""

from .result import SimulationResult
from .simulate import DEFAULT_MAX_SPEED, rk4_interval, simulate

__all__ = ["simulate", "rk4_interval", "SimulationResult", "DEFAULT_MAX_SPEED"]
