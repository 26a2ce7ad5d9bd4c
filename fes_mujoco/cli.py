"""The ``fes-mujoco`` command: a thin face over functions a notebook could call.

``fes-mujoco run`` runs one controller on one plant in one scenario; ``fes-mujoco validate``
runs every scenario for every controller and checks SPEC 13's targets; ``fes-mujoco summary``
(the default) builds every plant and steps each for one second under seeded pseudo-random
stimulation; ``fes-mujoco fit-template`` fits the periodic gait template from a recording.

Exit status: 0 success; 1 a target failed or a run stopped early (with its stop record); 2 bad
input or options; 3 an environment or I/O failure (disk, permissions, a lock); 4 an unexpected
exception, whose traceback is logged to a file (in the output folder, or the system's temporary
folder) that the one-line message names. ``fes-mujoco verify DIR`` checks an output folder.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from fes_mujoco import __version__, files, limits
from fes_mujoco.constants import CONTROL_DT, PHYSICS_DT
from fes_mujoco.errors import (
    EXIT_ENVIRONMENT,
    EXIT_FAILED,
    EXIT_INPUT,
    EXIT_INTERNAL,
    EngineError,
    InputError,
    OutputError,
    Terminated,
)
from fes_mujoco.evaluation.metrics import LOST_LEG_RAD
from fes_mujoco.gait.template import gait_from_files, load_template, save_template
from fes_mujoco.patient.model import ANKLE_MODES
from fes_mujoco.patient.subject import default_subject, load_subject
from fes_mujoco.sim.controller_registry import controller_names
from fes_mujoco.sim.plants import PLANTS, PlantConfig, make_plant, plant_names
from fes_mujoco.sim.scenarios import NOISE_LEVELS, SCENARIO_SPECS, SCENARIOS, STRIDES, leg_seed

SUMMARY_SECONDS = 1.0  # s of simulation per plant in the summary
CONTROLLER_HELP = (f"one of {', '.join(controller_names())}, a name registered in the "
                   "entry-point group fes_mujoco.controllers, or an import path to a factory: "
                   "mypkg.mymod:make_controller or path/to/file.py:make_controller "
                   "(docs/controllers.md)")


def _subject(args):
    return load_subject(args.subject) if args.subject else default_subject()


def _inputs(args) -> dict:
    """The input files' paths and sha256s, for the results' provenance."""
    from fes_mujoco.evaluation.results import input_files

    return input_files(Path(args.subject) if args.subject else None,
                       [Path(g) for g in args.gait] if args.gait else None)


def _template(args, subject):
    if not args.gait:
        return load_template()
    return gait_from_files(*args.gait, body_mass_kg=subject.mass_kg,
                           force_units_ok=args.force_units_ok)


def pseudo_random_stimulation(seed, n: int, hold: int = 20) -> np.ndarray:
    """(n, 2) stimulation in [-1, 1], each value held for ``hold`` control steps (``seed``:
    numpy's, an int or a sequence of ints)."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(-1.0, 1.0, size=(n // hold + 1, 2))
    return np.repeat(levels, hold, axis=0)[:n]


def _plant_config(physics_dt: float, control_dt: float) -> PlantConfig:
    limits.check_rates(physics_dt, control_dt)
    try:
        return PlantConfig(physics_dt=physics_dt, control_dt=control_dt)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def summary(args) -> int:
    config = _plant_config(args.physics_dt, args.control_dt)
    subject = _subject(args)
    template = _template(args, subject)
    print(f"subject {subject.name}: {subject.mass_kg:g} kg, {subject.height_m:g} m, "
          f"thigh {subject.thigh_length:.3f} m, shank {subject.shank_length:.3f} m")
    print(f"gait: stride {template.stride_time:.3f} s, toe off {100 * template.toe_off_phase:.1f} %"
          f", {template.provenance.get('source', '?')}")
    n = int(round(SUMMARY_SECONDS / config.control_dt))
    print(f"{'plant':<16}{'steps/s':>10}{'x real time':>13}{'peak GRF z (BW)':>17}"
          f"{'knee range (deg)':>18}  warnings")
    for name in PLANTS:
        plant = make_plant(name, subject, template, config)
        views = plant.leg_views()
        # each leg its own sequence (the scenarios' leg_seed: the first leg's is --seed's)
        u = [pseudo_random_stimulation(leg_seed(args.seed, leg), n) for leg in range(plant.legs)]
        peak, knee, diverged = 0.0, [], ""
        start = time.perf_counter()
        for i in range(n):
            try:
                plant.step_legs([row[i] for row in u])
            except (OverflowError, FloatingPointError) as exc:
                diverged = f"diverged at t = {plant.time:.3f} s ({exc})"
                break
            peak = max(peak, *(v.foot_grf()[1] for v in views))
            knee += [v.knee_angle() for v in views]
        wall = max(time.perf_counter() - start, 1e-9)
        if diverged or not knee:
            print(f"{name:<16}{'':>10}{'':>13}{'':>17}{'':>18}  {diverged or 'no steps'}")
            continue
        steps = n * plant.n_substeps / wall
        bw = subject.weight_n
        print(f"{name:<16}{steps:>10.0f}{SUMMARY_SECONDS / wall:>13.1f}{peak / bw:>17.2f}"
              f"{math.degrees(min(knee)):>8.1f} .. {math.degrees(max(knee)):<6.1f}  "
              f"{plant.warnings() or 'none'}")
    return 0


def _output_file(path: Path | None, option: str) -> None:
    """Before work: ``path`` (of ``option``) is a regular file or new, in a writable folder."""
    if path is None:
        return
    files.check_target(path, error=InputError, option=option)
    files.probe_folder(path.parent, what=f"folder of {option}")


def fit_template_cmd(args) -> int:
    _output_file(args.out, "--out")
    subject = _subject(args)
    template = gait_from_files(*args.gait, body_mass_kg=subject.mass_kg,
                               force_units_ok=args.force_units_ok)
    template.provenance["leg_length_m"] = subject.leg_length
    template.provenance["subject"] = subject.name
    template.provenance["command"] = "fes-mujoco " + " ".join(sys.argv[1:])
    save_template(template, args.out)
    print(f"wrote {args.out}: stride {template.stride_time:.4f} s, "
          f"{template.provenance['strides_averaged']} strides, harmonics {template.harmonics}")
    return 0


def calibrate_cmd(args) -> int:
    """The foot and floor fitted to the recording (SPEC 4.3), saved for --foot."""
    from fes_mujoco.gait.calibration import calibrate
    from fes_mujoco.patient.foot import save_foot

    _output_file(args.out, "--out")
    subject = _subject(args)
    template = _template(args, subject)
    foot = calibrate(template, subject)
    save_foot(foot, args.out, {"command": _command_line(), "subject": subject.name,
                               "inputs": _inputs(args),
                               "gait": template.provenance.get("source", "?")})
    print(f"wrote {args.out}: floor {1000 * foot.floor:.1f} mm, heel "
          f"({1000 * foot.heel[0]:.0f}, {1000 * foot.heel[1]:.0f}) mm r "
          f"{1000 * foot.heel[2]:.0f} mm, forefoot ({1000 * foot.toe[0]:.0f}, "
          f"{1000 * foot.toe[1]:.0f}) mm r {1000 * foot.toe[2]:.0f} mm, fit residual "
          f"{1000 * (foot.residual_rms or 0):.1f} mm RMS ({foot.source})")
    return 0


def _foot(args):
    """The saved foot of --foot, or None (fit it from the recording)."""
    from fes_mujoco.patient.foot import load_foot

    return load_foot(args.foot) if getattr(args, "foot", None) else None


def run_cmd(args) -> int:
    from fes_mujoco.studies.io import Progress, write_json
    from fes_mujoco.studies.runner import (
        RunSpec,
        check_cache_for,
        check_memory,
        execute,
        write_recording,
    )

    spec = RunSpec(controller=args.controller, plant=args.plant, scenario=args.scenario,
                   seed=args.seed, strides=args.strides, physics_dt=args.physics_dt,
                   control_dt=args.control_dt, memberships=args.memberships,
                   ankle=PLANTS[args.plant].ankle_config(args.ankle),
                   body_weight_support=args.body_weight_support, foot=_foot(args),
                   noise=args.noise, disturbance_nm=args.disturbance_nm)
    named = [(o, p) for o, p in (("--json", args.json), ("--rrd", args.rrd),
                                 ("--timeseries", args.timeseries), ("--table", args.table))
             if p is not None]
    for i, (option, path) in enumerate(named):
        for other, there in named[i + 1:]:
            if path.resolve() == there.resolve():
                raise InputError(f"{option} and {other} are the same file {path}",
                                 expected="different files")
        _output_file(path, option)
    subject = _subject(args)
    template = _template(args, subject)
    check_memory(spec, template, args.rrd is not None, args.max_memory_gb)
    check_cache_for([spec], subject, template, args.resolve)
    strides = spec.strides or STRIDES[spec.scenario]
    progress = Progress([strides * template.stride_time])
    progress.begin(f"{spec.controller} {spec.plant} {spec.scenario}")
    run = execute(spec, subject, template, progress, resolve=args.resolve,
                  max_memory_gb=args.max_memory_gb, inputs=_inputs(args))
    progress.close()
    failures: list[OutputError] = []

    def attempt(write, *what) -> None:
        try:
            write(*what)
        except OutputError as exc:
            failures.append(exc)

    if args.json:  # the result first, the recording and the tables after
        attempt(write_json, args.json, run.result)
    if args.rrd:
        attempt(write_recording, run, args.rrd)
    if args.timeseries:
        from fes_mujoco.evaluation.table import write_timeseries

        def series(path):
            write_timeseries(run.trace, path, {k: run.result[k] for k in (
                "controller", "plant", "scenario", "seed")})
            run.result["timeseries"] = str(path)

        attempt(series, args.timeseries)
    if args.table:
        from fes_mujoco.evaluation.table import write_table

        attempt(write_table, [run.result], args.table)
    if args.json and (args.rrd or args.timeseries) and not failures:
        attempt(write_json, args.json, run.result)  # again, with the files' names and times
    m = run.result["metrics"]
    print(f"{spec.controller} on {spec.plant}, {spec.scenario}, seed {spec.seed}, "
          f"{run.result['strides']} strides: MAE knee {m.get('mae_knee_deg', math.nan):.2f} deg,"
          f" hip {m.get('mae_hip_deg', math.nan):.2f} deg; ATMA {m.get('atma_pct', math.nan):.1f}"
          f" %; {run.result['timing']['realtime_factor'] or 0:.1f}x real time "
          f"({run.result['timing']['loop']} loop)")
    if m.get("lost_leg"):
        print(f"lost the leg at t = {m.get('lost_leg_s') or math.nan:.2f} s (SPEC 9: |error| "
              f"above {math.degrees(LOST_LEG_RAD):.0f} deg outside the pushes): the MAE above "
              "is of a leg out of control")
    fed = run.result["recorded_inputs"]
    print("recorded inputs in the loop: " + (", ".join(fed) if fed else "none") + " (SPEC 4.5)")
    if run.plant.legs > 1:
        print(_legs_line(m))
    if m.get("support_pulls_down_pct"):
        print(f"the pelvis support pulls the pelvis down ({m['support_min_bw']:.2f} BW at the "
              f"least) for {m['support_pulls_down_pct']:.1f} % of the run: no leg or harness "
              "can (SPEC 4.5)")
    info = run.result["config"]["scenario"]
    white, filtered = info["noise_white_sd_nm"], info["noise_filtered_sd_nm"]
    print(f"noise {info['noise_level']}: white SD {white[0]:.2f}/{white[1]:.2f} N·m, filtered "
          f"{filtered[0]:.2f}/{filtered[1]:.2f} N·m (knee/hip)")
    if "disturbance" in info:
        d = info["disturbance"]
        print(f"disturbance {d['magnitude_nm']:.1f} N·m; SPEC 8's rule: min(2x peak hip torque "
              f"{d['paper_rule_nm']:.1f}, muscle reach {d['reach_limit_nm']:.1f}) = "
              f"{d['rule_nm']:.1f} N·m ({d['rule_applied']}); out of reach for "
              + " and ".join(f"{100 * x:.0f} %" for x in d["out_of_reach_share"])
              + " of the posterior and anterior windows")
    if failures:
        raise OutputError("; and ".join(str(f) for f in failures))
    if not run.trace.completed:
        print(f"fes-mujoco: run stopped at t = {run.trace.stop['t']:.4f} s: "
              f"{run.trace.stop['signal']}" + (f"; partial result in {args.json}"
                                                if args.json else ""), file=sys.stderr)
        return EXIT_FAILED
    return 0


def _legs_line(m: dict) -> str:
    """The biped's per-leg and body figures of a result's metrics, one line."""
    def f(key, fmt=".2f"):
        v = m.get(key)
        return "n/a" if v is None else format(v, fmt)

    legs = "; ".join(
        f"{leg}: MAE {f('mae_mean_deg_' + leg)} deg, GRF z corr {f('grf_corr_z_' + leg)} RMS "
        f"{f('grf_rms_diff_z_bw_' + leg)} BW, heel strike "
        f"{f('heel_strike_pct_error_' + leg, '+.1f')} toe off "
        f"{f('toe_off_pct_error_' + leg, '+.1f')} %" for leg in ("right", "left"))
    return (f"{legs}; double support {f('double_support_pct', '.1f')} % "
            f"({f('double_support_pct_error', '+.1f')} pp); walker "
            f"{f('walker_force_rms_bw', '.3f')} BW RMS; harness min "
            f"{f('harness_force_min_n', '.1f')} N (beta {f('body_weight_support', 'g')})")


def validate_cmd(args) -> int:
    from fes_mujoco.studies.validate import validate

    plants = list(plant_names(mujoco=True)) if args.plant == "all" else [args.plant]
    subject = _subject(args)
    template = _template(args, subject)
    start = time.perf_counter()
    controllers = tuple(dict.fromkeys(tuple(args.controllers or controller_names())
                                      + tuple(args.controller)))
    code, results = validate(plants, args.out, quick=args.quick, seeds=args.seeds,
                             foot=_foot(args),
                             subject=subject, template=template, figures=not args.no_figures,
                             command=_command_line(), recordings=not args.no_rrd,
                             resolve=args.resolve, envelope=not args.no_envelope,
                             ablations=not args.no_ablations, controllers=controllers,
                             timeseries=args.timeseries, inputs=_inputs(args),
                             max_memory_gb=args.max_memory_gb, workers=args.workers,
                             scheduler=args.scheduler)
    print(f"wrote {args.out / 'results.json'} ({len(results)} runs; flat: results.parquet, "
          f"results.csv), {args.out / 'checks.json'} and {args.out / 'report.md'} in "
          f"{time.perf_counter() - start:.0f} s; "
          + ("all checks pass" if code == 0 else "SOME CHECKS FAIL (see the report)"))
    return code


def _command_line() -> str:
    return "fes-mujoco " + " ".join(sys.argv[1:]) if sys.argv[1:] else "fes-mujoco"


def compare_contact_cmd(args) -> int:
    from fes_mujoco.studies.contact_compare import compare_contact

    subject = _subject(args)
    template = _template(args, subject)
    code, doc = compare_contact(args.out, strides=args.strides, seeds=args.seeds,
                                foot=_foot(args),
                                controller=args.controller, subject=subject, template=template,
                                figures=not args.no_figures,
                                sensitivity=not args.no_sensitivity, inputs=_inputs(args),
                                command=_command_line(), max_memory_gb=args.max_memory_gb)
    failed = [c["name"] for c in doc["targets"] if not c["passed"]]
    failed += [f"biped {c['name']}" for c in doc.get("biped_targets", []) if not c["passed"]]
    print(f"wrote {args.out / 'comparison.json'} and {args.out / 'comparison.md'}; "
          + ("all contact and biped targets met" if not failed
             else "targets not met: " + ", ".join(failed)))
    return code


def cohort_cmd(args) -> int:
    from fes_mujoco.evaluation.results import input_files
    from fes_mujoco.patient.population import load_patients, sample_patients
    from fes_mujoco.studies.cohort import cohort, ran_on

    if args.patients_file is not None:
        patients = load_patients(args.patients_file)
    else:
        patients = sample_patients(args.patients, args.population_seed)
    subject = _subject(args)  # with --gait: the recording's own subject (GRF per body mass)
    template = _template(args, subject)
    scenarios = SCENARIOS if "all" in args.scenario else tuple(dict.fromkeys(args.scenario))
    reproduce = "".join(f" --gait {g}" for g in args.gait) if args.gait else ""
    reproduce += " --force-units-ok" if args.force_units_ok else ""
    start = time.perf_counter()
    summary = cohort(args.out, patients, scenarios, args.controller, args.plant, args.seeds,
                     args.strides, template, workers=args.workers, scheduler=args.scheduler,
                     batch_runs=args.batch_runs, traces=args.traces, rrd_worst=args.rrd_worst,
                     force=args.force, convergence=args.convergence, command=_command_line(),
                     inputs=input_files(args.patients_file or (
                         Path(args.subject) if args.subject else None),
                         [Path(g) for g in args.gait] if args.gait else None),
                     max_memory_gb=args.max_memory_gb,
                     reproduce=reproduce)
    shares = "; ".join(f"{s}: {100 * v['meet_mae_share']:.1f} % of patients meet the paper's "
                       f"mean MAE" for s, v in summary["shares"].items()
                       if v["meet_mae_share"] is not None)
    print(f"wrote {args.out / 'runs.parquet'} ({summary['runs']} runs, "
          f"{summary['resumed_batches']} of {summary['batches']} batches resumed) and "
          f"{args.out / 'report.md'} in {time.perf_counter() - start:.1f} s, "
          f"{ran_on(summary)}; {shares}")
    return 0


def bench_cmd(args) -> int:
    from fes_mujoco.studies.bench import bench
    from fes_mujoco.studies.io import write_json

    _output_file(args.json, "--json")
    cohort = {} if args.cohort_patients is None else {"cohort_patients": args.cohort_patients}
    doc = bench(strides=args.strides, repeats=args.repeats, validate=args.validate, **cohort)
    if args.json:
        write_json(args.json, doc)
        print(f"wrote {args.json}")
    return 0


def verify_cmd(args) -> int:
    from fes_mujoco.studies.io import MANIFEST, PARTS, verify_folder

    doc, problems = verify_folder(args.folder)
    for line in problems:
        print(f"fes-mujoco: {line}", file=sys.stderr)
    if doc is None:
        return EXIT_FAILED
    listed = set(doc["files"]) | {MANIFEST}
    extra = sorted(str(p.relative_to(args.folder)) for p in args.folder.rglob("*")
                   if p.is_file() and str(p.relative_to(args.folder)) not in listed
                   and p.relative_to(args.folder).parts[0] != PARTS)
    if extra:
        print(f"fes-mujoco: note: {len(extra)} file(s) in {args.folder} are not part of this "
              f"output: {', '.join(extra[:5])}{' ...' if len(extra) > 5 else ''}",
              file=sys.stderr)
    if problems:
        return EXIT_FAILED
    print(f"{args.folder}: complete, {len(doc['files'])} files as listed in {MANIFEST} "
          f"({doc.get('command', '?')}, finished {doc.get('finished', '?')})")
    return 0


def _number(kind, lo, hi, unit=""):
    """An argparse type: a number of ``kind`` (int or float) within [lo, hi]."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            what = "a whole number" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        try:
            limits.check_range("value", value, lo, hi, unit, whole=kind is int)
        except InputError as exc:
            raise argparse.ArgumentTypeError(f"{text}{' ' + unit if unit else ''} is out "
                                             f"of range; expected {exc.expected}") from None
        return value

    parse.__name__ = kind.__name__
    return parse


def _positive_int(text: str) -> int:
    return _number(int, 1, 2**31 - 1)(text)


_STRIDES = _number(int, *limits.STRIDES)
_PHYSICS_DT = _number(float, *limits.PHYSICS_DT_S, "s")
_CONTROL_DT = _number(float, *limits.CONTROL_DT_S, "s")
_MEMORY_GB = _number(float, 0.001, 1e6, "GB")
_SEEDS = _number(int, *limits.SEEDS)
_DISTURBANCE_NM = _number(float, *limits.DISTURBANCE_NM, "N·m")
_WORKERS = _number(int, *limits.WORKERS)
_BWS = _number(float, 0.0, 0.95)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (exit 2)."""

    def error(self, message: str):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fes-mujoco", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"fes-mujoco {__version__}")
    sub = parser.add_subparsers(dest="command")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--subject", help="subject .toml, segments .csv or a scaled OpenSim "
                        "model .osim (default: shipped)")
    common.add_argument("--gait", nargs="+", metavar="FILE",
                        help="our gait .csv, OpenSim IK + GRF .mot/.sto (+ the scaled .osim "
                        "for the hip joint centre), or a template .json")
    common.add_argument("--force-units-ok", action="store_true",
                        help="run a gait whose vertical GRF is out of band for the subject's "
                        "body weight (kgf, lbf, both feet?) anyway; the result records it")
    footed = argparse.ArgumentParser(add_help=False)
    footed.add_argument("--foot", type=Path, metavar="FOOT.json",
                        help="the foot and floor saved by fes-mujoco calibrate, in place of "
                        "fitting them to the recording again")
    memory = argparse.ArgumentParser(add_help=False)
    memory.add_argument("--max-memory-gb", type=_MEMORY_GB, metavar="GB",
                        help="refuse runs estimated to need more (default: 8, or 3/4 of this "
                        "machine's memory if less; also $FES_MUJOCO_MAX_MEMORY_GB)")
    dt_help = "s, {:g} to {:g}"
    s = sub.add_parser("summary", parents=[common], help="build each plant and step it 1 s "
                       "(each leg its own pseudo-random stimulation)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--physics-dt", type=_PHYSICS_DT, default=PHYSICS_DT,
                   help=dt_help.format(*limits.PHYSICS_DT_S))
    s.add_argument("--control-dt", type=_CONTROL_DT, default=CONTROL_DT,
                   help=dt_help.format(*limits.CONTROL_DT_S))
    s.set_defaults(func=summary)
    r = sub.add_parser("run", parents=[common, memory, footed],
                       help="one controller x plant x scenario run")
    r.add_argument("--scenario", default="fixed", choices=SCENARIOS,
                   help="SPEC 8: " + "; ".join(
                       f"{n}: {s.description} ({s.strides} strides)".replace("%", "%%")
                       for n, s in SCENARIO_SPECS.items()))
    r.add_argument("--plant", default="replayed_grf", choices=tuple(PLANTS))
    r.add_argument("--controller", default="afsmc", metavar="NAME|MODULE:FACTORY",
                   help=CONTROLLER_HELP)
    r.add_argument("--ankle", default=None, choices=ANKLE_MODES,
                   help="the contact plants' ankle: driven to the recording (idealised: "
                   "contact's default), a passive AFO (biped's default, with its stops), a "
                   "servo, or locked")
    r.add_argument("--body-weight-support", type=_BWS, default=0.0, metavar="BETA",
                   help="biped: the harness's share of the body weight, 0 to <1 (default 0: "
                   "the legs carry the whole body; 0.3: body-weight-supported training)")
    r.add_argument("--resolve", action="store_true",
                   help="optimal controllers: solve again even when a cached solution exists")
    r.add_argument("--strides", type=_STRIDES, help="default: the scenario's (SPEC 8); "
                   "{:d} to {:d}".format(*limits.STRIDES))
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--physics-dt", type=_PHYSICS_DT, default=PHYSICS_DT,
                   help=dt_help.format(*limits.PHYSICS_DT_S))
    r.add_argument("--control-dt", type=_CONTROL_DT, default=CONTROL_DT,
                   help=dt_help.format(*limits.CONTROL_DT_S))
    r.add_argument("--memberships", type=_positive_int, default=3,
                   help="fuzzy memberships per state input")
    r.add_argument("--noise", choices=NOISE_LEVELS, default=None,
                   help="process-noise level (SPEC 8): paper (default; off for the optimal-"
                   "control rows, played open loop), strict (the earlier reading), off")
    r.add_argument("--disturbance-nm", type=_DISTURBANCE_NM, default=None,
                   help="disturbance: the hip push, N·m, {:g} to {:g} (default: SPEC 8's "
                   "magnitude rule)".format(*limits.DISTURBANCE_NM))
    r.add_argument("--json", type=Path, help="write the result here")
    r.add_argument("--rrd", type=Path, help="write the rerun recording here")
    r.add_argument("--timeseries", type=Path, metavar="FILE.parquet",
                   help="write the run's time series here (docs/tables.md)")
    r.add_argument("--table", type=Path, metavar="FILE.parquet|FILE.csv",
                   help="write the result as a one-row flat table here (docs/tables.md)")
    r.set_defaults(func=run_cmd)
    v = sub.add_parser("validate", parents=[common, memory, footed], help="every scenario and "
                       "controller; report, figures, target checks")
    v.add_argument("--plant", default="all", choices=("all",) + plant_names(mujoco=True))
    v.add_argument("--quick", action="store_true", help="fewer strides (what CI runs)")
    v.add_argument("--out", type=Path, default=Path("logs/validate"))
    v.add_argument("--seeds", type=_SEEDS, default=None,
                   help="every row over seeds 0..N-1 (default 5; 2 with --quick)")
    v.add_argument("--no-figures", action="store_true")
    v.add_argument("--no-envelope", action="store_true",
                   help="skip the disturbance envelope (SPEC 8)")
    v.add_argument("--no-ablations", action="store_true", help="skip the ablation")
    v.add_argument("--resolve", action="store_true",
                   help="solve the optimal-control baselines again instead of using the cache")
    v.add_argument("--no-rrd", action="store_true",
                   help="skip the rerun recordings (OUT/recordings/*.rrd)")
    v.add_argument("--timeseries", action="store_true",
                   help="also write each run's time series (OUT/timeseries/*.parquet; about "
                        "165 MB for a full validate)")
    v.add_argument("--controller", action="append", default=[], metavar="NAME|MODULE:FACTORY",
                   help="also validate this controller (repeatable), beside the built-in ones: "
                        + CONTROLLER_HELP)
    v.add_argument("--controllers", nargs="+", metavar="NAME", choices=controller_names(),
                   help="of the built-in controllers only these (and their ablation rows); "
                        "default: all")
    v.add_argument("--workers", type=_WORKERS, default=None,
                   help="local Dask workers for the runs (default: one per core; 0: in this "
                   "process)")
    v.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask cluster (tcp://HOST:8786) instead")
    v.set_defaults(func=validate_cmd, output_folder="out")
    cc = sub.add_parser("compare-contact", parents=[common, memory, footed],
                        help="replayed GRF against real foot contact (SPEC 4.4)")
    cc.add_argument("--out", type=Path, default=Path("logs/compare-contact"))
    cc.add_argument("--strides", type=_STRIDES, default=5)
    cc.add_argument("--seeds", type=_SEEDS, default=5,
                    help="seeds 0..N-1 for the main rows (the sensitivity runs seed 0)")
    cc.add_argument("--no-sensitivity", action="store_true")
    cc.add_argument("--controller", default="afsmc", metavar="NAME|MODULE:FACTORY",
                    help=CONTROLLER_HELP + " (not an open-loop one)")
    cc.add_argument("--no-figures", action="store_true")
    cc.set_defaults(func=compare_contact_cmd, output_folder="out")
    co = sub.add_parser("cohort", parents=[common, memory],
                        help="virtual patients x scenarios x seeds on Dask, resumable, into "
                        "runs.parquet and report.md")
    who = co.add_mutually_exclusive_group()
    who.add_argument("--patients", type=_number(int, *limits.PATIENTS), default=100,
                     help="patients drawn from the population model (patient/population.py); "
                     "{:d} to {:d}, default 100".format(*limits.PATIENTS))
    who.add_argument("--patients-file", type=Path, metavar="FILE.csv|FILE.parquet",
                     help="your patient table: a row per patient, the subject file's fields "
                     "as columns (optional patient and sex)")
    co.add_argument("--population-seed", type=_number(int, *limits.POPULATION_SEED), default=0,
                    help="seed of the population model (patient i is the same for any N)")
    co.add_argument("--scenario", nargs="+", default=["fixed"], choices=("all",) + SCENARIOS,
                    metavar="NAME", help="scenarios (SPEC 8) or all; default fixed")
    co.add_argument("--controller", default="afsmc", metavar="NAME|MODULE:FACTORY",
                    help=CONTROLLER_HELP)
    co.add_argument("--plant", default="replayed_grf", choices=plant_names(mujoco=True))
    co.add_argument("--seeds", type=_SEEDS, default=1, help="seeds 0..N-1 per patient")
    co.add_argument("--strides", type=_STRIDES, help="default: the scenario's (SPEC 8)")
    co.add_argument("--out", type=Path, default=Path("logs/cohort"))
    co.add_argument("--workers", type=_WORKERS, default=None,
                    help="local Dask workers (default: one per core; 0: in this process)")
    co.add_argument("--scheduler", metavar="ADDRESS",
                    help="use an existing Dask cluster (tcp://HOST:8786) instead")
    co.add_argument("--batch-runs", type=_number(int, *limits.BATCH_RUNS), default=25,
                    help="runs per task and per resumable part (default 25)")
    co.add_argument("--traces", action="store_true",
                    help="keep each run's time series (parts/*/traces/*.parquet)")
    co.add_argument("--rrd-worst", type=_number(int, *limits.RRD_WORST), default=0,
                    metavar="N", help="rerun recordings of the N worst runs")
    co.add_argument("--force", action="store_true", help="redo every part (no resume)")
    co.add_argument("--convergence", action="store_true",
                    help="also run SPEC 9's convergence companion (twice the cost)")
    co.set_defaults(func=cohort_cmd, output_folder="out")
    b = sub.add_parser("bench", help="speed: bare physics vs closed loop, logging, controller")
    b.add_argument("--strides", type=_STRIDES, default=5)
    b.add_argument("--repeats", type=_number(int, *limits.REPEATS), default=3)
    b.add_argument("--json", type=Path)
    b.add_argument("--cohort-patients", type=_number(int, 0, 100000), default=None,
                   metavar="N", help="patients of the cohort figure: runs/s on 1 and on all "
                   "workers (default 400; 0: skip it; with a few hundred or fewer the ratio "
                   "understates the scaling: the last batches leave workers idle)")
    b.add_argument("--validate", action="store_true",
                   help="also run the README's validate (minutes) and print its phases")
    b.set_defaults(func=bench_cmd)
    ca = sub.add_parser("calibrate", parents=[common], help="fit the foot and floor to the "
                        "recording (SPEC 4.3) and save them for --foot")
    ca.add_argument("--out", type=Path, required=True, metavar="FOOT.json")
    ca.set_defaults(func=calibrate_cmd)
    f = sub.add_parser("fit-template", parents=[common], help="fit the periodic gait template")
    f.add_argument("--out", type=Path, required=True)
    f.set_defaults(func=fit_template_cmd)
    ve = sub.add_parser("verify", help="check an output folder: complete, every file as its "
                        "run.json lists it (exit 0), or not (exit 1)")
    ve.add_argument("folder", type=Path)
    ve.set_defaults(func=verify_cmd)
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _crash_log(args, exc: BaseException) -> Path | None:
    """Write the traceback to a log file: in the command's output folder when it has one that
    exists, else in the system's temporary folder; None if neither can be written."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    name = f"fes-mujoco-error-{stamp}-{os.getpid()}.log"
    text = (f"fes-mujoco internal error\ncommand: {_command_line()}\ncwd: {os.getcwd()}\n"
            f"python: {sys.version.split()[0]}\n\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    folders = []
    out = getattr(args, getattr(args, "output_folder", "") or "", None)
    if isinstance(out, Path) and out.is_dir():
        folders.append(out)
    folders.append(Path(tempfile.gettempdir()))
    for folder in folders:
        try:
            files.atomic_write(folder / name, text)
            return folder / name
        except (OSError, OutputError):
            continue
    return None




def main(argv: list[str] | None = None) -> int:
    """The command; returns its exit status (see the module's docstring)."""
    if os.getcwd() not in sys.path:  # import paths of users' controllers, as `python -m` would
        sys.path.append(os.getcwd())  # (after the installed packages, so it shadows none)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["summary", *(argv or [])])
    if args.command == "fit-template" and not args.gait:
        parser.error("fit-template needs --gait")
    previous = _terminate_on_sigterm()
    try:
        return args.func(args)
    except InputError as exc:
        print(f"fes-mujoco: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except (OutputError, EngineError) as exc:
        print(f"fes-mujoco: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except OSError as exc:  # a disk, a permission, a device: the environment, not the input
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"fes-mujoco: error: {where}{_one_line(files.reason(exc))}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except MemoryError:
        print("fes-mujoco: error: out of memory (see --max-memory-gb)", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except Terminated:
        print("fes-mujoco: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("fes-mujoco: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, the traceback in a file
        log = _crash_log(args, exc)
        if log is None:
            traceback.print_exc()
        print(f"fes-mujoco: internal error: {type(exc).__name__}: {_one_line(exc)} "
              + (f"(traceback in {log}; please report it)" if log else
                 "(traceback above: no log file could be written)"), file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminate_on_sigterm():
    """SIGTERM raises ``Terminated`` in the command (as Ctrl-C raises KeyboardInterrupt), so
    its output folder is marked failed and its workers are closed; returns the handler it
    replaced (None off the main thread, where no handler can be set)."""
    def handler(signum, frame):
        raise Terminated()

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, handler)


if __name__ == "__main__":
    sys.exit(main())
