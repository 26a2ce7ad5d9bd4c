"""The compiled steps of the built-in controllers (numba), and the one call by which a compiled
closed loop steps any of them (``controller_step``, dispatching on ``layout.KINDS``).

``_afsmc_step`` is the same arithmetic as ``Afsmc.reference_step`` (tests hold the two equal);
the PID's law is ``pid.pid_step`` itself, compiled here; the playback reads its table. Every
array is read by the names of ``fes_mujoco_controllers.layout``. ``kernel()`` builds the
AFSMC step on first use, unless ``FES_MUJOCO_JIT`` is ``0`` (read then, and only here); then
it is None, ``reason()`` says why, and the controllers run their plain steps.
"""

from __future__ import annotations

import math
import os
import types

import numpy as np

from .layout import AFSMC, AFSMC_OUT, AFSMC_P, AFSMC_PREV, INTERNALS, PID, PID_STATE
from .pid import pid_step

_KERNEL = None
_STEP = None
_REASON = "not tried"
P, PREV, OUT = AFSMC_P.at, AFSMC_PREV.at, AFSMC_OUT.at
AFSMC_LOG = INTERNALS[AFSMC].at
PID_LOG = INTERNALS[PID].at
PID_S = PID_STATE.at
# load: the foot-load reading, N (read only where n_load > 1)


def _afsmc_step(theta, centres, iw, x, ref, p, prev, psi, out, load):  # pragma: no cover
    k = centres.shape[1]
    lam, k0, k1, eps0, delta0 = p[P.lam], p[P.k0], p[P.k1], p[P.eps0], p[P.delta0]
    ebar_f, ebar_g, phi, lead, dt = (p[P.ebar_f], p[P.ebar_g], p[P.phi], p[P.lead_s],
                                     p[P.control_dt])
    eta_f, eta_g, s_thr = p[P.eta_f], p[P.eta_g], p[P.s_threshold]
    antiwindup, allocation = p[P.antiwindup], p[P.allocation]
    project, nl = p[P.project], int(p[P.n_load])
    xk, xdk, xh, xdh = x[0], x[1], x[2], x[3]
    ek, eh = ref[0] - xk, ref[1] - xh
    edk, edh = ref[2] - xdk, ref[3] - xdh
    sk, sh = edk + lam * ek, edh + lam * eh
    vk, vh = ref[4] + lam * edk, ref[5] + lam * edh
    # per-input normalised memberships, largest log subtracted
    m = np.empty((4, k))
    logs = np.empty(k)
    for j in range(4):
        top = -1e300
        for i in range(k):
            d = x[j] - centres[j, i]
            logs[i] = -iw[j, i] * d * d
            if logs[i] > top:
                top = logs[i]
        total = 0.0
        for i in range(k):
            logs[i] = math.exp(logs[i] - top)
            total += logs[i]
        for i in range(k):
            m[j, i] = logs[i] / total
    mload = np.ones(nl)
    if nl > 1:  # the load's normalised memberships, largest log subtracted
        lw = load * p[P.load_scale]
        top = -1e300
        for j in range(nl):
            z = (lw - p[P.load_centres + j]) / p[P.load_width]
            mload[j] = -0.5 * z * z
            if mload[j] > top:
                top = mload[j]
        total = 0.0
        for j in range(nl):
            mload[j] = math.exp(mload[j] - top)
            total += mload[j]
        for j in range(nl):
            mload[j] = mload[j] / total
    r = 0
    for a in range(k):
        for b in range(k):
            ab = m[0, a] * m[1, b]
            for c in range(k):
                for d in range(k):
                    q = ab * (m[2, c] * m[3, d])
                    for j in range(nl):
                        psi[r] = q * mload[j]
                        r += 1
    n = psi.shape[0]
    # theta @ psi, the six sums side by side: each adds its terms in the same order as one
    # row at a time (the same floats), but six independent chains of additions overlap where
    # one after another each waited on its own (the step's cost was these chains)
    f1 = f2 = g11 = g12 = g21 = g22 = 0.0
    for i in range(n):
        q = psi[i]
        f1 += theta[0, i] * q
        f2 += theta[1, i] * q
        g11 += theta[2, i] * q
        g12 += theta[3, i] * q
        g21 += theta[4, i] * q
        g22 += theta[5, i] * q
    a11 = eps0 + g11 * g11 + g12 * g12  # eps0 I + G G^T (eq 9)
    a12 = g11 * g21 + g12 * g22
    a22 = eps0 + g21 * g21 + g22 * g22
    # its determinant without cancellation: eps0² + eps0 |G|² + det(G)² > 0
    dg = g11 * g22 - g12 * g21
    det = eps0 * eps0 + eps0 * (g11 * g11 + g12 * g12 + g21 * g21 + g22 * g22) + dg * dg
    ck, ch = sk, sh  # the s fed back, corrected and adapted on
    if project > 0.0:  # its controllable part: s - eps0 (eps0 I + G G^T)^-1 s
        ck = sk - eps0 * (a22 * sk - a12 * sh) / det
        ch = sh - eps0 * (a11 * sh - a12 * sk) / det
    if phi <= 0.0:
        swk = 1.0 if ck > 0 else (-1.0 if ck < 0 else 0.0)
        swh = 1.0 if ch > 0 else (-1.0 if ch < 0 else 0.0)
    else:
        swk = min(1.0, max(-1.0, ck / phi))
        swh = min(1.0, max(-1.0, ch / phi))
    wk = -f1 + vk + k0 * ck + k1 * swk
    wh = -f2 + vh + k0 * ch + k1 * swh
    yk = (a22 * wk - a12 * wh) / det
    yh = (a11 * wh - a12 * wk) / det
    uek, ueh = g11 * yk + g21 * yh, g12 * yk + g22 * yh
    u0k, u0h = eps0 * yk, eps0 * yh
    ss = ck * ck + ch * ch
    norm_s = math.sqrt(ss)
    if norm_s > s_thr:
        gain = (norm_s * (ebar_f + ebar_g * math.sqrt(uek * uek + ueh * ueh))
                + abs(ck * u0k + ch * u0h)) / (delta0 * ss)
        uck, uch = ck * gain, ch * gain
        if p[P.corrective_layer] > 0.0 and phi > 0.0:
            layer = min(1.0, norm_s / phi)
            uck, uch = uck * layer, uch * layer
    else:
        uck = 0.0
        uch = 0.0
    rawk, rawh = uek + uck, ueh + uch
    ak, ah = rawk, rawh
    if allocation == 2.0 and (abs(rawk) > 1.0 or abs(rawh) > 1.0):
        ak, ah = box(g11, g12, g21, g22, rawk, rawh, eps0)
    elif allocation == 1.0 and (abs(rawk) > 1.0 or abs(rawh) > 1.0):
        if abs(rawk) >= abs(rawh):
            ak = 1.0 if rawk > 0 else -1.0
            ah = g22 * (wh - g21 * ak) / (eps0 + g22 * g22) + uch
        else:
            ah = 1.0 if rawh > 0 else -1.0
            ak = g11 * (wk - g12 * ah) / (eps0 + g11 * g11) + uck
    uk = min(1.0, max(-1.0, ak)) if ak == ak else ak
    uh = min(1.0, max(-1.0, ah)) if ah == ah else ah
    saturated = uk != rawk or uh != rawh
    appk, apph = uk, uh
    if lead > 0.0:
        if prev[PREV.has_prev] > 0.0:
            pk, ph = prev[PREV.u_prev], prev[PREV.u_prev + 1]
        else:
            pk, ph = uk, uh
        prev[PREV.has_prev], prev[PREV.u_prev], prev[PREV.u_prev + 1] = 1.0, uk, uh
        tau_d, limit = p[P.lead_filter_s], p[P.lead_rate_limit]
        if tau_d > 0.0 or limit > 0.0:
            dk, dh = (uk - pk) / dt, (uh - ph) / dt
            if tau_d > 0.0:  # backward Euler of D' = ((u - prev) / dt - D) / tau_d
                a = dt / (tau_d + dt)
                dk = prev[PREV.lead_d] + a * (dk - prev[PREV.lead_d])
                dh = prev[PREV.lead_d + 1] + a * (dh - prev[PREV.lead_d + 1])
                prev[PREV.lead_d], prev[PREV.lead_d + 1] = dk, dh
            if limit > 0.0:
                dk, dh = min(limit, max(-limit, dk)), min(limit, max(-limit, dh))
            tk, th = lead * dk, lead * dh
        else:
            rate = lead / dt
            tk, th = rate * (uk - pk), rate * (uh - ph)
        uk, uh = uk + tk, uh + th
        uk = min(1.0, max(-1.0, uk)) if uk == uk else uk
        uh = min(1.0, max(-1.0, uh)) if uh == uh else uh
    rate, hold = p[P.stim_rate_limit], p[P.stim_hold_steps]
    if rate > 0.0 or hold > 0.0:  # the stimulator
        if prev[PREV.has_out] > 0.0:
            up, band = (rate * dt if rate > 0.0 else math.inf), p[P.stim_ramp_from]
            dk, prev[PREV.since], prev[PREV.full] = _stimulator(
                uk, prev[PREV.u_out], prev[PREV.since], prev[PREV.full], up, band, hold)
            dh, prev[PREV.since + 1], prev[PREV.full + 1] = _stimulator(
                uh, prev[PREV.u_out + 1], prev[PREV.since + 1], prev[PREV.full + 1], up,
                band, hold)
            # what the stimulator changed counts as undelivered in the augmented error
            appk = min(1.0, max(-1.0, appk + dk - uk))
            apph = min(1.0, max(-1.0, apph + dh - uh))
            uk, uh = dk, dh
        prev[PREV.has_out], prev[PREV.u_out], prev[PREV.u_out + 1] = 1.0, uk, uh
    kf, kg = dt * eta_f, dt * eta_g
    if antiwindup == 2.0:
        wk_, wh_ = prev[PREV.s_windup], prev[PREV.s_windup + 1]
        ek_, eh_ = ck - wk_, ch - wh_
        coef = (kf * ek_, kf * eh_, kg * ek_ * appk, kg * ek_ * apph, kg * eh_ * appk,
                kg * eh_ * apph)
        for row in range(6):
            cr = coef[row]
            for i in range(n):
                theta[row, i] -= cr * psi[i]
        dk, dh = rawk - appk, rawh - apph
        prev[PREV.s_windup] = wk_ + dt * (-lam * wk_ + g11 * dk + g12 * dh)
        prev[PREV.s_windup + 1] = wh_ + dt * (-lam * wh_ + g21 * dk + g22 * dh)
    elif not (antiwindup == 1.0 and saturated):
        coef = (kf * ck, kf * ch, kg * ck * uek, kg * ck * ueh, kg * ch * uek, kg * ch * ueh)
        for row in range(6):
            cr = coef[row]
            for i in range(n):
                theta[row, i] -= cr * psi[i]
    out[OUT.u], out[OUT.u + 1], out[OUT.s], out[OUT.s + 1] = uk, uh, sk, sh
    out[OUT.u_eq], out[OUT.u_eq + 1], out[OUT.u_c], out[OUT.u_c + 1] = uek, ueh, uck, uch
    out[OUT.f_hat], out[OUT.f_hat + 1] = f1, f2
    g = OUT.g_hat
    out[g], out[g + 1], out[g + 2], out[g + 3] = g11, g12, g21, g22




def controller_step(kind, par, state, table, theta, basis, scratch, out, internals, i, x, ref,
                    load):  # pragma: no cover - compiled by kernel()
    """One control step of a controller of ``kind`` (``layout.KINDS``) on its arrays (see
    ``layout.Kernel``): the command into ``out``, what the step logs into ``internals`` (the
    kind's ``layout.INTERNALS``). ``x``: (x_K, x_K', x_H, x_H'); ``ref``: (q_d, q_d', q_d'')
    of (knee, hip) flattened; ``load``: the foot load, N; ``i``: the control step."""
    if kind == AFSMC:
        _afsmc(theta, basis[0], basis[1], x, ref, par, state, scratch, out, load)
        internals[AFSMC_LOG.s], internals[AFSMC_LOG.s + 1] = out[OUT.s], out[OUT.s + 1]
        internals[AFSMC_LOG.u_eq], internals[AFSMC_LOG.u_eq + 1] = (out[OUT.u_eq],
                                                                    out[OUT.u_eq + 1])
        internals[AFSMC_LOG.u_c], internals[AFSMC_LOG.u_c + 1] = out[OUT.u_c], out[OUT.u_c + 1]
        # |theta_f|² over rows 0-1 and |theta_g|² over rows 2-5, each summed in row order
        # (the same floats as row by row), the two chains side by side
        flat = theta.reshape(theta.size)
        m2 = 2 * theta.shape[1]
        nf = ng = 0.0
        for j in range(m2):
            a = flat[j]
            nf += a * a
            b = flat[m2 + 2 * j]
            ng += b * b
            b = flat[m2 + 2 * j + 1]
            ng += b * b
        internals[AFSMC_LOG.theta_f_norm] = math.sqrt(nf)
        internals[AFSMC_LOG.theta_g_norm] = math.sqrt(ng)
    elif kind == PID:
        _pid(par, state, table[i, 0], table[i, 1], x, ref, out)
        f, g = PID_S.feedforward, PID_S.integral
        internals[PID_LOG.feedforward], internals[PID_LOG.feedforward + 1] = (state[f],
                                                                              state[f + 1])
        internals[PID_LOG.integral], internals[PID_LOG.integral + 1] = state[g], state[g + 1]
    else:  # playback
        out[0], out[1] = table[i, 0], table[i, 1]


def jit_enabled() -> bool:
    """Whether compiled code may be used: ``FES_MUJOCO_JIT`` is not ``0`` (the one place that
    reads it; the compiled closed loop asks here too)."""
    return os.environ.get("FES_MUJOCO_JIT", "1") != "0"


def _source_tag(*functions) -> str:
    """A short hash of these functions' sources: numba's disk cache checks only the file of
    the function it compiles, so a compiled function that calls code from elsewhere is named
    by that code, and an edit there recompiles it."""
    import hashlib
    import inspect

    from . import layout

    h = hashlib.sha1(inspect.getsource(layout).encode())
    for f in functions:
        h.update(inspect.getsource(f).encode())
    return h.hexdigest()[:12]


def kernel():
    """The compiled AFSMC step (a numba dispatcher), built on the first call; None when
    disabled."""
    global _KERNEL, _STEP, _REASON, box, _stimulator, _afsmc, _pid
    if _REASON == "not tried":
        if not jit_enabled():
            _REASON = "FES_MUJOCO_JIT=0"
        else:
            try:
                import numba
            except ImportError:  # a broken install: the reference step runs
                _REASON = "numba not installed"
            else:
                from .allocation import box_allocation
                from .stimulator import stimulator_output

                jit = numba.njit(cache=True, fastmath=False)
                box = jit(box_allocation)
                _stimulator = jit(stimulator_output)
                _afsmc_step.__qualname__ = "_afsmc_step_" + _source_tag(box_allocation,
                                                                        stimulator_output)
                _KERNEL = _afsmc = jit(_afsmc_step)
                _pid = jit(pid_step)
                _REASON = f"numba {numba.__version__}"
    return _KERNEL


def compiled_controller_step():
    """``controller_step`` compiled (the dispatcher a compiled loop calls), or None."""
    global _STEP
    if _STEP is None and kernel() is not None:
        import numba

        step = types.FunctionType(controller_step.__code__, globals(), "controller_step")
        from .allocation import box_allocation
        from .stimulator import stimulator_output

        step.__qualname__ = "controller_step_" + _source_tag(_afsmc_step, pid_step,
                                                             box_allocation, stimulator_output)
        _STEP = numba.njit(cache=True, fastmath=False)(step)
    return _STEP


def reason() -> str:
    """Why ``kernel()`` is what it is ("numba X.Y", "FES_MUJOCO_JIT=0", "numba not installed")."""
    kernel()
    return _REASON


box = None  # allocation.box_allocation compiled, once kernel() has built it
_stimulator = None  # stimulator.stimulator_output compiled, likewise
_afsmc = _pid = None  # the AFSMC and PID steps compiled, once kernel() has built them
