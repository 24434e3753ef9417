"""wmr-jax: a differentiable simulator of a nonholonomic wheeled mobile robot with the
SMC and SMC-TD controllers of Roy et al., for gradient-based gain tuning.

Pipeline: RobotParams, Path/Reference, Scenario and Gains are pytrees; dynamics,
controllers and the closed loop are pure functions; ``simulate`` is the entry point.
"""

from . import (
    actuator,
    controllers,
    distributions,
    disturbances,
    dynamics,
    io,
    loop,
    metrics,
    paths,
    payload,
    plant,
    problem,
    rollout,
    scenario,
    sim,
    status,
    summary,
    xla,
)
from .actuator import Actuator
from .controllers import Controller, Gains, gains
from .distributions import Distribution
from .loop import SimResult, Spec, closed_loop
from .params import RobotParams
from .paths import Path, Reference, circle, figure8, lawnmower, planar
from .problem import Batch, Problem, evaluate, replicate, simulate_batch, spread
from .problem import build as make_problem
from .scenario import Scenario
from .sim import OpenLoopResult, simulate, simulate_open_loop
from .status import ERROR_BOUND, NONFINITE, OK, STATUS_NAMES, Status
from .summary import summarize

__version__ = "0.1.0"

__all__ = [
    "Actuator",
    "RobotParams",
    "Gains",
    "gains",
    "Controller",
    "Path",
    "Reference",
    "Scenario",
    "Spec",
    "SimResult",
    "OpenLoopResult",
    "simulate",
    "simulate_open_loop",
    "closed_loop",
    "Problem",
    "Batch",
    "make_problem",
    "simulate_batch",
    "evaluate",
    "spread",
    "replicate",
    "Distribution",
    "summarize",
    "circle",
    "lawnmower",
    "figure8",
    "planar",
    "actuator",
    "controllers",
    "disturbances",
    "distributions",
    "dynamics",
    "io",
    "loop",
    "metrics",
    "paths",
    "payload",
    "plant",
    "problem",
    "rollout",
    "scenario",
    "sim",
    "status",
    "summary",
    "xla",
    "Status",
    "OK",
    "NONFINITE",
    "ERROR_BOUND",
    "STATUS_NAMES",
]
