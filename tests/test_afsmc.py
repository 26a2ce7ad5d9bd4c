"""AFSMC building blocks (SPEC 6): fuzzy basis, regularised inverse, step contract."""

from __future__ import annotations

import numpy as np
import pytest

from fes_mujoco.patient.muscles import split_stimulation
from fes_mujoco_controllers.afsmc import (
    Afsmc,
    AfsmcConfig,
    regularised_inverse,
    stimulator_output,
)
from fes_mujoco_controllers.fuzzy import FuzzyBasis, FuzzyPartition

PART = FuzzyPartition.uniform([0.0, -8.0, -0.4, -4.0], [1.3, 8.0, 0.5, 4.0], n=3)


def test_basis_non_negative_sums_to_one_everywhere():
    basis = FuzzyBasis(PART)
    rng = np.random.default_rng(0)
    for scale in (1.0, 10.0, 1e3, 1e6):
        for _ in range(200):
            psi = basis(rng.normal(0, scale, 4))
            assert psi.shape == (81,)
            assert np.all(psi >= 0) and np.all(np.isfinite(psi))
            assert psi.sum() == pytest.approx(1.0, abs=1e-12)


def test_basis_peaks_at_a_rule_centre():
    basis = FuzzyBasis(PART)
    x = [PART.centres[j][1] for j in range(4)]  # the middle rule, index 40
    assert basis(x).argmax() == 40


@pytest.mark.parametrize("g", [np.zeros((2, 2)), np.array([[0.1, 0.1], [0.1, 0.1]]),
                               np.array([[3.0, 0.0], [0.0, 0.0]]), np.array([[2.0, 1.0],
                                                                             [0.5, 4.0]])])
def test_regularised_inverse_finite_and_correct(g):
    eps0 = 0.1
    ginv, a0 = regularised_inverse(g, eps0)
    u, sig, vt = np.linalg.svd(g)
    expected = vt.T @ np.diag(sig / (eps0 + sig ** 2)) @ u.T
    assert np.all(np.isfinite(ginv)) and np.allclose(ginv, expected, atol=1e-12)
    # identity of appendix A: G G^T (eps0 I + G G^T)^-1 = I - eps0 (eps0 I + G G^T)^-1
    assert np.allclose(g @ ginv, np.eye(2) - a0, atol=1e-12)


def test_zero_g_gives_zero_equivalent_control():
    ctrl = Afsmc(PART, AfsmcConfig(theta0=0.0))
    u = ctrl.step(0.0, [0.1, 0.0, 0.1, 0.0], ((0.2, 0.2), (0.0, 0.0), (0.0, 0.0)))
    assert np.all(np.asarray(ctrl.state.u_eq) == 0.0) and np.all(np.isfinite(u))


def test_output_bounded_and_reset_restores():
    ctrl = Afsmc(PART)
    rng = np.random.default_rng(1)
    first = [ctrl.step(0.001 * i, rng.normal(0, 1, 4), rng.normal(0, 1, (3, 2)))
             for i in range(50)]
    assert all(np.all(np.abs(u) <= 1.0) for u in first)
    ctrl.reset()
    rng = np.random.default_rng(1)
    again = [ctrl.step(0.001 * i, rng.normal(0, 1, 4), rng.normal(0, 1, (3, 2)))
             for i in range(50)]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_box_allocation_is_the_constrained_least_squares():
    """The box command minimises (u - r)' H (u - r) over [-1, 1]², H = G' G + eps0 I: no point
    of a fine grid of the box does better."""
    from fes_mujoco_controllers.afsmc import box_allocation

    rng = np.random.default_rng(4)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 401), np.linspace(-1, 1, 401)), -1)
    grid = grid.reshape(-1, 2)
    for _ in range(50):
        g = rng.normal(0, 300, (2, 2))
        r = rng.normal(0, 3, 2)
        r[0] = 1.5 if abs(r[0]) <= 1 and abs(r[1]) <= 1 else r[0]
        h = g.T @ g + 0.1 * np.eye(2)
        u = np.array(box_allocation(*g.ravel(), *r, 0.1))
        assert np.all(np.abs(u) <= 1.0)
        d = grid - r
        best = np.min(np.einsum("ni,ij,nj->n", d, h, d))
        assert (u - r) @ h @ (u - r) <= best * (1 + 1e-9) + 1e-9


def test_split_never_both_each_in_unit_interval():
    for u in np.linspace(-3, 3, 6001):
        fl, ex = split_stimulation(float(u))
        assert 0.0 <= fl <= 1.0 and 0.0 <= ex <= 1.0 and fl * ex == 0.0


@pytest.mark.parametrize("field, value", [("eta_f", 0.0), ("eps0", -1.0), ("k1", -5.0),
                                          ("boundary_layer", 0.0)])
def test_gains_out_of_range(field, value):
    with pytest.raises(ValueError, match=field):
        AfsmcConfig(**{field: value})


def test_compiled_basis_equals_reference():
    """The compiled step's basis (per-input normalised memberships, multiplied) is the
    reference's over all rules."""
    ctrl = Afsmc(PART)
    if ctrl._kernel is None:
        pytest.skip(f"no compiled step here ({ctrl.step_kind})")
    basis = FuzzyBasis(PART)
    rng = np.random.default_rng(5)
    # far out (1e4) the reference's all-rule logs reach 1e8 and cancel to about 1e-11
    for scale, atol in ((0.1, 1e-15), (1.0, 1e-15), (30.0, 1e-15), (1e4, 1e-9)):
        for _ in range(100):
            x = rng.normal(0, scale, 4)
            ctrl.step(0.0, x, ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
            np.testing.assert_allclose(ctrl._psi, basis(x), rtol=1e-12, atol=atol)


_TUNED = {"boundary_layer": 2.0, "lead_s": 0.05, "g_prior": ((400.0, 200.0), (150.0, 100.0)),
          "eta_f": 3e5, "ebar_f": 1.0, "ebar_g": 0.5}


@pytest.mark.parametrize("options", [
    {}, {**_TUNED, "antiwindup": "freeze"}, {**_TUNED, "antiwindup": "augmented"},
    {**_TUNED, "allocation": "reallocate"},
    {**_TUNED, "allocation": "reallocate", "antiwindup": "augmented"},
    {**_TUNED, "allocation": "box"}, {**_TUNED, "allocation": "box", "antiwindup": "augmented"},
    {**_TUNED, "allocation": "box", "antiwindup": "augmented", "lead_filter_s": 0.01,
     "corrective_layer": True},
    {**_TUNED, "allocation": "box", "antiwindup": "augmented", "stim_rate_limit": 60.0,
     "stim_ramp_from": 0.5, "stim_min_burst_s": 0.021},
    {**_TUNED, "antiwindup": "freeze", "stim_rate_limit": 45.0},
    {**_TUNED, "antiwindup": "augmented", "stim_min_burst_s": 0.01}])
def test_compiled_step_equals_reference_step(options):
    """The compiled step equals the law as written, on random states that saturate the
    command often."""
    fast = Afsmc(PART, AfsmcConfig(**options))
    if fast._kernel is None:
        pytest.skip(f"no compiled step here ({fast.step_kind})")
    ref = Afsmc(PART, AfsmcConfig(**options), use_jit=False)
    rng = np.random.default_rng(2)
    saturated = 0
    for i in range(400):
        x = rng.normal(0, 0.5, 4)
        r = rng.normal(0, 0.5, (3, 2))
        a, b = fast.step(0.001 * i, x, r), ref.reference_step(0.001 * i, x, r)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fast.state.u_eq, ref.state.u_eq, rtol=1e-9, atol=1e-12)
        saturated += np.any(np.abs(np.add(ref.state.u_eq, ref.state.u_c)) > 1)
    assert saturated > 40  # the saturated branches are exercised
    np.testing.assert_allclose(fast.state.theta_f, ref.state.theta_f, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fast.state.theta_g, ref.state.theta_g, rtol=1e-9, atol=1e-9)


def _states_of_a_run(strides=3):
    """(x, ref) per control step of a real closed-loop run on replayed_grf, pushed at 80 N·m
    (beyond the muscles for part of each window, so the command saturates)."""
    from fes_mujoco.sim.closed_loop import run_closed_loop
    from fes_mujoco.sim.controller_registry import make_controller
    from fes_mujoco.sim.plants import make_plant
    from fes_mujoco.sim.scenarios import make_scenario

    plant = make_plant("replayed_grf")
    scenario, n = make_scenario("disturbance", plant, 0, strides, disturbance_nm=80.0)
    trace = run_closed_loop(plant, make_controller("afsmc", plant), n, scenario=scenario)
    assert np.mean(np.abs(trace.u) >= 1.0) > 0.05
    r, k = plant.ref, plant.n_substeps
    xs = [(a[0], b[0], a[1], b[1]) for a, b in zip(trace.q.tolist(), trace.qd.tolist(),
                                                    strict=True)]
    refs = [((r.knee[i * k], r.hip[i * k]), (r.knee_d[i * k], r.hip_d[i * k]),
             (r.knee_dd[i * k], r.hip_dd[i * k])) for i in range(len(xs))]
    return plant, xs, refs


def test_compiled_step_equals_reference_step_on_a_run():
    from fes_mujoco.sim.controller_registry import controller_config
    from fes_mujoco.sim.nominal import reference_partition
    from fes_mujoco_controllers import _jit

    if _jit.kernel() is None:
        pytest.skip(f"no compiled step here ({_jit.reason()}); the reference runs")
    plant, xs, refs = _states_of_a_run()
    for name in ("afsmc", "afsmc_paper"):
        cfg = controller_config(name, plant)
        part = reference_partition(plant)
        fast, ref = Afsmc(part, cfg), Afsmc(part, cfg, use_jit=False)
        assert fast._kernel is not None and ref._kernel is None
        for i, (x, r) in enumerate(zip(xs, refs, strict=True)):
            a, b = fast.step(0.001 * i, x, r), ref.step(0.001 * i, x, r)
            # theta's sums run in another order: 1e-12 of rounding per stride of saturation
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(fast.state.u_eq, ref.state.u_eq, rtol=1e-9,
                                       atol=1e-10)
        np.testing.assert_allclose(fast.state.theta_f, ref.state.theta_f, rtol=1e-9,
                                   atol=1e-9)
        np.testing.assert_allclose(fast.state.theta_g, ref.state.theta_g, rtol=1e-9,
                                   atol=1e-9)


def test_without_numba_the_reference_step_runs(run_python):
    code = ("import sys; sys.modules['numba'] = None; "
            "from fes_mujoco_controllers import _jit; "
            "from fes_mujoco_controllers.afsmc import Afsmc; "
            "from fes_mujoco_controllers.fuzzy import FuzzyPartition; "
            "a = Afsmc(FuzzyPartition.uniform([0, -1, 0, -1], [1, 1, 1, 1], 3)); "
            "u = a.step(0.0, (0.1, 0.0, 0.2, 0.0), ((0.2, 0.1), (0, 0), (0, 0))); "
            "assert _jit.kernel() is None and a._kernel is None and len(u) == 2; "
            "print(_jit.reason())")
    assert "numba not installed" in run_python(code)


def test_a_failing_compiled_step_falls_back_to_the_reference(monkeypatch):
    from fes_mujoco_controllers import _jit

    def broken(*args):
        raise RuntimeError("no")

    real = _jit.kernel()
    monkeypatch.setattr(_jit, "kernel", lambda: broken)
    ctrl = Afsmc(PART)
    assert ctrl._kernel is None and "compiled step failed" in ctrl.step_kind
    u = ctrl.step(0.0, (0.1, 0.0, 0.2, 0.0), ((0.2, 0.1), (0.0, 0.0), (0.0, 0.0)))
    assert len(u) == 2 and all(np.isfinite(u))
    monkeypatch.undo()  # the failure stayed with that controller: the next one compiles
    assert _jit.kernel() is real and (Afsmc(PART)._kernel is not None) == (real is not None)


@pytest.mark.parametrize("use_jit", [False, True])
def test_a_nan_inside_the_law_reaches_the_output(use_jit):
    """Clipping must not turn a NaN command into a bound: the loop has to see it and stop."""
    ctrl = Afsmc(PART, AfsmcConfig(lead_s=0.05), use_jit=use_jit)
    ctrl.state.theta_f[0, :] = np.nan
    u = ctrl.step(0.0, (0.1, 0.0, 0.2, 0.0), ((0.2, 0.1), (0.0, 0.0), (0.0, 0.0)))
    assert np.isnan(u[0])
    np.testing.assert_array_equal(np.isnan(ctrl.reference_step(
        0.0, (0.1, 0.0, 0.2, 0.0), ((0.2, 0.1), (0.0, 0.0), (0.0, 0.0))))[:1], [True])


def test_a_large_singular_g_hat_gives_a_finite_command():
    """eps0 I + G G^T is regular for any G; with G large and singular its determinant must not
    cancel to zero in floating point (it did: a division by zero in the ablation). The law in
    numpy and the compiled step give the same finite command."""
    config = AfsmcConfig(g_prior=((1e8, 1e8), (1e8, 1e8)))
    x, ref = (0.1, 0.0, 0.2, 0.0), ((0.2, 0.1), (0.0, 0.0), (0.0, 0.0))
    law = Afsmc(PART, config, use_jit=False)
    assert law.step_kind.startswith("reference")
    u_law = law.step(0.0, x, ref)
    assert np.all(np.isfinite(u_law)) and np.any(np.abs(u_law) > 1e-3)
    fast = Afsmc(PART, config)
    if fast._kernel is None:
        pytest.skip(f"no compiled step here ({fast.step_kind}); the law was checked")
    u = fast.step(0.0, x, ref)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(u, u_law, rtol=1e-9, atol=1e-12)




def test_corrective_layer_scales_u_c_by_s_over_phi():
    """Issue 24: inside the boundary layer the corrective control shrinks with ||s|| (eq 23
    as written does not); outside it, it is eq 23's; both paths."""
    cfg = {**_TUNED, "ebar_f": 0.0, "ebar_g": 0.0}
    for use_jit in (False, True):
        for scale in (0.01, 10.0):  # ||s|| well inside, and outside, phi = 2 rad/s
            x = np.array([0.3, 0.0, 0.1, 0.0])
            ref = ((0.3 + 0.02 * scale, 0.1), (0.0 + 0.5 * scale, -0.3 * scale), (0.0, 0.0))
            plain = Afsmc(PART, AfsmcConfig(**cfg), use_jit=use_jit)
            layered = Afsmc(PART, AfsmcConfig(**cfg, corrective_layer=True), use_jit=use_jit)
            plain.step(0.0, x, ref)
            layered.step(0.0, x, ref)
            s = np.asarray(plain.state.s)
            want = min(1.0, float(np.linalg.norm(s)) / 2.0)
            np.testing.assert_allclose(layered.state.u_c, want * np.asarray(plain.state.u_c),
                                       rtol=1e-12, atol=1e-15)
            assert (want < 1.0) == (scale < 1.0)


def test_lead_rate_limit_bounds_what_the_lead_adds():
    """Issue 24: with lead_rate_limit the lead adds at most lead_s x limit to the achievable
    command, however fast that command jumps; without it a jump is amplified lead_s / dt."""
    rng = np.random.default_rng(5)
    xs = rng.normal(0, 0.5, (60, 4))
    refs = rng.normal(0, 0.5, (60, 3, 2))
    for use_jit in (False, True):
        limited = Afsmc(PART, AfsmcConfig(**_TUNED, lead_rate_limit=4.0), use_jit=use_jit)
        free = Afsmc(PART, AfsmcConfig(**_TUNED), use_jit=use_jit)
        added, added_free = [], []
        for i in range(60):
            for ctrl, out in ((limited, added), (free, added_free)):
                u = np.asarray(ctrl.step(0.001 * i, xs[i], refs[i]))
                achievable = np.clip(np.add(ctrl.state.u_eq, ctrl.state.u_c), -1.0, 1.0)
                out.append(np.abs(u - achievable))
        assert np.max(added) <= 0.05 * 4.0 + 1e-12
        assert np.max(added_free) > 0.5  # random states: the raw lead saturates


def _delivered(targets, up, band, hold):
    out, last, since, full = [], None, 0.0, 0.0
    for u in targets:
        if last is None:
            last = u
        else:
            last, since, full = stimulator_output(u, last, since, full, up, band, hold)
        out.append(last)
    return np.array(out)


def test_stimulator_rise_rate_free_falls_and_band():
    """Issue 24: beyond the band the delivered command grows at most ``up`` per step and
    falls as asked (no minimum burst here); within the band it is delivered as asked."""
    up, band = 0.06, 0.5
    rng = np.random.default_rng(3)
    targets = rng.choice([-1.0, -0.7, -0.2, 0.0, 0.3, 0.5, 0.8, 1.0], size=4000)
    out = _delivered(targets, up, band, 0.0)
    excess = np.maximum(np.abs(out) - band, 0.0)
    same = np.sign(out[1:]) == np.sign(out[:-1])
    grow = np.where(same, excess[1:] - excess[:-1], excess[1:])
    assert grow.max() <= up + 1e-12 and grow.max() > up - 1e-12
    falls = np.abs(targets[1:]) <= np.abs(out[1:]) - 1e-12
    assert not falls.any()  # never above what is asked: falls and sign changes at once
    inside = np.abs(targets) <= band
    np.testing.assert_array_equal(out[inside], targets[inside])
    assert np.all(np.abs(out) <= 1.0)
    nan = stimulator_output(float("nan"), 0.3, 0.0, 0.0, up, band, 0.0)[0]
    assert nan != nan


def test_the_tuned_stimulator_delivers_no_full_scale_spike():
    """Issue 24: with afsmc's stimulator (sim.nominal.STIM_RAMP) no stimulation can rise
    above half scale, reach full scale and fall back below half within SPEC 13's 20 ms,
    whatever the law asks: full scale asked for each number of steps, then released, from
    several levels, and random commands; the same commands undelivered are spikes; a burst
    shorter than the minimum that never reached full scale falls at once."""
    from fes_mujoco.evaluation.emg import spike_events
    from fes_mujoco.patient.muscles import split_stimulations
    from fes_mujoco.sim.nominal import STIM_RAMP

    cfg = AfsmcConfig(**STIM_RAMP)
    up = cfg.stim_rate_limit * cfg.control_dt
    band, hold = cfg.stim_ramp_from, float(np.ceil(cfg.stim_min_burst_s / cfg.control_dt))
    dt = cfg.control_dt
    rng = np.random.default_rng(0)
    cases = [np.r_[np.full(5, start), np.full(k, 1.0), np.full(40, end)]
             for start in (0.0, 0.4, 0.5, -1.0) for k in range(1, 40) for end in (-1.0, 0.0, 0.49)]
    cases += [rng.choice([-1.0, 0.0, 0.5, 1.0], size=300) for _ in range(50)]
    raw = 0
    for targets in cases:
        t = dt * np.arange(len(targets))
        raw += len(spike_events(t, split_stimulations(np.column_stack([targets, -targets]))))
        out = np.column_stack([_delivered(targets, up, band, hold),
                               _delivered(-targets, up, band, hold)])
        assert spike_events(t, split_stimulations(out)) == []
    assert raw > 100
    short = _delivered(np.r_[0.0, np.full(3, 1.0), 0.0], up, band, hold)
    assert short[-1] == 0.0 and short[-2] < 0.99  # a kick that stayed below full: not held


def test_the_stimulator_on_the_compiled_and_reference_steps_removes_the_lead_s_spikes():
    """Issue 24: random states (the lead saturates the command back and forth) make spikes
    without the stimulator and none with it, on both steps."""
    from fes_mujoco.evaluation.emg import spike_events
    from fes_mujoco.patient.muscles import split_stimulations
    from fes_mujoco.sim.nominal import STIM_RAMP

    rng = np.random.default_rng(7)
    xs, refs = rng.normal(0, 0.3, (600, 4)), rng.normal(0, 0.3, (600, 3, 2))
    t = 0.001 * np.arange(600)
    for use_jit in (False, True):
        counts = []
        for options in ({}, STIM_RAMP):
            ctrl = Afsmc(PART, AfsmcConfig(**_TUNED, **options), use_jit=use_jit)
            u = np.array([ctrl.step(t[i], xs[i], refs[i]) for i in range(600)])
            counts.append(len(spike_events(t, split_stimulations(u))))
        assert counts[0] > 10 and counts[1] == 0, counts
