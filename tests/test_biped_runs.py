"""The biped through the runner (SPEC 4.5, 12): one controller per leg from its factory, each
leg's scenario, metrics over both legs and per leg, the harness, nothing recorded in the loop,
and the one-leg plants' results unchanged."""

from __future__ import annotations

import dataclasses
import json
import math
import platform
from pathlib import Path

import mujoco
import numpy as np
import pytest

from fes_mujoco.evaluation.contact_metrics import grf_comparison
from fes_mujoco.evaluation.results import json_safe, tracking_metrics
from fes_mujoco.gait.template import load_template
from fes_mujoco.patient.biped import BIPED_AFO_STIFFNESS
from fes_mujoco.patient.model import AnkleConfig
from fes_mujoco.sim.closed_loop import run_closed_loop
from fes_mujoco.sim.controller_registry import controller_spec
from fes_mujoco.sim.ideal import LegSchedules
from fes_mujoco.sim.nominal import nominal_model, stance_gain_prior, stance_load
from fes_mujoco.sim.plants import BipedOptions, BipedPlant, ContactPlant
from fes_mujoco.sim.scenarios import (
    body_share,
    make_leg_scenarios,
    make_scenario,
    peak_reference_torques,
)
from fes_mujoco.studies.runner import RunSpec, execute

GOLDEN = Path(__file__).parent / "data" / "one_leg_results.json"


@pytest.fixture(scope="module")
def walked():
    return execute(RunSpec(controller="afsmc", plant="biped", strides=2, convergence=False))


def test_a_biped_run_carries_no_recorded_input_and_walks(walked):
    r, tr = walked.result, walked.trace
    assert r["recorded_inputs"] == [] and r["completed"] and not r["metrics"]["lost_leg"]
    assert r["config"]["run"]["ankle"]["mode"] == "afo"  # the biped's default ankle
    assert tr.loop == "compiled" and [t.leg for t in tr.legs] == ["right", "left"]
    assert isinstance(walked.controller, list) and len(walked.controller) == 2
    assert walked.controller[0] is not walked.controller[1]
    m = r["metrics"]
    assert m["mae_mean_deg"] < 2.0 and m["walked_strides"] == pytest.approx(2.0)


def test_per_leg_fields_are_the_one_leg_functions_on_each_legs_trace(walked):
    """Every ``_right``/``_left`` field is the one-leg metric on that leg's trace; the pooled
    Table 1 fields are over both legs (MAE over the four joints, ATMA over eight muscles)."""
    m, tr, plant = walked.result["metrics"], walked.trace, walked.plant
    stride = plant.template.stride_time
    for view, leg in zip(plant.leg_views(), tr.legs, strict=True):
        one = tracking_metrics(leg, stride)
        for key in ("mae_knee_deg", "mae_hip_deg", "max_knee_deg", "atma_pct", "sd_hip_deg"):
            assert m[f"{key}_{leg.leg}"] == one[key]
        idx = range(0, len(tr.t) * plant.n_substeps, plant.n_substeps)
        grf = grf_comparison(leg, plant.subject.weight_n, stride,
                             100 * plant.template.toe_off_phase, plant.contact_radii(),
                             [view.ref.cop_rel[k] for k in idx], phase0=view.phase0)
        for key, value in grf.items():
            assert m[f"{key}_{leg.leg}"] == value, key
    e = np.concatenate([t.q_ref - t.q for t in tr.legs])
    assert m["mae_knee_deg"] == pytest.approx(np.degrees(np.abs(e[:, 0]).mean()), rel=1e-12)
    assert m["mae_knee_deg"] == pytest.approx(0.5 * (m["mae_knee_deg_right"]
                                                     + m["mae_knee_deg_left"]), rel=1e-12)
    assert m["max_hip_deg"] == max(m["max_hip_deg_right"], m["max_hip_deg_left"])
    acts = np.concatenate([t.act for t in tr.legs], axis=1)
    assert acts.shape[1] == 8 and m["atma_pct"] == pytest.approx(100 * acts.mean(), rel=1e-12)
    # the left leg's events are read in its own phase: its recorded heel strike is at 0 %
    assert abs(m["recorded_heel_strike_pct_left"]) < 1.0
    assert m["recorded_toe_off_pct_left"] == pytest.approx(m["recorded_toe_off_pct_right"],
                                                           abs=0.5)


def test_the_harness_carries_beta_of_the_weight_and_never_pulls():
    run = execute(RunSpec(controller="afsmc", plant="biped", strides=2, convergence=False,
                          body_weight_support=0.3))
    m, weight = run.result["metrics"], run.plant.subject.weight_n
    assert m["body_weight_support"] == 0.3
    opts = run.result["config"]["plant_options"]  # the biped's resolved options
    assert opts["body_weight_support"] == 0.3 and opts["harness_stiffness_n_per_m"] == \
        pytest.approx(0.3 * weight / opts["harness_stretch_m"])
    assert m["harness_force_mean_bw"] == pytest.approx(0.3, abs=0.02)  # 0.305 measured
    assert m["harness_force_min_n"] > 0.2 * weight  # one-sided, and never slack here
    assert run.trace.support[1:].min() == m["harness_force_min_n"]
    # the legs carry the rest: over the second stride both feet's vertical force average
    # (1 - beta) of the weight
    second = run.trace.t >= run.plant.template.stride_time
    fz = sum(t.grf[second, 1] for t in run.trace.legs)
    assert np.mean(fz) == pytest.approx(0.7 * weight, rel=0.03)


def _blind(template):
    zeros = {name: dataclasses.replace(f, a0=0.0, a=tuple(0.0 for _ in f.a),
                                       b=tuple(0.0 for _ in f.b))
             for name, f in template.channels.items()
             if name.startswith("grf") or name == "cop_rel"}  # both feet's
    return dataclasses.replace(template, channels={**template.channels, **zeros}, grf_band={})


@pytest.mark.parametrize("controller", ["afsmc", "pid", "ideal_torque"])
def test_controllers_and_scenarios_take_nothing_from_the_recorded_forces(controller):
    """With the same calibrated foot, every recorded GRF and COP sample zeroed: each leg's
    controller as the registry builds it from the leg's view, each leg's scenario (process
    noise on) and the ceiling's torques are the same, so the traces are bit-identical."""
    template = load_template()
    real = BipedPlant(template=template)
    fake = BipedPlant(template=_blind(template), options=BipedOptions(foot=real.foot))
    traces = []
    entry = controller_spec(controller)
    noise = "off" if entry.ceiling else "paper"
    for plant in (real, fake):
        plant.reset()
        scenario, n = make_leg_scenarios("fixed", plant, 3, 2, noise)
        ctrls = [entry.build(v, n * plant.config.control_dt)[0] for v in plant.leg_views()]
        schedule = LegSchedules([c.schedule for c in ctrls]) if entry.ceiling else scenario
        traces.append(run_closed_loop(plant, ctrls, n, scenario=schedule))
    a, b = traces
    assert a.completed and b.completed
    for la, lb in zip(a.legs, b.legs, strict=True):
        for f in dataclasses.fields(la):
            x, y = getattr(la, f.name), getattr(lb, f.name)
            if isinstance(x, np.ndarray) and f.name != "grf_recorded":
                np.testing.assert_array_equal(x, y, err_msg=f"{la.leg} {f.name}")
    for vr, vf in zip(real.leg_views(), fake.leg_views(), strict=True):
        assert stance_load(vr) == stance_load(vf)
        np.testing.assert_array_equal(stance_gain_prior(vr), stance_gain_prior(vf))
        assert peak_reference_torques(vr) == peak_reference_torques(vf)
        assert nominal_model(vr).torque(0.3) == nominal_model(vf).torque(0.3)


def test_the_stance_load_is_the_bodys():
    """Two legs half a stride apart share the weight the harness leaves, always summing to
    it; a leg's mean stance load is (1 - beta) / (2 toe_off_phase) BW."""
    tpl = load_template()
    t = np.linspace(0, tpl.stride_time, 2001)
    np.testing.assert_allclose(body_share(tpl, t) + body_share(tpl, t + tpl.stride_time / 2),
                               1.0, atol=1e-12)
    for beta in (0.0, 0.3):
        plant = BipedPlant(template=tpl, options=BipedOptions(body_weight_support=beta))
        for view in plant.leg_views():
            assert stance_load(view) == pytest.approx((1 - beta) / (2 * tpl.toe_off_phase),
                                                      rel=0.02)


def test_each_leg_has_its_scenario_and_only_the_right_is_pushed():
    plant = BipedPlant()
    legs, n = make_leg_scenarios("disturbance", plant, 4, 3)
    right, left = legs
    one, m = make_scenario("disturbance", plant.leg_view(0), 4, 3)
    assert n == m
    np.testing.assert_array_equal(right.external, one.external)  # the seed's one-leg scenario
    assert left.windows == () and left.disturbance_nm == 0.0 and right.windows
    np.testing.assert_array_equal(left.external, left.noise)  # noise only on the left
    assert not np.allclose(left.noise, right.noise)  # its own stream
    assert legs.info()["legs"][1]["name"] == "disturbance" and legs.windows == right.windows


def test_a_users_one_leg_controller_is_built_per_leg(tmp_path):
    """The factory is called once per leg with that leg's setup: its own reference (the
    left's half a stride ahead), nominal model and insole."""
    path = tmp_path / "mine.py"
    path.write_text(
        "calls = []\n"
        "class PD:\n"
        "    sensors = ('foot_load',)\n"
        "    def __init__(self, setup):\n"
        "        self.ref = setup.reference\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def step(self, t, x, ref, sensors):\n"
        "        (qk, qh), (vk, vh), _ = ref\n"
        "        return tuple(max(-1.0, min(1.0, 8.0 * (r - q) + 0.3 * (v - w))) for r, q, v, w\n"
        "                     in ((qk, x[0], vk, x[1]), (qh, x[2], vh, x[3])))\n"
        "def make(setup):\n"
        "    calls.append(setup)\n"
        "    return PD(setup)\n")
    run = execute(RunSpec(controller=f"{path}:make", plant="biped", strides=1,
                          convergence=False))
    import sys

    calls = sys.modules["fes_mujoco_user_mine"].calls
    assert run.trace.completed and len(calls) >= 2
    right, left = calls[-2:]
    assert right.sensors == left.sensors == ("foot_load",)
    lead = run.plant.left_phase * run.plant.template.stride_time
    assert left.reference(0.0)[0] == pytest.approx(right.reference(lead)[0], abs=1e-3)
    assert run.result["recorded_inputs"] == []


def test_the_bipeds_afo_holds_the_foot_through_loading(walked):
    """The biped's AFO (``biped.BIPED_AFO_STIFFNESS``, 4.7 N·m/deg: the calf-weakness range's
    middle) keeps each foot off its plantarflexion stop in stance and each leg's vertical GRF
    peak within 25 % of its recording over the second stride (SPEC 13's 20 % is validate's
    check; with afsmc's stimulator the left peaks at 1.21x here). With the one-leg plants'
    2 N·m/deg the foot slapped from heel contact past that stop (-12.4 deg) and the heel
    strike peaked at 1.86 BW against the recorded 1.10, 1.69x (docs/decisions.md, "The
    biped's GRF: where the excess came from"); the one-leg AFO keeps its 2 N·m/deg."""
    assert BIPED_AFO_STIFFNESS == pytest.approx(4.7 * 180.0 / math.pi)
    ankle = walked.plant.options.ankle
    assert ankle.mode == "afo" and ankle.afo_stiffness == BIPED_AFO_STIFFNESS
    assert ContactPlant.ankle_config("afo").afo_stiffness == pytest.approx(2.0 * 180 / math.pi)
    m, plant = walked.result["metrics"], walked.plant
    stride = plant.template.stride_time
    for leg in walked.trace.legs:
        after = leg.t - leg.t[0] >= stride
        stance = after & (leg.grf[:, 1] > 0.02 * plant.mass_kg * 9.81)
        assert stance.any()
        lowest = float((leg.ankle[stance] - plant.subject.orthosis_angle_rad).min())
        assert lowest > ankle.afo_range[0], (leg.leg, math.degrees(lowest))
        side = leg.leg
        assert m[f"grf_peak_z_bw_{side}"] <= 1.25 * m[f"grf_recorded_peak_z_bw_{side}"], side


def test_the_driven_ankle_marks_its_results_as_fed():
    run = execute(RunSpec(controller="pid", plant="biped", strides=1, convergence=False,
                          ankle=BipedPlant.ankle_config("driven")))
    assert run.result["recorded_inputs"] == ["ankle_moment"]
    assert "afo_stop_excursion_deg" not in run.result["metrics"]
    assert math.isfinite(run.plant.ankle_stiffness)


def test_optimal_rows_are_refused_on_the_biped():
    from fes_mujoco.errors import InputError

    with pytest.raises(InputError, match="recorded GRF"):
        RunSpec(controller="optimal_lambda0", plant="biped")
    with pytest.raises(InputError, match="no harness"):
        RunSpec(plant="contact", body_weight_support=0.3)


ISSUE_24_FIELDS = ("emg_jaccard_", "emg_outside_pct_", "stim_spikes_per_stride", "reach_out_pct_")
ISSUE_24_OPTIONS = {"corrective_layer": False, "lead_filter_s": 0.0, "lead_rate_limit": None,
                    "stim_rate_limit": None, "stim_min_burst_s": 0.0}
"""The metrics and AFSMC options issue 24 added to every result after the golden file was
made, off (the stimulator is afsmc's default since; the golden runs turn it off)."""
RAMP_OFF = (("stim_rate_limit", None), ("stim_min_burst_s", 0.0))
"""afsmc without issue 24's stimulator (ramp, minimum burst): the law of the golden file."""


def test_one_leg_results_are_what_they_were_before_the_biped_runner():
    """replayed_grf and contact results (metrics, configuration, stop) of the code before
    issue 22's runner (tests/data/one_leg_results.json), bit for bit, but for the fields it
    added (``recorded_inputs``, ``config.run.body_weight_support``, the saved foot's
    ``config.run.foot`` and ``config.plant.foot_geometry``, the ceiling's load, where the
    contact plant's support pulls down) and issue 24's metrics (EMG timing, spikes, reach)."""
    doc = json.loads(GOLDEN.read_text())
    if (doc["machine"], doc["mujoco"], doc["numpy"]) != (
            platform.machine(), mujoco.__version__, np.__version__):
        pytest.skip("the results were made on another platform or library versions")
    kw = {"contact_afsmc": dict(plant="contact", controller="afsmc", overrides=RAMP_OFF),
          "contact_afo_pid": dict(plant="contact", controller="pid",
                                  ankle=AnkleConfig(mode="afo")),
          "contact_ideal_torque": dict(plant="contact", controller="ideal_torque"),
          "replayed_grf_afsmc": dict(plant="replayed_grf", controller="afsmc",
                                     scenario="disturbance", overrides=RAMP_OFF)}
    for name, before in doc["runs"].items():
        r = execute(RunSpec(strides=2, **kw[name])).result
        now = json.loads(json.dumps(json_safe({"metrics": r["metrics"], "config": r["config"],
                                               "stop": r["stop"]})))
        assert now["config"]["run"].pop("body_weight_support") == 0.0
        assert now["config"]["run"].pop("foot") is None
        assert now["config"]["plant"].pop("foot_geometry") is None
        now["config"]["controller"].get("ideal_torque", {}).pop("load", None)
        if name.startswith("contact"):  # where the support pulls down: new fields
            assert now["metrics"].pop("support_min_bw") < 0.0
            assert now["metrics"].pop("support_pulls_down_pct") > 0.0
        added = set(now["metrics"]) - set(before["metrics"])  # issue 24's fields, named
        assert added and all(k.startswith(ISSUE_24_FIELDS) for k in added), added
        for k in added:
            del now["metrics"][k]
        for k, off in ISSUE_24_OPTIONS.items():  # AfsmcConfig's options issue 24 added, off
            assert now["config"]["controller"].pop(k, off) == off
        for k in ("stim_ramp_from",):  # where the stimulator acts, the stimulator off
            now["config"]["controller"].pop(k, None)
        if name.endswith("afsmc"):  # the override is in the configuration
            assert now["config"]["run"]["overrides"] == [list(o) for o in RAMP_OFF]
            now["config"]["run"]["overrides"] = before["config"]["run"]["overrides"]
        assert now == before, name
        assert r["recorded_inputs"] == (["grf_x", "grf_z", "cop"] if name.startswith("replayed")
                                        else ["grf_z"] if name == "contact_afo_pid"
                                        else ["grf_z", "ankle_moment"])


def test_biped_targets_read_spec13_per_leg():
    """Each leg's target is read from its own fields; the body's (double support, walker,
    harness) and no recorded input beside them; each passes at its limit's right side."""
    from fes_mujoco.evaluation.targets import biped_checks, paper_row

    leg = {"grf_corr_z": 0.95, "grf_rms_diff_z_bw": 0.1, "grf_corr_x": 0.9,
           "grf_rms_diff_x_bw": 0.04, "grf_peak_z_bw": 1.2, "grf_recorded_peak_z_bw": 1.1,
           "contact_onsets_per_stride": 1.0, "heel_strike_pct_error": 2.0,
           "toe_off_pct_error": -2.0, "penetration_max_mm": 5.0, "slip_max_cm": 0.5}
    good = {f"{k}_{side}": v for side in ("right", "left") for k, v in leg.items()}
    good.update(double_support_pct_error=2.0, walker_force_rms_bw=0.04, harness_force_min_n=3.0,
                atma_pct=20.0, mae_mean_deg=0.8, max_knee_deg=4.0, max_hip_deg=2.0)
    paper, replayed = paper_row("afsmc", "fixed"), {"atma_pct": 15.0}
    checks = biped_checks(good, replayed, paper)
    assert all(c.passed for c in checks), [c.name for c in checks if not c.passed]
    assert len(checks) == 1 + 3 + 1 + 2 * 10 + 3 + 1
    for key, bad in (("grf_corr_z_left", 0.85), ("grf_peak_z_bw_right", 1.4),
                     ("double_support_pct_error", -3.5), ("walker_force_rms_bw", 0.06),
                     ("harness_force_min_n", -1.0), ("max_hip_deg", 2.5)):
        failed = [c.name for c in biped_checks({**good, key: bad}, replayed, paper)
                  if not c.passed]
        assert len(failed) == 1, (key, failed)
    fed = [c for c in biped_checks(good, replayed, paper, recorded_inputs=("ankle_moment",))
           if not c.passed]
    assert [c.name for c in fed] == ["recorded inputs in the loop"]
    assert not biped_checks(good, replayed, paper, lost=True)[0].passed


@pytest.mark.slow  # over 3 s here (issue 21: the fast tier under 90 s)
def test_validate_runs_the_biped_rows_and_checks(tmp_path, capsys):
    """validate on the biped: its Table 1 rows, SPEC 13's biped checks on them (each leg's
    force targets in fixed), the optimal rows skipped with the reason said."""
    from fes_mujoco.studies.validate import validate

    code, results = validate(["replayed_grf", "biped"], tmp_path / "v", quick=True, seeds=1,
                             figures=False, controllers=("afsmc", "optimal_lambda0"),
                             ablations=False, envelope=False)
    biped = [r for r in results if r["plant"] == "biped"]
    assert {r["controller"] for r in biped} == {"afsmc"} and len(biped) == 4
    assert all(r["recorded_inputs"] == [] for r in biped)
    assert "skips optimal_lambda0 on biped" in capsys.readouterr().err
    doc = json.loads((tmp_path / "v" / "checks.json").read_text())
    names = [c["name"] for c in doc["checks"]]
    fixed = "afsmc/biped/fixed (seeds 0-0)"
    for check in ("no lost leg in any seed", "mean MAE <= paper", "worst-seed hip max <= paper",
                  "grf_corr_z_left", "toe_off_pct_error_right", "walker_force_rms_bw",
                  "harness_force_min_n", "recorded inputs in the loop",
                  "mean ATMA <= 1.5x replayed_grf"):
        assert f"{fixed}: {check}" in names, check
    assert not any(n.startswith("afsmc/biped/disturbance") and "grf_corr" in n for n in names)
    assert code == (0 if doc["all_passed"] else 1)
    assert "### biped" in (tmp_path / "v" / "report.md").read_text()


def test_a_saved_foot_runs_as_the_fitted_one(tmp_path):
    """calibrate --out writes the fitted foot and floor; --foot with it gives the runs the
    fit gives (contact and biped results equal field by field, but the configuration that
    names the foot); a file that is not a foot is refused with its name."""
    from fes_mujoco.cli import main
    from fes_mujoco.errors import InputError
    from fes_mujoco.gait.calibration import calibrate
    from fes_mujoco.patient.foot import load_foot
    from fes_mujoco.patient.subject import default_subject

    path = tmp_path / "foot.json"
    assert main(["calibrate", "--out", str(path)]) == 0
    foot = load_foot(path)
    assert foot == calibrate(load_template(), default_subject())
    for plant in ("contact", "biped"):
        a, b = (execute(RunSpec(controller="pid", plant=plant, strides=1, convergence=False,
                                foot=f)).result for f in (None, foot))
        assert a["metrics"] == b["metrics"], plant
    out = tmp_path / "r.json"
    assert main(["run", "--plant", "biped", "--strides", "1", "--foot", str(path), "--json",
                 str(out)]) == 0
    assert json.loads(out.read_text())["config"]["plant"]["foot_geometry"]["floor"] == foot.floor
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "fes_mujoco.foot/1", "foot": {"heel": [0, 0], "toe": [0, 0, 0]}}')
    with pytest.raises(InputError, match="bad.json.*heel"):
        load_foot(bad)
    assert main(["run", "--foot", str(bad)]) == 2


def test_every_biped_metric_has_a_column(walked, tmp_path):
    """The flat tables' one schema holds the biped's metrics too (per leg and the body's),
    and recorded_inputs, comma-separated."""
    from fes_mujoco.evaluation.table import RESULT_COLUMNS, results_table

    have = {c.path[1] for c in RESULT_COLUMNS if c.path[0] == "metrics"}
    for key, value in walked.result["metrics"].items():
        if isinstance(value, list):
            continue  # the legs' means of the one-leg lists: their columns are the one-leg's
        assert key in have, key
    contact = execute(RunSpec(plant="contact", strides=1, convergence=False)).result
    table = results_table([walked.result, contact]).to_pydict()
    assert table["recorded_inputs"] == ["", "grf_z,ankle_moment"]
    assert table["grf_corr_z_left"][0] == walked.result["metrics"]["grf_corr_z_left"]
    assert table["grf_corr_z_left"][1] is None and table["grf_corr_z"][0] is None


def test_both_feet_under_one_hip_by_hand():
    """The biped's clearance: the double-support mismatch is the right foot's lowest point
    less the left's (the same curve half a stride later) where both are in stance."""
    from fes_mujoco.gait.calibration import biped_clearance, calibrate, clearance
    from fes_mujoco.patient.subject import default_subject

    tpl, subject = load_template(), default_subject()
    foot = calibrate(tpl, subject)
    got = biped_clearance(tpl, subject, foot)
    c = clearance(tpl, subject, foot)
    low, st = np.minimum(c["heel"], c["toe"]), c["stance"]
    n = len(low)
    both = [i for i in range(n) if st[i] and st[(i + n // 2) % n]]
    diff = np.array([low[i] - low[(i + n // 2) % n] for i in both])
    assert got["double_support_share"] == pytest.approx(len(both) / n)
    assert got["double_support_mismatch_rms_m"] == pytest.approx(np.sqrt(np.mean(diff ** 2)))
    assert 0.2 < got["double_support_share"] < 0.35  # the recording's double support, 28 %
    assert got["right"] == got["left"]


def test_the_left_leg_leads_by_the_recordings_left_heel_strike():
    """The left reference is the right template shifted by where the recording's left heel
    strikes (its left GRF), else by half a stride; the result says which."""
    from fes_mujoco.gait.readers import GaitRecording
    from fes_mujoco.gait.strides import left_heel_strike_phase

    tpl = load_template()
    assert tpl.left_heel_strike_phase == pytest.approx(0.5014, abs=1e-4)  # the shipped fit
    plant = BipedPlant(template=tpl)
    assert plant.left_phase == pytest.approx(1.0 - tpl.left_heel_strike_phase, abs=1e-12)
    assert plant.leg_view(1).phase0 == pytest.approx(plant.left_phase)
    assert "left heel strike" in plant.left_recording
    bare = BipedPlant(template=dataclasses.replace(tpl, left_heel_strike_phase=None))
    assert bare.left_phase == 0.5 and "half a stride" in bare.left_recording
    assert BipedPlant(template=tpl, options=BipedOptions(left_phase=0.45)).left_phase == 0.45
    t = np.arange(0, 3.0, 0.001)  # three 1 s strides; the left lands at 0.4 of each
    right = np.where((t % 1.0) < 0.6, 700.0, 0.0)
    left = np.where(((t - 0.4) % 1.0) < 0.6, 700.0, 0.0)
    rec = GaitRecording(t, {"grf_z": right, "grf_z_left": left}, "synthetic")
    assert left_heel_strike_phase(rec) == pytest.approx(0.4, abs=2e-3)
    rec = GaitRecording(t, {"grf_z": right}, "synthetic")
    assert left_heel_strike_phase(rec) is None


def test_a_leg_view_reads_its_own_leg():
    """Each LegView reads its own leg's joints, foot, ankle and insole, writes its own
    external torque and stimulation, and refuses to step alone."""
    plant = BipedPlant()
    plant.reset()
    plant.advance(400)
    right, left = plant.leg_views()
    m, d = plant.model, plant.data
    for view, side in ((right, "right"), (left, "left")):
        from fes_mujoco.patient.biped import leg_element

        assert view.knee_angle() == d.qpos[m.jnt_qposadr[m.joint(leg_element(side, "knee")).id]]
        assert view.ankle_angle() == d.qpos[m.jnt_qposadr[m.joint(leg_element(side, "ankle")).id]]
        assert view.foot_grf() == plant.leg_foot_state(view.leg)[0]
        assert view.sensor_readings() == plant.sensor_readings(view.leg)
    assert right.foot_grf() != left.foot_grf() and right.knee_angle() != left.knee_angle()
    left.external_torque = (1.0, -2.0)
    left.u = (0.25, -0.5)
    assert plant.leg_external == [[0.0, 0.0], [1.0, -2.0]]
    assert tuple(plant.state[1, :2]) == (0.25, -0.5) and tuple(plant.state[0, :2]) == (0, 0)
    with pytest.raises(TypeError, match="left leg"):
        left.step(0.1, 0.1)


@pytest.mark.parametrize("controller", ["afsmc", "pid"])
def test_the_runners_biped_runs_are_the_same_compiled_and_in_python(controller):
    """The registry's controllers, one per leg, stacked in the compiled loop, give the traces
    the Python loop gives (each leg's scenario, noise on)."""
    spec = RunSpec(controller=controller, plant="biped", strides=1, convergence=False,
                   scenario="disturbance")
    a = execute(spec, compiled=None)
    b = execute(spec, compiled=False)
    assert a.trace.loop == "compiled" and b.trace.loop == "python"
    for la, lb in zip(a.trace.legs, b.trace.legs, strict=True):
        for f in dataclasses.fields(la):
            x, y = getattr(la, f.name), getattr(lb, f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f"{la.leg} {f.name}")
    assert a.result["metrics"] == b.result["metrics"]


def test_a_run_the_fall_arrest_catches_has_lost_the_leg():
    """The paper's law on a biped with the one-leg plants' softer AFO (2 N·m/deg) lets the
    body down onto the fall arrest: the run stops there, and the result (and every target's
    lost-leg rule) counts the leg as lost. (On the biped's own AFO, BIPED_AFO_STIFFNESS, the
    arrest catches none of seeds 0-4 over five strides; seed 0 walks, seeds 1-3 lose the leg
    by tracking.)"""
    from fes_mujoco.evaluation.targets import run_lost

    soft = dataclasses.replace(BipedPlant.default_ankle,
                               afo_stiffness=AnkleConfig().afo_stiffness)
    run = execute(RunSpec(controller="afsmc_paper", plant="biped", strides=2,
                          convergence=False, ankle=soft))
    r = run.result
    assert r["stop"]["signal"] == "fall arrest caught the pelvis" and not r["completed"]
    assert r["metrics"]["lost_leg"] and r["metrics"]["lost_leg_s"] <= r["stop"]["t"]
    assert run_lost(r)
    assert run.trace.hip[-1, 1] < run.plant.arrest_height + 0.01


def test_the_left_legs_recording_is_the_recordings_left_foot():
    """The shipped template keeps the left foot's GRF in its own stride; the biped's left leg
    is compared with it, its heel strike at its phase 0."""
    tpl = load_template()
    assert {"grf_x_left", "grf_z_left"} <= set(tpl.channels)
    plant = BipedPlant(template=tpl)
    left = plant.refs[1]
    left.ensure(3000)
    t = left.t0 + left.dt * np.arange(3000)
    scale = left.scaling.force
    np.testing.assert_allclose(left.grf_z[:3000], scale * tpl.value("grf_z_left", t), rtol=0,
                               atol=1e-9)
    assert plant.left_grf and "left foot" in plant.left_recording
    own = np.mod(t, tpl.stride_time) / tpl.stride_time  # the left's own phase
    assert np.all(np.asarray(left.grf_z[:3000])[own > tpl.toe_off_phase] == 0.0)


def test_the_shipped_left_channels_are_the_recordings_fit(recording_dir):
    """Fitting the shared recording again gives the shipped left phase and left channels."""
    from fes_mujoco.gait.template import gait_from_files
    from fes_mujoco.patient.subject import default_subject

    tpl = load_template()
    fit = gait_from_files(recording_dir / "gait.csv", body_mass_kg=default_subject().mass_kg)
    assert fit.left_heel_strike_phase == tpl.left_heel_strike_phase
    for c in ("grf_x_left", "grf_z_left", "grf_z", "knee"):
        assert fit.channels[c] == tpl.channels[c]


def _synthetic_recording(lh: float = 0.48, strides: int = 3):
    """Three strides of the shipped template as a recording, with a left leg that is the
    right one lh of a stride behind: its own angles and GRF."""
    from fes_mujoco.gait.readers import GaitRecording

    tpl = load_template()
    period = tpl.stride_time
    t = np.arange(-0.1 * period, strides * period, 0.005)
    ch = {n: tpl.value(n, t) for n in ("knee", "thigh", "hip_flexion", "ankle", "hip_x",
                                       "hip_z", "grf_x", "grf_z")}
    ch["cop_x"] = np.where(tpl.stance(t), ch["hip_x"] + tpl.value("cop_rel", t), np.nan)
    behind = t - lh * period
    for n in ("knee", "thigh", "hip_flexion", "ankle"):
        ch[n + "_left"] = tpl.value(n, behind)
    ch["grf_z_left"], ch["grf_x_left"] = tpl.value("grf_z", behind), tpl.value("grf_x", behind)
    return tpl, GaitRecording(t, ch, "synthetic")


def test_the_left_leg_tracks_the_recordings_own_left_angles():
    """Where the recording has the left leg's own angles (OpenSim IK's *_l), the template keeps
    them in the left's stride and the biped's left leg tracks them: on a recording whose left
    leg is its right one lh of a stride behind, they are the right's angles, and the left's
    lead is 1 - lh."""
    from fes_mujoco.gait.template import fit_template

    tpl, rec = _synthetic_recording(0.48)
    fit = fit_template(rec, body_mass_kg=tpl.body_mass_kg)
    assert fit.left_heel_strike_phase == pytest.approx(0.48, abs=2e-3)
    x = np.linspace(0, fit.stride_time, 300, endpoint=False)
    for n in ("knee", "thigh", "ankle"):
        np.testing.assert_allclose(fit.value(n + "_left", x), fit.value(n, x), atol=1e-5)
    plant = BipedPlant(template=fit)
    assert plant.left_kinematics and plant.left_grf
    assert plant.left_phase == pytest.approx(0.52, abs=2e-3)
    assert "own left angles" in plant.left_recording
    left, right = plant.refs[1], plant.refs[0]
    assert left.side == "_left" and right.side == ""
    left.ensure(2000)
    t = left.t0 + left.dt * np.arange(2000)
    np.testing.assert_allclose(left.knee[:2000], fit.value("knee_left", t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(left.knee[:2000], fit.value("knee", t), rtol=0, atol=1e-5)
    without = dataclasses.replace(fit, channels={k: v for k, v in fit.channels.items()
                                                 if k not in ("knee_left", "thigh_left")})
    assert not BipedPlant(template=without).left_kinematics


def _mot(path, labels, columns):
    rows = "\n".join("\t".join(f"{v:.10g}" for v in r) for r in np.column_stack(columns))
    path.write_text(f"{path.stem}\nversion=1\nnRows={len(columns[0])}\n"
                    f"nColumns={len(labels)}\ninDegrees=yes\nendheader\n"
                    + "\t".join(labels) + "\n" + rows + "\n")
    return path


def test_opensim_files_give_the_left_legs_angles_and_grf(tmp_path):
    """An OpenSim IK with the left leg's coordinates (knee_angle_l, hip_flexion_l,
    ankle_angle_l) and a GRF file with the left foot's set read as the left's own channels,
    and the template keeps them."""
    from fes_mujoco.gait.readers import load_gait
    from fes_mujoco.gait.template import fit_template

    tpl, rec = _synthetic_recording(0.48)
    deg, c = np.degrees, rec.channels
    t = rec.time
    ik = _mot(tmp_path / "ik.mot",
              ["time", "pelvis_tilt", "pelvis_tx", "pelvis_ty", "hip_flexion_r", "knee_angle_r",
               "ankle_angle_r", "hip_flexion_l", "knee_angle_l", "ankle_angle_l"],
              [t, np.zeros_like(t), c["hip_x"], c["hip_z"], deg(c["thigh"]), -deg(c["knee"]),
               deg(c["ankle"]), deg(c["thigh_left"]), -deg(c["knee_left"]),
               deg(c["ankle_left"])])
    zero = np.zeros_like(t)
    cop = np.nan_to_num(c["cop_x"], nan=0.0)
    grf = _mot(tmp_path / "grf.mot",
               ["time", "ground_force_r_vx", "ground_force_r_vy", "ground_force_r_vz",
                "ground_force_r_px", "ground_force_r_py", "ground_force_r_pz",
                "ground_force_l_vx", "ground_force_l_vy", "ground_force_l_vz",
                "ground_force_l_px", "ground_force_l_py", "ground_force_l_pz"],
               [t, c["grf_x"], c["grf_z"], zero, cop, zero, zero, c["grf_x_left"],
                c["grf_z_left"], zero, zero, zero, zero])
    read = load_gait(ik, grf)
    for n in ("knee_left", "thigh_left", "ankle_left", "grf_x_left", "grf_z_left"):
        np.testing.assert_allclose(read[n], c[n], atol=1e-6, err_msg=n)
    fit = fit_template(read, body_mass_kg=tpl.body_mass_kg)
    assert {"knee_left", "thigh_left", "ankle_left", "grf_z_left"} <= set(fit.channels)
    assert BipedPlant(template=fit).left_kinematics


def test_the_convergence_companion_starts_every_leg_off_and_at_rest():
    """SPEC 9's companion on the biped: both legs start CONVERGENCE_OFFSET_RAD more flexed on
    both joints than their own references, at rest (it started the right leg alone before,
    the left on its reference at the reference's speed)."""
    from fes_mujoco.patient.subject import default_subject
    from fes_mujoco.studies.runner import CONVERGENCE_OFFSET_RAD, companion_run

    spec = RunSpec(controller="pid", plant="biped", strides=1)
    trace, _ = companion_run(spec, default_subject(), load_template())
    assert trace.legs and len(trace.legs) == 2
    for leg in trace.legs:
        np.testing.assert_allclose(leg.q[0] - leg.q_ref[0], CONVERGENCE_OFFSET_RAD, atol=2e-3)
        assert np.abs(leg.qd[0]).max() < 0.05  # rad/s after the first control step from rest


def _ankle_error_deg(mode: str) -> list[float]:
    """Each leg's mean |ankle - recorded ankle| over a 1-stride pid run, deg."""
    run = execute(RunSpec(controller="pid", plant="biped", strides=1, convergence=False,
                          ankle=BipedPlant.ankle_config(mode)))
    out = []
    for leg, ref in zip(run.trace.legs, run.plant.refs, strict=True):
        k = np.arange(len(leg.t)) * run.plant.n_substeps
        ref.ensure(int(k[-1]))
        recorded = np.array([ref.values(int(i), ("ankle",))[0] for i in k])
        out.append(float(np.degrees(np.mean(np.abs(leg.ankle - recorded)))))
    return out


def test_the_driven_ankle_follows_the_recorded_ankle():
    """The driven ankle (the recorded moment and the recording's quasi-stiffness about the
    recorded angle) keeps each foot near the recorded ankle angle (about 1 deg on average);
    the AFO, which knows no recording, does not (about 2.5-2.8 deg)."""
    driven, afo = _ankle_error_deg("driven"), _ankle_error_deg("afo")
    assert max(driven) < 1.5 and min(afo) > 2.0, (driven, afo)


def test_no_optimal_control_pattern_is_built_on_the_biped():
    """Below the runner's refusal, building an optimal-control row on a leg of the biped
    (the registry's factory, as a script would) stops before the recorded GRF and COP are
    read: they would enter its loop as the pattern solved on them."""
    from fes_mujoco.errors import InputError
    from fes_mujoco.sim.optimal_setup import ocp_inputs
    from fes_mujoco.sim.plants import LegView

    view = LegView(BipedPlant(), 0)
    with pytest.raises(InputError, match="recorded GRF and COP"):
        ocp_inputs(view, 1.0)
    with pytest.raises(InputError, match="recorded GRF and COP"):
        controller_spec("optimal_lambda0").build(view, 1.0)


def test_the_bipeds_law_keeps_its_closed_chain_rules_until_the_foot_is_nearly_unloaded():
    """On the biped the loaded foot-load membership sits at 1/8 of the stance load and the
    adaptation keeps afsmc's augmented error and eta_f (``nominal.loaded_centre``,
    ``stance_adaptation``); the one-leg contact plant keeps its own. Without it the trailing
    leg switched to its free-leg rules at 0.4 BW, still on the floor, and the first swing
    reached 9.17 deg at the knee and 5.61 deg at the hip (fixed, seed 0): past the paper's
    fixed row (4.85, 2.44)."""
    from fes_mujoco.sim.controller_registry import controller_config
    from fes_mujoco.sim.nominal import BODY_LOAD_CENTRE_FRACTION
    from fes_mujoco.sim.plants import make_plant

    run = execute(RunSpec(controller="afsmc", plant="biped", scenario="fixed", seed=0,
                          convergence=False))
    for view in run.plant.leg_views():
        c = controller_config("afsmc", view)
        assert c.load_centres[1] == pytest.approx(BODY_LOAD_CENTRE_FRACTION * stance_load(view))
        assert 0.09 < c.load_centres[1] < 0.11  # BW
        assert c.antiwindup == "augmented" and c.eta_f == 3e5
    contact = make_plant("contact")
    c = controller_config("afsmc", contact)
    assert c.load_centres[1] == stance_load(contact) and c.antiwindup == "freeze"
    assert c.eta_f == 1e5
    m = run.result["metrics"]
    assert not m["lost_leg"]
    assert m["max_knee_deg"] < 3.0 and m["max_hip_deg"] < 2.0  # 2.49 and 1.57 now
    assert m["mae_mean_deg"] < 0.4  # 0.31 now, 0.64 before
