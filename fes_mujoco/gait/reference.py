"""The run's reference signals sampled on the physics grid, scaled to the subject.

Everything a plant or a controller reads per step (desired joint angles with analytic velocity
and acceleration, the hip path, the recorded GRF and COP) is evaluated from the template in
vectorised blocks and kept as one array (``ReferenceTable.matrix``, what compiled code reads) and,
for each field read by name, a Python list, so a step reads floats, not numpy scalars.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fes_mujoco.gait.template import GaitTemplate
from fes_mujoco.patient.subject import Subject

BLOCK_S = 2.0  # s of reference evaluated at a time
# Template blocks kept per process (about 0.64 MB each at 0.5 ms): a validate's worker asks
# for 33 on the shipped recording (the right leg's channels and the biped's left ones, up to
# the longest scenario); 16 made it evaluate the Fourier series again for most runs.
CACHED_BLOCKS = 64
HIP_REFERENCES = ("thigh", "hip_flexion")  # template channel tracked as the hip angle
GRF_CHANNELS = ("grf_x", "grf_z")  # the template channels of the recorded GRF (right foot)
LEFT_GRF_CHANNELS = ("grf_x_left", "grf_z_left")  # the left foot's, in its own stride
FIELDS = ("knee", "knee_d", "knee_dd", "hip", "hip_d", "hip_dd", "hip_x", "hip_vx", "hip_ax",
          "hip_z", "hip_vz", "hip_az", "grf_x", "grf_z", "cop_rel", "ankle", "ankle_d", "ankle_dd",
          "ankle_moment")
"""The reference's fields (rad, rad/s, rad/s²; m, m/s, m/s²; N; m; rad, rad/s, rad/s²; N·m):
the rows of ``ReferenceTable.matrix``. Ankle: the recorded angle (+ = dorsiflexion) with its
analytic derivatives, or the subject's orthosis angle held when the gait has no ankle channel
(``ReferenceTable.has_ankle``); its moment on the foot (+ = dorsiflexing) where the table was
given one (``ankle_moment``; else 0)."""
# each field's row of the matrix, as plain ints for compiled code
(R_KNEE, R_KNEE_D, R_KNEE_DD, R_HIP, R_HIP_D, R_HIP_DD, R_HIP_X, R_HIP_VX, R_HIP_AX, R_HIP_Z,
 R_HIP_VZ, R_HIP_AZ, R_GRF_X, R_GRF_Z, R_COP, R_ANKLE, R_ANKLE_D, R_ANKLE_DD,
 R_ANKLE_MOMENT) = (FIELDS.index(f) for f in FIELDS)


@dataclass(frozen=True)
class Scaling:
    """Template to subject: forces by body mass, positions by leg length."""

    force: float
    length: float

    @staticmethod
    def between(template: GaitTemplate, subject: Subject) -> Scaling:
        leg = template.provenance.get("leg_length_m")
        return Scaling(subject.mass_kg / template.body_mass_kg,
                       subject.leg_length / leg if leg else 1.0)


class ReferenceTable:
    """Reference values at t = t0 + k dt for step index k (grown on demand)."""

    FIELDS = FIELDS

    def __init__(self, template: GaitTemplate, subject: Subject, dt: float,
                 hip_reference: str = "thigh", t0: float = 0.0, frame_speed: float = 0.0,
                 ankle_moment: Callable[[dict], np.ndarray] | None = None,
                 cop_offset: float = 0.0, grf_channels: tuple[str, str] = GRF_CHANNELS,
                 side: str = "") -> None:
        if hip_reference not in HIP_REFERENCES:
            raise ValueError(f"hip_reference must be one of {HIP_REFERENCES}, "
                             f"not {hip_reference!r}")
        if hip_reference + side not in template.channels:
            raise ValueError(f"the gait template has no '{hip_reference + side}' channel")
        if side not in ("", "_left") or "knee" + side not in template.channels:
            raise ValueError(f"the gait template has no '{'knee' + side}' channel")
        self.side = side
        """The angle channels' suffix: "" the right leg's, "_left" the left's own (in its
        own stride)."""
        self.template, self.dt, self.t0 = template, dt, t0
        self.frame_speed = frame_speed
        """Forward speed added to the hip path, m/s (a calibration's; 0: as recorded)."""
        self.cop_offset = cop_offset
        """Taken off the recorded COP, m (a calibration's force-plate offset; 0: as recorded)."""
        self.ankle_moment_of = ankle_moment
        """The recorded ankle moment from the other fields' samples (a plant's foot inverse
        dynamics, ``dynamics.recorded_ankle_moment``); None: the field is 0."""
        self.hip_reference = hip_reference
        missing = [c for c in grf_channels if c not in template.channels]
        if missing:
            raise ValueError(f"the gait template has no '{missing[0]}' channel")
        self.grf_channels = tuple(grf_channels)
        """The template channels of the recorded GRF (x, z): the right foot's, or the left's
        (``grf_x_left``, ``grf_z_left``: the biped's left leg, in its own stride)."""
        self.scaling = Scaling.between(template, subject)
        self.has_ankle = "ankle" + side in template.channels
        self._ankle_held = subject.orthosis_angle_rad
        self.n = 0
        self._blocks: list[np.ndarray] = []
        self._matrix = np.empty((len(self.FIELDS), 0))

    def __getattr__(self, name: str) -> list:
        """A field's list (``ref.knee``: every index so far, plain floats), made the first
        time it is read: the compiled loop reads ``matrix`` alone, so a run converts only the
        fields something reads one by one (the same floats: the matrix's); ``extend_with``
        grows it in place from then on."""
        if name not in FIELDS or "_blocks" not in self.__dict__:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        values = self.matrix()[FIELDS.index(name)].tolist()
        self.__dict__[name] = values
        return values

    @property
    def stride_steps(self) -> int:
        """Physics steps in one stride of the template."""
        return int(round(self.template.stride_time / self.dt))

    def ensure(self, k: int) -> None:
        """Make index k available."""
        if k < self.n:
            return
        block = max(int(round(BLOCK_S / self.dt)), k + 1 - self.n)
        t = self.t0 + self.dt * np.arange(self.n, self.n + block)
        self.extend_with(self.sample(t))
        self.n += block

    def extend_with(self, values: dict) -> None:
        made = self.__dict__
        for name in self.FIELDS:
            if name in made:  # a list read already grows with the table
                made[name].extend(values[name].tolist())
        self._blocks.append(np.array([values[name] for name in self.FIELDS], dtype=float))

    def matrix(self) -> np.ndarray:
        """(len(FIELDS), n) every field at every index so far, FIELDS order (for compiled
        code; the same floats as the lists)."""
        if self._matrix.shape[1] != self.n:
            blocks = self._blocks
            self._matrix = blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=1)
            self._blocks = [self._matrix]
        return self._matrix

    def field(self, name: str) -> np.ndarray:
        """One field at every index so far, the row of ``matrix`` (a view: the same floats as
        the field's list; index it for the steps wanted)."""
        return self.matrix()[FIELDS.index(name)]

    def values(self, k: int, names) -> tuple[float, ...]:
        """The fields ``names`` at index k, plain floats: from their lists where something
        read them already, else from the matrix (the same floats), so that reading one index
        converts no field to a list."""
        self.ensure(k)
        made = self.__dict__
        if all(name in made for name in names):
            return tuple(made[name][k] for name in names)
        m = self.matrix()
        return tuple(float(m[FIELDS.index(name), k]) for name in names)

    def sample(self, t) -> dict:
        """Every field at times t (s), as arrays: the template's channels (``template_values``,
        shared by every subject on that template) scaled to the subject."""
        s = self.scaling
        raw = template_values(self.template, self.hip_reference, t, self.grf_channels,
                              self.side)
        out = {}
        for name in ("knee", "hip"):
            out[name], out[name + "_d"], out[name + "_dd"] = raw[name]
        for axis in ("x", "z"):
            x, v, a = raw[f"hip_{axis}"]
            out[f"hip_{axis}"] = s.length * x
            out[f"hip_v{axis}"] = s.length * v
            out[f"hip_a{axis}"] = s.length * a
        if self.frame_speed:
            out["hip_x"] = out["hip_x"] + self.frame_speed * np.asarray(t, dtype=float)
            out["hip_vx"] = out["hip_vx"] + self.frame_speed
        out["grf_x"] = s.force * raw["grf_x"]
        out["grf_z"] = s.force * raw["grf_z"]
        out["cop_rel"] = s.length * raw["cop_rel"]
        if self.cop_offset:
            out["cop_rel"] = out["cop_rel"] - self.cop_offset
        if self.has_ankle:
            out["ankle"], out["ankle_d"], out["ankle_dd"] = raw["ankle"]
        else:
            t = np.asarray(t, dtype=float)
            out["ankle"] = np.full(t.shape, self._ankle_held)
            out["ankle_d"], out["ankle_dd"] = np.zeros(t.shape), np.zeros(t.shape)
        out["ankle_moment"] = (np.zeros(np.shape(out["ankle"])) if self.ankle_moment_of is None
                               else np.asarray(self.ankle_moment_of(out), dtype=float))
        return out


_BLOCKS: OrderedDict = OrderedDict()  # (id(template), hip reference, GRF, times) -> values


def template_values(template: GaitTemplate, hip_reference: str, t,
                    grf_channels: tuple[str, str] = ("grf_x", "grf_z"), side: str = "") -> dict:
    """The template's channels at times t (s), unscaled: angles with two derivatives, the hip
    path with two, GRF and COP. The last CACHED_BLOCKS answers are kept per process, so runs of
    many subjects on one template (a cohort) evaluate its Fourier series once per block; the
    arrays are read-only (the same floats as evaluating afresh)."""
    t = np.asarray(t, dtype=float)
    key = (id(template), hip_reference, tuple(grf_channels), side, len(t),
           float(t[0]) if len(t) else 0.0, float(t[-1]) if len(t) else 0.0)
    hit = _BLOCKS.get(key)
    if hit is not None and hit[0] is template and np.array_equal(hit[1], t):
        _BLOCKS.move_to_end(key)
        return hit[2]
    out = {name: tuple(template.values(channel, t)) for name, channel in (
        ("knee", "knee" + side), ("hip", hip_reference + side), ("hip_x", "hip_x"),
        ("hip_z", "hip_z"))}
    for name, channel in zip(("grf_x", "grf_z", "cop_rel"), (*grf_channels, "cop_rel"),
                             strict=True):
        out[name] = template.value(channel, t)
    if "ankle" + side in template.channels:
        out["ankle"] = tuple(template.values("ankle" + side, t))
    for value in out.values():
        for a in (value if isinstance(value, tuple) else (value,)):
            a.flags.writeable = False
    _BLOCKS[key] = (template, t.copy(), out)
    while len(_BLOCKS) > CACHED_BLOCKS:
        _BLOCKS.popitem(last=False)
    return out
