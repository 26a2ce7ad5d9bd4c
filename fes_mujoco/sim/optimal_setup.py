"""The optimal-control baseline (SPEC 7) set up for a plant: model, inputs, cached solution.

Solutions are cached under ``$FES_MUJOCO_CACHE`` (default ``~/.cache/fes-mujoco``) by a hash
of everything they depend on, so a validation run re-solves only when asked or when an input
changed. An entry carries its key, the shapes of u and x and their sha256; one that cannot be
read, is for another key, has the wrong lengths, non-finite values or u outside [-1, 1] is
reported once (naming the file), removed and solved again.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import sys
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from fes_mujoco import files
from fes_mujoco.constants import GRAVITY
from fes_mujoco.errors import InputError, OutputError
from fes_mujoco.sim.plants import Plant
from fes_mujoco_controllers.optimal import (
    LegModel,
    OcpInputs,
    OcpSolution,
    OpenLoop,
    solve,
)

OCP_DT = 0.01  # s, stimulation interval of the optimal solution
OPTIMAL_SCENARIOS = ("fixed", "time_varying")  # the paper's optimal-control rows
CACHE_VERSION = 1  # part of every key: bump when what a solution means changes
ENTRY_FORMAT = 2  # the file: u, x, meta, and entry with the key, shapes and sha256 of u and x
U_TOLERANCE = 1e-6  # |u| may exceed 1 by the solver's tolerance
SOLUTION_FIELDS = ("tracking_cost", "activation_cost", "defect", "solve_s", "iterations",
                   "status", "variables", "constraints")


def cache_dir() -> Path:
    return Path(os.environ.get("FES_MUJOCO_CACHE", Path.home() / ".cache" / "fes-mujoco"))


def leg_model(plant: Plant) -> LegModel:
    """The plant's nominal model with known parameters (what the optimiser may use)."""
    g, p = plant.geometry, plant.muscles.params
    return LegModel(g.thigh_mass, g.thigh_length, g.thigh_com, g.thigh_inertia, g.shank_mass,
                    g.shank_com, g.shank_inertia, p.knee, p.hip, p.tau_act, p.tau_deact, GRAVITY)


def ocp_inputs(plant: Plant, duration: float, dt: float = OCP_DT) -> OcpInputs:
    """Reference, hip acceleration and replayed GRF on the OCP grid, from the plant's table.
    InputError on a plant whose loads come from the body (SPEC 4.5: no recorded force in its
    loop), which every way of building an optimal-control row reaches."""
    if plant.body_loads:
        raise InputError(f"an optimal-control pattern is solved on the recorded GRF and COP "
                         f"(SPEC 7), which plant {plant.name} takes no part of (SPEC 4.5)")
    n = int(round(duration / dt))
    per = int(round(dt / plant.dt))
    r = plant.ref
    r.ensure(n * per + 1)
    nodes = np.arange(n + 1) * per
    q_ref = np.column_stack([np.take(r.knee, nodes), np.take(r.hip, nodes)])
    # the replayed inputs at each physics step, exactly the plant's table values
    steps = np.arange(n * per)

    def table(*names):
        return np.stack([np.take(getattr(r, k), steps) * sign for k, sign in names],
                        axis=-1).reshape(n, per, len(names))

    hip_acc = table(("hip_ax", 1), ("hip_az", 1))
    grf = table(("grf_x", 1), ("grf_z", 1))
    point = table(("cop_rel", 1), ("hip_z", -1))
    x0 = np.array([r.knee[0], r.hip[0], r.knee_d[0], r.hip_d[0], 0, 0, 0, 0], float)
    return OcpInputs(dt, plant.dt, q_ref, hip_acc, grf, point, x0)


def _key(model: LegModel, inputs: OcpInputs, lambda_oc: float) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"v": CACHE_VERSION, "model": asdict(model), "lambda": lambda_oc,
                         "dt": inputs.dt, "physics_dt": inputs.physics_dt},
                        sort_keys=True).encode())
    for a in (inputs.q_ref, inputs.hip_acc, inputs.grf, inputs.point, inputs.x0):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:20]


def entry_path(plant: Plant, duration: float, lambda_oc: float) -> tuple[Path, str, int]:
    """(cache file, key, number of stimulation intervals) of a solution."""
    model, inputs = leg_model(plant), ocp_inputs(plant, duration)
    key = _key(model, inputs, lambda_oc)
    return cache_dir() / "optimal" / f"{key}.npz", key, len(inputs.q_ref) - 1


class BadEntry(Exception):
    """A cache file that is not a usable solution (the message says why)."""


def _digest(u: np.ndarray, x: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in (u, x):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def _load_entry(path: Path, key: str, n: int) -> tuple[OcpSolution, bool]:
    """(solution, whether the file is in the current ENTRY_FORMAT); BadEntry if it is not a
    solution for ``key`` with ``n`` intervals, finite, with u in [-1, 1]."""
    try:
        data = files.read_input(path, "cache", "an optimal-control cache entry (.npz)")
    except InputError as exc:
        raise BadEntry(exc.problem) from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = [k for k in ("u", "x", "meta") if k not in z.files]
            if missing:
                raise BadEntry(f"no '{missing[0]}' array")
            u, x, meta = z["u"], z["x"], json.loads(str(z["meta"]))
            entry = json.loads(str(z["entry"])) if "entry" in z.files else None
    except BadEntry:
        raise
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, UnicodeDecodeError,
            json.JSONDecodeError) as exc:  # truncated, bit-flipped, pickled, not npz
        raise BadEntry(f"cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or not isinstance(entry, (dict, type(None))):
        raise BadEntry("its meta is not a JSON object")
    current = entry is not None
    if current and entry.get("format") != ENTRY_FORMAT:
        raise BadEntry(f"entry format {entry.get('format')!r}, expected {ENTRY_FORMAT}")
    if current and entry.get("key") != key:
        raise BadEntry(f"it holds key {entry.get('key')!r}, not {key!r}")
    for name, a, shape in (("u", u, (n, 2)), ("x", x, (n + 1, 8))):
        if a.dtype.kind != "f" or a.shape != shape:
            raise BadEntry(f"{name} is {a.dtype} {a.shape}, expected float {shape}")
        if not np.all(np.isfinite(a)):
            raise BadEntry(f"{name} has non-finite values")
    worst = float(np.abs(u).max()) if u.size else 0.0
    if worst > 1.0 + U_TOLERANCE:
        raise BadEntry(f"|u| reaches {worst:g}, outside [-1, 1]")
    if current and entry.get("sha256") != _digest(u, x):
        raise BadEntry("its checksum does not match its arrays")
    try:
        fields = {k: meta[k] for k in SOLUTION_FIELDS}
    except KeyError as exc:
        raise BadEntry(f"its meta has no {exc}") from None
    return OcpSolution(u.astype(float), x.astype(float), **fields), current


def _write_entry(path: Path, key: str, sol: OcpSolution) -> None:
    """u, x, meta (the solution's figures, as ENTRY_FORMAT 1 had them, so older code still
    reads the file) and entry (format, key, shapes, sha256)."""
    meta = {k: getattr(sol, k) for k in SOLUTION_FIELDS}
    entry = {"format": ENTRY_FORMAT, "key": key, "sha256": _digest(sol.u, sol.x),
             "shapes": {"u": list(np.shape(sol.u)), "x": list(np.shape(sol.x))}}
    with files.atomic_open(path, "wb") as f:
        np.savez(f, u=np.asarray(sol.u, dtype=float), x=np.asarray(sol.x, dtype=float),
                 meta=json.dumps(meta), entry=json.dumps(entry))


def read_cached(path: Path, key: str, n: int) -> OcpSolution | None:
    """The cached solution, or None when there is none or it is bad: a bad entry is reported
    on stderr (naming the file and why) and removed, so it is reported once and solved again.
    An entry from before checksums (ENTRY_FORMAT 1) that passes every other check is rewritten
    with its key, shapes and checksum."""
    if not os.path.lexists(path):
        return None
    try:
        sol, current = _load_entry(path, key, n)
    except BadEntry as exc:
        print(f"fes-mujoco: note: cached optimal-control solution {path} is unusable ({exc}); "
              "removed, solving again", file=sys.stderr)
        try:
            os.unlink(path)
        except OSError:
            pass  # the cache is not writable: the solve refuses before it starts
        return None
    if not current:
        try:
            _write_entry(path, key, sol)
        except (OSError, OutputError):
            pass  # a read-only cache still serves
    return sol


def check_cache_writable() -> Path:
    """The cache folder, created and checked writable; OutputError naming it if not."""
    return files.probe_folder(cache_dir() / "optimal",
                              what="optimal-control cache folder (set FES_MUJOCO_CACHE)")


def solve_cached(plant: Plant, duration: float, lambda_oc: float, resolve: bool = False,
                 threads: int = 1) -> tuple[OcpSolution, bool, Path]:
    """(solution, whether it came from the cache, its file). The cache is checked writable
    before a solve, and the solution is written whole (``files.atomic_open``). ``threads``:
    the solve's intervals on that many threads (``optimal.solve``: the same solution to the
    bit)."""
    model, inputs = leg_model(plant), ocp_inputs(plant, duration)
    key = _key(model, inputs, lambda_oc)
    path = cache_dir() / "optimal" / f"{key}.npz"
    n = len(inputs.q_ref) - 1
    if not resolve:
        sol = read_cached(path, key, n)
        if sol is not None:
            return sol, True, path
    check_cache_writable()
    sol = solve(model, inputs, lambda_oc, threads=threads)
    try:
        _write_entry(path, key, sol)
    except OSError as exc:
        raise OutputError(f"could not write the optimal-control solution {path}: "
                          f"{files.reason(exc)}", path=path) from None
    return sol, False, path


def make_optimal(lambda_oc: float, plant: Plant, duration: float, resolve: bool = False):
    """(open-loop controller, solution summary) of the SPEC 7 problem with effort weight
    ``lambda_oc``."""
    sol, cached, path = solve_cached(plant, duration, lambda_oc, resolve)
    info = {"lambda_oc": lambda_oc, "ocp_dt_s": OCP_DT, "cached": cached, "file": str(path),
            "solve_s": sol.solve_s, "iterations": sol.iterations, "status": sol.status,
            "defect": sol.defect, "variables": sol.variables, "constraints": sol.constraints,
            "tracking_cost_rad2": sol.tracking_cost, "activation_cost": sol.activation_cost}
    return OpenLoop(sol.u, OCP_DT), info
