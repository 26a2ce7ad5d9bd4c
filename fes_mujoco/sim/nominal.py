"""The nominal model of a plant that a controller may know, the priors AFSMC takes from it,
and the tunings set on it (SPEC 6; docs/decisions.md); the registry that names them is
``sim.controller_registry``.

The nominal model is the subject's height and mass with Winter's fractions and the literature
strength of SPEC 3.1, never the plant's own segments, parameters or data; on it: the input-gain
prior (free leg, and closed chain with the foot pinned where the recording's COP was), the
reference's inverse dynamics and the stimulation that would produce it
(``fes_mujoco_controllers.protocol.NominalModel``, what every controller factory is given).

``afsmc_paper`` is SPEC 6's law with the paper's values (``paper_config``). ``afsmc``
(``tuned_config``) is the same law with the departures of docs/decisions.md ("AFSMC on this
patient"): an input-gain prior from the nominal model, adaptation rates and a boundary layer
sized to SI units and to the muscles' activation lag, a lead on the command for that lag, and,
when the muscles cannot deliver the command, the achievable command nearest it in the law's own
least-squares metric (box allocation) and an adaptation that learns only what the applied
command leaves unexplained (augmented-error anti-windup).
The controller sees only the joint state and the reference.

On a plant whose foot meets a floor, ``afsmc`` also reads a foot switch (the foot's load, a
number) and is stance-aware (docs/decisions.md, "A controller that can stand"): the load is a
fuzzy input with an unloaded and a loaded membership, the loaded rules start from a closed-chain
input-gain prior (the same nominal model with the foot pinned where the recording's COP was),
the regularisation and the lower bound of G are in SI (eps0 a fraction of the prior's largest
singular value, squared; delta0 its smallest), and the law feeds back, corrects and adapts on
the controllable part of the sliding surface only (``stance_aware``).

``pid`` is the classical baseline: a PID per joint placed on the nominal model's poles
(``pid_config``), with the feed-forward of the reference from the same nominal model.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fes_mujoco.gait.readers import STANCE_THRESHOLD_N
from fes_mujoco.gait.reference import R_GRF_Z, R_HIP, R_HIP_D, R_KNEE, R_KNEE_D
from fes_mujoco.patient import dynamics
from fes_mujoco.patient.model import leg_geometry
from fes_mujoco.patient.muscles import TAU_ACT, TAU_DEACT, muscle_parameters, torque_angle
from fes_mujoco.patient.subject import Subject
from fes_mujoco.sim.plants import Plant
from fes_mujoco.sim.scenarios import reference_loads, reference_torques, required_activation
from fes_mujoco_controllers.afsmc import AfsmcConfig
from fes_mujoco_controllers.fuzzy import FuzzyPartition
from fes_mujoco_controllers.pid import PidConfig
from fes_mujoco_controllers.protocol import NominalModel

MEMBERSHIPS = 3  # Gaussian memberships per state input
PARTITION_MARGIN = 0.2  # of the reference's range, on each side
# Departures from the paper's values (why: docs/decisions.md); the boundary layer follows
# from the gains by Slotine's balance condition (see boundary_layer)
# the stimulator (issue 24): beyond half scale the command rises at most 60/s (half to full
# scale in 8.3 ms) and a burst that reaches full scale lasts at least 21 ms beyond half scale,
# so none is SPEC 13's spike (shorter than 20 ms); falls are free (docs/decisions.md)
STIM_RAMP = dict(stim_rate_limit=60.0, stim_ramp_from=0.5, stim_min_burst_s=0.021)
AFSMC_TUNED = dict(eta_f=3e5, eta_g=1e3, lead_s=0.05, allocation="box",
                   antiwindup="augmented", **STIM_RAMP)

# stance-aware afsmc (plants with a foot on a floor): the regularisation as a fraction of the
# input-gain prior's largest singular value, and the load memberships' width as a fraction of
# the loaded membership's centre (docs/decisions.md)
EPS0_FRACTION = 0.02
LOAD_WIDTH_FRACTION = 0.125
STANCE_ETA_F = 1e5  # 1/s²: F's adaptation rate with a foot on the floor (docs/decisions.md)
# with a foot on the floor the adaptation holds while the command is not achievable: the
# augmented error, replayed_grf's, lost contact/time_varying seed 0 (docs/decisions.md)
STANCE_ANTIWINDUP = "freeze"
# on a plant whose loads come from the body (the biped): the loaded membership's centre as a
# fraction of the reference's mean stance load, so the memberships cross at 1/16 of it (0.05
# BW on the shipped subject) instead of at half of it; the trailing foot is still on the floor
# (a closed chain) while double support takes its load from 0.4 BW to 0 (docs/decisions.md,
# "The biped's first swing")
BODY_LOAD_CENTRE_FRACTION = 0.125
FEEDFORWARD_EVERY = 5  # physics steps between samples of the nominal feed-forward over a stride
# the PID's error dynamics on the nominal model (docs/decisions.md, "PID baseline")
PID_OMEGA = 80.0  # rad/s, natural frequency
PID_DAMPING = 5.0  # damping ratio (the derivative is also the lead for the activation lag)
PID_INTEGRAL_CORNER = 0.1  # the integral's corner as a fraction of PID_OMEGA


def boundary_layer(config: AfsmcConfig) -> float:
    """phi (rad/s) such that inside the layer the sliding variable decays at lambda:
    K0 + K1/phi = lambda (Slotine & Li's balance condition, K0's linear term counted)."""
    if not config.lam > config.k0:
        raise ValueError(f"the boundary layer needs lambda > K0, got {config.lam} and "
                         f"{config.k0}")
    return config.k1 / (config.lam - config.k0)


def nominal_subject(subject: Subject) -> Subject:
    """The subject as the controller may know it: height, mass and FES strength only."""
    return Subject(mass_kg=subject.mass_kg, height_m=subject.height_m,
                   fes_strength=subject.fes_strength, name=f"{subject.name} (nominal)")


def _strength(p, qk: float, qh: float) -> np.ndarray:
    """diag(mean of flexor and extensor torque-angle at u = 1) at the angles, N·m."""
    return np.diag([0.5 * (torque_angle(j.flexor_c, x) + torque_angle(j.extensor_c, x))
                    for j, x in ((p.knee, qk), (p.hip, qh))])


def _strengths(p, qk: np.ndarray, qh: np.ndarray) -> np.ndarray:
    """(n, 2, 2) ``_strength(p, qk[i], qh[i])`` at n samples at once (``torque_angle``'s
    polynomial and its clamp at zero, element by element: the same floats)."""
    out = np.zeros((len(qk), 2, 2))
    for i, (j, x) in enumerate(((p.knee, qk), (p.hip, qh))):
        fl, ex = (c[0] * x * x + c[1] * x + c[2] for c in (j.flexor_c, j.extensor_c))
        # max(0.0, v) as torque_angle takes it: v where v > 0, else 0.0 (nan too)
        out[:, i, i] = 0.5 * (np.where(fl > 0.0, fl, 0.0) + np.where(ex > 0.0, ex, 0.0))
    return out


def _nominal(plant: Plant):
    """(subject, geometry, muscle parameters) of the plant's nominal anthropometric model:
    the subject's height and mass with Winter's fractions and SPEC 3.1's literature muscles."""
    nominal = nominal_subject(plant.subject)
    return nominal, leg_geometry(nominal), muscle_parameters(
        nominal.mass_kg, nominal.height_m, nominal.fes_strength)


def _stride(plant: Plant):
    """(the plant's reference table, its steps per stride), the stride sampled."""
    ref, n = plant.ref, plant.ref.stride_steps
    ref.ensure(n)
    return ref, n


def input_gain_prior(plant: Plant, samples: int = 100) -> np.ndarray:
    """Nominal G (2x2, rad/s² per unit u): M(q)^-1 diag(mean flexor/extensor peak torque)
    averaged over one reference stride, on the nominal anthropometric model."""
    _, geometry, p = _nominal(plant)
    ref, n = _stride(plant)
    idx = np.linspace(0, n - 1, samples).astype(int)
    table = ref.matrix()
    qk, qh = table[R_KNEE, idx], table[R_HIP, idx]
    # every sample's solve at once (LAPACK's, per sample: the same floats as one at a time),
    # summed in the samples' order as before
    gains = np.linalg.solve(dynamics.mass_matrices(geometry, np.stack([qk, qh], axis=1)),
                            _strengths(p, qk, qh))
    g = np.zeros((2, 2))
    for x in gains:
        g += x
    return g / len(idx)


def closed_chain_gain(geometry, body_mass: float, q, contact, strength) -> np.ndarray:
    """G (2x2, rad/s² per unit u) of the leg in stance: joint accelerations (knee, hip) per
    unit stimulation when the foot is pinned at ``contact`` (x, z from the hip, m; a point of
    the shank and foot, which the orthosis holds together), the hip moves only vertically and
    the body's mass rides on it. Coordinates (hip height, knee, hip); Lagrange's constrained
    dynamics q'' = P M^-1 B u with P = I - M^-1 J^T (J M^-1 J^T)^-1 J."""
    qk, qh = q
    a, b = qh, qh - qk  # thigh and shank angles from the downward vertical
    g = geometry
    m = np.zeros((3, 3))
    m[0, 0] = body_mass
    m[0, 1] = m[1, 0] = -g.shank_mass * g.shank_com * np.sin(b)  # d(leg COM height)/d knee
    m[0, 2] = m[2, 0] = (g.thigh_mass * g.thigh_com + g.shank_mass * g.thigh_length) * np.sin(
        a) + g.shank_mass * g.shank_com * np.sin(b)
    m[1:, 1:] = dynamics.mass_matrix(g, q)
    knee = g.thigh_length * np.array([np.sin(a), -np.cos(a)])
    c = np.asarray(contact, dtype=float)
    # contact velocity: hip height, knee flexion (about the knee), hip flexion (about the hip)
    j = np.array([[0.0, (c - knee)[1], -c[1]], [1.0, -(c - knee)[0], c[0]]])
    mi = np.linalg.inv(m)
    p = np.eye(3) - mi @ j.T @ np.linalg.solve(j @ mi @ j.T, j)
    bmat = np.zeros((3, 2))
    bmat[1:, :] = strength
    return (p @ mi @ bmat)[1:, :]


def closed_chain_gains(geometry, body_mass: float, q: np.ndarray, contact: np.ndarray,
                       strength: np.ndarray) -> np.ndarray:
    """(n, 2, 2) ``closed_chain_gain`` at n samples at once (q, contact (n, 2), strength
    (n, 2, 2)): the same operations element by element and the same LAPACK and BLAS calls per
    sample (numpy's stacked inv, solve and matmul), the same floats."""
    n = len(q)
    qk, qh = q[:, 0], q[:, 1]
    a, b = qh, qh - qk
    g = geometry
    m = np.zeros((n, 3, 3))
    m[:, 0, 0] = body_mass
    m[:, 0, 1] = m[:, 1, 0] = -g.shank_mass * g.shank_com * np.sin(b)
    m[:, 0, 2] = m[:, 2, 0] = (g.thigh_mass * g.thigh_com + g.shank_mass * g.thigh_length
                               ) * np.sin(a) + g.shank_mass * g.shank_com * np.sin(b)
    m[:, 1:, 1:] = dynamics.mass_matrices(g, q)
    kx, kz = g.thigh_length * np.sin(a), g.thigh_length * -np.cos(a)
    cx, cz = contact[:, 0], contact[:, 1]
    j = np.zeros((n, 2, 3))
    j[:, 0, 1], j[:, 0, 2] = cz - kz, -cz
    j[:, 1, 0], j[:, 1, 1], j[:, 1, 2] = 1.0, -(cx - kx), cx
    mi = np.linalg.inv(m)
    jt = np.swapaxes(j, 1, 2)
    p = np.eye(3) - mi @ jt @ np.linalg.solve(j @ mi @ jt, j)
    bmat = np.zeros((n, 3, 2))
    bmat[:, 1:, :] = strength
    return (p @ mi @ bmat)[:, 1:, :]


def stance_gain_prior(plant: Plant, samples: int = 100) -> np.ndarray:
    """The closed-chain G averaged over the reference's stance, on the nominal
    anthropometric model: the foot pinned at the recording's COP (on a plant whose loads come
    from the body, ``scenarios.body_load``'s stance and COP), at the nominal sole's height
    below the nominal ankle (nothing of the plant's own foot or floor)."""
    nominal, geometry, p = _nominal(plant)
    ref, n = _stride(plant)
    ks = np.linspace(0, n - 1, samples).astype(int)
    force, point = reference_loads(plant, ks, geometry)
    stance = ~(force[:, 1] < STANCE_THRESHOLD_N)  # the samples a foot is loaded in
    ks, cop = ks[stance], point[stance, 0]
    if not len(ks):
        raise ValueError("the reference has no stance to put a foot on the floor in")
    table = ref.matrix()
    qk, qh = table[R_KNEE, ks], table[R_HIP, ks]
    b = qh - qk
    ankle_z = -geometry.thigh_length * np.cos(qh) - geometry.shank_length * np.cos(b)
    contact = np.stack([cop, ankle_z - geometry.ankle_height], axis=1)
    gains = closed_chain_gains(geometry, nominal.mass_kg, np.stack([qk, qh], axis=1),
                               contact, _strengths(p, qk, qh))
    g = np.zeros((2, 2))
    for x in gains:  # summed in the samples' order
        g += x
    return g / len(ks)


def stance_load(plant: Plant) -> float:
    """Mean vertical GRF of the reference's stance, body weights: the recording's, or on a
    plant whose loads come from the body (``Plant.body_loads``) ``scenarios.body_load``'s
    ((1 - beta) M g shared by the legs over the template's stance: about (1 - beta) / (2 x
    toe_off_phase))."""
    ref, n = _stride(plant)
    if plant.body_loads:
        _, geometry, _ = _nominal(plant)
        fz = reference_loads(plant, np.arange(n), geometry)[0][:, 1]
    else:
        fz = ref.matrix()[R_GRF_Z, :n]
    loads = fz[fz >= STANCE_THRESHOLD_N]  # in order: the mean of the list the loop made
    return float(np.mean(loads)) / plant.subject.weight_n


def loaded_centre(plant: Plant) -> float:
    """Centre of the loaded foot-load membership, body weights: the reference's mean stance
    load (``stance_load``); on a plant whose loads come from the body (``Plant.body_loads``,
    the biped) BODY_LOAD_CENTRE_FRACTION of it, so that the law keeps its closed-chain rules
    until the foot is nearly unloaded (the memberships, equally wide, cross at half the
    centre)."""
    centre = stance_load(plant)
    return BODY_LOAD_CENTRE_FRACTION * centre if plant.body_loads else centre


def stance_adaptation(plant: Plant) -> dict:
    """The adaptation's departures with a foot on the floor (AfsmcConfig fields):
    STANCE_ANTIWINDUP and STANCE_ETA_F on the one-leg plants; none on a plant whose loads come
    from the body (the biped keeps ``AFSMC_TUNED``'s augmented error and eta_f: freezing held
    F's estimate through its first swing's saturated hip, docs/decisions.md)."""
    if plant.body_loads:
        return {}
    return dict(antiwindup=STANCE_ANTIWINDUP, eta_f=STANCE_ETA_F)


def stance_aware(config: AfsmcConfig, plant: Plant) -> AfsmcConfig:
    """``config`` with the foot switch and the stance machinery for this plant (see the module
    docstring): load memberships at 0 and ``loaded_centre``, the loaded rules' closed-chain
    prior, eps0 and delta0 in SI from the free-leg prior, s projected, and
    ``stance_adaptation``."""
    sv = np.linalg.svd(np.asarray(config.g_prior), compute_uv=False)
    centre = loaded_centre(plant)
    loaded = stance_gain_prior(plant)
    return replace(config, load_centres=(0.0, centre), load_width=LOAD_WIDTH_FRACTION * centre,
                   load_scale=1.0 / plant.subject.weight_n,
                   g_prior_loaded=tuple(tuple(float(x) for x in row) for row in loaded),
                   eps0=float((EPS0_FRACTION * sv[0]) ** 2), delta0=float(sv[1]), project=True,
                   allocation="box", **stance_adaptation(plant))


def reference_partition(plant: Plant, n: int = MEMBERSHIPS,
                        margin: float = PARTITION_MARGIN) -> FuzzyPartition:
    """n memberships per state input spread over one stride's reference range plus a margin."""
    ref, k = _stride(plant)
    m = ref.matrix()
    rows = [m[i, :k] for i in (R_KNEE, R_KNEE_D, R_HIP, R_HIP_D)]
    return FuzzyPartition.uniform([_extreme(min, r) for r in rows],
                                  [_extreme(max, r) for r in rows], n, margin)


def _extreme(pick, row: np.ndarray) -> float:
    """``pick(row.tolist())`` (min or max) from numpy's reduction: the same float, but where
    the two could differ (a zero, whose sign Python takes from the first of them, or a nan,
    which Python's comparisons skip) Python's on the list."""
    x = float(row.min() if pick is min else row.max())
    return x if x != 0.0 and x == x else pick(row.tolist())


def paper_config(plant: Plant, g_prior_scale: float = 1.0) -> AfsmcConfig:
    """SPEC 6's law with the paper's values (``g_prior_scale`` has nothing to scale)."""
    return AfsmcConfig(control_dt=plant.config.control_dt)


def tuned_config(plant: Plant, g_prior_scale: float = 1.0) -> AfsmcConfig:
    """The paper's law with this project's departures (docs/decisions.md); ``g_prior_scale``
    multiplies the input-gain prior (sensitivity to a wrong prior)."""
    prior = g_prior_scale * input_gain_prior(plant)
    config = replace(paper_config(plant),
                     g_prior=tuple(tuple(float(x) for x in row) for row in prior), **AFSMC_TUNED)
    config = replace(config, boundary_layer=boundary_layer(config))
    return stance_aware(config, plant) if plant.has_foot else config


def invert_activation(a: np.ndarray, h: float) -> np.ndarray:
    """Stimulation that makes SPEC 3's activation follow the periodic signed activation ``a``
    ((n, joints), flexor +, extensor -, sampled every h s): the rate law solved for u, per
    muscle (rising: the quadratic of the rise branch; falling: u = a + tau_deact a')."""
    m, side = np.abs(a), np.where(a < 0, -1.0, 1.0)
    rate = (np.roll(m, -1, axis=0) - np.roll(m, 1, axis=0)) / (2 * h)
    k1, k0 = 1 / TAU_ACT - 1 / TAU_DEACT, 1 / TAU_DEACT
    b = k0 - k1 * m
    rise = (-b + np.sqrt(b * b + 4 * k1 * np.maximum(k0 * m + rate, 0.0))) / (2 * k1)
    u = np.where(rate > 0, rise, m + TAU_DEACT * rate)
    return side * np.clip(u, 0.0, 1.0)


def nominal_model(plant: Plant) -> NominalModel:
    """The nominal model a controller may use (``fes_mujoco_controllers.protocol.NominalModel``):
    the subject's height and mass with Winter's fractions and SPEC 3.1's literature muscles, the
    reference's inverse dynamics on it and the stimulation that would produce it."""
    nominal, geometry, params = _nominal(plant)
    idx, tau = reference_torques(plant, FEEDFORWARD_EVERY, geometry)
    need = np.minimum(required_activation(plant, geometry, params, FEEDFORWARD_EVERY,
                                          torques=(idx, tau)), 1.0)
    signed = np.column_stack([need[:, 0] - need[:, 1], need[:, 2] - need[:, 3]])
    u = invert_activation(signed, FEEDFORWARD_EVERY * plant.dt)
    h = FEEDFORWARD_EVERY * plant.dt  # the samples' spacing, s (idx = 0, 5, 10, ... steps)
    period = plant.ref.stride_steps * plant.dt

    def along(values):
        """t -> values linearly interpolated, periodic (plain floats: a step's cost); its
        ``many`` the same at an array of times at once (the same floats: each operation
        element by element)."""
        rows = [tuple(r) for r in np.asarray(values, dtype=float).tolist()]
        rows.append(rows[0])  # the stride closes on its first sample
        last = len(rows) - 2
        tail = period - last * h  # the closing interval may be shorter than h
        table = np.array(rows)

        def at(time: float) -> tuple[float, float]:
            x = time % period
            i = min(int(x / h), last)
            w = (x - i * h) / (h if i < last else tail)
            a, b = rows[i], rows[i + 1]
            return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]))

        def many(times) -> np.ndarray:
            """(n, 2) ``at`` at each of ``times`` (s, >= 0)."""
            x = np.mod(np.asarray(times, dtype=float), period)
            i = (x / h).astype(np.int64)  # int(): toward zero, x >= 0
            i = np.where(last < i, last, i)
            w = (x - i * h) / np.where(i < last, h, tail)
            a, b = table[i], table[i + 1]
            return a + w[:, None] * (b - a)

        at.many = many
        return at

    g = input_gain_prior(plant)
    return NominalModel(mass_kg=nominal.mass_kg, height_m=nominal.height_m,
                        input_gain=tuple(tuple(float(x) for x in row) for row in g),
                        torque=along(tau), feedforward=along(u))


def pid_config(plant: Plant, omega: float = PID_OMEGA, damping: float = PID_DAMPING,
               integral_corner: float = PID_INTEGRAL_CORNER, **overrides) -> PidConfig:
    """PID gains per joint by pole placement on the nominal model: each joint taken as
    ``e'' = -G_jj u`` (G the nominal input gain, ``input_gain_prior``), the error dynamics
    given natural frequency ``omega`` and damping ratio ``damping``, and the integral a corner
    ``integral_corner * omega``: ``kp = w²/G``, ``kd = 2 zeta w/G``, ``ki = w² (c w)/G``."""
    g = np.diag(input_gain_prior(plant))
    w, wi = omega, integral_corner * omega
    config = PidConfig(kp=tuple(float(w * w / x) for x in g),
                       ki=tuple(float(w * w * wi / x) for x in g),
                       kd=tuple(float(2 * damping * w / x) for x in g),
                       control_dt=plant.config.control_dt)
    return replace(config, **overrides) if overrides else config
