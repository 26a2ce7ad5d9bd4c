"""The MJCF model as shipped (models/leg/scene.xml): it loads, steps without warnings, and holds
the builder's numbers for the default subject with the driven ankle and the subject's own foot
(the builder rewrites them for any other subject, recording and ankle)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fes_mujoco.patient.model import ROOT_SLIDING, AnkleConfig, build_model, models_dir
from fes_mujoco.patient.subject import default_subject

FIELDS = {
    mujoco.mjtObj.mjOBJ_BODY: ("body_pos", "body_quat", "body_mass", "body_ipos", "body_inertia"),
    mujoco.mjtObj.mjOBJ_GEOM: ("geom_type", "geom_pos", "geom_quat", "geom_size", "geom_friction",
                               "geom_solref", "geom_solimp", "geom_contype", "geom_conaffinity"),
    mujoco.mjtObj.mjOBJ_JOINT: ("jnt_type", "jnt_axis", "jnt_limited", "jnt_stiffness"),
    mujoco.mjtObj.mjOBJ_ACTUATOR: ("actuator_gear",),
}
COUNTS = {mujoco.mjtObj.mjOBJ_BODY: "nbody", mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
          mujoco.mjtObj.mjOBJ_JOINT: "njnt", mujoco.mjtObj.mjOBJ_ACTUATOR: "nu"}


@pytest.fixture(scope="module")
def shipped():
    return mujoco.MjModel.from_xml_path(str(models_dir() / "scene.xml"))


def test_shipped_scene_holds_the_builders_numbers(shipped):
    built = build_model(default_subject(), root=ROOT_SLIDING, ankle=AnkleConfig(mode="driven"))
    for obj, names in FIELDS.items():
        for i in range(getattr(built, COUNTS[obj])):
            name = mujoco.mj_id2name(built, obj, i)
            j = mujoco.mj_name2id(shipped, obj, name)
            assert j >= 0, f"{name} is built but not in scene.xml"
            for field in names:
                np.testing.assert_allclose(getattr(shipped, field)[j], getattr(built, field)[i],
                                           atol=1e-5, err_msg=f"{name}.{field}")
    for i in range(built.nu):  # each actuator drives the joint of the same name in both
        name = mujoco.mj_id2name(built, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator(name).trnid[0])
                  for m in (shipped, built)]
        assert joints[0] == joints[1], name
    for option in ("timestep", "gravity", "integrator", "cone"):
        np.testing.assert_array_equal(getattr(shipped.opt, option), getattr(built.opt, option),
                                      err_msg=option)


def test_shipped_scene_steps_without_warnings(shipped):
    """Menagerie's check: a second of deterministic pseudo-random controls, no MuJoCo warning."""
    data = mujoco.MjData(shipped)
    rng = np.random.default_rng(0)
    for step in range(int(round(1.0 / shipped.opt.timestep))):
        if step % 20 == 0:
            data.ctrl[:6] = rng.uniform(-50.0, 50.0, 6)  # muscle and passive torques, N·m
        mujoco.mj_step(shipped, data)
    assert not data.warning.number.any(), {mujoco.mjtWarning(i).name: int(n)
                                           for i, n in enumerate(data.warning.number) if n}
    assert np.all(np.isfinite(data.qpos))


def test_shipped_model_carries_its_licence():
    text = (models_dir() / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0" in text


def _mjb(m: mujoco.MjModel) -> bytes:
    buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    return buf.tobytes()


def test_the_pruned_scene_kept_per_process_builds_the_same_model(monkeypatch):
    """``build_spec`` starts from a copy of the scene parsed and pruned once per layout
    (``model._scene_spec``): a model built with it warm is the one built with it cold, byte
    for byte (MJB), and a caller's change to its spec stays its own."""
    from fes_mujoco.patient import model as model_module
    from fes_mujoco.patient.model import ROOT_FIXED, build_spec

    layouts = [dict(root=ROOT_FIXED)] + [dict(root=ROOT_SLIDING, ankle=AnkleConfig(mode=m))
                                         for m in ("driven", "servo", "afo", "locked")]
    subject = default_subject()
    cold = []
    for kw in layouts:
        monkeypatch.setattr(model_module, "_SCENES", {})
        cold.append(_mjb(build_model(subject, **kw)))
    for kw, first in zip(layouts, cold, strict=True):
        spec = build_spec(subject, **kw)
        spec.delete(spec.joint("knee"))  # a caller's own change to its copy
        assert _mjb(build_model(subject, **kw)) == first
    assert len(model_module._SCENES) == 4  # driven and servo remove the same elements
