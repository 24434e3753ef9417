"""Controllers sharing one interface (init, step): SMC, SMC-TD, TDC."""
from .base import Controller, Gains, Obs, RefSample, gains, validate_gains, DEFAULT_W
from .smc import smc
from .smctd import smctd, tdc

CONTROLLERS = {"smc": smc, "smctd": smctd, "tdc": tdc}


def make(name: str, nominal, td: float, *, sat: str = "smooth", alloc: str = "weighted") -> Controller:
    """Build a controller by name: 'smc', 'smctd' or 'tdc'."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](nominal, td, sat=sat, alloc=alloc)


__all__ = ["Controller", "Gains", "Obs", "RefSample", "gains", "validate_gains", "smc",
           "smctd", "tdc", "make", "CONTROLLERS", "DEFAULT_W"]
