"""Build the MJCF leg (models/leg/scene.xml) for a subject with MjSpec.

The XML holds the structure, defaults and actuators; this module writes every size and mass from
the subject's numbers (``LegGeometry``), so the model for any subject comes from code. MjSpec is
used rather than PyMJCF: it edits the same XML natively, compiles faster and needs no second
object model.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco

from fes_mujoco.constants import GRAVITY, PHYSICS_DT
from fes_mujoco.patient.foot import FootGeometry, subject_geometry
from fes_mujoco.patient.subject import (
    HEEL_FRACTION,
    TOE_FRACTION,
    WINTER_FOOT_COM,
    WINTER_FOOT_GYRATION,
    WINTER_SHANK_FOOT_COM,
    WINTER_SHANK_FOOT_GYRATION,
    WINTER_THIGH_COM,
    WINTER_THIGH_GYRATION,
    Subject,
)

SCENE_FILE = "scene.xml"  # the leg over a floor; includes leg.xml
MODEL_FILES = (SCENE_FILE, "leg.xml")  # the files a model is read from
ROOT_ARMATURE = 1.0e4  # kg, added inertia on an imposed pelvis slide (see README)
STOP_SOLREF = (0.002, 1.0)  # joint stops: (time constant s, damping ratio), see README
STOP_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)  # joint stops: MuJoCo impedance (dmin .. power)
ANKLE_MODES = ("driven", "servo", "afo", "locked")


_PACKAGE = Path(__file__).resolve().parents[1]  # the fes_mujoco folder


def models_dir() -> Path:
    """The ``models/leg`` folder: $FES_MUJOCO_MODELS, else the copy an installed wheel carries
    (``fes_mujoco/models/leg``, put there by setup.py), else the repository's ``models/leg``
    (a clone or an editable install)."""
    env = os.environ.get("FES_MUJOCO_MODELS")
    candidates = [Path(env)] if env else [_PACKAGE / "models" / "leg",
                                          _PACKAGE.parent / "models" / "leg"]
    for path in candidates:
        if (path / SCENE_FILE).is_file():
            return path
    raise FileNotFoundError(
        f"MJCF model not found at {' or '.join(str(p / SCENE_FILE) for p in candidates)}; "
        "reinstall fes-mujoco (its wheel ships the model) or set FES_MUJOCO_MODELS to the "
        "models/leg folder")


@dataclass(frozen=True)
class LegGeometry:
    """Segment parameters of the leg (SI). Shank values include the foot and the orthosis."""

    body_mass: float
    thigh_mass: float
    thigh_length: float
    thigh_com: float
    """Hip to thigh COM, m."""
    thigh_inertia: float
    """About the COM, sagittal axis, kg·m²."""
    shank_mass: float
    shank_length: float
    """Knee to ankle, m."""
    shank_com: float
    """Knee to COM of shank + foot + orthosis, m."""
    shank_inertia: float
    ankle_height: float
    """Ankle centre above the sole, m."""
    heel: float
    """Heel contact behind the ankle, m."""
    toe: float
    """Toe contact ahead of the ankle, m."""
    orthosis_angle: float
    """rad, + = dorsiflexion."""
    foot_mass: float = 0.0
    """The foot's share of shank_mass, kg (its own body where the ankle hinges)."""
    foot_com: tuple[float, float] = (0.0, 0.0)
    """Foot COM (x forward, z up) from the ankle centre in the foot frame, m."""
    foot_inertia: float = 0.0
    """About the foot's COM, sagittal axis, kg·m²."""

    @property
    def leg_mass(self) -> float:
        return self.thigh_mass + self.shank_mass

    @property
    def pelvis_mass(self) -> float:
        """What the pelvis carries so the model weighs the whole body, kg."""
        return self.body_mass - self.leg_mass


def leg_geometry(subject: Subject) -> LegGeometry:
    """Segment parameters from the subject; COM and gyration fractions from Winter."""
    lt, ls = subject.thigh_length, subject.shank_length
    mt, ms = subject.thigh_mass, subject.shank_foot_mass
    mo, do = subject.orthosis_mass_kg, subject.orthosis_offset_m
    cs = WINTER_SHANK_FOOT_COM * ls
    m_shank = ms + mo
    c = (ms * cs + mo * do) / m_shank
    i_shank = ms * (WINTER_SHANK_FOOT_GYRATION * ls) ** 2 + ms * (cs - c) ** 2 + mo * (do - c) ** 2
    reach = TOE_FRACTION * subject.foot_length  # ankle to toe, the foot segment's length
    return LegGeometry(
        body_mass=subject.mass_kg,
        thigh_mass=mt,
        thigh_length=lt,
        thigh_com=WINTER_THIGH_COM * lt,
        thigh_inertia=mt * (WINTER_THIGH_GYRATION * lt) ** 2,
        shank_mass=m_shank,
        shank_length=ls,
        shank_com=c,
        shank_inertia=i_shank,
        ankle_height=subject.ankle_height,
        heel=HEEL_FRACTION * subject.foot_length,
        toe=TOE_FRACTION * subject.foot_length,
        orthosis_angle=subject.orthosis_angle_rad,
        foot_mass=subject.foot_mass,
        foot_com=(WINTER_FOOT_COM * reach, -0.5 * subject.ankle_height),
        foot_inertia=subject.foot_mass * (WINTER_FOOT_GYRATION * reach) ** 2,
    )


def split_shank(g: LegGeometry) -> tuple[float, tuple[float, float], float]:
    """The shank without its foot (mass kg, COM (x, z) from the knee m, inertia about the COM
    kg·m²), such that shank and foot at a neutral ankle are the lumped shank + foot of
    ``LegGeometry`` (mass, COM and inertia), so a hinged foot changes only what the ankle
    moves. The foot's COM sits ahead of and below the ankle (Winter's fractions)."""
    m_l, m_f = g.shank_mass, g.foot_mass
    m_s = m_l - m_f
    c_l = (0.0, -g.shank_com)
    c_f = (g.foot_com[0], -g.shank_length + g.foot_com[1])
    c_s = tuple((m_l * a - m_f * b) / m_s for a, b in zip(c_l, c_f, strict=True))

    def d2(a, b):
        return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2

    i_s = g.shank_inertia + m_l * d2(c_l, c_s) - (g.foot_inertia + m_f * d2(c_f, c_s))
    if not (m_s > 0 and i_s > 0):
        raise ValueError(f"the foot ({m_f} kg) leaves no shank: {m_s} kg, {i_s} kg·m²")
    return m_s, c_s, i_s


@dataclass(frozen=True)
class AnkleConfig:
    """The ankle of the contact plants (SPEC 4.3). ``driven`` (the default) is the recorded
    ankle: a torque source that gives the foot the moment the recorded ankle gave it (inverse
    dynamics of the foot with the recorded GRF at the recorded COP) and, about the recorded
    angle, the recorded ankle's own quasi-stiffness (an impedance, docs/decisions.md "Contact
    leg, second pass"); ``servo`` holds the recorded angle rigidly (a servo on a high-inertia
    hinge, as the pelvis slides are held on their path: issue 13's driven ankle); ``afo`` is a
    passive ankle-foot orthosis (a rotational spring-damper about the orthosis angle with
    stops); ``locked`` welds the foot at the orthosis angle."""

    mode: str = "driven"
    stiffness: float | None = None
    """The driven ankle's stiffness about the recorded angle, N·m/rad; None: the recording's
    own quasi-stiffness in controlled dorsiflexion (``gait.calibration.quasi_stiffness``)."""
    stiffness_scale: float = 1.0
    """Multiplies the driven ankle's stiffness (sensitivity)."""
    damping_ratio: float = 1.0
    """The driven ankle's damping, as a ratio of critical for the foot's own inertia about the
    ankle (the foot in swing)."""
    drive_frequency_hz: float = 20.0
    """Bandwidth of the servo ankle (critically damped), Hz."""
    armature: float = 100.0
    """Added inertia of the servo's hinge, kg·m²: a foot torque of 200 N·m moves it off the
    recorded angle by 200 / (armature (2 pi f)²) = 1.3e-4 rad."""
    afo_stiffness: float = 2.0 * 180.0 / math.pi
    """AFO rotational stiffness, N·m/rad (2 N·m/deg: commercial carbon AFOs measure
    0.58-3.66 N·m/deg, Shuman & Russell Esposito 2021, J Biomech Eng 144:011004)."""
    afo_damping: float = 0.5
    """N·m·s/rad (assumed)."""
    afo_range: tuple[float, float] = (math.radians(-10.0), math.radians(15.0))
    """Stops (plantarflexion, dorsiflexion) about the orthosis angle, rad (assumed)."""
    afo_stop_stiffness: float | None = None
    """The AFO stops' own stiffness, N·m/rad: past a stop, a linear spring of this stiffness
    (a dead-band tendon spring on the hinge, ``ankle_stop``, so the moment per radian past
    the stop is this number whatever the foot carries). None: MuJoCo's soft joint limit at
    the stops (the one-leg plant's AFO: its stiffness depends on solref and the joint's
    inertia)."""

    def __post_init__(self) -> None:
        if self.mode not in ANKLE_MODES:
            raise ValueError(f"ankle mode must be one of {', '.join(ANKLE_MODES)}, "
                             f"not {self.mode!r}")
        if not (self.drive_frequency_hz > 0 and self.armature > 0 and self.afo_stiffness >= 0
                and self.afo_damping >= 0 and self.afo_range[0] < 0 < self.afo_range[1]
                and (self.afo_stop_stiffness is None or self.afo_stop_stiffness > 0)):
            raise ValueError("ankle drive frequency and armature must be positive, AFO "
                             "stiffness and damping >= 0, its stops either side of 0 and "
                             "their stiffness positive (or None)")
        if not ((self.stiffness is None or self.stiffness > 0) and self.stiffness_scale > 0
                and self.damping_ratio >= 0):
            raise ValueError("the driven ankle's stiffness must be positive (or None: the "
                             "recording's) and its damping ratio >= 0")

    @property
    def hinged(self) -> bool:
        return self.mode != "locked"


@dataclass(frozen=True)
class JointStops:
    """The joint stops (SPEC 3, range of motion) as MuJoCo soft limits: ranges in rad and the
    limits' solref/solimp (models/leg/README.md). The analytic oracle applies the same law."""

    knee: tuple[float, float]
    """(extension, flexion) stop of the knee, rad."""
    hip: tuple[float, float]
    """(extension, flexion) stop of the hip (thigh), rad."""
    solref: tuple[float, float] = STOP_SOLREF
    solimp: tuple[float, float, float, float, float] = STOP_SOLIMP


def joint_stops(subject: Subject) -> JointStops:
    """The subject's stops."""
    return JointStops((subject.knee_min_rad, subject.knee_max_rad),
                      (subject.hip_min_rad, subject.hip_max_rad))


@dataclass(frozen=True)
class ContactConfig:
    """MuJoCo foot-floor contact parameters (justified in models/leg/README.md)."""

    solref: tuple[float, float] = (0.04, 1.0)
    """(time constant s, damping ratio): the shod sole (models/leg/README.md)."""
    solimp: tuple[float, float, float, float, float] = (0.9, 0.99, 0.003, 0.5, 2.0)
    """Impedance from 0.9 at first touch to 0.99 at 3 mm of overlap: the sole's give."""
    friction: float = 1.0
    """Sliding friction coefficient."""
    cone: str = "elliptic"
    """'pyramidal' or 'elliptic'."""
    foot: str = "calibrated"
    """'calibrated': the foot and floor fitted to the recording (``calibration.calibrate``);
    'subject': heel and toe spheres from the subject's foot length and ankle height on the
    recording's zero (the uncalibrated foot)."""
    radius_scale: float = 1.0
    """Multiplies the contact radii, keeping each contact's lowest point (sensitivity)."""
    pad: float = 0.0
    """Thickness of the compliant sole under the foot's loaded shape, m: each contact sphere is
    this much larger than the calibrated circle (same centre), and stance load compresses it."""
    heel_pad: float = 0.0
    """Extra sole thickness under the heel only, m (the heel pad)."""
    solreffriction: tuple[float, float] | None = None
    """solref of the tangential (friction) directions, (time constant s, damping ratio); None:
    the normal's. Set, the foot meets the floor through explicit contact pairs."""

    def __post_init__(self) -> None:
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone must be 'pyramidal' or 'elliptic', not {self.cone!r}")
        if not (self.solref[0] > 0 and self.solref[1] > 0):
            raise ValueError(f"solref (time constant, damping ratio) must be positive: "
                             f"{self.solref}")
        if self.foot not in ("calibrated", "subject"):
            raise ValueError(f"foot must be 'calibrated' or 'subject', not {self.foot!r}")
        if not self.friction > 0 or not self.radius_scale > 0:
            raise ValueError("friction and the contact radius scale must be positive")


# Root (pelvis) layouts: which pelvis joints a plant keeps.
ROOT_FIXED = "fixed"  # pelvis welded to the world; hip motion enters as inertial force
ROOT_SLIDING = "sliding"  # rootx and rootz slides


def build_spec(subject: Subject, *, root: str = ROOT_SLIDING, timestep: float = PHYSICS_DT,
               contact: ContactConfig | None = None, imposed_z: bool = False,
               ankle: AnkleConfig | None = None, foot: FootGeometry | None = None,
               stops: bool = True) -> mujoco.MjSpec:
    """The scene's MjSpec with the subject's sizes, for a root layout. The fixed root (the
    replayed plant) always locks the ankle; the sliding root takes ``ankle`` (default: locked)
    and the foot's contact geometry and floor ``foot`` (default: the subject's). ``stops``
    False removes the knee and hip stops (the unlimited leg, for comparison)."""
    if not (timestep > 0 and math.isfinite(timestep)):
        raise ValueError(f"physics timestep must be positive, got {timestep}")
    g = leg_geometry(subject)
    contact = contact or ContactConfig()
    ankle = ankle if ankle is not None and root == ROOT_SLIDING else AnkleConfig(mode="locked")
    foot = foot or subject_geometry(subject)
    spec = _scene_spec(root, ankle)
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    spec.modelname = f"fes_leg_{subject.name}"

    hip_height = g.thigh_length + g.shank_length + g.ankle_height
    pelvis = spec.body("pelvis")
    pelvis.pos = [0.0, 0.0, hip_height]
    pelvis.mass = g.pelvis_mass
    thigh, shank = spec.body("thigh"), spec.body("shank")
    thigh.mass, thigh.ipos = g.thigh_mass, [0.0, 0.0, -g.thigh_com]
    thigh.inertia = [g.thigh_inertia] * 3
    spec.geom("thigh_geom").fromto = [0, 0, 0, 0, 0, -g.thigh_length]
    shank.pos = [0.0, 0.0, -g.thigh_length]
    shank.mass, shank.ipos = g.shank_mass, [0.0, 0.0, -g.shank_com]
    shank.inertia = [g.shank_inertia] * 3
    spec.geom("shank_geom").fromto = [0, 0, 0, 0, 0, -g.shank_length]
    spec.geom("orthosis_geom").pos = [0, 0, -subject.orthosis_offset_m]
    body_foot = spec.body("foot")
    body_foot.pos = [0.0, 0.0, -g.shank_length]
    for name, (x, z, radius) in foot.points():
        geom = spec.geom(name) or _add_sole_geom(spec, name)
        r = contact.radius_scale * radius
        geom.pos = [x, 0.0, z if r == radius else z - radius + r]  # the same lowest point
        r += contact.pad + (contact.heel_pad if name == "heel" else 0.0)  # the sole under it
        geom.size = [r, 0, 0]
        geom.solref = list(contact.solref)
        geom.solimp = list(contact.solimp)
        geom.friction = [contact.friction, 0.005, 0.0001]
    spec.geom("floor").pos = [0.0, 0.0, foot.floor]
    names = foot_points(foot)
    if contact.solreffriction is not None:
        for name in names:  # explicit pairs carry a separate tangential softness
            spec.geom(name).contype = 0
            pair = spec.add_pair()
            pair.name, pair.geomname1, pair.geomname2 = f"{name}_floor", name, "floor"
            pair.condim = 3
            pair.solref, pair.solimp = list(contact.solref), list(contact.solimp)
            pair.solreffriction = list(contact.solreffriction)
            pair.friction = [contact.friction, contact.friction, 0.005, 0.0001, 0.0001]
    box = spec.geom("foot_geom")
    half_len = 0.5 * (g.heel + g.toe)
    box.pos = [0.5 * (g.toe - g.heel), 0.0, -0.75 * foot.sole_depth]
    box.size = [half_len, 0.045, 0.25 * foot.sole_depth]
    _set_ankle(spec, g, ankle)
    spec.option.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if contact.cone == "elliptic"
                        else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    limits = joint_stops(subject)
    for name in ("knee", "hip"):
        joint = spec.joint(name)
        if stops:
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = list(getattr(limits, name))
            joint.solref_limit = list(limits.solref)
            joint.solimp_limit = list(limits.solimp)
        else:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE

    # the pelvis pitch hinge and its drive, and on the fixed root the root slides and their
    # drives, are gone already (``_removed``)
    if root == ROOT_FIXED:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    else:
        spec.joint("rootx").armature = ROOT_ARMATURE
        if imposed_z:
            spec.joint("rootz").armature = ROOT_ARMATURE
        add_foot_sensors(spec, foot_points(foot))
    return spec


def _removed(root: str, ankle: AnkleConfig) -> tuple[tuple[str, str], ...]:
    """((kind, name), ...) of the scene's elements a model of this root layout and ankle
    does without, in the order they are removed: the ankle's (locked: its hinge and drive;
    the AFO: the drive), the pelvis pitch hinge and its drive (the pelvis does not rotate,
    SPEC 4.2's default), and on the fixed root the root slides and their drives."""
    if root not in (ROOT_FIXED, ROOT_SLIDING):
        raise ValueError(f"unknown root layout {root!r}; expected 'fixed' or 'sliding'")
    out = []
    if not ankle.hinged:
        out += [("actuator", "ankle_drive"), ("joint", "ankle")]
    elif ankle.mode == "afo":  # the driven ankle's bare hinge (leg.xml's), no drive
        out += [("actuator", "ankle_drive")]
    out += [("actuator", "pelvis_pitch_drive"), ("joint", "pelvis_pitch")]
    if root == ROOT_FIXED:
        out += [("actuator", "pelvis_x_drive"), ("actuator", "pelvis_z_support"),
                ("joint", "rootx"), ("joint", "rootz")]
    return tuple(out)


_SCENES: dict = {}  # (folder, its files' stats, removed elements) -> the pruned scene's MjSpec


def _scene_spec(root: str, ankle: AnkleConfig) -> mujoco.MjSpec:
    """A copy of the scene's MjSpec with the elements ``_removed`` names removed: parsed and
    pruned once per process and model files (a parse costs about 0.5 ms, a removal 0.1 ms;
    a copy 0.03 ms), the sizes and masses then written on the copy by ``build_spec``. The
    same model, byte for byte, as parsing and removing afresh (tests/test_model.py)."""
    folder = models_dir()
    stats = [os.stat(folder / name) for name in MODEL_FILES]
    files = tuple((s.st_ino, s.st_size, s.st_mtime_ns) for s in stats)
    key = (str(folder), files, _removed(root, ankle))
    base = _SCENES.get(key)
    if base is None:
        base = mujoco.MjSpec.from_file(str(folder / SCENE_FILE))
        for kind, name in key[2]:
            base.delete(getattr(base, kind)(name))
        for stale in [k for k in _SCENES if k[:2] != key[:2]]:  # of files since changed
            del _SCENES[stale]
        _SCENES[key] = base
    return base.copy()


def _set_ankle(spec: mujoco.MjSpec, g: LegGeometry, ankle: AnkleConfig) -> None:
    """Locked: no hinge, the foot welded at the orthosis angle, its mass in the shank (the
    model of the paper). Hinged: the foot on its own body, the shank without it
    (``split_shank``), the hinge driven (a torque source on the bare hinge: the plant applies
    the recorded moment and the impedance), a servo (armature) or an AFO (spring about the
    orthosis angle, damper, stops), and a torque sensor at the ankle."""
    foot, joint = spec.body("foot"), spec.joint("ankle")
    if not ankle.hinged:  # the hinge and its drive are gone (``_removed``)
        half = 0.5 * g.orthosis_angle  # dorsiflexion lifts the toes: a rotation about -y
        foot.quat = [math.cos(half), 0.0, -math.sin(half), 0.0]
        # welded: its mass is the shank's (LegGeometry), so the foot body carries none of its
        # own (leg.xml gives it the hinged foot's inertial)
        foot.mass, foot.ipos, foot.inertia = 0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        return
    shank = spec.body("shank")
    m_s, (cx, cz), i_s = split_shank(g)
    shank.mass, shank.ipos, shank.inertia = m_s, [cx, 0.0, cz], [i_s] * 3
    foot.explicitinertial = True
    foot.mass = g.foot_mass
    foot.ipos = [g.foot_com[0], 0.0, g.foot_com[1]]
    foot.inertia = [g.foot_inertia] * 3
    foot.quat = [1.0, 0.0, 0.0, 0.0]
    if ankle.mode == "servo":
        joint.armature = ankle.armature
    elif ankle.mode == "afo":  # the driven ankle's bare hinge (leg.xml's) is left as it is
        joint.stiffness = [ankle.afo_stiffness, 0.0, 0.0]  # linear (no higher-order terms)
        joint.springref = g.orthosis_angle
        joint.damping = [ankle.afo_damping, 0.0, 0.0]
        stops = [g.orthosis_angle + ankle.afo_range[0], g.orthosis_angle + ankle.afo_range[1]]
        if ankle.afo_stop_stiffness is None:  # MuJoCo's soft limit
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = stops
        else:  # a spring with a dead band between the stops: its length is the ankle angle
            stop = spec.add_tendon()
            stop.name = "ankle_stop"
            stop.stiffness = [ankle.afo_stop_stiffness, 0.0, 0.0]
            stop.springlength = stops
            stop.wrap_joint("ankle", 1.0)
    s = spec.add_sensor()
    s.name, s.type = "ankle_torque", mujoco.mjtSensor.mjSENS_TORQUE
    s.objtype, s.objname = mujoco.mjtObj.mjOBJ_SITE, "ankle"


CONTACT_SENSOR_DATA = (0, 1, 3, 4, 5, 6)
"""mjtConDataField bits a foot sensor reports: found, force, dist, pos, normal, tangent."""
CONTACT_SENSOR_DIM = 14
"""Floats per foot sensor, in MuJoCo's order: found (0), force in the contact frame (1-3),
distance (4, negative = penetration), position (5-7), normal (8-10), first tangent (11-13)."""


def foot_points(foot: FootGeometry) -> tuple[str, ...]:
    """Names of the foot's contact geoms, heel to toe."""
    return tuple(name for name, _ in foot.points())


def _add_sole_geom(spec: mujoco.MjSpec, name: str):
    """A contact sphere on the foot like leg.xml's heel (class ``sole``)."""
    heel = spec.geom("heel")
    geom = spec.body("foot").add_geom()
    geom.name, geom.type = name, mujoco.mjtGeom.mjGEOM_SPHERE
    for attr in ("contype", "conaffinity", "condim", "group", "priority", "rgba"):
        setattr(geom, attr, getattr(heel, attr))
    return geom


def add_foot_sensors(spec: mujoco.MjSpec, names) -> None:
    """A MuJoCo contact sensor per foot point (heel, toe, and any edges) against the floor, so
    a plant reads its contacts from ``sensordata`` (and compiled code can too) instead of
    walking ``data.contact``. The normal points from the foot into the floor."""
    for name in names:
        s = spec.add_sensor()
        s.name = f"{name}_contact"
        s.type = mujoco.mjtSensor.mjSENS_CONTACT
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_GEOM, name
        s.reftype, s.refname = mujoco.mjtObj.mjOBJ_GEOM, "floor"
        s.intprm[0] = sum(1 << bit for bit in CONTACT_SENSOR_DATA)
        s.intprm[1] = 0  # no reduction: a sphere on a plane has at most one contact
        s.intprm[2] = 1  # one contact per sensor


def build_model(subject: Subject, **kwargs) -> mujoco.MjModel:
    """Compile the subject's model (see build_spec for the options)."""
    return build_spec(subject, **kwargs).compile()


def geometry_dict(subject: Subject) -> dict:
    """LegGeometry as a plain dict (for results and recordings)."""
    return asdict(leg_geometry(subject))
