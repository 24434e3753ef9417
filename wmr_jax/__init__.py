"""wmr-jax: a differentiable simulator of a nonholonomic wheeled mobile robot with the
SMC and SMC-TD controllers of Roy et al., for gradient-based gain tuning.

Pipeline: ``RobotParams``, ``Path``/``Reference``, ``Scenario`` and ``Gains`` are pytrees;
``Problem`` fixes what is simulated; ``closed_loop(problem, plant, gains, scenario)`` is
the one closed loop, ``simulate_batch`` its vmap, ``evaluate`` and ``simulate`` the host
entry points. docs/architecture.md has the layers.
"""

from .actuator import Actuator
from .controllers import Controller, Gains, gains
from .distributions import Distribution
from .loop import SimResult, closed_loop
from .open_loop import OpenLoopResult, simulate_open_loop
from .params import RobotParams
from .paths import Path, Reference, circle, figure8, lawnmower, planar
from .problem import Problem
from .scenario import Batch, Scenario
from .sim import evaluate, replicate, simulate, simulate_batch, spread
from .spec import Spec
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
    "Status",
    "OK",
    "NONFINITE",
    "ERROR_BOUND",
    "STATUS_NAMES",
]
