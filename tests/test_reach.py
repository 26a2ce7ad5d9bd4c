"""SPEC 9's reach (evaluation/reach.py): what share of the reference this patient's muscles can
produce at all, with the scenario's parameter path and push."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fes_mujoco.evaluation import reach, targets
from fes_mujoco.patient.muscles import (
    full_activation_capacity,
    parameter_row,
    passive_resistance,
    row_joint_blocks,
)
from fes_mujoco.patient.subject import default_subject
from fes_mujoco.sim import scenarios
from fes_mujoco.sim.plants import make_plant


def _plant(strength: float):
    return make_plant("replayed_grf",
                      subject=dataclasses.replace(default_subject(), fes_strength=strength))


def _reach(plant, name: str, seed: int = 0):
    return reach.reach_metrics(plant, scenarios.make_scenario(name, plant, seed)[0])


def test_strong_patient_is_within_reach_and_a_very_weak_one_is_not():
    strong = _reach(_plant(1.0), "fixed")
    assert set(strong.values()) == {0.0} and len(strong) == 6
    assert not targets.out_of_reach(strong)
    weak = _reach(_plant(0.15), "fixed")
    assert weak["reach_out_pct_knee"] > 30.0 and weak["reach_out_pct_hip"] > 30.0
    assert targets.out_of_reach(weak)
    assert targets.out_of_reach({"reach_out_pct_knee": None}) is None


def test_the_parameter_path_changes_the_reach_in_fatigue():
    """A patient at 0.5 strength reaches the whole fixed reference; as fatigue takes the gain
    towards 50 % the muscles fall short in a share of the run; with the fatigue path removed
    the share is the fixed scenario's again."""
    plant = _plant(0.5)
    fixed = _reach(plant, "fixed")
    sc = scenarios.make_scenario("fatigue", plant, 0)[0]
    tired = reach.reach_metrics(plant, sc)
    assert fixed["reach_out_pct_knee"] == 0.0
    assert tired["reach_out_pct_knee"] > 3.0 and tired["reach_out_pct_hip"] > 1.0
    fresh = dataclasses.replace(sc, muscle_rows=None)
    assert reach.reach_metrics(plant, fresh) == fixed


def test_zero_knee_extensor_is_out_of_reach():
    plant = _plant(0.7)
    sc = scenarios.make_scenario("fixed", plant, 0)[0]
    assert not targets.out_of_reach(reach.reach_metrics(plant, sc))
    knee = dataclasses.replace(sc.nominal.knee, extensor_c=(0.0, 0.0, 0.0))
    weak = dataclasses.replace(sc, nominal=dataclasses.replace(sc.nominal, knee=knee))
    m = reach.reach_metrics(plant, weak)
    assert targets.out_of_reach(m) and m["reach_out_pct_knee"] > targets.OUT_OF_REACH_PCT
    assert m["reach_out_pct_hip"] == 0.0
    # the knee extensor works in stance (the knee's need there is extension): swing keeps
    # what the flexor gives
    assert m["reach_out_pct_knee_stance"] > m["reach_out_pct_knee_swing"]


def test_stance_and_swing_shares_make_up_the_whole():
    plant = _plant(0.35)
    m = _reach(plant, "fatigue")
    toe = plant.template.toe_off_phase
    for j in ("knee", "hip"):
        whole = toe * m[f"reach_out_pct_{j}_stance"] + (1 - toe) * m[f"reach_out_pct_{j}_swing"]
        assert m[f"reach_out_pct_{j}"] == pytest.approx(whole, abs=0.3)  # the grid's edges


def test_vectorised_capacity_is_the_scalar_one():
    """The fast twin (muscles.full_activation_capacity on parameter rows) equals the scalar
    model that SPEC 8's disturbance rule uses (scenarios._capacity, muscles.passive_resistance),
    at random angles and velocities, fatigue gains included."""
    plant = _plant(0.7)
    p = plant.muscles.params
    p = dataclasses.replace(p, fatigue=(0.9, 0.8, 0.7, 0.6))
    rows = np.tile(np.asarray(parameter_row(p, plant.dt)), (200, 1))
    rng = np.random.default_rng(3)
    x, xd = rng.uniform(-1.5, 1.5, 200), rng.uniform(-12.0, 12.0, 200)
    for j, jm in enumerate((p.knee, p.hip)):
        fl, ex, passive = full_activation_capacity(*row_joint_blocks(rows, j), x, xd)
        want = np.array([scenarios._capacity(jm, a, b) for a, b in zip(x, xd, strict=True)])
        np.testing.assert_allclose(fl, want[:, 0] * p.fatigue[2 * j], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ex, want[:, 1] * p.fatigue[2 * j + 1], rtol=1e-12,
                                   atol=1e-9)
        np.testing.assert_allclose(passive, [passive_resistance(jm, a, b)
                                             for a, b in zip(x, xd, strict=True)],
                                   rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", ["disturbance", "time_varying", "fatigue"])
def test_reach_is_the_share_validate_prints(name):
    """The result's reach and validate's capacity notes (``scenarios.demand_along_run``, the
    scalar model step by step) agree to within the grids' difference (every 5th physics step
    against every 5th control step)."""
    plant = _plant(0.35)
    sc = scenarios.make_scenario(name, plant, 0)[0]
    _, (knee, hip) = scenarios.demand_along_run(plant, sc)
    m = reach.reach_metrics(plant, sc)
    assert m["reach_out_pct_knee"] == pytest.approx(100 * knee, abs=0.5)
    assert m["reach_out_pct_hip"] == pytest.approx(100 * hip, abs=0.5)


def test_the_push_counts_in_the_reach():
    """At a strength where the reference alone is within reach (0.5, fixed: 0 %), SPEC 8's
    push at the hip takes part of its window out of reach (1.8 % of the run here), as
    validate's capacity notes say; a push left out gives 0."""
    plant = _plant(0.5)
    assert _reach(plant, "fixed")["reach_out_pct_hip"] == 0.0
    sc = scenarios.make_scenario("disturbance", plant, 0)[0]
    _, (_, hip) = scenarios.demand_along_run(plant, sc)
    m = reach.reach_metrics(plant, sc)
    assert m["reach_out_pct_hip"] > 1.0
    assert m["reach_out_pct_hip"] == pytest.approx(100 * hip, abs=0.5)


def test_each_biped_leg_is_scored_in_its_own_stride_and_the_worse_leg_counts():
    """A left leg with no knee extensor: its knee is out of reach, in its own stance (its
    stride starts half a cycle after the right's: read in the right's phase the stance share
    would be the smaller), the right leg is within reach, and the run's reach is the left's."""
    plant = make_plant("biped",
                       subject=dataclasses.replace(default_subject(), fes_strength=0.7))
    sc = scenarios.plant_scenario("fixed", plant, 0)[0]
    assert set(reach.reach_metrics(plant, sc).values()) == {0.0}
    left = sc[1]
    knee = dataclasses.replace(left.nominal.knee, extensor_c=(0.0, 0.0, 0.0))
    weak = scenarios.LegScenarios((sc[0], dataclasses.replace(
        left, nominal=dataclasses.replace(left.nominal, knee=knee))))
    m = reach.reach_metrics(plant, weak)
    assert m["reach_out_pct_knee_right"] == 0.0 and m["reach_out_pct_hip_left"] == 0.0
    assert m["reach_out_pct_knee_left"] > targets.OUT_OF_REACH_PCT
    assert m["reach_out_pct_knee_stance_left"] > 3 * m["reach_out_pct_knee_swing_left"]
    for k in ("reach_out_pct_knee", "reach_out_pct_knee_stance", "reach_out_pct_knee_swing"):
        assert m[k] == m[f"{k}_left"]
    assert targets.out_of_reach(m)
