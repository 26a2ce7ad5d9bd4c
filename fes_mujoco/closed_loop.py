"""Run a controller against a plant and keep every control step's signals as arrays."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plants import Plant


@dataclass
class Trace:
    """Signals at each control step (index i at time t[i], before the step's physics)."""

    t: np.ndarray
    q: np.ndarray
    """(n, 2) joint angles (knee, hip), rad."""
    qd: np.ndarray
    q_ref: np.ndarray
    u: np.ndarray
    """(n, 2) stimulation command in [-1, 1]."""
    act: np.ndarray
    """(n, 4) activations, MUSCLES order."""
    grf: np.ndarray
    """(n, 2) foot GRF (x, z), N, over the step before t[i]."""


def run_closed_loop(plant: Plant, controller, duration: float) -> Trace:
    """Reset nothing: step ``controller.step(t, x, ref)`` and the plant for ``duration`` s."""
    n = int(round(duration / plant.config.control_dt))
    t = np.empty(n)
    q, qd, q_ref, u_log, grf = (np.empty((n, 2)) for _ in range(5))
    act = np.empty((n, 4))
    for i in range(n):
        x = plant.joint_state()
        ref = plant.reference_state()
        u = controller.step(plant.time, x, ref)
        t[i] = plant.time
        q[i] = x[0], x[2]
        qd[i] = x[1], x[3]
        q_ref[i] = ref[0]
        u_log[i] = u
        act[i] = plant.muscles.act
        grf[i] = plant.foot_grf()
        plant.step(float(u[0]), float(u[1]))
        if not (math.isfinite(x[0]) and math.isfinite(x[2])):
            raise FloatingPointError(f"state not finite at t = {t[i]:.4f} s")
    return Trace(t, q, qd, q_ref, u_log, act, grf)
