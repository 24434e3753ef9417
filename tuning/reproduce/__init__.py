"""Reproduce Roy et al.: the simulation study (section IV), an analogue of the experiment
(section V), Tables I/II beside the paper's numbers, and the check of the paper's claim.

Modules, each importing only from those above it:

    config    the paper's numbers, what is compared, ``Config``
    runs      SMC's switching gain from the bound (23), the scenario batch, ``run_path``
    tables    the check of the claim, the ratios, tables.md
    figures   the Figs. 2-8 and 10-15 analogues (matplotlib's object API)
    study     tuned gains (``tuning.autotune``), ``reproduce`` (everything, written to a folder)

Choices the paper leaves open (see ``Config``, docs/reproduce.md and docs/model.md):
- SMC-TD: psi = 0.5, eps = 0.5 on every coordinate (the project defaults).
- SMC, rule 1 ('smc'): the same switching magnitude G = psi and the same eps, so the two
  controllers differ only in the equivalent control (nominal model vs time-delay estimate).
- SMC, rule 2 ('smc_bound'): G from the bound (23), G_i = eta + max_t |Delta_i(t)|, where
  Delta = qdd_true - qdd_nominal is the nominal-model error at the reference state under the
  nominal feed-forward torque, maximised over the study's scenarios with slip removed (the
  paper's SMC designer does not model slip; payload range and friction can be bounded).
- The same sliding surface s = ed + Lambda e (20) with Lambda = 2 for both; hard sat (24)/(37).
"""

from . import config as _config
from .config import *  # noqa: F403 (the names of config.__all__)
from .figures import STYLE  # not the function figures: R.figures stays the module
from .runs import ablations, model_error, run_path, scenarios
from .study import finite_numbers, load_tuned, reproduce
from .tables import check, check_lines, ratios, tables_md

__all__ = [
    *_config.__all__,
    "STYLE",
    "ablations",
    "model_error",
    "run_path",
    "scenarios",
    "finite_numbers",
    "load_tuned",
    "reproduce",
    "check",
    "check_lines",
    "ratios",
    "tables_md",
]
