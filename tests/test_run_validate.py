"""`fes-mujoco run` and `validate`: the SPEC 12 contract, determinism, failure handling."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fes_mujoco import cli
from fes_mujoco.evaluation.targets import checks
from fes_mujoco.sim.closed_loop import run_closed_loop
from fes_mujoco.sim.plants import make_plant
from fes_mujoco.sim.scenarios import SCENARIOS
from fes_mujoco.studies import runner
from fes_mujoco.studies.runner import RunSpec, execute
from fes_mujoco.studies.validate import validate

METRICS = ("mae_knee_deg", "mae_hip_deg", "sd_knee_deg", "sd_hip_deg", "mae_mean_deg",
           "max_knee_deg", "max_hip_deg", "atma_pct", "convergence_s")


def test_same_seed_bit_identical_run():
    spec = RunSpec(scenario="time_varying", strides=1, seed=7)
    a, b = execute(spec), execute(spec)
    for field in ("q", "u", "act", "torque", "external", "grf"):
        np.testing.assert_array_equal(getattr(a.trace, field), getattr(b.trace, field))
    assert a.result["metrics"] == b.result["metrics"]
    c = execute(RunSpec(scenario="time_varying", strides=1, seed=8))
    assert not np.array_equal(a.trace.external, c.trace.external)


def test_run_writes_the_result_contract(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = cli.main(["run", "--scenario", "fixed", "--plant", "contact", "--strides", "1",
                     "--json", str(out)])
    assert code in (0, 1)
    r = json.loads(out.read_text())
    for key in ("controller", "plant", "scenario", "seed", "strides", "config", "versions",
                "metrics", "timing"):
        assert key in r
    for key in METRICS + ("grf_rms_diff_z_bw", "grf_corr_z", "grf_peak_z_bw"):
        assert key in r["metrics"]
    assert r["timing"]["sim_s"] == pytest.approx(r["strides"] * r["config"]["gait"]["stride_s"],
                                                 abs=2e-3)
    assert r["config"]["controller"]["control_dt"] == 0.001


@pytest.mark.parametrize("argv, message", [
    (["run", "--plant", "moon"], "invalid choice"),
    (["run", "--scenario", "earthquake"], "invalid choice"),
    (["run", "--controller", "nonesuch"], "unknown controller 'nonesuch'"),
    (["run", "--strides", "0"], "--strides: 0 is out of range; expected a whole number from 1 "
                                "to 1000"),
    (["run", "--strides", "-3"], "from 1 to 1000"),
    (["run", "--strides", "1000000000"], "1000000000 is out of range"),
    (["run", "--control-dt", "0.0007"], "not an integer multiple"),
    (["run", "--physics-dt", "-0.001"], "--physics-dt: -0.001 s is out of range; expected a "
                                        "number from 5e-05 to 0.002 s"),
    (["run", "--physics-dt", "1e-9"], "out of range"),
    (["run", "--control-dt", "nan"], "out of range"),
    (["run", "--max-memory-gb", "0"], "out of range"),
    (["bench", "--repeats", "1000"], "from 1 to 100"),
    (["summary", "--physics-dt", "0.05"], "from 5e-05 to 0.002 s"),
])
def test_bad_cli_input_one_clear_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        code = cli.main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err


def test_gains_out_of_range_rejected():
    with pytest.raises(ValueError, match="k1"):
        execute(RunSpec(strides=1, overrides=(("k1", -1.0),)))


class _Diverging:
    """A controller whose output turns to NaN at 0.2 s."""

    def __init__(self):
        self.state = None

    def reset(self):
        pass

    def step(self, t, x, ref):
        return np.array([math.nan, 0.0]) if t >= 0.2 else np.array([0.1, -0.1])


def test_divergence_stops_at_once_and_keeps_the_partial_result(tmp_path, monkeypatch, capsys):
    from dataclasses import replace

    from fes_mujoco.sim.controller_registry import CONTROLLERS

    monkeypatch.setitem(CONTROLLERS, "afsmc", replace(
        CONTROLLERS["afsmc"], build=lambda plant, duration, **kw: (_Diverging(), {}, None)))
    out = tmp_path / "partial.json"
    code = cli.main(["run", "--strides", "1", "--json", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "stopped at t = 0.2000 s" in err and "controller output not finite" in err
    r = json.loads(out.read_text())
    assert r["completed"] is False and r["stop"]["t"] == pytest.approx(0.2)
    assert r["timing"]["sim_s"] == pytest.approx(0.201)


def test_mujoco_warning_stops_the_loop(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT here
    plant = make_plant("replayed_grf")
    plant.data.qvel[:] = 1e12  # MuJoCo flags the bad velocity on the next step

    class Hold:
        def step(self, t, x, ref):
            return np.zeros(2)

    trace = run_closed_loop(plant, Hold(), 100)
    assert trace.stop is not None and len(trace.t) < 100
    assert "MuJoCo warning" in trace.stop["signal"] or "not finite" in trace.stop["signal"]


@pytest.mark.slow
def test_validate_quick_contract_and_exit_code(tmp_path):
    code, results = validate(["replayed_grf"], tmp_path, quick=True, ablations=False,
                             controllers=("afsmc",), seeds=1)
    files = {p.name for p in tmp_path.iterdir()}
    assert {"results.json", "checks.json", "report.md", "afsmc_replayed_grf_fixed.png",
            "afsmc_replayed_grf_fixed_strides.png", "afsmc_replayed_grf_fixed_emg.png",
            "envelope.json", "envelope.png"} <= files
    listed = json.loads((tmp_path / "results.json").read_text())
    assert isinstance(listed, list) and len(listed) == 4
    found = json.loads((tmp_path / "checks.json").read_text())
    assert code == (0 if found["all_passed"] else 1)
    points = json.loads((tmp_path / "envelope.json").read_text())["points"]
    assert [c.as_dict() for c in checks(results, points)] == found["checks"]
    report = (tmp_path / "report.md").read_text()
    assert ("| | | paper | 0.90 ± 0.74 | 0.81 ± 0.51 | 0.85 | 4.85 | 2.44 | 14.65 | | |"
            in report)
    assert "muscle reach" in report and "Disturbance envelope" in report
    # the paper's EMG claim (SPEC 9): reported per afsmc run, threshold stated; not a check
    assert [c["scenario"] for c in found["paper_claims"]] == list(SCENARIOS)
    assert "## The paper's EMG claim" in report and "Jaccard index" in report and ">= 0.5" in report
    assert any("full-scale spikes" in c["name"] for c in found["checks"])


def test_bench_json_has_the_spec_fields(tmp_path, monkeypatch):
    from fes_mujoco.studies import bench

    doc = bench.bench(strides=1, repeats=1, progress=lambda *_: None, cohort_patients=0)
    assert isinstance(doc["bare_us_per_step"], float) and doc["bare_us_per_step"] > 0
    assert "cohort" not in doc  # 0 patients: no cohort figure (test_bench_cohort_figure_...)
    plants = {"replayed_grf", "contact", "biped"}
    for key in ("closed_loop_us_per_step", "ratio_to_bare", "realtime_factor"):
        assert set(doc[key]) == plants
    for plant in plants:
        ratio = doc["closed_loop_us_per_step"][plant] / doc["bare_us_per_step_by_plant"][plant]
        assert doc["ratio_to_bare"][plant] == pytest.approx(ratio)
    assert doc["controller_step_p99_us"] >= doc["controller_step_median_us"] > 0
    assert doc["controller_plain_step_p99_us"] >= doc["controller_plain_step_median_us"] > 0
    assert doc["logging_overhead_pct"] > 0
    assert set(doc["python_loop_us_per_step"]) == plants
    assert set(doc["setup_ms_per_run"]) == plants and "validate" not in doc  # not asked
    for plant in plants:
        assert doc["setup_ms_per_run_fresh"][plant]["n"] == 2  # afsmc's run and pid's
        assert doc["setup_ms_per_run"][plant]["n"] == bench.SETUP_PATIENTS
        assert set(doc["closed_loop_us_per_step_by_controller"][plant]) == {"afsmc", "pid"}
    if doc["loop"].startswith("compiled"):
        for plant in plants:
            assert 0 < doc["bare_compiled_us_per_step_by_plant"][plant]
            assert doc["ratio_to_bare_compiled"][plant] == pytest.approx(
                doc["closed_loop_us_per_step"][plant]
                / doc["bare_compiled_us_per_step_by_plant"][plant])


@pytest.mark.slow
def test_bench_cohort_figure_is_1_and_all_workers_side_by_side():
    from fes_mujoco.studies import bench
    from fes_mujoco.studies.engine import default_workers

    doc = bench.cohort_speed(4, 1, progress=lambda *_: None)
    cohort = doc["by_workers"]  # 1 worker and one per core, side by side
    assert set(cohort) == {1, default_workers()}
    assert all(0 < c["setup_share"] < 1 and c["runs_per_s"] > 0 for c in cohort.values())
    if default_workers() > 1:
        assert doc["speedup"] == pytest.approx(
            cohort[default_workers()]["runs_per_s"] / cohort[1]["runs_per_s"])


def test_result_records_the_noise_level_and_its_sds(tmp_path):
    out = tmp_path / "r.json"
    assert cli.main(["run", "--strides", "1", "--noise", "strict", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    info = r["config"]["scenario"]
    assert r["noise"] == info["noise_level"] == "strict"
    white, filtered = np.array(info["noise_white_sd_nm"]), np.array(info["noise_filtered_sd_nm"])
    assert np.all(white > 5 * filtered) and np.all(filtered > 5)  # strict: 20 % of peak filtered
    paper = execute(RunSpec(strides=1)).result
    assert paper["noise"] == "paper"
    assert np.all(np.array(paper["config"]["scenario"]["noise_filtered_sd_nm"]) < 2)
    # the optimal-control rows are played open loop without process noise unless asked
    assert RunSpec(controller="optimal_lambda0").noise_level == "off"
    assert RunSpec(controller="optimal_lambda0", noise="paper").noise_level == "paper"
    with pytest.raises(ValueError, match="noise level"):
        RunSpec(noise="loud")


def test_convergence_comes_from_a_companion_run_5_deg_off():
    """SPEC 9: convergence is measured on a run started 5 deg off on both joints, at rest."""
    r = execute(RunSpec(strides=2)).result["metrics"]
    assert r["convergence_offset_deg"] == 5.0
    assert r["convergence_s"] is not None and 0.0 < r["convergence_s"] < 1.0
    assert r["convergence_s"] == r["convergence_settled_s"]
    assert execute(RunSpec(strides=2, convergence=False)).result["metrics"][
        "convergence_s"] is None
    from fes_mujoco.gait.template import load_template
    from fes_mujoco.patient.subject import default_subject

    trace, _ = runner.companion_run(RunSpec(strides=1), default_subject(), load_template())
    np.testing.assert_allclose(np.degrees(trace.q[0] - trace.q_ref[0]), [5.0, 5.0], atol=1e-9)
    np.testing.assert_array_equal(trace.qd[0], [0.0, 0.0])


def test_a_run_that_loses_the_leg_later_never_passes_convergence(monkeypatch):
    """A controller that tracks, settles and then drops the leg: settled, but no convergence,
    and the main run is marked as having lost the leg."""
    from dataclasses import replace

    from fes_mujoco.sim.controller_registry import CONTROLLERS

    real = CONTROLLERS["afsmc"]

    class DropsTheLeg:
        def __init__(self, inner):
            self.inner = inner

        def reset(self):
            self.inner.reset()

        def step(self, t, x, ref):
            return (1.0, -1.0) if t >= 2.0 else self.inner.step(t, x, ref)

    def build(*args, **kwargs):
        ctrl, config, partition = real.build(*args, **kwargs)
        return DropsTheLeg(ctrl), config, partition

    monkeypatch.setitem(CONTROLLERS, "afsmc", replace(real, build=build))
    m = execute(RunSpec(strides=3)).result["metrics"]
    assert m["convergence_settled_s"] is not None and m["convergence_settled_s"] < 1.0
    assert m["convergence_lost_leg_s"] is not None and m["convergence_lost_leg_s"] >= 2.0
    assert m["convergence_s"] is None
    assert m["lost_leg"] and m["lost_leg_s"] >= 2.0


def test_the_analytic_plant_diverging_is_a_stop_record_not_a_traceback():
    from fes_mujoco.sim.plants import PlantConfig

    class Full:  # full stimulation at a timestep where explicit Euler blows up
        def step(self, t, x, ref):
            return (1.0, -1.0)

    plant = make_plant("analytic", config=PlantConfig(physics_dt=0.05, control_dt=0.05))
    trace = run_closed_loop(plant, Full(), 100, compiled=False)
    assert trace.stop["signal"] == "plant state overflowed (math range error)"
    assert trace.stop["t"] == pytest.approx(trace.t[-1]) and len(trace.t) == len(trace.u) < 100


def test_memory_is_estimated_and_refused_before_anything_is_allocated(monkeypatch):
    from fes_mujoco.errors import InputError

    monkeypatch.setattr(runner, "make_plant", lambda *a, **k: pytest.fail("allocated"))
    spec = RunSpec(strides=1000, physics_dt=5e-5, control_dt=0.001)
    with pytest.raises(InputError, match=r"afsmc replayed_grf fixed with its convergence "
                       r"companion would need about 5\d.\d GB "
                       r"of memory \(2460000 control steps of 20 physics steps\), over the "
                       r"8.0 GB limit; expected .*--max-memory-gb"):
        execute(spec, max_memory_gb=8)
    monkeypatch.setenv("FES_MUJOCO_MAX_MEMORY_GB", "1")
    with pytest.raises(InputError, match=r"over the 1.0 GB limit"):
        execute(RunSpec(strides=200), rrd=None)
    assert runner.check_memory(RunSpec(strides=5), execute.__globals__["load_template"](),
                               limit_gb=1) < 1 << 30


@pytest.mark.parametrize("changes, message", [
    ({"strides": 0}, "strides .* out of range"), ({"strides": 1001}, "from 1 to 1000"),
    ({"physics_dt": 1e-9}, "physics timestep .* out of range"),
    ({"control_dt": 1.0}, "control period .* from 5e-05 to 0.05 s"),
    ({"seed": -1}, "seed must be"), ({"plant": "moon"}, "unknown plant 'moon'"),
])
def test_runspec_ranges_are_input_errors(changes, message):
    from fes_mujoco.errors import InputError

    with pytest.raises(InputError, match=message):
        RunSpec(**changes)
