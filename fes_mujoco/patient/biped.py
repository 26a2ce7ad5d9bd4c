"""Build the two-leg body of the ``biped`` plant (SPEC 4.5) with MjSpec, from the one leg.

The leg is defined once: ``model.build_spec`` builds the one-leg scene for the subject (every
size, mass, contact, ankle and stop written from the subject's numbers, models/leg/leg.xml's
structure), and this module copies its thigh subtree twice onto one pelvis with MjSpec's
attach, prefixed ``right_`` and ``left_``. MuJoCo copies with a body everything that refers to
it (joints, geoms, sites, the muscle and passive motors, the ankle and contact sensors, the
AFO's stop tendon), so every name of the one-leg model exists per leg as ``{side}_{name}``
(``right_knee_flexor``, ``left_heel_contact``, ...). What is the body's, not a leg's:

- the pelvis carries the head-arms-trunk (HAT): the whole body less two legs, so the model
  weighs the subject (the orthoses' mass is the legs'), its centre of mass at ``hat_com``;
- it slides on ``rootx`` and ``rootz`` and does not pitch (no pitch DOF: the walker holds it;
  the moment it takes is the ``walker_moment`` torque sensor at the ``hip`` site, exact and
  free of a drive's dynamics);
- ``walker`` (a motor on rootx, N: the walker's horizontal force, computed by the plant),
  ``harness`` (a motor on rootz, N: the body-weight support) and the fall arrest (a limit on
  rootz ``arrest_height`` m above the world's zero; none where it is None);
- ``walker_force`` and ``walker_moment``: force and torque sensors at the ``hip`` site (what
  the world gives the pelvis through its slides: walker, harness, arrest, and the moment that
  holds its pitch).

Both legs hang from the same hip point in the sagittal plane; their frames are set
HIP_HALF_WIDTH to either side along y only to be seen apart (the model has no lateral DOF, so
it changes no force or motion in the plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from fes_mujoco.constants import PHYSICS_DT
from fes_mujoco.patient.foot import FootGeometry
from fes_mujoco.patient.model import (
    ROOT_SLIDING,
    AnkleConfig,
    ContactConfig,
    build_spec,
    leg_geometry,
)
from fes_mujoco.patient.subject import Subject

SIDES = ("right", "left")  # the legs, in the order of their DOFs, actuators and sensors
HIP_HALF_WIDTH = 0.0835  # m, each hip's lateral offset (gait2392's hip joint centres; visual)
WINTER_TRUNK_LENGTH = 0.288  # of height: greater trochanter (0.530 H) to glenohumeral (0.818 H)
WINTER_HAT_COM = 0.626  # of the trunk length, above the greater trochanter (Winter 2009, HAT)
WINTER_HAT_GYRATION = 0.496  # of the trunk length, about the HAT's COM (Winter 2009)
AFO_STOP_STIFFNESS = 10.0 * 180.0 / math.pi  # N·m/rad, the AFO stops' spring (10 N·m/deg)
BIPED_AFO_STIFFNESS = 4.7 * 180.0 / math.pi
"""N·m/rad, the biped's AFO about the orthosis angle (4.7 N·m/deg): the middle of the range
dorsal leaf spring AFOs are fitted in for calf muscle weakness (2.8 to 6.6 N·m/deg, Waterval
et al. 2019, J NeuroEng Rehabil 16:120). The paper's patient has no voluntary calf or shin
muscle, so the orthosis alone holds the foot and carries the ankle's stance moment; the one-leg
plants' AFO (``AnkleConfig.afo_stiffness``, 2 N·m/deg, from the range of commercial carbon
AFOs at large) is unchanged (docs/decisions.md, "The biped's GRF: where the excess came
from")."""
ARREST_DROP_M = 0.1  # m below the lowest recorded hip height where the fall arrest catches
HARNESS_STRETCH_M = 0.2  # m: the harness spring's stretch at its preload (a soft support)
ARREST_SOLREF = (0.01, 1.0)  # the fall arrest's limit: (time constant s, damping ratio)
ARREST_SOLIMP = (0.9, 0.99, 0.001, 0.5, 2.0)  # its impedance (as the joint stops')
ARREST_TOP = 1.0  # m above the model's hip height: the arrest's (never reached) upper end
BIPED_ANKLE = AnkleConfig(mode="afo", afo_stiffness=BIPED_AFO_STIFFNESS,
                          afo_stop_stiffness=AFO_STOP_STIFFNESS)
"""The biped's default ankle: the passive AFO of ``AnkleConfig`` with BIPED_AFO_STIFFNESS
about the orthosis angle (0.5 N·m·s/rad, stops at -10 and +15 deg) and stops of
AFO_STOP_STIFFNESS."""
WALKER, HARNESS = "walker", "harness"  # actuator names (motors on rootx and rootz, N)
WALKER_FORCE, WALKER_MOMENT = "walker_force", "walker_moment"  # sensors at the hip site


@dataclass(frozen=True)
class HatGeometry:
    """The head-arms-trunk on the pelvis (SI)."""

    mass: float
    """kg: the whole body less two legs (with their orthoses)."""
    com: tuple[float, float]
    """Centre of mass (x forward, z up) from the hip, m."""
    inertia: float
    """About its COM, kg·m² (no effect while the pelvis does not pitch)."""


def hat_geometry(subject: Subject, com: tuple[float, float] | None = None,
                 lean: float = 0.0) -> HatGeometry:
    """The HAT of the subject: its mass, and its COM at ``com`` (m from the hip) or, by
    default, WINTER_HAT_COM of Winter's trunk length above the hip, tilted forward by ``lean``
    rad (the trunk's lean, + = forward); gyration WINTER_HAT_GYRATION of that length."""
    g = leg_geometry(subject)
    mass = g.body_mass - 2 * g.leg_mass
    if not mass > 0:
        raise ValueError(f"two legs of {g.leg_mass:.2f} kg leave no trunk in a body of "
                         f"{g.body_mass:.2f} kg")
    length = WINTER_TRUNK_LENGTH * subject.height_m
    if com is None:
        d = WINTER_HAT_COM * length
        com = (d * math.sin(lean), d * math.cos(lean))
    return HatGeometry(mass, (float(com[0]), float(com[1])),
                       mass * (WINTER_HAT_GYRATION * length) ** 2)


def leg_element(side: str, name: str) -> str:
    """The biped's name of a one-leg element: ``right_knee``, ``left_heel_contact``..."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {', '.join(SIDES)}, not {side!r}")
    return f"{side}_{name}"


def build_biped_spec(subject: Subject, foot: FootGeometry | None = None, *,
                     contact: ContactConfig | None = None, ankle: AnkleConfig | None = None,
                     timestep: float = PHYSICS_DT, hat: HatGeometry | None = None,
                     arrest_height: float | None = None, stops: bool = True) -> mujoco.MjSpec:
    """The biped's MjSpec: two of the subject's legs (``model.build_spec`` with ``foot``,
    ``contact``, ``ankle`` (default BIPED_ANKLE) and ``stops``, one foot calibration for
    both) on a pelvis carrying ``hat`` (default ``hat_geometry(subject)``), with the walker,
    the harness and, where ``arrest_height`` (m, the hip's height in the world) is given, the
    fall arrest (see the module docstring)."""
    ankle = BIPED_ANKLE if ankle is None else ankle
    hat = hat or hat_geometry(subject)
    spec = build_spec(subject, root=ROOT_SLIDING, timestep=timestep, contact=contact,
                      ankle=ankle, foot=foot, stops=stops)
    spec.modelname = f"fes_biped_{subject.name}"
    legs = {side: spec.copy() for side in SIDES}
    spec.delete(spec.body("thigh"))  # with what refers to it: the leg's motors and sensors
    pelvis = spec.body("pelvis")
    for side, y in zip(SIDES, (-HIP_HALF_WIDTH, HIP_HALF_WIDTH), strict=True):
        frame = pelvis.add_frame()
        frame.pos = [0.0, y, 0.0]
        frame.attach_body(legs[side].body("thigh"), f"{side}_", "")
    pelvis.mass, pelvis.ipos, pelvis.inertia = hat.mass, [hat.com[0], 0.0, hat.com[1]], \
        [hat.inertia] * 3
    spec.joint("rootx").armature = 0.0  # a real body: the walker's force is what moves it
    spec.actuator("pelvis_x_drive").name = WALKER
    spec.actuator("pelvis_z_support").name = HARNESS
    if arrest_height is not None:
        rootz = spec.joint("rootz")
        rootz.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        rootz.range = [arrest_height - pelvis.pos[2], ARREST_TOP]
        rootz.solref_limit, rootz.solimp_limit = list(ARREST_SOLREF), list(ARREST_SOLIMP)
    site = pelvis.add_site()
    site.name, site.pos, site.size = "hip", [0.0, 0.0, 0.0], [0.01, 0.0, 0.0]
    for name, kind in ((WALKER_FORCE, mujoco.mjtSensor.mjSENS_FORCE),
                       (WALKER_MOMENT, mujoco.mjtSensor.mjSENS_TORQUE)):
        s = spec.add_sensor()
        s.name, s.type = name, kind
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_SITE, "hip"
    return spec


def build_biped_model(subject: Subject, foot: FootGeometry | None = None,
                      **kwargs) -> mujoco.MjModel:
    """Compile the biped (see build_biped_spec for the options)."""
    return build_biped_spec(subject, foot, **kwargs).compile()
