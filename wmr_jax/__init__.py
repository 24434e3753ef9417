"""wmr-jax: a differentiable simulator of a nonholonomic wheeled mobile robot with the
SMC and SMC-TD controllers of Roy et al., for gradient-based gain tuning.

A robot file is read by ``load_robot`` (a ``Robot``: the rigid body ``RobotParams``, its
``Limits``, ``[uncertainty]`` and supports). Pipeline: ``RobotParams``,
``Path``/``Reference``, ``Scenario`` and ``Gains`` are pytrees;
``Problem`` fixes what is simulated; ``closed_loop(problem, plant, gains, scenario)`` is
the one closed loop, ``simulate_batch`` its vmap, ``evaluate`` and ``simulate`` the host
entry points. docs/architecture.md has the layers.
"""

from wmr_jax.controllers import Controller, Gains, gains
from wmr_jax.model.actuator import Actuator
from wmr_jax.model.distributions import Distribution
from wmr_jax.model.params import RobotParams
from wmr_jax.model.robot import Limits, Robot
from wmr_jax.model.robot import load as load_robot
from wmr_jax.model.scenario import Batch, Scenario
from wmr_jax.paths import Path, Reference, circle, figure8, lawnmower, planar
from wmr_jax.simulation.loop import SimResult, closed_loop
from wmr_jax.simulation.open_loop import OpenLoopResult, simulate_open_loop
from wmr_jax.simulation.problem import Problem
from wmr_jax.simulation.run import evaluate, replicate, simulate, simulate_batch, spread
from wmr_jax.simulation.spec import Spec
from wmr_jax.simulation.status import ERROR_BOUND, NONFINITE, OK, STATUS_NAMES, Status
from wmr_jax.simulation.summary import summarize

__version__ = "0.1.0"

__all__ = [
    "Actuator",
    "RobotParams",
    "Robot",
    "Limits",
    "load_robot",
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
