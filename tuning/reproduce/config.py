"""The reproduction's constants (the paper's numbers, what is compared) and its ``Config``."""

from __future__ import annotations

import dataclasses
import math

from wmr_jax.simulation.metrics import KEYS, PCT_KEYS

__all__ = [  # what tuning.reproduce re-exports
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_RATIOS",
    "PATHS",
    "STUDIES",
    "CONTROLLERS",
    "SMC_VARIANTS",
    "TUNED",
    "CHECK_KEYS",
    "METRIC_KEYS",
    "ABLATIONS",
    "LOST_MM",
    "Config",
]

# ------------------------------------------------------------------------- the paper's numbers
# Table I (circle, experiment): % of the 3 m diameter. Table II (lawn mower, experiment):
# % as printed (the paper's 'maximum path length', about 2.45 m by its own ratios).
PAPER_TABLE1 = {
    "smc": {
        "avg_x_err_mm": 49.4,
        "avg_x_err_pct": 1.65,
        "max_x_err_mm": 156.0,
        "max_x_err_pct": 5.2,
        "avg_y_err_mm": 59.3,
        "avg_y_err_pct": 1.98,
        "max_y_err_mm": 179.0,
        "max_y_err_pct": 5.97,
    },
    "smctd": {
        "avg_x_err_mm": 14.8,
        "avg_x_err_pct": 0.49,
        "max_x_err_mm": 41.0,
        "max_x_err_pct": 1.37,
        "avg_y_err_mm": 14.6,
        "avg_y_err_pct": 0.49,
        "max_y_err_mm": 41.0,
        "max_y_err_pct": 1.37,
    },
}
PAPER_TABLE2 = {
    "smc": {
        "avg_path_err_mm": 42.62,
        "avg_path_err_pct": 1.74,
        "max_path_err_mm": 116.89,
        "max_path_err_pct": 4.76,
    },
    "smctd": {
        "avg_path_err_mm": 12.52,
        "avg_path_err_pct": 0.51,
        "max_path_err_mm": 55.66,
        "max_path_err_pct": 2.27,
    },
}
# SMC / SMC-TD average-error ratios of the paper's experiment (3.3-4.1x)
PAPER_RATIOS = {
    "circle_avg_x_err_mm": 49.4 / 14.8,
    "circle_avg_y_err_mm": 59.3 / 14.6,
    "lawnmower_avg_path_err_mm": 42.62 / 12.52,
}

# ------------------------------------------------------------------------- what is compared
PATHS = ("circle", "lawnmower")
STUDIES = ("simulation", "experiment")
# rows of the comparison: key -> label
CONTROLLERS = {"smc": "SMC (G = psi)", "smc_bound": "SMC (G from (23))", "smctd": "SMC-TD"}
SMC_VARIANTS = ("smc", "smc_bound")
# the rows of the fair comparison (``Config.tuned``): key -> label
TUNED = {"smc_tuned": "SMC, tuned", "smctd_tuned": "SMC-TD, tuned"}
# what the check compares, per path (Table I: x and y; Table II: path error)
CHECK_KEYS = {
    "circle": ("avg_x_err_mm", "max_x_err_mm", "avg_y_err_mm", "max_y_err_mm"),
    "lawnmower": ("avg_path_err_mm", "max_path_err_mm"),
}
METRIC_KEYS = KEYS + PCT_KEYS  # the metrics of a run, with the Table I/II percentages
# the experiment scenario (seed 0) with one unmodelled effect removed, or only one kept
ABLATIONS = (
    "full",
    "no_friction",
    "no_slip",
    "no_payload",
    "ideal_sensing",
    "no_torque_limit",
    "friction_only",
    "slip_only",
    "payload_only",
)
LOST_MM = 1000.0  # a run whose path error exceeds 1 m has lost the path


@dataclasses.dataclass(frozen=True)
class Config:
    """Settings of one reproduction run (defaults: the paper's section IV settings)."""

    quick: bool = False
    literal: bool = False
    n_seeds: int = 8  # experiment-analogue scenarios (seed 0 is the one plotted)
    td: float = 0.1  # s, control period = delay (section IV)
    lam: float = 2.0  # Lambda on all coordinates (section IV)
    psi: float = 0.5  # SMC-TD switching gain (and SMC's G under rule 1)
    eps: float = 0.5  # boundary layer of sat(s / eps)
    eta: float = 0.05  # reaching margin of the bound (23) [m/s^2, rad/s^2]
    substeps: int = 10
    sat: str = "hard"  # the paper's sat
    div_bound: float = 5.0  # m; runs continue past 1 m so that a lost path is visible
    t_circle: float | None = None  # s (default: one lap, 2 pi / 0.25)
    t_lawnmower: float | None = None  # s (default: two periods, 50 s)
    dpi: int = 100
    tuned: bool = False
    tune_steps: int = 40
    tuned_from: str | None = None  # results.json of an earlier --tuned run: reuse its gains
    tune_scenarios: int = 4
    seed: int = 0

    def __post_init__(self):
        if self.n_seeds < 1:
            raise ValueError(f"n_seeds must be >= 1, got {self.n_seeds}")
        if self.dpi < 30 or self.dpi > 600:
            raise ValueError(f"dpi must be in [30, 600], got {self.dpi}")
        for name in ("td", "lam", "psi", "eps", "div_bound"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        if self.eta < 0:
            raise ValueError(f"eta must be non-negative, got {self.eta}")

    @classmethod
    def quick_config(cls, **kw):
        base = dict(quick=True, n_seeds=2, t_circle=3.0, t_lawnmower=3.0, dpi=60, tuned=False)
        base.update(kw)
        return cls(**base)
