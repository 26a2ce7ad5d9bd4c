"""Rerun recordings read back with rerun.chunk.RrdReader: entity tree and logged values."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from fes_mujoco import cli
from fes_mujoco.runner import RunSpec, execute

EXPECTED = ["/joints/knee/reference", "/joints/knee/actual", "/joints/hip/error",
            "/muscles/knee_flexor/stimulation", "/muscles/hip_extensor/activation",
            "/muscles/hip_flexor/torque", "/muscles/knee_extensor/fatigue",
            "/torques/knee/passive", "/torques/hip/net", "/torques/disturbance/hip",
            "/grf/z/emergent", "/grf/z/recorded", "/world/grf/emergent", "/world/contacts",
            "/world/leg/thigh", "/world/leg/shank", "/world/leg/foot", "/world/floor",
            "/controller/knee/s", "/controller/hip/u_eq", "/controller/knee/u_c",
            "/controller/theta_g_norm", "/metrics/mae_knee_deg", "/run/config"]


def _series(store, path: str) -> np.ndarray:
    rows = []
    for ch in store.stream().to_chunks():
        if ch.entity_path == path:
            rb = ch.to_record_batch()
            steps = rb.column("step").to_pylist()
            values = [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
            rows += list(zip(steps, values, strict=True))
    rows.sort()
    return np.array([v for _, v in rows])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    run = execute(RunSpec(plant="contact", strides=1, scenario="disturbance"), rrd=path)
    return run, RrdReader(path)


def test_entity_tree_and_ids(recorded):
    run, reader = recorded
    (entry,) = reader.recordings()
    assert entry.application_id == "fes_mujoco"
    assert entry.recording_id == "disturbance-contact-afsmc-seed0"
    assert len(reader.blueprints()) == 1
    paths = {ch.entity_path for ch in reader.store().stream().to_chunks()}
    missing = [p for p in EXPECTED if p not in paths]
    assert not missing, missing


def test_logged_values_equal_the_run(recorded):
    run, reader = recorded
    store = reader.store()
    knee = _series(store, "/joints/knee/actual")
    np.testing.assert_allclose(knee, np.degrees(run.trace.q[:, 0]), rtol=0, atol=1e-12)
    stim = _series(store, "/muscles/knee_extensor/stimulation")
    np.testing.assert_allclose(stim, np.clip(-run.trace.u[:, 0], 0, 1), rtol=0, atol=1e-12)
    hip_dist = _series(store, "/torques/disturbance/hip")
    np.testing.assert_array_equal(hip_dist, run.trace.external[:, 1])


def test_run_without_rrd_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "--strides", "1"]) in (0, 1)
    assert list(tmp_path.rglob("*.rrd")) == []
