"""The rows of one chunk of a study: a pure function of (spec, chunk), the same wherever it runs.

A chunk is a contiguous range of run indices of a :class:`scenarios.study.spec.StudySpec`
(``chunk_size`` runs). Free-camera runs go through the batched loop
(:func:`controllers.kernels.servo_batch_kernel`, the compiled batch, equal to the numpy
:func:`controllers.batch.servo_batch` in tests; grouped by the scalars it takes: L̂ choice, λ,
σ, K̂ and the number of points) and the batched local prediction at s*
(:func:`controllers.stability.predict_batch_at`); Panda runs through
:func:`scenarios.core.runner.run`, one at a time. What a run is: :mod:`scenarios.study.problem`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pyarrow as pa

from controllers.camera import pixels_to_normalized, project_to_pixels
from controllers.depth import PerturbedDepth
from controllers.errors import IBVSError
from controllers.ibvs import ConstantGain, InteractionChoice
from controllers.kernels import servo_batch_kernel
from controllers.lie import invert, so3_log
from controllers.outcome import Outcome, dominant_rates
from controllers.stability import dominant_share, equilibrium_from_pixels, predict_batch_at
from scenarios.core.jsonio import strict
from scenarios.core.runner import RunOptions, estimated_intrinsics, run
from scenarios.study.dataset import SCHEMA
from scenarios.study.problem import Problem, base_points, problem
from scenarios.study.spec import StudySpec


def run_chunk(spec: StudySpec, k: int, start: int, stop: int) -> pa.Table:
    """The rows of runs [start, stop) (chunk k) as an Arrow table of :data:`SCHEMA`."""
    cols = spec.runs(start, stop)
    rows = [{key: cols[key][i] for key in cols} for i in range(stop - start)]
    X_base = base_points(spec)
    problems = [problem(spec, r, X_base) for r in rows]
    out: list[dict] = [None] * len(rows)
    free = [i for i, r in enumerate(rows) if r["world"] == "free_camera"]
    for i in set(range(len(rows))) - set(free):
        out[i] = _panda_row(spec, rows[i], problems[i])
    for idx in _groups(rows, problems, free):
        for i, res in zip(idx, free_rows(spec, [rows[i] for i in idx], [problems[i] for i in idx])):
            out[i] = res
    for i, r in enumerate(rows):
        out[i] = {**strict(r), "chunk": k, **out[i]}
    return pa.Table.from_pylist(out, schema=SCHEMA)


def _groups(rows, problems, free) -> list[list[int]]:
    """Free-camera runs grouped by what the batch takes as one scalar (in run order)."""
    groups: dict = {}
    for i in free:
        r = rows[i]
        key = (
            r["interaction"],
            r["gain"],
            r["noise_px"],
            r["intrinsics_error"],
            len(problems[i].X),
        )
        groups.setdefault(key, []).append(i)
    return list(groups.values())


_EMPTY = {
    "pred_max_real": None,
    "pred_stable": None,
    "pred_routh_hurwitz": None,
    "pred_margin": None,
    "pred_rate": None,
    "pred_rate_sampled": None,
    "outcome_iteration": None,
    "iterations": 0,
    "reached_iteration": -1,
    "horizon": None,
    "decide_steps": -1,
    "cap": None,
    "obs_rate": None,
    "rate_window_start": -1,
    "rate_window_end": -1,
    "dominant_share": None,
    "final_feature_error_px": None,
    "final_translation_error_mm": None,
    "final_rotation_error_deg": None,
    "min_feature_error_px": None,
    "max_retreat_mm": None,
    "run_time_s": 0.0,
}


def free_rows(spec: StudySpec, rows: list[dict], probs: list[Problem]) -> list[dict]:
    """One servo_batch call for a group of free-camera runs that share the batch's scalars."""
    r0 = rows[0]
    scn = replace(spec.scenario_for("free_camera"), intrinsics_factors=intrinsics_factors(r0))
    K, K_hat = scn.camera.intrinsics, estimated_intrinsics(scn)
    ok = [i for i, p in enumerate(probs) if p.invalid is None]
    result = [
        {**_EMPTY, "n_points": len(p.X), "outcome": Outcome.LAW_UNDEFINED.value} for p in probs
    ]
    if not ok:
        return result
    X = np.stack([probs[i].X for i in ok])
    gamma = np.stack([probs[i].gamma for i in ok])
    T0 = np.stack([probs[i].T0 for i in ok])
    t0 = time.perf_counter()
    res = servo_batch_kernel(
        X, gamma * X[..., 2], T0, K, scn.camera.width, scn.camera.height,
        lam=float(r0["gain"]), dt=scn.control_period,
        criteria=scn.rule(spec.steps, rendered=False).criteria,
        choice=str(r0["interaction"]), intrinsics_hat=K_hat,
        depth_ratio=gamma, noise_px=float(r0["noise_px"]),
        seeds=np.array([rows[i]["seed"] for i in ok]),
        hold_to_end=scn.hold_convergence,
    )  # fmt: skip
    pred = goal_prediction(X, gamma, K, K_hat)
    share = start_share(X, gamma, T0, K, K_hat, float(r0["gain"]), scn.control_period, res)
    rh, margin = pred.routh_hurwitz, pred.margin  # None when K̂ ≠ K
    per_run = (time.perf_counter() - t0) / len(ok)
    for j, i in enumerate(ok):
        result[i] = {
            "n_points": len(probs[i].X),
            "pred_max_real": float(pred.max_real[j]),
            "pred_stable": bool(pred.stable[j]),
            "pred_routh_hurwitz": None if rh is None else bool(rh[j]),
            "pred_margin": None if margin is None else strict(margin[j]),
            "pred_rate": strict(res.predicted_rate[j]),
            "pred_rate_sampled": strict(res.predicted_rate_sampled[j]),
            "outcome": res.outcomes[j].value,
            "outcome_iteration": int(res.outcome_iteration[j]),
            "iterations": int(res.iterations[j]),
            "reached_iteration": int(res.reached_iteration[j]),
            "horizon": int(res.horizon[j]),
            "decide_steps": int(res.decide_steps[j]),
            "cap": int(spec.steps),
            "obs_rate": strict(res.observed_rate[j]),
            "rate_window_start": int(res.rate_window_start[j]),
            "rate_window_end": int(res.rate_window_end[j]),
            "final_feature_error_px": strict(res.final_feature_error_px[j]),
            "final_translation_error_mm": strict(1e3 * res.final_translation_norm[j]),
            "final_rotation_error_deg": strict(math.degrees(res.final_rotation_norm[j])),
            "min_feature_error_px": strict(res.min_feature_error_px[j]),
            "max_retreat_mm": strict(1e3 * res.max_retreat[j]),
            "dominant_share": strict(share[j]),
            "run_time_s": per_run,
        }
    return result


def goal_prediction(X: np.ndarray, gamma: np.ndarray, K, K_hat):
    """The local prediction at s* (batched: X (b, n, 3), γ (b, n)) of the true intrinsics K and
    the estimated K̂ (:func:`controllers.stability.predict_batch_at`)."""
    p_star, _ = project_to_pixels(X, K.K)
    z = X[..., 2]
    return predict_batch_at(equilibrium_from_pixels(p_star, z, gamma * z, K.K, K_hat.K))


def start_share(X, gamma, T0, K, K_hat, gain: float, period: float, res) -> np.ndarray:
    """The dominant mode's share of the linearised error at each run's rate window
    (:func:`controllers.stability.dominant_share`, from the start pose T0 (b, 4, 4))."""
    p_star, _ = project_to_pixels(X, K.K)
    z = X[..., 2]
    Xc = np.einsum("bij,bnj->bni", T0[:, :3, :3].transpose(0, 2, 1), X - T0[:, None, :3, 3])
    p0, _ = project_to_pixels(Xc, K.K)
    eq = equilibrium_from_pixels(p_star, z, gamma * z, K.K, K_hat.K)
    s_hat0 = pixels_to_normalized(p0, K_hat.K)
    return dominant_share(eq, s_hat0, gain, period, res.rate_window_start)


def intrinsics_factors(row: dict) -> tuple[float, float, float, float]:
    """K̂'s factors (fx, fy, cx, cy) of a row: fx and fy × (1 + intrinsics_error)."""
    f = 1.0 + float(row["intrinsics_error"])
    return (f, f, 1.0, 1.0)


def panda_scenario(spec: StudySpec, row: dict, prob: Problem):
    """The Panda scenario of one run: the base in the row's world with its layout, γ, L̂, λ,
    start pose, noise and K̂."""
    from sim.targets import Target  # the free-camera workers never import the MuJoCo world

    base = spec.scenario_for(str(row["world"]))
    changes = {}
    if int(row["layout_points"]) > 0:
        target = Target.from_camera_points(prob.X, name="study_layout")
        changes["target"] = target
        changes["T_world_target"] = base.T_world_cam_star @ invert(target.T_target_cam_reference)
    return replace(
        base,
        depth=PerturbedDepth(tuple(float(g) - 1.0 for g in prob.gamma)),
        choice=InteractionChoice.parse(str(row["interaction"])),
        gain=ConstantGain(float(row["gain"])),
        initial_translation=tuple(float(v) for v in prob.T0[:3, 3]),
        initial_rotation=tuple(float(v) for v in so3_log(prob.T0[:3, :3])),
        noise_px=float(row["noise_px"]),
        intrinsics_factors=intrinsics_factors(row),
        expected=None,
        **changes,
    )


def _panda_row(spec: StudySpec, row: dict, prob: Problem) -> dict:
    """One Panda run through scenarios.core.runner.run (ideal or rendered features)."""
    world = str(row["world"])
    empty = {**_EMPTY, "n_points": len(prob.X)}
    if prob.invalid is not None:
        return {**empty, "outcome": Outcome.LAW_UNDEFINED.value}
    scn = panda_scenario(spec, row, prob)
    opts = RunOptions(seed=int(row["seed"]), ideal_features=world == "panda_ideal", record=False)
    t0 = time.perf_counter()
    try:
        res = run(scn, opts).result
    except IBVSError:  # e.g. an unreachable start pose: the run could not start
        return {**empty, "outcome": Outcome.ERROR.value, "run_time_s": time.perf_counter() - t0}
    tr, pred, st, rule = res.trace, res.prediction, res.state, res.setup.rule
    fe = tr.feature_error_px
    sc = pred.sufficient
    r_c, r_s = dominant_rates(pred.eigenvalues, float(row["gain"]), rule.period)
    return {
        "n_points": len(prob.X),
        "pred_max_real": pred.max_real,
        "pred_stable": pred.stable,
        "pred_routh_hurwitz": pred.routh_hurwitz,
        "pred_margin": None if sc is None else strict(sc.margin),
        "pred_rate": strict(float(r_c)),
        "pred_rate_sampled": strict(float(r_s)),
        "outcome": res.outcome.value,
        "outcome_iteration": res.outcome_iteration,
        "iterations": res.iterations,
        "reached_iteration": -1 if st.reached_iteration is None else st.reached_iteration,
        "horizon": st.horizon,
        "decide_steps": rule.decide_steps,
        "cap": int(spec.steps),
        "obs_rate": strict(st.observed_rate),
        "rate_window_start": st.rate_window[0],
        "rate_window_end": st.rate_window[1],
        "final_feature_error_px": strict(fe[-1]) if len(fe) else None,
        "final_translation_error_mm": strict(1e3 * np.linalg.norm(tr.translation_error[-1])),
        "final_rotation_error_deg": strict(math.degrees(np.linalg.norm(tr.rotation_error[-1]))),
        "min_feature_error_px": strict(np.nanmin(fe)) if np.isfinite(fe).any() else None,
        "max_retreat_mm": strict(1e3 * np.max(-tr.translation_error[:, 2])),
        "run_time_s": time.perf_counter() - t0,
    }
