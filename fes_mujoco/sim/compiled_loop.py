"""Optional compiled closed loop: AFSMC on a MuJoCo plant, every control and physics step in
one numba function that calls libmujoco's ``mj_step1``, ``mj_step2`` and ``mj_applyFT``
directly, on the plant's own ``mjModel``/``mjData``.

It runs the same arithmetic as ``closed_loop.run_closed_loop`` with the plants' ``_substep``:
the shared pieces are one function each (``muscles.muscle_step``, ``plants.foot_from_sensors``,
``plants.pelvis_drive``, ``controllers._jit``'s AFSMC step), compiled here; tests hold whole
traces of both paths bit-identical. Nothing is built at install time: numba compiles at first
use (cached on disk), and libmujoco is the library the ``mujoco`` package already loaded.
Without numba, with ``FES_MUJOCO_JIT=0``, or if anything here fails, ``REASON`` says why and the
Python loop runs instead.
"""

from __future__ import annotations

import glob
import math
import os

import numpy as np

from fes_mujoco.constants import GRAVITY
from fes_mujoco.gait.reference import (
    R_ANKLE,
    R_ANKLE_D,
    R_ANKLE_DD,
    R_ANKLE_MOMENT,
    R_COP,
    R_GRF_X,
    R_GRF_Z,
    R_HIP,
    R_HIP_AX,
    R_HIP_AZ,
    R_HIP_D,
    R_HIP_DD,
    R_HIP_VX,
    R_HIP_VZ,
    R_HIP_X,
    R_HIP_Z,
    R_KNEE,
    R_KNEE_D,
    R_KNEE_DD,
)
from fes_mujoco.patient.muscles import FATIGUE_AT as ROW_FATIGUE_AT
from fes_mujoco.patient.muscles import ROW_SIZE, muscle_step, parameter_row
from fes_mujoco.sim import trace as layout
from fes_mujoco.sim.kernels import ankle_drive, foot_from_sensors, pelvis_drive
from fes_mujoco.sim.plants import MujocoPlant

REASON = "not tried"
_RUN = None  # the compiled chunk runner, once it exists
_REPLAY = None  # the compiled bare-physics replay (bench)
# what the compiled functions call, set by _build (libmujoco's functions, the compiled kernels)
_mj_step1 = _mj_step2 = _mj_apply_ft = _muscles = _foot = _drive = _ankle = _afsmc = None
KINDS = {"replayed": 0, "contact": 1}  # Plant.compiled_kind -> the runner's plant kind code
# ints: kind, qk, qh, vk, vh, foot body, x, z, vx, vz qpos/dof addresses, x and z actuators,
#       substeps (12), two unused (13-14), the ankle's qpos, dof, actuator and torque-sensor
#       addresses (15-18, -1 without a hinge), then each foot contact's sensor address
# floats: physics dt, fixed hip x and z (replayed_grf), pelvis body x and z offsets (contact),
#         pelvis_drive's eight constants (5-12), ankle_drive's four (13-16), the held ankle
#         angle (17), the foot-load low-pass's gain over a control step (18)
# run() codes: 0 done, 1 a state not finite (detail: which), 2 the command not finite,
#              3 a MuJoCo warning (detail: which counter)


def _libmujoco() -> str:
    """Path of the libmujoco the mujoco package has loaded (ImportError if not found)."""
    import ctypes

    import mujoco

    here = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(here, pattern))):
            mode = getattr(os, "RTLD_NOLOAD", 0)
            try:  # only the copy already in this process: one library, one global state
                lib = ctypes.CDLL(path, mode=mode) if mode else ctypes.CDLL(path)
            except OSError:
                continue
            if lib.mj_version() == mujoco.mj_version():
                return path
    raise ImportError(f"no loaded libmujoco next to {here}")


def _build():
    """Compile-ready runner (numba dispatcher) or raise."""
    import llvmlite.binding as llvm
    import numba
    from numba import types

    from controllers import _jit

    if _jit.kernel() is None:
        raise ImportError(f"no compiled AFSMC step ({_jit.reason()})")
    llvm.load_library_permanently(_libmujoco())
    u64 = types.uint64
    mj_step1 = types.ExternalFunction("mj_step1", types.void(u64, u64))
    mj_step2 = types.ExternalFunction("mj_step2", types.void(u64, u64))
    mj_apply_ft = types.ExternalFunction("mj_applyFT",
                                         types.void(u64, u64, u64, u64, u64, types.int32, u64))
    jit = numba.njit(cache=True)
    muscles, foot, drive = jit(muscle_step), jit(foot_from_sensors), jit(pelvis_drive)
    ankle = jit(ankle_drive)
    afsmc = _jit.kernel()

    # the compiled functions reach these as module globals, not as a closure: numba's disk
    # cache keys a closure by its pickled cells, which hold per-process ids, so a closure
    # never hit the cache (each process compiled 3 s and added a file to __pycache__)
    globals().update(_mj_step1=mj_step1, _mj_step2=mj_step2, _mj_apply_ft=mj_apply_ft,
                     _muscles=muscles, _foot=foot, _drive=drive, _ankle=ankle, _afsmc=afsmc)
    # numba's disk cache checks only this file's timestamp, but the runner has the shared
    # functions compiled into it: name it by their sources so an edit there recompiles it
    _loop_run.__qualname__ = f"run_{_fingerprint()}"
    return numba.njit(cache=True)(_loop_run), jit(_loop_replay)


def _loop_run(i0, i1, k, mp, dp, ints, fl, ctrl_ids, qpos, qvel, ctrl, qfrc, gravity,
              sensordata, warnings, ref, external, rows, act, torques, grf, u_now, sensor_state,
              theta, centres, iw, p, prev, psi, out, tr, tr_u, tr_int, tr_pts):  # pragma: no cover
    """Control steps i0..i1-1 of a run (see ``CompiledLoop``), compiled by ``_build``."""
    kind, qk, qh, vk, vh, body = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    jx, jz, jvx, jvz, ax, az, nsub = ints[6], ints[7], ints[8], ints[9], ints[10], ints[11], \
        ints[12]
    adr = ints[19:]  # the foot contacts' sensor addresses, heel to toe
    qa, va, aa, sa = ints[15], ints[16], ints[17], ints[18]  # ankle: qpos, dof, actuator,
    # torque sensor addresses (-1: the foot is part of the shank)
    dt, hip0x, hip0z, pel0x, pel0z = fl[0], fl[1], fl[2], fl[3], fl[4]
    dpar = fl[5:13]
    apar = fl[13:17]
    load_gain = fl[18]  # the foot-load low-pass's gain over a control step
    force = np.zeros(3)
    torque = np.zeros(3)
    point = np.zeros(3)
    scratch = np.empty((adr.shape[0], 4))
    qfrc_ptr = qfrc.ctypes.data
    varying = rows.shape[0] > 1
    for i in range(i0, i1):
        prow = rows[i] if varying else rows[0]
        e0, e1 = external[i, 0], external[i, 1]
        xk, xdk, xh, xdh = qpos[qk], qvel[vk], qpos[qh], qvel[vh]
        if kind == 0:
            fx, fz = grf[0], grf[1]
            cop = ref[R_COP, max(k - 1, 0)] if grf[1] > 0.0 else math.nan
            hx, hz = ref[R_HIP_X, k], ref[R_HIP_Z, k]
        else:
            hx, hz = qpos[jx] + pel0x, qpos[jz] + pel0z
            fx, fz, cop = _foot(sensordata, adr, hx, tr_pts[i])
        row = tr[i]
        row[layout.T_AT] = k * dt
        x_at = layout.X_AT
        row[x_at], row[x_at + 1], row[x_at + 2], row[x_at + 3] = xk, xdk, xh, xdh
        row[layout.QREF_AT], row[layout.QREF_AT + 1] = ref[R_KNEE, k], ref[R_HIP, k]
        for j in range(4):
            row[layout.ACT_AT + j] = act[j]
            row[layout.FATIGUE_AT + j] = prow[ROW_FATIGUE_AT + j]
        for j in range(6):
            row[layout.TORQUE_AT + j] = torques[j]
        row[layout.EXTERNAL_AT], row[layout.EXTERNAL_AT + 1] = e0, e1
        row[layout.GRF_AT], row[layout.GRF_AT + 1] = fx, fz
        row[layout.GRF_RECORDED_AT] = ref[R_GRF_X, k]
        row[layout.GRF_RECORDED_AT + 1] = ref[R_GRF_Z, k]
        row[layout.HIP_AT], row[layout.HIP_AT + 1], row[layout.COP_AT] = hx, hz, cop
        row[layout.ANKLE_AT] = qpos[qa] if qa >= 0 else fl[17]
        row[layout.ANKLE_TORQUE_AT] = -sensordata[sa + 1] if sa >= 0 else math.nan
        row[layout.SUPPORT_AT] = ctrl[az] if kind == 1 else math.nan
        x = (xk, xdk, xh, xdh)
        for j in range(4):
            if not math.isfinite(x[j]):
                tr_u[i, 0] = math.nan
                tr_u[i, 1] = math.nan
                for c in range(layout.INTERNALS_WIDTH):
                    tr_int[i, c] = math.nan
                return 1, i, j, k
        _afsmc(theta, centres, iw, x, (ref[R_KNEE, k], ref[R_HIP, k], ref[R_KNEE_D, k],
                                      ref[R_HIP_D, k], ref[R_KNEE_DD, k], ref[R_HIP_DD, k]),
              p, prev, psi, out, sensor_state[0] if kind == 1 else 0.0)  # the foot load
        u0, u1 = out[0], out[1]
        tr_u[i, 0], tr_u[i, 1] = u0, u1
        # out's layout: see controllers._jit
        tr_int[i, layout.S_AT], tr_int[i, layout.S_AT + 1] = out[2], out[3]
        tr_int[i, layout.UEQ_AT], tr_int[i, layout.UEQ_AT + 1] = out[4], out[5]
        tr_int[i, layout.UC_AT], tr_int[i, layout.UC_AT + 1] = out[6], out[7]
        nf = 0.0
        for r in range(2):
            for c in range(theta.shape[1]):
                nf += theta[r, c] * theta[r, c]
        ng = 0.0
        for r in range(2, 6):
            for c in range(theta.shape[1]):
                ng += theta[r, c] * theta[r, c]
        tr_int[i, layout.THETA_F_AT] = math.sqrt(nf)
        tr_int[i, layout.THETA_G_AT] = math.sqrt(ng)
        if not (math.isfinite(u0) and math.isfinite(u1)):
            return 2, i, 0, k
        u_now[0], u_now[1] = u0, u1
        for _ in range(nsub):
            if kind == 0:
                gravity[0] = -ref[R_HIP_AX, k]
                gravity[2] = -GRAVITY - ref[R_HIP_AZ, k]
            _mj_step1(mp, dp)
            _muscles(prow, act, u0, u1, qpos[qk], qvel[vk], qpos[qh], qvel[vh], torques)
            for j in range(6):
                ctrl[ctrl_ids[j]] = torques[j]
            for j in range(qfrc.shape[0]):
                qfrc[j] = 0.0
            qfrc[vk] = e0
            qfrc[vh] = e1
            if kind == 0:
                gx, gz = ref[R_GRF_X, k], ref[R_GRF_Z, k]
                grf[0], grf[1] = gx, gz
                if gz > 0.0 or gx != 0.0:
                    force[0], force[2] = gx, gz
                    point[0] = hip0x + ref[R_COP, k]
                    point[2] = hip0z - ref[R_HIP_Z, k]
                    _mj_apply_ft(mp, dp, force.ctypes.data, torque.ctypes.data,
                                point.ctypes.data, body, qfrc_ptr)
            else:
                fdx, fdz = _drive(dpar, ref[R_HIP_X, k], ref[R_HIP_VX, k], ref[R_HIP_AX, k],
                                 ref[R_HIP_Z, k], ref[R_HIP_VZ, k], ref[R_HIP_AZ, k],
                                 ref[R_GRF_Z, k], qpos[jx] + pel0x, qpos[jz] + pel0z,
                                 qvel[jvx], qvel[jvz])
                ctrl[ax], ctrl[az] = fdx, fdz
                if aa >= 0:
                    ctrl[aa] = _ankle(apar, ref[R_ANKLE, k], ref[R_ANKLE_D, k],
                                     ref[R_ANKLE_DD, k], qpos[qa], qvel[va],
                                     ref[R_ANKLE_MOMENT, k])
                grf[0], grf[1] = 0.0, 0.0
            _mj_step2(mp, dp)
            k += 1
        if kind == 1:  # the insole's reading at the end of the step, through its low-pass
            raw = _foot(sensordata, adr, 0.0, scratch)[1]
            y = sensor_state[0]
            sensor_state[0] = raw if load_gain == 1.0 else y + load_gain * (raw - y)
        for j in range(warnings.shape[0]):
            if warnings[j] != 0:
                return 3, i, j, k
    return 0, i1, 0, k


def _loop_replay(mp, dp, ctrl, ctrl_ids, torques):  # pragma: no cover - compiled
    """Bare physics: each row of ``torques`` into ``ctrl`` at ``ctrl_ids``, then a step."""
    for i in range(torques.shape[0]):
        for j in range(ctrl_ids.shape[0]):
            ctrl[ctrl_ids[j]] = torques[i, j]
        _mj_step1(mp, dp)
        _mj_step2(mp, dp)



def _fingerprint() -> str:
    """Short hash of the sources compiled into the runner from other modules."""
    import hashlib
    import inspect

    from controllers import _jit, afsmc, allocation
    from fes_mujoco import constants
    from fes_mujoco.gait import reference
    from fes_mujoco.patient import muscles
    from fes_mujoco.sim import kernels, trace

    h = hashlib.sha1()
    for module in (constants, reference, muscles, kernels, trace, _jit, afsmc, allocation):
        h.update(inspect.getsource(module).encode())
    return h.hexdigest()[:12]


def _runner():
    """The compiled runner, built once per process; None (and REASON) when it cannot be."""
    global _RUN, _REPLAY, REASON
    if _RUN is None and REASON == "not tried":
        from controllers import _jit

        if not _jit.jit_enabled():
            REASON = "FES_MUJOCO_JIT=0"
            return None
        try:
            _RUN, _REPLAY = _build()
            REASON = "compiled (numba)"
        except Exception as exc:  # noqa: BLE001 - any failure leaves the Python loop
            REASON = f"unavailable ({type(exc).__name__}: {exc})"
    return _RUN


def supports(plant, controller) -> bool:
    """Whether this plant and controller can run compiled: a plant whose ``compiled_kind``
    the runner knows, and a controller with the compiled step."""
    return (getattr(plant, "compiled_kind", None) in KINDS and _runner() is not None
            and hasattr(controller, "kernel_arrays") and controller.kernel_arrays() is not None)


def replay_torques(plant: MujocoPlant, torques: np.ndarray) -> bool:
    """Bare physics, compiled: per row of ``torques`` (muscle and passive actuators, N·m) write
    the controls and step (mj_step1 + mj_step2, as the loop steps); False when unavailable."""
    if _runner() is None:
        return False
    _REPLAY(plant.model._address, plant.data._address, plant.data.ctrl,
            np.array(plant.muscle_actuators, dtype=np.int64), np.ascontiguousarray(torques))
    return True


def warm_up(plant, controller) -> None:
    """Compile (or load from numba's cache) the runner for this plant and controller now, so a
    timed run does not include it; changes nothing."""
    if supports(plant, controller):
        CompiledLoop(plant, controller, 0, None).run(0, 0)


class CompiledLoop:
    """The arrays one run shares with the compiled runner, and the state written back."""

    def __init__(self, plant: MujocoPlant, controller, n: int, scenario) -> None:
        m, d = plant.model, plant.data
        self.plant, self.controller = plant, controller
        nsub = plant.n_substeps
        plant.prepare(n)
        self.ref = plant.ref.matrix()
        contact = plant.compiled_kind == "contact"
        points = len(plant.foot_points) if contact else 0
        ints = np.zeros(19 + points, dtype=np.int64)
        ints[15:19] = -1
        fl = np.zeros(19)
        ints[:6] = (KINDS[plant.compiled_kind], plant._qk, plant._qh, plant._vk, plant._vh,
                    plant._foot)
        ints[12] = nsub
        fl[0] = plant.dt
        if contact:
            ints[6:12] = (plant._x, plant._z, plant._vx, plant._vz, plant._ax, plant._az)
            ints[19:] = plant._sensor_adr
            ints[15:19] = (plant._qa, plant._va, plant._aa, plant._ankle_sensor)
            fl[3], fl[4] = plant._pelvis0[0], plant._pelvis0[2]
            fl[5:13] = plant.drive
            fl[13:17] = plant.ankle_drive
        else:
            fl[1], fl[2] = plant._hip0[0], plant._hip0[2]
        fl[17] = plant.subject.orthosis_angle_rad
        fl[18] = plant.load_filter_gain(nsub) if contact else 1.0
        self.ints, self.fl = ints, fl
        if scenario is not None:
            self.external = np.ascontiguousarray(scenario.external[:n], dtype=float)
            rows = scenario.muscle_rows
            self.rows = (np.array([parameter_row(scenario.nominal, plant.dt)]) if rows is None
                         else np.ascontiguousarray(rows[:n], dtype=float))
            self._nominal = None if rows is not None else scenario.nominal
        else:
            self.external = np.tile(np.array(plant.external_torque, dtype=float), (n, 1))
            self.rows, self._nominal = np.array([plant.muscles.row]), None
        assert self.rows.shape[1] == ROW_SIZE
        self.state = plant.loop_state()
        self.trace = np.empty((n, layout.ROW_WIDTH))
        self.trace_u = np.empty((n, 2))
        self.trace_internals = np.empty((n, layout.INTERNALS_WIDTH))
        self.trace_points = np.full((n if contact else 1, points, 4), np.nan)
        self.views = (np.array(plant.muscle_actuators, dtype=np.int64), d.qpos, d.qvel, d.ctrl,
                      d.qfrc_applied, m.opt.gravity, d.sensordata, plant._warning_counts)
        self.k = plant.k

    def run(self, i0: int, i1: int) -> tuple[int, int, int]:
        """Control steps i0..i1-1; (code, step index, detail index): see the codes above."""
        p = self.plant
        code, i, j, self.k = _RUN(i0, i1, self.k, p.model._address, p.data._address, self.ints,
                                  self.fl, *self.views, self.ref, self.external, self.rows,
                                  self.state["act"], self.state["torques"],
                                  self.state["grf_applied"], self.state["u"],
                                  self.state["sensor_state"],
                                  *self.controller.kernel_arrays(), self.trace, self.trace_u,
                                  self.trace_internals, self.trace_points)
        return int(code), int(i), int(j)

    def write_back(self, last: int) -> None:
        """Leave plant and controller as the Python loop would after step ``last``."""
        p = self.plant
        p.set_loop_state(self.k, self.state)
        if last >= 0:
            e = self.external[last]
            p.external_torque = [float(e[0]), float(e[1])]
            if self.rows.shape[0] > 1:
                p.muscles.set_row(self.rows[last])
            elif self._nominal is not None:
                p.muscles.set_parameters(self._nominal)
        self.controller.sync_kernel_state()
