"""The ankle (SPEC 4.1, 4.3): hinged in the contact plants (driven to the recording, or a
passive AFO), locked and lumped in replayed_grf, whose runs stay bit-identical."""

from __future__ import annotations

import hashlib
import json
import math
import platform
from pathlib import Path

import mujoco
import numpy as np
import pytest

from fes_mujoco.cli import pseudo_random_stimulation
from fes_mujoco.patient.model import (
    AnkleConfig,
    ContactConfig,
    build_model,
    leg_geometry,
    split_shank,
)
from fes_mujoco.sim.plants import PlantConfig, make_plant
from fes_mujoco.studies.runner import RunSpec, execute

GOLDEN = Path(__file__).parent / "data" / "replayed_grf_digest.json"
FIELDS = ("t", "q", "qd", "q_ref", "u", "act", "torque", "external", "grf", "grf_recorded",
          "fatigue", "hip", "cop")


def _golden() -> dict:
    doc = json.loads(GOLDEN.read_text())
    if (doc["machine"], doc["mujoco"], doc["numpy"]) != (
            platform.machine(), mujoco.__version__, np.__version__):
        pytest.skip("the digest was made on another platform or library versions")
    return doc


def test_replayed_grf_runs_are_bit_identical_to_before_the_ankle():
    """replayed_grf compiles without the hinge, its foot lumped in the shank: the closed loop
    and the open-loop plant give the digests the code before the ankle gave."""
    doc = _golden()
    run = execute(RunSpec(plant="replayed_grf", scenario="fixed", strides=1, seed=3,
                          noise="off", overrides=(("stim_rate_limit", None),
                                                ("stim_min_burst_s", 0.0))),
                  compiled=False)  # afsmc without issue 24's stimulator: the digest's law
    h = hashlib.sha256()
    for name in FIELDS:
        h.update(np.ascontiguousarray(getattr(run.trace, name), dtype=float).tobytes())
    for key in ("s", "u_eq", "u_c"):
        h.update(np.ascontiguousarray(run.trace.internals[key]).tobytes())
    assert h.hexdigest() == doc["afsmc"]
    plant, u = make_plant("replayed_grf"), pseudo_random_stimulation(11, 2000)
    h = hashlib.sha256()
    for i in range(len(u)):
        plant.step(*u[i])
        h.update(np.array(plant.joint_state()).tobytes())
    assert h.hexdigest() == doc["open_loop"]
    m = plant.model
    assert m.njnt == 2 and m.nu == 6 and m.body_mass[m.body("foot").id] == 0.0


def test_hinged_foot_at_neutral_is_the_lumped_shank(subject):
    """Shank and foot on the hinge weigh, balance and turn about the knee as the lumped
    shank + foot does, so the hinge changes only what the ankle moves."""
    lumped = build_model(subject, ankle=AnkleConfig(mode="locked"))
    hinged = build_model(subject, ankle=AnkleConfig())
    out = []
    for m in (lumped, hinged):
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        knee = d.xpos[m.body("shank").id]
        ids = [m.body("shank").id, m.body("foot").id]
        mass = sum(m.body_mass[i] for i in ids)
        com = sum(m.body_mass[i] * d.xipos[i] for i in ids) / mass
        inertia = sum(m.body_inertia[i][1] + m.body_mass[i] * ((d.xipos[i] - knee)[[0, 2]] ** 2
                                                               ).sum() for i in ids)
        out.append((mass, com, inertia))
    assert out[1][0] == pytest.approx(out[0][0], rel=1e-12)
    np.testing.assert_allclose(out[1][1], out[0][1], atol=1e-12)
    assert out[1][2] == pytest.approx(out[0][2], rel=1e-12)
    g = leg_geometry(subject)
    m_s, _, i_s = split_shank(g)
    assert m_s == pytest.approx(g.shank_mass - subject.foot_mass) and i_s > 0
    assert subject.foot_mass == pytest.approx(1.5131)  # segments.csv: talus+calcn+toes


def test_servo_ankle_follows_the_recording_and_its_torque_is_what_the_foot_takes():
    plant = make_plant("contact", config=PlantConfig(ankle=AnkleConfig(mode="servo")))
    m, d, r = plant.model, plant.data, plant.ref
    worst, checked = 0.0, 0
    for _ in range(600):
        plant.step(0.0, 0.0)
        worst = max(worst, abs(plant.ankle_angle() - r.ankle[plant.k]))
        # the sensor's moment = the servo's force less what the hinge's armature took
        qacc = d.qacc[plant._va]
        expected = d.actuator_force[plant._aa] - m.dof_armature[plant._va] * qacc
        assert plant.ankle_torque() == pytest.approx(expected, rel=1e-6, abs=1e-6)
        checked += 1
    assert worst < math.radians(0.05) and checked == 600


def _set_to_reference(plant, k):
    """The contact plant's MjData on the reference at physics step k (positions, velocities,
    accelerations), contact off."""
    m, d, r = plant.model, plant.data, plant.ref
    r.ensure(k)
    mujoco.mj_resetData(m, d)
    for (qa, va), (x, v, a) in (
            ((plant._x, plant._vx), (r.hip_x[k] - plant._pelvis0[0], r.hip_vx[k], r.hip_ax[k])),
            ((plant._z, plant._vz), (r.hip_z[k] - plant._pelvis0[2], r.hip_vz[k], r.hip_az[k])),
            ((plant._qh, plant._vh), (r.hip[k], r.hip_d[k], r.hip_dd[k])),
            ((plant._qk, plant._vk), (r.knee[k], r.knee_d[k], r.knee_dd[k])),
            ((plant._qa, plant._va), (r.ankle[k], r.ankle_d[k], r.ankle_dd[k]))):
        d.qpos[qa], d.qvel[va], d.qacc[va] = x, v, a


@pytest.mark.parametrize("phase", [0.05, 0.3, 0.55, 0.8])
def test_recorded_ankle_moment_is_mujocos_inverse_dynamics(phase):
    """The driven ankle's feed-forward (the foot's Newton-Euler with the recorded GRF at the
    recorded COP) is the ankle torque MuJoCo's inverse dynamics needs for the recorded
    movement of this plant's leg and foot, less the GRF's generalized force: heel strike,
    mid-stance, push-off and swing."""
    plant = make_plant("contact")
    m, d, r = plant.model, plant.data, plant.ref
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    k = int(phase * plant.template.stride_time / plant.dt)
    _set_to_reference(plant, k)
    mujoco.mj_inverse(m, d)
    grf = np.zeros(m.nv)
    if r.grf_z[k] > 0:
        mujoco.mj_applyFT(m, d, np.array([r.grf_x[k], 0.0, r.grf_z[k]]), np.zeros(3),
                          np.array([r.hip_x[k] + r.cop_rel[k], 0.0, plant.foot.floor]),
                          m.body("foot").id, grf)
    needed = d.qfrc_inverse[plant._va] - grf[plant._va]
    assert r.ankle_moment[k] == pytest.approx(needed, rel=1e-9, abs=1e-9)
    assert (abs(r.ankle_moment[k]) > 50.0) == (0.2 < phase < 0.6)  # stance carries the body


def test_recorded_ankle_moment_of_a_foot_at_rest(subject):
    """Static check: the ankle holds the foot's weight and the GRF's moment about it."""
    from fes_mujoco.patient.dynamics import recorded_ankle_moment

    g = leg_geometry(subject)
    zero = np.zeros(1)
    hip_z = g.thigh_length + g.shank_length + 0.1  # the ankle 0.1 m above the floor
    s = {name: zero for name in ("hip", "hip_d", "hip_dd", "knee", "knee_d", "knee_dd",
                                 "ankle", "ankle_d", "ankle_dd", "hip_ax", "hip_az")}
    s.update(hip_z=np.array([hip_z]), grf_x=np.array([40.0]), grf_z=np.array([600.0]),
             cop_rel=np.array([0.12]))
    got = recorded_ankle_moment(g, 0.0, s)[0]
    expected = g.foot_com[0] * g.foot_mass * 9.81 - (0.12 * 600.0 - (-0.1) * 40.0)
    assert got == pytest.approx(expected, rel=1e-12)


def test_quasi_stiffness_is_the_slope_of_controlled_dorsiflexion():
    from fes_mujoco.errors import InputError
    from fes_mujoco.gait.calibration import quasi_stiffness

    t = np.linspace(0.0, 1.0, 1001)
    stance = t < 0.62
    ankle = np.where(t < 0.1, -0.05 * t / 0.1, -0.05 + 0.35 * (t - 0.1))  # plantar, then dorsi
    ankle = np.where(t > 0.5, ankle[500] - 1.5 * (t - 0.5), ankle)  # push-off
    moment = -560.0 * (ankle + 0.05) + np.where(t > 0.5, 30.0, 0.0)
    assert quasi_stiffness(ankle, moment, stance) == pytest.approx(560.0, rel=1e-9)
    with pytest.raises(InputError, match="does not resist"):
        quasi_stiffness(ankle, -moment, stance)
    with pytest.raises(InputError, match="too little stance"):
        quasi_stiffness(ankle, moment, t < 0.04)


def test_driven_ankle_gives_the_recorded_moment_and_yields_with_its_stiffness():
    """On the ceiling (no muscles), the driven ankle's torque is the recorded moment plus its
    stiffness and damping times the deviation, the torque sensor reads it (a bare hinge), the
    stiffness is the recording's own quasi-stiffness, and the ankle stays near the recording."""
    from fes_mujoco.gait.calibration import quasi_stiffness
    from fes_mujoco.gait.readers import STANCE_THRESHOLD_N

    run = execute(RunSpec(controller="ideal_torque", plant="contact", strides=2,
                          noise="off"), compiled=False)
    plant, tr = run.plant, run.trace
    r, n = plant.ref, plant.ref.stride_steps
    k_stiff = plant.ankle_stiffness
    stance = plant.template.stance(np.arange(n) * plant.dt) & (
        np.asarray(r.grf_z[:n]) >= STANCE_THRESHOLD_N)
    assert k_stiff == quasi_stiffness(np.asarray(r.ankle[:n]), np.asarray(r.ankle_moment[:n]),
                                      stance)
    assert 300.0 < k_stiff < 900.0  # N·m/rad: 559 on the shared recording (9.7 N·m/deg)
    p, d, m = plant.ankle_drive, plant.data, plant.model
    assert p[0] == 1.0 and p[3] == 0.0 and m.dof_armature[plant._va] == 0.0
    for _ in range(3):  # one more physics step at a time, from the state it starts in
        k, a, ad = plant.k, float(d.qpos[plant._qa]), float(d.qvel[plant._va])
        plant.advance(1)
        expected = r.ankle_moment[k] + p[1] * (r.ankle[k] - a) + p[2] * (r.ankle_d[k] - ad)
        assert d.ctrl[plant._aa] == pytest.approx(expected, rel=1e-12)
        # the sensor reads what the drive gives the foot (no armature to take a share)
        assert plant.ankle_torque() == pytest.approx(d.actuator_force[plant._aa], rel=1e-6)
    dev = np.degrees(tr.ankle - np.asarray(r.ankle[:2 * n * plant.n_substeps:plant.n_substeps]
                                           [:len(tr.t)]))
    assert np.abs(dev).max() < 3.0 and np.sqrt(np.mean(dev ** 2)) < 1.0


def test_foot_load_sensor_is_a_first_order_low_pass():
    """The insole's reading follows the contact force through exp(-dt/tau) per step; with no
    filter it is the contact force itself."""
    plant = make_plant("contact")
    gain = 1.0 - math.exp(-plant.config.control_dt / plant.config.foot_load_filter_s)
    assert plant.load_filter_gain(plant.n_substeps) == pytest.approx(gain, rel=1e-12)
    y = plant.sensor_readings()["foot_load"]
    assert y == plant.foot_grf()[1]  # settled at reset
    lagged = 0
    for _ in range(300):
        plant.step(0.3, 0.2)
        raw = plant.foot_grf()[1]
        y = y + gain * (raw - y)
        assert plant.sensor_readings()["foot_load"] == pytest.approx(y, rel=1e-12, abs=1e-9)
        lagged += abs(y - raw) > 1.0
    assert lagged > 100  # it does lag the heel strike's loading
    raw_plant = make_plant("contact", config=PlantConfig(foot_load_filter_s=0.0))
    for _ in range(50):
        raw_plant.step(0.3, 0.2)
        assert raw_plant.sensor_readings()["foot_load"] == raw_plant.foot_grf()[1]


def test_afo_is_a_spring_about_the_orthosis_angle_with_stops(subject):
    ankle = AnkleConfig(mode="afo")
    plant = make_plant("contact", config=PlantConfig(ankle=ankle))
    m, d = plant.model, plant.data
    j = m.joint("ankle").id
    assert m.jnt_limited[j] and m.nu == 8  # no servo on an AFO
    np.testing.assert_allclose(m.jnt_range[j], np.array(ankle.afo_range)
                               + subject.orthosis_angle_rad)
    d.qpos[plant._qa], d.qvel[plant._va] = 0.1, 0.0
    d.qpos[plant._z] += 0.3  # foot in the air
    mujoco.mj_forward(m, d)
    mujoco.mj_rnePostConstraint(m, d)
    mujoco.mj_sensorAcc(m, d)
    assert plant.ankle_torque() == pytest.approx(-ankle.afo_stiffness * 0.1, rel=1e-9)


def test_a_locked_ankle_stands_on_the_subjects_foot():
    """The calibration fits the foot to the recorded ankle angle: a locked ankle gets the
    subject's (uncalibrated) foot, as ContactConfig(foot='subject') does."""
    locked = make_plant("contact", config=PlantConfig(ankle=AnkleConfig(mode="locked")))
    asked = make_plant("contact", config=PlantConfig(ankle=AnkleConfig(mode="locked"),
                                                     contact=ContactConfig(foot="subject")))
    assert locked.foot == asked.foot and locked.foot.source == "subject"
    assert locked.model.nq == 4 and math.isnan(locked.ankle_torque())
    assert make_plant("contact").foot.source.startswith("fit")
    with pytest.raises(ValueError, match="ankle mode"):
        AnkleConfig(mode="free")
