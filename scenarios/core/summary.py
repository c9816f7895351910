"""What a run says about itself: the header printed before moving, the JSON summary (one
schema for every run, certify-then-servo included), the console lines and the recording's
Markdown.

Every number goes through :func:`scenarios.core.jsonio.strict` (NaN / inf → null), so the JSON
is strict (RFC 8259).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.exploration import ExplorationResult
from controllers.outcome import Outcome, departure_iteration, dominant_rates
from controllers.servo import ServoResult, ServoSetup
from controllers.stability import StabilityVerdict
from scenarios.core.jsonio import strict
from scenarios.core.plan import RunPlan

AGREE = {True: "AGREES", False: "DISAGREES", None: "n/a"}


def header(plan: RunPlan, setup: ServoSetup) -> str:
    """The lines printed before the robot moves: the run, ẑ*, the prediction."""
    noise = f" + σ={plan.noise_px:g} px noise" if plan.noise_px else ""
    phase = (
        ""
        if plan.estimation is None
        else f"\n   certify-then-servo: {plan.estimation.method} estimate of ẑ* from a known "
        f"motion ≤ {1e3 * plan.estimation.max_motion_m:g} mm; the guess below is what it replaces"
    )
    return "\n".join(
        [
            f"== {plan.name}: {plan.description}",
            f"   world: {plan.world} | depth: {setup.depth_description} | L̂: "
            f"{plan.settings['interaction']} | features: {plan.features}{noise} | "
            f"K̂/K = {tuple(plan.settings['intrinsics_factors'])} | seed {plan.seed}",
            f"   true desired depths z* = {fmt_vector(setup.z_star)} m, "
            f"assumed ẑ* = {fmt_vector(setup.z_hat_star)} m" + phase,
            "   " + setup.prediction.summary().replace("\n", "\n   "),
        ]
    )


def fmt_vector(v, nd: int = 3) -> str:
    """``(+0.910, +0.830, …)``: a vector with signs and ``nd`` decimals."""
    return "(" + ", ".join(f"{x:+.{nd}f}" for x in v) + ")"


def estimation_summary(ex: ExplorationResult, guess: StabilityVerdict, z_star) -> dict:
    """The certify-then-servo block of the JSON: the guess's prediction, every check, where it
    was certified (or why not), and γ = ẑ*/z* of the last estimate (evaluation only)."""
    final = ex.final
    return {
        "guess_prediction": guess.to_dict(),
        "certified": ex.certified,
        "certified_view": ex.certified_view,
        "exploration_steps": ex.steps,
        "reason": ex.reason,
        "z_star_true": np.asarray(z_star).tolist(),
        "gamma_final": None if final is None else (final.z_hat / np.asarray(z_star)).tolist(),
        "checks": [c.to_dict() for c in ex.checks],
    }


def _norm_last(a: np.ndarray) -> float | None:
    return float(np.linalg.norm(a[-1])) if len(a) else None


def run_summary(
    plan: RunPlan,
    result: ServoResult,
    exploration: ExplorationResult | None = None,
    guess: StabilityVerdict | None = None,
    fault_events: dict | None = None,
) -> dict:
    """The JSON summary of a run (strict JSON: NaN / inf → null)."""
    setup, tr = result.setup, result.trace
    fe = tr.feature_error_px
    finite = fe[np.isfinite(fe)]
    final_t = _norm_last(tr.translation_error)
    final_r = _norm_last(tr.rotation_error)
    return strict(
        {
            "scenario": plan.name,
            "description": plan.description,
            "world": plan.world,
            "options": {
                "steps": setup.steps,
                "seed": plan.seed,
                "ideal_features": not plan.rendered,
                "noise_px": plan.noise_px,
                "depth": setup.depth_description,
                **plan.settings,
            },
            "K": setup.K.K,
            "K_hat": setup.K_hat.K,
            "s_star_pixels": setup.p_star,
            "z_star": setup.z_star,
            "z_hat_star": setup.z_hat_star,
            "prediction": setup.prediction.to_dict(),
            "estimation": None
            if exploration is None
            else estimation_summary(exploration, guess, setup.z_star),
            "outcome": result.outcome.value,
            "outcome_iteration": result.outcome_iteration,
            "reason": reason(result, exploration),
            "expected": None if plan.expected is None else plan.expected.value,
            "iterations": result.iterations,
            "observed_stable": result.observed_stable,
            "prediction_agrees": result.prediction_agrees,
            "feature_error_px": {
                "initial": finite[0] if len(finite) else None,
                "min": finite.min() if len(finite) else None,
                "min_iteration": int(np.nanargmin(fe)) if len(finite) else None,
                "at_100": fe[100] if len(fe) > 100 else None,
                "final": fe[-1] if len(fe) else None,
            },
            "verdict": verdict_summary(result),
            "departure_iteration": departure_iteration(
                np.linalg.norm(tr.translation_error, axis=1)
            ),
            "final_translation_error_mm": None if final_t is None else 1e3 * final_t,
            "final_rotation_error_deg": None if final_r is None else math.degrees(final_r),
            "final_twist_norm": _norm_last(tr.twist),
            "interrupted": result.outcome is Outcome.INTERRUPTED,
            "error": result.error,
            "timings": result.timings,
            "faults": None if plan.faults is None else plan.faults.to_dict(),
            "fault_events": fault_events or {},
        }
    )


def verdict_summary(result: ServoResult) -> dict:
    """How the verdict was reached (controllers.outcome): the goal first reached, the horizon
    of the predicted dominant mode, the rates predicted (continuous r_c and sampled r_s, 1/s)
    and observed (1/s, with its window of iterations)."""
    st, rule, pred = result.state, result.setup.rule, result.setup.prediction
    gain = result.setup.law.gain(0.0)
    r_c, r_s = dominant_rates(pred.eigenvalues, gain, rule.period)
    return {
        "reached_iteration": st.reached_iteration,
        "horizon": st.horizon,
        "decide_steps": rule.decide_steps if rule.decide_steps >= 0 else None,
        "decide_factor": rule.criteria.decide_factor,
        "hold_to_end": rule.hold_to_end,
        "cap": rule.criteria.max_iterations,
        "predicted_rate": float(r_c),
        "predicted_rate_sampled": float(r_s),
        "observed_rate": st.observed_rate,
        "rate_window": None if st.rate_window[0] < 0 else list(st.rate_window),
        "noise_floor_px": rule.criteria.noise_floor_px,
    }


def reason(result: ServoResult, exploration: ExplorationResult | None) -> str:
    """Why the run ended: the servo's rule, after the exploration's verdict when there was one."""
    if exploration is None:
        return result.reason
    if not exploration.certified:
        return exploration.reason if result.error is None else result.error
    return f"{exploration.reason}; servo: {result.reason}"


def console_summary(s: dict) -> str:
    """The lines printed after the run: the outcome and why, the errors, the verdict."""
    fe = s["feature_error_px"]

    def f(x, fmt=".3g"):
        return "—" if x is None else format(x, fmt)

    lines = [
        f"   observed: {s['outcome'].upper()} at iteration {s['outcome_iteration']} "
        f"(of {s['iterations']} run, expected: {s['expected']}): {s['reason']}",
        f"   ‖s − s*‖: initial {f(fe['initial'])} px, min {f(fe['min'])} px "
        f"(it. {fe['min_iteration']}), at 100 {f(fe['at_100'])} px, final {f(fe['final'])} px",
        f"   final camera error: {f(s['final_translation_error_mm'])} mm, "
        f"{f(s['final_rotation_error_deg'])}°; final ‖v‖ {f(s['final_twist_norm'])}",
        f"   rates: predicted {f(s['verdict']['predicted_rate_sampled'], '+.4g')} s⁻¹ (sampled; "
        f"λ max Re μ {f(s['verdict']['predicted_rate'], '+.4g')}), observed "
        f"{f(s['verdict']['observed_rate'], '+.4g')} s⁻¹; horizon {s['verdict']['horizon']} of "
        f"{s['verdict']['cap']} iterations",
        f"   prediction {'STABLE' if s['prediction']['stable'] else 'UNSTABLE'} vs observation "
        f"{s['outcome']}: {AGREE[s['prediction_agrees']]}"
        + (f"  [{s['error']}]" if s["error"] else ""),
    ]
    est = s["estimation"]
    if est is not None:
        guess = "stable" if est["guess_prediction"]["stable"] else "UNSTABLE"
        verdict = "certified" if est["certified"] else "NOT certified"
        lines.insert(0, f"   estimation: the guess was {guess}; {verdict}: {est['reason']}")
    return "\n".join(lines)


def markdown(
    plan: RunPlan,
    prediction: StabilityVerdict,
    result: ServoResult | None,
    exploration: ExplorationResult | None = None,
) -> str:
    """The recording's summary: the observation first (once known), then the prediction."""
    lines = [f"# {plan.name}", "", plan.description, ""]
    if exploration is not None:
        lines += [
            "## Estimation",
            "",
            f"- {'certified' if exploration.certified else '**not certified**'}: "
            f"{exploration.reason}",
            "",
        ]
    if result is not None:
        fe = result.trace.feature_error_px
        lines += [
            "## Observation",
            "",
            f"- outcome: **{result.outcome.value}** at iteration {result.outcome_iteration}",
            f"- ‖s − s*‖ final: {fe[-1]:.3g} px (min {np.nanmin(fe):.3g} px)"
            if len(fe) and np.isfinite(fe).any()
            else "- no features",
            f"- prediction ({'stable' if prediction.stable else 'UNSTABLE'}) vs observation: "
            f"**{AGREE[result.prediction_agrees].lower()}**",
            "",
        ]
        if result.error:
            lines.insert(-1, f"- error: {result.error}")
    lines += ["## Prediction (analysis at s = s*)", "", "```", prediction.summary(), "```"]
    return "\n".join(lines)
