"""Studies built from many runs of one scenario: robustness to plant changes, sweeps, tuning.

Dask is imported only when a sweep runs.
"""

from .robustness import RobustnessPoint, RobustnessStudy, robustness_variants, run_robustness
from .runner import SweepRun, run_sweep
from .store import ResultStore, SweepResults, load_results
from .summary import ControllerSamples, SummaryRow, controller_samples, influence, summarize
from .sweep import (Parameter, SampleOutcome, Study, StudyError, build_sample, load_study, run_samples,
                    sample_table, variant)
from .tune import TuneResult, tune

__all__ = ["RobustnessPoint", "RobustnessStudy", "robustness_variants", "run_robustness", "SweepRun", "run_sweep",
           "ResultStore", "SweepResults", "load_results", "ControllerSamples", "SummaryRow", "controller_samples",
           "influence", "summarize", "Parameter", "SampleOutcome", "Study", "StudyError", "build_sample",
           "load_study", "run_samples", "sample_table", "variant", "TuneResult", "tune"]
