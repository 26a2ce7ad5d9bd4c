"""The .osim reader: bodies and joints of a scaled model, the pelvis pose, and the IK reader's
hip joint centre from them (not the pelvis origin)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fes_mujoco.errors import InputError
from fes_mujoco.gait.readers import load_gait, read_gait_csv, read_opensim
from fes_mujoco.patient.opensim import hip_centre_in_pelvis, pelvis_pose, read_osim, rotation


def _raw(recording_dir):
    raw = recording_dir / "raw"
    return (raw / "subject01_walk1_ik.mot", raw / "subject01_walk1_grf_15s.mot",
            raw / "subject01_simbody.osim")


def test_scaled_model_bodies_and_hip_offset(recording_dir):
    model = read_osim(_raw(recording_dir)[2])
    assert model.total_mass == pytest.approx(72.6, abs=1e-3)  # segments.csv: the subject
    np.testing.assert_allclose(hip_centre_in_pelvis(model), (-0.0724376, -0.0677245, 0.0855522))
    assert model.joint_with("knee_angle_r").child == "tibia_r"
    assert model.joint_to("pelvis").coordinates[:3] == ("pelvis_tilt", "pelvis_list",
                                                         "pelvis_rotation")


def test_ik_hip_is_the_joint_centre_with_the_model(recording_dir):
    """With the .osim, the IK hip is the hip joint centre: gait.csv's hip columns (computed
    independently by full forward kinematics) to a fraction of a millimetre; without it, the
    pelvis origin, several centimetres off."""
    ik, grf, osim = _raw(recording_dir)
    csv = np.genfromtxt(recording_dir / "gait.csv", delimiter=",", names=True)
    with_model = load_gait(osim, grf, ik)  # any order
    bare = read_opensim(ik, grf)
    for key, column in (("hip_x", "hip_x_m"), ("hip_z", "hip_y_m")):
        rms = np.sqrt(np.mean((np.interp(csv["t_source_s"], with_model.time, with_model[key])
                               - csv[column]) ** 2))
        assert rms < 0.001, key
        off = np.sqrt(np.mean((np.interp(csv["t_source_s"], bare.time, bare[key])
                               - csv[column]) ** 2))
        assert off > 0.05, key
    assert "hip joint centre" in with_model.source and "pelvis origin" in bare.source
    assert np.array_equal(with_model["knee"], bare["knee"])
    assert read_gait_csv(recording_dir / "gait.csv")  # the CSV is unaffected


def test_rotation_and_pose_by_hand(tmp_path):
    """OpenSim 3 layout; body-fixed rotations (tilt about z, then list about the new x)."""
    text = """<?xml version="1.0"?>
<OpenSimDocument><Model name="m"><BodySet><objects>
 <Body name="ground"><mass>0</mass></Body>
 <Body name="pelvis"><mass>10</mass><mass_center>0 0 0</mass_center>
  <Joint><CustomJoint name="ground_pelvis"><parent_body>ground</parent_body>
   <location_in_parent>0 0 0</location_in_parent>
   <orientation_in_parent>0 0 0</orientation_in_parent>
   <location>0 0 0</location><orientation>0 0 0</orientation>
   <SpatialTransform>
    <TransformAxis name="rotation1"><coordinates>tilt</coordinates><axis>0 0 1</axis>
     <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function>
    </TransformAxis>
    <TransformAxis name="rotation2"><coordinates>list</coordinates><axis>1 0 0</axis>
     <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function>
    </TransformAxis>
    <TransformAxis name="rotation3"><coordinates></coordinates><axis>0 1 0</axis>
     <function><Constant><value>0</value></Constant></function></TransformAxis>
    <TransformAxis name="translation1"><coordinates>tx</coordinates><axis>1 0 0</axis>
     <function><MultiplierFunction><function><LinearFunction><coefficients>1 0</coefficients>
     </LinearFunction></function><scale>2</scale></MultiplierFunction></function></TransformAxis>
   </SpatialTransform></CustomJoint></Joint></Body>
 <Body name="femur_r"><mass>5</mass><mass_center>0 -0.2 0</mass_center>
  <Joint><PinJoint name="hip_r"><parent_body>pelvis</parent_body>
   <location_in_parent>0.1 -0.1 0.08</location_in_parent></PinJoint></Joint></Body>
</objects></BodySet></Model></OpenSimDocument>"""
    path = tmp_path / "m.osim"
    path.write_text(text)
    model = read_osim(path)
    assert model.total_mass == 15 and model.joint_to("femur_r").parent == "pelvis"
    with pytest.raises(InputError, match="no joint has the coordinate 'hip_flexion_r'"):
        hip_centre_in_pelvis(model)  # a PinJoint's coordinate is not named in this file
    hip = np.array(model.joint_to("femur_r").parent_offset[0])
    tilt, lst = math.radians(30), math.radians(10)
    r, p = pelvis_pose(model, {"tilt": np.array([tilt]), "list": np.array([lst]),
                               "tx": np.array([0.5])})
    expected_r = rotation((0, 0, 1), tilt)[0] @ rotation((1, 0, 0), lst)[0]
    np.testing.assert_allclose(r[0], expected_r, atol=1e-15)
    np.testing.assert_allclose(p[0], (1.0, 0, 0))  # the multiplier's scale 2
    np.testing.assert_allclose(rotation((0, 0, 1), math.pi / 2)[0] @ (1, 0, 0), (0, 1, 0),
                               atol=1e-15)
    assert hip[0] == pytest.approx(0.1)
    with pytest.raises(InputError, match="coordinate 'list'"):
        pelvis_pose(model, {"tilt": np.array([tilt]), "tx": np.array([0.0])})


def test_bad_model_files(tmp_path):
    bad = tmp_path / "bad.osim"
    bad.write_text("<OpenSimDocument><Model>")
    with pytest.raises(InputError, match=r"bad.osim, line 1: not valid XML"):
        read_osim(bad)
    with pytest.raises(InputError, match="no such file"):
        read_osim(tmp_path / "none.osim")
    empty = tmp_path / "empty.osim"
    empty.write_text("<OpenSimDocument><Model/></OpenSimDocument>")
    with pytest.raises(InputError, match="no joints found"):
        read_osim(empty)


HAND_MODEL = """<?xml version="1.0"?>
<OpenSimDocument Version="40000"><Model name="hand"><BodySet><objects>
 <Body name="pelvis"><mass>10</mass><mass_center>0 0 0</mass_center></Body>
 <Body name="femur_r"><mass>7</mass><mass_center>0 -0.17 0</mass_center></Body>
 <Body name="tibia_r"><mass>3</mass><mass_center>0 -0.18 0</mass_center></Body>
 <Body name="talus_r"><mass>0.1</mass><mass_center>0 0 0</mass_center></Body>
 <Body name="calcn_r"><mass>1.0</mass><mass_center>0.1 0 0</mass_center></Body>
</objects></BodySet>
<JointSet><objects>
 <CustomJoint name="hip_r"><socket_parent_frame>pelvis_offset</socket_parent_frame>
  <socket_child_frame>femur_r_offset</socket_child_frame>
  <SpatialTransform><TransformAxis name="rotation1"><coordinates>hip_flexion_r</coordinates>
   <axis>0 0 1</axis><LinearFunction><coefficients>1 0</coefficients></LinearFunction>
  </TransformAxis></SpatialTransform>
  <frames><PhysicalOffsetFrame name="pelvis_offset"><socket_parent>/bodyset/pelvis</socket_parent>
   <translation>-0.07 -0.07 0.08</translation><orientation>0 0 0</orientation>
  </PhysicalOffsetFrame>
  <PhysicalOffsetFrame name="femur_r_offset"><socket_parent>/bodyset/femur_r</socket_parent>
   <translation>0.01 0.02 0</translation><orientation>0 0 0</orientation>
  </PhysicalOffsetFrame></frames></CustomJoint>
 <CustomJoint name="knee_r"><socket_parent_frame>femur_r_offset</socket_parent_frame>
  <socket_child_frame>tibia_r_offset</socket_child_frame>
  <SpatialTransform>
   <TransformAxis name="rotation1"><coordinates>knee_angle_r</coordinates><axis>0 0 1</axis>
    <LinearFunction><coefficients>1 0</coefficients></LinearFunction></TransformAxis>
   <TransformAxis name="translation2"><coordinates></coordinates><axis>0 1 0</axis>
    <Constant><value>-0.01</value></Constant></TransformAxis>
  </SpatialTransform>
  <frames><PhysicalOffsetFrame name="femur_r_offset"><socket_parent>/bodyset/femur_r</socket_parent>
   <translation>0 -0.4 0</translation><orientation>0 0 0.1</orientation>
  </PhysicalOffsetFrame>
  <PhysicalOffsetFrame name="tibia_r_offset"><socket_parent>/bodyset/tibia_r</socket_parent>
   <translation>0 0.02 0</translation><orientation>0 0 0</orientation>
  </PhysicalOffsetFrame></frames></CustomJoint>
 <CustomJoint name="ankle_r"><socket_parent_frame>tibia_r_offset</socket_parent_frame>
  <socket_child_frame>talus_r_offset</socket_child_frame>
  <SpatialTransform><TransformAxis name="rotation1"><coordinates>ankle_angle_r</coordinates>
   <axis>0 0 1</axis><LinearFunction><coefficients>1 0</coefficients></LinearFunction>
  </TransformAxis></SpatialTransform>
  <frames><PhysicalOffsetFrame name="tibia_r_offset"><socket_parent>/bodyset/tibia_r</socket_parent>
   <translation>0 -0.38 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
  <PhysicalOffsetFrame name="talus_r_offset"><socket_parent>/bodyset/talus_r</socket_parent>
   <translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
  </frames></CustomJoint>
 <WeldJoint name="subtalar_r"><socket_parent_frame>/bodyset/talus_r</socket_parent_frame>
  <socket_child_frame>/bodyset/calcn_r</socket_child_frame></WeldJoint>
</objects></JointSet>
<MarkerSet><objects>
 <Marker name="R.Heel"><socket_parent_frame>/bodyset/calcn_r</socket_parent_frame>
  <location>-0.05 -0.05 0</location></Marker>
 <Marker name="R.Toe.Tip"><socket_parent_frame>/bodyset/calcn_r</socket_parent_frame>
  <location>0.2 -0.05 0.0</location></Marker>
</objects></MarkerSet></Model></OpenSimDocument>"""


def test_leg_segments_by_hand(tmp_path):
    """OpenSim 4 layout: the knee centre through a rotated offset frame and a constant
    translation axis, the hip centre off the thigh's origin, the foot as the bodies below the
    ankle, foot length between the heel and toe-tip markers; the subject built from them."""
    from fes_mujoco.patient.opensim import leg_segments
    from fes_mujoco.patient.subject import WINTER_SHANK_LENGTH, WINTER_THIGH_LENGTH, load_subject

    path = tmp_path / "hand.osim"
    path.write_text(HAND_MODEL)
    seg = leg_segments(read_osim(path))
    knee = np.array([0, -0.4, 0]) + rotation((0, 0, 1), 0.1)[0] @ np.array([0, -0.01, 0])
    assert seg["thigh_length_m"] == pytest.approx(np.linalg.norm(knee - (0.01, 0.02, 0)),
                                                  abs=1e-12)
    assert seg["shank_length_m"] == pytest.approx(0.40, abs=1e-12)
    assert (seg["mass_kg"], seg["thigh_mass_kg"]) == pytest.approx((21.1, 7.0))
    assert (seg["shank_foot_mass_kg"], seg["foot_mass_kg"]) == pytest.approx((4.1, 1.1))
    assert seg["foot_length_m"] == pytest.approx(0.25, abs=1e-12)
    subject = load_subject(path)
    assert subject.name == "hand" and subject.thigh_length == seg["thigh_length_m"]
    assert subject.height_m == pytest.approx((seg["thigh_length_m"] + 0.40)
                                             / (WINTER_THIGH_LENGTH + WINTER_SHANK_LENGTH))
    broken = tmp_path / "broken.osim"
    broken.write_text(HAND_MODEL.replace("ankle_angle_r", "ankle_flexion_r"))
    with pytest.raises(InputError, match="broken.osim.*no joint has the coordinate "
                                         "'ankle_angle_r'"):
        load_subject(broken)


def test_subject_from_the_scaled_model(recording_dir):
    """``--subject model.osim`` gives the segments that segments.csv took from the same model
    (its rows say so), the static trial's foot length to a tenth of a millimetre, and a
    height within 1 % of the scale setup's."""
    from fes_mujoco.patient.subject import load_subject

    from_model = load_subject(_raw(recording_dir)[2])
    from_csv = load_subject(recording_dir / "segments.csv")
    assert from_model.mass_kg == pytest.approx(from_csv.mass_kg, abs=1e-3)
    for name in ("thigh_length", "shank_length"):
        assert getattr(from_model, name) == pytest.approx(getattr(from_csv, name), abs=1e-5)
    for name in ("thigh_mass", "shank_foot_mass", "foot_mass"):
        assert getattr(from_model, name) == pytest.approx(getattr(from_csv, name), abs=1e-3)
    assert from_model.foot_length == pytest.approx(from_csv.foot_length, abs=1e-4)
    assert from_model.height_m == pytest.approx(from_csv.height_m, rel=0.01)
