"""Studies built from many runs of one scenario (robustness to plant changes)."""

from .robustness import RobustnessPoint, RobustnessStudy, robustness_variants, run_robustness

__all__ = ["RobustnessPoint", "RobustnessStudy", "robustness_variants", "run_robustness"]
