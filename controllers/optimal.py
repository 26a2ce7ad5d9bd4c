"""Offline optimal stimulation (SPEC 7, after Popović et al. 1999): the paper's baseline.

Multiple shooting with CasADi and IPOPT: per joint a stimulation command u in [-1, 1] held over
each interval (flexor gets max(u, 0), extensor max(-u, 0), as the plants apply it), and the cost
``sum(e_K^2 + e_H^2) + lambda_oc sum(a^2)`` over the interval ends (rad², activations 0..1).
Per interval the stimulation is held; the states are ((x_K, x_H, x_K', x_H', a_1..a_4).
The model is eq 25 with the recorded hip acceleration and GRF (the replayed-GRF plant with
known parameters and no process noise), SPEC 3's muscles and activation dynamics, stepped
exactly as the plants step it (semi-implicit Euler at the physics step, exact zero-order-hold
activations), so playback on the exact model reproduces the optimiser's trajectory.

The optimiser works on the four muscle stimulations in [0, 1] with a relaxed complementarity
(flexor x extensor <= 1e-8 per joint), the smooth equivalent of the plants' split of one signed
command per joint; the played command is flexor minus extensor.
Nothing here knows MuJoCo: the caller passes plain numbers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .layout import OUT, PLAYBACK, Kernel

COMPLEMENTARITY = 1e-8  # flexor x extensor stimulation allowed by the relaxed complementarity
SMOOTHING = 1e-2  # width of the smooth split and activation switch of the warm-start stage


class JointModel(Protocol):
    """One joint's muscles and passive tissue (SPEC 3), SI: what the optimiser reads (the
    plants' ``JointMuscles`` has these fields)."""

    flexor_c: tuple[float, float, float]
    extensor_c: tuple[float, float, float]
    b: tuple[float, float, float, float]
    x0: float
    d: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class LegModel:
    """The double pendulum (eq 25) and its muscles, with known parameters."""

    thigh_mass: float
    thigh_length: float
    thigh_com: float
    thigh_inertia: float
    shank_mass: float
    shank_com: float
    shank_inertia: float
    knee: JointModel
    hip: JointModel
    tau_act: float
    tau_deact: float
    gravity: float
    """Gravitational acceleration, m/s² (the caller's constant: this package imports nothing of
    fes_mujoco)."""


@dataclass(frozen=True)
class OcpInputs:
    """Per interval k (length N) and node (N + 1): what the optimiser tracks and replays."""

    dt: float
    """Interval (stimulation hold), s."""
    physics_dt: float
    """The plant's physics step, s (the optimiser steps the model the same way)."""
    q_ref: np.ndarray
    """(N + 1, 2) reference (knee, hip), rad, at the nodes."""
    hip_acc: np.ndarray
    """(N, S, 2) hip acceleration (x, z), m/s², at each of the S physics steps of each
    interval (the value a plant uses over that step)."""
    grf: np.ndarray
    """(N, S, 2) replayed GRF (x, z), N, at the same steps."""
    point: np.ndarray
    """(N, S, 2) its point of application (x, z) relative to the hip, m."""
    x0: np.ndarray
    """(8,) start: knee, hip, knee', hip', four activations."""


@dataclass
class OcpSolution:
    u: np.ndarray
    """(N, 2) stimulation command per joint in [-1, 1]."""
    x: np.ndarray
    """(N + 1, 8) the optimiser's own trajectory."""
    tracking_cost: float
    """sum of squared errors over the nodes, rad²."""
    activation_cost: float
    """sum of squared activations over the nodes."""
    defect: float
    """Largest continuity violation between shooting intervals."""
    solve_s: float
    iterations: int
    status: str
    variables: int
    constraints: int


def _split(u: np.ndarray) -> np.ndarray:
    """(n, 4) muscle stimulations from (n, 2) joint commands, as the plants split them."""
    u = np.asarray(u, dtype=float)
    return np.column_stack([np.clip(u[:, 0], 0, 1), np.clip(-u[:, 0], 0, 1),
                            np.clip(u[:, 1], 0, 1), np.clip(-u[:, 1], 0, 1)])


def _muscle_terms(ca, j: JointModel, x, xd):
    """(flexor, extensor) torque at full activation (eqs 27-28) and tau_r (eq 30)."""
    fl = ca.fmax(0, j.flexor_c[0] * x * x + j.flexor_c[1] * x + j.flexor_c[2])
    ex = ca.fmax(0, j.extensor_c[0] * x * x + j.extensor_c[1] * x + j.extensor_c[2])
    b1, b2, b3, b4 = j.b
    gf = ca.if_else(xd < (1 - b1) / b2, b1, ca.if_else(xd < 1 / b2, 1 - b2 * xd, 0))
    ge = ca.if_else(xd < -1 / b3, 0, ca.if_else(xd < (b4 - 1) / b3, 1 + b3 * xd, b4))
    d1, d2, d3, d4, d5, d6 = j.d
    tau_r = d1 * (x - j.x0) + d2 * xd + d3 * ca.exp(d4 * x) - d5 * ca.exp(d6 * x)
    return fl * gf, ex * ge, tau_r


def dynamics(model: LegModel):
    """CasADi function f(x (8), s (4) muscle stimulations, p (6): hip acc, GRF, point) -> x'."""
    import casadi as ca

    x = ca.SX.sym("x", 8)
    s = ca.SX.sym("s", 4)
    p = ca.SX.sym("p", 6)
    qk, qh, vk, vh = x[0], x[1], x[2], x[3]
    act = x[4:8]
    g = model
    # eq 25 in absolute angles a (thigh) and b (shank) from the downward vertical
    a, b = qh, qh - qk
    ad, bd = vh, vh - vk
    ms, lt, cs = g.shank_mass, g.thigh_length, g.shank_com
    m11 = g.thigh_inertia + g.thigh_mass * g.thigh_com ** 2 + ms * lt ** 2
    m12 = ms * lt * cs * ca.cos(a - b)
    m22 = g.shank_inertia + ms * cs ** 2
    gx, gz = -p[0], -g.gravity - p[1]
    h = ms * lt * cs * ca.sin(a - b)
    c_a = h * bd ** 2 - (g.thigh_mass * g.thigh_com + ms * lt) * (gx * ca.cos(a) + gz * ca.sin(a))
    c_b = -h * ad ** 2 - ms * cs * (gx * ca.cos(b) + gz * ca.sin(b))
    knee_x, knee_z = lt * ca.sin(a), -lt * ca.cos(a)
    fx, fz = p[2], p[3]
    dx, dz = p[4] - knee_x, p[5] - knee_z
    f_a = fx * (-knee_z) + fz * knee_x
    f_b = fx * (-dz) + fz * dx
    # muscles (eqs 26-28, 30): joint torques (knee, hip), mapped to absolute coordinates
    flk, exk, rk = _muscle_terms(ca, g.knee, qk, vk)
    flh, exh, rh = _muscle_terms(ca, g.hip, qh, vh)
    tau_k = flk * act[0] - exk * act[1] - rk
    tau_h = flh * act[2] - exh * act[3] - rh
    # joint torques (tk, th) in absolute coordinates: T^-T (tk, th) = (tk + th, -tk)
    q_a = tau_h + tau_k
    q_b = -tau_k
    rhs_a = q_a - c_a + f_a
    rhs_b = q_b - c_b + f_b
    det = m11 * m22 - m12 * m12
    add = (m22 * rhs_a - m12 * rhs_b) / det
    bdd = (m11 * rhs_b - m12 * rhs_a) / det
    qkdd, qhdd = add - bdd, add
    da = []
    for i in range(4):
        ui, ai = s[i], act[i]
        rate_up = (ui - ai) * (ui / model.tau_act + (1 - ui) / model.tau_deact)
        da.append(ca.if_else(ui >= ai, rate_up, (ui - ai) / model.tau_deact))
    xdot = ca.vertcat(vk, vh, qkdd, qhdd, *da)
    return ca.Function("f", [x, s, p], [xdot])


def interval_map(model: LegModel, dt: float, physics_dt: float, smooth: bool = False):
    """CasADi function F(x, s (4 muscle stimulations), p (6 per physics step)) -> x after one
    interval, stepped the way the plants step: semi-implicit Euler at ``physics_dt`` with
    torques from the state at each step's start, and the exact zero-order-hold activation
    update (``smooth``: its rise/fall switch blended over SMOOTHING, for the warm start)."""
    import casadi as ca

    f = dynamics(model)
    n = int(round(dt / physics_dt))
    x = ca.SX.sym("x", 8)
    s = ca.SX.sym("s", 4)
    p = ca.SX.sym("p", 6 * n)
    h = physics_dt
    q, v, a = x[0:2], x[2:4], x[4:8]
    for j in range(n):
        xdot = f(ca.vertcat(q, v, a), s, p[6 * j:6 * j + 6])
        v = v + h * xdot[2:4]
        q = q + h * v
        new = []
        for i in range(4):
            rise = s[i] / model.tau_act + (1 - s[i]) / model.tau_deact
            if smooth:
                w = 0.5 * (1 + ca.tanh((s[i] - a[i]) / SMOOTHING))
                k = w * rise + (1 - w) / model.tau_deact
            else:
                k = ca.if_else(s[i] >= a[i], rise, 1 / model.tau_deact)
            new.append(s[i] + (a[i] - s[i]) * ca.exp(-k * h))
        a = ca.vertcat(*new)
    return ca.Function("F", [x, s, p], [ca.vertcat(q, v, a)])


def _smooth_split(ca, u):
    """Smooth (max(u, 0), max(-u, 0)) of width SMOOTHING per joint (warm-start stage)."""
    def pos(v):
        return 0.5 * (v + ca.sqrt(v * v + SMOOTHING ** 2)) - 0.5 * SMOOTHING
    return ca.vertcat(pos(u[0, :]), pos(-u[0, :]), pos(u[1, :]), pos(-u[1, :]))


def _stage(model, inputs, lambda_oc, exact, tol, max_iter, verbose, x_guess, s_guess,
           signs=None, threads=1):
    """One NLP, its intervals evaluated on ``threads`` threads. exact False: smooth
    relaxation; exact True: four stimulations with relaxed complementarity; ``signs`` (n, 2)
    of +-1: one signed command per joint whose sign is fixed per interval, so the plants' split
    is linear and exact."""
    import casadi as ca

    n = len(inputs.hip_acc)
    params = np.concatenate([inputs.hip_acc, inputs.grf, inputs.point], axis=2).reshape(n, -1)
    interval = interval_map(model, inputs.dt, inputs.physics_dt, smooth=not exact)
    step = interval.map(n, "thread", threads) if threads > 1 else interval.map(n, "serial")
    opti = ca.Opti()
    xs = opti.variable(8, n + 1)
    if signs is not None:
        us = opti.variable(2, n)
        pos = ca.DM((signs > 0).T.astype(float))  # (2, n)
        opti.subject_to(opti.bounded(-(1 - pos), us, pos))
        stim = ca.vertcat(pos[0, :] * us[0, :], -(1 - pos[0, :]) * us[0, :],
                          pos[1, :] * us[1, :], -(1 - pos[1, :]) * us[1, :])
        decision = us
    elif exact:
        ss = opti.variable(4, n)  # knee flexor, knee extensor, hip flexor, hip extensor
        opti.subject_to(opti.bounded(0, ss, 1))
        # the plants stimulate one muscle of a pair at a time: complementarity, relaxed
        opti.subject_to(ss[0, :] * ss[1, :] <= COMPLEMENTARITY)
        opti.subject_to(ss[2, :] * ss[3, :] <= COMPLEMENTARITY)
        stim, decision = ss, ss
    else:
        us = opti.variable(2, n)
        opti.subject_to(opti.bounded(-1, us, 1))
        stim, decision = _smooth_split(ca, us), us
    opti.subject_to(xs[:, 0] == inputs.x0)
    opti.subject_to(xs[:, 1:] == step(xs[:, :-1], stim, params.T))
    tracking = ca.sumsqr(xs[0:2, 1:] - inputs.q_ref[1:].T)
    effort = ca.sumsqr(xs[4:8, 1:])
    opti.minimize(tracking + lambda_oc * effort)
    opti.set_initial(xs, x_guess.T)
    if s_guess is not None:
        guess = s_guess if exact and signs is None else np.column_stack(
            [s_guess[:, 0] - s_guess[:, 1], s_guess[:, 2] - s_guess[:, 3]])
        opti.set_initial(decision, guess.T)
    opti.solver("ipopt", {"print_time": False},
                {"tol": tol, "max_iter": max_iter, "print_level": 5 if verbose else 0,
                 "sb": "yes", "mu_strategy": "adaptive"})
    try:
        sol = opti.solve()
        status, get, stats = "solved", sol.value, sol.stats()
    except RuntimeError:
        status, get, stats = "not converged", opti.debug.value, opti.debug.stats()
    x_opt = np.asarray(get(xs)).T
    s_opt = np.asarray(get(stim)).reshape(4, n).T
    return (x_opt, s_opt, float(get(tracking)), float(get(effort)), status,
            int(stats.get("iter_count", -1)), int(opti.nx), int(opti.ng), step, params)


def solve(model: LegModel, inputs: OcpInputs, lambda_oc: float, tol: float = 1e-8,
          max_iter: int = 1500, verbose: bool = False, threads: int = 1) -> OcpSolution:
    """The stimulation minimising tracking error plus lambda_oc times activation.

    Three stages, each started from the last: a smooth relaxation (one signed command per joint
    through a smooth split, the activation switch blended) from the reference; the exact model
    with four stimulations under a relaxed complementarity; and the exact model with one
    command per joint whose sign per interval is the second stage's, so no relaxation is left
    and the played command is the optimiser's own.

    ``threads``: the intervals' dynamics and derivatives evaluated on that many threads
    (CasADi's thread map, no compiler needed). Each interval is computed by the same code
    either way, so the iterates and the solution are the same to the bit
    (tests/test_optimal.py)."""
    n = len(inputs.hip_acc)
    start = time.perf_counter()
    guess = np.zeros((n + 1, 8))
    guess[:, 0:2] = inputs.q_ref
    guess[:, 2:4] = np.gradient(inputs.q_ref, inputs.dt, axis=0)
    guess[:, 4:8] = 0.1
    first = _stage(model, inputs, lambda_oc, False, tol, max_iter, verbose, guess, None,
                   threads=threads)
    second = _stage(model, inputs, lambda_oc, True, tol, max_iter, verbose, first[0], first[1],
                    threads=threads)
    signs = np.where(second[1][:, [0, 2]] >= second[1][:, [1, 3]], 1.0, -1.0)
    x_opt, s_opt, tracking, effort, status, it, nx, ng, step, params = _stage(
        model, inputs, lambda_oc, True, tol, max_iter, verbose, second[0], second[1], signs,
        threads)
    iterations = first[5] + second[5]
    u_opt = np.column_stack([s_opt[:, 0] - s_opt[:, 1], s_opt[:, 2] - s_opt[:, 3]])
    check = np.asarray(step(x_opt[:-1].T, _split(u_opt).T, params.T)).T
    defect = float(np.max(np.abs(check - x_opt[1:])))
    return OcpSolution(u_opt, x_opt, tracking, effort, defect, time.perf_counter() - start,
                       iterations + it, status, nx, ng)


class OpenLoop:
    """Plays a stimulation table open loop: ``step(t, x, ref)`` ignores the state."""

    def __init__(self, u: np.ndarray, dt: float) -> None:
        self.u = np.asarray(u, dtype=float)
        self.dt = dt
        self._rows = [tuple(r) for r in self.u.tolist()]

    def reset(self) -> None:
        pass

    def step(self, t: float, x, ref) -> tuple[float, float]:
        k = min(int(t / self.dt + 1e-9), len(self._rows) - 1)
        return self._rows[k]

    def kernel(self, times) -> Kernel:
        """The table a compiled loop plays (``layout.Kernel``): ``step``'s command at each
        control step's time ``times`` (s)."""
        table = np.array([self.step(float(t), None, None) for t in times],
                         dtype=float).reshape(len(times), 2)
        return Kernel(PLAYBACK, np.zeros(1), np.zeros(1), table, np.zeros((1, 1)),
                      np.zeros((2, 1, 1)), np.zeros(1), np.zeros(OUT.width))
