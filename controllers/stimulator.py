"""The stimulator stage afsmc delivers its command through (issue 24; ``AfsmcConfig.stim_*``):
one joint's step, the numpy law's and, compiled from this source, the kernel's
(``fes_mujoco_controllers._jit``)."""

from __future__ import annotations

import math

FULL_SCALE = 0.99
"""A stimulation at or above this is at full scale (SPEC 9's spike reaches it)."""
HOLD_MARGIN = 1e-6
"""A held burst sits this share above its band, so that it has not fallen back to it."""


def stimulator_output(u: float, previous: float, since: float, full: float, up: float,
                      band: float, hold: float) -> tuple[float, float, float]:
    """(delivered command, since, full) of one joint after the stimulator: beyond ``band``
    the command grows by at most ``up`` a step (falls as asked), and a burst beyond the band
    that reached FULL_SCALE stays beyond it until ``hold`` steps after it began. ``previous``
    is the last delivered command, ``since`` the steps it has been beyond the band on its
    side, ``full`` 1.0 if that burst reached full scale. A NaN passes."""
    if u != u:
        return u, since, full
    side = 0.0
    if abs(previous) > band:
        side = 1.0 if previous > 0.0 else -1.0
    same = side != 0.0 and (u > 0.0) == (side > 0.0)
    excess = min(max(abs(u) - band, 0.0), (abs(previous) - band if same else 0.0) + up)
    d = math.copysign(band + excess, u) if excess > 0.0 else min(band, max(-band, u))
    if side != 0.0 and full > 0.0 and since < hold and not (
            (d > 0.0) == (side > 0.0) and abs(d) > band):
        d = side * band * (1.0 + HOLD_MARGIN)  # a full-scale burst lasts its minimum
    if abs(d) > band:
        if side != 0.0 and (d > 0.0) == (side > 0.0):
            since += 1.0
        else:
            since, full = 1.0, 0.0
        if abs(d) >= FULL_SCALE:
            full = 1.0
    else:
        since, full = 0.0, 0.0
    return d, since, full
