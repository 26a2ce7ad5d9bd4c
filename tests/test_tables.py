"""Flat tables from the one schema (evaluation/table.py): results rows, time series, extra
columns, the documented columns; and the results' provenance (commit, platform, sha256s)."""

from __future__ import annotations

import hashlib
import json
import math
import platform
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from fes_mujoco import cli
from fes_mujoco.evaluation.table import (
    KEY_COLUMNS,
    METRIC_COLUMNS,
    RESULT_COLUMNS,
    TIMESERIES_COLUMNS,
    Column,
    results_table,
    write_results,
)
from fes_mujoco.studies.runner import RunSpec, execute

DOC = Path(__file__).resolve().parents[1] / "docs" / "tables.md"


@pytest.fixture(scope="module")
def runs():
    return {p: execute(RunSpec(plant=p, strides=1, scenario="disturbance"))
            for p in ("replayed_grf", "contact")}


def test_every_scalar_metric_has_a_column(runs):
    """A metric added to the results without a column fails here (one schema)."""
    have = {c.path[1] for c in METRIC_COLUMNS}
    for run in runs.values():
        for key, value in run.result["metrics"].items():
            if isinstance(value, list) and key.startswith("per_stride_"):
                continue  # per-stride lists stay in the JSON
            assert key in have, key
            if isinstance(value, list):
                indexed = sorted(c.path[2] for c in METRIC_COLUMNS if c.path[1] == key)
                assert indexed == list(range(len(value))), key


def test_results_table_round_trips_through_parquet_and_csv(runs, tmp_path):
    results = [r.result for r in runs.values()]
    written = write_results(results, tmp_path / "results")
    assert [p.name for p in written] == ["results.parquet", "results.csv"]
    df = pd.read_parquet(tmp_path / "results.parquet")
    assert list(df.columns) == [c.name for c in RESULT_COLUMNS]
    csv = pd.read_csv(tmp_path / "results.csv")
    assert list(csv.columns) == list(df.columns) and len(csv) == 2
    for i, r in enumerate(results):
        row = df.iloc[i]
        assert row.controller == "afsmc" and row.plant == r["plant"] and row.seed == 0
        assert row.mae_knee_deg == r["metrics"]["mae_knee_deg"]
        assert row.coactivation_hip_pct == r["metrics"]["coactivation_pct"][1]
        assert row.mean_activation_hip_extensor_pct == r["metrics"]["mean_activation_pct"][3]
        assert csv.iloc[i].atma_pct == pytest.approx(r["metrics"]["atma_pct"], rel=1e-15)
        assert bool(row.completed) == r["completed"]
    grf = df.set_index("plant").grf_corr_z
    assert math.isnan(grf["replayed_grf"]) and not math.isnan(grf["contact"])
    field = pq.read_schema(tmp_path / "results.parquet").field("mae_knee_deg")
    assert field.metadata[b"unit"] == b"deg"


def test_extra_columns_follow_the_keys():
    label = Column("label", "string", "", "variant", ("label",))
    mass = Column("patient_mass_kg", "float64", "kg", "body mass", ("patient", "mass_kg"))
    table = results_table([{"controller": "pid", "label": "x", "patient": {"mass_kg": 60}}],
                          extra=(label, mass))
    k = len(KEY_COLUMNS)
    assert table.column_names[k:k + 2] == ["label", "patient_mass_kg"]
    assert table.column("patient_mass_kg").to_pylist() == [60.0]
    assert table.column("mae_knee_deg").to_pylist() == [None]
    with pytest.raises(ValueError, match="duplicate column names: plant"):
        results_table([], extra=(Column("plant", "string", "", "", ("x",)),))


def test_timeseries_parquet_is_one_line_for_pandas(runs, tmp_path):
    run = runs["contact"]
    path = tmp_path / "ts.parquet"
    from fes_mujoco.evaluation.table import write_timeseries

    write_timeseries(run.trace, path, {"controller": "afsmc", "plant": "contact",
                                       "scenario": "disturbance", "seed": 0})
    df = pd.read_parquet(path)
    fixed = [c[0] for c in TIMESERIES_COLUMNS]
    assert list(df.columns[:4]) == ["controller", "plant", "scenario", "seed"]
    assert list(df.columns[4:4 + len(fixed)]) == fixed
    assert len(df) == len(run.trace.t) and (df.plant == "contact").all()
    np.testing.assert_array_equal(df.knee_rad, run.trace.q[:, 0])
    np.testing.assert_array_equal(df.hip_ref_rad, run.trace.q_ref[:, 1])
    np.testing.assert_array_equal(df.torque_hip_extensor_nm, run.trace.torque[:, 3])
    np.testing.assert_array_equal(df.external_hip_nm, run.trace.external[:, 1])
    np.testing.assert_array_equal(df.internal_u_eq_hip, run.trace.internals["u_eq"][:, 1])
    names = run.trace.contact_names  # the calibrated foot's points, heel to toe
    assert "heel" in names and "toe" in names
    for point in names:  # each point's columns hold that point's contact
        z = run.trace.contacts[:, names.index(point), 2]
        np.testing.assert_array_equal(df[f"{point}_z_m"].isna(), np.isnan(z))
    # a plant without a foot has null contact columns
    write_timeseries(runs["replayed_grf"].trace, path)
    assert pd.read_parquet(path).toe_depth_m.isna().all()


def test_docs_list_every_column():
    text = DOC.read_text()
    documented = set(re.findall(r"^\| `([a-z0-9_]+)` \|", text, re.M))
    from fes_mujoco.studies.cohort import PATIENT_COLUMNS

    assert documented == ({c.name for c in RESULT_COLUMNS} | {c[0] for c in TIMESERIES_COLUMNS}
                          | {c.name for c in PATIENT_COLUMNS})


def test_run_writes_tables_and_provenance(tmp_path, capsys):
    js, table, ts = tmp_path / "r.json", tmp_path / "r.csv", tmp_path / "ts.parquet"
    assert cli.main(["run", "--strides", "1", "--json", str(js), "--table", str(table),
                     "--timeseries", str(ts)]) == 0
    r = json.loads(js.read_text())
    prov = r["provenance"]
    assert prov["platform"] == platform.platform() and prov["python"]
    for group in ("subject", "gait", "model"):
        for f in prov["inputs"][group]:
            assert f["sha256"] == hashlib.sha256(Path(f["path"]).read_bytes()).hexdigest()
    assert [Path(f["path"]).name for f in prov["inputs"]["model"]] == ["scene.xml", "leg.xml"]
    if (Path(__file__).resolve().parents[1] / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}", prov["git_commit"])
    row = pd.read_csv(table)
    commit = row.git_commit[0]
    assert (None if pd.isna(commit) else commit) == prov["git_commit"] and row.seed[0] == 0
    assert len(pd.read_parquet(ts)) == round(r["timing"]["sim_s"] / 0.001)


def test_given_files_are_the_ones_hashed(tmp_path, recording_dir):
    gait = recording_dir / "gait.csv"
    js = tmp_path / "r.json"
    assert cli.main(["run", "--strides", "1", "--gait", str(gait), "--json", str(js)]) in (0, 1)
    (entry,) = json.loads(js.read_text())["provenance"]["inputs"]["gait"]
    assert entry == {"path": str(gait.resolve()),
                     "sha256": hashlib.sha256(gait.read_bytes()).hexdigest()}


def test_validate_writes_the_flat_tables_beside_the_json(tmp_path):
    from fes_mujoco.studies.validate import validate

    validate(["replayed_grf"], tmp_path, quick=True, seeds=1, ablations=False, envelope=False,
             controllers=("pid",), figures=False, timeseries=True)
    listed = json.loads((tmp_path / "results.json").read_text())
    df = pd.read_parquet(tmp_path / "results.parquet")
    assert df.scenario.tolist() == [r["scenario"] for r in listed]
    assert df.mae_mean_deg.tolist() == [r["metrics"]["mae_mean_deg"] for r in listed]
    assert len(pd.read_csv(tmp_path / "results.csv")) == len(listed)
    series = sorted(p.name for p in (tmp_path / "timeseries").iterdir())
    assert series == sorted(f"{r['scenario']}-replayed_grf-pid-seed0.parquet" for r in listed)
    ts = pd.read_parquet(tmp_path / "timeseries" / "fatigue-replayed_grf-pid-seed0.parquet")
    assert ts.fatigue_knee_flexor.iloc[-1] < 1.0 and "internal_integral_hip" in ts
