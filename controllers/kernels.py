"""Compiled twins of the free-camera batch: :func:`servo_batch_kernel` and
:func:`servo_single_kernel`.

The same maths as :func:`controllers.batch.servo_batch` (the numpy oracle, tested equal in
``tests/test_kernels.py``): projection and visibility, ŝ = K̂⁻¹p (+ the pixel noise of run b,
drawn by numpy from ``default_rng(seeds[b])`` exactly as the oracle draws it), e = L̂⁺(ŝ − ŝ*)
with DESIRED (the precomputed L̂*⁺), CURRENT or MEAN L̂ (the 6×6 normal equations per step,
factored LDLᵀ with the rank test of :func:`controllers.interaction.least_squares`), v = −λe,
T ← T·exp(Δt v^), the prediction at s* that sets each run's horizon
(:func:`controllers.outcome.dominant_rates` of eig Q, eq. 8) and the outcome monitor's fold
(:func:`controllers.outcome.update`: the horizon, early convergence, the provisional verdict
settled by the observed rate, :func:`controllers.outcome.observed_rate`).

The kernels are numba functions compiled on first use (``@njit(cache=True)``: once per
process, then cached on disk beside this file in ``controllers/__pycache__``, or under
``NUMBA_CACHE_DIR``); numba is imported only then, so nothing else in the project pays for it.
The loops allocate nothing: per-run scratch is allocated once per call, each run is taken to
its end (or to the end of a noise window) before the next, in one thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.batch import BatchResult, batched_inputs, checked_settings
from controllers.camera import (
    Intrinsics,
    normalizing_map,
    pixels_to_normalized,
    project_to_pixels,
)
from controllers.errors import InvalidInputError
from controllers.ibvs import InteractionChoice
from controllers.interaction import (
    as_integers,
    interaction_matrix,
    pseudo_inverse,
)
from controllers.outcome import (
    RATE_GROWTH,
    RESOLUTION_PX,
    STALL_PROGRESS,
    Outcome,
    OutcomeCriteria,
    dominant_rates,
    rate_bounds,
)
from controllers.outcome import decide_steps as steps_to_decide
from controllers.stability import closed_loop_eigenvalues_at, equilibrium_from_pixels

# --- the kernels (plain Python here; compiled by _jit() on first use) ---------------------------

# columns of the per-run integer and float state
_CODE, _OUT_IT, _ITERS, _CONV, _STALL, _REACHED, _HORIZON = range(7)
_MIN_FE, _RETREAT, _FIN_FE, _FIN_TN, _FIN_RN = range(5)
# criteria vectors: floats, then integers (dwell, cap, hold_to_end, outcome codes)
_TOL, _TTOL, _RTOL, _DEAD, _DFAC, _DFLOOR, _MAXT, _MIND, _EARLY = range(9)
_DWELL, _CAP, _HOLD, _C_LOST, _C_DIV, _C_LM, _C_CONV, _C_CAP, _C_NLY = range(9)


def _monitor(
    k, fe, te, re, tw, md, vis, mn, conv_run, stall_run, reached, n_decide, cf, ci, fe_back
):
    """One step of the fold of :func:`controllers.outcome.update` (the run's state in and out;
    fe_back: ‖p − p*‖ dwell − 1 iterations ago, NaN before): returns (code or −1, conv_run,
    stall_run, reached, horizon)."""
    conv = fe < cf[_TOL] and not te >= cf[_TTOL] and not re >= cf[_RTOL]
    stall = tw < cf[_DEAD] and fe >= cf[_TOL]
    conv_run = conv_run + 1 if conv else 0
    stall_run = stall_run + 1 if stall else 0
    if reached < 0 and conv:
        reached = k
    dwell, cap, hold = ci[_DWELL], ci[_CAP], ci[_HOLD] != 0
    if hold or n_decide < 0 or reached < 0:
        horizon = cap
    else:
        horizon = reached + n_decide + dwell  # may lie beyond the cap: then undecided
    code = -1
    if not vis or not md >= cf[_MIND]:
        code = ci[_C_LOST]
    elif (
        not (math.isfinite(fe) and math.isfinite(tw))
        or (fe > cf[_DFAC] * mn and fe > cf[_DFLOOR])
        or te > cf[_MAXT]
    ):
        code = ci[_C_DIV]
    elif stall_run >= dwell and fe >= (1.0 - STALL_PROGRESS) * fe_back:
        code = ci[_C_LM]
    elif not hold and conv_run >= dwell and fe < cf[_EARLY]:
        code = ci[_C_CONV]
    elif k >= horizon - 1 and conv_run >= dwell:
        code = ci[_C_CONV]
    elif k >= cap - 1:
        code = ci[_C_CAP]
    return code, conv_run, stall_run, reached, horizon


def _observed_rate(fe, end, lo, hi, growth, dt, band):
    """:func:`controllers.outcome.observed_rate` of one run's series fe[:end]:
    (rate (1/s) or NaN, window start, window end (−1, −1 when NaN)); band: (≥ end,) scratch."""
    k_lo, k_hi, count, low = -1, -1, 0, math.inf
    for k in range(end):
        f = fe[k]
        band[k] = False
        if math.isfinite(f):
            if f < low:
                low = f
            if f > lo and f <= hi and f <= growth * low:
                band[k] = True
                if k_lo < 0:
                    k_lo = k
                k_hi = k
                count += 1
    if count < 3:
        return math.nan, -1, -1
    mid = k_lo + (k_hi - k_lo) // 2
    m, sx, sy, first, last = 0, 0.0, 0.0, -1, -1
    for k in range(mid, k_hi + 1):
        if band[k]:
            m += 1
            sx += k
            sy += math.log(fe[k])
            if first < 0:
                first = k
            last = k
    if m < 3:
        return math.nan, -1, -1
    xm, ym = sx / m, sy / m
    num, den = 0.0, 0.0
    for k in range(mid, k_hi + 1):
        if band[k]:
            dx = k - xm
            num += dx * (math.log(fe[k]) - ym)
            den += dx * dx
    return num / den / dt, first, last


def _angle(r00, r11, r22):
    """:func:`controllers.lie.rotation_angle` of a rotation with this diagonal."""
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    return math.acos(c)


def _ldl_solve(M, r, C, e):
    """e = M⁻¹r for the symmetric 6×6 M (lower triangle used) by its factor M = C D Cᵀ (C unit
    lower triangular, D = diag(d) in C's diagonal), with the rank test of
    :func:`controllers.interaction.least_squares` (Cholesky diagonal √d: min > 1e-10 max, i.e.
    min d > 1e-20 max d); False (e untouched) when M is not well positive definite."""
    for j in range(6):
        d = M[j, j]
        for q in range(j):
            d -= C[j, q] * C[j, q] * C[q, q]
        if not d > 0.0:
            return False
        C[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, 6):
            s = M[i, j]
            for q in range(j):
                s -= C[i, q] * C[j, q] * C[q, q]
            C[i, j] = s * inv
    dmin, dmax = C[0, 0], C[0, 0]
    for j in range(1, 6):
        dmin = min(dmin, C[j, j])
        dmax = max(dmax, C[j, j])
    if not dmin > 1e-20 * dmax:
        return False
    for i in range(6):  # C y = r (unit diagonal)
        s = r[i]
        for q in range(i):
            s -= C[i, q] * e[q]
        e[i] = s
    for i in range(6):
        e[i] /= C[i, i]
    for i in range(5, -1, -1):  # Cᵀ e = D⁻¹ y
        s = e[i]
        for q in range(i + 1, 6):
            s -= C[q, i] * e[q]
        e[i] = s
    return True


def _advance(
    idx, k0, k1, noise, has_noise,
    X, p_star, sh_star, zh, ratio, has_ratio, P, L_star, choice,
    kf, nm, width, height, lam, dt, integrator,
    cf, ci, n_decide,
    R, t, ist, fst, fe_hist, series, keep, path, keep_path,
):  # fmt: skip
    """Run the runs ``idx`` from iteration k0 to k1 (exclusive) or their decision: the state
    (R (B, 3, 3), t (B, 3), ist, fst) is read and written back; fe_hist (B, N) keeps ‖p − p*‖
    for the observed rate, series (4, B, N) the kept series, path (B, N, 3) the positions.
    noise (len(idx), k1 − k0, n, 2) is the pixel noise of the window; P (B, 2n, 6) is L̂*⁺
    transposed (DESIRED), L_star (B, 2n, 6) L̂* (MEAN); choice 0, 1, 2: DESIRED, CURRENT, MEAN."""
    n = X.shape[1]
    # flat views indexed by unsigned offsets: no negative-index wraparound in the hot loop
    Xf, psf, shf = X.reshape(-1), p_star.reshape(-1), sh_star.reshape(-1)
    fx, sk, cx, fy, cy = kf[0], kf[1], kf[2], kf[3], kf[4]
    a00, a10, a11, b0, b1 = nm[0], nm[1], nm[2], nm[3], nm[4]
    wmax, hmax = width - 1.0, height - 1.0
    e = np.zeros(6)
    ev = np.zeros(2 * X.shape[1])
    M = np.zeros((6, 6))
    C = np.zeros((6, 6))
    rhs = np.zeros(6)
    dR = np.zeros((3, 3))
    Rn = np.zeros((3, 3))
    for j in range(idx.shape[0]):
        r = idx[j]
        if ist[r, _CODE] >= 0:
            continue
        mn = fst[r, _MIN_FE]
        back_max = fst[r, _RETREAT]
        conv_run, stall_run, reached = ist[r, _CONV], ist[r, _STALL], ist[r, _REACHED]
        horizon = ist[r, _HORIZON]
        nd = n_decide[r]
        r00, r01, r02 = R[r, 0, 0], R[r, 0, 1], R[r, 0, 2]
        r10, r11, r12 = R[r, 1, 0], R[r, 1, 1], R[r, 1, 2]
        r20, r21, r22 = R[r, 2, 0], R[r, 2, 1], R[r, 2, 2]
        t0, t1, t2 = t[r, 0], t[r, 1], t[r, 2]
        code, k, fe, tn, rn = -1, k0, math.nan, math.nan, math.nan
        for k in range(k0, k1):
            e0 = e1 = e2 = e3 = e4 = e5 = 0.0
            h0 = h1 = h2 = h3 = h4 = h5 = 0.0
            m00 = m10 = m11 = m20 = m21 = m22 = m30 = m31 = 0.0
            m32 = m33 = m40 = m41 = m42 = m43 = m44 = m50 = 0.0
            m51 = m52 = m53 = m54 = m55 = 0.0
            fe2, md, vis, bad = 0.0, math.inf, True, False
            for i in range(n):
                o3 = np.uint64(3 * (r * n + i))
                o2 = np.uint64(2 * (r * n + i))
                dx, dy, dz = Xf[o3] - t0, Xf[o3 + np.uint64(1)] - t1, Xf[o3 + np.uint64(2)] - t2
                xc = dx * r00 + dy * r10 + dz * r20
                yc = dx * r01 + dy * r11 + dz * r21
                zc = dx * r02 + dy * r12 + dz * r22
                mx, my = xc / zc, yc / zc
                px = mx * fx + cx
                if sk != 0.0:
                    px += sk * my
                py = my * fy + cy
                if not (zc > 0.0 and px >= 0.0 and px <= wmax and py >= 0.0 and py <= hmax):
                    vis = False
                if zc < md or math.isnan(zc):  # min with NaN propagating, as numpy's
                    md = zc
                ddx, ddy = px - psf[o2], py - psf[o2 + np.uint64(1)]
                fe2 += ddx * ddx
                fe2 += ddy * ddy
                if has_noise:
                    px += noise[j, k - k0, i, 0]
                    py += noise[j, k - k0, i, 1]
                sx = px * a00 + b0
                if a10 != 0.0:
                    sx += a10 * py
                sy = py * a11 + b1
                ex, ey = sx - shf[o2], sy - shf[o2 + np.uint64(1)]
                if choice == 0:  # DESIRED: e = L̂*⁺ (ŝ − ŝ*)
                    ev[2 * i] = ex
                    ev[2 * i + 1] = ey
                    continue
                z = zh[r, i] if not has_ratio else ratio[r, i] * zc
                if not (z > 0.0 and math.isfinite(sx) and math.isfinite(sy)):
                    bad = True  # the oracle's L̂ is then not finite: e = NaN
                    continue
                iz = 1.0 / z
                lx0, lx2, lx3, lx4, lx5 = -iz, sx * iz, sx * sy, -(sx * sx + 1.0), sy
                ly1, ly2, ly3, ly4, ly5 = -iz, sy * iz, sy * sy + 1.0, -(sx * sy), -sx
                if choice == 1:  # CURRENT: the zeros of L skipped (lx1 = ly0 = 0)
                    h0 += lx0 * ex
                    h1 += ly1 * ey
                    h2 += lx2 * ex + ly2 * ey
                    h3 += lx3 * ex + ly3 * ey
                    h4 += lx4 * ex + ly4 * ey
                    h5 += lx5 * ex + ly5 * ey
                    m00 += lx0 * lx0
                    m11 += ly1 * ly1
                    m20 += lx2 * lx0
                    m21 += ly2 * ly1
                    m22 += lx2 * lx2 + ly2 * ly2
                    m30 += lx3 * lx0
                    m31 += ly3 * ly1
                    m32 += lx3 * lx2 + ly3 * ly2
                    m33 += lx3 * lx3 + ly3 * ly3
                    m40 += lx4 * lx0
                    m41 += ly4 * ly1
                    m42 += lx4 * lx2 + ly4 * ly2
                    m43 += lx4 * lx3 + ly4 * ly3
                    m44 += lx4 * lx4 + ly4 * ly4
                    m50 += lx5 * lx0
                    m51 += ly5 * ly1
                    m52 += lx5 * lx2 + ly5 * ly2
                    m53 += lx5 * lx3 + ly5 * ly3
                    m54 += lx5 * lx4 + ly5 * ly4
                    m55 += lx5 * lx5 + ly5 * ly5
                    continue
                # MEAN: ½(L̂* + L̂)
                q = 2 * i
                lx0, lx1 = 0.5 * (L_star[r, q, 0] + lx0), 0.5 * (L_star[r, q, 1] + 0.0)
                lx2, lx3 = 0.5 * (L_star[r, q, 2] + lx2), 0.5 * (L_star[r, q, 3] + lx3)
                lx4, lx5 = 0.5 * (L_star[r, q, 4] + lx4), 0.5 * (L_star[r, q, 5] + lx5)
                ly0, ly1 = 0.5 * (L_star[r, q + 1, 0] + 0.0), 0.5 * (L_star[r, q + 1, 1] + ly1)
                ly2, ly3 = 0.5 * (L_star[r, q + 1, 2] + ly2), 0.5 * (L_star[r, q + 1, 3] + ly3)
                ly4, ly5 = 0.5 * (L_star[r, q + 1, 4] + ly4), 0.5 * (L_star[r, q + 1, 5] + ly5)
                h0 += lx0 * ex + ly0 * ey
                h1 += lx1 * ex + ly1 * ey
                h2 += lx2 * ex + ly2 * ey
                h3 += lx3 * ex + ly3 * ey
                h4 += lx4 * ex + ly4 * ey
                h5 += lx5 * ex + ly5 * ey
                m00 += lx0 * lx0 + ly0 * ly0
                m10 += lx1 * lx0 + ly1 * ly0
                m11 += lx1 * lx1 + ly1 * ly1
                m20 += lx2 * lx0 + ly2 * ly0
                m21 += lx2 * lx1 + ly2 * ly1
                m22 += lx2 * lx2 + ly2 * ly2
                m30 += lx3 * lx0 + ly3 * ly0
                m31 += lx3 * lx1 + ly3 * ly1
                m32 += lx3 * lx2 + ly3 * ly2
                m33 += lx3 * lx3 + ly3 * ly3
                m40 += lx4 * lx0 + ly4 * ly0
                m41 += lx4 * lx1 + ly4 * ly1
                m42 += lx4 * lx2 + ly4 * ly2
                m43 += lx4 * lx3 + ly4 * ly3
                m44 += lx4 * lx4 + ly4 * ly4
                m50 += lx5 * lx0 + ly5 * ly0
                m51 += lx5 * lx1 + ly5 * ly1
                m52 += lx5 * lx2 + ly5 * ly2
                m53 += lx5 * lx3 + ly5 * ly3
                m54 += lx5 * lx4 + ly5 * ly4
                m55 += lx5 * lx5 + ly5 * ly5
            if choice == 0:
                for i in range(n):
                    ex, ey = ev[2 * i], ev[2 * i + 1]
                    e0 += P[r, 2 * i, 0] * ex
                    e0 += P[r, 2 * i + 1, 0] * ey
                    e1 += P[r, 2 * i, 1] * ex
                    e1 += P[r, 2 * i + 1, 1] * ey
                    e2 += P[r, 2 * i, 2] * ex
                    e2 += P[r, 2 * i + 1, 2] * ey
                    e3 += P[r, 2 * i, 3] * ex
                    e3 += P[r, 2 * i + 1, 3] * ey
                    e4 += P[r, 2 * i, 4] * ex
                    e4 += P[r, 2 * i + 1, 4] * ey
                    e5 += P[r, 2 * i, 5] * ex
                    e5 += P[r, 2 * i + 1, 5] * ey
            if choice != 0:
                rhs[0], rhs[1], rhs[2], rhs[3], rhs[4], rhs[5] = h0, h1, h2, h3, h4, h5
                M[0, 0] = m00
                M[1, 0] = m10
                M[1, 1] = m11
                M[2, 0] = m20
                M[2, 1] = m21
                M[2, 2] = m22
                M[3, 0] = m30
                M[3, 1] = m31
                M[3, 2] = m32
                M[3, 3] = m33
                M[4, 0] = m40
                M[4, 1] = m41
                M[4, 2] = m42
                M[4, 3] = m43
                M[4, 4] = m44
                M[5, 0] = m50
                M[5, 1] = m51
                M[5, 2] = m52
                M[5, 3] = m53
                M[5, 4] = m54
                M[5, 5] = m55
                if not bad and _ldl_solve(M, rhs, C, e):
                    e0, e1, e2, e3, e4, e5 = e[0], e[1], e[2], e[3], e[4], e[5]
                else:
                    e0 = e1 = e2 = e3 = e4 = e5 = math.nan
            v0, v1, v2, v3, v4, v5 = (
                -lam * e0,
                -lam * e1,
                -lam * e2,
                -lam * e3,
                -lam * e4,
                -lam * e5,
            )
            tw2 = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3 + v4 * v4 + v5 * v5
            fe = math.sqrt(fe2)
            tw = math.sqrt(tw2)
            tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            # ‖θu‖ only where it can matter (the series, the convergence test, the decision)
            rn = 0.0
            if keep or (fe < cf[_TOL] and not tn >= cf[_TTOL]):
                rn = _angle(r00, r11, r22)
            if fe < mn:
                mn = fe
            if -t2 > back_max:
                back_max = -t2
            fe_hist[r, k] = fe
            if keep:
                series[0, r, k], series[1, r, k] = fe, tn
                series[2, r, k], series[3, r, k] = rn, tw
            if keep_path:
                path[r, k, 0], path[r, k, 1], path[r, k, 2] = t0, t1, t2
            kb = k - ci[_DWELL] + 1
            fe_back = fe_hist[r, kb] if kb >= 0 else math.nan
            code, conv_run, stall_run, reached, horizon = _monitor(
                k, fe, tn, rn, tw, md, vis, mn, conv_run, stall_run, reached, nd, cf, ci, fe_back
            )
            if code >= 0:
                rn = _angle(r00, r11, r22)
                break
            # T ← T·exp(Δt v^) (or the first-order update trnorm(T·(I + Δt v^)))
            nx, ny, nz = dt * v0, dt * v1, dt * v2
            wx, wy, wz = dt * v3, dt * v4, dt * v5
            if integrator == 0:
                th2 = wx * wx + wy * wy + wz * wz
                th = math.sqrt(th2)
                if th < 1e-8:
                    ca = 1.0 - th2 / 6.0
                    cb = 0.5 - th2 / 24.0
                    cc = 1.0 / 6.0 - th2 / 120.0
                else:
                    sn, cs = math.sin(th), math.cos(th)
                    ca = sn / th
                    cb = (1.0 - cs) / (th * th)
                    cc = (th - sn) / (th * th * th)
                # ω×ν, ω×(ω×ν)
                ux, uy, uz = wy * nz - wz * ny, wz * nx - wx * nz, wx * ny - wy * nx
                qx, qy, qz = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
                px_, py_, pz_ = (
                    nx + cb * ux + cc * qx,
                    ny + cb * uy + cc * qy,
                    nz + cb * uz + cc * qz,
                )
                # R = I + a W + b W², W = [ω]× (W² by the matrix product, as the oracle)
                w00, w01, w02 = 0.0, -wz, wy
                w10, w11, w12 = wz, 0.0, -wx
                w20, w21, w22 = -wy, wx, 0.0
                dR[0, 0] = ca * w00 + cb * (w00 * w00 + w01 * w10 + w02 * w20) + 1.0
                dR[0, 1] = ca * w01 + cb * (w00 * w01 + w01 * w11 + w02 * w21)
                dR[0, 2] = ca * w02 + cb * (w00 * w02 + w01 * w12 + w02 * w22)
                dR[1, 0] = ca * w10 + cb * (w10 * w00 + w11 * w10 + w12 * w20)
                dR[1, 1] = ca * w11 + cb * (w10 * w01 + w11 * w11 + w12 * w21) + 1.0
                dR[1, 2] = ca * w12 + cb * (w10 * w02 + w11 * w12 + w12 * w22)
                dR[2, 0] = ca * w20 + cb * (w20 * w00 + w21 * w10 + w22 * w20)
                dR[2, 1] = ca * w21 + cb * (w20 * w01 + w21 * w11 + w22 * w21)
                dR[2, 2] = ca * w22 + cb * (w20 * w02 + w21 * w12 + w22 * w22) + 1.0
            else:
                px_, py_, pz_ = nx, ny, nz
                dR[0, 0], dR[0, 1], dR[0, 2] = 1.0, -wz, wy
                dR[1, 0], dR[1, 1], dR[1, 2] = wz, 1.0, -wx
                dR[2, 0], dR[2, 1], dR[2, 2] = -wy, wx, 1.0
            t0n = t0 + (r00 * px_ + r01 * py_ + r02 * pz_)
            t1n = t1 + (r10 * px_ + r11 * py_ + r12 * pz_)
            t2n = t2 + (r20 * px_ + r21 * py_ + r22 * pz_)
            for b in range(3):
                Rn[0, b] = r00 * dR[0, b] + r01 * dR[1, b] + r02 * dR[2, b]
                Rn[1, b] = r10 * dR[0, b] + r11 * dR[1, b] + r12 * dR[2, b]
                Rn[2, b] = r20 * dR[0, b] + r21 * dR[1, b] + r22 * dR[2, b]
            if integrator != 0:  # trnorm: n = o × a, o = a × n, unit columns
                ox, oy, oz = Rn[0, 1], Rn[1, 1], Rn[2, 1]
                ax, ay, az = Rn[0, 2], Rn[1, 2], Rn[2, 2]
                nnx, nny, nnz = oy * az - oz * ay, oz * ax - ox * az, ox * ay - oy * ax
                ox, oy, oz = ay * nnz - az * nny, az * nnx - ax * nnz, ax * nny - ay * nnx
                ln = math.sqrt(nnx * nnx + nny * nny + nnz * nnz)
                lo_ = math.sqrt(ox * ox + oy * oy + oz * oz)
                la = math.sqrt(ax * ax + ay * ay + az * az)
                Rn[0, 0], Rn[1, 0], Rn[2, 0] = nnx / ln, nny / ln, nnz / ln
                Rn[0, 1], Rn[1, 1], Rn[2, 1] = ox / lo_, oy / lo_, oz / lo_
                Rn[0, 2], Rn[1, 2], Rn[2, 2] = ax / la, ay / la, az / la
            r00, r01, r02 = Rn[0, 0], Rn[0, 1], Rn[0, 2]
            r10, r11, r12 = Rn[1, 0], Rn[1, 1], Rn[1, 2]
            r20, r21, r22 = Rn[2, 0], Rn[2, 1], Rn[2, 2]
            t0, t1, t2 = t0n, t1n, t2n
        if code >= 0:
            ist[r, _CODE], ist[r, _OUT_IT], ist[r, _ITERS] = code, k, k + 1
        else:
            ist[r, _ITERS] = k1
        ist[r, _CONV], ist[r, _STALL], ist[r, _REACHED] = conv_run, stall_run, reached
        ist[r, _HORIZON] = horizon
        fst[r, _MIN_FE], fst[r, _RETREAT] = mn, back_max
        fst[r, _FIN_FE], fst[r, _FIN_TN], fst[r, _FIN_RN] = fe, tn, rn
        R[r, 0, 0], R[r, 0, 1], R[r, 0, 2] = r00, r01, r02
        R[r, 1, 0], R[r, 1, 1], R[r, 1, 2] = r10, r11, r12
        R[r, 2, 0], R[r, 2, 1], R[r, 2, 2] = r20, r21, r22
        t[r, 0], t[r, 1], t[r, 2] = t0, t1, t2


def _pinv(L, P, A, Q, head, vv):
    """P = L⁺ (B, 6, m) of full-rank L (B, m, 6) by Householder QR (L = Q₁R, L⁺ = R⁻¹Q₁ᵀ, as
    accurate as an SVD on well-conditioned L); returns per run the lower bound
    1 / (‖L‖_F ‖L⁺‖_F) of σ_min/σ_max (NaN or 0 when the factor breaks down). Scratch: A (m, 6),
    Q (m, 6), head and vv (6,)."""
    B, m = L.shape[0], L.shape[1]
    bound = np.empty(B)
    for b in range(B):
        for i in range(m):
            for c in range(6):
                A[i, c] = L[b, i, c]
        for j in range(6):  # H_j = I − 2 v vᵀ / vᵀv, v = x − αe₁ in A[j:, j] (v₀ in head)
            nrm = 0.0
            for i in range(j, m):
                nrm += A[i, j] * A[i, j]
            nrm = math.sqrt(nrm)
            alpha = -nrm if A[j, j] >= 0.0 else nrm
            A[j, j] -= alpha
            w = 0.0
            for i in range(j, m):
                w += A[i, j] * A[i, j]
            vv[j] = w
            if w > 0.0:
                for c in range(j + 1, 6):
                    s = 0.0
                    for i in range(j, m):
                        s += A[i, j] * A[i, c]
                    f = 2.0 * s / w
                    for i in range(j, m):
                        A[i, c] -= f * A[i, j]
            head[j] = A[j, j]
            A[j, j] = alpha  # R is A's upper triangle
        for i in range(m):  # Q₁ = H₀ ⋯ H₅ [I; 0], accumulated backwards
            for c in range(6):
                Q[i, c] = 1.0 if i == c else 0.0
        for j in range(5, -1, -1):
            if vv[j] > 0.0:
                for c in range(j, 6):
                    s = head[j] * Q[j, c]
                    for i in range(j + 1, m):
                        s += A[i, j] * Q[i, c]
                    f = 2.0 * s / vv[j]
                    Q[j, c] -= f * head[j]
                    for i in range(j + 1, m):
                        Q[i, c] -= f * A[i, j]
        nl, npp = 0.0, 0.0
        for c in range(m):  # R P[:, c] = Q₁ᵀ[:, c]
            for i in range(5, -1, -1):
                s = Q[c, i]
                for q in range(i + 1, 6):
                    s -= A[i, q] * P[b, q, c]
                P[b, i, c] = s / A[i, i]
                npp += P[b, i, c] * P[b, i, c]
        for i in range(m):
            for c in range(6):
                nl += L[b, i, c] * L[b, i, c]
        bound[b] = 1.0 / math.sqrt(nl * npp)
    return bound


def _sign(a, b):
    return abs(a) if b >= 0.0 else -abs(a)


def _eig6(Q, a, wr, wi):
    """The eigenvalues (wr + i wi) of the real 6×6 Q: balancing, reduction to Hessenberg form
    by stabilized elimination and the shifted (Francis double-shift) QR iteration — the
    EISPACK balanc / elmhes / hqr sequence. ``a`` (7, 7) is scratch, indexed from 1 like the
    original; wr, wi (7,) receive the eigenvalues at 1..6. False if the iteration failed."""
    n = 6
    for i in range(n):
        for j in range(n):
            a[i + 1, j + 1] = Q[i, j]
    done = False  # balance (radix 2)
    while not done:
        done = True
        for i in range(1, n + 1):
            r, c = 0.0, 0.0
            for j in range(1, n + 1):
                if j != i:
                    c += abs(a[j, i])
                    r += abs(a[i, j])
            if c != 0.0 and r != 0.0:
                g, f, s = r / 2.0, 1.0, c + r
                while c < g:
                    f *= 2.0
                    c *= 4.0
                g = r * 2.0
                while c > g:
                    f /= 2.0
                    c /= 4.0
                if (c + r) / f < 0.95 * s:
                    done = False
                    g = 1.0 / f
                    for j in range(1, n + 1):
                        a[i, j] *= g
                    for j in range(1, n + 1):
                        a[j, i] *= f
    for m in range(2, n):  # elmhes
        x, i = 0.0, m
        for j in range(m, n + 1):
            if abs(a[j, m - 1]) > abs(x):
                x, i = a[j, m - 1], j
        if i != m:
            for j in range(m - 1, n + 1):
                a[i, j], a[m, j] = a[m, j], a[i, j]
            for j in range(1, n + 1):
                a[j, i], a[j, m] = a[j, m], a[j, i]
        if x != 0.0:
            for i in range(m + 1, n + 1):
                y = a[i, m - 1]
                if y != 0.0:
                    y /= x
                    a[i, m - 1] = y
                    for j in range(m, n + 1):
                        a[i, j] -= y * a[m, j]
                    for j in range(1, n + 1):
                        a[j, m] += y * a[j, i]
    for i in range(3, n + 1):  # hqr reads the Hessenberg part only
        for j in range(1, i - 1):
            a[i, j] = 0.0
    anorm = 0.0
    for i in range(1, n + 1):
        for j in range(max(i - 1, 1), n + 1):
            anorm += abs(a[i, j])
    nn, t = n, 0.0
    x = y = z = w = p = q = r = 0.0
    while nn >= 1:
        its = 0
        while True:
            ll = nn
            while ll >= 2:
                s = abs(a[ll - 1, ll - 1]) + abs(a[ll, ll])
                if s == 0.0:
                    s = anorm
                if abs(a[ll, ll - 1]) + s == s:
                    a[ll, ll - 1] = 0.0
                    break
                ll -= 1
            x = a[nn, nn]
            if ll == nn:
                wr[nn], wi[nn] = x + t, 0.0
                nn -= 1
            else:
                y = a[nn - 1, nn - 1]
                w = a[nn, nn - 1] * a[nn - 1, nn]
                if ll == nn - 1:
                    p = 0.5 * (y - x)
                    q = p * p + w
                    z = math.sqrt(abs(q))
                    x += t
                    if q >= 0.0:
                        z = p + _sign(z, p)
                        wr[nn - 1] = wr[nn] = x + z
                        if z != 0.0:
                            wr[nn] = x - w / z
                        wi[nn - 1] = wi[nn] = 0.0
                    else:
                        wr[nn - 1] = wr[nn] = x + p
                        wi[nn] = z
                        wi[nn - 1] = -z
                    nn -= 2
                else:
                    if its == 60:
                        return False
                    if its == 10 or its == 20:
                        t += x
                        for i in range(1, nn + 1):
                            a[i, i] -= x
                        s = abs(a[nn, nn - 1]) + abs(a[nn - 1, nn - 2])
                        x = y = 0.75 * s
                        w = -0.4375 * s * s
                    its += 1
                    m = nn - 2
                    while m >= ll:
                        z = a[m, m]
                        r = x - z
                        s = y - z
                        p = (r * s - w) / a[m + 1, m] + a[m, m + 1]
                        q = a[m + 1, m + 1] - z - r - s
                        r = a[m + 2, m + 1]
                        s = abs(p) + abs(q) + abs(r)
                        p /= s
                        q /= s
                        r /= s
                        if m == ll:
                            break
                        u = abs(a[m, m - 1]) * (abs(q) + abs(r))
                        v = abs(p) * (abs(a[m - 1, m - 1]) + abs(z) + abs(a[m + 1, m + 1]))
                        if u + v == v:
                            break
                        m -= 1
                    for i in range(m + 2, nn + 1):
                        a[i, i - 2] = 0.0
                        if i != m + 2:
                            a[i, i - 3] = 0.0
                    for k in range(m, nn):
                        if k != m:
                            p = a[k, k - 1]
                            q = a[k + 1, k - 1]
                            r = 0.0
                            if k != nn - 1:
                                r = a[k + 2, k - 1]
                            x = abs(p) + abs(q) + abs(r)
                            if x != 0.0:
                                p /= x
                                q /= x
                                r /= x
                        s = _sign(math.sqrt(p * p + q * q + r * r), p)
                        if s != 0.0:
                            if k == m:
                                if ll != m:
                                    a[k, k - 1] = -a[k, k - 1]
                            else:
                                a[k, k - 1] = -s * x
                            p += s
                            x = p / s
                            y = q / s
                            z = r / s
                            q /= p
                            r /= p
                            for j in range(k, nn + 1):
                                p = a[k, j] + q * a[k + 1, j]
                                if k != nn - 1:
                                    p += r * a[k + 2, j]
                                    a[k + 2, j] -= p * z
                                a[k + 1, j] -= p * y
                                a[k, j] -= p * x
                            mmin = nn if nn < k + 3 else k + 3
                            for i in range(ll, mmin + 1):
                                p = x * a[i, k] + y * a[i, k + 1]
                                if k != nn - 1:
                                    p += z * a[i, k + 2]
                                    a[i, k + 2] -= p * r
                                a[i, k + 1] -= p * q
                                a[i, k] -= p
            if not (ll < nn - 1):
                break
    return True


def _rates(P, s, z, H, lam, dt, rc, rs):
    """The predicted dominant rates (:func:`controllers.outcome.dominant_rates`) of every run:
    the eigenvalues μ of Q = −L̂*⁺ H L(z, s) (eq. 8; P = L̂*⁺ (B, 6, 2n), s (B, n, 2) the true
    normalized s*, z (B, n) the true depths, H the 2×2 block of K̂⁻¹K); r_c = λ max Re μ,
    r_s = max ln|1 + λΔtμ| / Δt. Returns per run whether the eigenvalues were found."""
    B, n = s.shape[0], s.shape[1]
    ok = np.zeros(B, dtype=np.bool_)
    HL = np.zeros((2 * n, 6))
    Q = np.zeros((6, 6))
    a = np.zeros((7, 7))
    wr, wi = np.zeros(7), np.zeros(7)
    g = lam * dt
    for b in range(B):
        for i in range(n):
            x, y, iz = s[b, i, 0], s[b, i, 1], 1.0 / z[b, i]
            lx0, lx1, lx2, lx3, lx4, lx5 = -iz, 0.0, x * iz, x * y, -(x * x + 1.0), y
            ly0, ly1, ly2, ly3, ly4, ly5 = 0.0, -iz, y * iz, y * y + 1.0, -(x * y), -x
            for c in range(6):
                u = (lx0, lx1, lx2, lx3, lx4, lx5)[c]
                v = (ly0, ly1, ly2, ly3, ly4, ly5)[c]
                HL[2 * i, c] = H[0, 0] * u + H[0, 1] * v
                HL[2 * i + 1, c] = H[1, 0] * u + H[1, 1] * v
        for i in range(6):
            for c in range(6):
                acc = 0.0
                for q in range(2 * n):
                    acc += P[b, i, q] * HL[q, c]
                Q[i, c] = -acc
        if not _eig6(Q, a, wr, wi):
            continue
        ok[b] = True
        best_c, best_s = -math.inf, -math.inf
        for i in range(1, 7):
            best_c = max(best_c, wr[i])
            best_s = max(best_s, math.log(math.hypot(1.0 + g * wr[i], g * wi[i])))
        rc[b] = lam * best_c
        rs[b] = best_s / dt
    return ok


def _settle(ist, fe_hist, lo, hi, growth, dt, ci, rate, w0, w1):
    """:meth:`controllers.outcome.OutcomeRule.final` for every run: an undecided run hit the
    cap; the observed rate of the run's series; a CONVERGED run whose error grows over the
    window (rate ≥ 0) has not left yet."""
    band = np.zeros(fe_hist.shape[1], dtype=np.bool_)
    for r in range(ist.shape[0]):
        if ist[r, _CODE] < 0:
            ist[r, _CODE], ist[r, _OUT_IT] = ci[_C_CAP], max(ist[r, _ITERS] - 1, 0)
        rate[r], w0[r], w1[r] = _observed_rate(fe_hist[r], ist[r, _ITERS], lo, hi, growth, dt, band)
        if ist[r, _CODE] == ci[_C_CONV] and rate[r] >= 0.0:
            ist[r, _CODE] = ci[_C_NLY]


_KERNELS = (
    "_monitor",
    "_observed_rate",
    "_angle",
    "_ldl_solve",
    "_advance",
    "_settle",
    "_pinv",
    "_sign",
    "_eig6",
    "_rates",
)
_COMPILED = False


def _jit() -> None:
    """Compile the kernels (numba imported here only; cache=True: the disk cache is reused)."""
    global _COMPILED
    if _COMPILED:
        return
    import numba

    g = globals()
    for name in _KERNELS:  # the small step functions inlined into their callers
        inline = "always" if name in ("_monitor", "_angle", "_sign") else "never"
        g[name] = numba.njit(cache=True, error_model="numpy", nogil=True, inline=inline)(g[name])
    _COMPILED = True


# --- the entries ---------------------------------------------------------------------------------
_CHOICE = {InteractionChoice.DESIRED: 0, InteractionChoice.CURRENT: 1, InteractionChoice.MEAN: 2}
_INTEGRATORS = {"exp": 0, "first_order": 1}


def _criteria_vectors(criteria: OutcomeCriteria, hold_to_end: bool):
    c, members = criteria, list(Outcome)
    cf = np.array(
        [
            c.feature_tol_px,
            c.translation_tol,
            c.rotation_tol,
            c.twist_dead,
            c.divergence_factor,
            c.divergence_floor_px,
            c.max_translation,
            c.min_depth,
            RESOLUTION_PX,  # early convergence below it (outcome.update)
        ]
    )
    codes = (
        Outcome.FEATURES_LOST,
        Outcome.DIVERGED,
        Outcome.LOCAL_MINIMUM,
        Outcome.CONVERGED,
        Outcome.ITERATION_CAP,
        Outcome.NOT_LEFT_YET,
    )
    ci = np.array(
        [c.dwell, c.max_iterations, int(bool(hold_to_end)), *(members.index(o) for o in codes)],
        dtype=np.int64,
    )
    return cf, ci


@dataclass(eq=False)
class _Problem:
    """The validated inputs of a batch, as the kernels take them (C-contiguous float64)."""

    X: np.ndarray
    zh: np.ndarray
    R: np.ndarray
    t: np.ndarray
    ratio: np.ndarray | None
    seeds: np.ndarray | None
    p_star: np.ndarray
    sh_star: np.ndarray
    L_star: np.ndarray
    P: np.ndarray | None
    choice: InteractionChoice
    kf: np.ndarray
    nm: np.ndarray
    lam: float
    dt: float
    noise_px: float
    check_every: int
    width: int
    height: int
    criteria: OutcomeCriteria
    hold_to_end: bool
    decide_steps: np.ndarray
    r_c: np.ndarray
    r_s: np.ndarray


def _prepare(
    points, z_hat_star, T0, intrinsics, width, height, lam, dt, criteria, choice,
    intrinsics_hat, depth_ratio, noise_px, seeds, check_every, hold_to_end, decide_steps,
) -> _Problem:  # fmt: skip
    """servo_batch's validation and set-up (the same calls, so the same errors)."""
    choice, lam, dt, noise_px, check_every, width, height = checked_settings(
        choice, lam, dt, noise_px, check_every, width, height, intrinsics, intrinsics_hat,
        criteria, seeds,
    )  # fmt: skip
    if not isinstance(hold_to_end, bool | np.bool_):
        raise InvalidInputError(f"hold_to_end must be True or False, got {hold_to_end!r}")
    X, zh, T, ratio, seeds = batched_inputs(points, z_hat_star, T0, depth_ratio, seeds)
    B = X.shape[0]
    K = intrinsics.K
    Kh = (intrinsics if intrinsics_hat is None else intrinsics_hat).K
    p_star, _ = project_to_pixels(X, K)
    sh_star = pixels_to_normalized(p_star, Kh)
    L_star = interaction_matrix(sh_star, zh)
    P, r_c, r_s = _pinv_and_rates(p_star, X, zh, L_star, K, Kh, lam, dt)
    if decide_steps is None:
        nd = steps_to_decide(r_s, dt, criteria.decide_factor)
    else:
        nd = np.broadcast_to(as_integers(decide_steps, "decide_steps", -1), (B,))
    A, b = normalizing_map(Kh)
    c = np.ascontiguousarray
    return _Problem(
        X=c(X),
        zh=c(zh),
        R=c(T[:, :3, :3]),
        t=c(T[:, :3, 3]),
        ratio=None if ratio is None else c(ratio),
        seeds=seeds,
        p_star=c(p_star),
        sh_star=c(sh_star),
        L_star=c(L_star),
        P=c(P.transpose(0, 2, 1)) if choice is InteractionChoice.DESIRED else None,
        choice=choice,
        kf=np.array([K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]]),
        nm=np.array([A[0, 0], A[1, 0], A[1, 1], b[0], b[1]]),
        lam=float(lam),
        dt=float(dt),
        noise_px=float(noise_px),
        check_every=int(check_every),
        width=int(width),
        height=int(height),
        criteria=criteria,
        hold_to_end=bool(hold_to_end),
        decide_steps=np.ascontiguousarray(nd, dtype=np.int64),
        r_c=r_c,
        r_s=r_s,
    )


def _pinv_and_rates(p_star, X, zh, L_star, K, Kh, lam, dt):
    """L̂*⁺ of every run (as :func:`controllers.interaction.pseudo_inverse` gives it) and the
    predicted rates (r_c, r_s) of :func:`controllers.outcome.dominant_rates` at s*, compiled
    (QR and the eigenvalues of Q). Runs whose conditioning is not certainly above the oracle's
    rank test (σ_min/σ_max > 1e-10) by the bound 1 / (‖L‖_F ‖L⁺‖_F) > 1e-8, or whose eigenvalues
    were not found, go through the oracle's own numpy calls, which raise
    DegenerateLayoutError as it does."""
    _jit()
    eq = equilibrium_from_pixels(p_star, X[..., 2], zh, K, Kh)  # the oracle's validation
    B, m = L_star.shape[:2]
    P = np.empty((B, 6, m))
    bound = _pinv(L_star, P, np.empty((m, 6)), np.empty((m, 6)), np.empty(6), np.empty(6))
    doubt = ~(bound > 1e-8)
    if doubt.any():
        P[doubt] = pseudo_inverse(L_star[doubt])
    r_c, r_s = np.full(B, np.nan), np.full(B, np.nan)
    s_true = np.ascontiguousarray(np.broadcast_to(eq.s, p_star.shape))
    z_true = np.ascontiguousarray(np.broadcast_to(eq.z, X.shape[:2]))
    found = _rates(P, s_true, z_true, np.ascontiguousarray(eq.H), lam, dt, r_c, r_s)
    redo = doubt | ~found
    if redo.any():
        eig = closed_loop_eigenvalues_at(
            equilibrium_from_pixels(p_star[redo], X[redo][..., 2], zh[redo], K, Kh)
        )
        r_c[redo], r_s[redo] = dominant_rates(eig, lam, dt)
    return P, r_c, r_s


def _run(pb: _Problem, keep_series: bool, keep_path: bool = False, integrator: str = "exp"):
    """Run the kernels on a prepared problem: (ist, fst, series, path, rate, w0, w1)."""
    _jit()
    B, n = pb.X.shape[:2]
    N = pb.criteria.max_iterations
    R, t = pb.R.copy(), pb.t.copy()
    ist = np.zeros((B, 7), dtype=np.int64)
    ist[:, _CODE] = ist[:, _OUT_IT] = ist[:, _REACHED] = -1
    ist[:, _HORIZON] = N
    fst = np.full((B, 5), np.nan)
    fst[:, _MIN_FE], fst[:, _RETREAT] = np.inf, -np.inf
    fe_hist = np.full((B, N), np.nan)
    series = np.full((4, B, N), np.nan) if keep_series else np.zeros((4, 1, 1))
    path = np.full((B, N, 3), np.nan) if keep_path else np.zeros((1, 1, 3))
    dummy2, dummy3 = np.zeros((1, 1)), np.zeros((1, 1, 1))
    ratio = dummy2 if pb.ratio is None else pb.ratio
    P = dummy3 if pb.P is None else pb.P
    cf, ci = _criteria_vectors(pb.criteria, pb.hold_to_end)
    args = (
        pb.X, pb.p_star, pb.sh_star, pb.zh, ratio, pb.ratio is not None, P, pb.L_star,
        _CHOICE[pb.choice], pb.kf, pb.nm, float(pb.width), float(pb.height), pb.lam, pb.dt,
        _INTEGRATORS[integrator], cf, ci, pb.decide_steps,
        R, t, ist, fst, fe_hist, series, keep_series, path, keep_path,
    )  # fmt: skip
    if pb.noise_px == 0:
        _advance(np.arange(B), 0, N, np.zeros((1, 1, 1, 2)), False, *args)
    else:
        rngs = [np.random.default_rng(int(s)) for s in pb.seeds]
        k0 = 0
        while k0 < N:
            live = np.flatnonzero(ist[:, _CODE] < 0)
            if not len(live):
                break
            w = min(pb.check_every, N - k0)
            noise = np.empty((len(live), w, n, 2))
            for j, r in enumerate(live):
                noise[j] = rngs[r].normal(0.0, pb.noise_px, (w, n, 2))
            _advance(live, k0, k0 + w, noise, True, *args)
            k0 += w
    lo, hi = rate_bounds(pb.criteria)
    rate, w0, w1 = np.full(B, np.nan), np.full(B, -1, np.int64), np.full(B, -1, np.int64)
    _settle(ist, fe_hist, lo, hi, RATE_GROWTH, pb.dt, ci, rate, w0, w1)
    return ist, fst, series, path, rate, w0, w1


def _result(pb: _Problem, out, keep_series: bool) -> BatchResult:
    import dataclasses

    ist, fst, series, _, rate, w0, w1 = out
    members = list(Outcome)
    values = {
        "outcomes": [None if c < 0 else members[c] for c in ist[:, _CODE].tolist()],
        "outcome_iteration": ist[:, _OUT_IT].copy(),
        "iterations": ist[:, _ITERS].copy(),
        "final_feature_error_px": fst[:, _FIN_FE].copy(),
        "final_translation_norm": fst[:, _FIN_TN].copy(),
        "final_rotation_norm": fst[:, _FIN_RN].copy(),
        "min_feature_error_px": fst[:, _MIN_FE].copy(),
        "max_retreat": fst[:, _RETREAT].copy(),
        "reached_iteration": ist[:, _REACHED].copy(),
        "horizon": ist[:, _HORIZON].copy(),
        "decide_steps": pb.decide_steps.copy(),
        "observed_rate": rate,
        "rate_window_start": w0,
        "rate_window_end": w1,
        "predicted_rate": pb.r_c,
        "predicted_rate_sampled": pb.r_s,
    }
    if keep_series:
        values.update(
            feature_error_px=series[0],
            translation_norm=series[1],
            rotation_norm=series[2],
            twist_norm=series[3],
        )
    names = {f.name for f in dataclasses.fields(BatchResult)}
    return BatchResult(**{k: v for k, v in values.items() if k in names})


def servo_batch_kernel(
    points: np.ndarray,
    z_hat_star: np.ndarray,
    T0: np.ndarray,
    intrinsics: Intrinsics,
    width: int,
    height: int,
    *,
    lam: float,
    dt: float,
    criteria: OutcomeCriteria,
    choice: InteractionChoice | str = InteractionChoice.DESIRED,
    intrinsics_hat: Intrinsics | None = None,
    depth_ratio: np.ndarray | None = None,
    noise_px: float = 0.0,
    seeds: np.ndarray | None = None,
    check_every: int = 50,
    keep_series: bool = False,
    hold_to_end: bool = False,
    decide_steps: np.ndarray | None = None,
) -> BatchResult:
    """:func:`controllers.batch.servo_batch`, compiled: the same arguments, the same
    :class:`~controllers.batch.BatchResult` (see the module docstring)."""
    pb = _prepare(
        points, z_hat_star, T0, intrinsics, width, height, lam, dt, criteria, choice,
        intrinsics_hat, depth_ratio, noise_px, seeds, check_every, hold_to_end, decide_steps,
    )  # fmt: skip
    return _result(pb, _run(pb, keep_series), keep_series)


@dataclass(frozen=True, eq=False)
class SingleResult:
    """One free-camera run of :func:`servo_single_kernel`: the outcome and its iteration, the
    iterations run, the (iterations,) series of ‖p − p*‖ (px), ‖t‖ (m), ‖θu‖ (rad) and ‖v‖,
    the camera positions (iterations, 3) in the desired camera frame, and the batch's per-run
    summary (a :class:`~controllers.batch.BatchResult` of one run)."""

    outcome: Outcome
    outcome_iteration: int
    iterations: int
    feature_error_px: np.ndarray
    translation_norm: np.ndarray
    rotation_norm: np.ndarray
    twist_norm: np.ndarray
    positions: np.ndarray
    batch: BatchResult


def servo_single_kernel(
    points: np.ndarray,
    z_hat_star: np.ndarray,
    T0: np.ndarray,
    intrinsics: Intrinsics,
    width: int,
    height: int,
    *,
    lam: float,
    dt: float,
    criteria: OutcomeCriteria,
    choice: InteractionChoice | str = InteractionChoice.DESIRED,
    intrinsics_hat: Intrinsics | None = None,
    depth_ratio: np.ndarray | None = None,
    noise_px: float = 0.0,
    seed: int | None = None,
    hold_to_end: bool = False,
    decide_steps: int | None = None,
    integrator: str = "exp",
) -> SingleResult:
    """One free-camera run (points (n, 3) in the desired camera frame, ẑ* (n,), T0 4×4) with
    its series and path: the free camera's loop with the ideal sensor and no observer, compiled.
    ``integrator``: "exp" (T·exp(Δt v^)) or "first_order" (trnorm(T·(I + Δt v^)), Corke's)."""
    if integrator not in _INTEGRATORS:
        raise InvalidInputError(
            f"integrator must be one of {tuple(_INTEGRATORS)}, got {integrator!r}"
        )
    if np.ndim(points) != 2:
        raise InvalidInputError(f"one run: points (n, 3), got shape {np.shape(points)}")
    pb = _prepare(
        points, z_hat_star, T0, intrinsics, width, height, lam, dt, criteria, choice,
        intrinsics_hat, depth_ratio, noise_px, None if seed is None else [seed],
        getattr(criteria, "max_iterations", 1), hold_to_end,
        None if decide_steps is None else [decide_steps],
    )  # fmt: skip
    out = _run(pb, True, True, integrator)
    res = _result(pb, out, True)
    k = int(res.iterations[0])
    return SingleResult(
        outcome=res.outcomes[0],
        outcome_iteration=int(res.outcome_iteration[0]),
        iterations=k,
        feature_error_px=res.feature_error_px[0, :k].copy(),
        translation_norm=res.translation_norm[0, :k].copy(),
        rotation_norm=res.rotation_norm[0, :k].copy(),
        twist_norm=res.twist_norm[0, :k].copy(),
        positions=out[3][0, :k].copy(),
        batch=res,
    )


def warm_up() -> None:
    """Load (or compile) every kernel in this process: one tiny run of each law and of the
    single run. A worker calls it once before its first timed chunk; results are discarded."""
    X = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.1], [-0.1, 0.1, 0.9]])
    K = Intrinsics(800.0, 800.0, 320.0, 240.0)
    T0 = np.eye(4)
    T0[:3, 3] = (0.001, 0.0, 0.0)
    crit = OutcomeCriteria(max_iterations=3)
    for choice in InteractionChoice:
        servo_batch_kernel(X, X[:, 2], T0, K, 640, 480, lam=1.0, dt=0.04, criteria=crit,
                           choice=choice, depth_ratio=np.ones(4))  # fmt: skip
    servo_single_kernel(X, X[:, 2], T0, K, 640, 480, lam=1.0, dt=0.04, criteria=crit)
