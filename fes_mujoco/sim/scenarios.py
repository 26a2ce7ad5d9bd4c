"""SPEC 8 scenarios: what changes in the plant, applied once per control step.

All randomness comes from one ``numpy.random.Generator`` seeded by the run's seed.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import butter, lfilter

from fes_mujoco.constants import GRAVITY
from fes_mujoco.patient import dynamics
from fes_mujoco.patient.muscles import (
    FATIGUE_AT,
    JOINT_ROW_LAYOUT,
    ROW,
    MuscleParameters,
    parameter_row,
    parameters_from_row,
    passive_resistance,
    torque_angle,
    torque_velocity_extensor,
    torque_velocity_flexor,
)
from fes_mujoco.patient.subject import FATIGUE_TAU_S
from fes_mujoco.sim.plants import Plant

NOISE_LEVELS = ("paper", "strict", "off")
"""Process-noise levels (SPEC 8): ``paper`` sigma on the white noise, ``strict`` the earlier
reading (filtered SD = sigma), ``off`` none (the optimal-control rows, ablations)."""
NOISE_CUTOFF_HZ = 5.0  # Butterworth low-pass of the process noise (SPEC 8)
NOISE_ORDER = 2  # its order (SPEC 8)
NOISE_FRACTION = 0.2  # sigma as a fraction of the joint's peak reference torque
NOISE_WHITE_DT = 0.001  # s, sample period at which the white noise's sigma is defined
NOISE_WARMUP_S = 2.0  # s of filtered noise dropped before the run (the filter's start-up)
PAPER_DISTURBANCE_NM = 150.0  # N·m, the paper's push (about 2x its subject's peak hip torque)
DISTURBANCE_PEAK_FACTOR = 2.0  # the paper's rule: this times the peak free hip torque
REACH_BLOCK = 128  # pushes tried at once by WindowDemand.reach_limit
DISTURBANCE_REACH_SHARE = 0.10  # most of each window the push may leave out of the muscles' reach
# (start, duration, sign) in strides from heel strike: posterior (extending, -) then anterior
# (flexing, +); the paper's 1.3 s and 3.75 s, each 1.2 s, of its 1.3 s stride (SPEC 8)
DISTURBANCE_WINDOWS = ((1.0, 1.2 / 1.3, -1.0), (2.885, 1.2 / 1.3, 1.0))
VARIATION = 0.8  # time_varying: every c and d within ±80 % of nominal
VARIATION_MAX_HZ = 0.5  # highest frequency in the smooth random variation
FATIGUE_FLOOR = 0.5  # muscle gain tends to 50 %
# FATIGUE_TAU_S (30 s, SPEC 8) is the subject's default: each subject has its fatigue_tau_s


@dataclass(frozen=True)
class ScenarioSpec:
    """One of SPEC 8's scenarios: what it changes in the plant and how long it runs.
    ``make_scenario`` builds every scenario from these flags; nothing branches on a name."""

    name: str
    strides: int
    """Its length in strides (SPEC 8)."""
    quick_strides: int
    """Its length under ``validate --quick``."""
    description: str
    varies_parameters: bool = False
    """Every c and d follows a smooth random variation within ±VARIATION of nominal."""
    fatigue: bool = False
    """The muscles' gain decays to FATIGUE_FLOOR with the subject's fatigue_tau_s (SPEC 8:
    FATIGUE_TAU_S)."""
    pushes: bool = False
    """Hip pushes in DISTURBANCE_WINDOWS at SPEC 8's magnitude rule."""


SCENARIO_SPECS = {s.name: s for s in (
    ScenarioSpec("fixed", 5, 2, "nominal muscles, process noise only"),
    # --quick keeps 5 strides: the second push starts at stride 2.885
    ScenarioSpec("disturbance", 5, 5, "two hip pushes, posterior then anterior",
                 pushes=True),
    ScenarioSpec("time_varying", 5, 2, "every c and d varies within ±80 % of nominal",
                 varies_parameters=True),
    ScenarioSpec("fatigue", 25, 3, "muscle gain decays to 50 % (tau 30 s)", fatigue=True),
)}
SCENARIOS = tuple(SCENARIO_SPECS)
STRIDES = {n: s.strides for n, s in SCENARIO_SPECS.items()}
QUICK_STRIDES = {n: s.quick_strides for n, s in SCENARIO_SPECS.items()}


def scenario_spec(name: str) -> ScenarioSpec:
    """The registered scenario ``name``; ValueError naming the known ones otherwise."""
    try:
        return SCENARIO_SPECS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; expected one of "
                         f"{', '.join(SCENARIOS)}") from None


def body_share(template, t) -> np.ndarray:
    """The share of the body's weight a leg carries at template time(s) t, from the
    template's stance phase alone: 0 in swing, 1 in single support, and over each double
    support (toe_off_phase - 1/2 of the cycle, after heel strike and before toe off) a linear
    hand-over between the legs, so two legs half a stride apart always sum to 1."""
    p = np.mod(np.asarray(t, dtype=float), template.stride_time) / template.stride_time
    to = template.toe_off_phase
    ds = max(to - 0.5, 0.0)
    if ds == 0.0:
        return np.where(p <= to, 1.0, 0.0)
    return np.where(p <= to, np.clip(np.minimum(p, to - p) / ds, 0.0, 1.0), 0.0)


def body_load(plant: Plant, k: int, geometry=None) -> tuple[tuple, tuple]:
    """((fx, fz) N, (x, z) m from the hip) of a load on the foot at physics step k of the
    reference from the body alone, no recorded force (SPEC 4.5): the leg's ``body_share`` of
    the weight the harness leaves, (1 - beta) M g (M the subject's mass), through a centre of
    pressure that rolls at a constant rate from the heel to the toe of ``geometry``'s foot
    (default the plant's) over the stance, the force pointing at the hip (the body's centre
    of mass rides there: an inverted pendulum), on the floor at the recorded hip height
    below the hip."""
    r, g, tpl = plant.ref, geometry or plant.geometry, plant.template
    r.ensure(k)
    t = r.t0 + k * r.dt
    beta = getattr(plant, "body_weight_support", 0.0)
    fz = float(body_share(tpl, t)) * (1.0 - beta) * plant.subject.mass_kg * GRAVITY
    qk, qh = r.knee[k], r.hip[k]
    ankle_x = g.thigh_length * math.sin(qh) + g.shank_length * math.sin(qh - qk)
    p = (t % tpl.stride_time) / tpl.stride_time
    roll = min(p / tpl.toe_off_phase, 1.0)
    x = ankle_x - g.heel + (g.heel + g.toe) * roll
    h = r.hip_z[k]
    fx = -fz * x / h if h > 0 else 0.0
    return (fx, fz), (x, -h)


def body_loads(plant: Plant, ks, geometry=None) -> tuple[np.ndarray, np.ndarray]:
    """((n, 2) (fx, fz) N, (n, 2) (x, z) m from the hip): ``body_load`` at each physics step
    of ``ks`` at once, its operations element by element (numpy's sin is libm's, as
    ``math.sin``; ``min(v, 1.0)`` is ``where(1.0 < v, 1.0, v)``), the same floats."""
    r, g, tpl = plant.ref, geometry or plant.geometry, plant.template
    ks = np.asarray(ks, dtype=np.int64)
    r.ensure(int(ks.max()) if len(ks) else 0)
    t = r.t0 + ks * r.dt
    beta = getattr(plant, "body_weight_support", 0.0)
    fz = body_share(tpl, t) * (1.0 - beta) * plant.subject.mass_kg * GRAVITY
    qk, qh = r.field("knee")[ks], r.field("hip")[ks]
    ankle_x = g.thigh_length * np.sin(qh) + g.shank_length * np.sin(qh - qk)
    p = np.mod(t, tpl.stride_time) / tpl.stride_time
    roll = p / tpl.toe_off_phase
    roll = np.where(1.0 < roll, 1.0, roll)
    x = ankle_x - g.heel + (g.heel + g.toe) * roll
    h = r.field("hip_z")[ks]
    with np.errstate(divide="ignore", invalid="ignore"):
        fx = np.where(h > 0, -fz * x / h, 0.0)
    return np.stack([fx, fz], axis=1), np.stack([x, -h], axis=1)


def reference_loads(plant: Plant, ks, geometry=None) -> tuple[np.ndarray, np.ndarray]:
    """((n, 2) (fx, fz) N, (n, 2) (x, z) m from the hip): ``reference_load`` at each physics
    step of ``ks`` at once (the same floats)."""
    if plant.body_loads:
        return body_loads(plant, ks, geometry)
    r = plant.ref
    ks = np.asarray(ks, dtype=np.intp)
    r.ensure(int(ks.max()) if len(ks) else 0)

    def row(name):
        return r.field(name)[ks]

    return (np.stack([row("grf_x"), row("grf_z")], axis=1),
            np.stack([row("cop_rel"), -row("hip_z")], axis=1))


def reference_load(plant: Plant, k: int, geometry=None) -> tuple[tuple, tuple]:
    """((fx, fz) N, (x, z) m from the hip) of the load on the foot that the reference's
    inverse dynamics assumes at physics step k: the recorded GRF at the recorded COP, or on a
    plant whose loads come from the body (``Plant.body_loads``) ``body_load``'s."""
    if plant.body_loads:
        return body_load(plant, k, geometry)
    r = plant.ref
    r.ensure(k)
    return (r.grf_x[k], r.grf_z[k]), (r.cop_rel[k], -r.hip_z[k])


def inverse_dynamics(plant: Plant, k: int, geometry=None, load=None) -> np.ndarray:
    """(knee, hip) joint torque, N·m, that eq 25 needs at physics step k of the reference (with
    the recorded hip path and the foot's load: ``load`` ((fx, fz), point) or by default
    ``reference_load``'s, the recorded GRF except on a plant whose loads come from the body):
    what the muscles, passive tissue and any push must sum to; on the plant's segments, or
    ``geometry`` (a nominal model's)."""
    r, g = plant.ref, geometry or plant.geometry
    r.ensure(k)
    q, qd = (r.knee[k], r.hip[k]), (r.knee_d[k], r.hip_d[k])
    qdd = np.array([r.knee_dd[k], r.hip_dd[k]])
    hip_acc = (r.hip_ax[k], r.hip_az[k])
    grf, cop = reference_load(plant, k, geometry) if load is None else load
    return (dynamics.mass_matrix(g, q) @ qdd + dynamics.bias(g, q, qd, hip_acc)
            - dynamics.force_torques(g, q, grf, cop))


def inverse_dynamics_at(plant: Plant, ks, geometry=None) -> np.ndarray:
    """(len(ks), 2) ``inverse_dynamics(plant, k, geometry)`` at each physics step k of ``ks``,
    at once (``dynamics.inverse_dynamics_many``: the same floats, bit for bit); the loads
    ``reference_loads``'."""
    r = plant.ref
    ks = np.asarray(ks, dtype=np.intp)
    if not len(ks):
        return np.zeros((0, 2))
    r.ensure(int(ks.max()))

    def rows(*names):
        return np.stack([r.field(name)[ks] for name in names], axis=1)

    force, point = reference_loads(plant, ks, geometry)
    return dynamics.inverse_dynamics_many(
        geometry or plant.geometry, rows("knee", "hip"), rows("knee_d", "hip_d"),
        rows("knee_dd", "hip_dd"), rows("hip_ax", "hip_az"), force, point)


def reference_torques(plant: Plant, every: int = 5, geometry=None,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(step indices, (n, 2) joint torques (knee, hip), N·m) over one stride from inverse
    dynamics of the reference on eq 25, with the recorded hip path and GRF, on the plant's
    segments (or ``geometry``: a nominal model's). On the plant's own segments kept per process
    (``_cached``) under the digest of everything it is computed from, so a body and reference
    seen before (validate's hundreds of runs of one subject) reuse it, bit for bit; each
    caller gets its own copy."""
    n = plant.ref.stride_steps
    plant.ref.ensure(n)
    idx = np.arange(0, n, every)

    def compute():
        return inverse_dynamics_at(plant, idx, geometry)

    if geometry is not None:
        return idx, compute()
    return idx, _cached("torques", _reference_digest(plant, [range(0, n, every)]),
                        compute).copy()


def peak_reference_torques(plant: Plant, torques=None) -> tuple[float, float]:
    """Peak |joint torque| (knee, hip) over one stride from inverse dynamics of the reference
    on eq 25 (with the recorded hip path and GRF), N·m (``torques``: ``reference_torques``'
    answer, when the caller has it)."""
    _, tau = reference_torques(plant) if torques is None else torques
    top = np.abs(tau).max(axis=0)
    return float(top[0]), float(top[1])


SETUP_CACHE = 256  # entries of each setup cache a process keeps (a body's figures: kB each)
_SETUP: dict = {}  # (what, digest) -> value, oldest first
# what inverse_dynamics reads of the reference at a step
_DYNAMICS_FIELDS = ("knee", "hip", "knee_d", "hip_d", "knee_dd", "hip_dd", "hip_ax", "hip_az",
                    "grf_x", "grf_z", "cop_rel", "hip_z")


def _cached(what: str, digest: str, compute):
    """``compute()`` once per process for each (what, digest); SETUP_CACHE entries kept."""
    key = (what, digest)
    if key not in _SETUP:
        _SETUP[key] = compute()
        while len(_SETUP) > SETUP_CACHE:
            _SETUP.pop(next(iter(_SETUP)))
    return _SETUP[key]


def _reference_digest(plant: Plant, steps: list[range], *extra) -> str:
    """The sha256 of what inverse dynamics at the physics steps of the ranges ``steps`` reads
    (the plant's segments by their repr: every field, each float exactly; the reference's
    fields at those steps by their bytes; gravity; on a plant whose loads come from the body,
    what ``body_load`` reads in place of the recorded GRF) and of ``extra`` (by repr)."""
    r = plant.ref
    load = None
    if plant.body_loads:
        tpl = plant.template
        load = (getattr(plant, "body_weight_support", 0.0), plant.subject.mass_kg, r.t0, r.dt,
                tpl.stride_time, tpl.toe_off_phase)
    h = hashlib.sha256(repr((plant.geometry, GRAVITY, steps, load, extra)).encode())
    for name in _DYNAMICS_FIELDS:
        row = r.field(name)  # the same floats as the field's list
        for ks in steps:
            h.update(np.ascontiguousarray(row[ks.start:ks.stop:ks.step], dtype="<f8").tobytes())
    return h.hexdigest()


def _capacity(jm, x: float, xd: float) -> tuple[float, float]:
    """(flexor, extensor) active torque at full activation, N·m, at angle x and velocity xd."""
    return (torque_angle(jm.flexor_c, x) * torque_velocity_flexor(jm.b, xd),
            torque_angle(jm.extensor_c, x) * torque_velocity_extensor(jm.b, xd))


def required_activation(plant: Plant, geometry=None, params: MuscleParameters | None = None,
                        every: int = 5, torques=None) -> np.ndarray:
    """(n, 4) the least activation of each muscle (MUSCLES order) that produces the reference's
    inverse-dynamics torque over one stride, with the passive torque and eqs 27-28 at the
    reference's angle and velocity, one muscle of a pair at a time; > 1 means out of reach.
    On the plant's segments and muscles, or a nominal model's ``geometry`` and ``params``;
    rows at ``reference_torques``' step indices (``torques``: that call's answer, when the
    caller has it already)."""
    idx, tau = torques if torques is not None else reference_torques(plant, every, geometry)
    p, r = params or plant.muscles.params, plant.ref
    idx = np.asarray(idx, dtype=np.intp)
    out = np.zeros((len(idx), 4))
    if not len(idx):
        return out
    r.ensure(int(idx.max()))
    # every sample at once: _capacity's and passive_resistance's operations element by element
    # (numpy's exp is libm's, as math.exp), the same floats as sample by sample
    for j, (jm, name) in enumerate(((p.knee, "knee"), (p.hip, "hip"))):
        x, xd = r.field(name)[idx], r.field(name + "_d")[idx]
        d1, d2, d3, d4, d5, d6 = jm.d
        active = tau[:, j] + (d1 * (x - jm.x0) + d2 * xd + d3 * np.exp(d4 * x)
                              - d5 * np.exp(d6 * x))
        flexor, extensor = _capacities(jm, x, xd)
        pos = active >= 0
        cap = np.where(pos, flexor, extensor)
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.where(cap > 0, np.abs(active) / cap, np.inf)
        out[pos, 2 * j] = share[pos]
        out[~pos, 2 * j + 1] = share[~pos]
    return out


def _capacities(jm, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_capacity`` at arrays of angles and velocities: torque_angle's clamp (``max(0.0,
    v)``: v where v > 0, else 0.0) and torque_velocity_*'s branches as ``where``s, in their
    order; the same floats."""
    def angle(c):
        v = c[0] * x * x + c[1] * x + c[2]
        return np.where(v > 0.0, v, 0.0)

    b1, b2, b3, b4 = jm.b
    flexor = np.where(xd < (1.0 - b1) / b2, b1, np.where(xd < 1.0 / b2, 1.0 - b2 * xd, 0.0))
    extensor = np.where(xd < -1.0 / b3, 0.0, np.where(xd < (b4 - 1.0) / b3, 1.0 + b3 * xd, b4))
    return angle(jm.flexor_c) * flexor, angle(jm.extensor_c) * extensor


def control_times(plant: Plant, n: int) -> np.ndarray:
    """(n,) start time of each control step, s, as the plant keeps time (step index x dt)."""
    # (i x substeps) x dt per step, at once: an int64 times a float is the int made a float
    # times it, as in Python (exact below 2**53), so the same floats as one by one
    return (np.arange(n, dtype=np.int64) * int(plant.n_substeps)) * float(plant.dt)


def disturbance_windows(stride_time: float) -> tuple[tuple[float, float, float], ...]:
    """((start s, end s, sign), ...) of SPEC 8's pushes for a stride of ``stride_time`` s."""
    return tuple((a * stride_time, (a + d) * stride_time, sign)
                 for a, d, sign in DISTURBANCE_WINDOWS)


@dataclass(frozen=True)
class WindowDemand:
    """What the hip muscles must supply along one disturbance window with no push: the active
    torque the reference needs (inverse dynamics plus passive resistance) and what the flexor
    and extensor can give at full activation, per control step of the window (N·m)."""

    sign: float
    """The push's direction: -1 posterior (extending), +1 anterior (flexing)."""
    need: np.ndarray
    flexor: np.ndarray
    extensor: np.ndarray

    def out_of_reach(self, magnitude: float) -> float:
        """Share of the window in which a push of ``magnitude`` N·m leaves the needed active
        torque outside [-extensor, flexor]."""
        need = self.need - self.sign * magnitude
        return float(np.mean((need > self.flexor) | (need < -self.extensor)))

    def reach_limit(self, share: float = DISTURBANCE_REACH_SHARE) -> float:
        """The largest push (N·m, >= 0) leaving the muscles out of reach for at most ``share``
        of the window (0 when even no push does)."""
        # each step is within reach for pushes in a closed interval; the share can only step
        # up past an interval's upper end, so the answer is 0 or one of those ends
        upper = np.where(self.sign < 0, self.flexor - self.need, self.need + self.extensor)
        ends = np.concatenate([[0.0], upper])
        candidates = np.sort(ends[ends >= 0.0])[::-1]
        # out_of_reach of REACH_BLOCK candidates at a time, largest first: the same
        # subtractions and comparisons per element, and a mean of 0s and 1s is exact in any
        # order, so this is the one-by-one scan's answer, bit for bit (test_setup_cache)
        for i in range(0, len(candidates), REACH_BLOCK):
            m = candidates[i:i + REACH_BLOCK]
            need = self.need[None, :] - self.sign * m[:, None]
            shares = np.mean((need > self.flexor) | (need < -self.extensor), axis=1)
            ok = np.flatnonzero(shares <= share)
            if len(ok):
                return float(m[ok[0]])
        return 0.0


def window_demands(plant: Plant) -> list[WindowDemand]:
    """The hip's demand along each of SPEC 8's disturbance windows, at every control step of
    the window (the reference repeats each stride; the windows need not fit the run)."""
    p = plant.muscles.params.hip
    r = plant.ref
    windows = []
    for start, end, sign in disturbance_windows(plant.template.stride_time):
        n_end = int(math.ceil(end / (plant.n_substeps * plant.dt))) + 1
        ks = [int(i * plant.n_substeps) for i in range(n_end)
              if start <= (i * plant.n_substeps) * plant.dt < end]
        r.ensure(ks[-1])
        windows.append((sign, ks))
        # consecutive control steps: one range (checked, as the cache's key reads it so)
        assert ks == list(range(ks[0], ks[-1] + 1, plant.n_substeps))

    def compute():
        out = []
        for sign, ks in windows:
            need, fl, ex = [], [], []
            hip = inverse_dynamics_at(plant, ks)[:, 1].tolist()
            for k, tau in zip(ks, hip, strict=True):
                x, xd = r.hip[k], r.hip_d[k]
                need.append(tau + passive_resistance(p, x, xd))
                f, e = _capacity(p, x, xd)
                fl.append(f)
                ex.append(e)
            out.append(WindowDemand(sign, np.array(need), np.array(fl), np.array(ex)))
        return out

    # kept per process (``_cached``) under the digest of what it reads: the windows' steps,
    # the hip muscles' parameters and what inverse dynamics reads there
    steps = [range(ks[0], ks[-1] + 1, plant.n_substeps) for _, ks in windows]
    kept = _cached("window_demands", _reference_digest(
        plant, steps, p, [sign for sign, _ in windows]), compute)
    return [WindowDemand(w.sign, w.need.copy(), w.flexor.copy(), w.extensor.copy())
            for w in kept]  # copies: the caller's to change


@dataclass(frozen=True)
class DisturbanceRule:
    """SPEC 8's magnitude: the smaller of the paper's rule (twice the peak free hip torque) and
    the largest push that leaves the hip muscles out of reach for at most 10 % of each window."""

    paper_nm: float
    """DISTURBANCE_PEAK_FACTOR x peak |hip torque| of the disturbance-free reference, N·m."""
    reach_nm: float
    """The largest constant push within reach for all but DISTURBANCE_REACH_SHARE of every
    window, N·m."""

    @property
    def magnitude_nm(self) -> float:
        return min(self.paper_nm, self.reach_nm)

    @property
    def applied(self) -> str:
        """Which bound set the magnitude."""
        return "2x peak hip torque" if self.paper_nm <= self.reach_nm else "muscle reach"


def disturbance_rule(plant: Plant, demands: list[WindowDemand] | None = None,
                     peak: tuple[float, float] | None = None) -> DisturbanceRule:
    """SPEC 8's disturbance magnitude for this plant's subject and reference (``demands``,
    ``peak``: ``window_demands`` and ``peak_reference_torques`` when the caller has them)."""
    demands = window_demands(plant) if demands is None else demands
    peak = peak_reference_torques(plant) if peak is None else peak
    reach = min(w.reach_limit() for w in demands)
    return DisturbanceRule(DISTURBANCE_PEAK_FACTOR * peak[1], reach)


def demand_along_run(plant: Plant, scenario: Scenario, every: int = 5,
                     ) -> tuple[float, tuple[float, float]]:
    """What the scenario asks of the muscles along the reference, at every ``every``-th control
    step, with the muscles' parameters of that step (inverse dynamics plus passive resistance
    minus the push, no noise): (the least ATMA, %: mean over the run of the four activations that
    produce it, one muscle of a pair at a time, each at most 1; the share of the run (knee, hip)
    in which the joint's own muscles at full activation cannot produce it: there the joint
    tracks only if the other joint's muscles help it through the segments' coupling)."""
    rows, r = scenario.muscle_rows, plant.ref
    out, act = np.zeros(2), 0.0
    steps = range(0, len(scenario.external), every)
    for i in steps:
        k = int(i * plant.n_substeps)
        p = scenario.nominal if rows is None else parameters_from_row(
            rows[i], scenario.nominal.tau_act, scenario.nominal.tau_deact)
        r.ensure(k)
        tau = inverse_dynamics(plant, k)
        push = scenario.disturbance((i * plant.n_substeps) * plant.dt)
        for j, (jm, x, xd) in enumerate(((p.knee, r.knee[k], r.knee_d[k]),
                                         (p.hip, r.hip[k], r.hip_d[k]))):
            need = tau[j] + passive_resistance(jm, x, xd) - (push if j == 1 else 0.0)
            flexor, extensor = _capacity(jm, x, xd)
            cap = flexor * p.fatigue[2 * j] if need >= 0 else extensor * p.fatigue[2 * j + 1]
            share = abs(need) / cap if cap > 0 else math.inf
            out[j] += share > 1.0
            act += min(share, 1.0)
    n = len(steps)
    return float(100 * act / (4 * n)), (float(out[0] / n), float(out[1] / n))


@functools.lru_cache(maxsize=8)
def _noise_filter(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the process noise's Butterworth low-pass at a control period ``dt`` (once per
    process and period; read-only)."""
    b, a = butter(NOISE_ORDER, NOISE_CUTOFF_HZ, fs=1.0 / dt)
    b.flags.writeable = a.flags.writeable = False
    return b, a


def process_noise(rng: np.random.Generator, n: int, dt: float, peak: tuple[float, float],
                  level: str = "paper") -> tuple[np.ndarray, np.ndarray]:
    """((n, 2) process-noise torque (knee, hip), N·m; (2,) the white noise's SD, N·m): white
    noise drawn per control step through a NOISE_ORDER Butterworth low-pass at NOISE_CUTOFF_HZ.

    ``paper``: the white SD is NOISE_FRACTION x ``peak`` at a NOISE_WHITE_DT sample period,
    scaled by sqrt(NOISE_WHITE_DT / dt) at another one, so the filtered noise keeps its spectrum
    (about a tenth of the white SD). ``strict``: the filtered noise rescaled to that SD (the
    earlier reading). ``off``: zeros (the random numbers are still drawn, so what follows them
    in the stream is the same)."""
    if level not in NOISE_LEVELS:
        raise ValueError(f"unknown noise level {level!r}; expected one of "
                         f"{', '.join(NOISE_LEVELS)}")
    sigma = NOISE_FRACTION * np.asarray(peak, dtype=float)
    b, a = _noise_filter(dt)
    warmup = int(round(NOISE_WARMUP_S / dt))
    white = rng.standard_normal((n + warmup, 2))
    if level == "off":
        return np.zeros((n, 2)), np.zeros(2)
    if level == "strict":
        out = lfilter(b, a, white, axis=0)[warmup:]
        scale = sigma / out.std(axis=0)
        return out * scale, scale
    white_sd = sigma * math.sqrt(NOISE_WHITE_DT / dt)
    return lfilter(b, a, white * white_sd, axis=0)[warmup:], white_sd


def smooth_variation(rng: np.random.Generator, t: np.ndarray, count: int) -> np.ndarray:
    """(len(t), count) smooth random signals within [-1, 1] (sums of slow sinusoids)."""
    freqs = rng.uniform(0.05, VARIATION_MAX_HZ, size=(count, 4))
    phases = rng.uniform(0, 2 * math.pi, size=(count, 4))
    amps = rng.uniform(0.5, 1.0, size=(count, 4))
    x = np.einsum("ck,tck->tc", amps, np.sin(2 * math.pi * freqs[None] * t[:, None, None]
                                            + phases[None]))
    return x / amps.sum(axis=1)  # |x| <= 1


@dataclass
class Scenario:
    """Per-control-step changes to a plant, as a schedule built once by ``make_scenario``:
    ``apply`` sets step i's row on the plant, and the compiled loop reads the same arrays."""

    name: str
    noise: np.ndarray
    """(n, 2) process noise torque, N·m."""
    nominal: MuscleParameters
    variation: np.ndarray | None = None
    """(n, 24) time_varying factors in [-1, 1]: per joint (knee, hip) its 3 + 3 c's and 6 d's."""
    fatigue: bool = False
    fatigue_tau_s: float = FATIGUE_TAU_S
    """The fatigue's time constant, s (the subject's)."""
    external: np.ndarray | None = None
    """(n, 2) joint torque added to the plant (knee, hip), N·m: noise plus disturbance."""
    muscle_rows: np.ndarray | None = None
    """(n, ROW_SIZE) muscle parameter row per step (time_varying, fatigue); None: nominal."""
    noise_level: str = "paper"
    """One of NOISE_LEVELS."""
    noise_white_sd: tuple[float, float] = (0.0, 0.0)
    """SD of the white noise before the filter (knee, hip), N·m."""
    disturbance_nm: float = 0.0
    """Magnitude of the hip pushes, N·m (0 outside ``disturbance``)."""
    windows: tuple[tuple[float, float, float], ...] = ()
    """(start s, end s, sign) of each push (empty outside ``disturbance``)."""
    rule: DisturbanceRule | None = None
    """SPEC 8's magnitude rule for this plant (``disturbance`` only)."""
    out_of_reach: tuple[float, ...] = ()
    """Share of each window in which the push leaves the hip muscles out of reach."""
    reference_torques: tuple[np.ndarray, np.ndarray] | None = None
    """``reference_torques(plant)`` as make_scenario computed it: (physics-step indices over
    one stride, (m, 2) inverse-dynamics torques (knee, hip), N·m), for the reach metric
    (``evaluation.reach``)."""

    @property
    def noise_filtered_sd(self) -> tuple[float, float]:
        """SD of this run's process noise (knee, hip), N·m."""
        sd = self.noise.std(axis=0) if len(self.noise) else np.zeros(2)
        return float(sd[0]), float(sd[1])

    def disturbance(self, t: float) -> float:
        """Hip disturbance torque at t, N·m (flexion positive)."""
        return sum(sign * self.disturbance_nm for start, end, sign in self.windows
                   if start <= t < end)

    def info(self) -> dict:
        """What this scenario applied, for the result (SI: N·m, s)."""
        out = {"name": self.name, "noise_level": self.noise_level,
               "noise_white_sd_nm": [float(x) for x in self.noise_white_sd],
               "noise_filtered_sd_nm": list(self.noise_filtered_sd)}
        if self.rule is not None:
            out["disturbance"] = {
                "magnitude_nm": self.disturbance_nm,
                "rule_nm": self.rule.magnitude_nm, "rule_applied": self.rule.applied,
                "paper_rule_nm": self.rule.paper_nm, "reach_limit_nm": self.rule.reach_nm,
                "windows_s": [list(w) for w in self.windows],
                "out_of_reach_share": list(self.out_of_reach)}
        return out

    def schedule(self, times, h: float) -> None:
        """Fill ``external`` and ``muscle_rows`` for control steps at ``times`` (s), physics
        step h (s)."""
        ext = self.noise.copy()
        if self.windows:  # (without pushes, adding zeros would change nothing but the time)
            ext[:, 1] += [self.disturbance(t) for t in times]
        self.external = ext
        if self.variation is None and not self.fatigue:
            self.muscle_rows = None
            return
        rows = np.tile(np.array(parameter_row(self.nominal, h)), (len(times), 1))
        if self.variation is not None:
            f = 1.0 + VARIATION * self.variation
            for j, joint in enumerate(("knee", "hip")):  # per joint its c's (6), d's (6)
                o = getattr(ROW.at, joint)
                for block, at in (("flexor_c", 0), ("extensor_c", 3), ("d", 6)):
                    c = o + getattr(JOINT_ROW_LAYOUT.at, block)
                    w = JOINT_ROW_LAYOUT.widths[block]
                    rows[:, c:c + w] *= f[:, 12 * j + at:12 * j + at + w]
        if self.fatigue:
            gain = [FATIGUE_FLOOR + (1 - FATIGUE_FLOOR) * math.exp(-t / self.fatigue_tau_s)
                    for t in times]
            rows[:, FATIGUE_AT:FATIGUE_AT + 4] = np.asarray(gain)[:, None]
        self.muscle_rows = rows

    def apply(self, plant: Plant, i: int) -> None:
        """Set the plant for control step i."""
        e = self.external[i]
        plant.external_torque = [float(e[0]), float(e[1])]
        if self.muscle_rows is not None:
            plant.muscles.set_row(self.muscle_rows[i])
        elif i == 0:
            plant.muscles.set_parameters(self.nominal)


def make_scenario(name: str, plant: Plant, seed, strides: int | None = None,
                  noise: str = "paper", disturbance_nm: float | None = None,
                  pushes: bool = True) -> tuple[Scenario, int]:
    """The scenario and its number of control steps for this plant (a one-leg plant or one
    leg's ``LegView``). ``seed``: the generator's seed (an int, or a tuple of them: a leg's
    own stream); ``noise``: one of NOISE_LEVELS; ``disturbance_nm``: the push
    (``disturbance`` only; None = SPEC 8's rule); ``pushes`` False: the scenario without its
    pushes (a leg that is not pushed)."""
    spec = scenario_spec(name)
    strides = spec.strides if strides is None else strides
    if not (isinstance(strides, int) and strides >= 1):
        raise ValueError(f"strides must be a whole number >= 1, got {strides!r}")
    if disturbance_nm is not None and not (math.isfinite(disturbance_nm)
                                           and disturbance_nm >= 0):
        raise ValueError(f"disturbance magnitude must be >= 0 N·m, got {disturbance_nm!r}")
    dt = plant.config.control_dt
    n = int(round(strides * plant.template.stride_time / dt))
    rng = np.random.default_rng(seed)
    torques = reference_torques(plant)
    peak = peak_reference_torques(plant, torques)
    torque, white_sd = process_noise(rng, n, dt, peak, noise)
    variation = smooth_variation(rng, np.arange(n) * dt, 24) if spec.varies_parameters else None
    scenario = Scenario(name, torque, plant.muscles.params, variation, spec.fatigue,
                        fatigue_tau_s=plant.subject.fatigue_tau_s, noise_level=noise,
                        noise_white_sd=(float(white_sd[0]), float(white_sd[1])),
                        reference_torques=torques)
    if spec.pushes and pushes:
        demands = window_demands(plant)
        rule = scenario.rule = disturbance_rule(plant, demands, peak)
        scenario.disturbance_nm = rule.magnitude_nm if disturbance_nm is None else \
            float(disturbance_nm)
        scenario.windows = disturbance_windows(plant.template.stride_time)
        scenario.out_of_reach = tuple(w.out_of_reach(scenario.disturbance_nm) for w in demands)
    # step i starts at physics step i * substeps, at the time the plant itself keeps
    scenario.schedule(control_times(plant, n), plant.dt)
    return scenario, n


PUSHED_LEG = 0  # the leg SPEC 8's pushes act on, on a plant of several legs (the right)


class LegScenarios(tuple):
    """One ``Scenario`` per leg of a plant of several (what ``run_closed_loop`` and
    ``Plant.loop_arrays`` take), read as the run's scenario by what describes a run: its name,
    noise level, pushes and windows are the pushed leg's, ``info`` every leg's."""

    @property
    def first(self) -> Scenario:
        return self[PUSHED_LEG]

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self[PUSHED_LEG], name)

    def info(self) -> dict:
        out = self.first.info()
        out["legs"] = [sc.info() for sc in self]
        out["pushed_leg"] = PUSHED_LEG
        return out

    def light(self) -> LegScenarios:
        """The same without the per-step arrays (what a worker sends back)."""
        return LegScenarios(replace(sc, noise=sc.noise[:0], variation=None, external=None,
                                    muscle_rows=None) for sc in self)


def leg_seed(seed: int, leg: int):
    """The seed of a leg's own random stream: the run's seed on the first leg (so it is the
    one-leg scenario of that seed), (seed, leg) on the others."""
    return seed if leg == 0 else (seed, leg)


def plant_scenario(name: str, plant: Plant, seed: int, strides: int | None = None,
                   noise: str = "paper", disturbance_nm: float | None = None):
    """A run's scenario on any plant: ``make_scenario``'s on one leg, ``make_leg_scenarios``'
    (one per leg) on more; with its control steps."""
    make = make_leg_scenarios if plant.legs > 1 else make_scenario
    return make(name, plant, seed, strides, noise, disturbance_nm)


def make_leg_scenarios(name: str, plant: Plant, seed: int, strides: int | None = None,
                       noise: str = "paper", disturbance_nm: float | None = None,
                       ) -> tuple[LegScenarios, int]:
    """Each leg's scenario on a plant of several legs (``plant.leg_views()``): the first leg's
    is ``make_scenario``'s of ``seed``, each other leg's from its own stream
    (``leg_seed``); the pushes act on PUSHED_LEG only, the other legs' noise, parameter
    variation and fatigue as their own."""
    out, n = [], 0
    for leg, view in enumerate(plant.leg_views()):
        sc, n = make_scenario(name, view, leg_seed(seed, leg), strides, noise, disturbance_nm,
                              pushes=leg == PUSHED_LEG)
        out.append(sc)
    return LegScenarios(out), n
