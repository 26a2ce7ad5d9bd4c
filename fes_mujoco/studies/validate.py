"""``fes-mujoco validate``: every scenario for every controller on the chosen plants, written
as results.json (after each run, so a failure loses nothing), report.md and figures, into an
output folder that is whole or says it is not (``io.OutputFolder``, run.json)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from fes_mujoco import limits
from fes_mujoco.evaluation.table import Column, write_results, write_timeseries
from fes_mujoco.evaluation.targets import (
    BASELINE_CONTROLLER,
    TARGET_CONTROLLER,
    checks,
    emg_claims,
    envelope_point,
    make_row,
)
from fes_mujoco.gait.template import load_template
from fes_mujoco.patient.subject import default_subject
from fes_mujoco.sim.controller_registry import controller_names, controller_spec
from fes_mujoco.sim.nominal import MEMBERSHIPS
from fes_mujoco.sim.plants import make_plant
from fes_mujoco.sim.scenarios import (
    PAPER_DISTURBANCE_NM,
    QUICK_STRIDES,
    SCENARIOS,
    STRIDES,
    disturbance_rule,
    scenario_spec,
    window_demands,
)
from fes_mujoco.studies.engine import Engine, default_workers
from fes_mujoco.studies.figures import (
    disturbance_windows,
    draw_emg,
    draw_run,
    draw_strides,
    envelope_figure,
    figure_bytes,
)
from fes_mujoco.studies.io import JsonList, OutputFolder, Progress
from fes_mujoco.studies.recording import recording_id
from fes_mujoco.studies.report import markdown
from fes_mujoco.studies.runner import (
    RunSpec,
    check_cache_for,
    check_memory,
    control_steps,
    execute_light,
    preflight,
    refusal,
)

SEEDS = 5  # every Table 1 row over seeds 0..4 (SPEC 12)
QUICK_SEEDS = 2  # --quick
# Leave-one-out ablation of afsmc's departures and the sensitivity to the fuzzy partition and to
# a wrong input-gain prior: (label, controller, changes), each run in every ABLATION_SCENARIOS
# entry over the seeds, on replayed_grf
ABLATIONS = (
    ("afsmc (all departures)", "afsmc", {}),
    ("without the box allocation (per-joint clipping)", "afsmc", {"allocation": "clip"}),
    ("reallocation instead of the box allocation", "afsmc", {"allocation": "reallocate"}),
    ("freeze anti-windup instead of the augmented error", "afsmc", {"antiwindup": "freeze"}),
    ("without anti-windup", "afsmc", {"antiwindup": "none"}),
    ("without the box allocation and with the freeze (issue 3's afsmc)", "afsmc",
     {"allocation": "clip", "antiwindup": "freeze"}),
    ("without the boundary layer", "afsmc", {"boundary_layer": None}),
    ("without the lead", "afsmc", {"lead_s": 0.0}),
    ("without the input-gain prior", "afsmc", {"g_prior": None}),
    ("with the paper's adaptation rates", "afsmc", {"eta_f": 0.45, "eta_g": 0.45}),
    ("prior x 0.5", "afsmc", {"g_prior_scale": 0.5}),
    ("prior x 2", "afsmc", {"g_prior_scale": 2.0}),
    ("2 memberships per input", "afsmc", {"memberships": 2}),
    ("4 memberships per input", "afsmc", {"memberships": 4}),
    ("paper's law and values", "afsmc_paper", {}),
    ("with the corrective control in the boundary layer (issue 24)", "afsmc",
     {"corrective_layer": True}),
    ("without the stimulator's ramp and minimum burst (issue 24)", "afsmc",
     {"stim_rate_limit": None, "stim_min_burst_s": 0.0}),
)
# (label, scenario, push as a multiple of SPEC 8's magnitude or None)
ABLATION_SCENARIOS = (("fixed", "fixed", None), ("disturbance", "disturbance", 1.0),
                      ("disturbance x 2", "disturbance", 2.0),
                      ("time_varying", "time_varying", None), ("fatigue", "fatigue", None))
# (label, controller, noise level): the process noise's part, on replayed_grf/fixed
NOISE_ABLATIONS = (
    ("afsmc, no process noise", "afsmc", "off"),
    ("afsmc, strict noise", "afsmc", "strict"),
    ("paper's law, no process noise", "afsmc_paper", "off"),
    ("optimal_lambda0, with process noise", "optimal_lambda0", "paper"),
    ("optimal_lambda0.001, with process noise", "optimal_lambda0.001", "paper"),
)
ENVELOPE_FACTORS = (0.5, 1.0, 1.5, 2.0, 3.0)  # of the row's push; the paper's 150 N·m beside
ENVELOPE_CONTROLLERS = (TARGET_CONTROLLER, BASELINE_CONTROLLER)
STRIDE_FIGURES = {"fixed": True, "fatigue": True}
"""Scenarios whose seed-0 runs also get the mean-over-strides figure (the paper's figure 3:
strides alike, or slowly changing)."""
EMG_FIGURE_SCENARIO = "fixed"  # its seed-0 runs get the figure 3 with EMG bars (figures.draw_emg)
ABLATION_LABEL = Column("label", "string", "", "ablation variant and scenario (report.md)",
                        ("label",))


def check_before_work(specs: list[RunSpec], template, recordings: bool,
                      max_memory_gb: float | None = None, resolve: bool = False,
                      subject=None) -> int:
    """Refuse, before any run or solve, runs over the memory limit and optimal-control
    solves whose cache cannot be written; returns about how many bytes the runs will write."""
    need = 0
    for spec in specs:
        check_memory(spec, template, recordings, max_memory_gb)
        need += limits.OUTPUT_BYTES_PER_RESULT + (
            control_steps(spec, template) * limits.OUTPUT_BYTES_PER_RECORDED_STEP
            if recordings else 0)
    check_cache_for(specs, subject, template, resolve)
    return need


def validate(plants: list[str], out: Path, quick: bool = False, seeds: int | None = None,
             subject=None, template=None, figures: bool = True, command: str = "",
             controllers: tuple[str, ...] | None = None,
             ablations: bool = True, envelope: bool = True,
             recordings: bool = False, resolve: bool = False, timeseries: bool = False,
             inputs: dict | None = None, max_memory_gb: float | None = None,
             workers: int | None = 0, scheduler: str | None = None,
             foot=None, timings: dict | None = None) -> tuple[int, list[dict]]:
    """Run everything over seeds 0..seeds-1 (SEEDS, or QUICK_SEEDS with ``quick``) into the
    output folder ``out`` (``io.OutputFolder``: locked, manifest ``run.json`` first and
    completed last, every file atomic); returns (exit code: 0 all checks pass, 1 some fail;
    the results of the Table 1 runs). ``controllers``: names, import paths or entry points
    (default: the built-in ones); ``ablations``: the ablation rows of ``controllers``.
    ``workers``, ``scheduler``: where the runs go (``engine.Engine``: 0 in this process,
    None one worker per core); the results are the same but for their timing. ``foot``: a
    saved foot and floor (``calibrate --out``) for the foot plants' runs in place of fitting
    one. ``timings``: a dict given is filled with where the time went (``bench --validate``):
    ``phases_s`` each phase's seconds, ``runs_summed_s`` the runs' setup, loops, convergence
    companions and recordings summed over the runs (``runs_note``'s), written nowhere."""
    controllers = controller_names() if controllers is None else controllers
    template = template or load_template()
    strides = QUICK_STRIDES if quick else STRIDES
    seeds = tuple(range(seeds if seeds is not None else QUICK_SEEDS if quick else SEEDS))
    specs = [RunSpec(controller=c, plant=p, scenario=s, seed=k, strides=strides[s], foot=foot)
             for p in plants for c in controllers for s in SCENARIOS
             if (controller_spec(c).scenarios is None or s in controller_spec(c).scenarios)
             and refusal(c, p) is None for k in seeds]
    for p in plants:  # say what a plant does not run, once
        for c in controllers:
            why = refusal(c, p)
            if why is not None:
                print(f"fes-mujoco: validate skips {c} on {p}: {why}", file=sys.stderr)
    preflight(specs, subject, template)  # a user's controller that cannot run stops us here
    need = check_before_work(specs, template, recordings, max_memory_gb, resolve, subject)
    drawn = [s for s in specs if controller_spec(s.controller).checked and s.seed == seeds[0]]
    if figures:  # each PNG and SVG pair
        need += 2 * limits.OUTPUT_BYTES_PER_FIGURE * (1 + sum(
            1 + STRIDE_FIGURES.get(s.scenario, False) + (s.scenario == EMG_FIGURE_SCENARIO)
            for s in drawn))
    chosen = [a for a in ABLATIONS if a[1] in controllers] if ablations else []
    noise_rows = [a for a in NOISE_ABLATIONS if a[1] in controllers] if ablations else []
    stride = template.stride_time
    later = []  # the envelope's and the ablation's runs, s of simulation each, for the ETA
    if envelope:
        later += [STRIDES["disturbance"] * stride] * (
            (len(ENVELOPE_FACTORS) + 1) * len(ENVELOPE_CONTROLLERS) * len(seeds))
    later += [strides[s] * stride for _ in chosen for _, s, _ in ABLATION_SCENARIOS
              for _ in seeds]
    later += [strides["fixed"] * stride] * (len(noise_rows) * len(seeds))
    progress = Progress([s.strides * stride for s in specs] + later)
    saved, figs = JsonList(), []  # results.json, each result encoded once
    results = saved.items
    with OutputFolder(out, command, need_bytes=need) as folder, \
            Engine(workers, scheduler) as engine:
        shared = (engine.share(subject), engine.share(template))
        solve_missing(specs, subject, template, engine, progress, resolve)
        progress.phase("runs", runs=len(specs), about="Table 1 rows with their convergence "
                       "companions" + (", recordings of seed 0" if recordings else ""))
        figures_s = writing_s = 0.0
        sizes = []  # bytes of each recording
        labels = [f"{s.controller} {s.plant} {s.scenario} seed {s.seed}" for s in specs]
        wants = [(recordings and s.seed == seeds[0], timeseries,
                  (label, f"{controller_spec(s.controller).slug}_{s.plant}_{s.scenario}",
                   STRIDE_FIGURES.get(s.scenario, False), s.scenario == EMG_FIGURE_SCENARIO)
                  if figures and s in drawn else None)
                 for s, label in zip(specs, labels, strict=True)]
        runs = engine.ordered(_run_one, list(zip(specs, wants, strict=True)), *shared,
                              progress=progress, labels=labels, resolve=resolve,
                              inputs=inputs, max_memory_gb=max_memory_gb)
        for spec, label, (run, data, (pictures, drawing_s)) in zip(specs, labels, runs,
                                                                  strict=True):
            key = recording_id(spec.scenario, spec.plant, spec.seed, spec.controller)
            saved.append(run.result)
            folder.write_json("results.json", saved, "the results so far")  # JSON first
            if not run.result["completed"]:
                print(f"fes-mujoco: {label} stopped at t = {run.result['stop']['t']:.4f} s: "
                      f"{run.result['stop']['signal']}", file=sys.stderr)
            if data is not None:  # then the recording, then the results
                start = time.perf_counter()
                path = folder.write_bytes(f"recordings/{key}.rrd", data, "the recording")
                run.result["timing"]["logging_s"] += time.perf_counter() - start
                writing_s += time.perf_counter() - start
                run.result["recording"] = str(path)
                sizes.append(len(data))
            if timeseries:
                path = write_timeseries(run.trace, f"timeseries/{key}.parquet",
                                        {k: run.result[k] for k in ("controller", "plant",
                                                                    "scenario", "seed")},
                                        folder)
                run.result["timeseries"] = str(path)
            if data is not None or timeseries:
                saved.refresh()
                folder.write_json("results.json", saved, "the results so far")
            start = time.perf_counter()
            for name, picture in pictures:  # drawn where the run ran
                folder.write_bytes(name, picture, "the figure")
                if name.endswith(".png"):
                    figs.append(name)
            figures_s += drawing_s + time.perf_counter() - start
        progress.end_phase(runs_note(results, figures_s, writing_s, sizes))
        if envelope:
            progress.phase("envelope", runs=(len(ENVELOPE_FACTORS) + 1)
                           * len(ENVELOPE_CONTROLLERS) * len(seeds))
        points = run_envelope(folder, seeds, subject, template, progress, inputs, engine) \
            if envelope else []
        if points and figures:
            envelope_figure(points, "envelope", folder)
            figs.append("envelope.png")
        if ablations:
            progress.phase("ablation", runs=len(seeds) * (
                len(chosen) * len(ABLATION_SCENARIOS) + len(noise_rows)))
        ablation = run_ablations(folder, seeds, strides, subject, template, progress,
                                 resolve, chosen, noise_rows, inputs, engine) if ablations else {}
        progress.phase("report", about="tables, checks, report.md")
        write_results(results, "results", out=folder)
        found = checks(results, points)
        claims = emg_claims(results)
        folder.write_json("checks.json", {"checks": [c.as_dict() for c in found],
                                          "all_passed": all(c.passed for c in found),
                                          "paper_claims": claims})
        folder.write_text("report.md", markdown(
            results, found, plants, figs, command, ablation,
            capacity_notes(subject, template, seeds, strides), points, claims))
        failed = [c for c in found if not c.passed]
        progress.close()
        if timings is not None:
            timings.update(phases_s=dict(progress.phase_s),
                           runs_summed_s=runs_summed(results, figures_s))
        folder.exit_code = 1 if failed else 0
    return folder.exit_code, results


def runs_summed(results: list[dict], figures_s: float = 0.0) -> dict[str, float]:
    """The runs' seconds summed over them (over every worker: on a cluster the sum exceeds
    the phase's wall time): setup, loops, convergence companions, recordings, figures."""
    t = [r["timing"] for r in results]
    return {"setup": sum(x["setup_s"] for x in t), "loops": sum(x["wall_s"] for x in t),
            "companions": sum(x["convergence_run_s"] for x in t),
            "recordings": sum(x.get("logging_s", 0.0) for x in t), "figures": figures_s}


def runs_note(results: list[dict], figures_s: float = 0.0, writing_s: float = 0.0,
              sizes: tuple[int, ...] = ()) -> str:
    """Where the runs phase's time went (``runs_summed``): setup, loops, convergence
    companions, recordings (encoding and writing; ``sizes``, bytes of each) and figures."""
    s = runs_summed(results, figures_s)
    parts = [f"setup {_secs(s['setup'])}", f"loops {_secs(s['loops'])}",
             f"convergence companions {_secs(s['companions'])}"]
    if sizes:
        parts.append(f"recordings {_secs(s['recordings'])} "
                     f"({len(sizes)} files, {sum(sizes) / 1e6:.1f} MB; writing "
                     f"{_secs(writing_s)})")
    if figures_s:
        parts.append(f"figures {_secs(figures_s)}")
    return "summed over the runs: " + ", ".join(parts)


def _secs(seconds: float) -> str:
    return f"{seconds:.1f} s"


def _solve_entry(item, subject, template):
    """One optimal-control solution into the cache (a task for the engine): its seconds."""
    from fes_mujoco.sim import optimal_setup

    plant_name, config, duration, lambda_oc, threads = item
    plant = make_plant(plant_name, subject or default_subject(), template, config)
    return optimal_setup.solve_cached(plant, duration, lambda_oc, threads=threads)[0].solve_s


def solve_threads(workers: int, solves: int) -> int:
    """Threads per optimal-control solve: the engine's workers shared among the solves (the
    runs wait for them, so a worker that has no solve of its own would idle); 1 when there are
    as many solves as workers or more. Same solution to the bit (``optimal.solve``); measured
    on 2 cores, one solve on 2 threads 157 -> 90 s."""
    return max(1, workers // max(1, solves))


def solve_missing(specs: list[RunSpec], subject, template, engine: Engine, progress,
                  resolve: bool = False) -> None:
    """The phase of the optimal-control solves: every solution ``specs`` need that the cache
    lacks, solved once each before the runs (on the engine's workers side by side, where two
    workers would otherwise both solve the first one they meet), so the runs read them from the
    cache. With ``resolve`` the runs solve again themselves, as asked."""
    from fes_mujoco.sim import optimal_setup

    if resolve:
        if any(controller_spec(s.controller).lambda_oc is not None for s in specs):
            progress.phase("optimal-control solves", about="--resolve: each optimal-control "
                           "run solves again within the runs")
            progress.end_phase()
        return
    todo, seen, asked = [], set(), set()
    for spec in specs:
        lambda_oc = controller_spec(spec.controller).lambda_oc
        item = (spec.plant, spec.plant_config(), control_steps(spec, template) * spec.control_dt,
                lambda_oc)
        if lambda_oc is None or item in asked:  # seeds and scenarios of one horizon: one
            continue
        asked.add(item)
        plant = make_plant(spec.plant, subject or default_subject(), template, item[1])
        path, key, n = optimal_setup.entry_path(plant, item[2], lambda_oc)
        if path in seen:
            continue
        seen.add(path)
        if optimal_setup.read_cached(path, key, n) is None:
            todo.append(item)
    if not seen:
        return
    progress.phase("optimal-control solves", items=len(todo), unit="solves",
                   about=f"{len(seen) - len(todo)} of {len(seen)} solutions cached")
    solve_s = 0.0
    threads = solve_threads(default_workers() if engine.local else engine.n_workers, len(todo))
    todo = [(*item, threads) for item in todo]
    for _, seconds in engine.unordered(_solve_entry, todo, engine.share(subject),
                                       engine.share(template)):
        solve_s += seconds
        progress.advance()
    progress.end_phase(f"IPOPT {_secs(solve_s)} summed, {threads} thread(s) a solve"
                       if todo else "")



def _run_one(item, subject, template, progress=None, resolve=False, inputs=None,
             max_memory_gb=None):
    """One validate run on the engine: (Run without plant, its recording's bytes or None, (its
    figures as (file name, bytes), the seconds they took to draw)). ``item``: (spec,
    (recording?, keep the trace?, figures: None or (title, file stem, the strides' figure
    too?, the EMG figure too?))). The figures are drawn here, so that on a cluster the workers
    draw them side by side and the traces stay there."""
    spec, (recording, keep_trace, draw) = item
    run, data = execute_light(spec, subject, template, progress, resolve=resolve,
                              inputs=inputs, recording=recording,
                              keep_trace=keep_trace or draw is not None,
                              max_memory_gb=max_memory_gb)
    start, pictures = time.perf_counter(), []
    if draw is not None and len(run.trace.t) > 1:
        title, stem, strides, emg = draw
        weight = (subject or default_subject()).weight_n
        template = template or load_template()
        pictures += figure_bytes(draw_run(run.trace, title, weight, disturbance_windows(
            run.scenario, run.trace.t)), stem)
        if emg:
            pictures += figure_bytes(draw_emg(
                run.trace, template.stride_time, 100 * template.toe_off_phase,
                f"{title}: mean stimulation over strides and normal-gait EMG",
                run.result["metrics"]), f"{stem}_emg")
        if strides:
            pictures += figure_bytes(draw_strides(run.trace, template.stride_time,
                                                  f"{title}: mean over strides"),
                                     f"{stem}_strides")
    if not keep_trace:
        run.trace = None
    return run, data, (pictures, time.perf_counter() - start)


def _results(engine: Engine, specs: list[RunSpec], labels: list[str], subject, template,
             progress, resolve: bool = False, inputs: dict | None = None):
    """The results of ``specs`` run on the engine, yielded in order (no traces, no
    recordings); every spec is sent at once, so the workers stay busy."""
    shared = (engine.share(subject), engine.share(template))
    items = [(spec, (False, False, None)) for spec in specs]
    for run, _, _ in engine.ordered(_run_one, items, *shared, progress=progress, labels=labels,
                                 resolve=resolve, inputs=inputs):
        yield run.result


def run_envelope(folder: OutputFolder, seeds, subject, template, progress,
                 inputs: dict | None = None, engine: Engine | None = None) -> list[dict]:
    """SPEC 8's envelope on replayed_grf: the disturbance at ENVELOPE_FACTORS of the row's
    magnitude and at the paper's 150 N·m, each controller of ENVELOPE_CONTROLLERS over the
    seeds (on ``engine``, or in this process); written to envelope.json."""
    plant = make_plant("replayed_grf", subject, template)
    demands = window_demands(plant)
    rule = disturbance_rule(plant, demands)
    targets = [(f, f * rule.magnitude_nm) for f in ENVELOPE_FACTORS]
    targets.append((None, PAPER_DISTURBANCE_NM))
    engine = engine or Engine(workers=0)
    cells = [(magnitude, ctrl, seed) for _, magnitude in targets
             for ctrl in ENVELOPE_CONTROLLERS for seed in seeds]
    specs = [RunSpec(controller=ctrl, scenario="disturbance", seed=seed, disturbance_nm=m,
                     convergence=False) for m, ctrl, seed in cells]
    labels = [f"envelope {m:.1f} N·m: {ctrl} seed {seed}" for m, ctrl, seed in cells]
    results = _results(engine, specs, labels, subject, template, progress, inputs=inputs)
    points = []
    for factor, magnitude in targets:
        runs = {ctrl: [next(results) for _ in seeds] for ctrl in ENVELOPE_CONTROLLERS}
        shares = [w.out_of_reach(magnitude) for w in demands]
        points.append(envelope_point(factor, magnitude, shares, runs))
        folder.write_json("envelope.json", {"rule": {"magnitude_nm": rule.magnitude_nm,
                                                     "paper_rule_nm": rule.paper_nm,
                                                     "reach_limit_nm": rule.reach_nm,
                                                     "applied": rule.applied},
                                            "points": points}, "the envelope so far")
    return points


def run_ablations(folder: OutputFolder, seeds, strides, subject, template, progress, resolve,
                  chosen=ABLATIONS, noise_rows=NOISE_ABLATIONS, inputs: dict | None = None,
                  engine: Engine | None = None) -> dict:
    """``chosen`` (of ABLATIONS) in every ABLATION_SCENARIOS entry and ``noise_rows`` (of
    NOISE_ABLATIONS) on fixed, replayed_grf, over the seeds (no companion runs; on ``engine``,
    or in this process); written to ablation.json as rows of {label, scenario: {mae_mean, max,
    atma, lost, seeds}}, and every run as a row of the flat tables ablation.parquet and .csv."""
    plant = make_plant("replayed_grf", subject, template)
    magnitude = disturbance_rule(plant).magnitude_nm
    engine = engine or Engine(workers=0)
    doc = {"columns": [c for c, _, _ in ABLATION_SCENARIOS], "controller": [], "noise": []}
    table = []

    cells = [(label, ctrl, changes, scenario, factor, None) for label, ctrl, changes in chosen
             for _, scenario, factor in ABLATION_SCENARIOS]
    cells += [(label, ctrl, {}, "fixed", None, noise) for label, ctrl, noise in noise_rows]
    specs, labels = [], []
    for label, ctrl, changes, scenario, factor, noise in cells:
        changes = dict(changes)
        memberships = changes.pop("memberships", MEMBERSHIPS)
        specs += [RunSpec(controller=ctrl, plant="replayed_grf", scenario=scenario, seed=seed,
                          strides=strides[scenario], memberships=memberships, noise=noise,
                          disturbance_nm=None if factor is None else factor * magnitude,
                          overrides=tuple(changes.items()), convergence=False)
                  for seed in seeds]
        labels += [f"ablation: {label}, {scenario} seed {seed}" for seed in seeds]
    done = _results(engine, specs, labels, subject, template, progress, resolve, inputs)

    def rows(label, scenario):
        results = [next(done) for _ in seeds]
        table.extend({**r, "label": f"{label}, {scenario}"} for r in results)
        return ablation_cell(results)

    for label, ctrl, changes in chosen:
        entry = {"label": label, "controller": ctrl, "changes": changes}
        for column, scenario, _ in ABLATION_SCENARIOS:
            entry[column] = rows(label, scenario)
        doc["controller"].append(entry)
        folder.write_json("ablation.json", doc, "the ablation rows so far")
    for label, ctrl, noise in noise_rows:
        doc["noise"].append({"label": label, "controller": ctrl, "noise": noise,
                             "fixed": rows(label, "fixed")})
        folder.write_json("ablation.json", doc, "the ablation rows so far")
    write_results(table, "ablation", extra=(ABLATION_LABEL,), out=folder)
    return doc


def ablation_cell(results: list[dict]) -> dict:
    """Mean MAE, worst max error (either joint), mean ATMA, seeds that lost the leg and the
    worst seed's full-scale spikes per stride (None where a result has none)."""
    row = make_row(results)
    spikes = [r["metrics"].get("stim_spikes_per_stride") for r in results]
    return {"mae_mean": row.mae_mean, "max": max(row.max_knee, row.max_hip), "atma": row.atma,
            "lost": len(row.lost), "seeds": list(row.seeds),
            "spikes": None if None in spikes else float(max(spikes))}


def capacity_notes(subject, template, seeds=(0,), strides=None) -> list[str]:
    """What the stimulated muscles can deliver, beside what the scenarios ask of them."""
    from fes_mujoco.patient.muscles import MUSCLES, torque_angle
    from fes_mujoco.sim.scenarios import (
        DISTURBANCE_REACH_SHARE,
        FATIGUE_FLOOR,
        NOISE_FRACTION,
        demand_along_run,
        make_scenario,
        peak_reference_torques,
        required_activation,
    )

    plant = make_plant("replayed_grf", subject, template)
    p = plant.muscles.params
    grid = [math.radians(a) for a in range(-30, 121)]
    peak = {f"{joint} {side}": max(torque_angle(getattr(getattr(p, joint), f"{side}_c"), x)
                                   for x in grid)
            for joint in ("knee", "hip") for side in ("flexor", "extensor")}
    lines = [f"Peak stimulated torque at u = 1 over -30..120 deg on {plant.subject.name}: "
             + ", ".join(f"{k} {v:.0f} N·m" for k, v in peak.items()) + "."]
    for side, sign in (("flexor", "posterior (-)"), ("extensor", "anterior (+)")):
        if peak[f"hip {side}"] < PAPER_DISTURBANCE_NM:
            lines.append(f"The paper's {sign} {PAPER_DISTURBANCE_NM:.0f} N·m push exceeds the "
                         f"hip {side}'s peak ({peak[f'hip {side}']:.0f} N·m) before any gait "
                         "torque: no stimulation in [-1, 1] can reject it.")
    demands = window_demands(plant)
    rule = disturbance_rule(plant, demands)
    shares = " and ".join(f"{100 * w.out_of_reach(rule.magnitude_nm):.1f} %" for w in demands)
    lines.append(f"Disturbance magnitude (SPEC 8): min(2 x peak free hip torque "
                 f"{rule.paper_nm:.1f} N·m, the largest push out of the muscles' reach for at "
                 f"most {100 * DISTURBANCE_REACH_SHARE:.0f} % of each window "
                 f"{rule.reach_nm:.1f} N·m) = **{rule.magnitude_nm:.1f} N·m**, set by the "
                 f"{rule.applied}; at it the push is out of reach for {shares} of the "
                 "posterior and anterior windows.")
    need = required_activation(plant)
    top = need.max(axis=0)
    end = STRIDES["fatigue"] * plant.template.stride_time
    tau = plant.subject.fatigue_tau_s
    gain_end = FATIGUE_FLOOR + (1 - FATIGUE_FLOOR) * math.exp(-end / tau)
    lines.append("Least activation that produces the reference's inverse-dynamics torque "
                 "(one muscle of a pair at a time, no noise): peak "
                 + ", ".join(f"{m} {a:.2f}" for m, a in zip(MUSCLES, top, strict=True))
                 + f"; mean of the four {100 * need.mean():.1f} % (the floor under ATMA).")
    worst = float(top.max())
    if worst / gain_end > 1:
        t_out = -tau * math.log((worst - FATIGUE_FLOOR) / (1 - FATIGUE_FLOOR)) \
            if worst > FATIGUE_FLOOR else math.inf
        name = MUSCLES[int(top.argmax())]
        lines.append(f"Fatigue: the gain is {gain_end:.2f} after {STRIDES['fatigue']} strides "
                     f"({end:.1f} s); the {name} then needs an activation of "
                     f"{worst / gain_end:.2f} at its peak: out of reach from t = {t_out:.1f} s "
                     "on, before any noise.")
    kn, hp = peak_reference_torques(plant)
    paper = make_scenario("fixed", plant, 0, noise="paper")[0]
    w, f = paper.noise_white_sd, paper.noise_filtered_sd
    lines.append(f"Process noise (SPEC 8, level `paper`): white SD {w[0]:.1f} N·m (knee), "
                 f"{w[1]:.1f} N·m (hip), {100 * NOISE_FRACTION:.0f} % of the peak reference "
                 f"torques {kn:.1f} and {hp:.1f} N·m, at 1 kHz before the 5 Hz filter; filtered "
                 f"SD {f[0]:.2f} and {f[1]:.2f} N·m (seed 0), resisted by muscle on top of the "
                 f"gait. Level `strict` (filtered SD = {100 * NOISE_FRACTION:.0f} % of peak) is "
                 "for robustness reports only.")
    lines += ["", "What each scenario asks of the muscles along the reference (inverse dynamics, "
              "passive tissue and the push at each step's muscle parameters, no noise): the "
              "least ATMA that produces it, one muscle of a pair at a time, and the share of "
              "the run in which a joint's own muscles cannot (the other joint's can still help "
              "through the coupling of the two segments).", "",
              "| scenario | seed | least ATMA % | out of reach: knee, hip (% of run) |",
              "|---|---|---|---|"]
    for name in SCENARIOS:
        # with no noise, only a varying scenario's demand depends on the seed
        for seed in (seeds if scenario_spec(name).varies_parameters else seeds[:1]):
            sc = make_scenario(name, plant, seed, (strides or STRIDES)[name], noise="off")[0]
            floor, out = demand_along_run(plant, sc)
            lines.append(f"| {name} | {seed} | {floor:.1f} | {100 * out[0]:.1f}, "
                         f"{100 * out[1]:.1f} |")
    return lines
