"""SPEC 4.4's contact metrics as pure functions of arrays: emergent against recorded GRF, gait
events from the vertical GRF, the centre of pressure, penetration and slip of the foot, the
ankle's moment and work, and how long the leg walked (SPEC 13's contact targets on them are in
``evaluation.targets``). Tested on synthetic cases with known answers."""

from __future__ import annotations

import numpy as np

from fes_mujoco.evaluation.metrics import LOST_LEG_RAD
from fes_mujoco.sim.trace import Trace

CONTACT_THRESHOLD_BW = 0.02  # vertical GRF above 2 % of body weight counts as foot contact

MIN_SPELL_S = 0.02  # contact or swing spells shorter than this are merged (debounce)


def _wrap_pct(x: float) -> float:
    """A phase difference in % of the cycle, wrapped to [-50, 50)."""
    return (x + 50.0) % 100.0 - 50.0


def contact_state(fz: np.ndarray, threshold: float, min_samples: int) -> np.ndarray:
    """Foot-on-floor flags from the vertical GRF: on above ``threshold``, off below half of it
    (hysteresis), and on or off spells shorter than ``min_samples`` merged into their
    neighbours, shortest first (a toe skimming the floor breaks contact for single steps)."""
    on = np.empty(len(fz), dtype=bool)
    state = bool(fz[0] > threshold)
    for i, f in enumerate(fz):
        if state and f < 0.5 * threshold:
            state = False
        elif not state and f > threshold:
            state = True
        on[i] = state
    while min_samples > 1:  # flip the shortest inner spell until none is below min_samples
        edges = np.flatnonzero(on[1:] != on[:-1]) + 1
        if len(edges) < 2:
            break
        lengths = np.diff(edges)
        k = int(np.argmin(lengths))
        if lengths[k] >= min_samples:
            break
        on[edges[k]:edges[k + 1]] = ~on[edges[k]:edges[k + 1]]
    return on


def gait_events(t: np.ndarray, fz: np.ndarray, stride_time: float, threshold: float,
                min_spell_s: float = MIN_SPELL_S, phase0: float = 0.0,
                ) -> tuple[list[float], list[float]]:
    """Heel strikes and toe offs in % of the cycle (0 = the reference's heel strike) from the
    vertical GRF (see ``contact_state``); ``phase0``: the leg's phase at t[0], a share of the
    cycle (the left leg's reference starts half a stride in)."""
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    on = contact_state(fz, threshold, max(1, int(round(min_spell_s / dt))))
    phase = 100.0 * (((t - t[0]) / stride_time + phase0) % 1.0)
    rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    falls = np.flatnonzero(~on[1:] & on[:-1]) + 1
    return [float(phase[i]) for i in rises], [float(phase[i]) for i in falls]


def mean_phase(events: list[float], expected: float) -> float | None:
    """Circular mean of event phases (%), near ``expected``; None without events."""
    if not events:
        return None
    return expected + float(np.mean([_wrap_pct(e - expected) for e in events]))


def slip_per_stance(contacts: np.ndarray, pitch: np.ndarray | None = None,
                    radii=(0.0, 0.0)) -> list[float]:
    """For each foot point (heel, toe) and each unbroken run of contact, how far the foot's
    material at the contact slid along x, m: the contact point's travel less the rolling of
    its sphere (radius ``radii[g]`` m, foot ``pitch`` rad, + = toes up), which moves the
    contact point by -r dpitch without sliding. Without ``pitch`` the contact point's own
    travel."""
    out = []
    for g in range(contacts.shape[1]):
        x = contacts[:, g, 0]
        if pitch is not None:
            x = x + radii[g] * pitch
        touching = ~np.isnan(x)
        start = None
        for i, on in enumerate(np.append(touching, False)):
            if on and start is None:
                start = i
            elif not on and start is not None:
                if i - start > 1:
                    seg = x[start:i]
                    out.append(float(seg.max() - seg.min()))
                start = None
    return out


def foot_pitch(trace: Trace) -> np.ndarray:
    """Foot pitch from the trace, rad, + = toes up: shank angle (hip - knee) plus ankle."""
    return trace.q[:, 1] - trace.q[:, 0] + trace.ankle


def grf_comparison(trace: Trace, body_weight_n: float, stride_time: float,
                   toe_off_pct: float, radii=None, cop_recorded=None,
                   support_feedforward=None, phase0: float = 0.0) -> dict:
    """SPEC 4.4's GRF figures for one run (emergent = the GRF on the foot) over the strides
    after the first (SPEC 9: the start-up transient is the first stride's), or over the whole
    run if it is shorter than two; ``radii``: the foot spheres' radii, m, so slip is sliding,
    not rolling; ``cop_recorded`` (n,) the recording's COP relative to the hip at the trace's
    steps, m, for the COP progression; ``support_feedforward`` (n,) what the vertical
    support feeds in (M (g + z_ref'') - F_z,recorded), N, so the rest of its force, the
    spring's push toward the recorded path, is reported (SPEC 4.4's caution); ``phase0``:
    the leg's phase at the trace's start, a share of the cycle (``gait_events``)."""
    keep = after_first_stride(trace, stride_time)
    skip = not keep.all()
    if skip:
        trace = trace.sliced(keep)
        cop_recorded = None if cop_recorded is None else np.asarray(cop_recorded)[keep]
        if support_feedforward is not None:
            support_feedforward = np.asarray(support_feedforward)[keep]
    g, rec, t = trace.grf, trace.grf_recorded, trace.t
    out: dict = {"grf_from_stride": 1 if skip else 0}
    threshold = CONTACT_THRESHOLD_BW * body_weight_n
    if cop_recorded is not None:  # over the stance both share
        both = (g[:, 1] > threshold) & (rec[:, 1] > threshold) & np.isfinite(trace.cop)
        out["cop_rms_cm"] = (float(100 * np.sqrt(np.mean((trace.cop[both] - np.asarray(
            cop_recorded)[both]) ** 2))) if both.any() else None)
    if support_feedforward is not None and np.isfinite(trace.support).all():
        push = trace.support - np.asarray(support_feedforward)
        out["support_spring_rms_bw"] = float(np.sqrt(np.mean(push ** 2)) / body_weight_n)
        out["support_spring_max_bw"] = float(np.abs(push).max() / body_weight_n)
    for j, axis in enumerate(("x", "z")):
        diff = (g[:, j] - rec[:, j]) / body_weight_n
        out[f"grf_rms_diff_{axis}_bw"] = float(np.sqrt(np.mean(diff ** 2)))
        ok = np.std(g[:, j]) > 0 and np.std(rec[:, j]) > 0
        out[f"grf_corr_{axis}"] = float(np.corrcoef(g[:, j], rec[:, j])[0, 1]) if ok else None
    out["grf_peak_z_bw"] = float(g[:, 1].max() / body_weight_n)
    out["grf_recorded_peak_z_bw"] = float(rec[:, 1].max() / body_weight_n)
    strides = max((t[-1] - t[0] + (t[1] - t[0])) / stride_time, 1e-9)
    for label, fz in (("", g[:, 1]), ("recorded_", rec[:, 1])):
        hs, to = gait_events(t, fz, stride_time, threshold, phase0=phase0)
        out[f"{label}heel_strike_pct"] = mean_phase(hs, 0.0)
        out[f"{label}toe_off_pct"] = mean_phase(to, toe_off_pct)
        out[f"{label}contact_onsets_per_stride"] = len(hs) / strides
    for event in ("heel_strike_pct", "toe_off_pct"):
        a, b = out[event], out[f"recorded_{event}"]
        out[f"{event}_error"] = None if a is None or b is None else _wrap_pct(a - b)
    if trace.contacts is not None:
        depth = trace.contacts[:, :, 3]
        out["penetration_max_mm"] = float(1000 * np.nanmax(depth)) if np.any(
            ~np.isnan(depth)) else 0.0
        slips = (slip_per_stance(trace.contacts) if radii is None else
                 slip_per_stance(trace.contacts, foot_pitch(trace), radii))
        out["slip_max_cm"] = 100 * max(slips) if slips else 0.0
        out["slip_median_cm"] = 100 * float(np.median(slips)) if slips else 0.0
    return out


def walked_strides(trace: Trace, stride_time: float) -> float:
    """Strides until either joint's error first exceeds LOST_LEG_RAD (SPEC 9; the whole run if
    never)."""
    lost = np.flatnonzero(np.abs(trace.q_ref - trace.q).max(axis=1) > LOST_LEG_RAD)
    end = trace.t[lost[0]] if lost.size else trace.t[-1] + (trace.t[1] - trace.t[0])
    return float((end - trace.t[0]) / stride_time)


def ankle_metrics(trace: Trace, stride_time: float, body_mass_kg: float) -> dict:
    """What the ankle did (its servo or orthosis): peak moment (N·m and N·m/kg, + =
    dorsiflexing), positive and negative work per stride (J), from the trace's ankle moment
    and angle; empty where the foot is part of the shank."""
    tau, a, t = trace.ankle_torque, trace.ankle, trace.t
    if len(t) < 3 or not np.isfinite(tau).all():
        return {}
    power = tau * np.gradient(a, t)  # W, on the foot
    strides = (t[-1] - t[0] + (t[1] - t[0])) / stride_time
    dt = t[1] - t[0]
    return {"ankle_peak_moment_nm": float(np.abs(tau).max()),
            "ankle_peak_moment_nm_per_kg": float(np.abs(tau).max() / body_mass_kg),
            "ankle_positive_work_j_per_stride": float(np.sum(np.maximum(power, 0)) * dt
                                                      / strides),
            "ankle_negative_work_j_per_stride": float(np.sum(np.minimum(power, 0)) * dt
                                                      / strides)}


def after_first_stride(trace: Trace, stride_time: float) -> np.ndarray:
    """Which of the trace's steps are after its first stride (all of them when the run is
    shorter than two strides), as ``grf_comparison`` chooses."""
    first = trace.t - trace.t[0] < stride_time - 1e-9
    skip = bool(first.any() and (~first).sum() * (trace.t[1] - trace.t[0])
                >= stride_time - 1e-9)
    return ~first if skip else np.ones(len(trace.t), dtype=bool)


def double_support_pct(fz_legs, dt: float, threshold: float,
                       min_spell_s: float = MIN_SPELL_S) -> float:
    """The share of the time every leg's foot is on the floor, % (``contact_state`` on each
    leg's vertical GRF, ``fz_legs``: one array per leg)."""
    n = max(1, int(round(min_spell_s / dt)))
    on = np.logical_and.reduce([contact_state(np.asarray(f), threshold, n) for f in fz_legs])
    return float(100.0 * np.mean(on))


def biped_metrics(trace: Trace, body_weight_n: float, stride_time: float,
                  beta: float = 0.0) -> dict:
    """What a plant of two legs on a walker and a harness adds to the per-leg GRF figures
    (SPEC 4.5), over the strides after the first: double support (emergent and recorded, %,
    and their difference in percentage points), the walker's horizontal force (RMS and peak,
    BW) and pitch moment (RMS, N·m), the harness's force (minimum N over every step of the
    run, the first row, before any step, left out: it never pulls; mean BW), and
    ``body_weight_support`` beta."""
    legs = trace.legs
    keep = after_first_stride(trace, stride_time)
    dt = trace.t[1] - trace.t[0] if len(trace.t) > 1 else 1.0
    threshold = CONTACT_THRESHOLD_BW * body_weight_n
    ds = double_support_pct([t.grf[keep, 1] for t in legs], dt, threshold)
    rec = double_support_pct([t.grf_recorded[keep, 1] for t in legs], dt, threshold)
    walker, moment = trace.walker[keep, 0], trace.walker[keep, 1]
    support = trace.support[1:] if len(trace.support) > 1 else trace.support  # row 0: no step
    return {"double_support_pct": ds, "recorded_double_support_pct": rec,
            "double_support_pct_error": ds - rec,
            "walker_force_rms_bw": float(np.sqrt(np.mean(walker ** 2)) / body_weight_n),
            "walker_force_max_bw": float(np.abs(walker).max() / body_weight_n),
            "walker_moment_rms_nm": float(np.sqrt(np.mean(moment ** 2))),
            "harness_force_min_n": float(support.min()),
            "harness_force_mean_bw": float(np.mean(trace.support[keep]) / body_weight_n),
            "body_weight_support": float(beta)}


def afo_stop_metrics(trace: Trace, neutral: float, stops: tuple[float, float]) -> dict:
    """How far past its stops (``stops``: plantarflexion, dorsiflexion about ``neutral``, rad)
    the ankle went, deg (0: never), and the moment on the foot there, N·m: the worst sample of
    the run."""
    rel = trace.ankle - neutral
    past = np.maximum(np.maximum(rel - stops[1], stops[0] - rel), 0.0)
    i = int(np.argmax(past))
    return {"afo_stop_excursion_deg": float(np.degrees(past[i])),
            "afo_stop_moment_nm": float(trace.ankle_torque[i]) if past[i] > 0 else 0.0,
            "afo_stop_share": float(np.mean(past > 0))}


def support_metrics(trace: Trace, body_weight_n: float) -> dict:
    """Where the one-leg contact plant's pelvis support pulls the pelvis down (SPEC 4.5: no
    leg or harness can): its least force (BW, negative where it pulls) and the share of the
    run's steps it pulls, %, over every step (the first row, before any step, left out); empty
    without a support."""
    support = trace.support[1:] if len(trace.support) > 1 else trace.support
    if not len(support) or not np.isfinite(support).all():
        return {}
    return {"support_min_bw": float(support.min() / body_weight_n),
            "support_pulls_down_pct": float(100 * np.mean(support < 0.0))}
