"""Virtual patients: a population model sampled by seed, or a user's own patient table.

The population model (docs/decisions.md, "Cohorts (issue 17)", gives the reasoning; grades as
models/leg/README.md grades parameters: A literature, B literature-derived, C argued):

- **sex**: male with probability ``MALE_SHARE`` = 0.78, the share of men among people with a
  spinal cord injury (NSCISC, Spinal Cord Injury Facts and Figures at a Glance, 2023: about
  78 % of new cases). Grade A.
- **height** by sex: normal, NHANES 2015-2018 adults aged 20 and over (Fryar et al. 2021,
  Anthropometric reference data for children and adults: United States, 2015-2018, Vital
  Health Stat 3(46)): mean 1.753 m (men), 1.613 m (women); SD 0.076 and 0.071 m (read off the
  report's 5th-95th percentile span, 2 x 1.645 SD), truncated at ±2.5 SD. Grade A.
- **body mass** = BMI x height², BMI log-normal by sex with the same survey's means (29.1 and
  29.6 kg/m²) and a log-SD of 0.20 (its SD of about 6 kg/m²), truncated to ``BMI_BOUNDS``
  18.5-35 kg/m² (WHO's lower normal bound; the upper end of obesity class II, above which
  FES walking programmes do not enrol: an argued bound). Grade B.
- **segments**: Winter's fractions (``subject.WINTER_*``) times (1 + CV z), z standard normal
  truncated at ±2.5: lengths of thigh and shank CV 0.03 (segment-to-stature ratios vary by a
  few per cent between adults of one sex: ANSUR II, Gordon et al. 2014, Natick TR-15/007;
  grade B), masses of thigh and shank+foot CV 0.08 (Clauser, McConville & Young 1969,
  AMRL-TR-69-70: SDs of about 8 % of the mean segment-mass fraction over 13 cadavers;
  grade B). The foot keeps Winter's fractions (``replayed_grf`` lumps it into the shank).
- **FES strength**: uniform on ``STRENGTH_RANGE`` 0.3-1.0 of able-bodied voluntary strength
  (stimulated paralysed muscle is weaker than voluntary and varies widely with atrophy and
  electrode placement; SPEC 3.1's 0.7 lies inside it; argued, grade C).
- **fatigue time constant**: log-normal, median 30 s (SPEC 8's), log-SD 0.4, clipped to
  10-90 s (FES-evoked torque of paralysed muscle halves within one to a few minutes of
  stimulation; argued, grade C).
- **passive stiffness scale** (spasticity, eq 30's elastic terms): log-normal, median 1
  (Riener & Edrich's adults), log-SD 0.3, clipped to 0.5-2.5 (argued, grade C).
- **joint stops**: normal about SPEC 3's stops, knee flexion 140 ± 5 deg (clipped 125-150),
  knee extension -5 ± 2 deg (-10..0), thigh flexion 110 ± 6 deg (95-125), thigh extension
  -40 ± 4 deg (-50..-30): adults' passive ranges of motion vary by a few degrees (Soucie et
  al. 2011, Haemophilia 17:500, normal joint ranges of motion by age and sex); grade B.

Each patient is drawn from its own generator, ``numpy.random.default_rng([seed, index])``, so
patient i is the same in a cohort of 10 or of 10,000, and a cohort is deterministic per seed.

A user's table (CSV or Parquet) has a row per patient and the subject file's fields as
columns (``subject.SUBJECT_FIELDS``; ``mass_kg`` and ``height_m`` required), and optionally
``patient`` (an id: letters, digits, ``.``, ``_``, ``-``) and ``sex``; a bad row stops with the
subject file's error naming the file, the row (and the CSV's line) and the column, and a bad
header (a required column missing, one unknown or twice) names the CSV's line 1 or the
Parquet file's schema.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fes_mujoco import files
from fes_mujoco.errors import InputError
from fes_mujoco.patient import subject as sj
from fes_mujoco.patient.subject import REQUIRED_FIELDS, SUBJECT_FIELDS, Subject, subject_from_row

POPULATION_VERSION = 1  # bump when the model's distributions change
SEXES = ("male", "female")
MALE_SHARE = 0.78  # NSCISC 2023: share of men among new spinal cord injuries
HEIGHT_M = {"male": (1.753, 0.076), "female": (1.613, 0.071)}  # mean, SD (NHANES 2015-2018)
BMI_MEAN = {"male": 29.1, "female": 29.6}  # kg/m², NHANES 2015-2018
BMI_LOG_SD = 0.20  # log-SD of BMI (SD about 6 kg/m²)
BMI_BOUNDS = (18.5, 35.0)  # kg/m²
TRUNCATE_SD = 2.5  # normal draws are kept within this many SDs
LENGTH_CV = 0.03  # between-subject CV of Winter's length fractions (thigh, shank)
MASS_CV = 0.08  # between-subject CV of Winter's mass fractions (thigh, shank+foot)
STRENGTH_RANGE = (0.3, 1.0)  # FES strength factor, uniform
FATIGUE_TAU = (30.0, 0.4, 10.0, 90.0)  # s: median, log-SD, lowest, highest
PASSIVE_SCALE = (1.0, 0.3, 0.5, 2.5)  # median, log-SD, lowest, highest
# joint stops, deg: (mean, SD, lowest, highest)
STOPS_DEG = {"knee_max_rad": (140.0, 5.0, 125.0, 150.0), "knee_min_rad": (-5.0, 2.0, -10.0, 0.0),
             "hip_max_rad": (110.0, 6.0, 95.0, 125.0), "hip_min_rad": (-40.0, 4.0, -50.0, -30.0)}
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
TABLE_COLUMNS = ("patient", "sex", *(f for f in SUBJECT_FIELDS if f != "name"))
"""Columns of a patient table as written (``patients_table``): id, sex, every subject field."""


@dataclass(frozen=True)
class Patient:
    """One virtual patient: an id, sex ("male", "female" or "" when a table does not say) and
    the subject simulated."""

    id: str
    sex: str
    subject: Subject

    def parameters(self) -> dict:
        """The patient's columns of a cohort's table: id, sex and every subject field with
        the segments resolved (SI)."""
        s = self.subject.resolved()
        out = {"patient": self.id, "sex": self.sex}
        out.update({name: s[name] for name in TABLE_COLUMNS[2:]})
        for name in ("thigh_length_m", "shank_length_m", "thigh_mass_kg", "shank_foot_mass_kg",
                     "foot_mass_kg", "foot_length_m", "ankle_height_m"):
            out[name] = s[name.rsplit("_", 1)[0]]  # Winter's where the subject has none
        out["bmi"] = self.subject.mass_kg / self.subject.height_m ** 2
        return out


def _normal(rng: np.random.Generator, mean: float, sd: float, lo: float | None = None,
            hi: float | None = None) -> float:
    """A normal draw within ±TRUNCATE_SD (and [lo, hi]) by rejection."""
    lo = mean - TRUNCATE_SD * sd if lo is None else max(lo, mean - TRUNCATE_SD * sd)
    hi = mean + TRUNCATE_SD * sd if hi is None else min(hi, mean + TRUNCATE_SD * sd)
    while True:
        x = mean + sd * float(rng.standard_normal())
        if lo <= x <= hi:
            return x


def _lognormal(rng: np.random.Generator, median: float, log_sd: float, lo: float,
               hi: float) -> float:
    return float(min(max(median * math.exp(log_sd * float(rng.standard_normal())), lo), hi))


def sample_patient(index: int, seed: int = 0) -> Patient:
    """Patient ``index`` of the population drawn with ``seed`` (see the module docstring)."""
    rng = np.random.default_rng([int(seed), int(index)])
    sex = "male" if rng.random() < MALE_SHARE else "female"
    height = _normal(rng, *HEIGHT_M[sex])
    mu = math.log(BMI_MEAN[sex]) - 0.5 * BMI_LOG_SD ** 2  # a log-normal with that mean
    bmi = math.exp(_normal(rng, mu, BMI_LOG_SD, math.log(BMI_BOUNDS[0]),
                           math.log(BMI_BOUNDS[1])))
    mass = bmi * height ** 2

    def frac(value: float, cv: float) -> float:
        return value * (1.0 + _normal(rng, 0.0, cv))

    values = dict(
        mass_kg=mass, height_m=height,
        thigh_length_m=frac(sj.WINTER_THIGH_LENGTH, LENGTH_CV) * height,
        shank_length_m=frac(sj.WINTER_SHANK_LENGTH, LENGTH_CV) * height,
        thigh_mass_kg=frac(sj.WINTER_THIGH_MASS, MASS_CV) * mass,
        shank_foot_mass_kg=frac(sj.WINTER_SHANK_FOOT_MASS, MASS_CV) * mass,
        fes_strength=float(rng.uniform(*STRENGTH_RANGE)),
        fatigue_tau_s=_lognormal(rng, *FATIGUE_TAU),
        passive_scale=_lognormal(rng, *PASSIVE_SCALE))
    for name, (mean, sd, lo, hi) in STOPS_DEG.items():
        values[name] = math.radians(_normal(rng, mean, sd, lo, hi))
    key = f"p{index:05d}"
    return Patient(key, sex, Subject(name=key, source=f"population v{POPULATION_VERSION}, "
                                     f"seed {seed}", **values))


def sample_patients(n: int, seed: int = 0) -> list[Patient]:
    """Patients 0..n-1 of the population drawn with ``seed``."""
    return [sample_patient(i, seed) for i in range(n)]


def patients_table(patients: list[Patient]):
    """The patients as a pyarrow table of TABLE_COLUMNS (and ``bmi``), which ``load_patients``
    reads back to the same subjects."""
    import pyarrow as pa

    rows = [p.parameters() for p in patients]
    names = [*TABLE_COLUMNS, "bmi"]
    return pa.table({n: [r.get(n) for r in rows] for n in names})


def _check_id(value, path, row, line) -> str:
    text = "" if value is None else str(value).strip()
    if not _ID.fullmatch(text):
        raise InputError(f"patient id {text!r} is not a plain name", path=path, row=row,
                         line=line, column="patient",
                         expected="letters, digits, '.', '_' and '-' (at most 64)")
    return text


def _patient(values: dict, path: Path, row: int, line: int | None) -> Patient:
    values = dict(values)
    pid = values.pop("patient", None)
    pid = f"row{row:05d}" if pid is None or str(pid).strip() == "" else _check_id(
        pid, path, row, line)
    sex = values.pop("sex", None)
    sex = "" if sex is None else str(sex).strip().lower()
    if sex not in ("", *SEXES):
        raise InputError(f"sex is {sex!r}", path=path, row=row, line=line, column="sex",
                         expected="male, female or empty")
    values.pop("bmi", None)  # derived; written for reading, recomputed from mass and height
    values.setdefault("name", pid)
    return Patient(pid, sex, subject_from_row(values, path, row, line))


def load_patients(path: str | Path) -> list[Patient]:
    """A user's patient table, CSV or Parquet (by the suffix): a Patient per row; InputError
    naming the file, row, line and column of the first bad value."""
    path = Path(path)
    data = files.read_input(path, "patients", "a patient table (.csv or .parquet)")
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        try:
            # one thread: pyarrow's pool can abort the interpreter at exit after a read
            # (apache/arrow#34314, #50482); a patient table is small
            table = pq.read_table(io.BytesIO(data), use_threads=False)
        except Exception as exc:  # pyarrow raises its own types for a broken file
            raise InputError(f"not a Parquet table ({type(exc).__name__}: {exc})",
                             path=path) from None
        rows = [(i + 1, None, r) for i, r in enumerate(table.to_pylist())]
        header = table.column_names
        at = {"part": "schema"}  # where a header error is: a Parquet file's schema
    else:
        text = files.decode_text(data, path)
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = [h.strip() for h in (reader.fieldnames or [])]
        reader.fieldnames = header
        at = {"line": 1}  # a CSV's header line
        rows = []
        for i, r in enumerate(reader, start=1):
            if None in r:
                raise InputError(f"row has {len(header) + len(r[None])} fields", path=path,
                                 row=i, line=reader.line_num,
                                 expected=f"{len(header)} fields as in the header")
            if not "".join(v or "" for v in r.values()).strip():
                continue
            rows.append((i, reader.line_num, r))
    if not header:
        raise InputError("the table has no columns", path=path, **at,
                         expected="a header with " + " and ".join(REQUIRED_FIELDS))
    allowed = set(TABLE_COLUMNS) | {"name", "bmi"}
    for name in header:
        if name not in allowed:
            raise InputError(f"unknown column '{name}'", path=path, **at, column=name,
                             expected="patient, sex or a subject field: "
                                      + ", ".join(SUBJECT_FIELDS))
    if len(set(header)) != len(header):
        twice = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"column '{twice[0]}' appears twice", path=path, **at,
                         column=twice[0], expected="each column once")
    for required in REQUIRED_FIELDS:
        if required not in header:
            raise InputError(f"missing column '{required}'", path=path, **at,
                             expected="columns " + " and ".join(REQUIRED_FIELDS)
                             + " (the subject file's required fields)")
    if not rows:
        raise InputError("the table has no patients", path=path, expected="a row per patient")
    out, seen = [], {}
    for row, line, values in rows:
        patient = _patient(values, path, row, line)
        if patient.id in seen:
            raise InputError(f"patient id {patient.id!r} appears twice (rows {seen[patient.id]} "
                             f"and {row})", path=path, row=row, line=line, column="patient",
                             expected="each id once")
        seen[patient.id] = row
        out.append(replace(patient, subject=replace(patient.subject,
                                                    source=f"{path} row {row}")))
    return out
