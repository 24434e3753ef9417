"""wmr-jax: a differentiable simulator of a nonholonomic wheeled mobile robot with the
SMC and SMC-TD controllers of Roy et al., for gradient-based gain tuning.

Pipeline: RobotParams, Path/Reference, Scenario and Gains are pytrees; dynamics,
controllers and the closed loop are pure functions; ``simulate`` is the entry point.
"""
from . import (actuator, controllers, disturbances, dynamics, io, loop, metrics, paths, payload,
               plant,
               rollout, scenario, sim, status, xla)
from .actuator import Actuator
from .controllers import Controller, Gains, gains
from .loop import SimResult, Spec, closed_loop
from .params import RobotParams
from .paths import Path, Reference, circle, figure8, lawnmower, planar
from .scenario import Scenario
from .sim import OpenLoopResult, simulate, simulate_open_loop
from .status import ERROR_BOUND, NONFINITE, OK, STATUS_NAMES, Status

__version__ = "0.1.0"

__all__ = [
    "Actuator", "actuator", "RobotParams", "Gains", "gains", "Controller", "Path", "Reference",
    "Scenario", "Spec",
    "SimResult", "OpenLoopResult", "simulate", "simulate_open_loop", "closed_loop", "rollout",
    "circle", "lawnmower", "figure8", "planar", "controllers", "disturbances", "dynamics", "io",
    "loop", "metrics", "paths", "payload", "plant", "scenario", "sim", "status", "Status", "OK",
    "NONFINITE", "ERROR_BOUND", "STATUS_NAMES",
]
