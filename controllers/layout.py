"""Named layouts of flat float and int arrays: the one way offsets are written down.

Compiled code shares flat arrays with Python (a controller's parameters, a plant's addresses,
a trace row). Each such array is described once as a tuple of (name, width) blocks; its offsets
are derived from the names, never written by hand. ``Layout.at`` is a named tuple of the
offsets, which numba reads as compile-time constants (``p[AFSMC_P.at.lam]``), so a block added
or widened moves every offset in every loop at once. The last block may have width ``None``:
it takes the rest of the array (a variable-length tail).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np


class Layout:
    """Blocks of a flat array by name: ``at`` (offsets, a named tuple), ``width`` (the fixed
    part's length), ``widths`` (per block; None for a variable tail)."""

    def __init__(self, name: str, blocks) -> None:
        self.name = name
        self.blocks = tuple((str(n), w) for n, w in blocks)
        offsets, at = [], 0
        for i, (block, width) in enumerate(self.blocks):
            if width is None and i != len(self.blocks) - 1:
                raise ValueError(f"layout {name}: only the last block may be variable "
                                 f"({block!r} is not last)")
            offsets.append(at)
            at += width or 0
        self.at = namedtuple(f"{name}_at", [n for n, _ in self.blocks])(*offsets)
        self.width = at
        self.widths = dict(self.blocks)

    def __len__(self) -> int:
        return self.width

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.blocks)

    def size(self, values: dict) -> int:
        """Length of an array holding ``values`` (the variable tail's length from them)."""
        tail = [n for n, w in self.blocks if w is None]
        return self.width + (len(np.atleast_1d(values.get(tail[0], ()))) if tail else 0)

    def pack(self, values: dict, dtype=float) -> np.ndarray:
        """A flat array with each block set from ``values`` (a number or a sequence of the
        block's width; blocks not given are 0); KeyError for a name the layout lacks."""
        unknown = set(values) - set(self.widths)
        if unknown:
            raise KeyError(f"layout {self.name} has no block {sorted(unknown)[0]!r}")
        out = np.zeros(self.size(values), dtype=dtype)
        for name, value in values.items():
            self.set(out, name, value)
        return out

    def set(self, array: np.ndarray, name: str, value) -> None:
        """Block ``name`` of ``array`` (last axis) set to ``value``."""
        start = getattr(self.at, name)
        width = self.widths[name]
        v = np.atleast_1d(np.asarray(value))
        if width is None:
            width = array.shape[-1] - start
        if v.shape[-1] != width and not (v.size == 1 and width == 1):
            raise ValueError(f"layout {self.name}: block {name!r} is {width} wide, got "
                             f"{v.shape[-1]} values")
        array[..., start:start + width] = v

    def get(self, array: np.ndarray, name: str) -> np.ndarray:
        """Block ``name`` of ``array`` (last axis), as a view."""
        start = getattr(self.at, name)
        width = self.widths[name]
        stop = array.shape[-1] if width is None else start + width
        return array[..., start:stop]


# ---- the controllers' kernels (fes_mujoco_controllers._jit): what each kind reads and writes
KINDS = ("afsmc", "pid", "playback")
"""The controller kinds a compiled loop can step (``Kernel.kind`` is the index here)."""
AFSMC, PID, PLAYBACK = range(len(KINDS))

AFSMC_P = Layout("afsmc_p", (
    ("lam", 1), ("k0", 1), ("k1", 1), ("eps0", 1), ("delta0", 1), ("ebar_f", 1),
    ("ebar_g", 1), ("phi", 1), ("lead_s", 1), ("control_dt", 1), ("eta_f", 1), ("eta_g", 1),
    ("s_threshold", 1), ("antiwindup", 1), ("allocation", 1), ("project", 1),
    ("load_scale", 1), ("load_width", 1), ("n_load", 1), ("lead_filter_s", 1),
    ("lead_rate_limit", 1), ("corrective_layer", 1), ("stim_rate_limit", 1),
    ("stim_ramp_from", 1), ("stim_hold_steps", 1),
    ("load_centres", None)))
"""AFSMC's parameters (AfsmcConfig): phi <= 0 means sgn; antiwindup and allocation are
indices in afsmc.ANTIWINDUP and afsmc.ALLOCATIONS; project 1/0; load scale 1/N, width and
centres in body weights, n_load memberships (1: no load input); the lead's filter, s (0: the
raw difference); the lead's rate limit, 1/s (<= 0: none); corrective_layer 1/0; the
stimulator's ramp, 1/s (<= 0: none; with a minimum burst, none means unlimited), the level of
|u| beyond which it acts and the minimum full-scale burst, control steps (0: none)."""
AFSMC_PREV = Layout("afsmc_prev", (("has_prev", 1), ("u_prev", 2), ("s_windup", 2),
                                   ("lead_d", 2), ("has_out", 1), ("u_out", 2),
                                   ("since", 2), ("full", 2)))
"""AFSMC's state between steps besides theta: the last achievable command (the lead's), s_w
of the augmented-error anti-windup, rad/s, the lead's filtered derivative, 1/s, and the last
delivered command (the stimulator's; has_out 0 before the first step) and, per joint, the
steps its burst has been beyond the band and whether it reached full scale (1/0)."""
AFSMC_OUT = Layout("afsmc_out", (("u", 2), ("s", 2), ("u_eq", 2), ("u_c", 2), ("f_hat", 2),
                                 ("g_hat", 4)))
"""What an AFSMC step leaves: u, s, u_eq, u_c (knee, hip), F_hat, G_hat (row-major)."""

PID_P = Layout("pid_p", (("kp", 2), ("ki", 2), ("kd", 2), ("control_dt", 1)))
"""PID gains per joint (knee, hip): 1/rad, 1/(rad·s), s/rad; the integral's step, s."""
PID_STATE = Layout("pid_state", (("integral", 2), ("feedforward", 2)))
"""The error integral (rad·s) and the last step's feed-forward, per joint."""

OUT = Layout("out", (("u", 2),))
"""What every kind's ``out`` starts with: the command (knee, hip)."""

INTERNALS = {
    AFSMC: Layout("afsmc_internals", (("s", 2), ("u_eq", 2), ("u_c", 2),
                                      ("theta_f_norm", 1), ("theta_g_norm", 1))),
    PID: Layout("pid_internals", (("feedforward", 2), ("integral", 2))),
    PLAYBACK: Layout("playback_internals", ()),
}
"""Per kind, the internals a step logs into the trace (by these names)."""
INTERNALS_WIDTH = max(lay.width for lay in INTERNALS.values())

Kernel = namedtuple("Kernel", "kind par state table theta basis scratch out")
"""What a compiled loop steps a controller on: its kind (``KINDS`` index), parameters, state,
a table per control step (feed-forward, playback; (1, 2) where unused), AFSMC's theta
(6, rules), its basis (2, 4, memberships: centres and inverse widths), a scratch row (the
rules' firing strengths) and ``out`` (the command first: ``OUT``). Shapes are the same for
every instance of a kind, so the legs of a plant stack; arrays a kind does not use are
small placeholders of the same number of dimensions."""
