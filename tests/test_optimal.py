"""SPEC 7: the optimal-control baseline (CasADi + IPOPT) on short horizons."""

from __future__ import annotations

import numpy as np
import pytest

from fes_mujoco.patient import dynamics as eq25
from fes_mujoco.patient.muscles import activation_rate, joint_torques
from fes_mujoco.sim.closed_loop import run_closed_loop
from fes_mujoco.sim.optimal_setup import leg_model, ocp_inputs, solve_cached
from fes_mujoco.sim.plants import make_plant
from fes_mujoco_controllers.optimal import dynamics, solve

HORIZON = 0.4  # s


@pytest.fixture(scope="module")
def plant():
    return make_plant("replayed_grf")


@pytest.fixture(scope="module")
def solutions(plant):
    model, inputs = leg_model(plant), ocp_inputs(plant, HORIZON)
    return inputs, solve(model, inputs, 0.0), solve(model, inputs, 0.01)


def test_casadi_dynamics_equal_the_plant_model(plant):
    f = dynamics(leg_model(plant))
    rng = np.random.default_rng(0)
    g, p = plant.geometry, plant.muscles.params
    for _ in range(50):
        q, qd = rng.uniform(-0.5, 1.2, 2), rng.uniform(-5, 5, 2)
        act, stim = rng.uniform(0, 1, 4), rng.uniform(0, 1, 4)
        hip_acc, force = rng.normal(0, 3, 2), rng.normal(0, 300, 2)
        point = (rng.normal(0, 0.2), -0.9)
        tau = joint_torques(p, tuple(act), tuple(q), tuple(qd))
        qdd = eq25.accelerations(g, q, qd, tau, hip_acc, force, point)
        got = np.asarray(f(np.r_[q, qd, act], stim, np.r_[hip_acc, force, point])).ravel()
        np.testing.assert_allclose(got[2:4], qdd, rtol=1e-9, atol=1e-9)
        rates = [activation_rate(s, a, p.tau_act, p.tau_deact) for s, a in zip(stim, act,
                                                                                strict=True)]
        # the optimiser blends the rise/fall switch over 1e-3: exact away from u = a
        away = np.abs(stim - act) > 0.02
        np.testing.assert_allclose(got[4:][away], np.array(rates)[away], rtol=1e-9)


@pytest.mark.slow
def test_solution_satisfies_dynamics_and_tracks(solutions):
    inputs, sol, _ = solutions
    assert sol.status == "solved"
    # continuity of the shooting intervals with the played (exact-split) command
    assert sol.defect < 1e-6
    err = np.degrees(np.abs(sol.x[1:, :2] - inputs.q_ref[1:]))
    assert err.mean() < 0.01 and err.max() < 0.1  # degrees, on the model it was solved for
    assert np.all(np.abs(sol.u) <= 1 + 1e-9)


@pytest.mark.slow
def test_threaded_intervals_give_the_same_solution_to_the_bit(plant, solutions):
    # the solution is path dependent (a looser first stage ends 0.5 away in u on the paper's
    # horizon), so only a solve whose iterates are the same floats may stand in for it
    inputs, serial, _ = solutions
    threaded = solve(leg_model(plant), inputs, 0.0, threads=2)
    np.testing.assert_array_equal(threaded.u, serial.u)
    np.testing.assert_array_equal(threaded.x, serial.x)
    assert threaded.iterations == serial.iterations


@pytest.mark.slow
def test_larger_lambda_trades_tracking_for_activation(solutions):
    _, lam0, lam1 = solutions
    assert lam1.status == "solved"
    assert lam1.activation_cost < 0.9 * lam0.activation_cost
    assert lam1.tracking_cost > 10 * lam0.tracking_cost


@pytest.mark.slow
def test_open_loop_playback_reproduces_the_optimiser(plant, solutions, tmp_path, monkeypatch):
    from fes_mujoco_controllers.optimal import OpenLoop

    inputs, sol, _ = solutions
    oracle = make_plant("analytic")
    trace = run_closed_loop(oracle, OpenLoop(sol.u, inputs.dt), duration=HORIZON)
    nodes = np.arange(0, len(trace.t), int(round(inputs.dt / oracle.config.control_dt)))
    diff = np.degrees(np.abs(trace.q[nodes] - sol.x[: len(nodes), :2]))
    # the optimiser steps the model as the plant does, with the command the plant gets: what
    # is left is the solver's tolerance (about 1e-8 deg here)
    assert diff.max() < 1e-5, diff.max()


@pytest.mark.slow
def test_solutions_are_cached(plant, tmp_path, monkeypatch):
    monkeypatch.setenv("FES_MUJOCO_CACHE", str(tmp_path))
    a, cached_a, path = solve_cached(plant, 0.1, 0.0)
    b, cached_b, _ = solve_cached(plant, 0.1, 0.0)
    assert (cached_a, cached_b) == (False, True) and path.exists()
    np.testing.assert_array_equal(a.u, b.u)
    _, cached_c, _ = solve_cached(plant, 0.1, 0.0, resolve=True)
    assert cached_c is False
