"""Adaptive fuzzy sliding-mode controller (SPEC 6; the paper's eqs 2-24), a pure step object.

m = 2 joints (knee, hip), second order. State x = (x_K, x_K', x_H, x_H') in rad and rad/s;
reference = (q_d, q_d', q_d'') per joint. Output u in [-1, 1] per joint, positive = flexor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .fuzzy import FuzzyBasis, FuzzyPartition


@dataclass(frozen=True)
class AfsmcConfig:
    """Gains and adaptation (the paper's values by default, section 5)."""

    eta_f: float = 0.45
    """Adaptation rate of F's fuzzy systems (eq 20)."""
    eta_g: float = 0.45
    """Adaptation rate of G's fuzzy systems (eq 21)."""
    eps0: float = 0.1
    """Regularisation of the inverse (eq 9)."""
    ebar_f: float = 0.0
    """Bound on F's approximation error, rad/s² (eq 19)."""
    ebar_g: float = 0.0
    """Bound on G's approximation error, rad/s² per unit u."""
    delta0: float = 0.6
    """Lower bound of G (assumption 1)."""
    lam: float = 38.0
    """Sliding-surface slope lambda, 1/s (eq 2)."""
    k0: float = 10.0
    """K0, 1/s (eq 6)."""
    k1: float = 185.0
    """K1, rad/s² (eq 6)."""
    theta0: float = 0.1
    """Initial value of every fuzzy parameter."""
    boundary_layer: float | None = None
    """phi (rad/s): sat(s/phi) instead of sgn(s); None = the paper's sgn."""
    g_prior: tuple[tuple[float, float], tuple[float, float]] | None = None
    """Initial G_hat (rad/s² per unit u, row = joint accelerated, column = joint stimulated)
    for every rule; None = theta0 everywhere (the paper)."""
    lead_s: float = 0.0
    """Activation-lag compensation: u + lead_s du/dt before clipping, s; 0 = the paper."""
    freeze_when_saturated: bool = False
    """Hold the adaptation on control steps where u had to be clipped (anti-windup)."""
    s_threshold: float = 1e-9
    """||s|| below which the corrective control is 0, rad/s."""
    control_dt: float = 0.001
    """Control period, s (the adaptation's integration step)."""

    def __post_init__(self) -> None:
        for name in ("eta_f", "eta_g", "eps0", "delta0", "control_dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("ebar_f", "ebar_g", "lam", "k0", "k1", "lead_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.boundary_layer is not None and not self.boundary_layer > 0:
            raise ValueError("boundary_layer must be positive or None")


def regularised_inverse(g_hat: np.ndarray, eps0: float) -> tuple[np.ndarray, np.ndarray]:
    """(G^T (eps0 I + G G^T)^-1, eps0 (eps0 I + G G^T)^-1) (eqs 9 and 24); finite for any G."""
    m = g_hat.shape[0]
    a = np.linalg.inv(eps0 * np.eye(m) + g_hat @ g_hat.T)
    return g_hat.T @ a, eps0 * a


@dataclass
class AfsmcState:
    """What the controller knows between steps, and its last internals (for logging)."""

    theta_f: np.ndarray
    theta_g: np.ndarray
    s: np.ndarray = field(default_factory=lambda: np.zeros(2))
    u_eq: np.ndarray = field(default_factory=lambda: np.zeros(2))
    u_c: np.ndarray = field(default_factory=lambda: np.zeros(2))
    u: np.ndarray = field(default_factory=lambda: np.zeros(2))
    f_hat: np.ndarray = field(default_factory=lambda: np.zeros(2))
    g_hat: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))


class Afsmc:
    """``reset()``, then ``step(t, x, ref) -> u`` once per control period."""

    m = 2

    def __init__(self, partition: FuzzyPartition, config: AfsmcConfig | None = None) -> None:
        if len(partition.centres) != 2 * self.m:
            raise ValueError(f"the fuzzy partition needs {2 * self.m} inputs (the state)")
        self.config = config or AfsmcConfig()
        self.basis = FuzzyBasis(partition)
        self.n_rules = partition.n_rules
        self.reset()

    def reset(self) -> None:
        c, n, m = self.config, self.n_rules, self.m
        theta_g = np.full((m, m, n), c.theta0)
        if c.g_prior is not None:
            theta_g[:] = np.asarray(c.g_prior, dtype=float)[:, :, None]
        self.state = AfsmcState(theta_f=np.full((m, n), c.theta0), theta_g=theta_g)
        self._u_prev: np.ndarray | None = None

    def _switch(self, s: np.ndarray) -> np.ndarray:
        phi = self.config.boundary_layer
        return np.sign(s) if phi is None else np.clip(s / phi, -1.0, 1.0)

    def step(self, t: float, x, ref) -> np.ndarray:
        """Stimulation u (knee, hip) in [-1, 1]. ref = ((q_d), (q_d'), (q_d''))."""
        c, st = self.config, self.state
        x = np.asarray(x, dtype=float)
        q, qd = x[0::2], x[1::2]
        q_d, qd_d, qdd_d = (np.asarray(r, dtype=float) for r in ref)
        e, ed = q_d - q, qd_d - qd
        s = ed + c.lam * e  # eq 2
        v = qdd_d + c.lam * ed  # eqs 4-5, n = 2
        psi = self.basis(x)
        f_hat = st.theta_f @ psi  # eq 13
        g_hat = st.theta_g @ psi  # eq 14, (m, m)
        w = -f_hat + v + c.k0 * s + c.k1 * self._switch(s)
        ginv, a0 = regularised_inverse(g_hat, c.eps0)
        u_eq = ginv @ w  # eq 10
        u0 = a0 @ w  # eq 24
        norm_s = math.sqrt(float(s @ s))
        if norm_s > c.s_threshold:
            gain = norm_s * (c.ebar_f + c.ebar_g * math.sqrt(float(u_eq @ u_eq))) + abs(s @ u0)
            u_c = s * gain / (c.delta0 * norm_s ** 2)  # eq 23 as SPEC 6 writes it
        else:
            u_c = np.zeros(self.m)
        u_raw = u_eq + u_c  # eq 22
        if c.lead_s > 0.0:
            prev = u_raw if self._u_prev is None else self._u_prev
            self._u_prev = u_raw
            u_raw = u_raw + c.lead_s * (u_raw - prev) / c.control_dt
        u = np.clip(u_raw, -1.0, 1.0)
        # adaptation (eqs 20-21), explicit Euler at the control rate
        if not (c.freeze_when_saturated and np.any(u != u_raw)):
            st.theta_f -= c.control_dt * c.eta_f * np.outer(s, psi)
            st.theta_g -= c.control_dt * c.eta_g * (s[:, None, None] * u_eq[None, :, None]
                                                    * psi[None, None, :])
        st.s, st.u_eq, st.u_c, st.u, st.f_hat, st.g_hat = s, u_eq, u_c, u, f_hat, g_hat
        return u
