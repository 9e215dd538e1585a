"""The estimating recognizer's arithmetic compiled with numba: the same equations as the
numpy reference (``estimator.py``: ``FaultEstimator.sums``, ``fits``, ``degrees``, ``estimate``;
``residual.py``: ``EstimatingRecognizer._groups`` and the mode degrees), in one call.

Six actuators and four hypotheses are a few hundred scalar operations a sample, where numpy's
per-call overhead would be most of the ~250 µs; compiled, the whole recognition is a few µs.
A test checks both give the same weights, magnitudes and estimate to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from mmftc._jit import njit
from mmftc.recognizer.estimator import CLEARING_EXCITATION

TINY = 1e-12


@njit(cache=True)
def _g(d, d0):
    return 1.0 - math.exp(-d / d0)


@njit(cache=True)
def recognize(window_in, residual, u_now, trust, scale, window, memory_in, memory_out, design, dhat, out, lam):
    """One sample of the estimating recognizer in one call.  ``window`` (W, 3, 6) of [present, u/s,
    r/s] is ``window_in`` with the sample in front (``residual`` and the command ``u_now`` (6) over
    ``scale``, weighed by ``trust``: ``estimator.FaultEstimator.push``).  Then fill ``out`` (an
    ``estimator.EstimateOut``: theta (8), the per-mode magnitudes sig_out, dl_out (8, 6) and the
    estimate, kind, sigma, Delta and confidence per actuator) from the window, and the slope memory
    after it (``memory_out``, an ``estimator.SlopeMemory``) from the one before (``memory_in``);
    ``design`` an ``estimator.EstimateDesign`` (the recognizer's fixed settings); ``dhat`` (6) the
    observer's offsets.  Last, ``lam`` (8) = ``recognizer.normalise`` of theta, summed in numpy's
    order for eight entries.  (One function, not a push calling a kernel: numba would optimise the
    called kernel twice, once alone and once inside its caller, seconds of the first run.)"""
    W0 = window_in.shape[0]
    for j in range(W0 - 1, 0, -1):
        for c in range(3):
            for i in range(6):
                window[j, c, i] = window_in[j - 1, c, i]
    for i in range(6):
        window[0, 0, i] = trust
        window[0, 1, i] = u_now[i] / scale[i]
        window[0, 2, i] = residual[i] / scale[i]
    slope_in, info_in = memory_in
    slope_out, info_out = memory_out
    (wts, scales, b, d0, mem, ev, chg, p_fit, p_held, p_typ, qpow, held_min, typ_sigma, typ_delta, mode_hyp,
     active, m0, vblend, clear) = design
    k = int(clear)
    if k > 0 and chg > 0.0:
        # a clearing (estimator.FaultEstimator.restart): the k newest samples normal and excited, the
        # samples before them a faulty reading none of the k fits; those samples dropped.  A pass of
        # its own with run-time bounds (not unrolled with the loop below: a second of compiling)
        n_win = window.shape[0]
        for i in range(window.shape[2]):
            on, osu, osuu, osr, osur, osrr = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            for j in range(k, n_win):
                w = wts[j] * window[j, 0, i]
                u = window[j, 1, i]
                r = window[j, 2, i]
                on += w
                osu += w * u
                osuu += w * u * u
                osr += w * r
                osur += w * u * r
                osrr += w * r * r
            on_ = max(on, TINY)
            ao = osur / max(osuu, TINY) if osuu > TINY else 0.0
            ao = min(max(ao, -1.0), 0.0)
            dlo = osr / on_
            co = (osu + osr) / on_
            osw = osu + osr
            hl = b * (osrr - (osrr - 2.0 * ao * osur + ao * ao * osuu)) > chg   # the readings of the older samples
            ho = b * (osrr - (osrr - osr * osr / on_)) > chg
            hh = b * (osrr - ((osuu + 2.0 * osur + osrr) - osw * osw / on_)) > chg
            cleared = hl or ho or hh
            for q in range(k):
                uq = window[q, 1, i]
                rq = window[q, 2, i]
                pq = window[q, 0, i]
                if rq * rq * pq > chg or abs(uq) < CLEARING_EXCITATION:
                    cleared = False
                if hl and (rq - ao * uq) ** 2 * pq <= chg:
                    cleared = False
                if ho and (rq - dlo) ** 2 * pq <= chg:
                    cleared = False
                if hh and (rq - (co - uq)) ** 2 * pq <= chg:
                    cleared = False
            if cleared:
                for j in range(k, n_win):
                    window[j, 0, i] = 0.0
    theta, sig_out, dl_out, kind_out, est_sig, est_dl, conf_out = out
    W = window.shape[0]
    E = np.empty((4, 6))
    D = np.empty((4, 6))
    a = np.empty(6)
    dlt = np.empty(6)
    held = np.empty(6)
    X = np.empty(6)
    Xm = np.empty(6)
    lendA = np.empty(6)
    slopeA = np.empty(6)
    P = np.empty((4, 6))
    S = np.zeros((6, 6))
    persist = np.empty(6)     # np.empty throughout: each other allocator (np.ones, 3-D) compiles on its own
    for i in range(6):
        for j in range(W):
            w = wts[j] * window[j, 0, i]
            u = window[j, 1, i]
            r = window[j, 2, i]
            S[i, 0] += w
            S[i, 1] += w * u
            S[i, 2] += w * u * u
            S[i, 3] += w * r
            S[i, 4] += w * u * r
            S[i, 5] += w * r * r
        if chg > 0.0:     # a change: the newest sample explained by no hypothesis fitted over the window
            n, su, suu, sr, sur = S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4]
            n_ = max(n, TINY)
            u0 = window[0, 1, i]
            r0 = window[0, 2, i]
            a0 = sur / max(suu, TINY) if suu > TINY else 0.0
            a0 = min(max(a0, -1.0), 0.0)
            e0 = min(min(r0 * r0, (r0 - a0 * u0) ** 2), min((r0 - sr / n_) ** 2, (r0 - (su + sr) / n_ + u0) ** 2))
            if e0 * window[0, 0, i] > chg:
                for j in range(1, W):
                    window[j, 0, i] = 0.0
                w = wts[0] * window[0, 0, i]
                S[i, 0] = w
                S[i, 1] = w * u0
                S[i, 2] = w * u0 * u0
                S[i, 3] = w * r0
                S[i, 4] = w * u0 * r0
                S[i, 5] = w * r0 * r0
        persist[i] = 1.0
        if m0 > 0.0:      # the persistence factor: the excited samples in the window since its last restart
            m = 0
            for j in range(W):
                if window[j, 0, i] > 0.0 and abs(window[j, 1, i]) >= 1.0:    # excited
                    m += 1
            persist[i] = 1.0 - math.exp(-max(m - 1.0, 0.0) / m0)
        n, su, suu, sr, sur, srr = S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5]
        n_ = max(n, TINY)
        ai = sur / max(suu, TINY) if suu > TINY else 0.0
        ai = min(max(ai, -1.0), 0.0)
        e_l = srr - 2.0 * ai * sur + ai * ai * suu
        d_l = ai * ai * suu
        di = sr / n_
        e_o = srr - sr * sr / n_
        d_o = sr * sr / n_
        sw = su + sr
        sww = suu + 2.0 * sur + srr
        c = sw / n_
        e_h = sww - sw * sw / n_
        d_h = n * c * c - 2.0 * c * su + suu
        E[0, i] = b * max(srr, 0.0)
        E[1, i] = b * max(e_l, 0.0)
        E[2, i] = b * max(e_o, 0.0)
        E[3, i] = b * max(e_h, 0.0)
        D[0, i] = 0.0
        D[1, i] = b * max(d_l, 0.0)
        D[2, i] = b * max(d_o, 0.0)
        D[3, i] = b * max(d_h, 0.0)
        a[i] = ai
        dlt[i] = di * scales[i]
        held[i] = c * scales[i]
        X[i] = b * max(suu - su * su / n_, 0.0)
        # the slope memory: towards the window's centred slope as far as its command moved
        rho = _g(X[i], d0)
        aw = slope_in[i]
        if X[i] > TINY:
            aw = min(max(b * (sur - su * sr / n_) / X[i], -1.0), 0.0)
        slope_out[i] = slope_in[i] + rho * (aw - slope_in[i])
        info_out[i] = info_in[i] + rho * (X[i] - info_in[i])
        lend = (1.0 - rho) * min(info_out[i], mem)
        sm = slope_out[i]
        P[0, i] = lend * sm * sm
        P[1, i] = lend * (sm - ai) * (sm - ai)
        P[2, i] = lend * sm * sm
        P[3, i] = lend * (sm + 1.0) * (sm + 1.0)
        Xm[i] = X[i] + lend
        lendA[i] = lend
        slopeA[i] = sm
    # per-actuator degrees and how much of each fit to believe
    deg = np.empty((4, 6))
    shrink = np.empty((4, 6))
    prior = (1.0, p_fit, p_fit, p_held)
    for i in range(6):
        emin = min(min(E[0, i] + P[0, i], E[1, i] + P[1, i]), min(E[2, i] + P[2, i], E[3, i] + P[3, i]))
        top = 0.0
        for h in range(4):
            q = 1.0 if h == 0 else D[h, i] / max(D[h, i] + E[h, i], TINY)
            gd = _g(D[h, i], d0) * q * (persist[i] if h == 1 or h == 3 else 1.0)
            shrink[h, i] = gd
            g = 1.0 if h == 0 else gd
            if h == 3:
                g *= _g(Xm[i], d0)
            deg[h, i] = prior[h] * g * math.exp(-0.5 * ev * (E[h, i] + P[h, i] - emin))
            top = max(top, deg[h, i])
        tot = 0.0
        best = 0
        for h in range(4):
            deg[h, i] /= top
            tot += deg[h, i]
            if deg[h, i] > deg[best, i]:
                best = h
        kind_out[i] = best
        conf_out[i] = deg[best, i] / tot
        est_sig[i] = 1.0
        est_dl[i] = 0.0
        if best == 1:
            est_sig[i] = 1.0 + shrink[1, i] * a[i]
        elif best == 2:
            est_dl[i] = shrink[2, i] * dlt[i]
        elif best == 3:
            est_sig[i] = 0.0
            est_dl[i] = held[i]
    # the two groups' hypotheses (normal, LoE, stuck): degrees and magnitudes
    gdeg = np.empty((2, 3))
    gsig = np.empty((3, 6))      # per hypothesis (normal, LoE, stuck) and actuator; its group from its index
    gdl = np.empty((3, 6))
    for h in range(3):
        for i in range(6):
            gsig[h, i] = 1.0
            gdl[h, i] = 0.0
    for gi in range(2):
        i0 = 0 if gi == 0 else 2
        i1 = 2 if gi == 0 else 6
        sig, dl = typ_sigma[gi], typ_delta[gi]
        am = sig - 1.0
        e_n = e_tl = d_tl = e_ts = d_ts = e_fl = d_fl = e_fs = d_fs = p_tl = p_ts = 0.0
        all_off = True
        gx = 1.0
        pm = 1.0          # the persistence of the group's actuators read stuck at a value: the least
        for i in range(i0, i1):
            if not active[i]:
                continue
            n, sr, sur, srr, suu = S[i, 0], S[i, 3], S[i, 4], S[i, 5], S[i, 2]
            dls = dl / scales[i]
            e_n += E[0, i] + P[0, i]
            e_tl += srr - 2.0 * am * sur + am * am * suu
            p_tl += lendA[i] * (slopeA[i] - am) * (slopeA[i] - am)
            d_tl += am * am * suu
            e_ts += srr - 2.0 * dls * sr + dls * dls * n
            p_ts += P[0, i]
            d_ts += dls * dls * n
            e_fl += E[1, i] + P[1, i]
            d_fl += D[1, i]
            if deg[2, i] >= deg[3, i] or deg[0, i] >= deg[3, i]:
                e_fs += E[2, i] + P[2, i]
                d_fs += D[2, i]
            else:
                e_fs += E[3, i] + P[3, i]
                d_fs += D[3, i]
                all_off = False
                gx = min(gx, _g(Xm[i], d0))
                pm = min(pm, persist[i])
        e_tl = b * e_tl + p_tl
        d_tl *= b
        e_ts = b * e_ts + p_ts
        d_ts *= b
        p_fs = p_fit if all_off else p_held * gx * pm
        e_min = min(min(min(e_n, e_tl), min(e_ts, e_fl)), e_fs)
        t_l = p_typ * _g(d_tl, d0) * math.exp(-0.5 * ev * (e_tl - e_min))
        f_l = p_fit * _g(d_fl, d0) * math.exp(-0.5 * ev * (e_fl - e_min)) * (d_fl / max(d_fl + e_fl, TINY)) ** qpow
        t_s = p_typ * _g(d_ts, d0) * math.exp(-0.5 * ev * (e_ts - e_min))
        f_s = p_fs * _g(d_fs, d0) * math.exp(-0.5 * ev * (e_fs - e_min)) * (d_fs / max(d_fs + e_fs, TINY)) ** qpow
        gdeg[gi, 0] = math.exp(-0.5 * ev * (e_n - e_min))
        gdeg[gi, 1] = max(t_l, f_l)
        gdeg[gi, 2] = max(t_s, f_s)
        for i in range(i0, i1):
            if not active[i]:
                continue
            if vblend > 0.0:      # the two variants' sigmas weighted by their degrees
                wt = t_l / max(t_l + f_l, TINY)
                gsig[1, i] = wt * sig + (1.0 - wt) * (1.0 + shrink[1, i] * a[i])
            else:
                gsig[1, i] = sig if t_l >= f_l else 1.0 + shrink[1, i] * a[i]
            if t_s >= f_s:
                gdl[2, i] = dhat[i]
            elif deg[2, i] >= deg[3, i] or deg[0, i] >= deg[3, i]:
                gdl[2, i] = shrink[2, i] * dlt[i]
            elif shrink[3, i] * _g(X[i], d0) >= held_min:
                gsig[2, i] = 0.0
                gdl[2, i] = held[i]
            else:
                gdl[2, i] = shrink[3, i] * (held[i] - u_now[i])
    for t in range(8):
        hs = mode_hyp[t, 0]
        hm = mode_hyp[t, 1]
        if hm < 0:
            hm_deg = max(gdeg[1, 0], gdeg[1, 1])
            hm = 0
        else:
            hm_deg = gdeg[1, hm]
        theta[t] = gdeg[0, hs] * hm_deg
        for i in range(6):
            h = hs if i < 2 else hm
            sig_out[t, i] = gsig[h, i]
            dl_out[t, i] = gdl[h, i]
    nm = theta.shape[0]
    for t in range(nm):
        th = theta[t]
        lam[t] = 0.0 if th < 0.0 else th        # np.clip(theta, 0, None): NaN stays NaN
    # numpy's pairwise sum of eight: eight partial sums, added in pairs
    tot = ((lam[0] + lam[1]) + (lam[2] + lam[3])) + ((lam[4] + lam[5]) + (lam[6] + lam[7]))
    if tot > 0.0:
        for t in range(nm):
            lam[t] = lam[t] / tot
    else:
        for t in range(nm):
            lam[t] = 1.0 / nm
