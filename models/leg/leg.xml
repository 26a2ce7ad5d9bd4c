<!--
  fes_mujoco planar leg: pelvis on x/z slides and a pitch hinge, thigh on the hip hinge, shank on
  the knee hinge, foot on the ankle hinge (removed, and the foot welded at the orthosis angle
  with its mass in the shank, where the ankle is locked: replayed_grf). Numbers here are the
  default subject's (OpenSim subject01) with the driven ankle and the subject's own heel and toe
  points (a test holds them equal to the builder's); fes_mujoco.patient.model rewrites every
  size and mass for the subject and recording it is asked to build, so edit the code, not a
  copy of this file. See README.md for provenance. Joint axes make qpos equal to the angles of
  SPEC 2: hip axis -y (+ = thigh forward), knee axis +y (+ = flexion), ankle axis -y
  (+ = dorsiflexion). Hip and knee carry soft joint stops (class "stop").
-->
<mujoco model="fes_leg">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.0005" integrator="implicitfast" cone="elliptic"/>

  <default>
    <default class="leg">
      <joint type="hinge" damping="0" armature="0" limited="false"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.7 0.6 1"/>
      <motor ctrllimited="false"/>
      <default class="stop">
        <!-- Joint stops (SPEC 3, range of motion): soft limits, inactive inside the range. -->
        <joint limited="true" solreflimit="0.002 1" solimplimit="0.95 0.99 0.001 0.5 2"/>
      </default>
    </default>
    <default class="sole">
      <!-- Only the floor collides with the foot: floor conaffinity 2, foot contype 2. -->
      <geom type="sphere" size="0.01" contype="2" conaffinity="0" condim="3" group="2"
            priority="1" friction="1.0 0.005 0.0001" solref="0.04 1"
            solimp="0.9 0.99 0.003 0.5 2" rgba="0.2 0.5 0.9 1"/>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 0.98754" childclass="leg">
      <joint name="rootx" type="slide" axis="1 0 0"/>
      <joint name="rootz" type="slide" axis="0 0 1"/>
      <joint name="pelvis_pitch" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" mass="58.0219" diaginertia="1 1 1"/>
      <geom name="pelvis_geom" type="sphere" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <body name="thigh" pos="0 0 0">
        <joint name="hip" class="stop" axis="0 -1 0" range="-0.698132 1.919862"/>
        <inertial pos="0 0 -0.196638" mass="8.984" diaginertia="0.193301 0.193301 0.193301"/>
        <geom name="thigh_geom" fromto="0 0 0 0 0 -0.45413" size="0.06"/>
        <body name="shank" pos="0 0 -0.45413">
          <joint name="knee" class="stop" axis="0 1 0" range="-0.087266 2.443461"/>
          <inertial pos="-0.037075 0 -0.180609" mass="4.081" diaginertia="0.02727 0.02727 0.02727"/>
          <geom name="shank_geom" fromto="0 0 0 0 0 -0.42507" size="0.045"/>
          <geom name="orthosis_geom" type="box" pos="0 0 -0.3" size="0.05 0.055 0.08"
                rgba="0.3 0.3 0.35 0.6"/>
          <body name="foot" pos="0 0 -0.42507">
            <joint name="ankle" axis="0 -1 0"/>
            <inertial pos="0.099995 0 -0.05417" mass="1.5131" diaginertia="0.013654 0.013654 0.013654"/>
            <geom name="foot_geom" type="box" pos="0.069967 0 -0.081255" size="0.130022 0.045 0.027085"
                  rgba="0.85 0.7 0.6 1"/>
            <site name="ankle" pos="0 0 0" size="0.01"/>
            <geom name="heel" class="sole" pos="-0.060055 0 -0.09834"/>
            <geom name="toe" class="sole" pos="0.19999 0 -0.09834"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Muscle torques (ctrl = active torque >= 0, N·m, from fes_mujoco.patient.muscles each step). -->
    <motor name="knee_flexor" joint="knee" gear="1" class="leg"/>
    <motor name="knee_extensor" joint="knee" gear="-1" class="leg"/>
    <motor name="hip_flexor" joint="hip" gear="1" class="leg"/>
    <motor name="hip_extensor" joint="hip" gear="-1" class="leg"/>
    <!-- Passive tissue, ctrl = -tau_r of eq 30, N·m. -->
    <motor name="knee_passive" joint="knee" gear="1" class="leg"/>
    <motor name="hip_passive" joint="hip" gear="1" class="leg"/>
    <!-- Pelvis drives: imposed horizontal path and the vertical support (SPEC 4.3), N. -->
    <motor name="pelvis_x_drive" joint="rootx" gear="1" class="leg"/>
    <motor name="pelvis_z_support" joint="rootz" gear="1" class="leg"/>
    <motor name="pelvis_pitch_drive" joint="pelvis_pitch" gear="1" class="leg"/>
    <!-- Ankle: the servo that drives it to the recorded angle (SPEC 4.3), N·m. -->
    <motor name="ankle_drive" joint="ankle" gear="1" class="leg"/>
  </actuator>
</mujoco>
