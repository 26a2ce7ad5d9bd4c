"""``fes-mujoco bench``: SPEC 13's speed figures, side by side in one process.

For each plant, on the same model (physics 0.5 ms, control 1 ms): bare physics replays the
torques a closed-loop run produced (``mj_step`` from a Python loop, SPEC 13's reference figure,
and from compiled code); the closed loop is plant (muscles, drives, GRF) plus AFSMC, compiled
(the default) and in Python (the fallback, and the loop before the compiled one); logging is
the rerun recording's time against the run's; each plant's pid loop and a run's setup beside
them. The controller step is timed alone on the states of a run; the cohort's runs/s on 1 and
on all workers; with ``validate``, the README's validate's phases (minutes). Each figure is
repeated and reported as median [min, max]; the first, untimed run of each plant compiles the
loop and samples the reference.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from fes_mujoco.constants import CONTROL_DT, PHYSICS_DT
from fes_mujoco.sim import compiled as compiled_step
from fes_mujoco.sim.closed_loop import replay_torques
from fes_mujoco.sim.controller_registry import make_controller
from fes_mujoco.studies.runner import RunSpec, execute

PLANTS = ("replayed_grf", "contact", "biped")
OTHER_CONTROLLERS = ("pid",)  # timed in the compiled loop beside afsmc on each plant
SETUP_LIMIT_MS = 5.0  # issue 25: a run's setup when the body changes
SETUP_PATIENTS = 20  # patients whose runs time the setup, the body changing
LOOP_LIMIT_RATIO = 1.5  # issue 25: a closed loop within this of bare compiled physics
VALIDATE_LIMIT_S = {"warm": 90.0, "cold": 180.0}  # issue 25: the README's validate
CONTROLLER_PLANT = "contact"  # the plant whose run's states time the controller step alone
LOOPS = ("compiled", "python")
COHORT_PATIENTS = 400  # patients of the cohort figure (fixed, afsmc, replayed_grf, 5 strides)


def _spread(xs: list[float]) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def _fmt(s: dict) -> str:
    return f"{s['median']:6.2f} [{s['min']:.2f}, {s['max']:.2f}]"


def bare_physics(run, repeats: int, compiled: bool = False) -> list[float]:
    """µs per physics step of the run's model replaying its recorded torques, stepped by
    ``mj_step`` from Python, or (``compiled``) by mj_step1 + mj_step2 from compiled code."""
    plant = run.plant
    m, d = plant.model, plant.data
    legs = run.trace.legs or (run.trace,)
    torques = np.repeat(np.hstack([t.torque for t in legs]), plant.n_substeps, axis=0)
    ids = [a for li in plant.leg_addresses()[0] for a in li["actuators"]] \
        if plant.legs > 1 else plant.muscle_actuators
    out = []
    if compiled and not replay_torques(plant, torques[:0]):  # compile untimed
        return []
    for _ in range(repeats):
        plant.reset()
        ctrl = d.ctrl
        start = time.perf_counter()
        if compiled:
            replay_torques(plant, torques)
        else:
            for row in torques:
                ctrl[ids] = row
                mujoco.mj_step(m, d)
        out.append(1e6 * (time.perf_counter() - start) / len(torques))
    return out


def controller_times(run, samples: int = 5000, use_jit: bool = True) -> np.ndarray:
    """Per-call µs of the controller's step on the states of the run."""
    ctrl = make_controller(run.spec.controller, run.plant, run.spec.memberships)
    if not use_jit:
        ctrl.use_jit = False
        ctrl.reset()
    tr = run.trace
    x = np.column_stack([tr.q[:, 0], tr.qd[:, 0], tr.q[:, 1], tr.qd[:, 1]]).tolist()
    ref = run.plant.ref
    n = min(samples, len(x))
    k = run.plant.n_substeps
    refs = [((ref.knee[i * k], ref.hip[i * k]), (ref.knee_d[i * k], ref.hip_d[i * k]),
             (ref.knee_dd[i * k], ref.hip_dd[i * k])) for i in range(n)]
    out = np.empty(n)
    clock = time.perf_counter
    loads = tr.grf[:, 1].tolist()  # the foot switch, for a controller that reads it
    sensed = bool(getattr(ctrl, "sensors", ()))
    for i in range(n):
        start = clock()
        if sensed:
            ctrl.step(0.0, x[i], refs[i], {"foot_load": loads[i]})
        else:
            ctrl.step(0.0, x[i], refs[i])
        out[i] = clock() - start
    return 1e6 * out


def _timed_runs(plant: str, strides: int, repeats: int, compiled: bool, rrd: bool,
                controller: str = "afsmc", setups: list | None = None):
    """(last run, µs per physics step of each run's loop, logging % of each); ``setups``: a
    list given gets each run's setup, ms."""
    loops, logs, run = [], [], None
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            run = execute(RunSpec(controller=controller, plant=plant, strides=strides),
                          compiled=compiled, rrd=Path(tmp) / "b.rrd" if rrd else None)
        timing = run.result["timing"]
        steps = len(run.trace.t) * run.plant.n_substeps
        loops.append(1e6 * timing["wall_s"] / steps)
        if setups is not None:
            setups.append(1e3 * timing["setup_s"])
        if rrd:
            logs.append(100 * timing["logging_s"] / timing["wall_s"])
    return run, loops, logs


def setup_times(plant: str, patients: int = SETUP_PATIENTS, strides: int = 5,
                controller: str = "afsmc") -> list[float]:
    """ms of each run's setup (``execute``'s ``setup_s``) when the body changes every run, as
    in a cohort: ``patients`` patients of the population on one template, after an untimed
    first run (the loop compiled, the per-process caches filled)."""
    from fes_mujoco.gait.template import load_template
    from fes_mujoco.patient.population import sample_patients

    template = load_template()
    out = []
    for i, p in enumerate(sample_patients(patients + 1, seed=1)):
        run = execute(RunSpec(controller=controller, plant=plant, strides=strides,
                              convergence=False), p.subject, template)
        if i:
            out.append(1e3 * run.result["timing"]["setup_s"])
    return out


def cohort_speed(patients: int = COHORT_PATIENTS, strides: int = 5, workers=(1, None),
                 progress=print) -> dict:
    """The cohort engine's figures: runs per second (the batches' phase; and the whole
    command, cluster start included) on 1 worker and on one per core, side by side, with
    setup's share of a run and the workers' memory; the same patients each time."""
    from fes_mujoco.patient.population import sample_patients
    from fes_mujoco.studies.cohort import cohort
    from fes_mujoco.studies.engine import default_workers

    people = sample_patients(patients)
    out = {"patients": patients, "strides": strides, "by_workers": {}}
    batch = max(1, min(25, patients // (2 * default_workers())))
    for w in workers:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            summary = cohort(Path(tmp), people, strides=strides, workers=w, batch_runs=batch,
                             figures=False, command="bench")
            wall = time.perf_counter() - start
        n = summary["workers"]
        out["by_workers"][n] = {
            "runs_per_s": summary["runs_per_s"], "command_runs_per_s": patients / wall,
            "command_s": wall, "engine_start_s": summary["engine_start_s"],
            "setup_share": summary["setup_share"],
            "setup_share_warm": summary["setup_share_warm"],
            "mean_setup_s": summary["mean_setup_s"], "mean_loop_s": summary["mean_loop_s"],
            "first_run_s": summary["first_run_s"],
            "peak_rss_mb": max(m[-1]["peak_rss_mb"]
                               for m in summary["worker_memory"].values())}
        r = out["by_workers"][n]
        progress(f"cohort, {n} worker(s): {r['runs_per_s']:6.1f} runs/s "
                 f"({r['command_runs_per_s']:.1f} for the whole command, {wall:.1f} s with "
                 f"{r['engine_start_s']:.1f} s of engine start); setup "
                 f"{100 * r['setup_share']:.0f} % of a run ({100 * r['setup_share_warm']:.0f} % "
                 f"after the first; {1e3 * r['mean_setup_s']:.1f} ms, loop "
                 f"{1e3 * r['mean_loop_s']:.1f} ms a run), worker peak RSS "
                 f"{r['peak_rss_mb']:.0f} MB")
    counts = sorted(out["by_workers"])
    if len(counts) > 1:
        one, most = out["by_workers"][counts[0]], out["by_workers"][counts[-1]]
        out["speedup"] = most["runs_per_s"] / one["runs_per_s"]
        progress(f"cohort: {counts[-1]} workers give {out['speedup']:.2f}x the runs/s of "
                 f"{counts[0]}")
    return out


def bench(strides: int = 5, repeats: int = 3, progress=print,
          cohort_patients: int = COHORT_PATIENTS, validate: bool = False) -> dict:
    doc = {"strides": strides, "repeats": repeats, "physics_dt": PHYSICS_DT,
           "control_dt": CONTROL_DT, "loop": compiled_step.REASON, "bare_us_per_step": None,
           "bare_us_per_step_by_plant": {}, "bare_compiled_us_per_step_by_plant": {},
           "closed_loop_us_per_step": {}, "python_loop_us_per_step": {}, "ratio_to_bare": {},
           "ratio_to_bare_compiled": {}, "realtime_factor": {}, "python_loop_realtime_factor": {},
           "bare_realtime_factor": {}, "logging_overhead_pct_by_plant": {}, "spread": {}}
    doc.update(setup_ms_per_run={}, setup_ms_per_run_fresh={},
               closed_loop_us_per_step_by_controller={})
    logging = []
    runs = {}
    for plant in PLANTS:
        _timed_runs(plant, 1, 1, True, True)  # compile, load caches, import rerun: untimed
        setups: list[float] = []
        run, loops, logs = _timed_runs(plant, strides, repeats, True, True, setups=setups)
        runs[plant] = run
        by_controller = {"afsmc": statistics.median(loops)}
        for name in OTHER_CONTROLLERS:
            _timed_runs(plant, 1, 1, True, False, name)  # its kernel compiled: untimed
            by_controller[name] = statistics.median(
                _timed_runs(plant, strides, repeats, True, False, name, setups)[1])
        doc["setup_ms_per_run_fresh"][plant] = _spread(setups)
        doc["setup_ms_per_run"][plant] = _spread(setup_times(plant, strides=strides))
        doc["closed_loop_us_per_step_by_controller"][plant] = by_controller
        _, py_loops, _ = _timed_runs(plant, strides, repeats, False, False)
        bares = bare_physics(run, repeats)
        bares_c = bare_physics(run, repeats, compiled=True)
        loop, bare = statistics.median(loops), statistics.median(bares)
        dt_us = 1e6 * run.plant.dt
        spread = {"closed_loop_us": _spread(loops), "python_loop_us": _spread(py_loops),
                  "bare_us": _spread(bares), "logging_pct": _spread(logs)}
        doc["closed_loop_us_per_step"][plant] = loop
        doc["python_loop_us_per_step"][plant] = statistics.median(py_loops)
        doc["bare_us_per_step_by_plant"][plant] = bare
        doc["ratio_to_bare"][plant] = loop / bare
        doc["realtime_factor"][plant] = dt_us / loop
        doc["python_loop_realtime_factor"][plant] = dt_us / statistics.median(py_loops)
        doc["bare_realtime_factor"][plant] = dt_us / bare
        doc["logging_overhead_pct_by_plant"][plant] = statistics.median(logs)
        if bares_c:
            spread["bare_compiled_us"] = _spread(bares_c)
            doc["bare_compiled_us_per_step_by_plant"][plant] = statistics.median(bares_c)
            doc["ratio_to_bare_compiled"][plant] = loop / statistics.median(bares_c)
        doc["spread"][plant] = spread
        logging += logs
        progress(f"{plant}  (us per physics step, median [min, max] of {repeats})")
        progress(f"  bare mj_step, Python loop   {_fmt(spread['bare_us'])}   "
                 f"{dt_us / bare:5.0f}x real time")
        if bares_c:
            progress(f"  bare mj_step, compiled      {_fmt(spread['bare_compiled_us'])}")
        progress(f"  closed loop, {run.trace.loop:<8}      {_fmt(spread['closed_loop_us'])}   "
                 f"{dt_us / loop:5.1f}x real time   {loop / bare:4.2f}x bare")
        py = statistics.median(py_loops)
        progress(f"  closed loop, python        {_fmt(spread['python_loop_us'])}   "
                 f"{dt_us / py:5.1f}x real time   {py / bare:4.2f}x bare")
        if bares_c:
            bare_c = statistics.median(bares_c)
            for name, us in by_controller.items():
                progress(f"  closed loop, {name:<6} compiled {us:6.2f}   "
                         f"{us / bare_c:4.2f}x bare compiled (limit {LOOP_LIMIT_RATIO:g}x)")
        progress(f"  setup per run, body changing {_fmt(doc['setup_ms_per_run'][plant])} ms "
                 f"(limit {SETUP_LIMIT_MS:g} ms; {SETUP_PATIENTS} patients, one template)")
        progress(f"  setup per run, fresh        {_fmt(doc['setup_ms_per_run_fresh'][plant])} ms "
                 f"(a run's own subject file and template read; afsmc and "
                 f"{', '.join(OTHER_CONTROLLERS)})")
        progress(f"  rerun logging               +{_fmt(spread['logging_pct'])} % of the loop")
    # SPEC 12's single figure: the paper's plant (replayed_grf); each plant's is beside it
    doc["bare_us_per_step"] = doc["bare_us_per_step_by_plant"]["replayed_grf"]
    doc["logging_overhead_pct"] = statistics.median(logging)
    for name, use_jit in (("controller", True), ("controller_plain", False)):
        times = controller_times(runs[CONTROLLER_PLANT], use_jit=use_jit)
        doc[f"{name}_step_median_us"] = float(np.median(times))
        doc[f"{name}_step_p99_us"] = float(np.percentile(times, 99))
    progress(f"controller step alone: median {doc['controller_step_median_us']:.1f} us, "
             f"p99 {doc['controller_step_p99_us']:.1f} us (plain Python step: median "
             f"{doc['controller_plain_step_median_us']:.1f}, p99 "
             f"{doc['controller_plain_step_p99_us']:.1f})")
    if cohort_patients:
        doc["cohort"] = cohort_speed(cohort_patients, strides, progress=progress)
    if validate:
        doc["validate"] = validate_phases(progress=progress)
    return doc


def validate_phases(progress=print, **kwargs) -> dict:
    """The README's ``validate`` (every plant, recordings of seed 0; ``kwargs``: validate's
    own, e.g. ``quick``) into a temporary folder: its phases' seconds and what its runs
    spent, beside issue 25's limits for the whole command. Minutes: ``bench --validate``."""
    from fes_mujoco.sim.plants import plant_names
    from fes_mujoco.studies.validate import validate

    timings: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        code, results = validate(list(plant_names(mujoco=True)), Path(tmp),
                                 recordings=kwargs.pop("recordings", True),
                                 workers=kwargs.pop("workers", None), command="bench",
                                 timings=timings, **kwargs)
        wall = time.perf_counter() - start
    out = {"wall_s": wall, "exit_code": code, "runs": len(results), **timings}
    limits = ", ".join(f"{v:g} s {k} cache" for k, v in VALIDATE_LIMIT_S.items())
    progress(f"validate: {wall:.1f} s in all (limit {limits}), {len(results)} Table 1 runs")
    for name, seconds in timings.get("phases_s", {}).items():
        progress(f"  phase {name:<24} {seconds:7.1f} s")
    parts = timings.get("runs_summed_s", {})
    if parts:
        progress("  the runs' time summed over them: " + ", ".join(
            f"{k} {v:.1f} s" for k, v in parts.items()))
    return out
