"""A run's result as the JSON object of SPEC 12: metrics from a trace, versions, timing."""

from __future__ import annotations

import functools
import json
import math
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np

from fes_mujoco.evaluation import metrics
from fes_mujoco.files import sha256_file
from fes_mujoco.sim.trace import Trace

RESULT_VERSION = 2  # bump when a field's name or meaning changes


def versions() -> dict[str, str]:
    """Versions of the packages a result depends on, and Python's (the installed metadata is
    read once a process: 18 ms a call)."""
    out = dict(_distributions())
    from fes_mujoco_controllers import _jit

    out["afsmc_step"] = "plain Python" if _jit.kernel() is None else f"compiled ({_jit.reason()})"
    return out


@functools.cache
def _distributions() -> dict[str, str]:
    out = {"python": platform.python_version(), "result_format": str(RESULT_VERSION)}
    for dist in ("fes-mujoco", "mujoco", "numpy", "scipy", "dm-control", "rerun-sdk", "casadi",
                 "numba"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


PACKAGE_DIR = Path(__file__).resolve().parents[1]


@functools.cache
def git_commit() -> tuple[str | None, bool | None]:
    """(commit, whether tracked files differ from it) of the repository this package runs
    from (a clone or an editable install), else the commit the wheel was built from
    (``_build.json``, dirty unknown), else (None, None)."""
    try:
        top = subprocess.run(["git", "-C", str(PACKAGE_DIR), "rev-parse", "--show-toplevel",
                              "HEAD"], capture_output=True, text=True, timeout=10)
        if top.returncode == 0:
            where, commit = top.stdout.split()
            if Path(where).resolve() / PACKAGE_DIR.name == PACKAGE_DIR:  # ours, not a parent's
                dirty = subprocess.run(["git", "-C", where, "status", "--porcelain",
                                        "--untracked-files=no"], capture_output=True, text=True,
                                       timeout=10)
                return commit, bool(dirty.stdout.strip()) if dirty.returncode == 0 else None
    except (OSError, subprocess.SubprocessError, ValueError):
        pass
    built = PACKAGE_DIR / "_build.json"
    if built.is_file():
        return json.loads(built.read_text()).get("git_commit"), None
    return None, None


def input_files(subject: Path | None = None, gait: list[Path] | None = None) -> dict:
    """{"subject": [{path, sha256}], "gait": [...], "model": [...]}: the files a run read (the
    shipped subject and template when none are given, and the MJCF model)."""
    from fes_mujoco.gait.template import TEMPLATE_FILE
    from fes_mujoco.patient.model import MODEL_FILES, models_dir
    from fes_mujoco.patient.subject import DEFAULT_SUBJECT_FILE

    model = models_dir()
    files = {"subject": [subject or DEFAULT_SUBJECT_FILE], "gait": list(gait or [TEMPLATE_FILE]),
             "model": [model / name for name in MODEL_FILES]}
    return {k: [_input_entry(Path(f)) for f in v] for k, v in files.items()}


_DIGESTS: dict = {}  # (path, device, inode, size, mtime ns) -> (resolved path, sha256)


def _input_entry(path: Path) -> dict:
    """{"path": the path resolved, "sha256": ``sha256_file``'s}, found once per process while
    the path names the same file of the same size and modification time (every run's
    provenance names the model's files)."""
    st = path.stat()
    key = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    known = _DIGESTS.get(key)
    if known is None:
        known = _DIGESTS[key] = (str(path.resolve()), sha256_file(path))
    return {"path": known[0], "sha256": known[1]}


def provenance(inputs: dict | None = None) -> dict:
    """Where a result came from: the git commit (when there is one), the platform and the input
    files' sha256s (``input_files``; the model's only when ``inputs`` is None)."""
    commit, dirty = git_commit()
    if inputs is None:
        inputs = {"model": input_files()["model"]}
    return {"git_commit": commit, "git_dirty": dirty, "platform": platform.platform(),
            "machine": platform.machine(), "python": platform.python_version(),
            "inputs": inputs}


def json_safe(x):
    """x with every non-finite float replaced by None (JSON has no NaN), recursively."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def tracking_metrics(trace: Trace, stride_time: float) -> dict:
    """SPEC 9 tracking and effort metrics of a trace (degrees and % where named), over the whole
    run, with the first stride and the steady state (after it) beside. Convergence and the lost
    leg are the runner's (they need a companion run and the disturbance windows)."""
    e = trace.q_ref - trace.q
    t = trace.t
    if len(t) < 2:
        return {"samples": int(len(t))}
    out = {
        "mae_knee_deg": metrics.mae_deg(e[:, 0]), "mae_hip_deg": metrics.mae_deg(e[:, 1]),
        "sd_knee_deg": metrics.sd_deg(e[:, 0]), "sd_hip_deg": metrics.sd_deg(e[:, 1]),
        "max_knee_deg": metrics.max_deg(e[:, 0]), "max_hip_deg": metrics.max_deg(e[:, 1]),
        "rmse_knee_deg": metrics.rmse_deg(e[:, 0]), "rmse_hip_deg": metrics.rmse_deg(e[:, 1]),
        "atma_pct": metrics.atma_pct(trace.act),
    }
    out["mae_mean_deg"] = 0.5 * (out["mae_knee_deg"] + out["mae_hip_deg"])
    u = trace.u
    tv, rate = metrics.chattering(t, u)
    out["chattering_tv_per_s"] = tv
    out["chattering_rms_rate_per_s"] = rate
    out["saturation_fraction"] = metrics.saturation_fraction(u)
    flips = np.sum(np.diff(np.sign(u), axis=0) != 0, axis=0) / (t[-1] - t[0])
    out["sign_switches_per_s"] = [float(x) for x in flips]
    out["coactivation_pct"] = [float(100 * np.mean(np.minimum(trace.act[:, 0], trace.act[:, 1]))),
                               float(100 * np.mean(np.minimum(trace.act[:, 2], trace.act[:, 3])))]
    out["mean_activation_pct"] = [float(x) for x in 100 * trace.act.mean(axis=0)]
    out["per_stride_mae_knee_deg"] = metrics.per_stride_mae_deg(t, e[:, 0], stride_time)
    out["per_stride_mae_hip_deg"] = metrics.per_stride_mae_deg(t, e[:, 1], stride_time)
    first = t - t[0] < stride_time
    for label, sel in (("first_stride", first), ("steady", ~first)):
        if sel.sum() > 1:
            out[f"{label}_mae_knee_deg"] = metrics.mae_deg(e[sel, 0])
            out[f"{label}_mae_hip_deg"] = metrics.mae_deg(e[sel, 1])
            out[f"{label}_atma_pct"] = metrics.atma_pct(trace.act[sel])
    return out


TABLE1_POOLED = ("mae_knee_deg", "mae_hip_deg", "sd_knee_deg", "sd_hip_deg", "max_knee_deg",
                 "max_hip_deg", "rmse_knee_deg", "rmse_hip_deg", "atma_pct", "mae_mean_deg")
"""The tracking metrics a plant of several legs reports over all its legs and per leg."""


def leg_errors(trace: Trace) -> np.ndarray:
    """(n, 2 x legs) every leg's joint errors (knee, hip per leg), rad: q_ref - q on one leg."""
    legs = trace.legs or (trace,)
    if len(legs) == 1:
        return trace.q_ref - trace.q
    return np.hstack([t.q_ref - t.q for t in legs])


def legs_tracking_metrics(trace: Trace, stride_time: float) -> dict:
    """``tracking_metrics`` of a plant of several legs (SPEC 4.5): Table 1's metrics over every
    leg (MAE, SD, max and RMSE of the knees' and the hips' errors pooled, ATMA over every
    muscle), each leg's as ``{name}_{leg}`` beside them (``tracking_metrics`` of that leg's
    trace), and the rest (chattering, saturation, per-stride MAE, first stride and steady
    state) the legs' mean, element by element (their runs are equally long)."""
    legs = trace.legs or (trace,)
    per = [tracking_metrics(t, stride_time) for t in legs]
    out = {}
    for key, first in per[0].items():
        values = [p[key] for p in per]
        if isinstance(first, list):
            out[key] = [float(np.mean(v)) for v in zip(*values, strict=True)]
        else:
            out[key] = float(np.mean(values))
    if len(trace.t) < 2:
        return out
    e = np.concatenate([t.q_ref - t.q for t in legs])
    act = np.concatenate([t.act for t in legs])
    for j, joint in enumerate(("knee", "hip")):
        out[f"mae_{joint}_deg"] = metrics.mae_deg(e[:, j])
        out[f"sd_{joint}_deg"] = metrics.sd_deg(e[:, j])
        out[f"max_{joint}_deg"] = metrics.max_deg(e[:, j])
        out[f"rmse_{joint}_deg"] = metrics.rmse_deg(e[:, j])
    out["atma_pct"] = metrics.atma_pct(act)
    out["mae_mean_deg"] = 0.5 * (out["mae_knee_deg"] + out["mae_hip_deg"])
    for t, p in zip(legs, per, strict=True):
        for key in TABLE1_POOLED:
            out[f"{key}_{t.leg}"] = p[key]
    return out
