"""Sampled-data closed-loop simulation of an arm under a joint controller."""

from .plant import DEFAULT_FRICTION_SMOOTHING, Drives, Plant, auto_substeps
from .result import SimulationResult
from .sensors import Sensor, SensorSpec
from .simulate import DEFAULT_MAX_SPEED, as_plant, rk4_interval, simulate_reference
from .timing import Sampling, Timing

# (the entry point that picks an engine, ``simulate``, is :func:`ladrc.engines.simulate`: it sits above this
# package and ladrc.compiled)
__all__ = ["simulate_reference", "rk4_interval", "as_plant", "SimulationResult",
           "DEFAULT_MAX_SPEED", "Plant", "Drives", "auto_substeps", "Sensor", "SensorSpec",
           "DEFAULT_FRICTION_SMOOTHING", "Timing", "Sampling"]
