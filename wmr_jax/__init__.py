"""wmr-jax: a differentiable simulator of a nonholonomic wheeled mobile robot with the
SMC and SMC-TD controllers of Roy et al., for gradient-based gain tuning.

Pipeline: RobotParams, Path/Reference, Scenario and Gains are pytrees; dynamics,
controllers and the closed loop are pure functions; ``simulate`` is the entry point.
"""
from . import (controllers, disturbances, distributions, dynamics, io, metrics, paths, payload,
               problem, rollout, scenario, summary)
from .controllers import Controller, Gains, gains
from .params import RobotParams
from .paths import Path, Reference, circle, figure8, lawnmower, planar
from .rollout import (OK, NONFINITE, ERROR_BOUND, STATUS_NAMES, OpenLoopResult, SimResult,
                      Spec, closed_loop, simulate, simulate_open_loop)
from .scenario import Scenario
from .problem import Batch, Problem, evaluate, simulate_batch
from .problem import build as make_problem
from .distributions import Distribution
from .summary import summarize

__version__ = "0.1.0"

__all__ = [
    "RobotParams", "Gains", "gains", "Controller", "Path", "Reference", "Scenario", "Spec",
    "SimResult", "OpenLoopResult", "simulate", "simulate_open_loop", "closed_loop", "rollout", "circle",
    "lawnmower", "figure8", "planar", "controllers", "disturbances", "dynamics", "io", "metrics",
    "paths", "payload", "scenario", "distributions", "problem", "summary", "Problem", "Batch",
    "make_problem", "simulate_batch", "evaluate", "Distribution", "summarize", "OK", "NONFINITE", "ERROR_BOUND", "STATUS_NAMES",
]
