"""Figures and reports of simulation results (no file is written here except by ``save_figures``)."""

from .paper import (PAPER_SCENARIOS, PAPER_TABLE2, PaperRun, paper_figure_names, paper_figures,
                    paper_report_markdown, save_figures)
from .plots import (plot_disturbance_estimate, plot_joint_comparison, plot_overview, plot_step_response,
                    plot_torque, plot_tracking, plot_tracking_panels)

__all__ = ["plot_tracking", "plot_joint_comparison", "plot_tracking_panels", "plot_torque", "plot_step_response",
           "plot_disturbance_estimate", "plot_overview", "PaperRun", "PAPER_SCENARIOS", "PAPER_TABLE2",
           "paper_figures", "paper_figure_names", "paper_report_markdown", "save_figures"]
