"""References (``q_ref`` with derivatives) and external disturbance torques."""

from .disturbance import ConstantDisturbance, CsvDisturbance, SineDisturbance, StepDisturbance
from .reference import CsvReference, SineReference, StepReference

__all__ = ["StepReference", "SineReference", "CsvReference", "ConstantDisturbance", "StepDisturbance",
           "SineDisturbance", "CsvDisturbance"]
