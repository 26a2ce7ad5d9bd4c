"""Run a controller against a plant and keep every control step's signals as arrays.

One loop: each control step is ``step.observe`` (the trace row from the state), the
controller, ``step.advance`` (the physics substeps), on the arrays a plant hands over
(``Plant.loop_arrays``). A built-in controller with a compiled step (``kernel``: AFSMC, PID,
the optimal rows' playback) runs with them in ``step.run_steps``, the whole run compiled; any
other controller (a user's, in Python) is called back between the compiled observe and
advance; with ``FES_MUJOCO_JIT=0`` all of it runs as Python. The trace is the same either way.

The loop stops at the first control step whose state is not finite, whose controller raised
or returned anything but two finite values in [-1, 1], after which MuJoCo has raised a
warning, or whose physics overflowed (the analytic plant diverging); the trace then ends there
and says when and in which signal. ``probe`` makes the same call once before a run, so bad
controllers stop with a clear error before anything runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from fes_mujoco.errors import InputError
from fes_mujoco.sim import compiled as compiled_step
from fes_mujoco.sim.layout import (
    COMMAND_NOT_FINITE,
    DONE,
    FALL_ARRESTED,
    LEG_ROW,
    MUJOCO_WARNING,
    STATE_NOT_FINITE,
)
from fes_mujoco.sim.loop import stacked_kernels, unstack_kernels
from fes_mujoco.sim.plants import MujocoPlant, Plant
from fes_mujoco.sim.trace import Trace, trace_from_arrays
from fes_mujoco_controllers.layout import AFSMC, INTERNALS
from fes_mujoco_controllers.protocol import EXPECTED_OUTPUT, output_problem

PROGRESS_EVERY = 500  # control steps between progress callbacks
STATE_NAMES = ("knee angle", "knee velocity", "hip angle", "hip velocity")
AFSMC_LOG = INTERNALS[AFSMC]


def _has_internals(controller) -> bool:
    """Whether the controller exposes AFSMC internals (s, u_eq, u_c, theta) to log."""
    st = getattr(controller, "state", None)
    return st is not None and hasattr(st, "s") and hasattr(st, "theta_f")


def sensor_names(controller) -> tuple[str, ...]:
    """The plant readings a controller asks for (its optional ``sensors`` attribute)."""
    return tuple(getattr(controller, "sensors", None) or ())


def probe(controller, plant: Plant, name: str) -> None:
    """Reset the controller, call it once as the loop will on the plant's current state, and
    reset it again; InputError naming it and what was expected when it needs a sensor the
    plant lacks, raises, or returns anything but two finite values in [-1, 1]."""
    what = f"controller {name!r}"
    offered = plant.sensor_readings()
    missing = [s for s in sensor_names(controller) if s not in offered]
    if missing:
        raise InputError(f"{what} reads {', '.join(missing)}, which plant {plant.name} does not "
                         "offer", expected=f"sensors among: {', '.join(offered) or 'none'}")
    try:
        controller.reset()
        u = _call(controller, plant.time, plant.joint_state(), plant.reference_state(),
                  offered)
        if callable(getattr(controller, "internals", None)):
            controller.internals()
    except Exception as exc:
        raise InputError(f"{what}: its reset or first step raised {type(exc).__name__}: {exc}",
                         expected=f"step(t, x, ref) returning {EXPECTED_OUTPUT}") from None
    problem = output_problem(u)
    if problem is not None:
        raise InputError(f"{what}: its first step's output {problem}", expected=EXPECTED_OUTPUT)
    controller.reset()


def _call(controller, t, x, ref, readings):
    """controller.step as the protocol says: with ``sensors`` only when it asks for some."""
    wants = sensor_names(controller)
    if wants:
        return controller.step(t, x, ref, sensors={s: readings[s] for s in wants})
    return controller.step(t, x, ref)


def _internal_arrays(rows: list) -> dict[str, np.ndarray]:
    """(m, width) arrays by name from a step's ``internals()`` dicts (None: not logged)."""
    first = next((r for r in rows if r), None)
    if first is None:
        return {}
    out = {}
    for name, value in first.items():
        width = np.size(value)
        a = np.full((len(rows), width), np.nan)
        for i, r in enumerate(rows):
            if r and name in r:
                a[i] = np.asarray(r[name], dtype=float).ravel()[:width]
        out[name] = a
    return out


def _norms(st) -> tuple[float, float]:
    f, g = st.theta_f.ravel(), st.theta_g.ravel()
    return math.sqrt(float(f @ f)), math.sqrt(float(g @ g))


def _defines(cls: type, name: str) -> type | None:
    """The class in cls's MRO whose body defines ``name`` (None: none does)."""
    return next((c for c in cls.__mro__ if name in c.__dict__), None)


def controller_kernel(controller, times) -> object | None:
    """The controller's compiled-step arrays (``fes_mujoco_controllers.layout.Kernel``) for a
    run at the control steps' ``times`` (s), or None: it has none, the compiled steps are off,
    or its class overrides ``step`` below the class that wrote the kernel (the kernel would not be
    what its ``step`` does)."""
    cls = type(controller)
    owner = _defines(cls, "kernel")
    if owner is None or _defines(cls, "step") is not owner:
        return None
    return controller.kernel(times)


def _arrays_scenario(scenario) -> bool:
    """Whether ``scenario`` is a schedule of arrays (a ``Scenario``: external torques and
    muscle rows per step) rather than a per-step ``apply(plant, i)`` only."""
    return scenario is not None and getattr(scenario, "external", None) is not None


def _stop(code: int, detail: int, t: float, plant) -> dict:
    leg = f"{plant.leg_names[detail // 4]} " if plant.legs > 1 else ""
    if code == STATE_NOT_FINITE:
        return {"t": float(t), "signal": f"{leg}{STATE_NAMES[detail % 4]} not finite"}
    if code == COMMAND_NOT_FINITE:
        leg = f"{plant.leg_names[detail]} " if plant.legs > 1 else ""
        return {"t": float(t), "signal": f"{leg}controller output not finite"}
    if code == FALL_ARRESTED:
        return {"t": float(t), "signal": "fall arrest caught the pelvis"}
    return {"t": float(t), "signal": "MuJoCo warning " + ", ".join(
        f"{k} x{v}" for k, v in plant.warnings().items())}


def _per_leg(plant, controller) -> list:
    """The controllers of a run, one per leg: ``controller`` itself on a one-leg plant, a
    sequence of one per leg on more."""
    if plant.legs == 1:
        return [controller]
    if not isinstance(controller, list | tuple) or len(controller) != plant.legs:
        raise ValueError(f"plant {plant.name} has {plant.legs} legs: give one controller per "
                         f"leg ({', '.join(plant.leg_names)})")
    return list(controller)


def _readings(plant, leg: int) -> dict:
    """Leg ``leg``'s readings: a one-leg plant's ``sensor_readings()`` takes no leg (a user's
    plant may define it so)."""
    return plant.sensor_readings(leg) if plant.legs > 1 else plant.sensor_readings()


def run_closed_loop(plant: Plant, controller, n_steps: int | None = None, *,
                    duration: float | None = None, scenario=None,
                    progress: Callable[[int, int], None] | None = None,
                    compiled: bool | None = None) -> Trace:
    """Step ``controller.step(t, x, ref)`` (with ``sensors``, the readings it names: the foot
    load) and the plant for n_steps control periods (or ``duration`` s) from the plant's
    current state, with ``scenario``'s schedule (a ``Scenario``'s arrays, one per leg on a
    plant of several, or any object's ``apply(plant, i)`` called before each step). On a plant
    of several legs ``controller`` is one controller per leg (a list), each stepping its leg.

    ``compiled`` None: the compiled step where it is built (the whole run compiled for
    controllers with a kernel, else the controllers called back between compiled steps);
    False: all of it as Python; True: the whole run compiled or RuntimeError. The same trace
    either way."""
    if n_steps is None:
        if duration is None:
            raise ValueError("give n_steps or duration")
        n_steps = int(round(duration / plant.config.control_dt))
    controllers = _per_leg(plant, controller)
    for c in controllers:
        check_sensors(plant, c)
    fns = compiled_step.PYTHON if compiled is False else compiled_step.functions()
    schedule = None if scenario is None or _arrays_scenario(scenario) or isinstance(
        scenario, list | tuple) else scenario
    arrays = plant.loop_arrays(n_steps, None if schedule is not None else scenario)
    kernels = None
    if fns.run_steps is not None and plant.whole_run_compiled and schedule is None:
        k0, nsub, dt = plant.k, plant.n_substeps, plant.dt
        # (k0 + i x substeps) x dt: int64 then times a float, as in Python (exact ints)
        times = ((k0 + np.arange(n_steps, dtype=np.int64) * nsub) * dt).tolist()
        kernels = [controller_kernel(c, times) for c in controllers]
        if any(k is None for k in kernels) or len({k.kind for k in kernels}) > 1:
            kernels = None
    if kernels is not None:
        return _run_compiled(plant, controllers, kernels, arrays, fns, n_steps, scenario,
                             progress)
    if compiled:
        raise RuntimeError(f"the compiled loop cannot run {plant.name} with "
                           f"{type(controllers[0]).__name__}: {compiled_step.REASON}")
    return _run_python(plant, controllers, arrays, fns, n_steps, scenario, schedule, progress)


def _contact_names(plant) -> tuple[str, ...]:
    return tuple(getattr(plant, "foot_points", ()))


def _run_compiled(plant, controllers, kernels, arrays, fns, n, scenario, progress) -> Trace:
    """The whole run in ``step.run_steps``, in chunks of PROGRESS_EVERY steps (progress
    between chunks)."""
    stacked = stacked_kernels(kernels)
    i, m, k, stop = 0, n, plant.k, None
    while i < n:
        end = min(n, (i // PROGRESS_EVERY + 1) * PROGRESS_EVERY)
        code, at, j, k = fns.run_steps(*arrays.run_args(fns, i, end, k, stacked))
        if code != DONE:
            m = int(at) + 1
            stop = _stop(int(code), int(j), k * plant.dt, plant)
            break
        i = end
        if progress is not None and end % PROGRESS_EVERY == 0:
            progress(end, n)
    unstack_kernels(stacked, kernels)
    plant.take_back(arrays, k, m - 1, scenario)
    for c in controllers:
        if hasattr(c, "sync_kernel_state"):
            c.sync_kernel_state()
    if progress is not None:
        progress(m, n)
    logged = []
    for leg, kernel in enumerate(kernels):
        layout = INTERNALS[kernel.kind]
        logged.append({name: layout.get(arrays.tr_int[:m, leg], name).copy()
                       for name in layout.names})
    return trace_from_arrays(arrays, m, stop, "compiled", _contact_names(plant), logged,
                             plant.leg_names, footed=plant.has_foot)


def check_sensors(plant: Plant, controller) -> None:
    """ValueError when the controller asks for a reading (``sensors``) the plant lacks."""
    offered = plant.sensor_readings()
    missing = [s for s in sensor_names(controller) if s not in offered]
    if missing:
        raise ValueError(f"the controller reads {', '.join(missing)}, which plant {plant.name} "
                         f"does not offer (it offers: {', '.join(offered) or 'none'})")


def _run_python(plant, controllers, arrays, fns, n, scenario, schedule, progress) -> Trace:
    """Each step: ``schedule.apply`` (a per-step schedule), ``observe``, each leg's controller
    in Python, the plant's ``advance_step`` (``fns``: compiled or Python)."""
    legs = range(plant.legs)
    afsmc_like = [_has_internals(c) for c in controllers]
    logs = [not a and callable(getattr(c, "internals", None))
            for a, c in zip(afsmc_like, controllers, strict=True)]
    logged_rows: list[list] = [[] for _ in legs]
    wants = [sensor_names(c) for c in controllers]
    stop = None
    refs, dt = plant.refs, plant.dt
    tr, tr_u, tr_int, x_at = arrays.tr, arrays.tr_u, arrays.tr_int, LEG_ROW.at.x
    k, m = plant.k, n
    for i in range(n):
        plant.k = k
        if schedule is not None:
            schedule.apply(plant, i)
            for leg in legs:
                arrays.external[i, leg] = plant.leg_external[leg]
                arrays.rows[0, leg] = plant.leg_muscles[leg].row
        code, j = fns.observe(*arrays.observe_args(i, k))
        t = k * dt
        if code != DONE:
            tr_u[i], tr_int[i] = math.nan, math.nan
            for rows in logged_rows:
                rows.append(None)
            stop, m = _stop(int(code), int(j), t, plant), i + 1
            break
        for leg in legs:
            controller, r = controllers[leg], refs[leg]
            x = tuple(tr[i, leg, x_at:x_at + 4].tolist())
            ref = ((r.knee[k], r.hip[k]), (r.knee_d[k], r.hip_d[k]),
                   (r.knee_dd[k], r.hip_dd[k]))
            try:
                u = _call(controller, t, x, ref, _readings(plant, leg) if wants[leg] else None)
                if logs[leg]:
                    logged_rows[leg].append(controller.internals())
            except Exception as exc:
                tr_u[i, leg:], tr_int[i, leg:] = math.nan, math.nan
                for rows in logged_rows[leg:]:
                    rows.append(None)
                who = f"{plant.leg_names[leg]} " if plant.legs > 1 else ""
                stop, m = {"t": float(t), "signal": f"{who}controller raised "
                           f"{type(exc).__name__}: {exc}"}, i + 1
                break
            try:
                u0, u1 = float(u[0]), float(u[1])
                valid = len(u) == 2 and -1.0 <= u0 <= 1.0 and -1.0 <= u1 <= 1.0
            except (TypeError, ValueError, IndexError, KeyError):
                u0 = u1 = math.nan
                valid = False
            tr_u[i, leg] = u0, u1
            if afsmc_like[leg]:
                st, row = controller.state, tr_int[i, leg]
                AFSMC_LOG.set(row, "s", st.s)
                AFSMC_LOG.set(row, "u_eq", st.u_eq)
                AFSMC_LOG.set(row, "u_c", st.u_c)
                nf, ng = _norms(st)
                AFSMC_LOG.set(row, "theta_f_norm", nf)
                AFSMC_LOG.set(row, "theta_g_norm", ng)
            if not valid:
                problem = output_problem(u)
                who = f"{plant.leg_names[leg]} " if plant.legs > 1 else ""
                stop, m = {"t": float(t), "signal": f"{who}controller output not finite"
                           if problem is None or "not finite" in problem
                           else f"{who}controller output {problem}"}, i + 1
                break
            arrays.command[leg] = u0, u1
        if stop is not None:
            break
        try:
            code, j, k = plant.advance_step(fns, arrays, i, k)
        except (OverflowError, FloatingPointError) as exc:  # math.exp of a diverging state
            stop, m = {"t": float(plant.time), "signal": f"plant state overflowed ({exc})"}, \
                i + 1
            k = plant.k
            break
        if code != DONE or (not plant.is_mujoco and plant.warnings()):
            plant.k = k
            stop, m = _stop(MUJOCO_WARNING if code == DONE else int(code), int(j), k * dt,
                            plant), i + 1
            break
        if progress is not None and (i + 1) % PROGRESS_EVERY == 0:
            progress(i + 1, n)
    plant.take_back(arrays, k, m - 1, None if schedule is not None else scenario)
    if progress is not None:
        progress(m, n)
    logged = []
    for leg in legs:
        if afsmc_like[leg]:
            logged.append({name: AFSMC_LOG.get(tr_int[:m, leg], name).copy()
                           for name in AFSMC_LOG.names})
        else:
            logged.append(_internal_arrays(logged_rows[leg]) if logs[leg] else {})
    loop = "compiled step, python controller" if fns.compiled and plant.is_mujoco else "python"
    return trace_from_arrays(arrays, m, stop, loop, _contact_names(plant), logged,
                             plant.leg_names, footed=plant.has_foot)


_WARM: set = set()  # what warm_up has compiled in this process: (functions, plant class, kernels)


def warm_up(plant, controller) -> None:
    """Compile (or load from numba's cache) the step functions a run of this plant and
    controller calls, so a timed run does not include it; changes nothing (the steps run on
    a scratch copy of the plant's data and state). Once per process for each plant class and
    controllers' kernel kinds (the argument types numba compiles for): after that a call
    would find them compiled."""
    fns = compiled_step.functions()
    if not fns.compiled or not isinstance(plant, MujocoPlant):
        return
    kernels = None
    if plant.whole_run_compiled:
        kernels = [controller_kernel(c, [plant.time]) for c in _per_leg(plant, controller)]
    whole = kernels is not None and all(k is not None for k in kernels)
    key = (id(fns), type(plant), plant.legs,
           tuple(k.kind for k in kernels) if whole else None)
    if key in _WARM:
        return
    arrays = plant.loop_arrays(1, None, data=mujoco.MjData(plant.model))
    arrays.state = plant.state.copy()
    if whole:
        fns.run_steps(*arrays.run_args(fns, 0, 0, plant.k, stacked_kernels(kernels)))
    else:
        fns.observe(*arrays.observe_args(0, plant.k))
        fns.advance(*arrays.advance_args(fns, 0, plant.k, plant.n_substeps, 1.0))
    _WARM.add(key)


def replay_torques(plant: MujocoPlant, torques: np.ndarray) -> bool:
    """Bare physics, compiled (bench): per row of ``torques`` (muscle and passive actuators,
    N·m) write the controls and step (mj_step1 + mj_step2, as the loop steps); False when the
    compiled step is not built."""
    fns = compiled_step.functions()
    if not fns.compiled:
        return False
    mp, dp = fns.model_data(plant.model, plant.data)
    fns.replay_torques(mp, dp, plant.data.ctrl, np.array(plant.muscle_actuators,
                                                           dtype=np.int64),
                       np.ascontiguousarray(torques))
    return True
