"""The result fields of SPEC 9's 2026-12-20 metrics in one call, for the runner: EMG timing
and stimulation spikes (``evaluation.emg``) from the trace, reach (``evaluation.reach``) from
the plant and scenario."""

from __future__ import annotations

import numpy as np

from fes_mujoco.evaluation.emg import emg_metrics
from fes_mujoco.evaluation.reach import reach_metrics
from fes_mujoco.evaluation.results import json_safe


def claim_metrics(trace, template, plant, scenario) -> dict:
    """``emg_jaccard_<group>``, ``emg_outside_pct_<group>``, ``stim_spikes_per_stride``,
    ``reach_out_pct_<joint>`` of a run (JSON-safe: None for what has no value). The EMG table's
    stance and swing are mapped onto the reference's toe off (``template.toe_off_phase``); a
    command of more than one leg is scored on its first leg's two columns (the EMG fields),
    reach on every leg (``reach_metrics``: per leg, and the worse leg's)."""
    u = np.asarray(trace.u)[:, :2]
    out = emg_metrics(trace.t, u, template.stride_time, 100 * template.toe_off_phase)
    out.update(reach_metrics(plant, scenario))
    return json_safe(out)
