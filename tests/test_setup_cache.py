"""Per-process caches of a run's setup (issue 25) give what computing afresh gives, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fes_mujoco.gait.template import load_template
from fes_mujoco.patient.population import sample_patients
from fes_mujoco.sim import scenarios
from fes_mujoco.sim.plants import make_plant
from fes_mujoco.studies.runner import RunSpec, execute


def _fresh_peak(plant) -> tuple[float, float]:
    _, tau = scenarios.reference_torques(plant, geometry=plant.geometry)  # never cached
    top = np.abs(tau).max(axis=0)
    return float(top[0]), float(top[1])


def test_peak_reference_torques_cached_per_body_equal_afresh(monkeypatch):
    monkeypatch.setattr(scenarios, "_SETUP", {})
    template = load_template()
    a, b = (p.subject for p in sample_patients(2, 7))
    first = scenarios.peak_reference_torques(make_plant("replayed_grf", a, template))
    other = scenarios.peak_reference_torques(make_plant("replayed_grf", b, template))
    assert first != other and len(scenarios._SETUP) == 2  # two bodies, two entries
    again = make_plant("replayed_grf", a, template)  # a new plant of the first body: a hit
    assert scenarios.peak_reference_torques(again) == first == _fresh_peak(again)
    assert len(scenarios._SETUP) == 2
    contact = make_plant("contact", a, template)  # its own reference (the calibrated foot)
    assert scenarios.peak_reference_torques(contact) == _fresh_peak(contact)
    # a body that differs only in a segment's mass (the orthosis) has its own entry
    heavier = dataclasses.replace(a, orthosis_mass_kg=a.orthosis_mass_kg + 1.0)
    braced = make_plant("replayed_grf", heavier, template)
    assert scenarios.peak_reference_torques(braced) == _fresh_peak(braced) != first


def test_a_leg_whose_load_comes_from_the_body_has_its_own_entry(monkeypatch):
    """The biped's legs (``body_loads``) put the body's load in the inverse dynamics in place
    of the recorded GRF: same segments and reference, other torques, another entry (a run of
    the biped after a one-leg run of the same body got the one-leg torques before)."""
    from fes_mujoco.sim.plants import LegView

    monkeypatch.setattr(scenarios, "_SETUP", {})
    one = make_plant("replayed_grf")
    right = LegView(make_plant("biped"), 0)
    assert right.body_loads and right.geometry == one.geometry
    first = scenarios.peak_reference_torques(one)
    assert scenarios.peak_reference_torques(right) == _fresh_peak(right) != first
    assert scenarios.peak_reference_torques(one) == first and len(scenarios._SETUP) == 2


def test_peak_cache_keeps_its_size(monkeypatch):
    monkeypatch.setattr(scenarios, "_SETUP", {})
    monkeypatch.setattr(scenarios, "SETUP_CACHE", 2)
    template = load_template()
    for p in sample_patients(3, 1):
        scenarios.peak_reference_torques(make_plant("replayed_grf", p.subject, template))
    assert len(scenarios._SETUP) == 2


def test_a_run_with_the_caches_warm_equals_one_with_them_cold(monkeypatch):
    spec = RunSpec(scenario="disturbance", strides=1)
    monkeypatch.setattr(scenarios, "_SETUP", {})
    cold = execute(spec).result
    # one body: its reference torques and window demands (the companion shares the scenario)
    assert sorted(what for what, _ in scenarios._SETUP) == ["torques", "window_demands"]
    warm = execute(spec).result
    for r in (cold, warm):
        r.pop("timing")
    assert cold == warm


def test_window_demands_cached_equal_afresh_and_are_the_callers_to_change(monkeypatch):
    monkeypatch.setattr(scenarios, "_SETUP", {})
    template = load_template()
    a, b = (p.subject for p in sample_patients(2, 3))
    fresh = scenarios.window_demands(make_plant("replayed_grf", a, template))
    scenarios.window_demands(make_plant("replayed_grf", b, template))
    fresh[0].need[:] = 0.0  # a caller's change stays its own
    again = scenarios.window_demands(make_plant("replayed_grf", a, template))  # a hit
    monkeypatch.setattr(scenarios, "_SETUP", {})
    afresh = scenarios.window_demands(make_plant("replayed_grf", a, template))
    assert len(again) == len(afresh) == 2
    for x, y in zip(again, afresh, strict=True):
        assert x.sign == y.sign
        for name in ("need", "flexor", "extensor"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
    assert np.any(again[0].need != 0.0)


def _reach_one_by_one(w, share=scenarios.DISTURBANCE_REACH_SHARE) -> float:
    """WindowDemand.reach_limit as it was: each candidate push in turn, largest first."""
    upper = np.where(w.sign < 0, w.flexor - w.need, w.need + w.extensor)
    ends = np.concatenate([[0.0], upper])
    for m in np.sort(ends[ends >= 0.0])[::-1]:
        if w.out_of_reach(float(m)) <= share:
            return float(m)
    return 0.0


def test_reach_limit_in_blocks_equals_the_one_by_one_scan(monkeypatch):
    template = load_template()
    windows = [w for p in sample_patients(4, 11)
               for w in scenarios.window_demands(make_plant("replayed_grf", p.subject, template))]
    rng = np.random.default_rng(5)
    for _ in range(20):  # and windows that no push, or every push, leaves out of reach
        n = int(rng.integers(1, 300))
        windows.append(scenarios.WindowDemand(float(rng.choice([-1.0, 1.0])),
                                              rng.normal(0, 40, n), rng.uniform(-5, 60, n),
                                              rng.uniform(-5, 60, n)))
    monkeypatch.setattr(scenarios, "REACH_BLOCK", 7)  # many blocks, a ragged last one
    for w in windows:
        for share in (0.0, 0.1, 0.5):
            assert w.reach_limit(share) == _reach_one_by_one(w, share)


def _one_by_one(plant, ks, geometry=None) -> np.ndarray:
    return np.array([scenarios.inverse_dynamics(plant, int(k), geometry) for k in ks]
                    ).reshape(len(ks), 2)


def test_inverse_dynamics_at_once_is_the_scalar_one_bit_for_bit():
    """The vectorised inverse dynamics over a stride (``inverse_dynamics_at``) gives the
    scalar ``inverse_dynamics``' floats exactly: on many bodies, on the contact plant's own
    reference, on the biped's legs (loads from the body) and on a nominal model's segments."""
    from fes_mujoco.sim.nominal import _nominal
    from fes_mujoco.sim.plants import LegView

    template = load_template()
    plants = [make_plant("replayed_grf", p.subject, template) for p in sample_patients(25, 2)]
    plants.append(make_plant("contact", sample_patients(1, 4)[0].subject, template))
    biped = make_plant("biped")
    plants += [LegView(biped, 0), LegView(biped, 1)]
    for plant in plants:
        n = plant.ref.stride_steps
        ks = np.arange(0, n, 3)
        fast = scenarios.inverse_dynamics_at(plant, ks)
        assert fast.view(np.int64).tolist() == _one_by_one(plant, ks).view(np.int64).tolist()
        geometry = _nominal(plant)[1]
        fast = scenarios.inverse_dynamics_at(plant, ks, geometry)
        assert (fast.view(np.int64).tolist()
                == _one_by_one(plant, ks, geometry).view(np.int64).tolist())


def test_input_gain_prior_at_once_is_the_one_by_one_sum_bit_for_bit():
    """``nominal.input_gain_prior`` solves its samples at once: the sum of the one-by-one
    solves, in order, exactly (many bodies, and the contact plant's own reference)."""
    from fes_mujoco.patient import dynamics
    from fes_mujoco.sim import nominal

    def one_by_one(plant, samples=100):
        _, geometry, p = nominal._nominal(plant)
        ref, n = nominal._stride(plant)
        g = np.zeros((2, 2))
        idx = np.linspace(0, n - 1, samples).astype(int)
        for k in idx:
            qk, qh = ref.knee[k], ref.hip[k]
            g += np.linalg.solve(dynamics.mass_matrix(geometry, (qk, qh)),
                                 nominal._strength(p, qk, qh))
        return g / len(idx)

    template = load_template()
    plants = [make_plant("replayed_grf", p.subject, template) for p in sample_patients(40, 6)]
    plants.append(make_plant("contact", sample_patients(1, 4)[0].subject, template))
    for plant in plants:
        for samples in (100, 7):
            assert (nominal.input_gain_prior(plant, samples).tobytes()
                    == one_by_one(plant, samples).tobytes())


def test_control_times_at_once_are_the_one_by_one_times():
    template = load_template()
    for plant in (make_plant("replayed_grf", None, template), make_plant("contact")):
        n = 13000
        at_once = scenarios.control_times(plant, n)
        one_by_one = np.array([(i * plant.n_substeps) * plant.dt for i in range(n)])
        assert at_once.dtype == np.float64 and at_once.tobytes() == one_by_one.tobytes()


def test_warm_up_compiles_once_per_plant_class_and_kernels(monkeypatch):
    """``closed_loop.warm_up`` steps a scratch copy once per process for each plant class and
    kernel kinds; a later run of the same kind is not warmed again (its result is the same:
    warm_up changes nothing)."""
    from fes_mujoco.sim import closed_loop
    from fes_mujoco.sim.compiled import functions

    if not functions().compiled:
        pytest.skip("nothing to compile (FES_MUJOCO_JIT=0 or no numba)")
    monkeypatch.setattr(closed_loop, "_WARM", set())
    spec = RunSpec(strides=1, convergence=False)
    cold = execute(spec).result
    assert len(closed_loop._WARM) == 1
    built = []
    real = type(make_plant("replayed_grf")).loop_arrays

    def counting(self, *args, **kwargs):
        built.append(kwargs.get("data") is not None)  # warm_up's scratch data
        return real(self, *args, **kwargs)

    monkeypatch.setattr(type(make_plant("replayed_grf")), "loop_arrays", counting)
    warm = execute(spec).result
    assert built == [False]  # the run's own arrays only
    for r in (cold, warm):
        r.pop("timing")
    assert cold == warm


def test_a_compiled_cohort_run_converts_no_reference_field_to_a_list():
    """The reference's lists are made when something reads a field one by one
    (``ReferenceTable.__getattr__``); a compiled run's setup, loop and scoring read the
    matrix (``values`` for one index), so none is made, and a list made later holds the
    matrix's floats."""
    from fes_mujoco.gait.reference import FIELDS

    run = execute(RunSpec(strides=1, convergence=False), sample_patients(1, 9)[0].subject,
                  load_template())
    r = run.plant.ref
    assert run.trace.loop == "compiled"
    assert [f for f in FIELDS if f in vars(r)] == []
    m = r.matrix()
    for i, name in enumerate(FIELDS):
        assert getattr(r, name) == m[i].tolist() and len(getattr(r, name)) == r.n
    r.ensure(r.n)  # a list read already grows with the table
    assert r.knee == r.matrix()[0].tolist() and len(r.knee) == r.n


def test_reference_partition_extremes_are_pythons_min_and_max():
    from fes_mujoco.sim import nominal

    rows = [np.array([0.3, -0.0, 0.0, 0.5]), np.array([0.0, -0.0, 1.0]),
            np.array([2.0, np.nan, -1.0]), np.array([np.nan, 1.0]), np.array([-2.5, 3.25])]
    for row in rows:
        for pick in (min, max):
            got, want = nominal._extreme(pick, row), pick(row.tolist())
            assert repr(got) == repr(want)


def test_input_digests_read_once_while_the_file_stays_the_same(tmp_path, monkeypatch):
    from fes_mujoco.evaluation import results
    from fes_mujoco.files import sha256_file

    monkeypatch.setattr(results, "_DIGESTS", {})
    reads = []

    def counted(path):
        reads.append(path)
        return sha256_file(path)

    monkeypatch.setattr(results, "sha256_file", counted)
    f = tmp_path / "subject.toml"
    f.write_text("mass_kg = 70\n")
    first = results.input_files(f)["subject"][0]["sha256"]
    assert f in reads
    once = len(reads)  # the subject and the files every provenance names, each read once
    assert first == sha256_file(f) and results.input_files(f)["subject"][0]["sha256"] == first
    assert len(reads) == once  # the second call read none of them again
    f.write_text("mass_kg = 71.5\n")  # another size: read again
    assert results.input_files(f)["subject"][0]["sha256"] == sha256_file(f) != first


def test_stance_priors_at_once_are_the_one_by_one_ones_bit_for_bit():
    """``nominal.stance_gain_prior`` and ``stance_load`` (and the body's loads under them,
    ``scenarios.body_loads``) at once give the one-by-one loops' floats exactly: contact
    plants of several bodies, and the biped's legs (loads from the body)."""
    from fes_mujoco.gait.readers import STANCE_THRESHOLD_N
    from fes_mujoco.sim import nominal
    from fes_mujoco.sim.plants import LegView

    def gain(plant, samples=100):
        nom, geometry, p = nominal._nominal(plant)
        ref, n = nominal._stride(plant)
        g, count = np.zeros((2, 2)), 0
        for k in np.linspace(0, n - 1, samples).astype(int):
            (_, fz), (cop, _) = scenarios.reference_load(plant, int(k), geometry)
            if fz < STANCE_THRESHOLD_N:
                continue
            qk, qh = ref.knee[k], ref.hip[k]
            ankle_z = -geometry.thigh_length * np.cos(qh) - geometry.shank_length * np.cos(
                qh - qk)
            g += nominal.closed_chain_gain(geometry, nom.mass_kg, (qk, qh),
                                           (cop, ankle_z - geometry.ankle_height),
                                           nominal._strength(p, qk, qh))
            count += 1
        return g / count

    def load(plant):
        ref, n = nominal._stride(plant)
        geometry = nominal._nominal(plant)[1]
        fz = ([scenarios.reference_load(plant, k, geometry)[0][1] for k in range(n)]
              if plant.body_loads else ref.grf_z[:n])
        return float(np.mean([f for f in fz if f >= STANCE_THRESHOLD_N])) / \
            plant.subject.weight_n

    template = load_template()
    plants = [make_plant("contact", p.subject, template) for p in sample_patients(4, 8)]
    biped = make_plant("biped")
    plants += [LegView(biped, 0), LegView(biped, 1)]
    for plant in plants:
        assert nominal.stance_gain_prior(plant).tobytes() == gain(plant).tobytes()
        assert repr(nominal.stance_load(plant)) == repr(load(plant))
        if plant.body_loads:
            ks = np.arange(0, plant.ref.stride_steps, 7)
            force, point = scenarios.body_loads(plant, ks)
            one = [scenarios.body_load(plant, int(k)) for k in ks]
            assert repr(force.tolist()) == repr([list(f) for f, _ in one])
            assert repr(point.tolist()) == repr([list(c) for _, c in one])


def test_band_counts_are_the_full_comparisons():
    """``calibration.band_counts`` (the level-pitch search's counts from the sorted samples)
    equals counting over the whole (centres x samples) comparison, ties and edges too."""
    from fes_mujoco.gait.calibration import FLAT_RAD, LEVEL_STEP_RAD, band_counts

    rng = np.random.default_rng(3)
    cases = [rng.normal(0.0, 0.2, 1500), np.round(rng.normal(0.0, 0.1, 800), 3),
             np.repeat(rng.uniform(-0.3, 0.3, 40), 25), np.array([0.1]),
             np.array([0.0, FLAT_RAD, -FLAT_RAD, 2 * FLAT_RAD, np.nextafter(FLAT_RAD, 1.0)])]
    for p in cases:
        centres = np.arange(p.min(), p.max() + LEVEL_STEP_RAD, LEVEL_STEP_RAD)
        centres = np.concatenate([centres, p[:50], p[:50] + FLAT_RAD, p[:50] - FLAT_RAD])
        full = (np.abs(p[None, :] - centres[:, None]) <= FLAT_RAD).sum(axis=1)
        assert band_counts(p, centres, FLAT_RAD).tolist() == full.tolist()
    with_nan = np.array([0.1, np.nan, 0.12])
    assert band_counts(with_nan, np.array([0.1, 0.11]), 0.05).tolist() == [2, 2]


def test_required_activation_and_feedforward_at_once_are_the_scalar_ones():
    """The nominal model's required activation over a stride and its feed-forward's table
    (``along``'s ``many``, what the PID's kernel tabulates) at once equal the scalar loops'
    floats exactly, on several bodies and on the nominal model's segments and muscles."""
    from fes_mujoco.patient.muscles import passive_resistance
    from fes_mujoco.sim import nominal

    def one_by_one(plant, geometry=None, params=None):
        idx, tau = scenarios.reference_torques(plant, 5, geometry)
        p, r = params or plant.muscles.params, plant.ref
        out = np.zeros((len(idx), 4))
        for row, k in enumerate(idx):
            for j, (jm, x, xd) in enumerate(((p.knee, r.knee[k], r.knee_d[k]),
                                             (p.hip, r.hip[k], r.hip_d[k]))):
                active = tau[row, j] + passive_resistance(jm, x, xd)
                flexor, extensor = scenarios._capacity(jm, x, xd)
                cap, col = (flexor, 2 * j) if active >= 0 else (extensor, 2 * j + 1)
                out[row, col] = abs(active) / cap if cap > 0 else np.inf
        return out

    template = load_template()
    for person in sample_patients(8, 21):
        plant = make_plant("replayed_grf", person.subject, template)
        assert (scenarios.required_activation(plant).tobytes()
                == one_by_one(plant).tobytes())
        _, geometry, params = nominal._nominal(plant)
        assert (scenarios.required_activation(plant, geometry, params).tobytes()
                == one_by_one(plant, geometry, params).tobytes())
        model = nominal.nominal_model(plant)
        times = (np.arange(7000) * plant.n_substeps * plant.dt).tolist() + [0.0, 1e-9, 2.6]
        for f in (model.feedforward, model.torque):
            at_once = f.many(times)
            assert at_once.tobytes() == np.array([f(t) for t in times]).tobytes()


def test_afsmc_reset_keeps_its_packed_arrays_and_starts_its_state_afresh():
    """A reset with the same partition and configuration keeps the packed parameters and
    skips the kernel's warm call; the state is new, and the steps after it are those of a
    fresh controller."""
    from fes_mujoco.sim.controller_registry import make_controller

    plant = make_plant("replayed_grf")
    fresh, reused = make_controller("afsmc", plant), make_controller("afsmc", plant)
    p = getattr(reused, "_p", None)
    x, ref = (0.1, 0.0, 0.2, 0.0), ((0.12, 0.21), (0.0, 0.0), (0.0, 0.0))
    for i in range(5):
        reused.step(0.001 * i, x, ref)
    reused.reset()
    assert getattr(reused, "_p", None) is p  # kept (None without the compiled step)
    for i in range(5):
        assert fresh.step(0.001 * i, x, ref) == reused.step(0.001 * i, x, ref)
    assert reused.state.theta_g.tobytes() == fresh.state.theta_g.tobytes()
