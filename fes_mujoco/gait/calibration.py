"""The floor and the foot calibrated from the recording itself (SPEC 4.3), for any recording.

The contact plants put the leg on the recorded hip path with the recorded joint angles; a floor
only works if the foot those angles carry meets it where the recording's foot met its floor.
This module finds that foot from the recording's own stance: the leg's forward kinematics (the
subject's thigh and shank, the reference's hip path, hip, knee and ankle angles) give the ankle
centre and the foot's pitch at every instant, and the centre of pressure (COP) tells where the
foot touched. The foot is a rigid body with two rounded contacts that carry it, a heel and a
forefoot, each a circle in the sagittal plane (a sphere in MuJoCo) whose lowest point touches
the floor, so the contact rolls as the foot pitches (the foot's roll-over shape, Hansen,
Childress & Knox 2004, Clin Biomech 19:407, found circular in gait). Over the stance the COP is
the lowest point of the heel circle while the foot pitches toes-up (loading), lies between the
two while the foot is flat, and is the lowest point of the forefoot circle after heel-off. That
is linear in the circles' centres (x forward, z up, in the foot frame at the ankle) and in the
floor height plus each radius, so one least-squares fit gives them: every sample's contact
height counts the same, a COP position by its load (the COP of a light load is poorly known).

A rolling circle cannot also be where the recording's foot first and last touched: at heel
strike the rigid heel circle is still some millimetres above the floor (the heel's back edge
strikes while the foot pitches 20-25 deg toes-up), and at toe off the forefoot circle lifts
before the shoe's tip leaves. Where it misses by more than EDGE_TOLERANCE, a small edge contact
(radius FIXED_RADIUS) is put where the recording's COP was at that instant: the heel's back edge
and the toe's tip, each touching only around its event.

Only floor + radius is identifiable from kinematics and COP: a floor lower by d with radii larger
by d puts the same contact points in the same places. The floor height is therefore taken from
the recording where it has it (the COP's height, ``GaitTemplate.floor_height``), else from the
subject's static ankle height above the sole at foot-flat; either way the contact is the same.

The frame speed is the forward speed that keeps the ankle still while the foot is flat: the belt
speed of a treadmill recording in its lab frame, a few mm/s of residual in a belt-frame one.

Everything is SI (m, rad, m/s), in the subject-scaled reference's frame (x forward, z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fes_mujoco.errors import InputError
from fes_mujoco.gait.readers import STANCE_THRESHOLD_N
from fes_mujoco.gait.reference import ReferenceTable
from fes_mujoco.gait.template import GaitTemplate
from fes_mujoco.patient.foot import FIXED_RADIUS, FootGeometry
from fes_mujoco.patient.subject import Subject

FLAT_RAD = math.radians(4.0)  # foot pitch within this of level counts as foot-flat
SAMPLE_DT = 0.001  # s, grid of one stride on which the fit runs
MIN_RADIUS = 0.005  # m, smallest contact radius the fit may return
MIN_PHASE_SAMPLES = 20  # fewer loading (or heel-off) samples: that contact's radius is fixed
COP_WEIGHT = 1.0  # weight of a COP position against a floor-contact height, at peak load
EDGE_TOLERANCE = 0.002  # m, a rolling contact this far off the floor at its event gets an edge
LEVEL_STEP_RAD = math.radians(0.05)  # resolution of the level-pitch search (robust fit)
COP_MIN_LOAD = 0.1  # fraction of the stride's peak vertical GRF: a lighter load's COP is left out
EDGE_WINDOW_S = 0.05  # s of trusted COP beside an event that places its edge (robust fit)
ADOPT_GAIN = 0.001  # m: the robust fit is taken where its residual is lower by more than this
RESIDUAL_BOUND = 0.008  # m, RMS: a recording whose stance no fit explains within this is refused


@dataclass(frozen=True)
class StrideKinematics:
    """One stride of the reference put through the leg's forward kinematics (SI)."""

    phase: np.ndarray
    """Fraction of the stride."""
    t: np.ndarray
    ankle_x: np.ndarray
    """Ankle centre, reference frame, m."""
    ankle_z: np.ndarray
    pitch: np.ndarray
    """Foot pitch, rad, + = toes up: shank angle plus ankle angle."""
    cop_x: np.ndarray
    """COP, reference frame, m (nan in swing)."""
    grf_z: np.ndarray
    """Recorded vertical GRF, N."""
    stance: np.ndarray


def stride_kinematics(template: GaitTemplate, subject: Subject, hip_reference: str = "thigh",
                      ankle: bool = True, dt: float = SAMPLE_DT) -> StrideKinematics:
    """Forward kinematics of one reference stride on the subject's segments; ``ankle`` False
    holds the foot at the orthosis angle (a locked ankle)."""
    r = ReferenceTable(template, subject, dt, hip_reference)
    n = r.stride_steps
    r.ensure(n)
    def col(name):  # the field's floats (its list's), a copy
        return np.array(r.field(name)[:n])

    hip_x, hip_z, a, knee = col("hip_x"), col("hip_z"), col("hip"), col("knee")
    b = a - knee  # shank angle from the downward vertical, + = ankle ahead of the knee
    lt, ls = subject.thigh_length, subject.shank_length
    ax = hip_x + lt * np.sin(a) + ls * np.sin(b)
    az = hip_z - lt * np.cos(a) - ls * np.cos(b)
    foot = col("ankle") if ankle else np.full(n, subject.orthosis_angle_rad)
    fz = col("grf_z")
    stance = template.stance(np.arange(n) * dt) & (fz >= STANCE_THRESHOLD_N)
    cop = np.where(stance, hip_x + col("cop_rel"), np.nan)
    return StrideKinematics(np.arange(n) / n, np.arange(n) * dt, ax, az, b + foot, cop, fz,
                            stance)


def circle_height(k: StrideKinematics, circle, floor: float) -> np.ndarray:
    """Height above the floor of a foot circle's lowest point at each sample, m."""
    x, z, radius = circle
    return k.ankle_z + x * np.sin(k.pitch) + z * np.cos(k.pitch) - radius - floor


def contact_heights(k: StrideKinematics, g: FootGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Height above the floor of the lowest point of the heel side (heel circle or its edge)
    and of the toe side (forefoot circle or its tip) at each sample, m (negative: inside the
    floor)."""
    h = {name: circle_height(k, c, g.floor) for name, c in g.points()}
    heel = np.minimum(h["heel"], h["heel_edge"]) if "heel_edge" in h else h["heel"]
    toe = np.minimum(h["toe"], h["toe_tip"]) if "toe_tip" in h else h["toe"]
    return heel, toe


def calibrate(template: GaitTemplate, subject: Subject, hip_reference: str = "thigh",
              ) -> FootGeometry:
    """The foot and floor that make the recording's stance consistent (see the module
    docstring); InputError when the recording's stance does not fit a rigid foot."""
    if "ankle" not in template.channels:
        raise InputError("the gait has no ankle angle", path=template.provenance.get("source"),
                         column="ankle", expected="an ankle channel (ankle_angle_deg or "
                         "ankle_angle_r) to calibrate the foot from")
    k = stride_kinematics(template, subject, hip_reference)
    floor = None
    if template.floor_height is not None:
        floor = ReferenceTable(template, subject, SAMPLE_DT).scaling.length * \
            template.floor_height
    source = template.provenance.get("source")
    fits, error = {}, None
    for robust in (False, True):
        try:
            fits[robust] = fit_foot(k, floor, subject.ankle_height, robust)
        except InputError as exc:
            error = exc
    if not fits:
        raise InputError(error.problem, path=source, column=error.column,
                         expected=error.expected) from None
    # the recording's own fit unless the robust one explains the stance better by ADOPT_GAIN,
    # and of the two the first that a rigid foot on a flat floor can follow
    better = False not in fits or (True in fits and fits[False].residual_rms
                                   > fits[True].residual_rms + ADOPT_GAIN)
    order = [r for r in ((True, False) if better else (False, True)) if r in fits]
    for robust in order:
        problem = _misfit(k, fits[robust], robust)
        if problem is None:
            return fits[robust]
    raise InputError(_misfit(k, fits[order[0]], order[0]), path=source, expected=(
        f"at most {1000 * RESIDUAL_BOUND:.0f} mm RMS (a shod foot on a flat floor gives a few "
        "mm; the contact plants allow 8 mm of overlap, SPEC 13): check the ankle angle's sign "
        "and neutral, the COP's frame and units, and the forces' sync with the kinematics"))


def _misfit(k: StrideKinematics, g: FootGeometry, robust: bool = False) -> str | None:
    """Why a rigid foot on a flat floor cannot follow the recording's stance with geometry
    ``g`` (fitted ``robust`` or not), or None: the fit's residual (contact heights and COP) or
    the foot's clearance along the reference (its lowest contact's height above the floor
    through stance), RMS, above RESIDUAL_BOUND. Says where in stance it misses most: the phase
    with the largest RMS, its span in % of the stride and its largest miss."""
    level = phases(k, g.level_pitch)
    if g.residual_rms > RESIDUAL_BOUND:
        what = (f"the foot and floor fitted to the stance miss it by {1000 * g.residual_rms:.1f}"
                " mm RMS (contact heights and COP)")
        errors = _errors(k, g, *level, _trusted(k) if robust else None)

        def miss(e):
            return f"off by {1000 * abs(e):.0f} mm"
    else:
        low = np.minimum(*contact_heights(k, g))
        rms = float(np.sqrt(np.mean(low[k.stance] ** 2)))
        if rms <= RESIDUAL_BOUND:
            return None
        what = (f"the fitted foot along the recorded stance is {1000 * rms:.1f} mm RMS off the "
                "floor (its lowest contact)")
        flat, idx = np.flatnonzero(level[1]), np.flatnonzero(k.stance)
        errors = [(name, sel, low[sel]) for name, sel in (
            ("loading", idx[idx < flat[0]]), ("push-off", idx[idx > flat[-1]]),
            ("foot-flat", idx[(idx >= flat[0]) & (idx <= flat[-1])]))]

        def miss(e):
            return f"{1000 * abs(e):.0f} mm {'into' if e < 0 else 'above'} the floor"
    parts = {}
    for name, i, e in errors:
        parts.setdefault(name, ([], []))
        parts[name][0].append(i)
        parts[name][1].append(e)
    parts = {n: tuple(np.concatenate(v) for v in p) for n, p in parts.items()}
    rms = {n: float(np.sqrt(np.mean(e ** 2))) for n, (_, e) in parts.items() if e.size}
    name = max(rms, key=rms.get)
    i, e = parts[name]
    j = int(np.argmax(np.abs(e)))
    return (f"{what}, worst in {name} ({100 * k.phase[i.min()]:.0f}-{100 * k.phase[i.max()]:.0f}"
            f" % of the stride: {1000 * rms[name]:.1f} mm RMS, {miss(e[j])} at "
            f"{100 * k.phase[i[j]]:.0f} %)")


def fit_foot(k: StrideKinematics, floor: float | None, ankle_height: float,
             robust: bool = False) -> FootGeometry:
    """Fit the heel and forefoot circles and the frame speed to one stride's kinematics and
    COP, for a floor at ``floor`` (None: ``ankle_height`` below the foot-flat ankle).

    As recorded (``robust`` False): the foot is level at pitch 0 and the COP is where the foot
    touched. ``robust``: what labs get wrong is fitted or left out: the level pitch is the
    centre of the band the stance foot rotates least in (``level_pitch``), the COP of a load
    under COP_MIN_LOAD of the stride's peak is not used, a COP offset common to heel and
    forefoot is fitted where both roll (identifiable: the contact heights fix the circles), and
    each edge sits where the loaded COP next to its event extrapolates to."""
    st = k.stance
    if st.sum() < 3 * MIN_PHASE_SAMPLES:
        raise InputError("too little stance to calibrate the foot from", column="grf")
    idx = np.flatnonzero(st)
    level = level_pitch(k) if robust else 0.0
    loading, flat, heel_off = phases(k, level)
    if not flat.any():
        raise InputError("the foot is never flat in stance", column="ankle",
                         expected=f"a foot pitch within {math.degrees(FLAT_RAD):.0f} deg of "
                         "level at some point of stance")
    w = k.grf_z
    # the frame speed that keeps the ankle still while the foot is flat: minus the slope of a
    # force-weighted straight line through its forward position
    tf, xf, wf = k.t[flat], k.ankle_x[flat], w[flat]
    tm, xm = np.average(tf, weights=wf), np.average(xf, weights=wf)
    frame_speed = -float(np.sum(wf * (tf - tm) * (xf - xm)) / np.sum(wf * (tf - tm) ** 2))
    if floor is None:
        floor = float(np.average(k.ankle_z[flat], weights=wf)) - ankle_height
        source = "fit (floor at the subject's static ankle height below the foot-flat ankle)"
    else:
        source = "fit (floor at the recording's COP height)"
    if not robust:
        heel = _fit_circle(k, loading, flat, floor, "heel")
        toe = _fit_circle(k, heel_off, flat, floor, "toe")
        resid = _residual(k, FootGeometry(heel, toe, floor), loading, flat, heel_off)
        edges = [_edge(k, heel, floor, idx[0]), _edge(k, toe, floor, idx[-1])]
        return FootGeometry(heel, toe, floor, frame_speed, source, resid, *edges)
    trusted = _trusted(k)
    if _rolls(k, loading) and _rolls(k, heel_off):
        heel, toe, offset = _fit_circles(k, loading, heel_off, flat, floor, trusted)
    else:  # one side too short to see its curvature: the offset is not identifiable
        heel = _fit_circle(k, loading, flat, floor, "heel", trusted)
        toe = _fit_circle(k, heel_off, flat, floor, "toe", trusted)
        offset = 0.0
    source += (f"; robust: the foot level at pitch {math.degrees(level):+.1f} deg, the COP "
               f"offset {1000 * offset:+.1f} mm, the COP of loads under "
               f"{100 * COP_MIN_LOAD:.0f} % of the peak left out")
    g = FootGeometry(heel, toe, floor, frame_speed, source, None, level_pitch=level,
                     cop_offset=offset)
    resid = _residual(k, g, loading, flat, heel_off, trusted)
    edges = [_edge(k, circle, floor, i, _event_cop(k, trusted, i, offset))
             for circle, i in ((heel, idx[0]), (toe, idx[-1]))]
    return FootGeometry(heel, toe, floor, frame_speed, g.source, resid, *edges, level, offset)


def level_pitch(k: StrideKinematics) -> float:
    """The foot's pitch with its sole level, rad: the centre of the pitch band 2 FLAT_RAD wide
    in which the stance foot spends the most samples (its least-rotating interval: foot-flat),
    found to LEVEL_STEP_RAD (the mean of the centres that tie)."""
    p = k.pitch[k.stance]
    centres = np.arange(p.min(), p.max() + LEVEL_STEP_RAD, LEVEL_STEP_RAD)
    counts = band_counts(p, centres, FLAT_RAD)
    return float(np.mean(centres[counts == counts.max()]))


def band_counts(p: np.ndarray, centres: np.ndarray, half: float) -> np.ndarray:
    """Per centre c, how many of ``p`` have ``abs(p - c) <= half`` (the floats as computed):
    ``(np.abs(p[None, :] - centres[:, None]) <= half).sum(axis=1)`` without the
    (centres x samples) array. p - c rounds monotonically in p, so over the sorted samples
    the band is one run of indices; its ends, first found by bisection on c -+ half, are
    moved until the computed test holds exactly there (the same counts)."""
    if not (np.isfinite(p).all() and np.isfinite(centres).all()):
        return (np.abs(p[None, :] - centres[:, None]) <= half).sum(axis=1)
    sp, n = np.sort(p), len(p)

    def first(below, start):
        """Per centre, the first sorted index whose sample is not ``below`` it (monotone)."""
        i = np.clip(start, 0, n)
        while True:  # back while the one before is not below, on while this one is
            back = (i > 0) & ~below(sp[np.maximum(i - 1, 0)], centres)
            on = (i < n) & ~back & below(sp[np.minimum(i, n - 1)], centres)
            if not (back.any() or on.any()):
                return i
            i = i - back + on

    lo = first(lambda x, c: x - c < -half, np.searchsorted(sp, centres - half, "left"))
    hi = first(lambda x, c: x - c <= half, np.searchsorted(sp, centres + half, "right"))
    return hi - lo


def phases(k: StrideKinematics, level: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(loading, flat, heel-off) masks of stance: the foot pitched toes-up by more than FLAT_RAD
    from ``level`` before its flattest instant, within FLAT_RAD of it, toes-down by more after."""
    st = k.stance
    idx = np.flatnonzero(st)
    rel = k.pitch - level
    flattest = idx[np.argmin(np.abs(rel[idx]))]
    i = np.arange(len(k.t))
    flat = st & (np.abs(rel) <= FLAT_RAD)
    loading = st & (rel > FLAT_RAD) & (i < flattest)
    heel_off = st & (rel < -FLAT_RAD) & (i > flattest)
    return loading, flat, heel_off


def _rolls(k: StrideKinematics, rolling: np.ndarray) -> bool:
    """Whether a contact rolls long and far enough to show its curvature."""
    return bool(rolling.sum() >= MIN_PHASE_SAMPLES and np.ptp(k.pitch[rolling]) > FLAT_RAD) \
        if rolling.any() else False


def _edge(k: StrideKinematics, circle, floor: float, i: int,
          cop: float | None = None) -> tuple | None:
    """An edge contact at the COP of sample ``i`` (a heel strike or toe off; ``cop``: that
    COP's estimate ahead of the ankle, m, else the recorded one), touching the floor there,
    where ``circle`` misses it by more than EDGE_TOLERANCE; else None."""
    if circle_height(k, circle, floor)[i] <= EDGE_TOLERANCE:
        return None
    c, s = math.cos(k.pitch[i]), math.sin(k.pitch[i])
    dx = k.cop_x[i] - k.ankle_x[i] if cop is None else cop  # the contact, from the ankle
    dz = floor - k.ankle_z[i]
    x, z = dx * c + dz * s, -dx * s + dz * c  # in the foot frame
    r = FIXED_RADIUS  # the centre is r above the contact, along the floor's normal
    return (float(x + r * s), float(z + r * c), r)


def _event_cop(k: StrideKinematics, trusted: np.ndarray, i: int, offset: float) -> float:
    """The COP ahead of the ankle at event sample ``i``, m: a force-weighted straight line in
    time through the trusted COP within EDGE_WINDOW_S of the trusted sample nearest the event,
    less the COP offset."""
    j = np.flatnonzero(trusted)
    near = j[np.argmin(np.abs(j - i))]
    sel = j[np.abs(k.t[j] - k.t[near]) <= EDGE_WINDOW_S]
    rel = k.cop_x[sel] - k.ankle_x[sel] - offset
    if sel.size < 2:
        return float(rel[0])
    slope, at = np.polyfit(k.t[sel] - k.t[i], rel, 1, w=np.sqrt(k.grf_z[sel]))
    return float(at)


def _fit_circle(k: StrideKinematics, rolling: np.ndarray, flat: np.ndarray, floor: float,
                name: str, cop_ok: np.ndarray | None = None) -> tuple[float, float, float]:
    """One contact circle (centre x, z in the foot frame, radius): while it carries the foot
    (``rolling``) the COP is below its centre and its lowest point is on the floor; while the
    foot is flat its lowest point is on the floor. Force-weighted least squares; ``cop_ok``:
    the samples whose COP counts (None: all)."""
    c, s, w = np.cos(k.pitch), np.sin(k.pitch), k.grf_z
    wx = COP_WEIGHT * w / np.max(w)
    # unknowns: centre x, centre z, floor + radius
    a, y, wts = _contact_rows(k, c, s, wx, rolling, flat, cop_ok)
    sw = np.sqrt(wts)
    if _rolls(k, rolling):
        (x, z, level), *_ = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)
        radius = level - floor
    else:  # too little rolling to see the curvature: a small circle under the COP
        radius = FIXED_RADIUS
        sel = rolling if rolling.any() else flat
        if cop_ok is not None and (sel & cop_ok).any():
            sel = sel & cop_ok
        x = float(np.average(k.cop_x[sel] - k.ankle_x[sel], weights=w[sel]))
        z = float(floor - np.average(k.ankle_z[sel], weights=w[sel]) + radius)
    _check_radius(radius, name)
    return float(x), float(z), float(radius)


def _contact_rows(k: StrideKinematics, c: np.ndarray, s: np.ndarray, wx: np.ndarray,
                  rolling: np.ndarray, flat: np.ndarray, cop_ok: np.ndarray | None):
    """(rows (m, 3), right-hand sides, weights) of one contact circle's least squares, in
    this order: per rolling sample j (in order) its COP row (when ``cop_ok`` is None or
    true at j: the COP ahead of the ankle is the centre's forward offset, ``(c, -s, 0)``,
    weight ``wx``) then its height row (floor + radius = ankle z + the centre's height,
    ``(-s, -c, 1)``, weight 1), then a height row per flat sample: what a loop appending
    them one by one gives, the same floats (gathered, negated, subtracted element by
    element)."""
    jr, jf = np.flatnonzero(rolling), np.flatnonzero(flat)
    m = len(jr)
    cop = np.stack([c[jr], -s[jr], np.zeros(m)], axis=1)
    height = np.stack([-s[jr], -c[jr], np.ones(m)], axis=1)
    keep = np.stack([np.ones(m, dtype=bool) if cop_ok is None else cop_ok[jr],
                     np.ones(m, dtype=bool)], axis=1)  # per sample: (COP row?, height row)
    rows = np.stack([cop, height], axis=1)[keep]
    rhs = np.stack([k.cop_x[jr] - k.ankle_x[jr], k.ankle_z[jr]], axis=1)[keep]
    wts = np.stack([wx[jr], np.ones(m)], axis=1)[keep]
    flat_rows = np.stack([-s[jf], -c[jf], np.ones(len(jf))], axis=1)
    return (np.concatenate([rows, flat_rows]), np.concatenate([rhs, k.ankle_z[jf]]),
            np.concatenate([wts, np.ones(len(jf))]))


def _check_radius(radius: float, name: str) -> None:
    if not radius >= MIN_RADIUS:
        raise InputError(f"the {name} contact fits a radius of {1000 * radius:.1f} mm",
                         column="cop", expected=f"a rounded {name} of at least "
                         f"{1000 * MIN_RADIUS:.0f} mm (is the floor height right?)")


def _fit_circles(k: StrideKinematics, loading: np.ndarray, heel_off: np.ndarray,
                 flat: np.ndarray, floor: float, cop_ok: np.ndarray) -> tuple:
    """(heel circle, forefoot circle, COP offset m): _fit_circle's rows for both circles with
    one unknown more, the offset common to every COP row, in one force-weighted least
    squares."""
    c, s, w = np.cos(k.pitch), np.sin(k.pitch), k.grf_z
    wx = COP_WEIGHT * w / np.max(w)
    blocks, rhs, wts = [], [], []
    for side, rolling in ((0, loading), (1, heel_off)):  # each side's rows, as _fit_circle's
        rows, y, weight = _contact_rows(k, c, s, wx, rolling, flat, cop_ok)
        block = np.zeros((len(rows), 7))
        block[:, 3 * side: 3 * side + 3] = rows
        block[:, 6] = np.where(rows[:, 2] == 0.0, 1.0, 0.0)  # the offset: on the COP rows
        blocks.append(block)
        rhs.append(y)
        wts.append(weight)
    a, y, sw = np.concatenate(blocks), np.concatenate(rhs), np.sqrt(np.concatenate(wts))
    sol, *_ = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)
    circles = []
    for side, name in ((0, "heel"), (1, "toe")):
        x, z, level = sol[3 * side: 3 * side + 3]
        _check_radius(level - floor, name)
        circles.append((float(x), float(z), float(level - floor)))
    return circles[0], circles[1], float(sol[6])


def _trusted(k: StrideKinematics) -> np.ndarray:
    """The stance samples whose COP the robust fit uses: a load of at least COP_MIN_LOAD of
    the stride's peak."""
    return k.stance & (k.grf_z >= COP_MIN_LOAD * np.max(k.grf_z[k.stance]))


def _errors(k, g: FootGeometry, loading, flat, heel_off, cop_ok=None) -> list:
    """How far the fitted foot misses the recording, as (phase, sample indices, misses m): the
    height of the carrying contact's lowest point above the floor and its distance from the
    COP (less the geometry's COP offset; ``cop_ok``: the samples whose COP counts, None: all)."""
    heel_h, toe_h = contact_heights(k, g)
    c, s = np.cos(k.pitch), np.sin(k.pitch)
    out = []
    for name, sel, (x, z, _), h in (("loading", loading, g.heel, heel_h),
                                    ("push-off", heel_off, g.toe, toe_h)):
        out.append((name, np.flatnonzero(sel), h[sel]))
        cop = sel if cop_ok is None else sel & cop_ok
        out.append((name, np.flatnonzero(cop),
                    k.ankle_x[cop] + x * c[cop] - z * s[cop] - (k.cop_x[cop] - g.cop_offset)))
    out.append(("foot-flat", np.flatnonzero(flat), np.minimum(heel_h, toe_h)[flat]))
    return out


def _residual(k, g: FootGeometry, loading, flat, heel_off, cop_ok=None) -> float:
    """RMS over stance of how far the fitted foot misses the recording (``_errors``), m."""
    e = np.concatenate([e for _, _, e in _errors(k, g, loading, flat, heel_off, cop_ok)])
    return float(np.sqrt(np.mean(e ** 2)))


def clearance(template: GaitTemplate, subject: Subject, geometry: FootGeometry,
              ankle: bool = True, hip_reference: str = "thigh") -> dict:
    """How the foot meets the floor along the exact reference, m: per phase sample the heel
    side's and the toe side's lowest point above the floor; in stance, the lowest of the two
    (0 for a consistent reference: its RMS and range are the residual inconsistency); in
    swing, the smallest clearance, over all of it and over its middle half (mid-swing: the
    ends of swing run into the events, where the foot meets the floor by definition)."""
    k = stride_kinematics(template, subject, hip_reference, ankle)
    heel, toe = contact_heights(k, geometry)
    low = np.minimum(heel, toe)
    st = k.stance
    swing = np.flatnonzero(~st)
    mid = swing[len(swing) // 4: len(swing) - len(swing) // 4]
    return {"phase": k.phase, "heel": heel, "toe": toe, "stance": st,
            "stance_rms_m": float(np.sqrt(np.mean(low[st] ** 2))),
            "stance_min_m": float(low[st].min()), "stance_max_m": float(low[st].max()),
            "swing_min_m": float(low[swing].min()) if swing.size else math.nan,
            "midswing_min_m": float(low[mid].min()) if mid.size else math.nan,
            "min_heel_m": float(heel.min()), "min_toe_m": float(toe.min())}


def biped_clearance(template: GaitTemplate, subject: Subject, geometry: FootGeometry,
                    left_phase: float = 0.5, hip_reference: str = "thigh") -> dict:
    """Both feet along both references under one hip (SPEC 4.5), m: the right foot's
    ``clearance`` and the left's, its reference ``left_phase`` of a stride ahead, each foot's
    lowest point above the floor with the hip at its recorded height; where both are in stance
    (double support) the right's less the left's, whose RMS and range say how far the two
    references are from standing on one floor at once (0: a pelvis height puts both feet on
    it; else the legs, or the walker through them, take up the difference)."""
    c = clearance(template, subject, geometry, True, hip_reference)
    low, st = np.minimum(c["heel"], c["toe"]), c["stance"]
    shift = int(round(left_phase * len(low)))
    low_left, st_left = np.roll(low, -shift), np.roll(st, -shift)
    both = st & st_left
    diff = low[both] - low_left[both]
    stats = {k: v for k, v in c.items() if k.endswith("_m")}
    return {"right": stats, "left": stats,  # one template, one foot: the left is the right later
            "double_support_share": float(np.mean(both)),
            "double_support_mismatch_rms_m": float(np.sqrt(np.mean(diff ** 2)))
            if diff.size else math.nan,
            "double_support_mismatch_min_m": float(diff.min()) if diff.size else math.nan,
            "double_support_mismatch_max_m": float(diff.max()) if diff.size else math.nan}


MIN_DORSIFLEXION_SAMPLES = 20  # fewer samples of controlled dorsiflexion: no quasi-stiffness


def quasi_stiffness(ankle: np.ndarray, moment: np.ndarray, stance: np.ndarray) -> float:
    """The ankle's quasi-stiffness in controlled dorsiflexion, N·m/rad (Shamaei, Sawicki &
    Dollar 2013, PLoS ONE 8:e59935; Davis & DeLuca 1996): minus the least-squares slope of the
    ankle's moment on the foot (+ = dorsiflexing) against its angle (+ = dorsiflexion) over one
    stride's samples from foot-flat (the least dorsiflexion in the first half of stance, where
    the loading response's plantarflexion ends) to the most dorsiflexion of stance.
    InputError when that phase is too short or the moment does not resist the dorsiflexion."""
    idx = np.flatnonzero(stance)
    if idx.size < 3 * MIN_DORSIFLEXION_SAMPLES:
        raise InputError("too little stance for the ankle's quasi-stiffness", column="grf")
    first = idx[: idx.size // 2]
    start = first[np.argmin(ankle[first])]
    end = idx[np.argmax(ankle[idx])]
    sel = np.arange(start, end + 1)
    if sel.size < MIN_DORSIFLEXION_SAMPLES:
        raise InputError("the recorded ankle has no controlled dorsiflexion in stance",
                         column="ankle", expected="the ankle dorsiflexing after foot-flat")
    slope = np.polyfit(ankle[sel], moment[sel], 1)[0]
    if not slope < 0:
        raise InputError(f"the recorded ankle moment does not resist dorsiflexion (slope "
                         f"{slope:.1f} N·m/rad)", column="ankle",
                         expected="a plantarflexing moment growing with dorsiflexion")
    return float(-slope)
