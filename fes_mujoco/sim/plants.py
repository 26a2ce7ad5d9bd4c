"""The plants of SPEC 1 and 4.5 behind one interface: ``replayed_grf``, ``contact`` (with the
``contact_imposed`` vertical mode), the ``analytic`` oracle and the two-legged ``biped``, whose
legs read as one-leg plants to what is built per leg (``LegView``).

A plant holds the leg, its muscles and the run's reference table, and hands the closed loop
what its step (``sim/step.py``, written once for every MuJoCo plant) needs: ``loop_arrays``.
``step(u_knee, u_hip)`` holds the stimulation for one control period through the same step;
each substep computes the muscle and passive torques from the state at its start, applies the
plant's hip drive and forces, and integrates. Read the state through the named accessors.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import mujoco
import numpy as np

from fes_mujoco.constants import CONTROL_DT, GRAVITY, PHYSICS_DT
from fes_mujoco.errors import InputError
from fes_mujoco.gait.calibration import calibrate, quasi_stiffness
from fes_mujoco.gait.readers import STANCE_THRESHOLD_N
from fes_mujoco.gait.reference import LEFT_GRF_CHANNELS, ReferenceTable
from fes_mujoco.gait.template import GaitTemplate, load_template
from fes_mujoco.patient import dynamics
from fes_mujoco.patient.biped import (
    ARREST_DROP_M,
    BIPED_ANKLE,
    HARNESS,
    HARNESS_STRETCH_M,
    SIDES,
    WALKER,
    WALKER_MOMENT,
    build_biped_model,
    leg_element,
)
from fes_mujoco.patient.dynamics import recorded_ankle_moment
from fes_mujoco.patient.foot import FootGeometry, subject_geometry
from fes_mujoco.patient.model import (
    ROOT_FIXED,
    ROOT_SLIDING,
    AnkleConfig,
    ContactConfig,
    build_model,
    foot_points,
    joint_stops,
    leg_geometry,
)
from fes_mujoco.patient.muscles import (
    MUSCLES,
    ROW_SIZE,
    MuscleBank,
    MuscleParameters,
    joint_index,
    muscle_index,
    muscle_parameters,
    muscle_step,
    parameter_row,
)
from fes_mujoco.patient.subject import Subject, default_subject
from fes_mujoco.sim.kernels import foot_from_sensors
from fes_mujoco.sim.layout import (
    BIPED,
    BODY_FLOAT,
    BODY_INT,
    CONTACT,
    DONE,
    LEG_FLOAT,
    LEG_INT,
    LEG_STATE,
    MAX_POINTS,
    PELVIS_DRIVE,
    REPLAYED,
    WALKER_HARNESS,
)
from fes_mujoco.sim.loop import LoopArrays, trace_arrays

FOOT_LOAD_FILTER_S = 0.01  # s, the foot-load sensor's low-pass time constant (docs/decisions.md)


@dataclass(frozen=True)
class PlantConfig:
    """Rates and plant options (SI)."""

    physics_dt: float = PHYSICS_DT
    """Physics step, s."""
    control_dt: float = CONTROL_DT
    """Control period, s; an integer multiple of physics_dt."""
    contact: ContactConfig = field(default_factory=ContactConfig)
    ankle: AnkleConfig = field(default_factory=AnkleConfig)
    """The contact plants' ankle (replayed_grf always locks it, as the paper's model does)."""
    support_frequency_hz: float = 1.0
    """Natural frequency of the compliant vertical support's spring-damper, Hz (1 Hz: the
    ideal tracker's GRF against 1.5, 2 and 3 Hz, docs/decisions.md)."""
    support_damping_ratio: float = 1.0
    drive_frequency_hz: float = 20.0
    """Bandwidth of the feedback that holds an imposed pelvis slide on path, Hz."""
    hip_reference: str = "thigh"
    """Template channel tracked as the hip angle ('thigh': absolute thigh angle)."""
    joint_stops: bool = True
    """The subject's joint stops (SPEC 3, range of motion); False: the unlimited leg."""
    foot_load_filter_s: float = FOOT_LOAD_FILTER_S
    """Time constant of the foot-load sensor's first-order low-pass (an insole read through
    its conditioning), s; 0: the contact force as it is (docs/decisions.md)."""
    foot_geometry: FootGeometry | None = None
    """A saved foot and floor (``fes-mujoco calibrate --out``, ``foot.load_foot``) in place of
    fitting one to the recording (the contact plants with a hinged, calibrated foot)."""

    def __post_init__(self) -> None:
        substeps(self.control_dt, self.physics_dt)
        if self.support_frequency_hz < 0 or self.drive_frequency_hz <= 0:
            raise ValueError("support frequency must be >= 0 Hz and drive frequency > 0 Hz")
        if not self.foot_load_filter_s >= 0:
            raise ValueError(f"the foot-load filter's time constant must be >= 0 s, got "
                             f"{self.foot_load_filter_s}")

    @property
    def n_substeps(self) -> int:
        return substeps(self.control_dt, self.physics_dt)


def substeps(control_dt: float, physics_dt: float) -> int:
    """Physics steps per control period; ValueError unless an integer multiple."""
    if not (physics_dt > 0 and math.isfinite(physics_dt)):
        raise ValueError(f"physics timestep must be positive, got {physics_dt}")
    if not (control_dt > 0 and math.isfinite(control_dt)):
        raise ValueError(f"control period must be positive, got {control_dt}")
    ratio = control_dt / physics_dt
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(ratio, 1.0):
        raise ValueError(f"control period {control_dt} s is not an integer multiple of the "
                         f"physics timestep {physics_dt} s")
    return n



class Plant:
    """What every plant shares: muscles, reference, stimulation, external torque, accessors.

    A plant's state between steps outside its physics is ``state``, one ``layout.LEG_STATE``
    row per leg (the held stimulation, the last substep's torques and replayed GRF, the foot
    load sensor, the activations: ``muscles.act`` is a view of it); the closed loop steps the
    same array. ``loop_arrays`` hands the loop everything else a run needs, by name."""

    name = "plant"
    leg_names: tuple[str, ...] = ("",)
    """The legs' names, in the order of their rows ("" on a one-leg plant)."""
    is_mujoco = False
    """Whether the plant is a MuJoCo model (the analytic oracle is not)."""
    has_foot = False
    """Whether its GRF emerges from foot contact (else it is replayed from the recording)."""
    legs = 1
    """Legs the plant has (rows of its ``state`` and of the loop's arrays)."""
    kernel_kind: int | None = None
    """Which physics ``sim/step.py`` runs for it (``layout.PLANT_KINDS`` index); None: the
    plant steps itself (``advance_step`` in Python)."""
    whole_run_compiled = False
    """Whether a run may go whole through the compiled ``step.run_steps`` (a plant whose
    physics the step runs). A subclass that overrides a loop method (``LOOP_METHODS``) steps
    in the Python loop unless its own body declares ``whole_run_compiled`` again."""
    LOOP_METHODS = ("step", "advance", "advance_step", "loop_arrays", "take_back")
    default_ankle: AnkleConfig = AnkleConfig()
    """The ankle a run gets when it names none (``ankle_config``)."""
    options_class: type | None = None
    """The dataclass of the plant's own options (``make_plant(options=)``; None: it has none).
    Built from a run's ankle and body-weight support (``options_for``)."""
    body_loads = False
    """Whether what a controller is given (the nominal model, AFSMC's stance loads and priors)
    and the ceiling's torques take the foot's load from the body (its weight over the
    template's stance phases; the ceiling: the contact forces the plant measures) in place of
    the recorded GRF and COP (SPEC 4.5; docs/decisions.md, "The biped's controllers")."""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "whole_run_compiled" not in cls.__dict__ and any(m in cls.__dict__
                                                            for m in cls.LOOP_METHODS):
            cls.whole_run_compiled = False  # it steps differently from what step.py runs

    def __init__(self, subject: Subject | None = None, template: GaitTemplate | None = None,
                 config: PlantConfig | None = None,
                 muscles: MuscleParameters | None = None) -> None:
        self.subject = subject or default_subject()
        self.template = template or load_template()
        self.config = config or PlantConfig()
        self.n_substeps = self.config.n_substeps
        self.dt = self.config.physics_dt
        self.geometry = leg_geometry(self.subject)
        params = muscles or muscle_parameters(self.subject.mass_kg, self.subject.height_m,
                                              self.subject.fes_strength,
                                              self.subject.passive_scale)
        self.state = np.zeros((self.legs, LEG_STATE.width))
        """Each leg's LEG_STATE row (see the class docstring)."""
        self.leg_muscles = [MuscleBank(params, self.dt, act=LEG_STATE.get(self.state[leg], "act"))
                            for leg in range(self.legs)]
        """Each leg's muscles (the activations are views of its ``state`` row)."""
        self.muscles = self.leg_muscles[0]
        self.ref = ReferenceTable(self.template, self.subject, self.dt,
                                  self.config.hip_reference)
        self.leg_external = [[0.0, 0.0] for _ in range(self.legs)]
        """Each leg's extra joint torque (knee, hip), N·m (``external_torque`` is the
        first's)."""
        self.k = 0
        self._live = None  # the one-step LoopArrays of ``step``/``advance``

    @property
    def external_torque(self) -> list:
        """Extra joint torque (knee, hip) on the first leg, N·m: disturbances and process
        noise."""
        return self.leg_external[0]

    @external_torque.setter
    def external_torque(self, value) -> None:
        self.leg_external[0] = [float(value[0]), float(value[1])]

    @classmethod
    def options_for(cls, ankle: AnkleConfig, body_weight_support: float = 0.0):
        """The plant's own options for a run's ankle and body-weight support (None: it has
        none)."""
        if cls.options_class is None:
            return None
        return cls.options_class(ankle=ankle, body_weight_support=body_weight_support)

    @classmethod
    def ankle_config(cls, mode: str | None = None) -> AnkleConfig:
        """The plant's ankle for a mode named on the command line (None: its default)."""
        a = cls.default_ankle
        return a if mode is None or mode == a.mode else replace(a, mode=mode)

    @property
    def refs(self) -> list:
        """Each leg's reference table (``ref`` is the first's)."""
        return [self.ref]

    def leg_view(self, leg: int):
        """Leg ``leg`` as a one-leg plant (``LegView``; the plant itself on one leg)."""
        return self if self.legs == 1 else LegView(self, leg)

    def leg_views(self) -> list:
        """Every leg as a one-leg plant, in ``leg_names`` order."""
        return [self.leg_view(leg) for leg in range(self.legs)]

    @property
    def recorded_inputs(self) -> tuple[str, ...]:
        """The recorded force channels that enter this plant's loop (SPEC 4.5): the replayed
        GRF and COP here."""
        return ("grf_x", "grf_z", "cop")

    # ---- the state, by name
    def _pair(self, name: str) -> tuple:
        return tuple(LEG_STATE.get(self.state[0], name).tolist())

    @property
    def u(self) -> tuple[float, float]:
        """The stimulation held (knee, hip)."""
        return self._pair("u")

    @u.setter
    def u(self, value) -> None:
        LEG_STATE.set(self.state[0], "u", [float(value[0]), float(value[1])])

    @property
    def torques(self) -> tuple:
        """Last substep's actuator torques: four muscles, knee and hip passive, N·m."""
        return self._pair("torques")

    @property
    def grf_applied(self) -> tuple[float, float]:
        """The GRF (x, z) the last substep replayed, N (0 where contact makes it)."""
        return self._pair("grf_applied")

    @property
    def sensor_state(self) -> tuple[float]:
        """The state of the plant's sensors between steps: a foot plant's filtered load, N."""
        return self._pair("sensor")

    # ---- stepping
    def step(self, u_knee: float, u_hip: float) -> None:
        """Hold the stimulation (u in [-1, 1] per joint) for one control period."""
        self.u = (u_knee, u_hip)
        self.advance(self.n_substeps)

    def step_legs(self, commands) -> None:
        """Hold one stimulation (knee, hip) per leg, in ``leg_names`` order, for one control
        period (``step`` sets the first leg's alone)."""
        if len(commands) != self.legs:
            raise ValueError(f"{self.legs} legs, got {len(commands)} commands")
        for leg, (uk, uh) in enumerate(commands):
            LEG_STATE.set(self.state[leg], "u", [float(uk), float(uh)])
        self.advance(self.n_substeps)

    def advance(self, n: int) -> None:
        """n physics steps with the stimulation, external torque and muscle row held (what a
        closed-loop step does, one control step at a time: ``loop_arrays``); every leg's
        reference is sampled that far, as ``prepare`` samples them."""
        for ref in self.refs:
            ref.ensure(self.k + n)
        a = self._live
        if a is None or a.ref.shape[2] != min(r.n for r in self.refs):
            a = self._live = self.loop_arrays(1, None)
        for leg in range(self.legs):
            a.external[0, leg] = self.leg_external[leg]
        for leg, muscles in enumerate(self.leg_muscles):
            a.rows[0, leg] = muscles.row
        a.command[:] = self.state[:, LEG_STATE.at.u:LEG_STATE.at.u + 2]
        _, _, self.k = self.advance_step(self._functions(), a, 0, self.k, n)

    def _functions(self):
        from fes_mujoco.sim import compiled

        return compiled.PYTHON

    def prepare(self, n_steps: int) -> None:
        """Sample the reference for the next n_steps control periods now (a run otherwise
        samples it as it gets there, in the same blocks)."""
        last = self.k + n_steps * self.n_substeps
        for ref in self.refs:
            while ref.n <= last:
                ref.ensure(ref.n)
            ref.matrix()  # its blocks joined now too, for the loop's arrays

    def reset(self, q=None, qd=None, activation=(0.0, 0.0, 0.0, 0.0)) -> None:
        """Back to t = 0 on the reference (or the joint state q, qd given as (knee, hip); on a
        plant of several legs one (knee, hip) per leg, or the first leg's alone with the others
        on their references)."""
        self.k = 0
        knee, hip, knee_d, hip_d = self.ref.values(0, ("knee", "hip", "knee_d", "hip_d"))
        q = (knee, hip) if q is None else q
        qd = (knee_d, hip_d) if qd is None else qd
        self.muscles.reset(activation)
        self.leg_external = [[0.0, 0.0] for _ in range(self.legs)]
        s = self.state  # nothing of an earlier episode shows after a reset
        for name in ("u", "torques", "grf_applied"):
            LEG_STATE.get(s, name)[:] = 0.0
        self._set_state(q, qd)

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self.k * self.dt

    # ---- what the closed loop steps
    def loop_arrays(self, n: int, scenario, data=None) -> LoopArrays:
        """Every array a run of n control steps shares with ``sim/step.py`` (``LoopArrays``):
        where the plant's legs and body are, its drives' constants, the reference on the
        physics grid, the scenario's external torques and muscle rows (or the plant's own,
        held, without one), the plant's ``state`` itself, and the trace's rows. ``data``: an
        MjData to step in place of the plant's (a scratch copy)."""
        raise NotImplementedError

    def _leg_scenarios(self, scenario) -> list:
        """Each leg's schedule of arrays: a ``Scenario`` (one leg) or a sequence of them (one
        per leg); None where there is none."""
        if scenario is None or (not isinstance(scenario, list | tuple)
                                and getattr(scenario, "external", None) is not None):
            if scenario is not None and self.legs > 1:
                raise ValueError(f"plant {self.name} has {self.legs} legs: give one scenario "
                                 "per leg (scenarios.make_leg_scenarios)")
            return [scenario] + [None] * (self.legs - 1)
        legs = list(scenario)
        if len(legs) != self.legs:
            raise ValueError(f"plant {self.name} has {self.legs} legs, got {len(legs)} "
                             "scenarios")
        return legs

    def _run_inputs(self, n: int, scenario) -> tuple[np.ndarray, np.ndarray]:
        """(external (n, legs, 2), rows (n or 1, legs, ROW_SIZE)) for n steps of ``scenario``
        (``_leg_scenarios``: each leg's arrays; without one, the plant's own, held)."""
        externals, rows = [], []
        for leg, sc in enumerate(self._leg_scenarios(scenario)):
            if sc is not None:
                externals.append(np.asarray(sc.external[:n], dtype=float))
                rows.append(np.array([parameter_row(sc.nominal, self.dt)])
                            if sc.muscle_rows is None else np.asarray(sc.muscle_rows[:n],
                                                                      dtype=float))
            else:
                torque = self.leg_external[leg]
                externals.append(np.tile(np.array(torque, dtype=float), (n, 1)))
                rows.append(np.array([self.leg_muscles[leg].row], dtype=float))
        if len({len(r) for r in rows}) > 1:  # a leg's rows per step, another's held
            rows = [np.tile(r, (n, 1)) if len(r) == 1 else r for r in rows]
        external, rows = np.stack(externals, axis=1), np.stack(rows, axis=1)
        assert rows.shape[2] == ROW_SIZE
        return np.ascontiguousarray(external), np.ascontiguousarray(rows)

    def take_back(self, arrays: LoopArrays, k: int, last: int, scenario) -> None:
        """Leave the plant as stepping it one control step at a time would after step
        ``last`` of a run on ``arrays`` (its ``state`` the run has updated in place)."""
        self.k = int(k)
        if last < 0:
            return
        self.leg_external = [[float(e[0]), float(e[1])] for e in arrays.external[last]]
        for leg, sc in enumerate(self._leg_scenarios(scenario)):
            muscles = self.leg_muscles[leg]
            if sc is not None and sc.muscle_rows is None:
                muscles.set_parameters(sc.nominal)
            else:
                muscles.set_row(arrays.rows[last if arrays.rows.shape[0] > 1 else 0, leg])

    def advance_step(self, fns, arrays: LoopArrays, i: int, k: int,
                     substeps: int | None = None) -> tuple[int, int, int]:
        """Control step ``i``'s physics from physics step ``k`` (``substeps`` of them), with
        the command in ``arrays.command``: ``step.advance``'s (code, detail, k)."""
        raise NotImplementedError

    # ---- named accessors
    def activation(self, muscle: str) -> float:
        return float(self.muscles.act[muscle_index(muscle)])

    def muscle_torque(self, muscle: str) -> float:
        """Active torque of a muscle at the last substep (>= 0), N·m."""
        return self.torques[muscle_index(muscle)]

    def passive_torque(self, joint: str) -> float:
        """-tau_r of eq 30 at the last substep, N·m."""
        return self.torques[4 + joint_index(joint)]

    def net_torque(self, joint: str) -> float:
        """Eq 26 at the last substep, N·m."""
        i = 2 * joint_index(joint)
        return self.torques[i] - self.torques[i + 1] + self.passive_torque(joint)

    def foot_grf(self) -> tuple[float, float]:
        """Ground reaction force on the foot (x, z), N: the replayed one
        (plants with foot contact override this)."""
        return self.grf_applied

    def cop(self) -> float:
        """Centre of pressure along x relative to the hip, m (nan in swing)."""
        k = max(self.k - 1, 0)
        return self.ref.cop_rel[k] if self.grf_applied[1] > 0.0 else math.nan

    def foot_state(self):
        """(GRF (x, z) N, COP x relative to the hip m or nan, foot points) in one call;
        plants with a foot give (heel, toe) points (see ContactPlant)."""
        return self.foot_grf(), self.cop(), ()

    def ankle_angle(self) -> float:
        """Ankle angle, rad, + = dorsiflexion: the orthosis angle where the ankle is locked."""
        return self.subject.orthosis_angle_rad

    def ankle_torque(self) -> float:
        """Moment the ankle (its servo or orthosis) exerts on the foot, N·m, + = dorsiflexing;
        nan where the foot is part of the shank."""
        return math.nan

    def support_force(self) -> float:
        """Vertical force of the pelvis support at the last substep, N (nan without one)."""
        return math.nan

    def sensor_readings(self, leg: int = 0) -> dict[str, float]:
        """The readings beyond the joint state that this plant offers leg ``leg``'s controller,
        by name, now (a controller asks for them by name: docs/controllers.md): none here; a
        plant with a foot on a floor offers its load."""
        return {}

    def hip_world(self) -> tuple[float, float]:
        """Hip position (x forward, z above the floor) in the world, m: the recorded path
        (plants that move the pelvis themselves override this)."""
        k = self.k
        return (self.ref.hip_x[k], self.ref.hip_z[k])

    def joint_state(self) -> tuple[float, float, float, float]:
        """(x_K, x_K', x_H, x_H'), rad and rad/s: the paper's state order."""
        return (self.knee_angle(), self.knee_velocity(), self.hip_angle(), self.hip_velocity())

    def reference_state(self):
        """(q_d, q_d', q_d'') of (knee, hip) at the current time."""
        qk, qh, vk, vh, ak, ah = self.ref.values(self.k, _REFERENCE_STATE)
        return ((qk, qh), (vk, vh), (ak, ah))

    def _arrays(self, n: int, scenario, kind: int, qpos, qvel, ctrl, qfrc, gravity, sd,
                warnings, mp, dp, li: dict, lf: dict, bi: dict, bf: dict) -> LoopArrays:
        """The LoopArrays of n steps with this plant's addresses (``li``, ``lf``, ``bi``,
        ``bf``: the one leg's and the body's blocks by name, ``layout``)."""
        self.prepare(n)
        external, rows = self._run_inputs(n, scenario)
        bi = BODY_INT.pack({"kind": kind, "substeps": self.n_substeps, "legs": self.legs,
                            **bi}, dtype=np.int64)
        li = [li] if isinstance(li, dict) else li
        lf = [lf] if isinstance(lf, dict) else lf
        leg_int = np.stack([LEG_INT.pack(d, dtype=np.int64) for d in li])
        leg_float = np.stack([LEG_FLOAT.pack(d) for d in lf])
        if self.legs == 1:
            ref = self.ref.matrix()[None]
        else:
            mats = [r.matrix() for r in self.refs]
            m = min(a.shape[1] for a in mats)
            ref = np.ascontiguousarray(np.stack([a[:, :m] for a in mats]))
        return LoopArrays(
            mp=mp, dp=dp, bi=bi, bf=BODY_FLOAT.pack({"dt": self.dt, **bf}), li=leg_int,
            lf=leg_float, qpos=qpos, qvel=qvel, ctrl=ctrl, qfrc=qfrc,
            gravity=gravity, sd=sd, warnings=warnings, ref=ref,
            external=external, rows=rows, state=self.state, work=np.zeros((3, 3)),
            points=np.empty((MAX_POINTS, 4)), command=np.zeros((self.legs, 2)),
            **trace_arrays(n, self.legs, self.has_foot))


_REFERENCE_STATE = ("knee", "hip", "knee_d", "hip_d", "knee_dd", "hip_dd")


class LegView:
    """One leg of a plant of several, as a one-leg plant to what is built per leg (SPEC 4.5:
    a scenario, a controller from its factory, the nominal model, the ceiling): that leg's
    reference, muscles, state row, sensors, joint state and external torque, and everything
    else (subject, template, config, rates, mass, what the plant is) the plant's own. It runs
    nothing: the plant steps every leg together."""

    legs = 1
    leg_names = ("",)

    def __init__(self, plant: Plant, leg: int) -> None:
        if not 0 <= leg < plant.legs:
            raise ValueError(f"plant {plant.name} has no leg {leg}")
        self.plant, self.leg = plant, leg
        self.leg_name = plant.leg_names[leg]
        self.ref = plant.refs[leg]
        self.muscles = plant.leg_muscles[leg]
        self.leg_muscles = [self.muscles]
        self.state = plant.state[leg:leg + 1]  # a view: the plant's row of this leg
        self._li = plant.leg_addresses()[0][leg]

    def __getattr__(self, name):  # what is the body's, not the leg's
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.plant, name)

    @property
    def refs(self) -> list:
        return [self.ref]

    @property
    def external_torque(self) -> list:
        return self.plant.leg_external[self.leg]

    @external_torque.setter
    def external_torque(self, value) -> None:
        self.plant.leg_external[self.leg] = [float(value[0]), float(value[1])]

    @property
    def phase0(self) -> float:
        """Where this leg's reference starts in its own stride, a share of it (the left's
        half a stride)."""
        return (self.ref.t0 / self.template.stride_time) % 1.0

    def sensor_readings(self, leg: int = 0) -> dict[str, float]:
        return self.plant.sensor_readings(self.leg)

    def knee_angle(self) -> float:
        return float(self.plant.data.qpos[self._li["qk"]])

    def hip_angle(self) -> float:
        return float(self.plant.data.qpos[self._li["qh"]])

    def knee_velocity(self) -> float:
        return float(self.plant.data.qvel[self._li["vk"]])

    def hip_velocity(self) -> float:
        return float(self.plant.data.qvel[self._li["vh"]])

    def foot_state(self):
        """This leg's foot (as ``ContactPlant.foot_state``)."""
        return self.plant.leg_foot_state(self.leg)

    def foot_grf(self) -> tuple[float, float]:
        return self.foot_state()[0]

    def cop(self) -> float:
        """This leg's centre of pressure relative to the hip, m (nan without contact)."""
        return self.foot_state()[1]

    def ankle_angle(self) -> float:
        """This leg's ankle angle, rad, + = dorsiflexion."""
        return self.plant.leg_ankle_angle(self.leg)

    def ankle_torque(self) -> float:
        """The moment on this leg's foot through its ankle at the last substep, N·m."""
        sa = self._li["sa"]
        return -float(self.plant.data.sensordata[sa + 1]) if sa >= 0 else math.nan

    def _steps_nothing(self, *args, **kwargs):
        raise TypeError(f"the {self.leg_name} leg of plant {self.name} does not step or reset "
                        "alone: step the plant, every leg together")

    step = advance = advance_step = reset = loop_arrays = _steps_nothing

    _pair = Plant._pair
    u = Plant.u
    torques = Plant.torques
    sensor_state = Plant.sensor_state
    activation = Plant.activation
    muscle_torque = Plant.muscle_torque
    passive_torque = Plant.passive_torque
    net_torque = Plant.net_torque
    joint_state = Plant.joint_state
    reference_state = Plant.reference_state
    time = Plant.time


NO_ELEMENT = -1  # an address a leg lacks (no ankle hinge, no foot body)


class MujocoPlant(Plant):
    """The MJCF leg; subclasses choose the root layout and the per-substep drive."""

    is_mujoco = True
    whole_run_compiled = True
    root = ROOT_SLIDING
    imposed_z = False

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.foot = self._foot_geometry()
        """The foot's contact geometry and the floor (FootGeometry)."""
        self.model = self._build_model()
        self._find_elements()
        self.use_data(mujoco.MjData(self.model))

    def _build_model(self) -> mujoco.MjModel:
        return build_model(self.subject, root=self.root, timestep=self.dt,
                           contact=self.config.contact, imposed_z=self.imposed_z,
                           ankle=self.config.ankle, foot=self.foot,
                           stops=self.config.joint_stops)

    def _find_elements(self) -> None:
        """The addresses of the leg's elements in the model."""
        m = self.model
        self._qk = int(m.jnt_qposadr[m.joint("knee").id])
        self._qh = int(m.jnt_qposadr[m.joint("hip").id])
        self._vk = int(m.jnt_dofadr[m.joint("knee").id])
        self._vh = int(m.jnt_dofadr[m.joint("hip").id])
        self._foot = int(m.body("foot").id)
        self.muscle_actuators = [m.actuator(n).id
                                 for n in (*MUSCLES, "knee_passive", "hip_passive")]
        """Actuator ids of the four muscles and two passive torques, the torque row's order."""

    def use_data(self, data: mujoco.MjData) -> None:
        """Step this MjData of the plant's model from now on (dm_control's Physics hands its
        own); the live views into it follow."""
        self.data = data
        self._warning_counts = data.warning.number  # a live view of data.warning
        self._live = None

    def _functions(self):
        from fes_mujoco.sim import compiled

        return compiled.functions()

    def knee_angle(self) -> float:
        return float(self.data.qpos[self._qk])

    def hip_angle(self) -> float:
        return float(self.data.qpos[self._qh])

    def knee_velocity(self) -> float:
        return float(self.data.qvel[self._vk])

    def hip_velocity(self) -> float:
        return float(self.data.qvel[self._vh])

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty when none)."""
        counts = self._warning_counts
        if not counts.any():
            return {}
        return {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(counts) if n}

    def _set_state(self, q, qd) -> None:
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self._qk], d.qpos[self._qh] = q
        d.qvel[self._vk], d.qvel[self._vh] = qd
        self._set_root()
        mujoco.mj_forward(self.model, self.data)

    def _set_root(self) -> None:
        pass

    def _foot_geometry(self) -> FootGeometry:
        return subject_geometry(self.subject)

    def _leg_addresses(self) -> tuple[dict, dict]:
        """(LEG_INT, LEG_FLOAT) blocks of the leg, by name."""
        li = {"qk": self._qk, "qh": self._qh, "vk": self._vk, "vh": self._vh,
              "qa": NO_ELEMENT, "va": NO_ELEMENT, "aa": NO_ELEMENT, "sa": NO_ELEMENT,
              "foot": self._foot, "actuators": self.muscle_actuators, "points": 0,
              "sensors": [NO_ELEMENT] * MAX_POINTS}
        return li, {"ankle_held": self.subject.orthosis_angle_rad}

    def _body_addresses(self) -> tuple[dict, dict]:
        """(BODY_INT, BODY_FLOAT) blocks beyond kind, substeps, legs and dt, by name."""
        return {}, {}

    def leg_addresses(self) -> tuple[list[dict], list[dict]]:
        """Each leg's (LEG_INT, LEG_FLOAT) blocks, by name."""
        li, lf = self._leg_addresses()
        return ([li], [lf]) if isinstance(li, dict) else (li, lf)

    def loop_arrays(self, n: int, scenario, data=None) -> LoopArrays:
        m, d = self.model, self.data if data is None else data
        li, lf = self._leg_addresses()
        bi, bf = self._body_addresses()
        bf.setdefault("load_gain", 1.0)
        return self._arrays(n, scenario, self.kernel_kind, d.qpos, d.qvel, d.ctrl,
                            d.qfrc_applied, m.opt.gravity, d.sensordata,
                            d.warning.number, m, d, li, lf, bi, bf)

    def advance_step(self, fns, arrays, i, k, substeps=None):
        n = self.n_substeps if substeps is None else substeps
        code, detail, k = fns.advance(*arrays.advance_args(fns, i, k, n, self._load_gain(n)))
        return int(code), int(detail), int(k)

    def _load_gain(self, n: int) -> float:
        return 1.0


class ReplayedGrfPlant(MujocoPlant):
    """SPEC 4.2: the hip follows the recording (as a uniform inertial force on a fixed pelvis),
    no foot contact, the recorded GRF applied at the recorded COP."""

    name = "replayed_grf"
    kernel_kind = REPLAYED
    root = ROOT_FIXED

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._hip0 = self.model.body("pelvis").pos.copy()  # world position of the fixed hip

    def _body_addresses(self) -> tuple[dict, dict]:
        return {}, {"hip0": (self._hip0[0], self._hip0[2])}


class ContactPlant(MujocoPlant):
    """SPEC 4.3: MuJoCo foot-floor contact; pelvis x imposed, z on the compliant support."""

    name = "contact"
    has_foot = True
    kernel_kind = CONTACT
    imposed_z = False

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        m = self.model
        self._x = int(m.jnt_qposadr[m.joint("rootx").id])
        self._z = int(m.jnt_qposadr[m.joint("rootz").id])
        self._vx = int(m.jnt_dofadr[m.joint("rootx").id])
        self._vz = int(m.jnt_dofadr[m.joint("rootz").id])
        self._ax = int(m.actuator("pelvis_x_drive").id)
        self._az = int(m.actuator("pelvis_z_support").id)
        self._pelvis0 = m.body("pelvis").pos.copy()
        self.foot_points = foot_points(self.foot)
        """Names of the foot's contact spheres, heel to toe (the trace's contact order)."""
        self._foot_index = {m.geom(g).id: i for i, g in enumerate(self.foot_points)}
        self._sensor_adr = np.array([m.sensor_adr[m.sensor(f"{g}_contact").id]
                                     for g in self.foot_points], dtype=np.int64)
        ankle = self.config.ankle
        self.ankle_mode = ankle.mode
        self._qa = self._va = self._aa = self._ankle_sensor = NO_ELEMENT
        self.ankle_drive = (0.0, 0.0, 0.0, 0.0)
        """ankle_drive's constants (ANKLE_DRIVE: inertia, kp, kd, acceleration feed-forward)
        for a driven or servo ankle, else zeros."""
        self.ankle_stiffness = math.nan
        """The driven ankle's stiffness about the recorded angle, N·m/rad (nan otherwise)."""
        if ankle.hinged:
            self._qa = int(m.jnt_qposadr[m.joint("ankle").id])
            self._va = int(m.jnt_dofadr[m.joint("ankle").id])
            self._ankle_sensor = int(m.sensor_adr[m.sensor("ankle_torque").id])
        g = self.geometry
        foot_inertia = g.foot_inertia + g.foot_mass * (g.foot_com[0] ** 2 + g.foot_com[1] ** 2)
        if ankle.mode == "servo":
            self._aa = int(m.actuator("ankle_drive").id)
            wa = 2 * math.pi * ankle.drive_frequency_hz
            self.ankle_drive = (ankle.armature + foot_inertia, wa * wa, 2 * wa, 1.0)
        elif ankle.mode == "driven":
            self._aa = int(m.actuator("ankle_drive").id)
            k = ankle.stiffness_scale * (ankle.stiffness if ankle.stiffness is not None
                                         else self._recorded_stiffness())
            self.ankle_stiffness = float(k)
            self.ankle_drive = (1.0, k, 2 * ankle.damping_ratio * math.sqrt(k * foot_inertia),
                                0.0)
        total = float(m.body_subtreemass[m.body("pelvis").id])
        self.mass_kg = total
        """The whole leg and pelvis the drives move, kg."""
        w = 2 * math.pi * self.config.drive_frequency_hz
        ws = 2 * math.pi * self.config.support_frequency_hz
        self.drive = PELVIS_DRIVE.pack({
            "imposed": 1.0 if self.imposed_z else 0.0,
            "inertia_x": total + float(m.dof_armature[self._vx]),
            "inertia_z": total + float(m.dof_armature[self._vz]), "kp": w * w, "kd": 2 * w,
            "mass": total, "support_k": total * ws * ws,
            "support_c": 2 * self.config.support_damping_ratio * total * ws})
        """pelvis_drive's constants for this plant (PELVIS_DRIVE)."""

    @property
    def recorded_inputs(self) -> tuple[str, ...]:
        """The pelvis support's recorded vertical GRF (compliant z), and the driven ankle's
        recorded moment (SPEC 4.5)."""
        fed = () if self.imposed_z else ("grf_z",)
        return fed + (("ankle_moment",) if self.ankle_mode == "driven" else ())

    def _leg_addresses(self) -> tuple[dict, dict]:
        li, lf = super()._leg_addresses()
        n = len(self._sensor_adr)
        li.update(qa=self._qa, va=self._va, aa=self._aa, sa=self._ankle_sensor, points=n,
                  sensors=[*self._sensor_adr.tolist(), *[NO_ELEMENT] * (MAX_POINTS - n)])
        lf["ankle_drive"] = self.ankle_drive
        return li, lf

    def _body_addresses(self) -> tuple[dict, dict]:
        return ({"x": self._x, "z": self._z, "vx": self._vx, "vz": self._vz, "ax": self._ax,
                 "az": self._az},
                {"pelvis0": (self._pelvis0[0], self._pelvis0[2]), "drive": self.drive,
                 "load_gain": self._load_gain(self.n_substeps)})

    def _load_gain(self, n: int) -> float:
        return self.load_filter_gain(n)

    def _foot_geometry(self) -> FootGeometry:
        """The calibrated foot (and the reference with the frame speed it found), or the
        subject's: asked for, or with a locked ankle (the calibration fits the foot to the
        recorded ankle angle, which a locked ankle does not follow). A driven ankle's reference
        carries the recorded ankle's moment on this plant's foot over that floor."""
        c, ankle = self.config, self.config.ankle
        if c.contact.foot == "subject" or not ankle.hinged:
            foot = subject_geometry(self.subject)
        elif c.foot_geometry is not None:
            foot = c.foot_geometry
        else:
            foot = calibrate(self.template, self.subject, c.hip_reference)
        moment = None
        if ankle.mode == "driven":
            g = self.geometry

            def moment(samples):
                return recorded_ankle_moment(g, foot.floor, samples)
        if foot.frame_speed or foot.cop_offset or moment is not None:
            self.ref = ReferenceTable(self.template, self.subject, self.dt, c.hip_reference,
                                      frame_speed=foot.frame_speed, ankle_moment=moment,
                                      cop_offset=foot.cop_offset)
        return foot

    def _recorded_stiffness(self) -> float:
        """The recorded ankle's quasi-stiffness in controlled dorsiflexion, N·m/rad, from one
        stride of the reference's ankle angle and moment (``calibration.quasi_stiffness``)."""
        r, n = self.ref, self.ref.stride_steps
        if not r.has_ankle:
            raise InputError("the gait has no ankle angle for the driven ankle to follow",
                             path=self.template.provenance.get("source"), column="ankle",
                             expected="an ankle channel (ankle_angle_deg or ankle_angle_r), "
                             "or another ankle (servo, afo, locked)")
        r.ensure(n)
        fz = r.field("grf_z")[:n]  # the fields' floats (their lists'), no list made
        stance = self.template.stance(np.arange(n) * self.dt) & (fz >= STANCE_THRESHOLD_N)
        return quasi_stiffness(r.field("ankle")[:n], r.field("ankle_moment")[:n], stance)

    def _set_root(self) -> None:
        d = self.data
        hip_x, hip_z, hip_vx, hip_vz, ankle, ankle_d = self.ref.values(
            0, ("hip_x", "hip_z", "hip_vx", "hip_vz", "ankle", "ankle_d"))
        d.qpos[self._x] = hip_x - self._pelvis0[0]
        d.qpos[self._z] = hip_z - self._pelvis0[2]
        d.qvel[self._vx] = hip_vx
        d.qvel[self._vz] = hip_vz
        if self._qa >= 0:
            d.qpos[self._qa], d.qvel[self._va] = ankle, ankle_d
        if not self.imposed_z:
            # start touching, not inside, the floor: a recorded posture can put the heel or
            # toe a little below it (SPEC 4.3), and the compliant support may rise
            mujoco.mj_kinematics(self.model, d)
            m, floor = self.model, self.foot.floor
            depth = max(floor + m.geom_size[g][0] - d.geom_xpos[g][2] for g in self._foot_index)
            if depth > 0.0:
                d.qpos[self._z] += depth

    def hip_position(self) -> tuple[float, float]:
        """Hip (pelvis) position (x, z) in the world, m."""
        d = self.data
        return (float(d.qpos[self._x] + self._pelvis0[0]),
                float(d.qpos[self._z] + self._pelvis0[2]))

    def hip_world(self) -> tuple[float, float]:
        return self.hip_position()

    def support_force(self) -> float:
        """Vertical force of the pelvis support at the last substep, N."""
        return float(self.data.ctrl[self._az])

    def contact_radii(self) -> tuple[float, float]:
        """Radii of the foot's contact spheres, m (``foot_points`` order)."""
        m = self.model
        return tuple(float(m.geom_size[m.geom(g).id][0]) for g in self.foot_points)

    def ankle_angle(self) -> float:
        """rad, + = dorsiflexion."""
        return float(self.data.qpos[self._qa]) if self._qa >= 0 else super().ankle_angle()

    def ankle_torque(self) -> float:
        """Moment on the foot from the shank through the ankle at the last substep, N·m,
        + = dorsiflexing (MuJoCo's torque sensor at the ankle: the servo's or the orthosis's
        moment less what the hinge's armature takes, i.e. what a real ankle would carry)."""
        return -float(self.data.sensordata[self._ankle_sensor + 1]) if self._qa >= 0 else \
            math.nan

    def foot_state(self):
        """(GRF (x, z) on the foot N, COP x relative to the hip m or nan, (P, 4) contact point
        (x, y, z) and penetration depth m per foot point (``foot_points``), nan rows without
        contact), from the foot sensors over the last substep."""
        points = np.empty((len(self.foot_points), 4))
        fx, fz, cop = foot_from_sensors(self.data.sensordata, self._sensor_adr,
                                        self.hip_position()[0], points)
        return (fx, fz), cop, points

    def foot_grf(self) -> tuple[float, float]:
        """Emergent ground reaction force on the foot (x, z), N."""
        return self.foot_state()[0]

    def sensor_readings(self, leg: int = 0) -> dict[str, float]:
        """``foot_load``: what an insole under leg ``leg``'s foot reads, N: the vertical force
        of the foot's contacts on the floor (the contact sensors' sum) through a first-order
        low-pass of ``PlantConfig.foot_load_filter_s``, sampled at the end of each step."""
        return {"foot_load": float(self.state[leg, LEG_STATE.at.sensor])}

    def load_filter_gain(self, n: int) -> float:
        """The foot-load low-pass's gain over n physics steps (1: no filter)."""
        tau = self.config.foot_load_filter_s
        return 1.0 - math.exp(-n * self.dt / tau) if tau > 0 else 1.0

    def reset(self, q=None, qd=None, activation=(0.0, 0.0, 0.0, 0.0)) -> None:
        super().reset(q, qd, activation)
        self.state[0, LEG_STATE.at.sensor] = self.foot_state()[0][1]  # the insole settled

    def cop(self) -> float:
        """Centre of pressure along x relative to the hip, m (nan without contact)."""
        return self.foot_state()[1]


class ContactImposedPlant(ContactPlant):
    """SPEC 4.3's imposed vertical mode: the hip height follows the recording kinematically."""

    name = "contact_imposed"
    imposed_z = True


class AnalyticPlant(Plant):
    """Eq 25 in numpy, integrated like MuJoCo's Euler (velocity first, then position), with the
    joint stops as MuJoCo computes its soft limits (``analytic.stop_torques``). Its state is
    read by ``step.observe`` as a one-leg replayed plant's ((knee, hip) at addresses 0, 1)."""

    name = "analytic"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.stops = joint_stops(self.subject) if self.config.joint_stops else None
        self.q = np.zeros(2)
        self.qd = np.zeros(2)

    def _set_state(self, q, qd) -> None:
        self.q[:] = q
        self.qd[:] = qd

    def knee_angle(self) -> float:
        return float(self.q[0])

    def hip_angle(self) -> float:
        return float(self.q[1])

    def knee_velocity(self) -> float:
        return float(self.qd[0])

    def hip_velocity(self) -> float:
        return float(self.qd[1])

    def warnings(self) -> dict[str, int]:
        return {} if np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.qd)) else {
            "NONFINITE_STATE": 1}

    def loop_arrays(self, n: int, scenario, data=None) -> LoopArrays:
        li = {"qk": 0, "qh": 1, "vk": 0, "vh": 1, "qa": NO_ELEMENT, "va": NO_ELEMENT,
              "aa": NO_ELEMENT, "sa": NO_ELEMENT, "foot": NO_ELEMENT,
              "actuators": [NO_ELEMENT] * 6, "points": 0, "sensors": [NO_ELEMENT] * MAX_POINTS}
        return self._arrays(n, scenario, REPLAYED, self.q, self.qd, np.zeros(1), np.zeros(2),
                            np.zeros(3), np.zeros(0), np.zeros(1, dtype=np.int32), None, None,
                            li, {"ankle_held": self.subject.orthosis_angle_rad}, {},
                            {"load_gain": 1.0})

    def advance_step(self, fns, arrays, i, k, substeps=None):
        """Eq 25's substeps in Python (OverflowError when the state diverges)."""
        r, s = self.ref, self.state[0]
        n = self.n_substeps if substeps is None else substeps
        row = arrays.rows[i if arrays.rows.shape[0] > 1 else 0, 0].tolist()
        act = LEG_STATE.get(s, "act").tolist()
        LEG_STATE.set(s, "u", arrays.command[0])
        u0, u1 = (float(v) for v in arrays.command[0])
        e0, e1 = (float(v) for v in arrays.external[i, 0])
        tq = [0.0] * 6
        at = LEG_STATE.at
        for _ in range(n):
            muscle_step(row, act, u0, u1, float(self.q[0]), float(self.qd[0]),
                        float(self.q[1]), float(self.qd[1]), tq)
            s[at.torques:at.torques + 6] = tq
            s[at.act:at.act + 4] = act
            tau = (tq[0] - tq[1] + tq[4] + e0, tq[2] - tq[3] + tq[5] + e1)
            grf = (r.grf_x[k], r.grf_z[k])
            s[at.grf_applied], s[at.grf_applied + 1] = grf
            qdd = dynamics.accelerations(self.geometry, self.q, self.qd, tau,
                                         (r.hip_ax[k], r.hip_az[k]), grf,
                                         (r.cop_rel[k], -r.hip_z[k]), self.stops, self.dt)
            self.qd[:] = self.qd + self.dt * qdd
            self.q[:] = self.q + self.dt * self.qd
            k += 1
            self.k = k  # where an overflow in the next substep stops the run
        return DONE, 0, k


@dataclass(frozen=True)
class BipedOptions:
    """The biped's own options (SPEC 4.5; SI)."""

    ankle: AnkleConfig = BIPED_ANKLE
    """Both ankles (default: the AFO of ``biped.BIPED_AFO_STIFFNESS`` with its stops of
    ``biped.AFO_STOP_STIFFNESS``)."""
    body_weight_support: float = 0.0
    """beta: the harness's upward force at the recorded hip height, as a share of M g (0: the
    legs carry the whole body; 0.3: clinical body-weight-supported training)."""
    harness_stretch_m: float = HARNESS_STRETCH_M
    """The harness spring's stretch at its preload, m (its stiffness is beta M g over it)."""
    arrest_drop_m: float = ARREST_DROP_M
    """The fall arrest catches the pelvis this far below the lowest recorded hip height, m."""
    left_phase: float | None = None
    """The left leg's reference: the right template this share of a stride ahead; None: the
    lead the recording's left heel strike gives it (1 - ``GaitTemplate.left_heel_strike_phase``:
    the left heel strikes that share into the right's stride), else half a stride (SPEC 4.5)."""
    foot: FootGeometry | None = None
    """A foot to use on both legs in place of the calibration (a saved one)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.body_weight_support < 1.0:
            raise ValueError(f"body-weight support must be in [0, 1), got "
                             f"{self.body_weight_support}")
        if not (self.harness_stretch_m > 0 and self.arrest_drop_m > 0):
            raise ValueError("the harness stretch and the arrest's drop must be positive")


class BipedPlant(MujocoPlant):
    """SPEC 4.5: two legs carry the body through MuJoCo contact: one pelvis with the
    head-arms-trunk on the walker (x on the recorded hip path, pitch held) and the harness
    (z free, ``beta`` M g through a one-sided spring, a fall arrest below), AFOs by default,
    each leg's four muscles, and no recorded force anywhere in the loop."""

    name = "biped"
    has_foot = True
    legs = 2
    leg_names = SIDES
    kernel_kind = BIPED
    default_ankle = BIPED_ANKLE
    body_loads = True
    options_class = BipedOptions

    def __init__(self, subject: Subject | None = None, template: GaitTemplate | None = None,
                 config: PlantConfig | None = None, muscles: MuscleParameters | None = None,
                 options: BipedOptions | None = None) -> None:
        self.options = options or BipedOptions()
        self._left_ref = None
        self.ankle_stiffness = math.nan
        """The driven ankle's stiffness about the recorded angle, N·m/rad (nan otherwise)."""
        super().__init__(subject, template, config, muscles)

    @property
    def refs(self) -> list:
        return [self.ref, self._left_ref]

    def resolved_options(self) -> dict:
        """The biped's options as it runs them (for a result's configuration): the options,
        the left leg's lead as resolved and where it came from, the harness's stiffness and
        the fall arrest's height."""
        out = asdict(self.options)
        out.update(left_phase=self.left_phase, left_phase_source=self.left_phase_source,
                   left_kinematics=self.left_kinematics, left_grf=self.left_grf,
                   harness_stiffness_n_per_m=float(WALKER_HARNESS.get(self.drive, "harness_k")
                                                   [0]),
                   arrest_height_m=self.arrest_height, mass_kg=self.mass_kg)
        return out

    @property
    def left_recording(self) -> str:
        """What the left leg's reference and recording (GRF, COP) are: the template has one
        leg's channels, so the right's, ``left_phase`` of a stride ahead."""
        lead = f"{self.left_phase:.3f} of a stride ahead ({self.left_phase_source})"
        kinematics = ("the recording's own left angles, in the left's stride, "
                      f"{lead}" if self.left_kinematics else f"the right leg's template {lead}")
        if self.left_grf:
            return (f"kinematics: {kinematics}; GRF: the recording's left foot's (grf_x_left, "
                    "grf_z_left, in its own stride); COP: the right's at the left's phase (the "
                    "template has no left COP)")
        return (f"kinematics: {kinematics}; GRF and COP: the right's at the left's phase (the "
                "template has no left GRF)")

    @property
    def body_weight_support(self) -> float:
        """beta: the harness's share of M g (``BipedOptions.body_weight_support``)."""
        return self.options.body_weight_support

    @property
    def recorded_inputs(self) -> tuple[str, ...]:
        """None with AFOs (or a servo or locked ankle); the driven ankle's recorded moment
        (SPEC 4.5: an option, marked as fed)."""
        return ("ankle_moment",) if self.options.ankle.mode == "driven" else ()

    def _foot_geometry(self) -> FootGeometry:
        """The calibrated foot on both legs (or the options' own, or the subject's), and both
        legs' references: the right leg as recorded, the left ``left_phase`` of a stride
        ahead (``BipedOptions.left_phase``; the calibration's frame speed on both)."""
        c, o = self.config, self.options
        if o.foot is not None:
            foot = o.foot
        elif c.contact.foot == "subject" or not o.ankle.hinged:
            foot = subject_geometry(self.subject)
        elif c.foot_geometry is not None:
            foot = c.foot_geometry
        else:
            foot = calibrate(self.template, self.subject, c.hip_reference)
        kw = {"frame_speed": foot.frame_speed, "cop_offset": foot.cop_offset}
        known = self.template.left_heel_strike_phase  # where in the right's stride
        self.left_phase = (o.left_phase if o.left_phase is not None  # the left's lead on it
                           else (1.0 - known) % 1.0 if known is not None else 0.5)
        """The left reference's lead on the right's, a share of the stride."""
        self.left_phase_source = ("given" if o.left_phase is not None else
                                  "the recording's left heel strike" if known is not None
                                  else "half a stride (the recording has no left GRF)")
        if o.ankle.mode == "driven":  # the recorded ankle's moment on this foot and floor
            g = self.geometry

            def moment(samples):
                return recorded_ankle_moment(g, foot.floor, samples)

            kw["ankle_moment"] = moment
        self.ref = ReferenceTable(self.template, self.subject, self.dt, c.hip_reference, **kw)
        self.left_grf = all(ch in self.template.channels for ch in LEFT_GRF_CHANNELS)
        """Whether the left leg's recording is the recording's own left GRF (in the left's
        stride), else the right's at the left's phase."""
        if self.left_grf:
            kw["grf_channels"] = LEFT_GRF_CHANNELS
        channels = self.template.channels
        self.left_kinematics = (known is not None and "knee_left" in channels
                                and f"{c.hip_reference}_left" in channels
                                and ("ankle" not in channels or "ankle_left" in channels))
        """Whether the left leg tracks the recording's own left angles (in its own stride:
        OpenSim IK's ``knee_angle_l``, ``hip_flexion_l``, ``ankle_angle_l``), else the right
        leg's template at its lead (SPEC 4.5)."""
        if self.left_kinematics:
            kw["side"] = "_left"
        self._left_ref = ReferenceTable(self.template, self.subject, self.dt, c.hip_reference,
                                        t0=self.left_phase * self.template.stride_time, **kw)
        return foot

    def _build_model(self):
        r, n = self.ref, self.ref.stride_steps
        r.ensure(n)
        self.arrest_height = float(min(r.hip_z[:n])) - self.options.arrest_drop_m
        """The hip height at which the fall arrest catches the pelvis, m."""
        return build_biped_model(self.subject, self.foot, contact=self.config.contact,
                                 ankle=self.options.ankle, timestep=self.dt,
                                 arrest_height=self.arrest_height,
                                 stops=self.config.joint_stops)

    def _find_elements(self) -> None:
        m = self.model
        self.foot_points = foot_points(self.foot)
        """Names of each foot's contact spheres, heel to toe (the trace's contact order)."""

        def qpos(name):
            return int(m.jnt_qposadr[m.joint(name).id])

        def dof(name):
            return int(m.jnt_dofadr[m.joint(name).id])

        self._legs_li, self._legs_lf = [], []
        for side in SIDES:
            def e(name, side=side):
                return leg_element(side, name)

            hinged = self.options.ankle.hinged
            n = len(self.foot_points)
            li = {"qk": qpos(e("knee")), "qh": qpos(e("hip")), "vk": dof(e("knee")),
                  "vh": dof(e("hip")), "foot": int(m.body(e("foot")).id),
                  "actuators": [m.actuator(e(a)).id
                                for a in (*MUSCLES, "knee_passive", "hip_passive")],
                  "qa": qpos(e("ankle")) if hinged else NO_ELEMENT,
                  "va": dof(e("ankle")) if hinged else NO_ELEMENT,
                  "aa": int(m.actuator(e("ankle_drive")).id)
                  if self.options.ankle.mode in ("servo", "driven") else NO_ELEMENT,
                  "sa": int(m.sensor_adr[m.sensor(e("ankle_torque")).id]) if hinged
                  else NO_ELEMENT, "points": n,
                  "sensors": [int(m.sensor_adr[m.sensor(e(f"{g}_contact")).id])
                              for g in self.foot_points] + [NO_ELEMENT] * (MAX_POINTS - n)}
            self._legs_li.append(li)
            self._legs_lf.append({"ankle_held": self.subject.orthosis_angle_rad,
                                  "ankle_drive": self._servo_constants(side)})
        first = self._legs_li[0]
        self._qk, self._qh, self._vk, self._vh = first["qk"], first["qh"], first["vk"], first["vh"]
        self._foot = first["foot"]
        self.muscle_actuators = list(first["actuators"])
        self._x, self._z = qpos("rootx"), qpos("rootz")
        self._vx, self._vz = dof("rootx"), dof("rootz")
        self._ax, self._az = int(m.actuator(WALKER).id), int(m.actuator(HARNESS).id)
        self._moment = int(m.sensor_adr[m.sensor(WALKER_MOMENT).id])
        self._pelvis0 = m.body("pelvis").pos.copy()
        self._arrest_z = float(m.jnt_range[m.joint("rootz").id][0])
        total = float(m.body_subtreemass[m.body("pelvis").id])
        self.mass_kg = total
        """The whole body, kg (the subject's mass)."""
        w = 2 * math.pi * self.config.drive_frequency_hz
        o = self.options
        preload = o.body_weight_support * total * GRAVITY
        self.drive = WALKER_HARNESS.pack({"kp": total * w * w, "kd": 2 * total * w,
                                          "preload": preload,
                                          "harness_k": preload / o.harness_stretch_m})
        """The walker's and the harness's constants (WALKER_HARNESS)."""

    def _servo_constants(self, side: str) -> tuple:
        """``kernels.ankle_drive``'s constants (ANKLE_DRIVE) of a servo or driven ankle (as
        the one-leg contact plant's: the driven ankle's stiffness the recording's
        quasi-stiffness, ``ankle_stiffness``), zeros otherwise."""
        g, a = self.geometry, self.options.ankle
        foot_inertia = g.foot_inertia + g.foot_mass * (g.foot_com[0] ** 2 + g.foot_com[1] ** 2)
        if a.mode == "driven":
            if math.isnan(self.ankle_stiffness):
                self.ankle_stiffness = float(a.stiffness_scale * (
                    a.stiffness if a.stiffness is not None
                    else ContactPlant._recorded_stiffness(self)))
            k = self.ankle_stiffness
            return (1.0, k, 2 * a.damping_ratio * math.sqrt(k * foot_inertia), 0.0)
        if a.mode != "servo":
            return (0.0, 0.0, 0.0, 0.0)
        wa = 2 * math.pi * a.drive_frequency_hz
        return (a.armature + foot_inertia, wa * wa, 2 * wa, 1.0)

    def _leg_addresses(self):
        return [dict(d) for d in self._legs_li], [dict(d) for d in self._legs_lf]

    def _body_addresses(self) -> tuple[dict, dict]:
        return ({"x": self._x, "z": self._z, "vx": self._vx, "vz": self._vz, "ax": self._ax,
                 "az": self._az, "moment": self._moment},
                {"pelvis0": (self._pelvis0[0], self._pelvis0[2]),
                 "drive": np.pad(self.drive, (0, BODY_FLOAT.widths["drive"] - len(self.drive))),
                 "load_gain": self._load_gain(self.n_substeps), "arrest_z": self._arrest_z})

    def _load_gain(self, n: int) -> float:
        tau = self.config.foot_load_filter_s
        return 1.0 - math.exp(-n * self.dt / tau) if tau > 0 else 1.0

    load_filter_gain = _load_gain

    def _set_state(self, q, qd) -> None:
        """Each leg at ``q``, ``qd`` (one (knee, hip) per leg; or the right's alone, the left on
        its reference at the current step), the pelvis on the recorded hip path, lowered or
        raised until the lowest foot sphere touches the floor."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        k = self.k
        q_legs, qd_legs = np.ndim(q) == 2, np.ndim(qd) == 2
        for leg, (li, r) in enumerate(zip(self._legs_li, self.refs, strict=True)):
            r.ensure(k)
            qk, qh = (q[leg] if q_legs else q if leg == 0 else (r.knee[k], r.hip[k]))
            vk, vh = (qd[leg] if qd_legs else qd if leg == 0 else (r.knee_d[k], r.hip_d[k]))
            d.qpos[li["qk"]], d.qpos[li["qh"]] = qk, qh
            d.qvel[li["vk"]], d.qvel[li["vh"]] = vk, vh
            if li["qa"] >= 0:
                d.qpos[li["qa"]], d.qvel[li["va"]] = r.ankle[k], r.ankle_d[k]
        r = self.ref
        d.qpos[self._x] = r.hip_x[k] - self._pelvis0[0]
        d.qpos[self._z] = r.hip_z[k] - self._pelvis0[2]
        d.qvel[self._vx], d.qvel[self._vz] = r.hip_vx[k], 0.0
        mujoco.mj_kinematics(m, d)
        spheres = [m.geom(leg_element(side, g)).id for side in SIDES for g in self.foot_points]
        floor = self.foot.floor
        depth = max(floor + m.geom_size[g][0] - d.geom_xpos[g][2] for g in spheres)
        d.qpos[self._z] += depth
        mujoco.mj_forward(m, d)

    def reset(self, q=None, qd=None, activation=(0.0, 0.0, 0.0, 0.0)) -> None:
        for muscles in self.leg_muscles[1:]:
            muscles.reset(activation)
        super().reset(q, qd, activation)
        for leg in range(self.legs):
            self.state[leg, LEG_STATE.at.sensor] = self.foot_load(leg)

    def foot_load(self, leg: int) -> float:
        """The vertical force of that leg's foot contacts on the floor now, N (unfiltered)."""
        li = self._legs_li[leg]
        n = li["points"]
        points = np.empty((n, 4))
        return foot_from_sensors(self.data.sensordata, np.array(li["sensors"][:n]), 0.0,
                                 points)[1]

    def leg_foot_state(self, leg: int):
        """That leg's (GRF (x, z) N, COP x relative to the hip m or nan, (P, 4) contact
        points) over the last substep (as ``ContactPlant.foot_state``)."""
        li = self._legs_li[leg]
        n = li["points"]
        points = np.empty((n, 4))
        fx, fz, cop = foot_from_sensors(self.data.sensordata, np.array(li["sensors"][:n]),
                                        self.hip_world()[0], points)
        return (fx, fz), cop, points

    def foot_state(self):
        return self.leg_foot_state(0)

    def foot_grf(self) -> tuple[float, float]:
        """The right foot's emergent GRF (x, z), N."""
        return self.leg_foot_state(0)[0]

    def cop(self) -> float:
        """The right foot's centre of pressure relative to the hip, m (nan without contact)."""
        return self.leg_foot_state(0)[1]

    def leg_ankle_angle(self, leg: int) -> float:
        """That leg's ankle angle, rad, + = dorsiflexion (the orthosis angle where locked)."""
        qa = self._legs_li[leg]["qa"]
        return float(self.data.qpos[qa]) if qa >= 0 else self.subject.orthosis_angle_rad

    def ankle_angle(self) -> float:
        """The right ankle's angle, rad, + = dorsiflexion."""
        return self.leg_ankle_angle(0)

    sensor_readings = ContactPlant.sensor_readings  # each leg's insole, as the one leg's

    def hip_world(self) -> tuple[float, float]:
        d = self.data
        return (float(d.qpos[self._x] + self._pelvis0[0]),
                float(d.qpos[self._z] + self._pelvis0[2]))

    def support_force(self) -> float:
        """The harness's force at the last substep, N."""
        return float(self.data.ctrl[self._az])

    def contact_radii(self) -> tuple[float, ...]:
        m = self.model
        return tuple(float(m.geom_size[m.geom(leg_element(SIDES[0], g)).id][0])
                     for g in self.foot_points)


PLANTS: dict[str, type[Plant]] = {c.name: c for c in (
    ReplayedGrfPlant, ContactPlant, ContactImposedPlant, AnalyticPlant, BipedPlant)}
"""The plant registry: every plant class by its name; a new plant is one entry here, and its
class attributes (``is_mujoco``, ``has_foot``, ``kernel_kind``) say what it is."""


def plant_names(*, mujoco: bool | None = None, foot: bool | None = None) -> tuple[str, ...]:
    """Registered plant names, optionally only those that are (not) MuJoCo or have (no) foot."""
    return tuple(n for n, c in PLANTS.items()
                 if (mujoco is None or c.is_mujoco == mujoco)
                 and (foot is None or c.has_foot == foot))


def plant_class(name: str) -> type[Plant]:
    """The registered plant class of that name; ValueError naming the choices otherwise."""
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; expected one of {', '.join(PLANTS)}")
    return PLANTS[name]


def make_plant(name: str, subject: Subject | None = None, template: GaitTemplate | None = None,
               config: PlantConfig | None = None, muscles: MuscleParameters | None = None,
               options=None) -> Plant:
    """A plant by name (one of PLANTS), reset to the start of the reference; ``options``: a
    plant's own options (``BipedOptions`` for the biped)."""
    cls = plant_class(name)
    if options is not None:
        plant = cls(subject, template, config, muscles, options=options)
    else:
        plant = cls(subject, template, config, muscles)
    plant.reset()
    return plant
