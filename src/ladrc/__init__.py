"""ladrc: trajectory-tracking control of robot manipulators with LADRC.

Quick start::

    from ladrc import load_scenario, build, run_setup, compute_metrics
    setup = build(load_scenario("paper-tracking"))
    results = run_setup(setup)
    print(compute_metrics(results["LADRC"]).rms_error)
"""

from importlib.metadata import PackageNotFoundError, version

from .analysis import Metrics, compute_metrics
from .controllers import LADRC, PID, model_b0
from .errors import DivergenceError, InputError, LadrcError, RobotModelError, ScenarioError
from .robot import Robot, load_builtin, load_urdf
from .scenario import Setup, build, load_scenario, run_setup
from .engines import simulate
from .simulation import SimulationResult

try:
    __version__ = version("ladrc")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"

__all__ = ["LADRC", "PID", "model_b0", "Robot", "load_builtin", "load_urdf", "simulate", "SimulationResult",
           "load_scenario", "build", "run_setup", "Setup", "compute_metrics", "Metrics", "LadrcError",
           "InputError", "ScenarioError", "RobotModelError", "DivergenceError", "__version__"]
