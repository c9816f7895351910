"""Running a study: chunks of runs, on Dask distributed (or in-process), one Parquet part each.

A chunk is a contiguous range of run indices of a :class:`scenarios.study.spec.StudySpec`
(``chunk_size`` runs); :func:`run_chunk` computes its rows — a pure function of (spec, chunk):
the same rows wherever it runs. Free-camera runs go through the batched loop
(:func:`controllers.batch.servo_batch`, grouped by the scalars it takes: L̂ choice, λ, σ, K̂
and the number of points); Panda runs through :func:`scenarios.core.runner.run`, one at a time.

What a run is, from its factors and its seed s (draws from ``default_rng([s, 2])`` in this
order: the random layout, the rotation axis, the translation direction, ε (n), the tilt axis):

* the points X (n, 3) in the desired camera frame: the base target's, or a random layout
  (pixels uniform in the central 70 % of the image, depths U(0.85, 1.15) × the base's mean
  depth, redrawn until the points are ≥ 20 px apart and L(s*, z) is well conditioned);
* γ = ẑ/Z per point (ẑ* = γ z*; CURRENT / MEAN use ẑ(t) = γ ⊙ Z(t)): ``uniform`` 1 + ε_i,
  ε_i ~ U(−ρ, ρ); ``planar``: Ẑ_i = d/(n̂ᵀm_i) for the best-fit plane (n, d) of the true
  points with n̂ = n turned by α about a random axis ⊥ n (§IV-A); ``scale`` 1 + c; ``base``
  the base scenario's ẑ*/z*;
* the start pose in the desired frame: R0 = Rz(roll) · R(axis, rotation) · R_base and
  t0 = t_base + translation · direction + (0, 0, (1 − distance_ratio) · z̄).

Rows: :data:`SCHEMA`. A chunk's rows are one Arrow table, written by the client as
``part-<chunk>.parquet`` through a temporary name and a rename; ``--resume`` computes only the
chunks whose part is missing.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from controllers.batch import servo_batch
from controllers.camera import project_to_pixels
from controllers.depth import PerturbedDepth
from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import ConstantGain, InteractionChoice
from controllers.interaction import interaction_matrix
from controllers.lie import invert, make_transform, se3_exp, so3_log
from controllers.outcome import Outcome
from controllers.stability import (
    closed_loop_eigenvalues,
    q11_matrix,
    routh_hurwitz_stable,
    sufficient_mu,
)
from scenarios.core.runner import RunOptions, estimated_intrinsics, run
from scenarios.study.spec import FACTOR_NAMES, FACTORS, StudySpec

_ARROW = {"number": pa.float64(), "integer": pa.int64(), "category": pa.string()}
#: One row per run: its index, chunk and seed, every factor, the local prediction at s*
#: (max Re eig Q, Routh–Hurwitz on Q11, Σμ|δ|: null when K̂ ≠ K), the outcome and its
#: iteration, the final / extreme errors and the run time (s; a batch's time shared evenly).
SCHEMA = pa.schema(
    [("run", pa.int64()), ("chunk", pa.int64()), ("seed", pa.int64())]
    + [(n, _ARROW[FACTORS[n].kind]) for n in FACTOR_NAMES]
    + [
        ("n_points", pa.int64()),
        ("pred_max_real", pa.float64()),
        ("pred_stable", pa.bool_()),
        ("pred_routh_hurwitz", pa.bool_()),
        ("pred_margin", pa.float64()),
        ("outcome", pa.string()),
        ("outcome_iteration", pa.int64()),
        ("iterations", pa.int64()),
        ("final_feature_error_px", pa.float64()),
        ("final_translation_error_mm", pa.float64()),
        ("final_rotation_error_deg", pa.float64()),
        ("min_feature_error_px", pa.float64()),
        ("max_retreat_mm", pa.float64()),
        ("run_time_s", pa.float64()),
    ]
)
#: the columns that depend on the machine, not on the study (left out of comparisons)
TIMING_COLUMNS = ("run_time_s",)


# --- one run's problem ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Problem:
    """One run's geometry: points X (n, 3) in the desired camera frame, γ = ẑ/Z (n,), the
    start pose T0 (4×4, desired frame); ``invalid``: why the run cannot start (else None)."""

    X: np.ndarray
    gamma: np.ndarray
    T0: np.ndarray
    invalid: str | None = None


def base_points(spec: StudySpec) -> np.ndarray:
    scn = spec.base
    return scn.target.points_in(invert(scn.T_world_cam_star) @ scn.T_world_target)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return se3_exp(np.concatenate([np.zeros(3), angle * axis]))[:3, :3]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_layout(spec: StudySpec, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (n, 3) in the desired camera frame (see the module docstring)."""
    cam = spec.base.camera
    K = cam.intrinsics.K
    zbar = float(base_points(spec)[:, 2].mean())
    for _ in range(1000):
        px = np.c_[rng.uniform(0.15, 0.85, n) * cam.width, rng.uniform(0.15, 0.85, n) * cam.height]
        Z = zbar * rng.uniform(0.85, 1.15, n)
        d = np.linalg.norm(px[:, None] - px[None], axis=-1) + 1e9 * np.eye(n)
        m = np.c_[(px - K[:2, 2]) / np.diag(K)[:2], np.ones(n)]
        if d.min() >= 20.0 and np.linalg.cond(interaction_matrix(m[:, :2], Z)) < 1e3:
            return Z[:, None] * m
    raise ConfigurationError(f"no well-conditioned layout of {n} points in 1000 draws")


def problem(spec: StudySpec, row: dict, X_base: np.ndarray) -> Problem:
    """The geometry of one run from its factor values and seed (module docstring)."""
    rng = np.random.default_rng([int(row["seed"]), 2])
    n_layout = int(row["layout_points"])
    X = X_base if n_layout == 0 else random_layout(spec, n_layout, rng)
    axis, direction = _unit(rng), _unit(rng)
    eps = rng.uniform(-1.0, 1.0, len(X))
    tilt_angle = rng.uniform(0.0, 2.0 * math.pi)
    z = X[:, 2]
    model, mag = row["depth_model"], float(row["depth_error"])
    invalid = None
    if model == "uniform":
        gamma = 1.0 + mag * eps
    elif model == "scale":
        gamma = np.full(len(X), 1.0 + mag)
    elif model == "base":
        gamma = base_gamma(spec, X_base) if n_layout == 0 else np.ones(len(X))
    else:
        gamma = planar_gamma(X, math.radians(mag), tilt_angle)
    if not np.all(np.isfinite(gamma) & (gamma > 0)):
        invalid = f"the assumed depths are not all > 0 (γ = {np.round(gamma, 3).tolist()})"
        gamma = np.ones(len(X))
    scn = spec.base
    R = _rot(np.array([0.0, 0.0, 1.0]), math.radians(float(row["roll_deg"])))
    R = R @ _rot(axis, math.radians(float(row["rotation_deg"])))
    R = R @ _rot(np.asarray(scn.initial_rotation), 1.0)
    t = np.asarray(scn.initial_translation) + 1e-3 * float(row["translation_mm"]) * direction
    t = t + np.array([0.0, 0.0, (1.0 - float(row["distance_ratio"])) * float(z.mean())])
    return Problem(X, gamma, make_transform(R, t), invalid)


def base_gamma(spec: StudySpec, X: np.ndarray) -> np.ndarray:
    """ẑ*/z* of the base scenario's own depth model at the desired pose."""
    from controllers.depth import as_depth_source

    z = X[:, 2]
    return as_depth_source(spec.base.depth).initial(X[:, :2] / X[:, 2:], z).z_hat / z


def planar_gamma(X: np.ndarray, alpha: float, azimuth: float) -> np.ndarray:
    """γ_i = Ẑ_i/Z_i with Ẑ_i = d/(n̂ᵀm_i) (§IV-A): (n, d) the least-squares plane of the
    points (1/Z_i = (n/d)ᵀm_i), n̂ = n turned by α about the axis ⊥ n at ``azimuth``."""
    m = X / X[:, 2:3]
    w = np.linalg.lstsq(m, 1.0 / X[:, 2], rcond=None)[0]
    d, normal = 1.0 / np.linalg.norm(w), w / np.linalg.norm(w)
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    axis = _rot(normal, azimuth) @ a
    n_hat = _rot(axis, alpha) @ normal
    with np.errstate(divide="ignore"):
        return d / (m @ n_hat) / X[:, 2]


# --- the local prediction at s*, batched --------------------------------------------------
def local_prediction(p_star, z, z_hat, K, K_hat):
    """:func:`controllers.stability.predict` over a batch (B, n): max Re eig(Q) (B,), and with
    K̂ = K the Routh–Hurwitz verdict on Q11 (B,) and the sufficient margin Σ_{i≠j} μ_i|δ_i|
    (eq. 11, j = argmax μ) (B,); (None, None) for them when K̂ ≠ K."""
    from controllers.camera import pixels_to_normalized

    eig = closed_loop_eigenvalues(p_star, z, z_hat, K, K_hat)
    max_real = eig.real.max(axis=-1)
    if not np.allclose(K, K_hat):
        return max_real, None, None
    s = pixels_to_normalized(p_star, K)
    rh = routh_hurwitz_stable(q11_matrix(s, z, z_hat))
    mu = sufficient_mu(s, z_hat)
    gamma = z_hat / z
    j = np.argmax(mu, axis=-1)[..., None]
    delta = gamma / np.take_along_axis(gamma, j, axis=-1) - 1.0
    return max_real, rh, (mu * np.abs(delta)).sum(axis=-1)


# --- chunks ------------------------------------------------------------------------------------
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
        for i, res in zip(
            idx, _free_rows(spec, [rows[i] for i in idx], [problems[i] for i in idx])
        ):
            out[i] = res
    for i, r in enumerate(rows):
        out[i] = {**{key: _py(v) for key, v in r.items()}, "chunk": k, **out[i]}
    return pa.Table.from_pylist(out, schema=SCHEMA)


def _py(v):
    return v.item() if isinstance(v, np.generic) else v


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
    "outcome_iteration": None,
    "iterations": 0,
    "final_feature_error_px": None,
    "final_translation_error_mm": None,
    "final_rotation_error_deg": None,
    "min_feature_error_px": None,
    "max_retreat_mm": None,
    "run_time_s": 0.0,
}


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _free_rows(spec: StudySpec, rows: list[dict], probs: list[Problem]) -> list[dict]:
    """One servo_batch call for a group of free-camera runs that share the batch's scalars."""
    r0 = rows[0]
    scn = replace(spec.scenario_for("free_camera"), intrinsics_factors=_factors(r0))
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
    res = servo_batch(
        X, gamma * X[..., 2], T0, K, scn.camera.width, scn.camera.height,
        lam=float(r0["gain"]), dt=scn.control_period,
        criteria=scn.rule(spec.steps, rendered=False).criteria,
        choice=str(r0["interaction"]), intrinsics_hat=K_hat,
        depth_ratio=gamma, noise_px=float(r0["noise_px"]),
        seeds=np.array([rows[i]["seed"] for i in ok]),
    )  # fmt: skip
    p_star, _ = project_to_pixels(X, K.K)
    max_real, rh, margin = local_prediction(p_star, X[..., 2], gamma * X[..., 2], K.K, K_hat.K)
    share = (time.perf_counter() - t0) / len(ok)
    for j, i in enumerate(ok):
        result[i] = {
            "n_points": len(probs[i].X),
            "pred_max_real": float(max_real[j]),
            "pred_stable": bool(max_real[j] < 0),
            "pred_routh_hurwitz": None if rh is None else bool(rh[j]),
            "pred_margin": None if margin is None else _num(margin[j]),
            "outcome": res.outcomes[j].value,
            "outcome_iteration": int(res.outcome_iteration[j]),
            "iterations": int(res.iterations[j]),
            "final_feature_error_px": _num(res.final_feature_error_px[j]),
            "final_translation_error_mm": _num(1e3 * res.final_translation_norm[j]),
            "final_rotation_error_deg": _num(math.degrees(res.final_rotation_norm[j])),
            "min_feature_error_px": _num(res.min_feature_error_px[j]),
            "max_retreat_mm": _num(1e3 * res.max_retreat[j]),
            "run_time_s": share,
        }
    return result


def _factors(row: dict) -> tuple[float, float, float, float]:
    f = 1.0 + float(row["intrinsics_error"])
    return (f, f, 1.0, 1.0)


def _panda_row(spec: StudySpec, row: dict, prob: Problem) -> dict:
    """One Panda run through scenarios.core.runner.run (ideal or rendered features)."""
    from sim.targets import Target

    world = str(row["world"])
    base = spec.scenario_for(world)
    empty = {**_EMPTY, "n_points": len(prob.X)}
    if prob.invalid is not None:
        return {**empty, "outcome": Outcome.LAW_UNDEFINED.value}
    changes = {}
    if int(row["layout_points"]) > 0:
        target = Target.from_camera_points(prob.X, name="study_layout")
        changes["target"] = target
        changes["T_world_target"] = base.T_world_cam_star @ invert(target.T_target_cam_reference)
    scn = replace(
        base,
        depth=PerturbedDepth(tuple(float(g) - 1.0 for g in prob.gamma)),
        choice=InteractionChoice.parse(str(row["interaction"])),
        gain=ConstantGain(float(row["gain"])),
        initial_translation=tuple(float(v) for v in prob.T0[:3, 3]),
        initial_rotation=tuple(float(v) for v in so3_log(prob.T0[:3, :3])),
        noise_px=float(row["noise_px"]),
        intrinsics_factors=_factors(row),
        expected=None,
        **changes,
    )
    opts = RunOptions(seed=int(row["seed"]), ideal_features=world == "panda_ideal", record=False)
    t0 = time.perf_counter()
    try:
        res = run(scn, opts).result
    except IBVSError:  # e.g. an unreachable start pose: the run could not start
        return {**empty, "outcome": Outcome.ERROR.value, "run_time_s": time.perf_counter() - t0}
    tr, pred = res.trace, res.prediction
    fe = tr.feature_error_px
    sc = pred.sufficient
    return {
        "n_points": len(prob.X),
        "pred_max_real": pred.max_real,
        "pred_stable": pred.stable,
        "pred_routh_hurwitz": pred.routh_hurwitz,
        "pred_margin": None if sc is None else _num(sc.margin),
        "outcome": res.outcome.value,
        "outcome_iteration": res.outcome_iteration,
        "iterations": res.iterations,
        "final_feature_error_px": _num(fe[-1]) if len(fe) else None,
        "final_translation_error_mm": _num(1e3 * np.linalg.norm(tr.translation_error[-1])),
        "final_rotation_error_deg": _num(math.degrees(np.linalg.norm(tr.rotation_error[-1]))),
        "min_feature_error_px": _num(np.nanmin(fe)) if np.isfinite(fe).any() else None,
        "max_retreat_mm": _num(1e3 * np.max(-tr.translation_error[:, 2])),
        "run_time_s": time.perf_counter() - t0,
    }


# --- the data set on disk -------------------------------------------------------------------
def part_path(out: Path, k: int) -> Path:
    return Path(out) / f"part-{k:06d}.parquet"


def write_part(out: Path, k: int, table: pa.Table) -> Path:
    """Write chunk k's table to a temporary name, then rename it (a part is whole or absent)."""
    path = part_path(out, k)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def done_chunks(out: Path) -> set[int]:
    """The chunks whose part exists (readable footer)."""
    done = set()
    for p in Path(out).glob("part-*.parquet"):
        try:
            pq.read_metadata(p)
            done.add(int(p.stem.split("-")[1]))
        except Exception:  # a torn file cannot exist (rename), but a foreign one may
            continue
    return done


def manifest(spec: StudySpec) -> dict:
    return {
        "name": spec.name,
        "description": spec.description,
        "study_hash": spec.text_hash,
        "total_runs": spec.total_runs,
        "chunk_size": spec.chunk_size,
        "chunks": len(spec.chunks()),
        "steps": spec.steps,
        "grid": list(spec.grid_names),
        "replicates": spec.replicates,
    }


def prepare_out(spec: StudySpec, out: Path, resume: bool) -> set[int]:
    """Check / create the output folder; the chunks already done (ConfigurationError if the
    folder holds another study, or a study without --resume)."""
    out = Path(out)
    mpath = out / "study.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old.get("study_hash") != spec.text_hash:
            raise ConfigurationError(
                f"--out {out}: holds the study {old.get('name')!r} of another file (hash "
                f"{old.get('study_hash')} ≠ {spec.text_hash}); choose another --out"
            )
        if not resume:
            raise ConfigurationError(
                f"--out {out}: holds this study already; add --resume to finish it"
            )
        return done_chunks(out)
    if any(out.glob("part-*.parquet")):
        raise ConfigurationError(f"--out {out}: holds Parquet parts but no study.json")
    out.mkdir(parents=True, exist_ok=True)
    tmp = mpath.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest(spec), indent=1, allow_nan=False))
    os.replace(tmp, mpath)
    return set()


def read_dataset(out: Path) -> pa.Table:
    """Every part of a study folder as one table, sorted by run."""
    parts = sorted(Path(out).glob("part-*.parquet"))
    if not parts:
        raise ConfigurationError(f"{out}: no Parquet parts (part-*.parquet)")
    table = pa.concat_tables([pq.read_table(p, schema=SCHEMA) for p in parts])
    return table.sort_by("run")


# --- execution ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExecResult:
    computed: int
    skipped: int
    seconds: float
    interrupted: bool = False


def execute(
    spec: StudySpec,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    say=print,
) -> ExecResult:
    """Compute the missing chunks of ``spec`` into ``out``: in-process (``workers == 0``), on
    a LocalCluster of ``workers`` processes (default: the number of cores) or on the scheduler
    at ``scheduler``. Ctrl-C / SIGTERM end it with the parts written so far (``interrupted``)."""
    done = prepare_out(spec, out, resume)
    todo = [c for c in spec.chunks() if c[0] not in done]
    t0 = time.perf_counter()
    bar = _bar(len(spec.chunks()), len(done), progress)
    try:
        if workers == 0 and scheduler is None:
            for k, a, b in todo:
                write_part(out, k, run_chunk(spec, k, a, b))
                bar.update(1)
        elif todo:
            _on_dask(spec, out, todo, workers, scheduler, bar, say)
    except KeyboardInterrupt:
        bar.close()
        return ExecResult(len(done_chunks(out)) - len(done), len(done), time.perf_counter() - t0,
                          True)  # fmt: skip
    bar.close()
    return ExecResult(len(todo), len(done), time.perf_counter() - t0)


def _bar(total: int, initial: int, progress: bool | None):
    from tqdm import tqdm

    quiet = not sys.stderr.isatty() if progress is None else not progress
    return tqdm(total=total, initial=initial, unit="chunk", disable=quiet, file=sys.stderr)


def _on_dask(spec, out, todo, workers, scheduler, bar, say) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="20s")
    futures = []
    try:
        say(f"Dask dashboard: {client.dashboard_link}")
        futures = [
            client.submit(run_chunk, spec, k, a, b, key=f"{spec.name}-{spec.text_hash}-{k}",
                          retries=2)
            for k, a, b in todo
        ]  # fmt: skip
        keys = {f.key: k for f, (k, _, _) in zip(futures, todo)}
        for fut in as_completed(futures):
            write_part(out, keys[fut.key], fut.result())
            fut.release()
            bar.update(1)
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
