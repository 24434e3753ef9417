"""The scenarios of a tuning run: one seeded distribution (a preset scaled to the robot,
or the user's) and the sizes of the training, held-out and test batches drawn from it as
consecutive index ranges (``wmr_jax.model.distributions.sample``)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from wmr_jax.model import distributions as _dists
from wmr_jax.model import robot as _robot
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import Batch


def _count(owner, name, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{owner}.{name} must be an integer >= {lo}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Scenarios:
    """The scenario distribution and the sizes of the three batches drawn from it."""

    # a Distribution, a preset name (scaled to the robot), or None: the robot's default
    # (wmr_jax.model.robot.distribution: 'paper' scaled to it, then its [uncertainty])
    distribution: _dists.Distribution | str | None = None
    n_train: int = 16
    n_heldout: int = 32
    n_test: int | None = None  # None: n_heldout
    seed: int = 0
    # the true robot before each scenario's changes (None: Drishti); a Robot (robot file)
    # brings its limits and [uncertainty]
    robot: RobotParams | _robot.Robot | None = None
    actuator: bool = True  # presets add the drive's delay and lag ranges
    # (wmr_jax.model.distributions.ACTUATOR_RANGES)
    overrides: tuple = ()  # ((quantity, value), ...) set on the resolved distribution

    def __post_init__(self):
        d = self.distribution
        if isinstance(d, str):
            _dists.preset(d)  # names the preset when unknown
        elif d is not None and not isinstance(d, _dists.Distribution):
            raise ValueError(
                "Scenarios.distribution must be a Distribution, a preset name or None, "
                f"got {type(d).__name__}"
            )
        for n in ("n_train", "n_heldout"):
            _count("Scenarios", n, getattr(self, n))
        if self.n_test is not None:
            _count("Scenarios", "n_test", self.n_test)
        _dists.with_overrides(_dists.Distribution(), self.overrides)  # names a bad one
        _count("Scenarios", "seed", self.seed, lo=0)
        if self.robot is not None and not isinstance(self.robot, (RobotParams, _robot.Robot)):
            raise ValueError(
                f"Scenarios.robot must be a RobotParams or a Robot, got {type(self.robot).__name__}"
            )

    @property
    def robot_params(self) -> RobotParams | None:
        """The true robot's RobotParams (None: Drishti)."""
        r = _robot.as_robot(self.robot)
        return None if r is None else r.params.validate()

    @property
    def test_size(self) -> int:
        """The size of the test batch (``n_test``; None: ``n_heldout``)."""
        return self.n_heldout if self.n_test is None else self.n_test

    def resolve(self, t_final: float) -> _dists.Distribution:
        """The distribution itself with the robot's torque limit; a preset name (or None)
        is scaled to the robot and placed on the problem's horizon
        (``wmr_jax.model.robot.distribution``)."""
        d = self.distribution
        if isinstance(d, _dists.Distribution):
            d = _robot.with_limits(d, _robot.as_robot(self.robot))
        else:
            d = _robot.distribution(self.robot, d, t_final, actuator=self.actuator)
        return _dists.with_overrides(d, self.overrides)

    def batches(self, t_final: float) -> tuple[Batch, Batch, Batch]:
        """(train, held-out, test) from consecutive index ranges of one seeded sequence."""
        dist, key = self.resolve(t_final), jax.random.PRNGKey(self.seed)
        sizes = (self.n_train, self.n_heldout, self.test_size)
        _dists.check_index_range(0, sum(sizes))
        starts = np.cumsum((0,) + sizes)
        robot = self.robot_params
        everything = _dists.sample(dist, key, _dists.index_array(np.arange(starts[-1])), robot)[0]
        return tuple(
            everything.take(np.arange(a, a + n)) for a, n in zip(starts, sizes, strict=False)
        )


def robot_record(robot) -> dict | None:
    """The true robot as the run's configuration records it (None: Drishti)."""
    r = _robot.as_robot(robot)
    return None if r is None else r.to_dict()
