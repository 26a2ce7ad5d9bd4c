"""Adaptive fuzzy sliding-mode controller (SPEC 6; the paper's eqs 2-24), a pure step object.

m = 2 joints (knee, hip), second order. State x = (x_K, x_K', x_H, x_H') in rad and rad/s;
reference = (q_d, q_d', q_d'') per joint. Output u in [-1, 1] per joint, positive = flexor.

Optionally the controller reads a foot-load sensor (a number, N; ``sensors`` names what it
wants, and ``step(t, x, ref, sensors={"foot_load": N})`` takes it, docs/controllers.md): the
load is then a fifth fuzzy input with its own memberships, so stance and swing have their own
fuzzy systems and input-gain priors, and the law can act on the controllable part of the
sliding surface only (see AfsmcConfig). Without it the law and its floats are exactly the
paper's structure.

The law is written once as the equations read (``reference_step``, numpy) and once compiled
(``fes_mujoco_controllers._jit``, numba: what ``step`` runs); tests hold the two equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .allocation import box_allocation, reallocate
from .fuzzy import FuzzyBasis, FuzzyPartition
from .layout import AFSMC, AFSMC_OUT, AFSMC_P, AFSMC_PREV, Kernel
from .stimulator import stimulator_output

ALLOCATIONS = ("clip", "reallocate", "box")  # AfsmcConfig.allocation, in the compiled step's
# order
ANTIWINDUP = ("none", "freeze", "augmented")  # AfsmcConfig.antiwindup, likewise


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
    """Activation-lag compensation: u + lead_s du/dt on the clipped command, clipped again, s;
    0 = the paper."""
    allocation: str = "clip"
    """How a command outside [-1, 1] is made achievable: ``clip`` each joint (the paper);
    ``reallocate``: hold the joint furthest outside at its bound and solve the other joint's
    own row of G_hat u = w for its command (regularised like eq 9), then clip; ``box``: the
    command in [-1, 1]² nearest the law's in the metric of eq 9's regularised least squares,
    min (u - u_raw)' (G_hat' G_hat + eps0 I) (u - u_raw), the achievable joint accelerations
    closest to those the law asked for (``box_allocation``); it keeps the acceleration's
    direction, which a closed chain's rank-deficient G needs."""
    antiwindup: str = "none"
    """What the adaptation does while the command is not achievable: ``none`` (the paper);
    ``freeze``: hold it on every step whose command had to be clipped or reallocated;
    ``augmented``: adapt on s - s_w with the applied command in eq 21, where s_w, the part of s
    that the undelivered command explains, follows s_w' = -lambda s_w + G_hat (u - u_applied)
    (Karason & Annaswamy's augmented error, at the rate inside the boundary layer)."""
    s_threshold: float = 1e-9
    """||s|| below which the corrective control is 0, rad/s."""
    control_dt: float = 0.001
    """Control period, s (the adaptation's integration step)."""
    load_centres: tuple[float, ...] = ()
    """Centres of the foot-load memberships, body weights (empty: no load input, the paper);
    the rules of every membership after the first take ``g_prior_loaded``."""
    load_width: float = 0.0
    """Width of the load memberships (Gaussian), body weights."""
    load_scale: float = 0.0
    """Body weights per newton of the sensor's reading (1 / body weight), 1/N."""
    g_prior_loaded: tuple[tuple[float, float], tuple[float, float]] | None = None
    """Initial G_hat of the loaded rules (rad/s² per unit u); None: g_prior's."""
    lead_filter_s: float = 0.0
    """The lead's derivative through a first-order low-pass of this time constant, s (a
    lead-lag: its gain on a one-step jump of the command is lead_s / (lead_filter_s +
    control_dt) instead of lead_s / control_dt); 0 = the raw difference (the default)."""
    lead_rate_limit: float | None = None
    """The largest |du/dt| the lead amplifies, 1/s: the change of the achievable command
    over a step is clipped to +-lead_rate_limit x control_dt before the lead's gain (after the
    filter, with one), so the activation lag of the gait's own variation is compensated and a
    rule switch or a contact event's jump is passed through unamplified; None = no limit (the
    default)."""
    stim_rate_limit: float | None = None
    """The stimulator's ramp, 1/s: the part of the delivered command (after the lead) beyond
    ``stim_ramp_from`` grows by at most stim_rate_limit x control_dt per step; falls are
    delivered as they come; None = no ramp (the default)."""
    stim_ramp_from: float = 0.0
    """The level of |u| (0-1) beyond which the ramp and the minimum burst act."""
    stim_min_burst_s: float = 0.0
    """A burst that reached full scale (``stimulator.FULL_SCALE``) stays beyond
    ``stim_ramp_from`` until this long after it rose past it, s, so no full-scale pulse is
    shorter (SPEC 9's spike: 20 ms); 0 = none (the default). What the ramp and the burst
    change counts as undelivered in the augmented error's anti-windup."""
    corrective_layer: bool = False
    """Scale the corrective control u_c (eq 23) by min(1, ||s|| / boundary_layer), so that it
    vanishes with s inside the boundary layer as the switching term does (eq 23 as written is
    of degree 0 in s: its size does not shrink as s does); False = eq 23 (the default). No
    effect without a boundary layer."""
    project: bool = False
    """Feed back, correct and adapt on the controllable part of s only,
    s_c = s - eps0 (eps0 I + G_hat G_hat^T)^-1 s: the part of the error no u can change
    (G_hat's weak directions, a closed chain's constraint) is left to the constraint."""

    @property
    def n_load(self) -> int:
        """Load memberships (1: no load input)."""
        return max(1, len(self.load_centres))

    @property
    def sensors(self) -> tuple[str, ...]:
        """Sensor readings the law takes, in order."""
        return ("foot_load",) if self.load_centres else ()

    def __post_init__(self) -> None:
        for name in ("eta_f", "eta_g", "eps0", "delta0", "control_dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("ebar_f", "ebar_g", "lam", "k0", "k1", "lead_s", "lead_filter_s",
                     "stim_min_burst_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("lead_rate_limit", "stim_rate_limit"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive or None")
        if not 0.0 <= self.stim_ramp_from < 1.0:
            raise ValueError(f"stim_ramp_from must be in [0, 1), got {self.stim_ramp_from}")
        if self.boundary_layer is not None and not self.boundary_layer > 0:
            raise ValueError("boundary_layer must be positive or None")
        if self.allocation not in ALLOCATIONS:
            raise ValueError(f"allocation must be one of {ALLOCATIONS}, got {self.allocation!r}")
        if self.antiwindup not in ANTIWINDUP:
            raise ValueError(f"antiwindup must be one of {ANTIWINDUP}, got {self.antiwindup!r}")
        if self.load_centres and not (self.load_width > 0 and self.load_scale > 0):
            raise ValueError("a load input needs load_width > 0 and load_scale > 0")


def _hold_steps(c: AfsmcConfig) -> float:
    """The minimum burst in control steps (rounded up: never shorter than asked)."""
    return float(math.ceil(c.stim_min_burst_s / c.control_dt - 1e-9))


def regularised_inverse(g_hat: np.ndarray, eps0: float) -> tuple[np.ndarray, np.ndarray]:
    """(G^T (eps0 I + G G^T)^-1, eps0 (eps0 I + G G^T)^-1) (eqs 9 and 24) for the 2x2 G, the
    inverse as adjugate over a determinant written eps0² + eps0 |G|² + det(G)², which cannot
    cancel to zero however large or singular G is (a NaN in G gives NaN)."""
    a = eps0 * np.eye(2) + g_hat @ g_hat.T
    dg = g_hat[0, 0] * g_hat[1, 1] - g_hat[0, 1] * g_hat[1, 0]
    det = eps0 * eps0 + eps0 * float(np.sum(g_hat * g_hat)) + float(dg) ** 2
    inv = np.array([[a[1, 1], -a[0, 1]], [-a[1, 0], a[0, 0]]]) / det
    return g_hat.T @ inv, eps0 * inv


def load_memberships(load: float, centres, width: float) -> list[float]:
    """Normalised Gaussian memberships of a load (body weights), largest log subtracted."""
    logs = [-0.5 * ((load - c) / width) ** 2 for c in centres]
    top = max(logs)
    m = [math.exp(v - top) for v in logs]
    total = sum(m)
    return [v / total for v in m]


@dataclass
class AfsmcState:
    """What the controller knows between steps, and its last internals (for logging)."""

    theta_f: np.ndarray
    """(2, rules) parameters of f_1, f_2 (eq 13), rad/s²."""
    theta_g: np.ndarray
    """(2, 2, rules) parameters of g_ik (eq 14), rad/s² per unit u."""
    s: tuple[float, float] = (0.0, 0.0)
    """Sliding surfaces (knee, hip), rad/s; below, the last step's internals."""
    u_eq: tuple[float, float] = (0.0, 0.0)
    u_c: tuple[float, float] = (0.0, 0.0)
    u: tuple[float, float] = (0.0, 0.0)
    f_hat: tuple[float, float] = (0.0, 0.0)
    g_hat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """Row-major g_11, g_12, g_21, g_22."""


class Afsmc:
    """``reset()``, then ``step(t, x, ref) -> u`` once per control period."""

    m = 2

    def __init__(self, partition: FuzzyPartition, config: AfsmcConfig | None = None,
                 use_jit: bool = True) -> None:
        if len(partition.centres) != 2 * self.m:
            raise ValueError(f"the fuzzy partition needs {2 * self.m} inputs (the state)")
        self.config = config or AfsmcConfig()
        self.use_jit = use_jit
        """Use the compiled step when numba is there (``fes_mujoco_controllers._jit``); same
        results."""
        self.basis = FuzzyBasis(partition)
        self.n_rules = partition.n_rules * self.config.n_load
        """Rules: every state rule once per load membership (state-major)."""
        self.sensors = self.config.sensors
        """Sensor readings ``step`` takes, in order (empty: none)."""
        self.reset()

    def reset(self) -> None:
        c, n, m = self.config, self.n_rules, self.m
        theta_g = np.full((m, m, n), c.theta0)
        if c.g_prior is not None:
            theta_g[:] = np.asarray(c.g_prior, dtype=float)[:, :, None]
        if c.g_prior_loaded is not None:
            for j in range(1, c.n_load):
                theta_g[:, :, j::c.n_load] = np.asarray(c.g_prior_loaded, dtype=float)[:, :, None]
        # one (6, rules) block: rows f_1, f_2, g_11, g_12, g_21, g_22; the state holds views
        self._theta = np.concatenate([np.full((m, n), c.theta0), theta_g.reshape(m * m, n)])
        self.state = AfsmcState(theta_f=self._theta[:m],
                                theta_g=self._theta[m:].reshape(m, m, n))
        self._u_prev = None
        self._lead_d = np.zeros(m)
        """The lead's filtered derivative of the achievable command, 1/s."""
        self._u_out = None
        """The last delivered command (the stimulator's), or None before the first step."""
        self._burst = np.zeros((m, 2))
        """Per joint, the stimulator's (steps beyond the band, reached full scale)."""
        self._s_windup = np.zeros(m)
        """s_w of the augmented-error anti-windup, rad/s."""
        self._setup_kernel()

    def _setup_kernel(self) -> None:
        """Use the compiled step (fes_mujoco_controllers._jit) when it is there and the partition
        is a full grid with the same number of memberships per input."""
        from . import _jit

        part, c = self.basis.partition, self.config
        made = getattr(self, "_made_for", None)
        fn = _jit.kernel() if self.use_jit else None
        if made is not None and made[0] is part and made[1] is c and made[2] is fn:
            # the same partition and configuration as the last reset's: its packed arrays
            # and its kernel (compiled then) hold; the state starts afresh
            if self._kernel is not None:
                self._prev = np.zeros(AFSMC_PREV.width)
                self._psi = np.empty(self.n_rules)
                self._out = np.empty(AFSMC_OUT.width)
            return
        self._made_for = None
        counts = {len(x) for x in part.centres}
        self._kernel = fn if len(counts) == 1 else None
        self.step_kind = "reference (numpy)"
        """Which step this controller runs: "compiled (numba ...)" or "reference (numpy)"."""
        if self._kernel is None:
            self._made_for = (part, c, fn)
            return
        self._basis = np.array([part.centres, 0.5 / np.array(part.widths, dtype=float) ** 2],
                               dtype=float)
        self._p = AFSMC_P.pack({
            "lam": c.lam, "k0": c.k0, "k1": c.k1, "eps0": c.eps0, "delta0": c.delta0,
            "ebar_f": c.ebar_f, "ebar_g": c.ebar_g,
            "phi": -1.0 if c.boundary_layer is None else c.boundary_layer, "lead_s": c.lead_s,
            "control_dt": c.control_dt, "eta_f": c.eta_f, "eta_g": c.eta_g,
            "s_threshold": c.s_threshold, "antiwindup": float(ANTIWINDUP.index(c.antiwindup)),
            "allocation": float(ALLOCATIONS.index(c.allocation)),
            "project": 1.0 if c.project else 0.0, "load_scale": c.load_scale,
            "load_width": c.load_width, "n_load": float(c.n_load),
            "lead_filter_s": c.lead_filter_s,
            "lead_rate_limit": -1.0 if c.lead_rate_limit is None else c.lead_rate_limit,
            "stim_rate_limit": -1.0 if c.stim_rate_limit is None else c.stim_rate_limit,
            "stim_ramp_from": c.stim_ramp_from,
            "stim_hold_steps": _hold_steps(c),
            "corrective_layer": 1.0 if c.corrective_layer else 0.0,
            "load_centres": c.load_centres or (0.0,)})
        self._prev = np.zeros(AFSMC_PREV.width)
        self._psi = np.empty(self.n_rules)
        self._out = np.empty(AFSMC_OUT.width)
        try:  # compile (or load from numba's cache) now, on copies, outside any timed loop
            self._kernel(self._theta.copy(), self._basis[0], self._basis[1],
                         (0.0, 0.0, 0.0, 0.0), (0.0,) * 6, self._p, self._prev.copy(), self._psi,
                         self._out.copy(), 0.0)
        except Exception as exc:  # noqa: BLE001 - any failure falls back to the reference
            # this controller only: the kernel stays on for the rest of the process
            self.step_kind = f"reference (numpy; compiled step failed: {type(exc).__name__})"
            self._kernel = None
            self._made_for = (part, c, fn)
            return
        self.step_kind = f"compiled ({_jit.reason()})"
        self._made_for = (part, c, fn)

    def kernel(self, times=None) -> Kernel | None:
        """The arrays a compiled loop steps this controller on (``layout.Kernel``), updated in
        place; None without the compiled step. Call ``sync_kernel_state`` after such steps."""
        if self._kernel is None:
            return None
        return Kernel(AFSMC, self._p, self._prev, np.zeros((1, 2)), self._theta, self._basis,
                      self._psi, self._out)

    def sync_kernel_state(self) -> tuple[float, float]:
        """Set ``state`` from the compiled step's last output; returns its u."""
        o, st = self._out, self.state

        def pair(name):
            a, b = AFSMC_OUT.get(o, name).tolist()
            return (a, b)

        st.s, st.u_eq, st.u_c, st.u = pair("s"), pair("u_eq"), pair("u_c"), pair("u")
        st.f_hat, st.g_hat = pair("f_hat"), tuple(AFSMC_OUT.get(o, "g_hat").tolist())
        return st.u

    def _switch(self, s: np.ndarray) -> np.ndarray:
        phi = self.config.boundary_layer
        return np.sign(s) if phi is None else np.clip(s / phi, -1.0, 1.0)

    def step(self, t: float, x, ref, sensors=None) -> tuple[float, float]:
        """Stimulation u (knee, hip) in [-1, 1]. ref = ((q_d), (q_d'), (q_d'')); ``sensors``:
        the readings named by ``self.sensors``, by name (``foot_load``, N). The compiled
        kernel when it is there, else ``reference_step`` (the same law)."""
        if self._kernel is None:
            u = self.reference_step(t, x, ref, sensors)
            return (float(u[0]), float(u[1]))
        load = float(sensors["foot_load"]) if self.sensors else 0.0
        self._kernel(self._theta, self._basis[0], self._basis[1],
                     (float(x[0]), float(x[1]), float(x[2]), float(x[3])),
                     tuple(float(v) for pair in ref for v in pair), self._p, self._prev,
                     self._psi, self._out, load)
        return self.sync_kernel_state()

    def reference_step(self, t: float, x, ref, sensors=None) -> np.ndarray:
        """The law written as the equations read (numpy); the compiled step equals it (tests)."""
        c, st = self.config, self.state
        x = np.asarray(x, dtype=float)
        q, qd = x[0::2], x[1::2]
        q_d, qd_d, qdd_d = (np.asarray(r, dtype=float) for r in ref)
        e, ed = q_d - q, qd_d - qd
        s = ed + c.lam * e  # eq 2
        v = qdd_d + c.lam * ed  # eqs 4-5, n = 2
        psi = self.basis(x)
        if c.load_centres:  # every state rule once per load membership
            psi = np.outer(psi, load_memberships(float(sensors["foot_load"]) * c.load_scale,
                                                 c.load_centres, c.load_width)).ravel()
        f_hat = st.theta_f @ psi  # eq 13
        g_hat = st.theta_g @ psi  # eq 14, (m, m)
        ginv, a0 = regularised_inverse(g_hat, c.eps0)
        s_fb = s - a0 @ s if c.project else s  # the controllable part: (I - eps0 A^-1) s
        w = -f_hat + v + c.k0 * s_fb + c.k1 * self._switch(s_fb)
        u_eq = ginv @ w  # eq 10
        u0 = a0 @ w  # eq 24
        norm_s = math.sqrt(float(s_fb @ s_fb))
        if norm_s > c.s_threshold:
            gain = norm_s * (c.ebar_f + c.ebar_g * math.sqrt(float(u_eq @ u_eq))) + abs(
                s_fb @ u0)
            u_c = s_fb * gain / (c.delta0 * norm_s ** 2)  # eq 23 as SPEC 6 writes it
            if c.corrective_layer and c.boundary_layer is not None:
                u_c = u_c * min(1.0, norm_s / c.boundary_layer)
        else:
            u_c = np.zeros(self.m)
        u_raw = u_eq + u_c  # eq 22
        u_alloc = u_raw
        if c.allocation == "reallocate":
            u_alloc = reallocate(g_hat, w, u_raw, u_c, c.eps0)
        elif c.allocation == "box" and np.any(np.abs(u_raw) > 1.0):
            u_alloc = np.array(box_allocation(*g_hat.ravel().tolist(), *u_raw.tolist(), c.eps0))
        u = np.clip(u_alloc, -1.0, 1.0)  # (a NaN stays NaN: the loop has to see it)
        applied = delivered = u
        if c.lead_s > 0.0:  # lead on the achievable command
            prev = u if self._u_prev is None else np.asarray(self._u_prev)
            self._u_prev = tuple(u)
            if c.lead_filter_s > 0.0 or c.lead_rate_limit is not None:
                rate = (u - prev) / c.control_dt
                if c.lead_filter_s > 0.0:  # backward Euler of D' = ((u - prev) / dt - D) / tau
                    self._lead_d = self._lead_d + (
                        c.control_dt / (c.lead_filter_s + c.control_dt)) * (rate - self._lead_d)
                    rate = self._lead_d
                if c.lead_rate_limit is not None:
                    rate = np.clip(rate, -c.lead_rate_limit, c.lead_rate_limit)
                term = c.lead_s * rate
            else:
                term = c.lead_s * (u - prev) / c.control_dt
            u = np.clip(u + term, -1.0, 1.0)
        if c.stim_rate_limit is not None or c.stim_min_burst_s > 0.0:  # the stimulator
            if self._u_out is not None:
                up = math.inf if c.stim_rate_limit is None else c.stim_rate_limit * c.control_dt
                hold = _hold_steps(c)
                out = []
                for j in range(self.m):
                    d, since, full = stimulator_output(
                        float(u[j]), float(self._u_out[j]), *self._burst[j].tolist(), up,
                        c.stim_ramp_from, hold)
                    out.append(d)
                    self._burst[j] = since, full
                out = np.array(out)
                # what the stimulator changed counts as undelivered in the augmented error
                delivered = np.clip(applied + out - u, -1.0, 1.0)
                u = out
            self._u_out = u
        # adaptation (eqs 20-21), explicit Euler at the control rate
        if c.antiwindup == "augmented":
            e_a = s_fb - self._s_windup
            st.theta_f -= c.control_dt * c.eta_f * np.outer(e_a, psi)
            st.theta_g -= c.control_dt * c.eta_g * (
                e_a[:, None, None] * delivered[None, :, None] * psi[None, None, :])
            self._s_windup += c.control_dt * (-c.lam * self._s_windup
                                              + g_hat @ (u_raw - delivered))
        elif not (c.antiwindup == "freeze" and np.any(applied != u_raw)):
            st.theta_f -= c.control_dt * c.eta_f * np.outer(s_fb, psi)
            st.theta_g -= c.control_dt * c.eta_g * (s_fb[:, None, None] * u_eq[None, :, None]
                                                    * psi[None, None, :])
        st.s, st.u_eq, st.u_c, st.u = tuple(s), tuple(u_eq), tuple(u_c), tuple(u)
        st.f_hat, st.g_hat = tuple(f_hat), tuple(g_hat.ravel())
        return u
