"""The biped (SPEC 4.5): two legs carry the body through contact, and nothing recorded but the
kinematics enters its loop."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from fes_mujoco.constants import GRAVITY
from fes_mujoco.gait.template import load_template
from fes_mujoco.patient.biped import AFO_STOP_STIFFNESS, SIDES, leg_element
from fes_mujoco.sim.closed_loop import run_closed_loop
from fes_mujoco.sim.plants import BipedOptions, BipedPlant, make_plant
from fes_mujoco_controllers.pid import Pid, PidConfig

STRIDES = 2


class PD:
    """A user's one-leg Python controller, one instance per leg."""

    def __init__(self, kp=8.0, kd=0.3):
        self.kp, self.kd = kp, kd

    def reset(self):
        pass

    def step(self, t, x, ref):
        (qk, qh), (vk, vh), _ = ref
        return tuple(max(-1.0, min(1.0, self.kp * (r - q) + self.kd * (v - w)))
                     for r, q, v, w in zip((qk, qh), (x[0], x[2]), (vk, vh), (x[1], x[3]),
                                           strict=True))


def _pid():
    """The built-in PID (a compiled kernel), no feed-forward: the same on both legs."""
    return Pid(PidConfig(kp=(8.0, 8.0), ki=(0.0, 0.0), kd=(0.3, 0.3), control_dt=1e-3))


def _steps(plant, strides=STRIDES):
    return int(round(strides * plant.template.stride_time / plant.config.control_dt))


@pytest.fixture(scope="module")
def walked():
    plant = make_plant("biped")
    trace = run_closed_loop(plant, [PD(), PD()], _steps(plant))
    return plant, trace


def test_the_legs_carry_the_whole_body(walked):
    """The model weighs the subject; the harness gives nothing at beta = 0; over the second
    stride the feet's vertical forces average the body weight and the walker's horizontal
    force stays a fraction of it; the pelvis never reaches the fall arrest."""
    plant, tr = walked
    assert tr.completed and len(tr.legs) == 2 and [t.leg for t in tr.legs] == list(SIDES)
    assert plant.mass_kg == pytest.approx(plant.subject.mass_kg, rel=1e-9)
    weight = plant.mass_kg * GRAVITY
    assert np.all(tr.support == 0.0)  # beta = 0: the harness never acts
    second = tr.t >= plant.template.stride_time
    fz = sum(leg.grf[second, 1] for leg in tr.legs)
    assert np.mean(fz) == pytest.approx(weight, rel=0.03)
    walker = tr.walker[second, 0]
    assert np.sqrt(np.mean(walker ** 2)) < 0.25 * weight
    assert tr.hip[:, 1].min() > plant.arrest_height + 0.03
    for leg in tr.legs:  # each foot bears weight and leaves the floor
        assert np.nanmax(leg.grf[:, 1]) > 0.5 * weight and np.mean(leg.grf[:, 1] == 0) > 0.2
        assert np.degrees(np.abs(leg.q - leg.q_ref)).mean() < 5.0


def test_forces_balance_the_momentum_change_at_every_step():
    """At each physics step the feet's contact forces (their sensors), the walker, the harness
    and gravity equal the rate of change of the bodies' linear momentum (the root rows of
    M qacc + bias, gravity taken out), to 1e-6 BW: no force enters that the plant does not
    report."""
    plant = BipedPlant(options=BipedOptions(body_weight_support=0.3))
    plant.reset()
    m, d = plant.model, plant.data
    weight = plant.mass_kg * GRAVITY
    ctrls = [PD(), PD()]
    x, z = plant._vx, plant._vz
    worst, steps, harnessed = 0.0, 0, 0
    for _ in range(_steps(plant, 1)):
        for leg, c in enumerate(ctrls):
            r = plant.refs[leg]
            li = plant._legs_li[leg]
            q = (d.qpos[li["qk"]], d.qvel[li["vk"]], d.qpos[li["qh"]], d.qvel[li["vh"]])
            k = plant.k
            u = c.step(plant.time, q, ((r.knee[k], r.hip[k]), (r.knee_d[k], r.hip_d[k]),
                                       (0.0, 0.0)))
            plant.state[leg, 0:2] = u
        for _ in range(plant.n_substeps):
            plant.advance(1)
            ma = np.zeros(m.nv)
            mujoco.mj_mulM(m, d, ma, d.qacc)
            rate = ma + d.qfrc_bias  # rootz's bias holds the weight: take it out below
            fx = fz = 0.0
            for side in SIDES:
                for g in plant.foot_points:
                    adr = m.sensor_adr[m.sensor(leg_element(side, f"{g}_contact")).id]
                    pts = np.empty((1, 4))
                    from fes_mujoco.sim.kernels import foot_from_sensors

                    gx, gz, _ = foot_from_sensors(d.sensordata, np.array([adr]), 0.0, pts)
                    fx, fz = fx + gx, fz + gz
            walker, harness = d.ctrl[plant._ax], d.ctrl[plant._az]
            res_x = rate[x] - (fx + walker)
            res_z = (rate[z] - weight) - (fz + harness - weight)
            worst = max(worst, abs(res_x), abs(res_z))
            steps += 1
            harnessed += harness > 0.1 * weight
    assert steps > 2000 and harnessed > steps / 2  # the harness carried part of the body
    assert worst < 1e-6 * weight, worst


def test_no_recorded_force_reaches_the_loop():
    """With the same calibrated foot, every recorded GRF and COP sample replaced by zeros
    leaves the biped's trace bit-identical (no noise; a compiled PID per leg), but for the
    recorded GRF it logs beside its own."""
    template = load_template()
    real = BipedPlant(template=template)
    zeros = {name: dataclasses.replace(f, a0=0.0, a=tuple(0.0 for _ in f.a),
                                       b=tuple(0.0 for _ in f.b))
             for name, f in template.channels.items()
             if name.startswith("grf") or name == "cop_rel"}  # both feet's
    blind = dataclasses.replace(template, channels={**template.channels, **zeros},
                                grf_band={})
    fake = BipedPlant(template=blind, options=BipedOptions(foot=real.foot))
    traces = []
    for plant in (real, fake):
        plant.reset()
        traces.append(run_closed_loop(plant, [_pid(), _pid()], _steps(plant)))
    a, b = traces
    assert a.loop == b.loop == "compiled" and a.completed
    for la, lb in zip(a.legs, b.legs, strict=True):
        assert np.abs(la.grf_recorded).max() > 500 and np.abs(lb.grf_recorded).max() == 0.0
    for la, lb in zip(a.legs, b.legs, strict=True):
        for f in dataclasses.fields(la):
            x, y = getattr(la, f.name), getattr(lb, f.name)
            if isinstance(x, np.ndarray) and f.name != "grf_recorded":
                np.testing.assert_array_equal(x, y, err_msg=f"{la.leg} {f.name}")
    assert real.recorded_inputs == () and make_plant("replayed_grf").recorded_inputs
    assert make_plant("contact").recorded_inputs == ("grf_z", "ankle_moment")


def test_compiled_and_python_biped_traces_are_identical(walked):
    plant, compiled = walked
    plant.reset()
    python = run_closed_loop(plant, [PD(), PD()], _steps(plant), compiled=False)
    assert (compiled.loop, python.loop) == ("compiled step, python controller", "python")
    for la, lb in zip(compiled.legs, python.legs, strict=True):
        for f in dataclasses.fields(la):
            x, y = getattr(la, f.name), getattr(lb, f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f"{la.leg} {f.name}")


def test_the_afo_stop_has_its_stated_stiffness():
    """Past the AFO's dorsiflexion stop the moment grows by AFO_STOP_STIFFNESS per radian (the
    orthosis's own spring, not MuJoCo's soft limit), on top of its own stiffness about neutral."""
    plant = make_plant("biped")
    m, d = plant.model, plant.data
    ankle = plant.options.ankle
    neutral = plant.subject.orthosis_angle_rad
    adr = m.jnt_qposadr[m.joint(leg_element("right", "ankle")).id]
    dof = m.jnt_dofadr[m.joint(leg_element("right", "ankle")).id]

    def passive(angle):
        d.qpos[adr], d.qvel[:] = angle, 0.0
        mujoco.mj_forward(m, d)
        return float(d.qfrc_passive[dof])

    stop = neutral + ankle.afo_range[1]
    inside = passive(stop - 0.01) - passive(stop - 0.02)
    beyond = passive(stop + 0.02) - passive(stop + 0.01)
    assert inside == pytest.approx(-ankle.afo_stiffness * 0.01, rel=1e-6)
    assert beyond == pytest.approx(-(ankle.afo_stiffness + AFO_STOP_STIFFNESS) * 0.01, rel=1e-6)
    assert AFO_STOP_STIFFNESS == pytest.approx(10.0 * 180.0 / math.pi)


def test_a_biped_refuses_what_it_cannot_take():
    with pytest.raises(ValueError, match="one controller per leg"):
        run_closed_loop(make_plant("biped"), PD(), 5)
    from fes_mujoco.patient.model import AnkleConfig

    driven = BipedPlant(options=BipedOptions(ankle=AnkleConfig(mode="driven")))
    assert driven.recorded_inputs == ("ankle_moment",)  # an option, marked as fed
    with pytest.raises(ValueError, match="body-weight support"):
        BipedOptions(body_weight_support=1.2)


def test_step_legs_holds_each_legs_own_stimulation():
    """``step_legs`` holds one (knee, hip) stimulation per leg (what ``summary`` steps the
    biped with): opposite knee commands give each leg its own muscle activated."""
    from fes_mujoco.sim.layout import LEG_STATE
    from fes_mujoco.sim.plants import make_plant

    plant = make_plant("biped")
    for _ in range(100):
        plant.step_legs([(1.0, 0.0), (-1.0, 0.0)])
    right, left = (LEG_STATE.get(plant.state[leg], "act") for leg in range(2))
    assert right[0] > 0.9 and right[1] < 0.05  # knee flexor, knee extensor (MUSCLES order)
    assert left[1] > 0.9 and left[0] < 0.05
    with pytest.raises(ValueError, match="2 legs"):
        plant.step_legs([(0.0, 0.0)])


def test_stepping_the_biped_past_its_references_first_block():
    """Stepped a control step at a time (``step_legs``, ``dm_task``), the biped samples every
    leg's reference as it goes, as ``prepare`` samples them for a closed loop: past the first
    block of samples (2 s) its state equals a prepared twin's (the left's reference, not
    extended, was read past its end)."""
    from fes_mujoco.sim.plants import make_plant

    stepped, prepared = make_plant("biped"), make_plant("biped")
    n = 2300  # control steps: past the first 2 s
    prepared.prepare(n)
    for _ in range(n):
        for plant in (stepped, prepared):
            plant.step_legs([(0.0, 0.0), (0.0, 0.0)])
    for leg in range(2):
        a, b = stepped.leg_view(leg), prepared.leg_view(leg)
        assert (a.knee_angle(), a.hip_angle()) == (b.knee_angle(), b.hip_angle())
    assert stepped.hip_world() == prepared.hip_world()
