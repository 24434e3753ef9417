"""Studies that need only the simulator: Monte Carlo, the TDC conditions, the stress report."""
