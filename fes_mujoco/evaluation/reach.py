"""SPEC 9 (2026-12-20), reach: how much of the reference this patient's muscles can produce at
all, whatever the controller does.

At every sample of the reference's stride grid (the inverse-dynamics torques the scenario
computed once, ``Scenario.reference_torques``) and in every stride of the run, the active
torque the joint needs (inverse dynamics plus passive resistance, less the scenario's push at
the hip) is compared with what its flexor and extensor give at full activation at the
reference's angle and velocity, with the muscle parameters the scenario sets at that time
(time_varying, fatigue). ``reach_out_pct_<joint>`` is the share of those samples, %, where the
need lies outside [-extensor, flexor]: there no stimulation tracks the reference exactly (the
disturbance rule's reach, SPEC 8, over the whole run). When a patient counts as "out of
reach" is a rule: ``evaluation.targets.OUT_OF_REACH_PCT``.

Vectorised over the samples: ``patient.muscles.full_activation_capacity`` is the array twin
of the scalar model SPEC 8's rule uses (``sim.scenarios._capacity``,
``patient.muscles.passive_resistance``), held equal to it by tests/test_reach.py, as are the
shares to ``sim.scenarios.demand_along_run``'s (validate's capacity notes); a 25-stride run
costs under 10 ms (the scalar loop: about 0.5 s).
"""

from __future__ import annotations

import numpy as np

from fes_mujoco.patient.muscles import (
    JOINTS,
    full_activation_capacity,
    parameter_row,
    row_joint_blocks,
)


def reach_samples(plant, scenario) -> tuple[np.ndarray, np.ndarray]:
    """(phase (m,) in [0, 1), out (m, 2) bool (knee, hip)): every sample of the reference's
    stride grid in every stride the scenario covers (up to its last control step), and
    whether the joint's need lies outside its muscles' reach there."""
    idx, tau = scenario.reference_torques
    idx = np.asarray(idx)
    r, h = plant.ref, plant.dt
    dt_c = plant.n_substeps * h
    n = len(scenario.external)
    stride = r.stride_steps * h
    strides = int(np.ceil(n * dt_c / stride - 1e-9))
    t = (np.arange(strides)[:, None] * stride + idx[None, :] * h).ravel()
    keep = t < n * dt_c - 1e-12
    t = t[keep]
    k = np.tile(idx, strides)[keep]
    tau = np.tile(np.asarray(tau), (strides, 1))[keep]
    step = np.minimum((t / dt_c + 1e-9).astype(int), n - 1)
    if scenario.muscle_rows is None:
        rows, step = np.asarray(parameter_row(scenario.nominal, h))[None, :], np.zeros(
            len(t), dtype=int)
    else:
        rows = np.asarray(scenario.muscle_rows)
    push = np.zeros(len(t))
    for start, end, sign in scenario.windows:
        push += np.where((t >= start) & (t < end), sign * scenario.disturbance_nm, 0.0)
    top = int(idx.max()) + 1
    r.ensure(top)
    out = np.zeros((len(t), 2), dtype=bool)
    for j, joint in enumerate(JOINTS):
        x = r.field(joint)[:top][k]
        xd = r.field(joint + "_d")[:top][k]
        flexor, extensor, passive = full_activation_capacity(*row_joint_blocks(rows, j, step),
                                                              x, xd)
        need = tau[:, j] + passive - (push if j == 1 else 0.0)
        out[:, j] = (need > flexor) | (need < -extensor)
    phase = (t % stride) / stride
    phase0 = getattr(plant, "phase0", 0.0)  # a leg of several: its own stride's phase at t = 0
    if phase0:
        phase = (phase + phase0) % 1.0
    return phase, out


def reach_metrics(plant, scenario) -> dict:
    """``reach_out_pct_<joint>``: the share of the run's reference, %, outside the patient's
    reach (``reach_samples``); ``reach_out_pct_<joint>_stance`` and ``_swing``: the same
    share of the reference's stance (before its toe off, ``template.toe_off_phase``) and of
    its swing (nan where the run has no sample of that phase). On a plant of several legs
    (``LegScenarios``): each leg's own (its reference, its scenario, its stride phase) with
    ``_<leg>`` appended, and without the suffix the worse leg's, since the patient is out of
    reach where either leg is."""
    if getattr(plant, "legs", 1) > 1:
        per_leg = [reach_metrics(view, leg_scenario)
                   for view, leg_scenario in zip(plant.leg_views(), scenario, strict=True)]
        result = {f"{k}_{leg}": v for leg, m in zip(plant.leg_names, per_leg, strict=True)
                  for k, v in m.items()}
        for k in per_leg[0]:
            values = [m[k] for m in per_leg if not np.isnan(m[k])]
            result[k] = max(values) if values else float("nan")
        return result
    phase, out = reach_samples(plant, scenario)
    stance = phase < plant.template.toe_off_phase
    result = {}
    for j, joint in enumerate(JOINTS):
        for suffix, sel in (("", slice(None)), ("_stance", stance), ("_swing", ~stance)):
            o = out[sel, j]
            result[f"reach_out_pct_{joint}{suffix}"] = float(100.0 * o.mean()) if len(o) else (
                float("nan"))
    return result
