"""``fes-mujoco bench``: SPEC 13's speed figures, side by side in one process.

Bare physics replays the torques a closed-loop run produced, through ``mj_step`` on the same
model; the closed loop is plant (muscles, drives, GRF) plus AFSMC; the controller is timed alone
on the states of that run. Each figure is repeated and reported as median [min, max].
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from .control import make_controller
from .runner import RunSpec, execute

PLANTS = ("replayed_grf", "contact")


def _spread(xs: list[float]) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def bare_physics(run, repeats: int) -> list[float]:
    """µs per physics step of mj_step on the run's model replaying its recorded torques."""
    plant = run.plant
    m, d = plant.model, plant.data
    torques = np.repeat(run.trace.torque, plant.n_substeps, axis=0)
    ids = plant._muscle_ctrl
    out = []
    for _ in range(repeats):
        plant.reset()
        ctrl = d.ctrl
        start = time.perf_counter()
        for row in torques:
            ctrl[ids] = row
            mujoco.mj_step(m, d)
        out.append(1e6 * (time.perf_counter() - start) / len(torques))
    return out


def controller_times(run, samples: int = 5000) -> np.ndarray:
    """Per-call µs of the controller's step on the states of the run."""
    ctrl = make_controller(run.spec.controller, run.plant, run.spec.memberships)
    tr = run.trace
    x = np.column_stack([tr.q[:, 0], tr.qd[:, 0], tr.q[:, 1], tr.qd[:, 1]]).tolist()
    ref = run.plant.ref
    n = min(samples, len(x))
    k = run.plant.n_substeps
    refs = [((ref.knee[i * k], ref.hip[i * k]), (ref.knee_d[i * k], ref.hip_d[i * k]),
             (ref.knee_dd[i * k], ref.hip_dd[i * k])) for i in range(n)]
    out = np.empty(n)
    clock = time.perf_counter
    for i in range(n):
        start = clock()
        ctrl.step(0.0, x[i], refs[i])
        out[i] = clock() - start
    return 1e6 * out


def bench(strides: int = 5, repeats: int = 3, progress=print) -> dict:
    doc = {"strides": strides, "repeats": repeats, "physics_dt": 0.0005, "control_dt": 0.001,
           "bare_us_per_step": None, "bare_us_per_step_by_plant": {},
           "closed_loop_us_per_step": {}, "ratio_to_bare": {}, "realtime_factor": {},
           "bare_realtime_factor": {}, "spread": {}}
    logging = []
    for plant in PLANTS:
        loops, bares, logs = [], [], []
        run = None
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                run = execute(RunSpec(plant=plant, strides=strides), rrd=Path(tmp) / "b.rrd")
            steps = len(run.trace.t) * run.plant.n_substeps
            loops.append(1e6 * run.result["timing"]["wall_s"] / steps)
            logs.append(100 * run.result["timing"]["logging_s"] / run.result["timing"]["wall_s"])
        bares = bare_physics(run, repeats)
        loop, bare = statistics.median(loops), statistics.median(bares)
        doc["closed_loop_us_per_step"][plant] = loop
        doc["bare_us_per_step_by_plant"][plant] = bare
        doc["ratio_to_bare"][plant] = loop / bare
        doc["realtime_factor"][plant] = 1e6 * run.plant.dt / loop
        doc["bare_realtime_factor"][plant] = 1e6 * run.plant.dt / bare
        doc["spread"][plant] = {"closed_loop_us": _spread(loops), "bare_us": _spread(bares),
                                "logging_pct": _spread(logs)}
        logging += logs
        progress(f"{plant:<14} bare {bare:6.2f} us/step ({1e6 * run.plant.dt / bare:5.0f}x real "
                 f"time)   closed loop {loop:6.2f} us/step ({1e6 * run.plant.dt / loop:5.1f}x)   "
                 f"ratio {loop / bare:5.2f}   logging +{statistics.median(logs):4.1f} %")
    # SPEC 12's single figure: the paper's plant (replayed_grf); each plant's is beside it
    doc["bare_us_per_step"] = doc["bare_us_per_step_by_plant"]["replayed_grf"]
    times = controller_times(run)
    doc["logging_overhead_pct"] = statistics.median(logging)
    doc["controller_step_median_us"] = float(np.median(times))
    doc["controller_step_p99_us"] = float(np.percentile(times, 99))
    progress(f"controller step alone: median {doc['controller_step_median_us']:.1f} us, "
             f"p99 {doc['controller_step_p99_us']:.1f} us ({len(times)} calls)")
    return doc
