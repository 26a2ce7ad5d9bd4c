"""Run a controller against a plant and keep every control step's signals as arrays.

The loop stops at the first control step whose state is not finite, or after which MuJoCo
has raised a warning; the trace then ends there and says when and in which signal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .plants import Plant

PROGRESS_EVERY = 500  # control steps between progress callbacks


@dataclass
class Trace:
    """Signals at each control step (index i at time t[i], before the step's physics, except
    where a field says it covers the step after t[i])."""

    t: np.ndarray
    """(n,) time, s."""
    q: np.ndarray
    """(n, 2) joint angles (knee, hip), rad."""
    qd: np.ndarray
    """(n, 2) joint velocities, rad/s."""
    q_ref: np.ndarray
    """(n, 2) reference angles, rad."""
    u: np.ndarray
    """(n, 2) stimulation command in [-1, 1] (held over the step after t[i])."""
    act: np.ndarray
    """(n, 4) activations, MUSCLES order."""
    torque: np.ndarray
    """(n, 6) four active muscle torques (>= 0), knee and hip passive torques, N·m, at the last
    physics substep before t[i]."""
    external: np.ndarray
    """(n, 2) disturbance plus process-noise torque (knee, hip), N·m, over the step after t[i]."""
    grf: np.ndarray
    """(n, 2) foot GRF (x, z), N, over the last substep before t[i]."""
    grf_recorded: np.ndarray
    """(n, 2) the recording's GRF (x, z) at t[i], N."""
    fatigue: np.ndarray
    """(n, 4) muscle fatigue gains over the step after t[i]."""
    hip: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    """(n, 2) hip position in the world (x, z above the floor), m."""
    cop: np.ndarray = field(default_factory=lambda: np.empty(0))
    """(n,) centre of pressure x relative to the hip, m (nan in swing)."""
    contacts: np.ndarray | None = None
    """(n, 2, 3) heel and toe contact points in the world, m (nan when not touching); None for
    plants without foot contact."""
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    """Controller internals per step (for AFSMC: s, u_eq, u_c (n, 2); theta norms (n,))."""
    stop: dict | None = None
    """None, or {"t": s, "signal": what went wrong} when the run stopped early."""
    planned_steps: int = 0

    @property
    def completed(self) -> bool:
        return self.stop is None


def _internals(controller) -> dict[str, np.ndarray] | None:
    st = getattr(controller, "state", None)
    if st is None or not hasattr(st, "s"):
        return None
    return {"s": st.s, "u_eq": st.u_eq, "u_c": st.u_c,
            "theta_f_norm": np.array([np.linalg.norm(st.theta_f)]),
            "theta_g_norm": np.array([np.linalg.norm(st.theta_g)])}


def run_closed_loop(plant: Plant, controller, n_steps: int | None = None, *,
                    duration: float | None = None, scenario=None,
                    progress: Callable[[int, int], None] | None = None) -> Trace:
    """Step ``controller.step(t, x, ref)`` and the plant for n_steps control periods (or
    ``duration`` s) from the plant's current state; ``scenario.apply(plant, i)`` first each step."""
    if n_steps is None:
        if duration is None:
            raise ValueError("give n_steps or duration")
        n_steps = int(round(duration / plant.config.control_dt))
    n = n_steps
    t = np.empty(n)
    q, qd, q_ref, u_log, ext, grf, grf_rec = (np.empty((n, 2)) for _ in range(7))
    act, fat = np.empty((n, 4)), np.empty((n, 4))
    torque = np.empty((n, 6))
    hip = np.empty((n, 2))
    cop = np.empty(n)
    footed = hasattr(plant, "foot_contacts")
    contacts = np.full((n, 2, 3), np.nan) if footed else None
    internals: dict[str, np.ndarray] = {}
    has_warnings = hasattr(plant, "warnings")
    stop = None
    r = plant.ref
    m = 0  # rows filled
    for i in range(n):
        if scenario is not None:
            scenario.apply(plant, i)
        x = plant.joint_state()
        ref = plant.reference_state()
        t[i] = plant.time
        q[i] = x[0], x[2]
        qd[i] = x[1], x[3]
        q_ref[i] = ref[0]
        act[i] = plant.muscles.act
        torque[i] = plant.torques
        force, cop[i], points = plant.foot_state()
        grf[i] = force
        hip[i] = plant.hip_world()
        if footed:
            for c, pos in enumerate(points[:2]):
                contacts[i, c] = pos
        k = plant.k
        grf_rec[i] = r.grf_x[k], r.grf_z[k]
        ext[i] = plant.external_torque
        fat[i] = plant.muscles.params.fatigue
        m = i + 1
        if not all(math.isfinite(v) for v in x):
            names = ("knee angle", "knee velocity", "hip angle", "hip velocity")
            bad = next(nm for nm, v in zip(names, x, strict=True) if not math.isfinite(v))
            u_log[i] = np.nan
            stop = {"t": float(t[i]), "signal": f"{bad} not finite"}
            break
        u = controller.step(plant.time, x, ref)
        u_log[i] = u
        got = _internals(controller)
        if got is not None:
            for key, val in got.items():
                if key not in internals:
                    internals[key] = np.full((n, *np.shape(val)), np.nan)
                internals[key][i] = val
        if not (math.isfinite(u[0]) and math.isfinite(u[1])):
            stop = {"t": float(t[i]), "signal": "controller output not finite"}
            break
        plant.step(float(u[0]), float(u[1]))
        if has_warnings:
            warned = plant.warnings()
            if warned:
                stop = {"t": float(plant.time), "signal": "MuJoCo warning " + ", ".join(
                    f"{k} x{v}" for k, v in warned.items())}
                break
        if progress is not None and m % PROGRESS_EVERY == 0:
            progress(m, n)
    if progress is not None:
        progress(m, n)
    return Trace(t[:m], q[:m], qd[:m], q_ref[:m], u_log[:m], act[:m], torque[:m], ext[:m],
                 grf[:m], grf_rec[:m], fat[:m], hip[:m], cop[:m],
                 None if contacts is None else contacts[:m],
                 {k: v[:m] for k, v in internals.items()}, stop, n)
