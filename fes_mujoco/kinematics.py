"""Forward kinematics of a trace for display: body poses and the shapes of the MJCF's geoms."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from .closed_loop import Trace
from .model import ROOT_SLIDING, build_model
from .subject import Subject

BODIES = ("pelvis", "thigh", "shank", "foot")


@dataclass(frozen=True)
class GeomShape:
    """A geom in its body's frame: MuJoCo type name, position, quaternion (w, x, y, z), size."""

    body: str
    kind: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@lru_cache(maxsize=8)
def _display_model(subject: Subject) -> mujoco.MjModel:
    """The subject's leg with the pelvis on its slides, compiled once per subject."""
    return build_model(subject, root=ROOT_SLIDING)


def leg_shapes(subject: Subject) -> list[GeomShape]:
    m = _display_model(subject)
    out = []
    for g in range(m.ngeom):
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])
        if body not in BODIES:
            continue
        out.append(GeomShape(body, mujoco.mjtGeom(m.geom_type[g]).name.removeprefix("mjGEOM_"),
                             tuple(m.geom_pos[g]), tuple(m.geom_quat[g]), tuple(m.geom_size[g]),
                             tuple(m.geom_rgba[g])))
    return out


def body_poses(subject: Subject, trace: Trace) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{body: (world positions (n, 3), quaternions (n, 4) as x, y, z, w)} at each trace step,
    from the joint angles and the hip path."""
    m = _display_model(subject)
    d = mujoco.MjData(m)
    pelvis0 = m.body("pelvis").pos.copy()
    adr = {j: m.jnt_qposadr[m.joint(j).id] for j in ("rootx", "rootz", "knee", "hip")}
    ids = [m.body(b).id for b in BODIES]
    n = len(trace.t)
    pos = np.empty((len(BODIES), n, 3))
    quat = np.empty((len(BODIES), n, 4))
    for i in range(n):
        d.qpos[adr["rootx"]] = trace.hip[i, 0] - pelvis0[0]
        d.qpos[adr["rootz"]] = trace.hip[i, 1] - pelvis0[2]
        d.qpos[adr["knee"]] = trace.q[i, 0]
        d.qpos[adr["hip"]] = trace.q[i, 1]
        mujoco.mj_kinematics(m, d)
        pos[:, i] = d.xpos[ids]
        quat[:, i] = d.xquat[ids][:, [1, 2, 3, 0]]
    return {b: (pos[j], quat[j]) for j, b in enumerate(BODIES)}
