"""The flat tables: one schema for results (a row per run) and one for a run's time series,
written as Parquet (pyarrow) and CSV; the columns are documented in docs/tables.md.

A results column is a ``Column``: name, type, unit, meaning and where its value sits in a
SPEC 12 result object (a path of keys and list indices). ``RESULT_COLUMNS`` is the schema;
a table with more key or parameter columns (the ablation's ``label``, a cohort's patient
parameters) passes them as ``extra``, placed after the run's keys: ``results_table(rows,
extra=(Column("label", "string", "", "ablation variant", ("label",)),))``.

A time series has a row per control step, SI units (the unit ends the name: ``_rad``,
``_rad_s``, ``_nm``, ``_n``, ``_m``), the run's keys repeated (dictionary-encoded) so runs
concatenate, and the controller's own internals after the fixed columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from fes_mujoco import files
from fes_mujoco.evaluation.emg import ON_FRACTION, SPIKE_HIGH, SPIKE_LOW, SPIKE_MAX_S
from fes_mujoco.evaluation.metrics import LOST_LEG_GRACE_S, LOST_LEG_RAD
from fes_mujoco.patient.foot import POINTS
from fes_mujoco.patient.muscles import JOINTS, MUSCLES
from fes_mujoco.sim.trace import Trace

TYPES = {"string": pa.string(), "int64": pa.int64(), "float64": pa.float64(),
         "bool": pa.bool_()}


@dataclass(frozen=True)
class Column:
    """One column of the results table."""

    name: str
    type: str
    """One of TYPES."""
    unit: str
    doc: str
    path: tuple
    """Keys (and list indices) to the value in a result object; a missing one gives null."""

    def get(self, row: dict):
        value = row
        for key in self.path:
            try:
                value = value[key]
            except (KeyError, IndexError, TypeError):
                return None
        if value is None:
            return None
        if self.type == "float64":
            return float(value)
        if self.type == "int64":
            return int(value)
        if self.type == "bool":
            return bool(value)
        if isinstance(value, list | tuple):  # names, comma-separated ("" for none)
            return ",".join(str(v) for v in value)
        return str(value)


def _m(name: str, unit: str, doc: str, key: str | None = None, index: int | None = None):
    """A metric column (``metrics.KEY`` or ``metrics.KEY[index]``)."""
    path = ("metrics", key or name) + (() if index is None else (index,))
    return Column(name, "float64", unit, doc, path)


KEY_COLUMNS = (
    Column("controller", "string", "", "controller name, entry point or import path",
           ("controller",)),
    Column("plant", "string", "", "plant name", ("plant",)),
    Column("scenario", "string", "", "scenario name (SPEC 8)", ("scenario",)),
    Column("seed", "int64", "", "the run's seed", ("seed",)),
    Column("strides", "int64", "", "strides run", ("strides",)),
    Column("noise", "string", "", "process-noise level (SPEC 8: paper, strict, off)",
           ("noise",)),
)
"""What identifies a run: the table's leading columns (extra key columns follow them)."""

METRIC_COLUMNS = (
    *(_m(f"{k}_{j}_deg", "deg", d.format(j=j)) for k, d in (
        ("mae", "mean absolute {j} error (SPEC 9)"), ("sd", "SD of the |{j} error|"),
        ("max", "largest |{j} error|"), ("rmse", "RMS {j} error")) for j in JOINTS),
    _m("mae_mean_deg", "deg", "mean of the knee and hip MAE"),
    _m("atma_pct", "%", "average total muscle activity: mean of the four activations"),
    _m("convergence_s", "s", "first time after which both |errors| stay below 2 deg for a "
       "stride (null: never)"),
    _m("chattering_tv_per_s", "1/s", "total variation of u per second, mean of the joints"),
    _m("chattering_rms_rate_per_s", "1/s", "RMS of du/dt"),
    _m("saturation_fraction", "1", "share of control steps with |u| = 1"),
    *(_m(f"sign_switches_{j}_per_s", "1/s", f"sign changes of u_{j} per second",
         "sign_switches_per_s", i) for i, j in enumerate(JOINTS)),
    *(_m(f"coactivation_{j}_pct", "%", f"mean of min(flexor, extensor activation) at the {j}",
         "coactivation_pct", i) for i, j in enumerate(JOINTS)),
    *(_m(f"mean_activation_{m}_pct", "%", f"mean {m.replace('_', ' ')} activation",
         "mean_activation_pct", i) for i, m in enumerate(MUSCLES)),
    *(_m(f"{part}_mae_{j}_deg", "deg", f"{j} MAE over {what}")
      for part, what in (("first_stride", "the first stride"), ("steady", "the strides after "
                                                                "the first"))
      for j in JOINTS),
    _m("first_stride_atma_pct", "%", "ATMA over the first stride"),
    _m("steady_atma_pct", "%", "ATMA after the first stride"),
    *(_m(f"grf_rms_diff_{a}_bw", "BW", f"RMS difference of the foot's {a} GRF from the "
         "recording's (plants with a foot)") for a in ("x", "z")),
    *(_m(f"grf_corr_{a}", "1", f"correlation of the foot's {a} GRF with the recording's")
      for a in ("x", "z")),
    _m("grf_peak_z_bw", "BW", "peak vertical GRF on the foot"),
    _m("grf_recorded_peak_z_bw", "BW", "peak vertical GRF of the recording"),
    *(_m(f"{pre}{e}_pct", "% cycle", f"{who} {e.replace('_', ' ')}, circular mean")
      for pre, who in (("", "the foot's"), ("recorded_", "the recording's"))
      for e in ("heel_strike", "toe_off")),
    _m("contact_onsets_per_stride", "1", "foot contact onsets per stride"),
    _m("recorded_contact_onsets_per_stride", "1", "the recording's contact onsets per stride"),
    _m("heel_strike_pct_error", "% cycle", "heel strike minus the recording's"),
    _m("toe_off_pct_error", "% cycle", "toe off minus the recording's"),
    _m("penetration_max_mm", "mm", "deepest foot-floor overlap"),
    _m("slip_max_cm", "cm", "largest slip of a contact point in one stance"),
    _m("slip_median_cm", "cm", "median slip per stance"),
    Column("lost_leg", "bool", "", "whether the run lost the leg (SPEC 9: |e| > "
           f"{math.degrees(LOST_LEG_RAD):.0f} deg outside the push windows and the "
           f"{LOST_LEG_GRACE_S:g} s after each)", ("metrics", "lost_leg")),
    _m("lost_leg_s", "s", "when it lost the leg (null: never)"),
    _m("convergence_settled_s", "s", "the companion run's settling time before any later loss "
       "(SPEC 9)"),
    _m("convergence_lost_leg_s", "s", "when the companion run lost the leg (null: never)"),
    _m("convergence_offset_deg", "deg", "the companion run's start offset on both joints"),
    _m("walked_strides", "1", "strides walked before the leg was lost or the run stopped"),
    Column("grf_from_stride", "int64", "", "first stride the GRF metrics cover",
           ("metrics", "grf_from_stride")),
    _m("cop_rms_cm", "cm", "RMS of the centre of pressure from the recording's over stance"),
    _m("support_spring_rms_bw", "BW", "RMS of the compliant support's spring and damper push"),
    _m("support_spring_max_bw", "BW", "largest push of the support's spring and damper"),
    _m("support_min_bw", "BW", "the one-leg pelvis support's least force (negative: it pulls "
       "the pelvis down, which no leg or harness can)"),
    _m("support_pulls_down_pct", "%", "share of the run's steps in which the support pulls"),
    _m("ankle_peak_moment_nm", "N·m", "peak moment at the ankle (driven or orthosis)"),
    _m("ankle_peak_moment_nm_per_kg", "N·m/kg", "the same per kg of body mass"),
    _m("ankle_positive_work_j_per_stride", "J", "positive work done at the ankle per stride"),
    _m("ankle_negative_work_j_per_stride", "J", "negative work done at the ankle per stride"),
    *(_m(f"emg_jaccard_{m}", "1", f"Jaccard index of the {m.replace('_', ' ')}'s stimulation "
         f"'on' phases (>= {100 * ON_FRACTION:g} % of its mean-stride peak) with its "
         "normal-gait EMG bursts (SPEC 9; data/emg_timing.json; null: no stimulation)")
      for m in MUSCLES),
    *(_m(f"emg_outside_pct_{m}", "%", f"share of the {m.replace('_', ' ')}'s mean-stride "
         "stimulation outside its EMG bursts") for m in MUSCLES),
    _m("stim_spikes_per_stride", "1", f"stimulation spikes (a muscle's rising above "
       f"{SPIKE_LOW:g}, reaching {SPIKE_HIGH:g} and falling below {SPIKE_LOW:g} within "
       f"{1000 * SPIKE_MAX_S:g} ms) per stride of run time"),
    *(_m(f"reach_out_pct_{j}", "%", f"share of the run's reference whose {j} torque the "
         "patient's muscles cannot give at full activation (SPEC 9, with the scenario's "
         "parameter path and push)") for j in JOINTS),
    *(_m(f"reach_out_pct_{j}_{phase}", "%", f"the same share of the reference's {phase} alone "
         "(stance: before the reference's toe off; null: no sample of it)") for j in JOINTS
      for phase in ("stance", "swing")),
)
"""The scalar metrics of a result (``evaluation.results.tracking_metrics`` and the GRF
comparison); a list metric has a column per joint or muscle; per-stride lists stay in the
JSON."""

LEGS = ("right", "left")  # the biped's legs (patient.biped.SIDES), the per-leg columns' suffixes
PER_LEG = (
    "mae_knee_deg", "mae_hip_deg", "sd_knee_deg", "sd_hip_deg", "max_knee_deg", "max_hip_deg",
    "rmse_knee_deg", "rmse_hip_deg", "mae_mean_deg", "atma_pct", "grf_from_stride",
    "cop_rms_cm", "grf_rms_diff_x_bw", "grf_rms_diff_z_bw", "grf_corr_x", "grf_corr_z",
    "grf_peak_z_bw", "grf_recorded_peak_z_bw", "heel_strike_pct", "toe_off_pct",
    "recorded_heel_strike_pct", "recorded_toe_off_pct", "contact_onsets_per_stride",
    "recorded_contact_onsets_per_stride", "heel_strike_pct_error", "toe_off_pct_error",
    "penetration_max_mm", "slip_max_cm", "slip_median_cm", "ankle_peak_moment_nm",
    "ankle_peak_moment_nm_per_kg", "ankle_positive_work_j_per_stride",
    "ankle_negative_work_j_per_stride",
    *(f"reach_out_pct_{j}{phase}" for j in JOINTS for phase in ("", "_stance", "_swing")))
"""The metric columns a plant of several legs (the biped) also reports per leg (reach: the
unsuffixed column is the worse leg's)."""
AFO_COLUMNS = (
    _m("afo_stop_excursion_deg", "deg", "the AFO's worst excursion past a stop (biped)"),
    _m("afo_stop_moment_nm", "N·m", "the moment on the foot at that excursion, + = "
       "dorsiflexing (biped)"),
)
AFO_LEG_COLUMNS = (*AFO_COLUMNS, _m("afo_stop_share", "1", "share of the run past a stop"))
BIPED_COLUMNS = (
    _m("double_support_pct", "% cycle", "share of the strides after the first with both feet "
       "on the floor (biped)"),
    _m("recorded_double_support_pct", "% cycle", "the same of the legs' recordings"),
    _m("double_support_pct_error", "points", "double support minus the recording's"),
    _m("walker_force_rms_bw", "BW", "RMS of the walker's horizontal force on the pelvis after "
       "the first stride (biped)"),
    _m("walker_force_max_bw", "BW", "largest |walker force| after the first stride"),
    _m("walker_moment_rms_nm", "N·m", "RMS of the moment that holds the pelvis's pitch"),
    _m("harness_force_min_n", "N", "the harness's least force over the run's steps (never "
       "below 0: it never pulls)"),
    _m("harness_force_mean_bw", "BW", "the harness's mean force after the first stride"),
    _m("body_weight_support", "1", "beta: the harness's force at the recorded hip height, a "
       "share of M g"),
    *AFO_COLUMNS,
    Column("left_recording", "string", "", "what the left leg's reference and recording are "
           "(biped)", ("metrics", "left_recording")),
)
"""The biped's body metrics (SPEC 4.5)."""
LEG_COLUMNS = tuple(
    replace(c, name=f"{c.name}_{leg}", doc=f"{c.doc}: the {leg} leg",
            path=("metrics", f"{c.path[1]}_{leg}"))
    for leg in LEGS
    for c in (*(c for c in METRIC_COLUMNS if c.name in PER_LEG), *AFO_LEG_COLUMNS))
"""Each leg's metrics on a plant of several (``_right``, ``_left``: SPEC 12's names)."""

RESULT_COLUMNS = (
    *KEY_COLUMNS,
    Column("completed", "bool", "", "whether the run ran its whole length", ("completed",)),
    Column("stop_t_s", "float64", "s", "when a run that stopped early stopped", ("stop", "t")),
    Column("stop_signal", "string", "", "what stopped it", ("stop", "signal")),
    *METRIC_COLUMNS,
    *BIPED_COLUMNS,
    *LEG_COLUMNS,
    Column("recorded_inputs", "string", "", "the recorded force channels that entered the "
           "loop, comma-separated (SPEC 4.5; empty: none)", ("recorded_inputs",)),
    Column("sim_s", "float64", "s", "simulated time", ("timing", "sim_s")),
    Column("wall_s", "float64", "s", "wall time of the loop", ("timing", "wall_s")),
    Column("setup_s", "float64", "s", "wall time before the loop", ("timing", "setup_s")),
    Column("realtime_factor", "float64", "1", "sim_s / wall_s", ("timing", "realtime_factor")),
    Column("loop", "string", "",
           "which loop ran: compiled, compiled step with a python controller, or python",
           ("timing", "loop")),
    Column("fes_mujoco_version", "string", "", "fes-mujoco's version",
           ("versions", "fes-mujoco")),
    Column("git_commit", "string", "", "the commit the code came from (null: unknown)",
           ("provenance", "git_commit")),
    Column("platform", "string", "", "operating system and machine",
           ("provenance", "platform")),
)
"""The results table's schema."""


def columns(extra: Sequence[Column] = ()) -> tuple[Column, ...]:
    """RESULT_COLUMNS with ``extra`` key or parameter columns after the run's keys."""
    names = [c.name for c in (*RESULT_COLUMNS, *extra)]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"duplicate column names: {', '.join(twice)}")
    k = len(KEY_COLUMNS)
    return (*RESULT_COLUMNS[:k], *extra, *RESULT_COLUMNS[k:])


def result_schema(extra: Sequence[Column] = ()) -> pa.Schema:
    """The Arrow schema of the results table, each field's unit and meaning as metadata."""
    return pa.schema([pa.field(c.name, TYPES[c.type], metadata={"unit": c.unit, "doc": c.doc})
                      for c in columns(extra)])


def results_table(results: Sequence[dict], extra: Sequence[Column] = ()) -> pa.Table:
    """A row per result object."""
    cols = columns(extra)
    return pa.Table.from_pydict({c.name: [c.get(r) for r in results] for c in cols},
                                schema=result_schema(extra))


def _store(table: pa.Table, name, out=None) -> Path:
    """Parquet or CSV by the suffix, whole (a temporary file renamed into place, or a fallback
    file named in the ``OutputError`` raised). ``out``: an ``io.OutputFolder`` (which lists the
    file in its manifest) or a folder, with ``name`` inside it; None: ``name`` is the path."""
    def write(tmp):
        if str(name).endswith(".csv"):
            pacsv.write_csv(table, str(tmp))
        else:  # zstd: 14 % smaller than snappy, as fast
            pq.write_table(table, str(tmp), compression="zstd")

    if hasattr(out, "write_with"):
        return out.write_with(str(name), write, "the table")
    path = Path(name) if out is None else Path(out) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    files.write_or_fallback(path, write, "the table")
    return path


def write_results(results: Sequence[dict], stem, extra: Sequence[Column] = (),
                  out=None) -> list[Path]:
    """``STEM.parquet`` and ``STEM.csv`` of the results (``out`` as for ``_store``)."""
    table = results_table(results, extra)
    return [_store(table, f"{stem}.parquet", out), _store(table, f"{stem}.csv", out)]


def write_table(results: Sequence[dict], path: Path, extra: Sequence[Column] = ()) -> Path:
    """The results table to one file, Parquet or CSV by its suffix."""
    return _store(results_table(results, extra), path)


# ---- time series
def _pairs(field: str, stem: str, unit: str, doc: str, names=JOINTS):
    return [(f"{stem.format(n)}{unit}", doc.format(n), field, i) for i, n in enumerate(names)]


TIMESERIES_COLUMNS = (
    ("t_s", "time, s", "t", None),
    ("step", "control step", None, None),
    *_pairs("q", "{}", "_rad", "{} angle (knee flexion; hip: absolute thigh angle), rad"),
    *_pairs("qd", "{}_velocity", "_rad_s", "{} angular velocity, rad/s"),
    *_pairs("q_ref", "{}_ref", "_rad", "{} reference angle, rad"),
    *_pairs("u", "u_{}", "", "stimulation command for the {} in [-1, 1], + = flexor"),
    *_pairs("act", "act_{}", "", "{} activation in [0, 1]", MUSCLES),
    *_pairs("torque", "torque_{}", "_nm", "{} active torque (>= 0), N·m", MUSCLES),
    ("passive_knee_nm", "knee passive torque, N·m", "torque", 4),
    ("passive_hip_nm", "hip passive torque, N·m", "torque", 5),
    *_pairs("external", "external_{}", "_nm", "{} disturbance plus process noise, N·m"),
    *_pairs("grf", "grf_{}", "_n", "GRF on the foot along {}, N", ("x", "z")),
    *_pairs("grf_recorded", "grf_recorded_{}", "_n", "the recording's GRF along {}, N",
            ("x", "z")),
    *_pairs("fatigue", "fatigue_{}", "", "{} fatigue gain", MUSCLES),
    *_pairs("hip", "hip_{}", "_m", "hip position {} in the world, m", ("x", "z")),
    ("cop_x_m", "centre of pressure x relative to the hip, m (null in swing)", "cop", None),
    *[(f"{p}_{a}_m", f"{p.replace('_', ' ')} contact point {a}, m (null when not touching, or "
       "where the foot has no such point)", "contacts", (p, k)) for p in POINTS
      for k, a in enumerate(("x", "y", "z"))],
    *[(f"{p}_depth_m", f"{p.replace('_', ' ')} penetration into the floor, m", "contacts", (p, 3))
      for p in POINTS],
    ("ankle_rad", "ankle angle, rad, + = dorsiflexion", "ankle", None),
    ("ankle_torque_nm", "moment of the ankle on the foot, N·m (null where the foot is part of "
     "the shank)", "ankle_torque", None),
    ("support_n", "vertical force of the pelvis support, N (null without one)", "support", None),
)
"""(name, meaning, Trace field, index) of each fixed time-series column, in order; the run's
keys (controller, plant, scenario, seed) come first and ``internal_NAME[_i]`` columns last."""


def _internal_columns(name: str, a: np.ndarray) -> dict[str, np.ndarray]:
    a = a.reshape(len(a), -1)
    if a.shape[1] == 1:
        return {f"internal_{name}": a[:, 0]}
    labels = JOINTS if a.shape[1] == 2 else [str(i) for i in range(a.shape[1])]
    return {f"internal_{name}_{lab}": a[:, i] for i, lab in enumerate(labels)}


def timeseries_table(trace: Trace, keys: dict | None = None) -> pa.Table:
    """A row per control step of ``trace``; ``keys`` (controller, plant, scenario, seed)
    repeated in every row."""
    n = len(trace.t)
    cols: dict[str, pa.Array] = {}
    for key, value in (keys or {}).items():
        cols[key] = pa.DictionaryArray.from_arrays(np.zeros(n, dtype=np.int32),
                                                   pa.array([value]))
    for name, _, field, index in TIMESERIES_COLUMNS:
        if name == "step":
            cols[name] = pa.array(np.arange(n, dtype=np.int64))
            continue
        a = getattr(trace, field)
        if a is None:  # no foot: contact points are null
            cols[name] = pa.nulls(n, pa.float64())
            continue
        if field == "contacts":  # by point name: the foot's points vary with its calibration
            point, k = index
            if point not in trace.contact_names:
                cols[name] = pa.nulls(n, pa.float64())
                continue
            index = (trace.contact_names.index(point), k)
        a = np.asarray(a, dtype=float)
        if len(a) != n:  # a signal this trace has not (older traces): null
            cols[name] = pa.nulls(n, pa.float64())
            continue
        if isinstance(index, tuple):
            a = a[:, index[0], index[1]]
        elif index is not None:
            a = a[:, index]
        cols[name] = pa.array(a, from_pandas=True)  # NaN (no contact, swing COP) -> null
    for name, a in trace.internals.items():
        for col, values in _internal_columns(name, np.asarray(a, dtype=float)).items():
            cols[col] = pa.array(values)
    return pa.table(cols)


def write_timeseries(trace: Trace, path, keys: dict | None = None, out=None) -> Path:
    """The run's time series as Parquet (``pandas.read_parquet(path)``; ``out`` as for
    ``_store``)."""
    return _store(timeseries_table(trace, keys), path, out)
