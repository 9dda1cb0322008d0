"""Scenario files: schema, loading, building the simulation objects, running them."""

from .build import Setup, build
from .load import LoadedScenario, builtin_names, builtin_text, load_scenario, load_scenario_text, parse_scenario
from .run import run_setup
from .schema import Scenario

__all__ = ["Scenario", "LoadedScenario", "Setup", "load_scenario", "load_scenario_text", "parse_scenario",
           "builtin_names", "builtin_text", "build", "run_setup"]
