"""Per-scenario status codes of the closed loop, with messages (like diffrax's RESULTS).

A closed loop never raises on a value-dependent failure inside compiled code: each scenario
carries an int32 code, frozen at its first failure (docs/model.md, "Divergence"). TIPPED
and TRACTION are given by the support check of saved runs (``support_check.py``) and by
the MuJoCo check (tuning/studies/mujoco_check.py: a chassis that falls over is TIPPED);
the closed loop itself does not produce them (yet).
"""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    """Outcome of one scenario's closed loop (``SimResult.status`` holds these as int32)."""

    OK = 0  # ran to the end inside the error bound
    NONFINITE = 1  # a state or torque became NaN/inf
    ERROR_BOUND = 2  # the path error left the divergence bound
    UNSIMULATED = 3  # a payload/slip/skid effect in a slot that spec.slots leaves out
    TIPPED = 4  # the robot tipped over (a support lost its load; MuJoCo: fell over)
    TRACTION = 5  # a driven wheel asked for more than friction gives

    @property
    def message(self) -> str:
        """What the code means, in words (for reports and errors)."""
        return _MESSAGES[self]


_MESSAGES = {
    Status.OK: "ok",
    Status.NONFINITE: "non-finite state",
    Status.ERROR_BOUND: "error above bound",
    Status.UNSIMULATED: "effect beyond spec.slots, not simulated",
    Status.TIPPED: "tipped over",
    Status.TRACTION: "lost traction",
}


def message(code) -> str:
    """The message of a status code (an int, a ``Status`` or a 0-d array)."""
    try:
        return Status(int(code)).message
    except ValueError:
        raise ValueError(
            f"status code must be one of {[int(s) for s in Status]}, got {code!r}"
        ) from None


# plain-int constants and the name table, kept for today's callers
OK, NONFINITE, ERROR_BOUND = int(Status.OK), int(Status.NONFINITE), int(Status.ERROR_BOUND)
UNSIMULATED = int(Status.UNSIMULATED)
TIPPED, TRACTION = int(Status.TIPPED), int(Status.TRACTION)
STATUS_NAMES = {int(s): s.message for s in Status}


def status_counts(codes) -> dict:
    """{message: count} of an array of status codes, every code listed (JSON's
    ``status_counts``)."""
    import numpy as np

    a = np.asarray(codes).ravel()
    return {s.message: int(np.sum(a == int(s))) for s in Status}
