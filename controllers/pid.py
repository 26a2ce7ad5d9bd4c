"""The classical baseline: a PID per joint on the tracking error, with the feed-forward of the
reference (the usual clinical FES controller; docs/decisions.md, "PID baseline").

``u_j = ff_j(t) + kp_j e_j + ki_j integral(e_j) + kd_j e_j'`` with ``e = q_d - q`` and
``e' = q_d' - q'`` (the measured velocity, no differentiation), clipped to [-1, 1]. The integral
only grows while the output is not saturated in the direction the error pushes
(conditional integration, the common anti-windup). The feed-forward is handed in as a
function of time (fes_mujoco builds it from the nominal model, ``ControllerSetup.nominal``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .layout import OUT, PID, PID_P, PID_STATE, Kernel

P, S = PID_P.at, PID_STATE.at


@dataclass(frozen=True)
class PidConfig:
    """Gains per joint (knee, hip), u per rad; the control period."""

    kp: tuple[float, float]
    """Proportional gain, 1/rad."""
    ki: tuple[float, float]
    """Integral gain, 1/(rad·s)."""
    kd: tuple[float, float]
    """Derivative gain, s/rad."""
    control_dt: float = 0.001
    """Control period, s (the integral's step)."""
    feedforward: bool = True
    """Add the feed-forward of the reference."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            values = getattr(self, name)
            if len(values) != 2 or not all(v >= 0 for v in values):
                raise ValueError(f"{name} must be two gains >= 0 (knee, hip), got {values}")
        if not self.control_dt > 0:
            raise ValueError(f"control_dt must be positive, got {self.control_dt}")


def pid_step(p, state, ff_k, ff_h, x, ref, out) -> None:  # compiled by fes_mujoco_controllers._jit
    """The PID law for one control step, in place (plain indexing: the same function runs as
    Python and compiled): ``p`` (``layout.PID_P``), ``state`` (``layout.PID_STATE``: the error
    integral is advanced, the feed-forward kept), the feed-forward (knee, hip), ``x``
    (x_K, x_K', x_H, x_H'), ``ref`` (q_d, q_d', q_d'') of (knee, hip) flattened; ``out[0:2]``
    the command, each clipped to [-1, 1] (a NaN stays NaN, so the loop stops on it)."""
    for j in range(2):
        if j == 0:
            e, ed, ff = ref[0] - x[0], ref[2] - x[1], ff_k
        else:
            e, ed, ff = ref[1] - x[2], ref[3] - x[3], ff_h
        v = (ff + p[P.kp + j] * e + p[P.ki + j] * state[S.integral + j]
             + p[P.kd + j] * ed)
        out[j] = 1.0 if v > 1.0 else -1.0 if v < -1.0 else v
        saturated_up, saturated_down = v >= 1.0, v <= -1.0
        if not (saturated_up or saturated_down) or (saturated_up and e < 0.0) \
                or (saturated_down and e > 0.0):
            state[S.integral + j] += e * p[P.control_dt]
    state[S.feedforward], state[S.feedforward + 1] = ff_k, ff_h


class Pid:
    """``reset()``, then ``step(t, x, ref) -> u`` once per control period."""

    def __init__(self, config: PidConfig,
                 feedforward: Callable[[float], tuple[float, float]] | None = None) -> None:
        self.config = config
        self.feedforward = feedforward if config.feedforward else None
        self._p = PID_P.pack({"kp": config.kp, "ki": config.ki, "kd": config.kd,
                              "control_dt": config.control_dt})
        self._state = np.zeros(PID_STATE.width)
        self._out = np.zeros(OUT.width)
        self.reset()

    def reset(self) -> None:
        self._state[:] = 0.0

    @property
    def integral(self) -> tuple[float, float]:
        """Integral of the error per joint, rad·s."""
        return tuple(PID_STATE.get(self._state, "integral").tolist())

    @property
    def ff(self) -> tuple[float, float]:
        """Last step's feed-forward (knee, hip)."""
        return tuple(PID_STATE.get(self._state, "feedforward").tolist())

    def _feedforward(self, t: float) -> tuple[float, float]:
        return self.feedforward(t) if self.feedforward is not None else (0.0, 0.0)

    def step(self, t: float, x, ref) -> tuple[float, float]:
        (qk, qh), (qdk, qdh), _ = ref
        ff = self._feedforward(t)
        pid_step(self._p, self._state, ff[0], ff[1], (x[0], x[1], x[2], x[3]),
                 (qk, qh, qdk, qdh, 0.0, 0.0), self._out)
        return float(self._out[0]), float(self._out[1])

    def kernel(self, times) -> Kernel:
        """The arrays a compiled loop steps this PID on (``layout.Kernel``), the feed-forward
        tabulated at each control step's time ``times`` (s), as ``step`` would evaluate it."""
        many = getattr(self.feedforward, "many", None)  # the nominal model's, at once
        if many is not None and len(times) and min(times) >= 0.0:
            table = np.ascontiguousarray(many(times), dtype=float).reshape(len(times), 2)
        else:
            table = np.array([self._feedforward(float(t)) for t in times],
                             dtype=float).reshape(len(times), 2)
        return Kernel(PID, self._p, self._state, table, np.zeros((1, 1)),
                      np.zeros((2, 1, 1)), np.zeros(1), self._out)

    def internals(self) -> dict[str, tuple[float, float]]:
        """Logged after each step: the feed-forward and the error integral per joint."""
        return {"feedforward": self.ff, "integral": self.integral}
