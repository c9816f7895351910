"""How a servo run ends: a named :class:`Outcome` decided by a pure, functional monitor.

Shared by the free-flying camera (sim/free_camera.py) and the robot loop. A run is fed,
iteration by iteration, a :class:`MonitorSample`; :func:`update` folds it into an immutable
:class:`MonitorState` which knows the ``outcome`` (``None`` while running) and the iteration at
which it was decided. :func:`classify_series` does the same fold vectorized over recorded
series (batch runs), with identical results.

Classification uses the feature error ‖s − s*‖ in **pixels** and the camera pose error, never
the task error ‖e‖ = ‖L̂⁺(s − s*)‖ alone: when Q (eq. 8) has a positive eigenvalue the loop
often settles at a spurious equilibrium where e (hence the twist v = −λe, eq. 6) vanishes while
s ≠ s*. That is :attr:`Outcome.LOCAL_MINIMUM`, distinct from unbounded growth
(:attr:`Outcome.DIVERGED`).

Decision rules, checked in this order at every iteration k (first match wins):

1. FEATURES_LOST: a point is not visible (outside the image) or some depth Z < ``min_depth``
   (near or behind the camera).
2. DIVERGED: a non-finite sample, or ‖s − s*‖ > ``divergence_factor`` × (the minimum seen so far)
   and > ``divergence_floor_px``, or the translation error > ``max_translation``.
3. LOCAL_MINIMUM: the twist norm ‖v‖ < ``twist_dead`` while ‖s − s*‖ ≥ ``feature_tol_px`` for
   ``dwell`` consecutive iterations, over which ‖s − s*‖ shrank by less than
   :data:`STALL_PROGRESS` (a slow mode still decaying towards s* is not a stall).
4. CONVERGED, early: within tolerance — ‖s − s*‖ < ``feature_tol_px`` and the pose error below
   (``translation_tol``, ``rotation_tol``) (a NaN pose error — pose unknown — is not checked)
   — for ``dwell`` consecutive iterations, and ‖s − s*‖ < :data:`RESOLUTION_PX` (the floor of
   exact features: nothing left to measure); not with ``hold_to_end``.
5. CONVERGED at the horizon (provisional): within tolerance for ``dwell`` iterations at or
   after the horizon (:func:`horizon_end`: N = :func:`decide_steps` iterations after the goal
   was first reached, N from the predicted dominant mode; a horizon beyond the cap is never
   reached: that run stays undecided), then settled by the observed rate
   of the whole run (:func:`observed_rate`, :func:`settle`): a growing error is NOT_LEFT_YET.
6. ITERATION_CAP: iteration k reaches ``max_iterations`` − 1 with none of the above.

JOINT_LIMIT and SINGULAR (reported by the rig), LAW_UNDEFINED (the law could not be evaluated),
INTERRUPTED and ERROR are set by the servo loop (:class:`OutcomeRule`, :func:`finish`).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import InvalidInputError, ShapeMismatchError
from controllers.interaction import as_integer, as_real, as_real_number


class Outcome(enum.Enum):
    """How a servo run ended."""

    CONVERGED = "converged"  # s → s* and the pose → the desired pose
    LOCAL_MINIMUM = "local_minimum"  # v ≈ 0 (e ≈ 0) while s ≠ s*: spurious equilibrium
    DIVERGED = "diverged"  # unbounded growth of ‖s − s*‖ or of the pose error
    FEATURES_LOST = "features_lost"  # a point left the image or came near/behind the camera
    JOINT_LIMIT = "joint_limit"  # robot loop: a joint limit stopped the motion
    SINGULAR = "singular"  # robot loop: singular arm Jacobian
    ITERATION_CAP = "iteration_cap"  # none of the above within the iteration budget
    NOT_LEFT_YET = "not_left_yet"  # within tolerance at the horizon, but with a growing mode
    LAW_UNDEFINED = "law_undefined"  # the law could not be evaluated: L̂ rank deficient, ẑ ≤ 0
    INTERRUPTED = "interrupted"  # stopped from outside (Ctrl-C, SIGTERM, SIGHUP)
    ERROR = "error"  # a project error stopped the run (message in the result)
    NOT_CERTIFIED = "not_certified"  # certify-then-servo: the depth estimate was not certified


@dataclass(frozen=True)
class OutcomeCriteria:
    """Thresholds of the monitor (see the module docstring for the rules).

    feature_tol_px: ‖s − s*‖ (Euclidean norm over all 2n pixel coordinates) for convergence;
    translation_tol (m) / rotation_tol (rad): pose error for convergence;
    dwell: consecutive iterations a convergence / stall condition must hold;
    twist_dead: ‖v‖ (m/s and rad/s mixed, the 6-vector norm) below which the loop is stalled;
    divergence_factor, divergence_floor_px: growth of ‖s − s*‖ over its running minimum;
    max_translation (m): pose error beyond which the run diverged;
    min_depth (m): a point nearer than this is lost; max_iterations: the budget (the cap);
    decide_factor F: a run is decided once its dominant mode has changed by F (the horizon,
    :func:`decide_steps`); noise_floor_px: the measured floor of ‖p − p*‖ at the goal (0 for
    exact features), under which the error says nothing about the modes.
    """

    feature_tol_px: float = 0.5
    translation_tol: float = 1e-4
    rotation_tol: float = math.radians(0.01)
    dwell: int = 10
    twist_dead: float = 1e-6
    divergence_factor: float = 50.0
    divergence_floor_px: float = 50.0
    max_translation: float = 1.0
    min_depth: float = 0.05
    max_iterations: int = 2000
    decide_factor: float = 1e4
    noise_floor_px: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # numbers, and counts that are integers
            check = as_integer if f.name in ("dwell", "max_iterations") else as_real_number
            check(getattr(self, f.name), f"OutcomeCriteria.{f.name}")
        positive = {
            "feature_tol_px": self.feature_tol_px,
            "translation_tol": self.translation_tol,
            "rotation_tol": self.rotation_tol,
            "twist_dead": self.twist_dead,
            "divergence_floor_px": self.divergence_floor_px,
            "max_translation": self.max_translation,
        }
        for name, v in positive.items():
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"OutcomeCriteria.{name} must be finite and > 0, got {v}")
        if not (math.isfinite(self.divergence_factor) and self.divergence_factor > 1):
            raise InvalidInputError(
                f"OutcomeCriteria.divergence_factor must be > 1, got {self.divergence_factor}"
            )
        if not (math.isfinite(self.decide_factor) and self.decide_factor > 1):
            raise InvalidInputError(
                f"OutcomeCriteria.decide_factor must be > 1, got {self.decide_factor}"
            )
        if not (math.isfinite(self.noise_floor_px) and self.noise_floor_px >= 0):
            raise InvalidInputError(
                f"OutcomeCriteria.noise_floor_px must be ≥ 0, got {self.noise_floor_px}"
            )
        if not (math.isfinite(self.min_depth) and self.min_depth >= 0):
            raise InvalidInputError(f"OutcomeCriteria.min_depth must be ≥ 0, got {self.min_depth}")
        if self.dwell < 1 or self.max_iterations < 1:
            raise InvalidInputError(
                f"dwell and max_iterations must be ≥ 1, got {self.dwell}, {self.max_iterations}"
            )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MonitorSample:
    """What the monitor sees at one iteration.

    feature_error_px: ‖s − s*‖ in pixels; translation_error (m) and rotation_error (rad, ‖θu‖):
    camera pose error w.r.t. the desired pose (NaN if unknown); twist_norm: ‖v‖;
    min_depth: min_i Z_i (m); all_visible: every point inside the image.
    """

    iteration: int
    feature_error_px: float
    translation_error: float
    rotation_error: float
    twist_norm: float
    min_depth: float
    all_visible: bool


@dataclass(frozen=True)
class MonitorState:
    """The fold of the samples so far. ``outcome`` is None while the run goes on."""

    outcome: Outcome | None = None
    outcome_iteration: int | None = None
    iterations: int = 0
    min_feature_error_px: float = math.inf
    min_iteration: int | None = None
    max_feature_error_px: float = 0.0
    last_feature_error_px: float = math.nan
    last_translation_error: float = math.nan
    converged_run: int = 0
    stalled_run: int = 0
    reached_iteration: int | None = None
    horizon: int | None = None
    observed_rate: float = math.nan
    rate_window: tuple[int, int] = (-1, -1)
    recent_feature_error_px: tuple[float, ...] = ()  # the last ``dwell`` values, oldest first

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["rate_window"] = list(self.rate_window)
        d["observed_rate"] = None if math.isnan(self.observed_rate) else self.observed_rate
        del d["recent_feature_error_px"]
        d["outcome"] = None if self.outcome is None else self.outcome.value
        return d


def finish(state: MonitorState, outcome: Outcome, iteration: int) -> MonitorState:
    """Set an outcome decided outside the monitor (JOINT_LIMIT, SINGULAR, …); first one wins."""
    if state.outcome is not None:
        return state
    if not isinstance(outcome, Outcome):
        raise InvalidInputError(f"outcome must be an Outcome, got {outcome!r}")
    return dataclasses.replace(
        state, outcome=outcome, outcome_iteration=as_integer(iteration, "iteration")
    )


def horizon_end(
    max_iterations: int, reached: int | None, decide_steps: int, dwell: int, hold_to_end: bool
) -> int:
    """The iteration (exclusive) at which a run is judged: ``decide_steps`` N after it first
    reached the goal (plus ``dwell``); the cap ``max_iterations`` when the run has not reached
    the goal, when N < 0 (no predicted rate) or with ``hold_to_end``. It may lie beyond the
    cap: such a run cannot be decided within its budget (it ends ``iteration_cap``, and the
    horizon says how far it was from being decided)."""
    if hold_to_end or decide_steps < 0 or reached is None:
        return int(max_iterations)
    return int(reached + decide_steps + dwell)


def update(
    state: MonitorState,
    sample: MonitorSample,
    criteria: OutcomeCriteria,
    decide_steps: int = -1,
    hold_to_end: bool = False,
) -> MonitorState:
    """Fold one sample into the state (pure); once an outcome is set, the state is returned.

    ``decide_steps`` N (:func:`decide_steps`, −1: none) sets the horizon
    (:func:`horizon_end`); a CONVERGED verdict is provisional until :func:`settle` has seen
    the observed rate of the whole run."""
    if state.outcome is not None:
        return state
    fe = as_real_number(sample.feature_error_px, "feature_error_px")
    te = as_real_number(sample.translation_error, "translation_error")
    re = as_real_number(sample.rotation_error, "rotation_error")
    tw = as_real_number(sample.twist_norm, "twist_norm")
    md = as_real_number(sample.min_depth, "min_depth")
    k = as_integer(sample.iteration, "iteration")
    if not isinstance(sample.all_visible, bool | np.bool_):
        raise InvalidInputError(f"all_visible must be True or False, got {sample.all_visible!r}")
    new_min = fe < state.min_feature_error_px
    mn = fe if new_min else state.min_feature_error_px
    conv = (
        fe < criteria.feature_tol_px
        and not te >= criteria.translation_tol
        and not re >= criteria.rotation_tol
    )
    stall = tw < criteria.twist_dead and fe >= criteria.feature_tol_px
    conv_run = state.converged_run + 1 if conv else 0
    stall_run = state.stalled_run + 1 if stall else 0
    recent = (*state.recent_feature_error_px, fe)[-criteria.dwell :]
    reached = (
        state.reached_iteration if state.reached_iteration is not None else (k if conv else None)
    )
    c = criteria
    horizon = horizon_end(c.max_iterations, reached, decide_steps, c.dwell, hold_to_end)
    outcome = None
    if not sample.all_visible or not md >= criteria.min_depth:
        outcome = Outcome.FEATURES_LOST
    elif (
        not (math.isfinite(fe) and math.isfinite(tw))
        or (fe > criteria.divergence_factor * mn and fe > criteria.divergence_floor_px)
        or te > criteria.max_translation
    ):
        outcome = Outcome.DIVERGED
    elif stall_run >= c.dwell and fe >= (1.0 - STALL_PROGRESS) * recent[0]:
        outcome = Outcome.LOCAL_MINIMUM
    elif not hold_to_end and conv_run >= c.dwell and fe < RESOLUTION_PX:
        outcome = Outcome.CONVERGED  # at the floor: nothing left to measure or to reveal
    elif k >= horizon - 1 and conv_run >= c.dwell:
        outcome = Outcome.CONVERGED  # provisional: settle() checks the observed rate
    elif k >= c.max_iterations - 1:
        outcome = Outcome.ITERATION_CAP
    return MonitorState(
        outcome=outcome,
        outcome_iteration=None if outcome is None else k,
        iterations=state.iterations + 1,
        min_feature_error_px=mn,
        min_iteration=k if new_min else state.min_iteration,
        max_feature_error_px=max(state.max_feature_error_px, fe)
        if math.isfinite(fe)
        else state.max_feature_error_px,
        last_feature_error_px=fe,
        last_translation_error=te,
        converged_run=conv_run,
        stalled_run=stall_run,
        reached_iteration=reached,
        horizon=horizon,
        recent_feature_error_px=recent,
    )


@dataclass(frozen=True)
class OutcomeRule:
    """How the servo loop decides: the monitor's criteria, what the rig and the law report,
    the horizon and the unit of the observed rate.

    hold_to_end: no early convergence and the horizon is the cap (a locally unstable
    equilibrium first *looks* converged: the unstable mode starts tiny); decide_steps: N of
    :func:`decide_steps` (−1: the cap is the horizon; :meth:`with_prediction` sets it from
    the prediction); period: Δt (s), the observed rate is in 1/s (1.0: per iteration).
    """

    criteria: OutcomeCriteria = dataclasses.field(default_factory=OutcomeCriteria)
    hold_to_end: bool = False
    decide_steps: int = -1
    period: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.criteria, OutcomeCriteria):
            raise InvalidInputError(f"criteria must be an OutcomeCriteria, got {self.criteria!r}")
        if not isinstance(self.hold_to_end, bool | np.bool_):
            raise InvalidInputError(f"hold_to_end must be True or False, got {self.hold_to_end!r}")
        as_integer(self.decide_steps, "decide_steps", -1)
        p = as_real_number(self.period, "period Δt")
        if not (math.isfinite(p) and p > 0):
            raise InvalidInputError(f"period Δt must be finite and > 0, got {p}")

    def with_prediction(self, eigenvalues, gain: float, period: float) -> OutcomeRule:
        """This rule with the horizon of the predicted dominant sampled rate (eigenvalues of Q,
        eq. 8, gain λ at the goal (1/s), period Δt (s)); see :func:`decide_steps`."""
        _, r_s = dominant_rates(eigenvalues, gain, period)
        n = int(decide_steps(r_s, period, self.criteria.decide_factor))
        return dataclasses.replace(self, decide_steps=n, period=float(period))

    def update(
        self,
        state: MonitorState,
        sample: MonitorSample,
        *,
        law_failed: bool = False,
        joint_limit: bool = False,
        singular: bool = False,
    ) -> MonitorState:
        """Fold one step: a law that could not be evaluated ends the run first; then the
        monitor (:func:`update`); then a joint limit or a singular arm."""
        if law_failed:
            return finish(state, Outcome.LAW_UNDEFINED, sample.iteration)
        new = update(state, sample, self.criteria, self.decide_steps, self.hold_to_end)
        if new.outcome is None and joint_limit:
            return finish(new, Outcome.JOINT_LIMIT, sample.iteration)
        if new.outcome is None and singular:
            return finish(new, Outcome.SINGULAR, sample.iteration)
        return new

    def final(
        self, state: MonitorState, iterations: int, feature_error_px: np.ndarray | None = None
    ) -> MonitorState:
        """The outcome once the loop has stopped after ``iterations`` steps: an undecided run
        hit the cap; with the run's ‖p − p*‖ series (T,), the observed rate is measured
        (:func:`observed_rate`) and a provisional convergence settled (:func:`settle`)."""
        state = finish(state, Outcome.ITERATION_CAP, max(iterations - 1, 0))
        if feature_error_px is None or iterations < 1:
            return state
        lo, hi = rate_bounds(self.criteria)
        rate, a, b = observed_rate(feature_error_px, self.period, iterations, lo, hi)
        return settle(state, float(rate[0]), (int(a[0]), int(b[0])))


def settle(state: MonitorState, rate: float, window: tuple[int, int]) -> MonitorState:
    """Record the observed rate and settle a provisional CONVERGED: a run whose error grows
    over the window (rate ≥ 0) has not left yet (NOT_LEFT_YET); NaN (nothing measurable:
    the error sat below the floor) stays converged."""
    outcome = state.outcome
    if outcome is Outcome.CONVERGED and rate >= 0:
        outcome = Outcome.NOT_LEFT_YET
    return dataclasses.replace(
        state, outcome=outcome, observed_rate=float(rate), rate_window=tuple(window)
    )


def dominant_rates(eigenvalues, gain: float, period: float):
    """The predicted dominant rates (1/s) of eigenvalues μ (..., 6) of Q (eq. 8): the paper's
    continuous r_c = λ max Re μ (ė = λQe near s*) and the sampled r_s = max ln|1 + λΔtμ| / Δt
    of the loop T ← T·exp(Δt v^), whose error obeys e_{k+1} ≈ (I + λΔtQ) e_k. Vectorized over
    the leading axes; the two agree as λΔt|μ| → 0."""
    mu = np.asarray(eigenvalues, dtype=complex)
    lam, dt = float(gain), float(period)
    r_c = lam * mu.real.max(axis=-1)
    with np.errstate(divide="ignore"):
        r_s = np.log(np.abs(1.0 + lam * dt * mu)).max(axis=-1) / dt
    return r_c, r_s


def decide_steps(rate_sampled, period: float, factor: float):
    """N = ⌈ln F / (|r_s| Δt)⌉: the iterations for the dominant mode (sampled rate r_s, 1/s) to
    change by the factor F — the horizon after the goal is first reached. −1 where r_s is 0 or
    not finite (no horizon: the cap decides). Vectorized (int64)."""
    r = np.abs(np.asarray(rate_sampled, dtype=float)) * float(period)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.ceil(math.log(float(factor)) / r)
    ok = np.isfinite(n) & (r > 0)
    return np.where(ok, np.minimum(np.where(ok, n, 0.0), 2.0**62), -1).astype(np.int64)


#: A stall (LOCAL_MINIMUM) needs ‖p − p*‖ to have shrunk by less than this fraction over the
#: ``dwell`` iterations of dead twist: a mode that slow (0.1 % over 0.4 s is 2.5·10⁻³ s⁻¹ on the
#: free camera) could not be resolved within any budget of the studies anyway.
STALL_PROGRESS = 1e-3

#: ‖p − p*‖ (px) below which exact features say nothing more: 100 × the round-off of an exact
#: projection at the goal (~10⁻¹¹ px). A run within tolerance that gets there has converged:
#: a growing mode hidden below it would still be under 10⁻⁵ px after growing by F = 10⁴.
RESOLUTION_PX = 1e-9


def rate_bounds(criteria: OutcomeCriteria) -> tuple[float, float]:
    """The band (lo, hi] of ‖p − p*‖ (px) in which the observed rate is measured: above
    max(:data:`RESOLUTION_PX`, 3 × noise_floor_px) (below: round-off or detection noise) and
    up to min(10 × feature_tol_px, divergence_floor_px) (beyond: not the linearisation at
    s*)."""
    c = criteria
    lo = max(RESOLUTION_PX, 3.0 * c.noise_floor_px)
    return lo, min(10.0 * c.feature_tol_px, c.divergence_floor_px)


#: How far above its smallest value so far the error is still used for the observed rate.
RATE_GROWTH = 10.0


def observed_rate(feature_error_px, period: float, end, lo: float, hi: float):
    """The observed rate of each run (1/s): the least-squares slope of ln ‖p − p*‖ against
    time over the run's window. Arrays (B, T) or (T,); ``end`` (B,) or scalar: the iterations
    run (columns ≥ end are ignored). Returns (rate, start, end) of shape (B,): NaN and −1 where
    nothing can be measured.

    The window: of the iterations k < end with lo < ‖p − p*‖_k ≤ hi (:func:`rate_bounds`, the
    band where the error is measurable and the loop linear) and ‖p − p*‖_k ≤ G · min_{j≤k}
    ‖p − p*‖_j (G = :data:`RATE_GROWTH`: a growing mode is followed for a decade above the
    smallest error, beyond which the quadratic terms bend a slow rate), call k_lo the first and
    k_hi the last; the window is those of them with k ≥ k_lo + ⌊(k_hi − k_lo)/2⌋ — the later
    half of the span, where the faster modes have died out and the dominant mode dominates.
    (Starting a growing run's span at its smallest error instead was tried: it gained little on
    unstable runs and turned the dips of a decaying complex pair into false growth.)
    Fewer than 3 points in the band or in the window: NaN.
    """
    fe = np.atleast_2d(np.asarray(feature_error_px, dtype=float))
    B, T = fe.shape
    k = np.arange(T)
    end = np.broadcast_to(np.asarray(end, dtype=np.int64), (B,))
    with np.errstate(invalid="ignore"):
        live = (k[None, :] < end[:, None]) & np.isfinite(fe)
        low = np.fmin.accumulate(np.where(live, fe, np.inf), axis=1)  # running minimum
        band = live & (fe > lo) & (fe <= hi) & (fe <= RATE_GROWTH * low)
    any_ = band.any(axis=1)
    k_lo = np.where(any_, band.argmax(axis=1), 0)
    k_hi = np.where(any_, T - 1 - band[:, ::-1].argmax(axis=1), 0)
    w = band & (k[None, :] >= (k_lo + (k_hi - k_lo) // 2)[:, None])
    m = w.sum(axis=1)
    ok = (band.sum(axis=1) >= 3) & (m >= 3)
    x = np.where(w, k[None, :].astype(float), 0.0)
    y = np.where(w, np.log(np.where(w, fe, 1.0)), 0.0)
    mm = np.maximum(m, 1)
    xm = x.sum(axis=1) / mm
    ym = y.sum(axis=1) / mm
    dx = np.where(w, x - xm[:, None], 0.0)
    dy = np.where(w, y - ym[:, None], 0.0)
    den = (dx * dx).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = (dx * dy).sum(axis=1) / den / float(period)
    start = np.where(ok, np.where(w, k[None, :], T).min(axis=1), -1)
    stop = np.where(ok, np.where(w, k[None, :], -1).max(axis=1), -1)
    return np.where(ok, rate, np.nan), start, stop


def explain(state: MonitorState, criteria: OutcomeCriteria, error: str | None = None) -> str:
    """One sentence on why a run ended as it did, with the numbers that decided it."""
    o, k, c = state.outcome, state.outcome_iteration, criteria
    last, best = state.last_feature_error_px, state.min_feature_error_px
    rate = state.observed_rate
    seen = "not measurable" if math.isnan(rate) else f"{rate:+.4g} s⁻¹"
    if state.rate_window != (-1, -1):
        seen += f" over iterations {state.rate_window[0]}–{state.rate_window[1]}"
    if o is Outcome.CONVERGED:
        return (
            f"‖p − p*‖ and the pose error stayed below {c.feature_tol_px:g} px / "
            f"{1e3 * c.translation_tol:g} mm / {math.degrees(c.rotation_tol):g}° for {c.dwell} "
            f"steps (decided at iteration {k}, first reached at {state.reached_iteration}); "
            f"observed rate {seen}: no growing mode"
        )
    if o is Outcome.NOT_LEFT_YET:
        return (
            f"within {c.feature_tol_px:g} px / {1e3 * c.translation_tol:g} mm / "
            f"{math.degrees(c.rotation_tol):g}° at the horizon (iteration {k}), but the error "
            f"grows: observed rate {seen} — it has not left yet"
        )
    if o is Outcome.ITERATION_CAP:
        return (
            f"undecided after {state.iterations} steps: ‖p − p*‖ = {last:.3g} px (min {best:.3g} "
            f"px); converging needs < {c.feature_tol_px:g} px and the pose error below "
            f"{1e3 * c.translation_tol:g} mm / {math.degrees(c.rotation_tol):g}° for {c.dwell} "
            f"steps at the horizon, diverging > {c.divergence_factor:g} × the minimum and > "
            f"{c.divergence_floor_px:g} px (observed rate {seen}) — give it more steps"
        )
    if o is Outcome.DIVERGED:
        te = state.last_translation_error
        if not (math.isfinite(last) and math.isfinite(te)):
            return f"at iteration {k} a value was not finite (‖p − p*‖ = {last}, ‖t‖ = {te})"
        if te > c.max_translation:
            return (
                f"at iteration {k} the camera was {1e3 * te:.4g} mm from the goal (> "
                f"{1e3 * c.max_translation:g} mm); ‖p − p*‖ = {last:.3g} px, min {best:.3g} px"
            )
        return (
            f"at iteration {k} ‖p − p*‖ = {last:.3g} px: > {c.divergence_factor:g} × its minimum "
            f"{best:.3g} px and > {c.divergence_floor_px:g} px"
        )
    if o is Outcome.LOCAL_MINIMUM:
        return (
            f"the twist stayed below {c.twist_dead:g} for {c.dwell} steps while ‖p − p*‖ = "
            f"{last:.3g} px ≥ {c.feature_tol_px:g} px: a spurious equilibrium (e = 0, s ≠ s*)"
        )
    if o is Outcome.FEATURES_LOST:
        return f"at iteration {k} a point was not seen, or nearer than {c.min_depth:g} m"
    text = {
        Outcome.JOINT_LIMIT: "a joint would have passed its limit",
        Outcome.SINGULAR: "the arm reached a singular configuration",
        Outcome.LAW_UNDEFINED: "the law could not be evaluated",
        Outcome.INTERRUPTED: "stopped from outside",
        Outcome.ERROR: "a project error stopped the run",
        Outcome.NOT_CERTIFIED: "the depth estimate was not certified, so the servo never started",
    }.get(o, "still running")
    return f"{text} at iteration {k}" + (f": {error}" if error else "")


def observed_stable(outcome: Outcome | None) -> bool | None:
    """Whether an outcome shows local stability (None: the run says nothing about it)."""
    if outcome is Outcome.CONVERGED:
        return True
    if outcome in (
        Outcome.DIVERGED,
        Outcome.LOCAL_MINIMUM,
        Outcome.FEATURES_LOST,
        Outcome.NOT_LEFT_YET,
    ):
        return False
    return None


def _run_length(b: np.ndarray) -> np.ndarray:
    """Length of the run of True ending at each index along the last axis (0 where False)."""
    T = b.shape[-1]
    idx = np.arange(T)
    last_false = np.where(b, -1, idx)
    last_false = np.maximum.accumulate(last_false, axis=-1)
    return np.where(b, idx - last_false, 0)


@dataclass(frozen=True)
class SeriesCarry:
    """What the fold of :func:`classify_series` carries from one window of iterations to the
    next (arrays of shape (B,)): the running minimum of ‖s − s*‖, the lengths of the
    convergence and stall runs ending at the window's last column and the iteration at which
    the goal was first reached (−1: not yet). ``start`` is the iteration of the next window's
    first column."""

    min_feature_error_px: np.ndarray
    converged_run: np.ndarray
    stalled_run: np.ndarray
    reached: np.ndarray
    start: int = 0
    tail: np.ndarray | None = None  # (B, dwell − 1): the last values of ‖s − s*‖ (None: none)

    @classmethod
    def initial(cls, B: int) -> SeriesCarry:
        return cls(np.full(B, np.inf), np.zeros(B, int), np.zeros(B, int), np.full(B, -1), 0)

    def take(self, rows: np.ndarray) -> SeriesCarry:
        """The carry of a subset of the runs (boolean mask or indices)."""
        return SeriesCarry(
            self.min_feature_error_px[rows],
            self.converged_run[rows],
            self.stalled_run[rows],
            self.reached[rows],
            self.start,
            None if self.tail is None else self.tail[rows],
        )


@dataclass(frozen=True)
class SeriesOutcome:
    """Vectorized classification of B runs (arrays of shape (B,)): the outcome codes (index in
    ``list(Outcome)``, −1 while undecided), the iteration of the decision (−1 if undecided),
    the running-minimum feature error at that iteration, the iteration the goal was first
    reached (−1: not yet), the horizon (:func:`horizon_end`) and the carry to the next window.
    A CONVERGED code is provisional until :func:`settle_codes` has seen the observed rate."""

    code: np.ndarray
    iteration: np.ndarray
    min_feature_error_px: np.ndarray
    carry: SeriesCarry | None = None
    reached: np.ndarray | None = None
    horizon: np.ndarray | None = None

    def outcomes(self) -> list[Outcome | None]:
        members = list(Outcome)
        return [None if c < 0 else members[c] for c in self.code.tolist()]


def _carried_run_length(b: np.ndarray, carried: np.ndarray) -> np.ndarray:
    """:func:`_run_length` with ``carried`` (B,) True steps before the first column."""
    rl = _run_length(b)
    T = b.shape[-1]
    first_false = np.where(b.all(axis=-1), T, np.argmin(b, axis=-1))
    leading = np.arange(T)[None, :] < first_false[:, None]
    return np.where(leading, rl + carried[:, None], rl)


def _series(a: np.ndarray, shape: tuple, name: str) -> np.ndarray:
    """A series (T,) or (B, T) broadcast to ``shape`` (ShapeMismatchError if it cannot be)."""
    try:
        return np.broadcast_to(np.atleast_2d(a), shape)
    except ValueError:
        raise ShapeMismatchError(f"{name} of shape {a.shape} does not fit {shape}") from None


def classify_series(
    feature_error_px: np.ndarray,
    translation_error: np.ndarray,
    rotation_error: np.ndarray,
    twist_norm: np.ndarray,
    min_depth: np.ndarray,
    all_visible: np.ndarray,
    criteria: OutcomeCriteria,
    carry: SeriesCarry | None = None,
    decide_steps: np.ndarray | int = -1,
    hold_to_end: bool = False,
) -> SeriesOutcome:
    """The fold of :func:`update` over recorded series, vectorized: arrays (B, T) or (T,);
    ``decide_steps`` (B,) or scalar, N of each run (:func:`horizon_end`).

    Column k of the series is iteration ``carry.start + k`` (0 without a carry): a long run can
    be classified window by window, carrying the state (:class:`SeriesCarry`), with the same
    result as one call on the whole series. Gives the same outcome and iteration as folding
    :func:`update` sample by sample (tested). Runs still undecided at the last column get −1.
    """
    if not isinstance(criteria, OutcomeCriteria):
        raise InvalidInputError(f"criteria must be an OutcomeCriteria, got {criteria!r}")
    fe = np.atleast_2d(as_real(feature_error_px, "feature_error_px"))
    if fe.ndim != 2:
        raise ShapeMismatchError(f"series must be (T,) or (B, T), got {fe.shape}")
    if fe.shape[-1] == 0:
        raise InvalidInputError("series must hold at least one iteration")
    series = {
        "translation_error": translation_error,
        "rotation_error": rotation_error,
        "twist_norm": twist_norm,
        "min_depth": min_depth,
    }
    arrs = [_series(as_real(a, name), fe.shape, name) for name, a in series.items()]
    te, re, tw, md = arrs
    visible = np.asarray(all_visible)
    if visible.dtype.kind != "b":
        raise InvalidInputError(f"all_visible must be booleans, got {visible.dtype}")
    vis = _series(visible, fe.shape, "all_visible")
    B, T = fe.shape
    carry = SeriesCarry.initial(B) if carry is None else carry
    n_dec = np.broadcast_to(np.asarray(decide_steps, dtype=np.int64), (B,))
    fe_min = np.minimum.accumulate(
        np.concatenate(
            [carry.min_feature_error_px[:, None], np.where(np.isnan(fe), np.inf, fe)], axis=-1
        ),
        axis=-1,
    )[:, 1:]
    c = criteria
    with np.errstate(invalid="ignore"):
        conv = (fe < c.feature_tol_px) & ~(te >= c.translation_tol) & ~(re >= c.rotation_tol)
        stall = (tw < c.twist_dead) & (fe >= c.feature_tol_px)
        lost = ~vis | ~(md >= c.min_depth)
        div = (
            ~(np.isfinite(fe) & np.isfinite(tw))
            | ((fe > c.divergence_factor * fe_min) & (fe > c.divergence_floor_px))
            | (te > c.max_translation)
        )
        early = (fe < RESOLUTION_PX) & (not hold_to_end)
    conv_rl = _carried_run_length(conv, carry.converged_run)
    stall_rl = _carried_run_length(stall, carry.stalled_run)
    d1 = c.dwell - 1
    tail = np.full((B, d1), np.nan) if carry.tail is None else carry.tail
    fe_ext = np.concatenate([tail, fe], axis=-1)  # column j: iteration start − (dwell − 1) + j
    with np.errstate(invalid="ignore"):
        stuck = fe >= (1.0 - STALL_PROGRESS) * fe_ext[:, :T]  # vs ‖s − s*‖ dwell − 1 steps ago
    cols = carry.start + np.arange(T)
    first_conv = np.where(conv.any(axis=-1), conv.argmax(axis=-1), T)
    reached = np.where(
        carry.reached >= 0, carry.reached, np.where(first_conv < T, first_conv + carry.start, -1)
    )
    open_ = hold_to_end | (n_dec < 0) | (reached < 0)
    with np.errstate(over="ignore"):
        capped = reached + np.maximum(n_dec, 0) + c.dwell  # may lie beyond the cap
    horizon = np.where(open_, c.max_iterations, capped)
    at_horizon = cols[None, :] >= (horizon - 1)[:, None]
    at_cap = np.broadcast_to(cols[None, :] >= c.max_iterations - 1, (B, T))
    members = list(Outcome)
    code = np.full((B, T), -1)
    # assign in reverse priority so that the highest-priority rule wins
    for mask, out in (
        (at_cap, Outcome.ITERATION_CAP),
        (at_horizon & (conv_rl >= c.dwell), Outcome.CONVERGED),
        (early & (conv_rl >= c.dwell), Outcome.CONVERGED),
        ((stall_rl >= c.dwell) & stuck, Outcome.LOCAL_MINIMUM),
        (div, Outcome.DIVERGED),
        (lost, Outcome.FEATURES_LOST),
    ):
        code = np.where(mask, members.index(out), code)
    decided = code >= 0
    any_dec = decided.any(axis=-1)
    first = np.where(any_dec, decided.argmax(axis=-1), -1)
    rows = np.arange(B)
    col = np.maximum(first, 0)
    # a run decided before it first reached the goal did not reach it
    reached = np.where(any_dec & (carry.reached < 0) & (first_conv > first), -1, reached)
    horizon = np.where(open_ | (reached < 0), c.max_iterations, capped)
    nxt = SeriesCarry(
        fe_min[:, -1],
        conv_rl[:, -1],
        stall_rl[:, -1],
        reached,
        carry.start + T,
        fe_ext[:, fe_ext.shape[1] - d1 :],
    )
    return SeriesOutcome(
        code=np.where(any_dec, code[rows, col], -1),
        iteration=np.where(any_dec, first + carry.start, -1),
        min_feature_error_px=fe_min[rows, col],
        carry=nxt,
        reached=reached,
        horizon=horizon,
    )


def settle_codes(code: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """:func:`settle` over outcome codes (B,): a provisional CONVERGED whose observed rate is
    ≥ 0 becomes NOT_LEFT_YET."""
    members = list(Outcome)
    grow = (np.asarray(code) == members.index(Outcome.CONVERGED)) & (np.asarray(rate) >= 0)
    return np.where(grow, members.index(Outcome.NOT_LEFT_YET), code)


#: A camera has *left the goal* once its translation error exceeds this multiple of the initial
#: one: a pose-based onset of divergence that does not depend on the stopping rule and that is
#: usable with noise, where the feature error never settles.
DEPARTURE_FACTOR = 10.0


def departure_iteration(translation_norm: np.ndarray, factor: float = DEPARTURE_FACTOR):
    """First iteration k with ‖t_k‖ > ``factor`` · ‖t_0‖ (None: never), for a series (T,) of
    translation-error norms; for a batch (B, T) an int array with −1 where never."""
    t = as_real(translation_norm, "translation_norm")
    factor = as_real_number(factor, "departure factor")
    if t.ndim not in (1, 2):
        raise ShapeMismatchError(f"a series is (T,) or (B, T), got {t.shape}")
    if t.ndim == 2 and t.shape[1] == 0:
        raise InvalidInputError("series must hold at least one iteration")
    if t.ndim == 1:
        idx = np.flatnonzero(t > factor * t[0]) if t.size else np.zeros(0, int)
        return None if idx.size == 0 else int(idx[0])
    above = t > factor * t[:, :1]
    return np.where(above.any(axis=1), np.argmax(above, axis=1), -1)
