"""Many free-flying-camera servos at once: the servo loop vectorized over a batch of runs.

The same maths as the single loop (:mod:`controllers.servo` with
:class:`sim.free_camera.FreeCamera` and the ideal sensor): the house's projection and
visibility (:func:`controllers.camera.project_to_pixels`, :func:`~controllers.camera.in_image`),
ŝ = K̂⁻¹p, e = L̂⁺(ŝ − ŝ*) with DESIRED, CURRENT or MEAN L̂ (eq. 6), v = −λe, the body-twist
update T ← T·exp(Δt v^), and the outcome monitor's own rules (:func:`controllers.outcome.
classify_series`, folded window by window with its carry), with each run's horizon from its
own prediction at s* (:func:`controllers.outcome.decide_steps` of the dominant sampled rate of
eig Q, eq. 8) and its observed rate measured on its ‖p − p*‖ history at the end
(:func:`controllers.outcome.observed_rate`, which settles a provisional convergence). Runs that
are decided leave the working set, so a batch costs what its undecided runs cost.

Depths: DESIRED uses ẑ* only; CURRENT / MEAN use ẑ(t) = γ ⊙ Z(t) when ``depth_ratio`` γ (B, n)
is given (a per-point relative error of the true current depth), else ẑ(t) = ẑ* (a fixed
per-point guess). Pixel noise of run b is drawn from ``default_rng(seeds[b])`` in the order the
single loop draws it, so run b equals the single run with seed ``seeds[b]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.camera import (
    Intrinsics,
    apply_normalizing_map,
    in_image,
    normalizing_map,
    pixels_to_normalized,
    project_to_pixels,
)
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.ibvs import InteractionChoice
from controllers.interaction import (
    as_depths,
    as_integer,
    as_integers,
    as_real,
    as_real_number,
    interaction_matrix,
    interaction_matrix_unchecked,
    pseudo_inverse,
)
from controllers.interaction import least_squares as _least_squares
from controllers.lie import rotation_angle, se3_exp_batch_unchecked
from controllers.outcome import (
    Outcome,
    OutcomeCriteria,
    SeriesCarry,
    classify_series,
    dominant_rates,
    observed_rate,
    rate_bounds,
    settle_codes,
)
from controllers.outcome import decide_steps as steps_to_decide
from controllers.stability import equilibrium_from_pixels, predict_batch_at


@dataclass(frozen=True, eq=False)
class BatchResult:
    """B runs: outcomes (list), decision iteration (B,) (−1: undecided), and per run the final
    and extreme values: final ‖p − p*‖ (px), final ‖t‖ (m) and ‖θu‖ (rad), the closest approach
    min ‖p − p*‖ (px), the largest retreat along the optical axis max(−t_z) (m, in the desired
    frame), the iterations run. With ``keep_series`` the (B, N) series of ‖p − p*‖, ‖t‖, ‖θu‖
    and ‖v‖ (NaN after a run's decision). The verdict's numbers, (B,) each: the iteration the
    goal was first reached (−1: never), the horizon (iterations the rule allows), N (−1: none),
    the observed rate (1/s, NaN: not measurable) and its window (−1: none), the predicted
    dominant rates r_c and r_s (1/s, :func:`controllers.outcome.dominant_rates`)."""

    outcomes: list
    outcome_iteration: np.ndarray
    iterations: np.ndarray
    final_feature_error_px: np.ndarray
    final_translation_norm: np.ndarray
    final_rotation_norm: np.ndarray
    min_feature_error_px: np.ndarray
    max_retreat: np.ndarray
    feature_error_px: np.ndarray | None = None
    translation_norm: np.ndarray | None = None
    rotation_norm: np.ndarray | None = None
    twist_norm: np.ndarray | None = None
    reached_iteration: np.ndarray | None = None
    horizon: np.ndarray | None = None
    decide_steps: np.ndarray | None = None
    observed_rate: np.ndarray | None = None
    rate_window_start: np.ndarray | None = None
    rate_window_end: np.ndarray | None = None
    predicted_rate: np.ndarray | None = None
    predicted_rate_sampled: np.ndarray | None = None

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.outcomes:
            key = "undecided" if o is None else o.value
            out[key] = out.get(key, 0) + 1
        return out


def batched_inputs(points, z_hat_star, T0, depth_ratio, seeds):
    """The batch's inputs validated and broadcast to one B: (X, ẑ*, T0, γ or None, seeds or
    None) (ShapeMismatchError if the batch sizes do not broadcast)."""
    X = as_real(points, "points")
    zh = as_real(z_hat_star, "z_hat_star")
    T = as_real(T0, "T0")
    X = X[None] if X.ndim == 2 else X
    zh = zh[None] if zh.ndim == 1 else zh
    T = T[None] if T.ndim == 2 else T
    if X.ndim != 3 or X.shape[-1] != 3 or T.shape[-2:] != (4, 4) or zh.ndim != 2:
        raise ShapeMismatchError(
            f"points (B, n, 3), ẑ* (B, n) and T0 (B, 4, 4), got {X.shape}, {zh.shape}, {T.shape}"
        )
    n = X.shape[1]
    sizes = [X.shape[0], zh.shape[0], T.shape[0]]
    if depth_ratio is not None:
        depth_ratio = as_real(depth_ratio, "depth_ratio")
        depth_ratio = depth_ratio[None] if depth_ratio.ndim == 1 else depth_ratio
        sizes.append(depth_ratio.shape[0])
    if seeds is not None:
        seeds = as_integers(seeds, "seeds", 0).reshape(-1)
        sizes.append(len(seeds))
    B = max(sizes)
    if any(s not in (1, B) for s in sizes):
        raise ShapeMismatchError(f"batch sizes {sizes} do not broadcast")
    X = np.broadcast_to(X, (B, n, 3)).copy()
    zh = np.broadcast_to(as_depths(zh, n, "z_hat_star"), (B, n)).copy()
    T = np.broadcast_to(T, (B, 4, 4)).copy()
    if depth_ratio is not None:
        depth_ratio = np.broadcast_to(as_depths(depth_ratio, n, "depth_ratio"), (B, n)).copy()
    if seeds is not None:
        seeds = np.broadcast_to(seeds, (B,)).copy()
    if np.any(X[..., 2] <= 0):
        raise NonPositiveDepthError("every point must be in front of the desired camera")
    return X, zh, T, depth_ratio, seeds


@dataclass(eq=False)
class _Batch:
    """The working set: the undecided runs (index into the full batch) and their state."""

    idx: np.ndarray
    X: np.ndarray
    R: np.ndarray
    t: np.ndarray
    sh_star: np.ndarray
    zh: np.ndarray
    ratio: np.ndarray | None
    P: np.ndarray | None
    L_star: np.ndarray | None
    carry: SeriesCarry
    n_dec: np.ndarray

    def keep(self, rows: np.ndarray) -> _Batch:
        def sub(a):
            return None if a is None else a[rows]

        return _Batch(
            self.idx[rows],
            self.X[rows],
            self.R[rows],
            self.t[rows],
            self.sh_star[rows],
            self.zh[rows],
            sub(self.ratio),
            sub(self.P),
            sub(self.L_star),
            self.carry.take(rows),
            self.n_dec[rows],
        )


def _task(b: _Batch, sh: np.ndarray, Z: np.ndarray, choice: InteractionChoice) -> np.ndarray:
    err = (sh - b.sh_star).reshape(len(sh), -1)
    if choice is InteractionChoice.DESIRED:
        return (b.P @ err[:, :, None])[:, :, 0]
    z = b.zh if b.ratio is None else b.ratio * Z
    with np.errstate(all="ignore"):
        L = interaction_matrix_unchecked(sh, np.where(z > 0, z, np.nan))
    if choice is InteractionChoice.MEAN:
        L = 0.5 * (b.L_star + L)
    e = np.full((len(sh), 6), np.nan)
    ok = np.isfinite(L).all(axis=(1, 2))
    if ok.any():
        try:
            e[ok] = _least_squares(L[ok], err[ok])
        except Exception:  # a degenerate L̂ in some run: solve one by one, NaN where degenerate
            for i in np.flatnonzero(ok):
                try:
                    e[i] = _least_squares(L[i], err[i])
                except Exception:
                    pass
    return e


def checked_settings(
    choice, lam, dt, noise_px, check_every, width, height, intrinsics, intrinsics_hat, criteria,
    seeds,
):  # fmt: skip
    """The batch's scalar settings validated (InvalidInputError naming the bad one): (L̂
    choice, λ, Δt, σ, check_every, width, height); the intrinsics and criteria checked."""
    choice = InteractionChoice.parse(choice)
    lam, dt = as_real_number(lam, "gain λ"), as_real_number(dt, "period Δt")
    if not (np.isfinite(lam) and lam > 0 and np.isfinite(dt) and dt > 0):
        raise InvalidInputError(f"λ and Δt must be finite and > 0, got {lam}, {dt}")
    noise_px = as_real_number(noise_px, "pixel noise σ")
    if not (np.isfinite(noise_px) and noise_px >= 0):
        raise InvalidInputError(f"pixel noise σ must be finite and ≥ 0, got {noise_px}")
    check_every = as_integer(check_every, "check_every", 1)
    width, height = as_integer(width, "image width", 1), as_integer(height, "image height", 1)
    for name, k in (("intrinsics", intrinsics), ("intrinsics_hat", intrinsics_hat)):
        if not isinstance(k, Intrinsics) and not (name == "intrinsics_hat" and k is None):
            raise InvalidInputError(f"{name} must be a controllers.camera.Intrinsics, got {k!r}")
    if not isinstance(criteria, OutcomeCriteria):
        raise InvalidInputError(f"criteria must be an OutcomeCriteria, got {criteria!r}")
    if noise_px > 0 and seeds is None:
        raise InvalidInputError("pixel noise needs per-run seeds")
    return choice, lam, dt, noise_px, check_every, width, height


def servo_batch(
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
    """B servos at once (see the module docstring): points (B, n, 3) or (n, 3) in the desired
    camera frame, ẑ* (B, n) or (n,), T0 (B, 4, 4) or (4, 4) (broadcast to the largest B).
    ``hold_to_end`` and ``decide_steps`` (B,) are the outcome rule's
    (:class:`controllers.outcome.OutcomeRule`); without ``decide_steps`` each run's N comes
    from its prediction at s*."""
    choice, lam, dt, noise_px, check_every, width, height = checked_settings(
        choice, lam, dt, noise_px, check_every, width, height, intrinsics, intrinsics_hat,
        criteria, seeds,
    )  # fmt: skip
    X, zh, T, ratio, seeds = batched_inputs(points, z_hat_star, T0, depth_ratio, seeds)
    B, n = X.shape[:2]
    K = intrinsics.K
    Kh = (intrinsics if intrinsics_hat is None else intrinsics_hat).K
    p_star, _ = project_to_pixels(X, K)
    sh_star = pixels_to_normalized(p_star, Kh)
    L_star = interaction_matrix(sh_star, zh)
    P = pseudo_inverse(L_star) if choice is InteractionChoice.DESIRED else None
    verdict = predict_batch_at(equilibrium_from_pixels(p_star, X[..., 2], zh, K, Kh))
    r_c, r_s = dominant_rates(verdict.eigenvalues, lam, dt)
    if decide_steps is None:
        n_dec = steps_to_decide(r_s, dt, criteria.decide_factor)
    else:
        n_dec = np.broadcast_to(as_integers(decide_steps, "decide_steps", -1), (B,)).copy()
    work = _Batch(
        np.arange(B),
        X,
        T[:, :3, :3].copy(),
        T[:, :3, 3].copy(),
        sh_star,
        zh,
        ratio,
        P,
        None if choice is InteractionChoice.DESIRED else L_star,
        SeriesCarry.initial(B),
        n_dec,
    )
    out = _Outputs(B, criteria.max_iterations, keep_series)
    rngs = None if noise_px == 0 else [np.random.default_rng(int(s)) for s in seeds]
    W = int(check_every)
    k0 = 0
    while k0 < criteria.max_iterations and len(work.idx):
        w = min(W, criteria.max_iterations - k0)
        noise = (
            None
            if rngs is None
            else np.stack([rngs[i].normal(0.0, noise_px, (w, n, 2)) for i in work.idx], axis=1)
        )
        work = _window(
            work,
            k0,
            w,
            noise,
            K,
            Kh,
            p_star,
            width,
            height,
            lam,
            dt,
            choice,
            criteria,
            out,
            hold_to_end,
        )
        k0 += w
    return out.result(dt, criteria, n_dec, r_c, r_s)


class _Outputs:
    """What the batch returns, filled as runs are decided (and the optional series)."""

    def __init__(self, B: int, N: int, keep_series: bool) -> None:
        self.code = np.full(B, -1)
        self.iteration = np.full(B, -1)
        self.iterations = np.zeros(B, int)
        self.final = np.full((3, B), np.nan)
        self.min_fe = np.full(B, np.nan)
        self.retreat = np.full(B, -np.inf)
        self.series = np.full((4, B, N), np.nan) if keep_series else None
        self.history = np.full((B, N), np.nan)  # ‖p − p*‖, for the observed rate
        self.reached = np.full(B, -1)
        self.horizon = np.full(B, N)

    def result(self, dt, criteria, n_dec, r_c, r_s) -> BatchResult:
        members = list(Outcome)
        s = self.series
        lo, hi = rate_bounds(criteria)
        rate, w0, w1 = observed_rate(self.history, dt, self.iterations, lo, hi)
        code = np.where(self.code >= 0, settle_codes(self.code, rate), self.code)
        return BatchResult(
            [None if c < 0 else members[c] for c in code.tolist()],
            self.iteration,
            self.iterations,
            self.final[0],
            self.final[1],
            self.final[2],
            self.min_fe,
            self.retreat,
            *(None,) * 4 if s is None else (s[0], s[1], s[2], s[3]),
            reached_iteration=self.reached,
            horizon=self.horizon,
            decide_steps=n_dec,
            observed_rate=rate,
            rate_window_start=w0,
            rate_window_end=w1,
            predicted_rate=r_c,
            predicted_rate_sampled=r_s,
        )


def _window(work, k0, w, noise, K, Kh, p_star, width, height, lam, dt, choice, crit, out, hold):
    """Run the working set for w iterations, classify them, keep the undecided runs."""
    Bw = work.X.shape[0]
    fe, tn, rn, tw, md, back = (np.empty((Bw, w)) for _ in range(6))
    vis = np.empty((Bw, w), bool)
    ps = p_star[work.idx]
    Kinv = normalizing_map(Kh)
    with np.errstate(all="ignore"):
        for j in range(w):
            Xc = (work.X - work.t[:, None, :]) @ work.R
            p, Z = project_to_pixels(Xc, K)
            pm = p if noise is None else p + noise[j]
            sh = apply_normalizing_map(pm, Kinv)
            v = -lam * _task(work, sh, Z, choice)
            d = p - ps
            fe[:, j] = np.sqrt((d * d).sum(axis=(1, 2)))
            tn[:, j] = np.sqrt((work.t * work.t).sum(axis=1))
            rn[:, j] = rotation_angle(work.R)
            tw[:, j] = np.sqrt((v * v).sum(axis=1))
            md[:, j] = Z.min(axis=1)
            vis[:, j] = in_image(p, Z, width, height).all(axis=1)
            back[:, j] = -work.t[:, 2]
            dR, dp = se3_exp_batch_unchecked(dt * v)  # T ← T·exp(Δt v^); NaN runs end at the check
            work.R, work.t = work.R @ dR, work.t + (work.R @ dp[:, :, None])[:, :, 0]
    res = classify_series(fe, tn, rn, tw, md, vis, crit, work.carry, work.n_dec, hold)
    decided = res.code >= 0
    cols = np.where(decided, res.iteration - k0, w - 1)
    rows = np.arange(Bw)
    ids = work.idx
    out.code[ids] = res.code
    out.iteration[ids] = res.iteration
    out.iterations[ids] = k0 + cols + 1
    out.final[:, ids] = np.stack([fe[rows, cols], tn[rows, cols], rn[rows, cols]])
    upto = np.arange(w)[None, :] <= cols[:, None]
    out.history[ids[:, None], k0 + np.arange(w)[None, :]] = np.where(upto, fe, np.nan)
    out.reached[ids] = res.reached
    out.horizon[ids] = res.horizon
    out.min_fe[ids] = np.fmin(out.min_fe[ids], np.where(upto, fe, np.inf).min(axis=1))
    out.retreat[ids] = np.maximum(out.retreat[ids], np.where(upto, back, -np.inf).max(axis=1))
    if out.series is not None:
        for i, a in enumerate((fe, tn, rn, tw)):
            out.series[i][ids[:, None], k0 + np.arange(w)[None, :]] = np.where(upto, a, np.nan)
    work.carry = res.carry
    return work.keep(~decided)
