"""The ideal joint-torque tracker: exact on the replayed plant (its feed-forward is eq 25, which
that plant is), and on contact the plant's ceiling against SPEC 13's GRF targets."""

from __future__ import annotations

import pytest

from fes_mujoco.studies.runner import RunSpec, execute


def test_ideal_tracker_follows_the_replayed_plant_exactly():
    run = execute(RunSpec(controller="ideal_torque", plant="replayed_grf", strides=1,
                          noise="off"))
    m = run.result["metrics"]
    assert run.trace.completed and m["mae_mean_deg"] < 0.01 and m["atma_pct"] == 0.0


@pytest.fixture(scope="module")
def ceiling():
    run = execute(RunSpec(controller="ideal_torque", plant="contact", strides=3, noise="off"))
    assert run.trace.completed and run.plant.warnings() == {}
    return run.result["metrics"]


def test_contact_ceiling_meets_the_grf_targets(ceiling):
    m = ceiling
    assert m["mae_mean_deg"] < 0.3
    assert m["grf_corr_z"] >= 0.9 and m["grf_rms_diff_z_bw"] <= 0.15
    assert m["grf_corr_x"] >= 0.8
    assert m["cop_rms_cm"] <= 3.0
    assert abs(m["grf_peak_z_bw"] / m["grf_recorded_peak_z_bw"] - 1) <= 0.2
    assert m["contact_onsets_per_stride"] == pytest.approx(1.0, abs=0.05)
    assert abs(m["toe_off_pct_error"]) <= 3.0
    assert m["penetration_max_mm"] <= 8.0 and m["slip_max_cm"] <= 1.0


def test_contact_ceiling_heel_strike_on_time(ceiling):
    """Issue 13's rigid ankle servo came 6 % late here (the push-off launched the pelvis); the
    driven ankle, which gives the recorded moment and yields with its stiffness, does not."""
    assert abs(ceiling["heel_strike_pct_error"]) <= 3.0


@pytest.mark.xfail(strict=True, reason="known: the ideal tracker's anterior-posterior GRF is "
                   "0.053 BW RMS from the recording (AFSMC's on the same plant 0.035): its "
                   "joint torques are the recording's inverse dynamics through a rigid foot, "
                   "while the driven ankle yields up to 2.5 deg (docs/decisions.md)")
def test_contact_ceiling_anterior_posterior_rms(ceiling):
    assert ceiling["grf_rms_diff_x_bw"] <= 0.05


def test_ideal_tracker_runs_only_the_plain_scenario():
    with pytest.raises(ValueError, match="the plant.s ceiling"):
        RunSpec(controller="ideal_torque", plant="contact", scenario="fatigue", noise="off")
    with pytest.raises(ValueError, match="the plant.s ceiling"):
        RunSpec(controller="ideal_torque", plant="contact", noise="paper")
