"""Eq 25 in closed form: the leg as a double pendulum hung from a moving hip (test oracle).

Joint coordinates q = (x_K, x_H) (knee flexion, hip flexion; the pelvis does not rotate). The
absolute thigh and shank angles from the downward vertical (+ = forward) are a = x_H and
b = x_H - x_K, so q maps to (a, b) by T = [[0, 1], [-1, 1]]. The moving hip enters as an
effective gravity g_eff = g - a_hip, exact for a translating hanging point.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from fes_mujoco.constants import GRAVITY
from fes_mujoco.patient.model import JointStops, LegGeometry

T_ABS = np.array([[0.0, 1.0], [-1.0, 1.0]])  # (a, b) = T_ABS @ (x_K, x_H)
MJ_MINIMP, MJ_MAXIMP = 0.0001, 0.9999  # MuJoCo's clamp of a constraint's impedance
MJ_MINVAL = 1e-15  # MuJoCo's floor under a constraint's regulariser


def mass_matrix(g: LegGeometry, q) -> np.ndarray:
    """M(q) in joint coordinates, kg·m²."""
    a, b = q[1], q[1] - q[0]
    ms, lt, cs = g.shank_mass, g.thigh_length, g.shank_com
    m11 = g.thigh_inertia + g.thigh_mass * g.thigh_com ** 2 + ms * lt ** 2
    m12 = ms * lt * cs * np.cos(a - b)
    m22 = g.shank_inertia + ms * cs ** 2
    m_abs = np.array([[m11, m12], [m12, m22]])
    return T_ABS.T @ m_abs @ T_ABS


def bias(g: LegGeometry, q, qd, hip_acc=(0.0, 0.0)) -> np.ndarray:
    """C(q, q') q' + G(q) in joint coordinates (N·m), with the hip's acceleration (x, z)."""
    a, b = q[1], q[1] - q[0]
    ad, bd = qd[1], qd[1] - qd[0]
    ms, lt, cs = g.shank_mass, g.thigh_length, g.shank_com
    gx, gz = -hip_acc[0], -GRAVITY - hip_acc[1]
    h = ms * lt * cs * np.sin(a - b)
    coriolis = np.array([h * bd ** 2, -h * ad ** 2])
    gravity = np.array([
        -(g.thigh_mass * g.thigh_com + ms * lt) * (gx * np.cos(a) + gz * np.sin(a)),
        -ms * cs * (gx * np.cos(b) + gz * np.sin(b)),
    ])
    return T_ABS.T @ (coriolis + gravity)


def force_torques(g: LegGeometry, q, force, point) -> np.ndarray:
    """Joint torques (N·m) of a force (x, z) at a point (x, z, relative to the hip) on the shank
    or the foot welded to it."""
    a = q[1]
    knee = g.thigh_length * np.array([np.sin(a), -np.cos(a)])
    d = np.asarray(point, dtype=float) - knee
    fx, fz = force
    q_abs = np.array([fx * (-knee[1]) + fz * knee[0], fx * (-d[1]) + fz * d[0]])
    return T_ABS.T @ q_abs


def mass_matrices(g: LegGeometry, q: np.ndarray) -> np.ndarray:
    """(n, 2, 2) ``mass_matrix(g, q)`` at n samples q ((n, 2): knee, hip) at once: the same
    operations element by element, the same floats bit for bit."""
    a, b = q[:, 1], q[:, 1] - q[:, 0]
    ms, lt, cs = g.shank_mass, g.thigh_length, g.shank_com
    m_abs = np.empty((len(q), 2, 2))
    m_abs[:, 0, 0] = g.thigh_inertia + g.thigh_mass * g.thigh_com ** 2 + ms * lt ** 2
    m_abs[:, 0, 1] = m_abs[:, 1, 0] = ms * lt * cs * np.cos(a - b)
    m_abs[:, 1, 1] = g.shank_inertia + ms * cs ** 2
    return T_ABS.T @ m_abs @ T_ABS


def inverse_dynamics_many(g: LegGeometry, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                          hip_acc: np.ndarray, force: np.ndarray,
                          point: np.ndarray) -> np.ndarray:
    """(n, 2) joint torques (knee, hip), N·m, of ``mass_matrix(g, q) @ qdd + bias(g, q, qd,
    hip_acc) - force_torques(g, q, force, point)`` at n samples at once (each argument (n, 2)).

    The same floating-point operations as the scalar functions, element by element and in the
    same order, so the same floats bit for bit (tests/test_setup_cache.py): the 2x2 products
    go through numpy's stacked matmul (the BLAS call the scalar code makes, per sample; a
    written-out sum could round differently where BLAS fuses a multiply-add), and the squares
    of velocities through ``np.power`` with an array exponent (libm's pow, as Python's ``**``
    on a float; numpy's ``x ** 2`` is ``x * x``, which can differ in the last bit)."""
    n = len(q)
    a, b = q[:, 1], q[:, 1] - q[:, 0]
    ms, lt, cs = g.shank_mass, g.thigh_length, g.shank_com
    inertial = (mass_matrices(g, q) @ qdd[:, :, None])[:, :, 0]
    ad, bd = qd[:, 1], qd[:, 1] - qd[:, 0]
    gx, gz = -hip_acc[:, 0], -GRAVITY - hip_acc[:, 1]
    h = ms * lt * cs * np.sin(a - b)
    two = np.full(n, 2.0)
    coriolis = np.stack([h * np.power(bd, two), -h * np.power(ad, two)], axis=1)
    gravity = np.stack([
        -(g.thigh_mass * g.thigh_com + ms * lt) * (gx * np.cos(a) + gz * np.sin(a)),
        -ms * cs * (gx * np.cos(b) + gz * np.sin(b)),
    ], axis=1)
    bias_ = (T_ABS.T @ (coriolis + gravity)[:, :, None])[:, :, 0]
    kx, kz = lt * np.sin(a), lt * -np.cos(a)
    dx, dz = point[:, 0] - kx, point[:, 1] - kz
    fx, fz = force[:, 0], force[:, 1]
    q_abs = np.stack([fx * (-kz) + fz * kx, fx * (-dz) + fz * dx], axis=1)
    applied = (T_ABS.T @ q_abs[:, :, None])[:, :, 0]
    return inertial + bias_ - applied


def accelerations(g: LegGeometry, q, qd, tau, hip_acc=(0.0, 0.0), force=(0.0, 0.0),
                  point=(0.0, 0.0), stops: JointStops | None = None,
                  timestep: float = 0.0005) -> np.ndarray:
    """q'' (rad/s²) from eq 25 for joint torques tau (knee, hip), hip acceleration and a force
    on the shank/foot at ``point`` (relative to the hip); with ``stops``, plus the joint stops'
    torque (``stop_torques``) for a physics step of ``timestep`` s."""
    rhs = np.asarray(tau, dtype=float) - bias(g, q, qd, hip_acc) + force_torques(
        g, q, force, point)
    m = mass_matrix(g, q)
    qdd = np.linalg.solve(m, rhs)
    if stops is not None:
        tau_stop = stop_torques(g, q, qd, m, qdd, stops, timestep)
        if tau_stop is not None:
            qdd = np.linalg.solve(m, rhs + tau_stop)
    return qdd


def impedance(solimp, violation: float) -> float:
    """MuJoCo's constraint impedance d(r) (its ``getimpedance``, clamped to [MJ_MINIMP,
    MJ_MAXIMP]) for solimp = (dmin, dmax, width, midpoint, power) at a violation r."""
    dmin, dmax, width, mid, power = solimp
    if dmin == dmax or width <= MJ_MINVAL:
        d = 0.5 * (dmin + dmax)
    else:
        x = abs(violation) / width
        if x >= 1.0 or x <= 0.0:
            d = dmax if x >= 1.0 else dmin
        else:
            if power == 1.0:
                y = x
            elif x <= mid:
                y = x ** power / mid ** (power - 1.0)
            else:
                y = 1.0 - (1.0 - x) ** power / (1.0 - mid) ** (power - 1.0)
            d = dmin + y * (dmax - dmin)
    return min(MJ_MAXIMP, max(MJ_MINIMP, d))


def stop_torques(g: LegGeometry, q, qd, m: np.ndarray, qdd_free: np.ndarray,
                 stops: JointStops, timestep: float) -> np.ndarray | None:
    """Joint torques (knee, hip), N·m, of the joint stops, as MuJoCo computes its soft joint
    limits: a row per violated stop (distance r < 0, Jacobian +1 at the lower stop and -1 at
    the upper), reference acceleration aref = -b v - k d(r) r with b = 2 / (dmax tc),
    k = 1 / (dmax² tc² zeta²), tc at least two physics steps, regulariser
    R = (1 - d) / d x the joint's inverse inertia at q = 0 (MuJoCo's dof_invweight0), and the
    forces the unilateral problem min 1/2 f'(A + R) f + f'(J qdd_free - aref), f >= 0, with
    A = J M^-1 J' solves (exactly, over the active sets). None when no stop is violated."""
    rows = []
    for j, (lo, hi) in enumerate((stops.knee, stops.hip)):
        for side, dist in ((1.0, q[j] - lo), (-1.0, hi - q[j])):
            if dist < 0.0:
                rows.append((j, side, dist))
    if not rows:
        return None
    tc = max(stops.solref[0], 2.0 * timestep)
    zeta, dmax = stops.solref[1], stops.solimp[1]
    k, b = 1.0 / (dmax * dmax * tc * tc * zeta * zeta), 2.0 / (dmax * tc)
    invweight0 = np.diag(np.linalg.inv(mass_matrix(g, (0.0, 0.0))))
    jac = np.zeros((len(rows), 2))
    aref, reg = np.empty(len(rows)), np.empty(len(rows))
    for i, (j, side, dist) in enumerate(rows):
        jac[i, j] = side
        d = impedance(stops.solimp, dist)
        aref[i] = -b * side * qd[j] - k * d * dist
        reg[i] = max(MJ_MINVAL, (1.0 - d) / d * invweight0[j])
    a = jac @ np.linalg.solve(m, jac.T) + np.diag(reg)
    bias_ = jac @ qdd_free - aref
    tol = 1e-12 * (1.0 + np.abs(bias_).max())
    for size in range(len(rows) + 1):  # the active set with f >= 0, A f + bias >= 0 (unique)
        for active in combinations(range(len(rows)), size):
            idx = list(active)
            f = np.zeros(len(rows))
            if idx:
                f[idx] = np.linalg.solve(a[np.ix_(idx, idx)], -bias_[idx])
            if np.all(f >= 0.0) and np.all(a @ f + bias_ >= -tol):
                return jac.T @ f
    raise ArithmeticError("no active set solves the joint-stop problem")  # A + R is SPD


def energy(g: LegGeometry, q, qd) -> float:
    """Kinetic + gravitational potential energy of the leg on a fixed hip, J (hip at z = 0)."""
    a, b = q[1], q[1] - q[0]
    qd = np.asarray(qd, dtype=float)
    kinetic = 0.5 * qd @ mass_matrix(g, q) @ qd
    z_t = -g.thigh_com * np.cos(a)
    z_s = -g.thigh_length * np.cos(a) - g.shank_com * np.cos(b)
    return float(kinetic + GRAVITY * (g.thigh_mass * z_t + g.shank_mass * z_s))


def _cross(rx, rz, fx, fz):
    """Moment about -y (+ = toes up, the ankle's dorsiflexion) of a force (fx, fz) at (rx, rz)."""
    return rx * fz - rz * fx


def recorded_ankle_moment(g: LegGeometry, floor: float, s: dict) -> np.ndarray:
    """The moment the ankle gave the foot along a recorded movement, N·m, + = dorsiflexing:
    the foot's planar inverse dynamics (Newton-Euler on the foot of ``g``: its mass, COM and
    inertia) with the recorded GRF (x, z) at the recorded COP on the floor at ``floor`` (m), the
    foot moved by the recorded hip path and thigh, knee and ankle angles with their analytic
    derivatives. ``s``: arrays by ``gait.reference.FIELDS`` name (the reference's samples:
    ``hip`` the thigh angle, ``cop_rel`` the COP ahead of the hip). Vectorised."""
    a, ad, add = s["hip"], s["hip_d"], s["hip_dd"]
    b, bd, bdd = a - s["knee"], ad - s["knee_d"], add - s["knee_dd"]
    phi, phid, phidd = b + s["ankle"], bd + s["ankle_d"], bdd + s["ankle_dd"]
    lt, ls = g.thigh_length, g.shank_length
    # the ankle centre from the hip, and its acceleration in the world
    ax = lt * np.sin(a) + ls * np.sin(b)
    az = -lt * np.cos(a) - ls * np.cos(b)
    aax = s["hip_ax"] + lt * (np.cos(a) * add - np.sin(a) * ad ** 2) + ls * (
        np.cos(b) * bdd - np.sin(b) * bd ** 2)
    aaz = s["hip_az"] + lt * (np.sin(a) * add + np.cos(a) * ad ** 2) + ls * (
        np.sin(b) * bdd + np.cos(b) * bd ** 2)
    # the foot's COM from the ankle (foot frame (x forward, z up) turned by the pitch)
    cx, cz = g.foot_com
    ox = cx * np.cos(phi) - cz * np.sin(phi)
    oz = cx * np.sin(phi) + cz * np.cos(phi)
    pax = aax - oz * phidd - ox * phid ** 2
    paz = aaz + ox * phidd - oz * phid ** 2
    fx, fz = s["grf_x"], s["grf_z"]
    # the shank's force on the foot at the ankle (Newton), then Euler about the foot's COM
    sx = g.foot_mass * pax - fx
    sz = g.foot_mass * (paz + GRAVITY) - fz
    rx = s["cop_rel"] - (ax + ox)  # the COP from the foot's COM (hip-relative x)
    rz = (floor - s["hip_z"]) - (az + oz)
    grf_moment = np.where((fz > 0.0) | (fx != 0.0), _cross(rx, rz, fx, fz), 0.0)
    return g.foot_inertia * phidd - _cross(-ox, -oz, sx, sz) - grf_moment
