"""The subject: body mass, height and the leg's segments, with Winter's fractions for gaps.

A subject file is TOML (our format, below), the ``segments.csv`` layout of the shared recording
(columns ``source,quantity,value,unit,method``), or a scaled OpenSim model ``.osim`` (the right
leg's segments and the body mass, ``opensim.leg_segments``; the height, which a model does not
hold, from the thigh and shank by Winter's fractions). Every value is SI (kg, m, rad).

TOML format (only ``mass_kg`` and ``height_m`` are required)::

    [subject]
    name = "opensim_subject01"
    mass_kg = 72.6
    height_m = 1.8034
    thigh_length_m = 0.45413       # hip to knee joint centre
    shank_length_m = 0.42507       # knee to ankle joint centre
    thigh_mass_kg = 8.984
    shank_foot_mass_kg = 5.0941    # shank plus foot
    foot_mass_kg = 1.5131          # the foot's share (on its own body where the ankle hinges)
    foot_length_m = 0.29153        # heel to toe
    ankle_height_m = 0.10834       # ankle centre above the sole
    fes_strength = 0.7             # stimulated / voluntary strength (SPEC 3.1)
    orthosis_mass_kg = 0.5
    orthosis_offset_m = 0.30       # below the knee
    orthosis_angle_rad = 0.0       # foot angle at the locked ankle, + = dorsiflexion
    knee_min_rad = -0.0873         # joint stops (SPEC 3, range of motion): knee -5..140 deg,
    knee_max_rad = 2.4435          # thigh (hip) -40..110 deg
    hip_min_rad = -0.6981
    hip_max_rad = 1.9199
    fatigue_tau_s = 30.0           # the muscles' fatigue time constant (SPEC 8's fatigue)
    passive_scale = 1.0            # factor on the passive tissue's elastic terms (spasticity)
"""

from __future__ import annotations

import csv
import io
import json
import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

from fes_mujoco import files
from fes_mujoco.constants import GRAVITY
from fes_mujoco.errors import InputError

DATA_DIR = Path(__file__).resolve().parents[1] / "data"  # files shipped with the package
DEFAULT_SUBJECT_FILE = DATA_DIR / "opensim_subject01.toml"  # the shipped default subject

# Winter (2009), Biomechanics and Motor Control of Human Movement, table 4.1 (fractions).
WINTER_THIGH_MASS = 0.100  # of body mass
WINTER_THIGH_LENGTH = 0.245  # of height
WINTER_THIGH_COM = 0.433  # of thigh length, from the hip
WINTER_THIGH_GYRATION = 0.323  # of thigh length, about the COM
WINTER_SHANK_FOOT_MASS = 0.061  # of body mass
WINTER_SHANK_LENGTH = 0.246  # of height
WINTER_SHANK_FOOT_COM = 0.606  # of shank length, from the knee
WINTER_SHANK_FOOT_GYRATION = 0.416  # of shank length, about the COM
WINTER_FOOT_LENGTH = 0.152  # of height
WINTER_ANKLE_HEIGHT = 0.039  # of height
WINTER_FOOT_MASS = 0.0145  # of body mass
WINTER_FOOT_COM = 0.5  # of the ankle-to-toe length, ahead of the ankle
WINTER_FOOT_GYRATION = 0.475  # of the ankle-to-toe length, about the COM
# Range of motion (SPEC 3): joint stops, a patient parameter.
KNEE_STOPS_RAD = (math.radians(-5.0), math.radians(140.0))  # knee flexion
HIP_STOPS_RAD = (math.radians(-40.0), math.radians(110.0))  # thigh (hip) flexion
FATIGUE_TAU_S = 30.0  # s, SPEC 8's fatigue time constant: 0.5 + 0.5 exp(-t / 30 s)
# Heel and toe contact points as fractions of foot length behind/ahead of the ankle; they give
# 6 cm and 20 cm for the shared subject's 29.2 cm foot (SPEC 4.3).
HEEL_FRACTION = 0.206
TOE_FRACTION = 0.686


@dataclass(frozen=True)
class Subject:
    """A subject's body and leg. Optional segment values left ``None`` come from Winter."""

    mass_kg: float
    """Whole-body mass, kg."""
    height_m: float
    """Standing height, m."""
    name: str = "subject"
    thigh_length_m: float | None = None
    """Hip to knee joint centre, m."""
    shank_length_m: float | None = None
    """Knee to ankle joint centre, m."""
    thigh_mass_kg: float | None = None
    shank_foot_mass_kg: float | None = None
    """Shank plus foot, kg."""
    foot_mass_kg: float | None = None
    """The foot's share of shank_foot_mass_kg, kg (its own body where the ankle hinges)."""
    foot_length_m: float | None = None
    ankle_height_m: float | None = None
    fes_strength: float = 0.7
    """Strength of stimulated muscle relative to voluntary (SPEC 3.1)."""
    orthosis_mass_kg: float = 0.5
    orthosis_offset_m: float = 0.30
    """Orthosis point mass below the knee, m."""
    orthosis_angle_rad: float = 0.0
    """Locked ankle angle, rad, + = dorsiflexion (0 = foot at right angles to the shank)."""
    knee_min_rad: float = KNEE_STOPS_RAD[0]
    """Knee stop in extension (hyperextension), rad (SPEC 3, range of motion)."""
    knee_max_rad: float = KNEE_STOPS_RAD[1]
    """Knee stop in flexion, rad."""
    hip_min_rad: float = HIP_STOPS_RAD[0]
    """Hip (thigh) stop in extension, rad."""
    hip_max_rad: float = HIP_STOPS_RAD[1]
    """Hip (thigh) stop in flexion, rad."""
    fatigue_tau_s: float = FATIGUE_TAU_S
    """Time constant of the muscles' fatigue in the ``fatigue`` scenario, s (SPEC 8: 30 s)."""
    passive_scale: float = 1.0
    """Factor on the elastic terms (d1, d3, d5) of eq 30's passive tissue: 1 = Riener &
    Edrich's adults, > 1 a stiffer (spastic) leg."""
    source: str = "in code"

    def __post_init__(self) -> None:
        validate(self)

    # Resolved segment values (Winter's fractions where the subject has none).
    @property
    def thigh_length(self) -> float:
        """Hip to knee, m."""
        return _or(self.thigh_length_m, WINTER_THIGH_LENGTH * self.height_m)

    @property
    def shank_length(self) -> float:
        """Knee to ankle, m."""
        return _or(self.shank_length_m, WINTER_SHANK_LENGTH * self.height_m)

    @property
    def thigh_mass(self) -> float:
        """kg."""
        return _or(self.thigh_mass_kg, WINTER_THIGH_MASS * self.mass_kg)

    @property
    def shank_foot_mass(self) -> float:
        """kg."""
        return _or(self.shank_foot_mass_kg, WINTER_SHANK_FOOT_MASS * self.mass_kg)

    @property
    def foot_mass(self) -> float:
        """kg, part of shank_foot_mass."""
        return _or(self.foot_mass_kg, WINTER_FOOT_MASS / WINTER_SHANK_FOOT_MASS
                   * self.shank_foot_mass)

    @property
    def foot_length(self) -> float:
        """m."""
        return _or(self.foot_length_m, WINTER_FOOT_LENGTH * self.height_m)

    @property
    def ankle_height(self) -> float:
        """Ankle centre above the sole, m."""
        return _or(self.ankle_height_m, WINTER_ANKLE_HEIGHT * self.height_m)

    @property
    def weight_n(self) -> float:
        """Body weight, N."""
        return self.mass_kg * GRAVITY

    @property
    def leg_length(self) -> float:
        """Hip to sole with a straight knee, m."""
        return self.thigh_length + self.shank_length + self.ankle_height

    def resolved(self) -> dict:
        """Every field and resolved segment value, for results and recordings."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("thigh_length", "shank_length", "thigh_mass", "shank_foot_mass",
                     "foot_mass", "foot_length", "ankle_height"):
            out[name] = getattr(self, name)
        return out


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


# (field, lower, upper, unit) physical bounds used by validate().
_BOUNDS = {
    "mass_kg": (10.0, 300.0, "kg"),
    "height_m": (0.5, 2.6, "m"),
    "thigh_length_m": (0.1, 1.0, "m"),
    "shank_length_m": (0.1, 1.0, "m"),
    "thigh_mass_kg": (0.5, 60.0, "kg"),
    "shank_foot_mass_kg": (0.3, 30.0, "kg"),
    "foot_mass_kg": (0.1, 10.0, "kg"),
    "foot_length_m": (0.05, 0.5, "m"),
    "ankle_height_m": (0.02, 0.3, "m"),
    "fes_strength": (0.01, 2.0, ""),
    "orthosis_mass_kg": (0.0, 10.0, "kg"),
    "orthosis_offset_m": (0.0, 1.0, "m"),
    "orthosis_angle_rad": (-0.8, 0.8, "rad"),
    "knee_min_rad": (-0.5, 0.5, "rad"),  # the bounds keep every stop range non-empty
    "knee_max_rad": (1.0, 3.0, "rad"),
    "hip_min_rad": (-1.5, 0.0, "rad"),
    "hip_max_rad": (0.5, 2.5, "rad"),
    "fatigue_tau_s": (1.0, 3600.0, "s"),
    "passive_scale": (0.1, 10.0, ""),
}
BOUNDS = _BOUNDS  # public: a gait template's body mass and leg length are held to them too


def validate(subject: Subject, path: str | Path | None = None, lines: dict | None = None,
             row: int | None = None) -> None:
    """Raise InputError for a non-physical subject (non-finite, non-positive, out of range);
    ``lines``: each field's line in the file, ``row``: the subject's row of a patient table."""
    lines = lines or {}
    for name, (lo, hi, unit) in _BOUNDS.items():
        value = getattr(subject, name)
        if value is None:
            continue
        where = {"path": path, "line": lines.get(name), "column": name, "row": row}
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{name} is {value!r}", expected="a number", **where)
        if not math.isfinite(value):
            raise InputError(f"{name} is {value}", expected="a finite number", **where)
        if not lo <= value <= hi:
            raise InputError(f"{name} = {value} {unit} is not physical",
                             expected=f"{lo} to {hi} {unit}", **where)
    if not subject.foot_mass < subject.shank_foot_mass:
        raise InputError(f"the foot ({subject.foot_mass} kg) weighs as much as shank and foot "
                         f"({subject.shank_foot_mass} kg)", path=path, row=row,
                         line=lines.get("foot_mass_kg"), column="foot_mass_kg",
                         expected="a foot lighter than shank and foot together")
    if subject.thigh_mass + subject.shank_foot_mass >= subject.mass_kg:
        raise InputError("the leg segments weigh as much as the whole body", path=path,
                         row=row, line=lines.get("mass_kg"),
                         expected="thigh and shank+foot mass below the body mass")


# Quantities of the segments.csv layout we read, mapped to Subject fields, with their unit.
_SEGMENT_QUANTITIES = {
    "body_mass": ("mass_kg", "kg"),
    "height": ("height_m", "m"),
    "thigh_length_HJC_KJC": ("thigh_length_m", "m"),
    "shank_length_KJC_AJC": ("shank_length_m", "m"),
    "thigh_mass": ("thigh_mass_kg", "kg"),
    "foot_length_heel_to_toe_markers": ("foot_length_m", "m"),
    "ankle_height_static": ("ankle_height_m", "m"),
}
_SEGMENT_COLUMNS = ("source", "quantity", "value", "unit")


def load_subject(path: str | Path) -> Subject:
    """Read a subject from a TOML file, a ``segments.csv`` layout file or a scaled ``.osim``."""
    path = Path(path)
    if path.suffix.lower() == ".osim":
        return _load_osim(path)
    text = files.read_text(path, "subject", "a subject .toml or segments .csv")
    if path.suffix.lower() == ".csv":
        return _load_segments_csv(path, text)
    return _load_toml(path, text)


def _load_toml(path: Path, text: str | None = None) -> Subject:
    if text is None:
        text = files.read_text(path, "subject", "a subject .toml")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", path=path) from None
    table = doc.get("subject", doc)
    known = {f.name for f in fields(Subject)} - {"source"}
    lines = {}
    for number, line in enumerate(text.splitlines(), start=1):
        key = line.split("=", 1)[0].strip()
        if "=" in line and key and not key.startswith(("#", "[")):
            lines[key] = number
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"unknown field '{unknown[0]}'", path=path, line=lines.get(unknown[0]),
                         expected="one of " + ", ".join(sorted(known)))
    for required in ("mass_kg", "height_m"):
        if required not in table:
            raise InputError(f"missing field '{required}'", path=path, column=required,
                             expected="mass_kg and height_m in the [subject] table")
    values = dict(table)
    return _build(values, path, lines)


def _build(values: dict, path: Path, lines: dict, row: int | None = None) -> Subject:
    values.setdefault("name", path.stem)
    values["source"] = str(path)
    for name, value in values.items():
        if name in _BOUNDS and isinstance(value, int) and not isinstance(value, bool):
            values[name] = float(value)
    probe = Subject.__new__(Subject)  # validate with line numbers before the dataclass does
    for f in fields(Subject):
        object.__setattr__(probe, f.name, values.get(f.name, f.default))
    validate(probe, path, lines, row)
    return Subject(**values)


SUBJECT_FIELDS = tuple(f.name for f in fields(Subject) if f.name != "source")
"""The fields a subject file (or a row of a patient table) may set."""
REQUIRED_FIELDS = ("mass_kg", "height_m")
"""The fields a subject file (and a patient table's every row) must set."""


def subject_from_row(values: dict, path: str | Path, row: int, line: int | None = None,
                     ) -> Subject:
    """A subject from one row of a patient table (field -> value, numbers or text): the subject
    file's checks and errors, naming the table, the row (and its ``line`` in a text file) and
    the field. Empty cells (None or "") leave a field to its default."""
    path = Path(path)
    known = set(SUBJECT_FIELDS)
    out: dict = {}
    for name, raw in values.items():
        if name not in known:
            raise InputError(f"unknown field '{name}'", path=path, row=row, line=line,
                             column=name, expected="one of " + ", ".join(sorted(known)))
        if raw is None or (isinstance(raw, float) and math.isnan(raw)) or (
                isinstance(raw, str) and not raw.strip()):
            continue
        if name == "name":
            out[name] = str(raw).strip()
            continue
        if isinstance(raw, str):
            try:
                raw = float(raw)
            except ValueError:
                raise InputError(f"{name} is {raw!r}", path=path, row=row, line=line,
                                 column=name, expected="a number") from None
        out[name] = raw
    for required in REQUIRED_FIELDS:
        if required not in out:
            raise InputError(f"no {required}", path=path, row=row, line=line, column=required,
                             expected="mass_kg and height_m in every row")
    out.setdefault("name", f"{path.stem} row {row}")
    return _build(out, path, {name: line for name in out}, row)


def _load_segments_csv(path: Path, text: str) -> Subject:
    with io.StringIO(text, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise InputError("the file is empty", path=path, line=1,
                             expected="a header " + ",".join(_SEGMENT_COLUMNS))
        header = [h.strip() for h in header]
        missing = [c for c in _SEGMENT_COLUMNS if c not in header]
        if missing:
            raise InputError(f"missing column '{missing[0]}'", path=path, line=1,
                             expected="columns " + ",".join(_SEGMENT_COLUMNS))
        col = {name: header.index(name) for name in _SEGMENT_COLUMNS}
        values: dict = {}
        lines: dict = {}
        shank = foot = None
        seen: dict[str, int] = {}
        for row in reader:
            number = reader.line_num
            if not row or not "".join(row).strip():
                continue
            if len(row) < len(header):
                raise InputError(f"row has {len(row)} fields", path=path, line=number,
                                 expected=f"{len(header)} fields")
            quantity, unit = row[col["quantity"]].strip(), row[col["unit"]].strip()
            if quantity not in _SEGMENT_QUANTITIES and quantity not in ("shank_mass", "foot_mass"):
                continue
            try:
                value = float(row[col["value"]])
            except ValueError:
                raise InputError(f"value '{row[col['value']]}' of {quantity} is not a number",
                                 path=path, line=number, column="value") from None
            expected_unit = "kg" if quantity.endswith("mass") else "m"
            if quantity in _SEGMENT_QUANTITIES:
                expected_unit = _SEGMENT_QUANTITIES[quantity][1]
            if unit != expected_unit:
                raise InputError(f"{quantity} is in '{unit}'", path=path, line=number,
                                 column="unit", expected=f"'{expected_unit}'")
            if quantity in seen:
                raise InputError(f"quantity '{quantity}' appears twice (lines {seen[quantity]} "
                                 f"and {number})", path=path, line=number, column="quantity",
                                 expected="each quantity once")
            seen[quantity] = number
            if quantity == "shank_mass":
                shank = value
                lines["shank_foot_mass_kg"] = number
            elif quantity == "foot_mass":
                foot = value
                lines["shank_foot_mass_kg"] = lines["foot_mass_kg"] = number
            else:
                field = _SEGMENT_QUANTITIES[quantity][0]
                values[field] = value
                lines[field] = number
            if "name" not in values and row[col["source"]].strip():
                values["name"] = row[col["source"]].strip()
        if shank is not None:
            values["shank_foot_mass_kg"] = shank + (foot or 0.0)
        if shank is not None and foot is not None:
            values["foot_mass_kg"] = foot
    for required, quantity in (("mass_kg", "body_mass"), ("height_m", "height")):
        if required not in values:
            raise InputError(f"no row for quantity '{quantity}'", path=path, column="quantity",
                             expected=f"a '{quantity}' row")
    return _build(values, path, lines)


def subject_toml(subject: Subject) -> str:
    """The subject as a subject file (TOML, every field set; floats as Python writes them, so
    ``load_subject`` reads back the same numbers)."""
    lines = [f"# {subject.source}", "[subject]"]
    for name in SUBJECT_FIELDS:
        value = getattr(subject, name)
        if value is None:
            continue
        lines.append(f"{name} = {value!r}" if not isinstance(value, str)
                     else f"{name} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"


OSIM_SIDE = "r"  # the leg read from a model (the shared recording's is the right one)


def _load_osim(path: Path) -> Subject:
    """The subject of a scaled OpenSim model: body mass and one leg's segments as the model
    has them; height = (thigh + shank) / (WINTER_THIGH_LENGTH + WINTER_SHANK_LENGTH), since a
    model holds no height (1.791 m against the 1.803 m of the shared subject's scale setup);
    ankle height from Winter (a model's foot has no sole; the contact plants calibrate the
    foot to the recording)."""
    from fes_mujoco.patient.opensim import leg_segments, read_osim

    model = read_osim(path)
    values = leg_segments(model, OSIM_SIDE)
    values["height_m"] = (values["thigh_length_m"] + values["shank_length_m"]) / (
        WINTER_THIGH_LENGTH + WINTER_SHANK_LENGTH)
    values["name"] = model.name or path.stem
    return _build(values, path, {})


def default_subject() -> Subject:
    """The shared recording's subject (OpenSim subject01), shipped with the package."""
    subject = _load_toml(DEFAULT_SUBJECT_FILE)
    return replace(subject, source="fes_mujoco/data/opensim_subject01.toml")
