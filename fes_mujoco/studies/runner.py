"""One run (controller x plant x scenario x seed) from names to a SPEC 12 result."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from fes_mujoco import files, limits
from fes_mujoco.constants import CONTROL_DT, GRAVITY, PHYSICS_DT
from fes_mujoco.errors import InputError
from fes_mujoco.evaluation import metrics
from fes_mujoco.evaluation.claims import claim_metrics
from fes_mujoco.evaluation.contact_metrics import (
    afo_stop_metrics,
    ankle_metrics,
    biped_metrics,
    grf_comparison,
    support_metrics,
    walked_strides,
)
from fes_mujoco.evaluation.results import (
    input_files,
    json_safe,
    leg_errors,
    legs_tracking_metrics,
    provenance,
    tracking_metrics,
    versions,
)
from fes_mujoco.gait.template import GaitTemplate, load_template
from fes_mujoco.patient.foot import FootGeometry
from fes_mujoco.patient.model import AnkleConfig, ContactConfig
from fes_mujoco.patient.subject import Subject, default_subject
from fes_mujoco.sim.closed_loop import probe, run_closed_loop, warm_up
from fes_mujoco.sim.controller_registry import CONTROLLERS, controller_spec
from fes_mujoco.sim.ideal import LegSchedules
from fes_mujoco.sim.nominal import MEMBERSHIPS
from fes_mujoco.sim.plants import PLANTS, Plant, PlantConfig, make_plant
from fes_mujoco.sim.scenarios import (
    NOISE_LEVELS,
    SCENARIOS,
    LegScenarios,
    plant_scenario,
)
from fes_mujoco.sim.scenarios import STRIDES as SCENARIO_STRIDES
from fes_mujoco.sim.trace import Trace

CONVERGENCE_OFFSET_RAD = math.radians(5.0)  # SPEC 9: the companion run starts this far off


def refusal(controller: str, plant: str) -> str | None:
    """Why ``controller`` cannot run on ``plant`` (None: it can): an optimal-control pattern is
    solved on the recorded GRF and COP (SPEC 7), which a plant whose loads come from the body
    takes no part of (SPEC 4.5)."""
    if PLANTS[plant].body_loads and controller_spec(controller).lambda_oc is not None:
        return (f"{controller} is solved on the recorded GRF and COP (SPEC 7), which plant "
                f"{plant} takes no part of (SPEC 4.5)")
    return None


@dataclass(frozen=True)
class RunSpec:
    """What a run is, by name; ``strides`` None = the scenario's own (SPEC 8)."""

    controller: str = "afsmc"
    plant: str = "replayed_grf"
    scenario: str = "fixed"
    seed: int = 0
    strides: int | None = None
    physics_dt: float = PHYSICS_DT
    control_dt: float = CONTROL_DT
    memberships: int = MEMBERSHIPS
    noise: str | None = None
    """Process-noise level (scenarios.NOISE_LEVELS); None: ``paper`` for feedback controllers,
    ``off`` for the optimal-control rows, played open loop as the paper evaluated them."""
    disturbance_nm: float | None = None
    """The hip push of ``disturbance``, N·m; None: SPEC 8's magnitude rule."""
    convergence: bool = True
    """Also run SPEC 9's companion run (5 deg off the reference, at rest) for convergence_s."""
    overrides: tuple[tuple[str, object], ...] = ()
    """Controller configuration changes, (field, value) pairs (ablations, sensitivity)."""
    contact: ContactConfig = field(default_factory=ContactConfig)
    """Foot-floor contact parameters (plants with a foot)."""
    ankle: AnkleConfig | None = None
    """The contact plants' ankle (driven, afo, servo, locked); None: the plant's default
    (``Plant.default_ankle``: driven on contact, the AFO on the biped), resolved here."""
    body_weight_support: float = 0.0
    """The biped's harness: beta, its upward force as a share of M g (SPEC 4.5)."""
    foot: FootGeometry | None = None
    """A saved foot and floor (``calibrate --out``) in place of fitting one (foot plants)."""
    support_frequency_hz: float = PlantConfig.support_frequency_hz
    """The compliant vertical support's natural frequency, Hz (contact)."""
    foot_load_filter_s: float = PlantConfig.foot_load_filter_s
    """The foot-load sensor's low-pass time constant, s (contact)."""

    def __post_init__(self) -> None:
        """Names known, values in their documented ranges (``limits``): InputError (a
        ValueError) if not."""
        controller_spec(self.controller)  # a user's is loaded here; InputError if it cannot be
        for value, names, what in ((self.plant, PLANTS, "plant"),
                                   (self.scenario, SCENARIOS, "scenario")):
            if value not in names:
                raise InputError(f"unknown {what} {value!r}",
                                 expected="one of " + ", ".join(names))
        cls = PLANTS[self.plant]
        if self.ankle is None:
            object.__setattr__(self, "ankle", cls.ankle_config())
        if not (isinstance(self.body_weight_support, int | float)
                and 0.0 <= self.body_weight_support < 1.0):
            raise InputError(f"body-weight support must be in [0, 1), got "
                             f"{self.body_weight_support!r}")
        if self.body_weight_support and not hasattr(cls, "body_weight_support"):
            raise InputError(f"plant {self.plant} has no harness for a body-weight support",
                             expected="--plant biped, or a support of 0")
        why = refusal(self.controller, self.plant)
        if why is not None:
            raise InputError(why, expected="a feedback controller (afsmc, pid, a user's) or "
                             "the ceiling ideal_torque")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool)
                and self.seed >= 0):
            raise InputError(f"seed must be a whole number >= 0, got {self.seed!r}")
        if self.strides is not None:
            limits.check_range("strides (--strides)", self.strides, *limits.STRIDES, whole=True)
        if self.noise is not None and self.noise not in NOISE_LEVELS:
            raise InputError(f"unknown noise level {self.noise!r}",
                             expected="one of " + ", ".join(NOISE_LEVELS))
        if not (isinstance(self.memberships, int) and 1 <= self.memberships <= 7):
            raise InputError(f"memberships must be 1..7 per input, got {self.memberships!r}")
        limits.check_rates(self.physics_dt, self.control_dt)
        try:
            PlantConfig(physics_dt=self.physics_dt, control_dt=self.control_dt)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if CONTROLLERS[self.controller].ceiling and (self.scenario != "fixed"
                                                     or self.noise_level != "off"):
            raise InputError(f"{self.controller} runs scenario 'fixed' without process noise "
                             "(noise 'off'): it is the plant's ceiling, not a controller")

    def plant_config(self) -> PlantConfig:
        """The plant's configuration for this run."""
        return PlantConfig(physics_dt=self.physics_dt, control_dt=self.control_dt,
                           contact=self.contact, ankle=self.ankle,
                           support_frequency_hz=self.support_frequency_hz,
                           foot_load_filter_s=self.foot_load_filter_s,
                           foot_geometry=self.foot)

    def plant_options(self):
        """The plant's own options for this run (the biped's ``BipedOptions``), or None."""
        return PLANTS[self.plant].options_for(self.ankle, self.body_weight_support)

    def make_plant(self, subject: Subject, template: GaitTemplate) -> Plant:
        """The run's plant, reset."""
        return make_plant(self.plant, subject, template, self.plant_config(),
                          options=self.plant_options())

    @property
    def noise_level(self) -> str:
        """The process-noise level this run uses."""
        if self.noise is not None:
            return self.noise
        entry = CONTROLLERS[self.controller]
        return "off" if entry.open_loop or entry.ceiling else "paper"


@dataclass
class Run:
    """A finished (or stopped) run: its result object, trace, plant and controller."""

    spec: RunSpec
    result: dict
    trace: Trace
    plant: Plant
    controller: object
    scenario: object = None
    """The scenario's schedule (``sim.scenarios.Scenario``)."""


def control_steps(spec: RunSpec, template: GaitTemplate) -> int:
    """Control steps of the run (make_scenario's count, computed before anything is built)."""
    strides = spec.strides if spec.strides is not None else SCENARIO_STRIDES[spec.scenario]
    return int(round(strides * template.stride_time / spec.control_dt))


def check_memory(spec: RunSpec, template: GaitTemplate, recording: bool = False,
                 limit_gb: float | None = None) -> int:
    """The run's estimated memory, bytes; InputError above the limit (``limits``). The
    companion run of SPEC 9 runs after the main one, whose trace it keeps: twice the steps."""
    substeps = int(round(spec.control_dt / spec.physics_dt))
    steps = control_steps(spec, template) * (2 if spec.convergence else 1)
    what = f"{spec.controller} {spec.plant} {spec.scenario}" + (
        " with its convergence companion" if spec.convergence else "")
    return limits.check_memory(steps, substeps, recording, what, limit_gb)


def check_cache_for(specs, subject: Subject | None = None, template: GaitTemplate | None = None,
                    resolve: bool = False) -> None:
    """Before any run: for the runs among ``specs`` whose controller solves an optimal-control
    problem, check that the cache can be written wherever a solution will have to be solved (a
    bad entry is reported and removed here). OutputError naming the cache folder if not."""
    from fes_mujoco.sim import optimal_setup

    seen, asked = set(), set()
    for spec in specs:
        lambda_oc = CONTROLLERS[spec.controller].lambda_oc
        if lambda_oc is None:
            continue
        subject = subject or default_subject()
        template = template or load_template()
        duration = control_steps(spec, template) * spec.control_dt
        item = (spec.plant, spec.plant_config(), spec.plant_options(), duration, lambda_oc)
        if item in asked:  # the seeds and scenarios of one horizon: one entry, one plant
            continue
        asked.add(item)
        plant = spec.make_plant(subject, template)
        path, key, n = optimal_setup.entry_path(plant, duration, lambda_oc)
        if path in seen:
            continue
        seen.add(path)
        if resolve or optimal_setup.read_cached(path, key, n) is None:
            optimal_setup.check_cache_writable()
            return


def _setup(spec: RunSpec, subject: Subject, template: GaitTemplate, resolve: bool,
           scenario=None):
    """(plant, scenario, control steps, probed controller, its resolved configuration,
    partition): a controller that cannot run raises InputError here, before the run.
    ``scenario``: the one a run of the same spec made already (the loops only read it). On a
    plant of several legs the controller is one per leg (the factory called per leg on its
    ``LegView``: its reference, nominal model and sensors), the scenario one per leg
    (``make_leg_scenarios``), and the configuration and partition per leg by name."""
    config = spec.plant_config()
    plant = spec.make_plant(subject, template)
    if scenario is None:
        scenario, n = plant_scenario(spec.scenario, plant, spec.seed, spec.strides,
                                     spec.noise_level, spec.disturbance_nm)
    else:
        n = control_steps(spec, template)
    entry = controller_spec(spec.controller)
    built = []
    for view in plant.leg_views():
        controller, controller_config, partition = entry.build(
            view, n * config.control_dt, memberships=spec.memberships,
            overrides=spec.overrides, resolve=resolve)
        probe(controller, view, spec.controller)  # InputError before the run, not a stop in it
        built.append((controller, controller_config, partition))
    if plant.legs == 1:
        return (plant, scenario, n, *built[0])
    names = plant.leg_names
    partitions = {leg: b[2] for leg, b in zip(names, built, strict=True)}
    return (plant, scenario, n, [b[0] for b in built],
            {leg: b[1] for leg, b in zip(names, built, strict=True)},
            None if all(p is None for p in partitions.values()) else partitions)


def preflight(specs, subject: Subject | None = None,
              template: GaitTemplate | None = None) -> None:
    """Build and probe each users' controller of ``specs`` once per plant, before any run
    starts (InputError when one cannot run); built-in controllers are not built here."""
    subject = subject or default_subject()
    template = template or load_template()
    seen = set()
    for spec in specs:
        key = (spec.controller, spec.plant)
        if key not in seen and controller_spec(spec.controller).source != "built-in":
            seen.add(key)
            _setup(replace(spec, strides=1), subject, template, False)


def _schedule(spec: RunSpec, scenario, controller):
    """What the loop applies each step: the scenario's schedule, or for a ceiling controller
    the joint torques it sets itself (one per leg on a plant of several; the scenario still
    describes the run)."""
    if not CONTROLLERS[spec.controller].ceiling:
        return scenario
    if isinstance(controller, list):
        return LegSchedules([c.schedule for c in controller])
    return controller.schedule


def companion_run(spec: RunSpec, subject: Subject, template: GaitTemplate,
                  compiled: bool | None = None, scenario=None):
    """(trace, scenario) of SPEC 9's companion run: the same run started
    CONVERGENCE_OFFSET_RAD off the reference (more flexed) on both joints of every leg, at
    rest (``scenario``: the main run's, which it shares; else made again)."""
    plant, scenario, n, controller, _, _ = _setup(spec, subject, template, resolve=False,
                                                  scenario=scenario)
    q = [tuple(v + CONVERGENCE_OFFSET_RAD for v in r.values(0, ("knee", "hip")))
         for r in plant.refs]  # values: one index read, no field made a list
    if plant.legs == 1:
        plant.reset(q=q[0], qd=(0.0, 0.0))
    else:
        plant.reset(q=q, qd=[(0.0, 0.0)] * plant.legs)
    plant.prepare(n)
    return run_closed_loop(plant, controller, n, scenario=_schedule(spec, scenario, controller),
                           compiled=compiled), scenario


def companion_convergence(spec: RunSpec, subject: Subject, template: GaitTemplate,
                          compiled: bool | None = None, scenario=None) -> dict:
    """SPEC 9's convergence from the companion run: the first time after which |e| < 2 deg on
    both joints holds for a stride; None when it never does or when that run later loses the
    leg (``convergence_settled_s`` keeps the first, ``convergence_lost_leg_s`` the second)."""
    trace, scenario = companion_run(spec, subject, template, compiled, scenario)
    e = leg_errors(trace)
    lost = metrics.lost_leg_s(trace.t, e, scenario.windows, trace.stop)
    settled = metrics.convergence_s(trace.t, e, template.stride_time)
    return {"convergence_s": None if lost is not None else json_safe(settled),
            "convergence_settled_s": json_safe(settled), "convergence_lost_leg_s": lost,
            "convergence_offset_deg": math.degrees(CONVERGENCE_OFFSET_RAD)}


def execute(spec: RunSpec, subject: Subject | None = None, template: GaitTemplate | None = None,
            progress=None, rrd: Path | None = None, resolve: bool = False,
            compiled: bool | None = None, inputs: dict | None = None,
            max_memory_gb: float | None = None) -> Run:
    """Build the plant, scenario and controller, run the closed loop, score it (with SPEC 9's
    companion run for convergence when ``spec.convergence``); with ``rrd``, write the rerun
    recording there too (see ``write_recording``; whole, and also when the run stopped
    early). ``compiled``: which loop (see
    ``run_closed_loop``; the same trace either way). ``inputs``: the files read
    (``evaluation.results.input_files``), for the provenance; the shipped ones when neither
    subject nor template is given. A run whose estimated memory is over the limit
    (``max_memory_gb``, see ``limits.memory_limit``) is refused before anything is
    allocated."""
    setup_start = time.perf_counter()
    if inputs is None and subject is None and template is None:
        inputs = input_files()
    subject = subject or default_subject()
    template = template or load_template()
    check_memory(spec, template, rrd is not None, max_memory_gb)
    plant, scenario, n, controller, controller_config, partition = _setup(
        spec, subject, template, resolve)
    assert n == control_steps(spec, template), "control_steps disagrees with make_scenario"
    config = plant.config
    plant.prepare(n)  # sample the reference and compile the loop before the clock starts
    warm_up(plant, controller)
    start = time.perf_counter()
    setup = start - setup_start
    trace = run_closed_loop(plant, controller, n, scenario=_schedule(spec, scenario, controller),
                            progress=progress,
                            compiled=compiled)
    wall = time.perf_counter() - start
    sim = len(trace.t) * config.control_dt
    metrics_ = (legs_tracking_metrics(trace, template.stride_time) if plant.legs > 1
                else tracking_metrics(trace, template.stride_time))
    lost = metrics.lost_leg_s(trace.t, leg_errors(trace), scenario.windows, trace.stop)
    metrics_["lost_leg_s"] = lost
    metrics_["lost_leg"] = lost is not None
    metrics_["convergence_s"] = None
    if spec.convergence:
        companion_start = time.perf_counter()
        metrics_.update(companion_convergence(spec, subject, template, compiled, scenario))
        companion_s = time.perf_counter() - companion_start
    else:
        companion_s = 0.0
    if plant.has_foot and plant.legs > 1:
        metrics_.update(leg_contact_metrics(trace, plant, template))
    elif plant.has_foot:
        ref, every = plant.ref, plant.n_substeps
        idx = range(0, len(trace.t) * every, every)
        feed = [plant.mass_kg * (GRAVITY + ref.hip_az[k]) - ref.grf_z[k] for k in idx]
        metrics_.update(grf_comparison(
            trace, subject.weight_n, template.stride_time, 100 * template.toe_off_phase,
            plant.contact_radii(), [ref.cop_rel[k] for k in idx],
            None if plant.imposed_z else feed))
        metrics_.update(ankle_metrics(trace, template.stride_time, subject.mass_kg))
        metrics_.update(support_metrics(trace, subject.weight_n))
    metrics_["walked_strides"] = min(walked_strides(t, template.stride_time)
                                     for t in (trace.legs or (trace,)))
    metrics_.update(claim_metrics(trace, template, plant, scenario))  # SPEC 9, 2026-12-20
    strides = spec.strides if spec.strides is not None else round(
        n * config.control_dt / template.stride_time)
    result = {
        "controller": spec.controller, "plant": spec.plant, "scenario": spec.scenario,
        "seed": spec.seed, "strides": strides, "noise": scenario.noise_level,
        "completed": trace.completed, "stop": trace.stop,
        "sensors": list(getattr(controller[0] if isinstance(controller, list) else controller,
                                "sensors", ()) or ()),
        "recorded_inputs": list(plant.recorded_inputs),
        "config": {"run": asdict(spec), "plant": asdict(config),
                   **({"plant_options": plant.resolved_options()}
                      if hasattr(plant, "resolved_options") else {}),
                   "scenario": scenario.info(),
                   "controller": controller_config,
                   "fuzzy_partition": partition,
                   "subject": subject.resolved(),
                   "gait": {"stride_s": template.stride_time,
                            "source": template.provenance.get("source", "?"),
                            "hip_reference": config.hip_reference,
                            **({"force_check": template.provenance["force_check"]}
                               if "force_check" in template.provenance else {})}},
        "versions": versions(),
        "provenance": provenance(inputs),
        "metrics": metrics_,
        "timing": {"sim_s": sim, "wall_s": wall, "setup_s": setup, "loop": trace.loop,
                   "convergence_run_s": companion_s,
                   "realtime_factor": sim / wall if wall > 0 else None},
    }
    run = Run(spec, result, trace, plant, controller, scenario)
    if rrd is not None:
        write_recording(run, rrd)
    return run


def leg_contact_metrics(trace: Trace, plant: Plant, template: GaitTemplate) -> dict:
    """SPEC 4.4's GRF figures per leg of a plant of several (``grf_comparison`` on each leg's
    trace against that leg's recording, in its own phase; every name with ``_{leg}``
    appended), the ankle's (``ankle_metrics``, per leg), the AFO's stops, and the walker's,
    harness's and double support's (``biped_metrics``)."""
    out: dict = {}
    every, weight = plant.n_substeps, plant.subject.weight_n
    stride = template.stride_time
    ankle = getattr(plant, "options", None)
    ankle = ankle.ankle if ankle is not None else plant.config.ankle
    stops = []
    for view, t in zip(plant.leg_views(), trace.legs, strict=True):
        idx = range(0, len(trace.t) * every, every)
        cop = [view.ref.cop_rel[k] for k in idx]
        leg = grf_comparison(t, weight, stride, 100 * template.toe_off_phase,
                             plant.contact_radii(), cop, None, phase0=view.phase0)
        leg.update(ankle_metrics(t, stride, plant.subject.mass_kg))
        if ankle.mode == "afo":
            afo = afo_stop_metrics(t, plant.subject.orthosis_angle_rad, ankle.afo_range)
            leg.update(afo)
            stops.append(afo)
        out.update({f"{k}_{t.leg}": v for k, v in leg.items()})
    if stops:
        worst = max(stops, key=lambda a: a["afo_stop_excursion_deg"])
        out["afo_stop_excursion_deg"] = worst["afo_stop_excursion_deg"]
        out["afo_stop_moment_nm"] = worst["afo_stop_moment_nm"]
    out.update(biped_metrics(trace, weight, stride, getattr(plant, "body_weight_support", 0.0)))
    out["left_recording"] = plant.left_recording
    return out


def execute_light(spec: RunSpec, subject: Subject | None = None,
                  template: GaitTemplate | None = None, progress=None, resolve: bool = False,
                  inputs: dict | None = None, recording: bool = False,
                  keep_trace: bool = False,
                  max_memory_gb: float | None = None) -> tuple[Run, bytes | None]:
    """``execute`` for a run done elsewhere (an ``engine.Engine`` worker): the Run without its
    plant and controller, its trace only when ``keep_trace``, its scenario without the
    per-step arrays (the pushes stay), and its recording's bytes when ``recording`` (None
    otherwise): small enough to send back."""
    run = execute(spec, subject, template, progress, resolve=resolve, inputs=inputs,
                  max_memory_gb=max_memory_gb)
    data = encode_recording(run) if recording else None
    light = (run.scenario.light() if isinstance(run.scenario, LegScenarios) else
             replace(run.scenario, noise=run.scenario.noise[:0], variation=None,
                     external=None, muscle_rows=None))
    return Run(spec, run.result, run.trace if keep_trace else None, None, None, light), data


def encode_recording(run: Run) -> bytes:
    """The run's rerun recording (.rrd bytes); ``timing.logging_s`` is set to the time taken."""
    from fes_mujoco.studies.recording import Recorder

    start = time.perf_counter()
    s = run.spec
    data = Recorder(None, s.scenario, s.plant, s.seed, s.controller).encode(
        run.trace, run.plant, run.result)
    run.result["timing"]["logging_s"] = time.perf_counter() - start
    return data


def write_recording(run: Run, path: Path) -> Path:
    """Write the run's recording to ``path`` whole (temporary file, fsync, rename: a kill or a
    full disk leaves the old file or none, never a truncated one) or to a fallback file in the
    system's temporary folder named in the ``OutputError`` raised."""
    start = time.perf_counter()
    data = encode_recording(run)
    path = Path(path)
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
    files.write_or_fallback(path, lambda p: Path(p).write_bytes(data), "the recording")
    run.result["timing"]["logging_s"] = time.perf_counter() - start
    run.result["recording"] = str(path)
    return path
