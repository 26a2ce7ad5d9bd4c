"""Issue 25: the compiled AFSMC control step alone, µs a step (a diagnostic, not part of the
package). afsmc is built for each plant named (81 rules on replayed_grf, 162 where the law is
stance-aware) and its compiled ``controller_step`` is called on a fixed smooth sequence of
states and references (a stride-like sine, 20 000 steps at 1 ms), the foot load a half sine.
Prints the minimum over 5 repeats and a digest of theta, state, outputs and internals after
the sequence, so two trees (before and after a change of the kernel) can be compared: the
same digest means the same floats.

    PYTHONPATH=$PWD python docs/diagnostics/afsmc_step_issue25.py replayed_grf contact
"""

from __future__ import annotations

import hashlib
import sys
import time

import numba
import numpy as np

from fes_mujoco.sim.controller_registry import make_controller
from fes_mujoco.sim.plants import make_plant
from fes_mujoco_controllers import _jit

STEPS = 20_000
REPEATS = 5


def sequence(n: int = STEPS):
    """(x (n, 4), ref (n, 6), load (n,)): knee and hip about a stride-like path, SI."""
    t = np.arange(n) * 0.001
    w = 2 * np.pi / 1.23
    qk, qh = 0.6 * (1 - np.cos(w * t)) / 2, 0.35 * np.sin(w * t)
    ref = np.stack([qk, qh, 0.3 * w * np.sin(w * t), 0.35 * w * np.cos(w * t),
                    0.3 * w * w * np.cos(w * t), -0.35 * w * w * np.sin(w * t)], 1)
    x = np.stack([qk + 0.02 * np.sin(7 * t), ref[:, 2] + 0.1 * np.cos(7 * t),
                  qh - 0.02 * np.sin(5 * t), ref[:, 3] - 0.1 * np.cos(5 * t)], 1)
    return x, ref, np.maximum(0.0, 700 * np.sin(w * t))


def timed(plant_name: str) -> tuple[float, str, int]:
    """(µs a step, digest, rules)."""
    _jit.kernel()
    step = _jit.compiled_controller_step()

    @numba.njit
    def loop(kind, par, st, table, theta, basis, scratch, out, internals, x, ref, load):
        for i in range(x.shape[0]):
            step(kind, par, st, table, theta, basis, scratch, out, internals, i, x[i], ref[i],
                 load[i])

    controller = make_controller("afsmc", make_plant(plant_name).leg_views()[0])
    x, ref, load = sequence()
    best, digest = np.inf, ""
    for _ in range(REPEATS + 1):  # the first compiles the loop
        k = controller.kernel()
        arrays = [a.copy() if isinstance(a, np.ndarray) else
                  tuple(b.copy() for b in a) if isinstance(a, tuple) else a for a in k]
        internals = np.zeros(16)
        start = time.perf_counter()
        loop(*arrays, internals, x, ref, load)
        best = min(best, (time.perf_counter() - start) / STEPS)
        h = hashlib.sha256()
        for a in (arrays[4], arrays[2], arrays[7], internals):  # theta, state, out, internals
            h.update(np.ascontiguousarray(a).tobytes())
        digest = h.hexdigest()[:16]
    return 1e6 * best, digest, k.theta.shape[1]


if __name__ == "__main__":
    for name in sys.argv[1:] or ("replayed_grf", "contact"):
        us, digest, rules = timed(name)
        print(f"{name:14s} {rules:4d} rules  {us:6.3f} us a control step  digest {digest}")
