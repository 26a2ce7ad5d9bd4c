"""Figures in the style of the paper's figures 2-5, as 150 dpi PNG and SVG (matplotlib's
``Figure`` API, which draws headless without touching pyplot's global backend): angles with
an error panel, one trace per muscle for stimulation, activation and fatigue gain, torques and
GRF, disturbance windows shaded; stride means with a ±SD band.

Degrees and % of the gait cycle at this edge only; traces stay SI.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from fes_mujoco import files
from fes_mujoco.evaluation.emg import ON_FRACTION, load_emg_table, mean_stride, on_masks
from fes_mujoco.gait.strides import fold
from fes_mujoco.patient.muscles import MUSCLES, split_stimulations
from fes_mujoco.sim.trace import Trace

COLOURS = {"reference": "black", "actual": "tab:red", "flexor": "tab:blue",
           "extensor": "tab:orange", "window": "gold"}
MUSCLE_COLOURS = dict(zip(MUSCLES, ("tab:blue", "tab:orange", "tab:green", "tab:purple"),
                          strict=True))
DPI = 150  # PNG resolution
FORMATS = ("png", "svg")
MAX_POINTS = 6000  # samples drawn per line at most (a 25-stride run: every 5th step)
PNG_COMPRESSION = 1  # zlib level: 0.1 s less a run figure than the default 6, files +12 %
SVG_RC = {"svg.fonttype": "none"}  # text as SVG text (editable, smaller), not glyph paths


def _savefig(fig: Figure, target, fmt: str) -> None:
    """The one way a figure is written (``save`` and ``figure_bytes`` alike)."""
    if fmt == "png":
        fig.savefig(target, dpi=DPI, format=fmt, pil_kwargs={"compress_level": PNG_COMPRESSION})
    else:
        with matplotlib.rc_context(SVG_RC):
            fig.savefig(target, dpi=DPI, format=fmt)


def margins(fig: Figure, top: float, right: float = 0.2, left: float = 0.95,
            bottom: float = 0.6, hspace: float = 0.15, wspace: float = 0.2) -> None:
    """Fixed margins, inches (``top`` leaves room for the title), in place of tight_layout:
    the same look on the run figures (tight_layout chose 0.6-0.85 in left, 0.15-0.3 right,
    0.6 bottom, 0.65-0.85 top on them) without drawing each figure once more to measure its
    text (about a fifth of a figure's cost, and validate draws 29)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        hspace=hspace, wspace=wspace)


def save(fig: Figure, stem, out=None) -> list[Path]:
    """``stem``.png (DPI) and ``stem``.svg, each whole (a temporary file renamed into place, or
    a fallback file named in the ``OutputError`` raised). ``out``: an ``io.OutputFolder``
    (which lists them in its manifest) or a folder, with ``stem`` a name inside it; None:
    ``stem`` is the path less its suffix."""
    paths = []
    for fmt in FORMATS:
        def write(tmp, fmt=fmt):
            _savefig(fig, tmp, fmt)

        name = f"{stem}.{fmt}"
        if hasattr(out, "write_with"):
            paths.append(out.write_with(name, write, "the figure"))
        else:
            path = Path(name) if out is None else Path(out) / name
            files.write_or_fallback(path, write, "the figure")
            paths.append(path)
    return paths


def figure_bytes(fig: Figure, stem: str) -> list[tuple[str, bytes]]:
    """(``stem``.png, its bytes) and (``stem``.svg, its bytes), as ``save`` writes them: a
    figure drawn where it is not written (an engine's worker)."""
    out = []
    for fmt in FORMATS:
        buf = io.BytesIO()
        _savefig(fig, buf, fmt)
        out.append((f"{stem}.{fmt}", buf.getvalue()))
    return out


def disturbance_windows(scenario, t: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) s of the scenario's pushes (``Scenario.windows``) within the span of ``t``
    (none without pushes, or at 0 N·m)."""
    windows = getattr(scenario, "windows", ())
    if not windows or not getattr(scenario, "disturbance_nm", 0.0) or len(t) == 0:
        return []
    end_t = float(t[-1])
    return [(float(a), min(float(b), end_t)) for a, b, _ in windows if a < end_t]


def _shade(axes, windows) -> None:
    for k, ax in enumerate(axes):
        for j, (a, b) in enumerate(windows):
            ax.axvspan(a, b, color=COLOURS["window"], alpha=0.25, lw=0,
                       label="disturbance" if k == 0 and j == 0 else None)


def run_figure(trace: Trace, title: str, stem, body_weight_n: float,
               windows=(), out=None) -> list[Path]:
    """``draw_run`` saved as ``stem``.png and .svg (``save``)."""
    return save(draw_run(trace, title, body_weight_n, windows), stem, out)


def draw_run(trace: Trace, title: str, body_weight_n: float, windows=()) -> Figure:
    """Over time: knee and hip angles (reference, actual), their errors, stimulation,
    activation and fatigue gain per muscle, joint torques, GRF, the command; ``windows``
    ((start, end) s) shaded."""
    every = max(1, -(-len(trace.t) // MAX_POINTS))
    tr = trace.sliced(slice(None, None, every))
    t = tr.t
    fig = Figure(figsize=(10, 19))
    ax = fig.subplots(9, 1, sharex=True)
    for row, (j, joint) in enumerate(((0, "knee"), (1, "hip"))):
        ax[row].plot(t, np.degrees(tr.q_ref[:, j]), color=COLOURS["reference"], lw=1,
                     label="reference")
        ax[row].plot(t, np.degrees(tr.q[:, j]), color=COLOURS["actual"], lw=1, ls="--",
                     label="actual")
        ax[row].set_ylabel(f"{joint} (deg)")
    for j, joint in enumerate(("knee", "hip")):
        ax[2].plot(t, np.degrees(tr.q_ref[:, j] - tr.q[:, j]), lw=0.8, label=joint)
    ax[2].axhline(0, color="black", lw=0.5)
    ax[2].set_ylabel("error (deg)")
    stim = split_stimulations(np.nan_to_num(tr.u))
    for m, name in enumerate(MUSCLES):
        c, label = MUSCLE_COLOURS[name], name.replace("_", " ")
        ax[3].plot(t, stim[:, m], color=c, lw=0.7, label=label)
        ax[4].plot(t, tr.act[:, m], color=c, lw=0.9, label=label)
        ax[5].plot(t, tr.fatigue[:, m], color=c, lw=1.2, label=label,
                   ls=("-", "--", "-.", ":")[m])
    ax[3].set_ylabel("stimulation")
    ax[4].set_ylabel("activation")
    for a in (ax[3], ax[4]):
        a.set_ylim(-0.03, 1.03)
    ax[5].set_ylabel("fatigue gain")
    ax[5].set_ylim(0, 1.05)
    tq = tr.torque
    ax[6].plot(t, tq[:, 0] - tq[:, 1] + tq[:, 4], lw=0.8, label="knee: muscles + passive")
    ax[6].plot(t, tq[:, 2] - tq[:, 3] + tq[:, 5], lw=0.8, label="hip: muscles + passive")
    ax[6].plot(t, tr.external[:, 1], lw=0.6, color="grey", label="hip: disturbance + noise")
    ax[6].set_ylabel("torque (N·m)")
    for j, axis in enumerate(("x", "z")):
        ax[7].plot(t, tr.grf_recorded[:, j] / body_weight_n, color="black", lw=0.8,
                   ls="--" if j == 0 else "-", label=f"recorded {axis}")
        ax[7].plot(t, tr.grf[:, j] / body_weight_n, lw=0.8, label=f"on the foot {axis}")
    ax[7].set_ylabel("GRF (BW)")
    for j, joint in enumerate(("knee", "hip")):
        ax[8].plot(t, np.nan_to_num(tr.u[:, j]), lw=0.6, label=f"u {joint}")
    ax[8].set_ylabel("command u")
    ax[8].set_ylim(-1.05, 1.05)
    ax[8].set_xlabel("time (s)")
    _shade(ax, windows)
    for a in ax:
        a.legend(loc="upper right", fontsize=7, ncol=2)
    drawn = "" if every == 1 else f" (1 control step in {every} drawn)"
    fig.suptitle(title + drawn)
    margins(fig, top=0.7)
    return fig


def _band(ax, x, folded, colour, label, ls="-", within=(-np.inf, np.inf)) -> None:
    """Mean over strides with a ±SD band (kept ``within`` the signal's range)."""
    m, s = folded.mean(axis=0), folded.std(axis=0)
    ax.plot(x, m, color=colour, ls=ls, label=label)
    ax.fill_between(x, np.clip(m - s, *within), np.clip(m + s, *within), color=colour,
                    alpha=0.2, lw=0)


def stride_average_figure(trace: Trace, stride_time: float, title: str, stem,
                          grid: int = 101, out=None) -> list[Path]:
    """``draw_strides`` saved as ``stem``.png and .svg (``save``)."""
    return save(draw_strides(trace, stride_time, title, grid), stem, out)


def draw_strides(trace: Trace, stride_time: float, title: str, grid: int = 101) -> Figure:
    """Mean ± SD over strides against % of the gait cycle (the paper's figure 3): angles,
    errors, stimulation and activation per muscle (their bands within [0, 1])."""
    x = 100 * np.linspace(0, 1, grid)

    def folded(y):
        return fold(trace.t, y, stride_time, grid, skip_first=False)

    stim = split_stimulations(np.nan_to_num(trace.u))
    fig = Figure(figsize=(11, 11))
    ax = fig.subplots(4, 2, sharex=True)
    for j, joint in enumerate(("knee", "hip")):
        _band(ax[0, j], x, np.degrees(folded(trace.q_ref[:, j])), COLOURS["reference"],
              "reference")
        _band(ax[0, j], x, np.degrees(folded(trace.q[:, j])), COLOURS["actual"], "actual", "--")
        ax[0, j].set_ylabel(f"{joint} (deg)")
        _band(ax[1, j], x, np.degrees(folded(trace.q_ref[:, j] - trace.q[:, j])), "tab:red",
              "error")
        ax[1, j].axhline(0, color="black", lw=0.5)
        ax[1, j].set_ylabel(f"{joint} error (deg)")
        for m in (2 * j, 2 * j + 1):
            name = MUSCLES[m]
            for row, y in ((2, stim[:, m]), (3, trace.act[:, m])):
                _band(ax[row, j], x, folded(y), MUSCLE_COLOURS[name], name.replace("_", " "),
                      within=(0.0, 1.0))
        ax[2, j].set_ylabel("stimulation")
        ax[3, j].set_ylabel("activation")
        ax[3, j].set_xlabel("gait cycle (%)")
        for row in range(4):
            ax[row, j].legend(fontsize=7)
    fig.suptitle(f"{title} ({len(folded(trace.t))} strides; mean ± SD)")
    margins(fig, top=0.75, hspace=0.11, wspace=0.17)
    return fig


def _bars(ax, mask, y, height, colour, label) -> None:
    """Horizontal bars where ``mask`` (bins of 1 % of the cycle) is set."""
    bins = len(mask)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    spans = [(100.0 * a / bins, 100.0 * (b - a) / bins) for a, b in zip(edges[::2], edges[1::2],
                                                                         strict=True)]
    ax.broken_barh(spans, (y, height), color=colour, label=label)


def draw_emg(trace: Trace, stride_time: float, toe_off_pct: float, title: str,
             metrics: dict | None = None) -> Figure:
    """The paper's Fig. 3 with its EMG bars: per muscle group, the mean stimulation over the
    run's whole strides against % of the gait cycle (``evaluation.emg.mean_stride``, what the
    EMG score reads), the "on" threshold (ON_FRACTION of the group's peak), and beneath it
    the stimulation's "on" phases (colour) and the normal-gait EMG bursts (black, Perry 1992
    mapped onto the reference's toe off, dotted line); ``metrics``: the run's, for the
    Jaccard index in each panel's title."""
    table = load_emg_table()
    mean = mean_stride(trace.t, split_stimulations(np.nan_to_num(np.asarray(trace.u)[:, :2])),
                       stride_time)
    on, emg = on_masks(mean), table.masks(toe_off_pct, len(mean))
    x = 100.0 * (np.arange(len(mean)) + 0.5) / len(mean)
    fig = Figure(figsize=(8, 9))
    ax = fig.subplots(len(MUSCLES), 1, sharex=True)
    for m, name in enumerate(MUSCLES):
        a, c = ax[m], MUSCLE_COLOURS[name]
        peak = np.nanmax(mean[:, m]) if np.isfinite(mean[:, m]).any() else 0.0
        a.plot(x, mean[:, m], color=c, lw=1.2, label="mean stimulation")
        if peak > 0:
            a.axhline(ON_FRACTION * peak, color=c, lw=0.6, ls=":",
                      label=f"on: >= {100 * ON_FRACTION:g} % of peak")
        _bars(a, on[:, m], -0.12, 0.06, c, "stimulation on")
        _bars(a, emg[:, m], -0.22, 0.06, "black", "EMG (Perry 1992)")
        a.axvline(toe_off_pct, color="grey", lw=0.6, ls="--", label="toe off")
        a.set_ylim(-0.25, 1.03)
        a.set_ylabel("stimulation")
        j = (metrics or {}).get(f"emg_jaccard_{name}")
        a.set_title(name.replace("_", " ") + ("" if j is None else f": Jaccard {j:.2f}"),
                    fontsize=9)
        a.legend(loc="upper right", fontsize=6, ncol=3)
    ax[-1].set_xlabel("gait cycle (%)")
    ax[-1].set_xlim(0, 100)
    fig.suptitle(title)
    margins(fig, top=0.9, right=0.3, hspace=0.25)
    return fig


def comparison_figures(runs: dict, template, body_weight_n: float, out,
                       clearance: list[dict]) -> list[str]:
    """GRF over the stride (each row's mean and range over its strides after the first, the
    recording's mean and its stride-to-stride band), stimulation per row, and the reference's
    foot clearance before and after calibration (``contact_compare.clearance_rows``), into
    ``out`` (an ``io.OutputFolder`` or a folder path)."""
    from fes_mujoco.gait.reference import Scaling

    stride_time = template.stride_time
    first = next(iter(runs.values()))
    scale = Scaling.between(template, first.plant.subject).force
    x = np.linspace(0, 100, 101)
    fig = Figure(figsize=(9, 7))
    ax = fig.subplots(2, 1, sharex=True)
    for j, (axis, channel) in enumerate((("anterior-posterior", "grf_x"),
                                         ("vertical", "grf_z"))):
        rec = fold(first.trace.t, first.trace.grf_recorded[:, j], stride_time) / body_weight_n
        band = template.band(channel, x / 100)
        if band is not None:
            ax[j].fill_between(x, scale * band[0] / body_weight_n, scale * band[1] / body_weight_n,
                               color="black", alpha=0.25, label="recording's strides (range)")
        ax[j].plot(x, rec.mean(axis=0), color="black", lw=2, label="recorded (template)")
        for name, run in runs.items():
            if not run.plant.has_foot:  # a biped's trace is its right leg's
                continue
            f = fold(run.trace.t, run.trace.grf[:, j], stride_time) / body_weight_n
            ax[j].plot(x, f.mean(axis=0), label=f"{name} (mean)")
            ax[j].fill_between(x, f.min(axis=0), f.max(axis=0), alpha=0.12)
        ax[j].set_ylabel(f"{axis} GRF (BW)")
        ax[j].legend(fontsize=7)
    ax[1].set_xlabel("gait cycle (%)")
    fig.suptitle("Emergent against recorded GRF over the stride (strides after the first)")
    fig.tight_layout()
    save(fig, "grf_over_stride", out)

    shown = {k: r for k, r in runs.items() if not k.startswith("ceiling")}
    fig = Figure(figsize=(11, 3 * len(shown)))
    ax = fig.subplots(len(shown), 2, sharex=True, sharey=True, squeeze=False)
    for row, (name, run) in enumerate(shown.items()):
        stim = split_stimulations(np.nan_to_num(run.trace.u))
        for col, joint in enumerate(("knee", "hip")):
            for i, lab, c in ((2 * col, "flexor", COLOURS["flexor"]),
                              (2 * col + 1, "extensor", COLOURS["extensor"])):
                f = fold(run.trace.t, stim[:, i], stride_time)
                a = fold(run.trace.t, run.trace.act[:, i], stride_time)
                ax[row, col].plot(x, f.mean(axis=0), color=c, label=f"{lab} stimulation")
                ax[row, col].plot(x, a.mean(axis=0), color=c, ls="--", label="activation")
            ax[row, col].set_title(f"{name}: {joint}", fontsize=9)
            ax[row, col].set_ylim(0, 1)
        ax[row, 0].legend(fontsize=7)
    for col in range(2):
        ax[-1, col].set_xlabel("gait cycle (%)")
    fig.tight_layout()
    save(fig, "stimulation_by_plant", out)

    fig = Figure(figsize=(9, 2.6 * len(clearance)))
    ax = fig.subplots(len(clearance), 1, sharex=True, squeeze=False)
    for row, c in enumerate(clearance):
        phase, heel, toe = c["curves"]
        ax[row, 0].plot(100 * phase, 1000 * heel, label="heel side")
        ax[row, 0].plot(100 * phase, 1000 * toe, label="toe side")
        ax[row, 0].axhline(0, color="black", lw=1)
        ax[row, 0].set_ylabel("above floor (mm)")
        ax[row, 0].set_ylim(-70, 80)
        ax[row, 0].set_title(c["label"], fontsize=9)
        ax[row, 0].legend(fontsize=7)
    ax[-1, 0].set_xlabel("gait cycle (%)")
    fig.suptitle("The foot on the exact reference: before and after calibration")
    fig.tight_layout()
    save(fig, "reference_clearance", out)
    return ["grf_over_stride.png", "stimulation_by_plant.png", "reference_clearance.png"]


def envelope_figure(points: list[dict], stem, out=None) -> list[Path]:
    """SPEC 8's envelope: mean MAE and worst max error of each controller against the push,
    with the share of each window that the push leaves out of the muscles' reach beside."""
    from fes_mujoco.evaluation.targets import ENVELOPE_LOST_DEG

    points = sorted(points, key=lambda p: p["magnitude_nm"])
    x = np.array([p["magnitude_nm"] for p in points])
    controllers = [k for k in points[0] if isinstance(points[0][k], dict)]
    fig = Figure(figsize=(8, 10))
    ax = fig.subplots(3, 1, sharex=True)
    for ctrl in controllers:
        ax[0].plot(x, [p[ctrl]["mae_mean"] for p in points], "o-", label=ctrl)
        ax[1].plot(x, [p[ctrl]["max"] for p in points], "o-", label=ctrl)
    ax[0].set_ylabel("mean MAE over seeds (deg)")
    ax[0].set_yscale("log")
    ax[1].axhline(ENVELOPE_LOST_DEG, color="grey", ls=":", lw=1, label="lost leg")
    ax[1].set_ylabel("worst seed's max error (deg)")
    ax[1].set_yscale("log")
    width = 0.35 * np.min(np.diff(x)) if len(x) > 1 else 5.0
    shares = np.array([p["out_of_reach_share"] for p in points])
    ax[2].bar(x - width / 2, 100 * shares[:, 0], width, label="posterior window")
    ax[2].bar(x + width / 2, 100 * shares[:, 1], width, label="anterior window")
    ax[2].set_ylabel("out of the muscles' reach (% of window)")
    ax[2].set_xlabel("hip push (N·m)")
    for a in ax:
        a.legend(fontsize=8)
        for p in points:
            if p["factor"] is not None:
                a.axvline(p["magnitude_nm"], color="lightgrey", lw=0.5, zorder=0)
    labels = [f"{100 * p['factor']:.0f} %" if p["factor"] is not None else "paper"
              for p in points]
    for xi, lab in zip(x, labels, strict=True):
        ax[0].annotate(lab, (xi, ax[0].get_ylim()[1]), fontsize=7, ha="center", va="bottom",
                       annotation_clip=False)
    fig.suptitle("Disturbance envelope (replayed_grf)", y=0.995)
    fig.tight_layout()
    return save(fig, stem, out)
