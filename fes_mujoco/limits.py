"""The ranges the options must lie in, and the memory a run may take, checked before any work.

Each check raises ``InputError`` with one line: the option, its value, the range expected.
The memory of a run is estimated from its steps (``run_memory_bytes``, measured on the compiled
and the Python loop, with and without a recording) and a run above the limit is refused before
anything is allocated; ``--max-memory-gb`` (or ``$FES_MUJOCO_MAX_MEMORY_GB``) overrides the
default limit.
"""

from __future__ import annotations

import math
import os

from fes_mujoco.errors import InputError

GIB = 1 << 30
PHYSICS_DT_S = (5e-5, 0.002)  # s: 0.5 ms is SPEC's, 2 ms MuJoCo's default (docs/decisions.md)
CONTROL_DT_S = (5e-5, 0.05)  # s: 1 ms is the paper's; 50 ms is a 20 Hz stimulator
STRIDES = (1, 1000)  # per run: SPEC 8 uses 5, and 25 for fatigue
REPEATS = (1, 100)  # bench
SEEDS = (1, 100)  # --seeds: rows over seeds 0..N-1 (SPEC 12 uses 5)
DISTURBANCE_NM = (0.0, 1000.0)  # --disturbance-nm, N·m: the paper's push is 150
STRIDE_TIME_S = (0.6, 3.0)  # a walking stride; outside it a recording or template is refused
TOE_OFF_PHASE = (0.3, 0.9)  # fraction of the stride (walking: about 0.6)
# Memory of one run, bytes: what the interpreter, MuJoCo, numba and rerun take before the
# first step, then per control step (trace, scenario schedule), per physics step (the
# reference table) and per recorded control step (the encoded recording and its columns).
# Measured (peak RSS, 10 and 40 strides, time_varying): 2.4 kB a control step without and
# 3.7 kB with a recording at 2 physics steps each, 0.8 kB a physics step; these are rounded up.
MEMORY_BASE_BYTES = 512 << 20
BYTES_PER_CONTROL_STEP = 1536
BYTES_PER_PHYSICS_STEP = 1024
BYTES_PER_RECORDED_STEP = 2048
MAX_MEMORY_GB = 8.0  # default limit, or 3/4 of the machine's memory if that is less
MEMORY_ENV = "FES_MUJOCO_MAX_MEMORY_GB"


def check_range(option: str, value, lo, hi, unit: str = "", whole: bool = False):
    """``value`` if ``lo <= value <= hi`` (and a whole number when ``whole``), else one-line
    ``InputError`` naming the option."""
    u = f" {unit}" if unit else ""
    if whole:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
            value)
    if not ok or not lo <= value <= hi:
        kind = "a whole number" if whole else "a number"
        raise InputError(f"{option} = {value!r}{u} is out of range",
                         expected=f"{kind} from {lo:g} to {hi:g}{u}")
    return value


def check_rates(physics_dt: float, control_dt: float) -> None:
    """Both timesteps in range (the integer ratio is PlantConfig's check)."""
    check_range("physics timestep (--physics-dt)", physics_dt, *PHYSICS_DT_S, "s")
    check_range("control period (--control-dt)", control_dt, *CONTROL_DT_S, "s")


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit(gb: float | None = None) -> int:
    """The limit in bytes: ``gb`` if given, else ``$FES_MUJOCO_MAX_MEMORY_GB``, else 8 GB or
    3/4 of the machine's memory, whichever is less."""
    if gb is None and os.environ.get(MEMORY_ENV):
        text = os.environ[MEMORY_ENV]
        try:
            gb = float(text)
        except ValueError:
            raise InputError(f"{MEMORY_ENV}={text!r}", expected="a number of GB > 0") from None
    if gb is not None:
        check_range("memory limit (--max-memory-gb)", gb, 0.001, 1e6, "GB")
        return int(gb * GIB)
    limit = int(MAX_MEMORY_GB * GIB)
    phys = physical_memory()
    return min(limit, int(0.75 * phys)) if phys else limit


def run_memory_bytes(control_steps: int, substeps: int, recording: bool) -> int:
    """Estimated peak memory of one run, bytes."""
    per = BYTES_PER_CONTROL_STEP + substeps * BYTES_PER_PHYSICS_STEP
    if recording:
        per += BYTES_PER_RECORDED_STEP
    return MEMORY_BASE_BYTES + control_steps * per


def check_memory(control_steps: int, substeps: int, recording: bool, what: str,
                 limit_gb: float | None = None) -> int:
    """The estimate, or one-line ``InputError`` when it is above the limit."""
    need = run_memory_bytes(control_steps, substeps, recording)
    limit = memory_limit(limit_gb)
    if need > limit:
        raise InputError(f"{what} would need about {need / GIB:.1f} GB of memory "
                         f"({control_steps} control steps of {substeps} physics steps"
                         f"{', recorded' if recording else ''}), over the {limit / GIB:.1f} GB "
                         "limit", expected="fewer strides or a longer timestep, or a higher "
                         "--max-memory-gb")
    return need

# What a run writes, bytes, for the free-space check before work (measured: a recording about
# 0.56 kB a control step, a figure 0.18-0.3 MB, a result 5 kB): rounded up.
OUTPUT_BYTES_PER_RECORDED_STEP = 800
OUTPUT_BYTES_PER_FIGURE = 400 << 10
OUTPUT_BYTES_PER_RESULT = 20 << 10
# A cohort's run: its row in a part and in runs.parquet (about 4 kB each, zstd) and its share of
# the report; a trace (--traces) about 0.7 kB a control step (zstd Parquet): rounded up.
OUTPUT_BYTES_PER_COHORT_RUN = 16 << 10
OUTPUT_BYTES_PER_TRACE_STEP = 1024
PATIENTS = (1, 100000)  # cohort --patients
POPULATION_SEED = (0, 2**32 - 1)  # cohort --population-seed (numpy's seed range)
WORKERS = (0, 1024)  # --workers: 0 runs in this process
BATCH_RUNS = (1, 10000)  # cohort --batch-runs
RRD_WORST = (0, 100)  # cohort --rrd-worst
