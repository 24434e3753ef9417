"""Run directories: atomic files, study identity, exclusive locks, checkpoints, progress.

The lowest layer of ``tuning``: no simulation here, only what every long run needs so
that it never loses finished work and never mixes with another run."""
