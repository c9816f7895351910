"""Seeded search for ONE 6-point desired layout s* serving both depth sets of section IV-C.

The paper's figures were lost in the text extraction, so its 6-point layout is unknown. This
script draws candidate layouts uniformly at random (seeded, ``np.random.default_rng(seed)``)
in the normalized image box |x| ≤ x_max, |y| ≤ y_max of a 640×480 camera with fovy = 45°
(|x| ≤ 0.331, |y| ≤ 0.249), keeps those whose points are at least ``min_sep`` apart, and
tests, all candidates at once (batched eigenvalues of Q, eq. 8, and μ_i, eq. 11):

(a) stable case, z* = (0.91, 0.83, 0.87, 0.86, 0.91, 0.89) m, ẑ* = 0.88 m: every Re eig(Q) < 0,
    the sufficient condition Σ_{i≠j} μ_i|δ_i| < 1 holds (eq. 11) and j = 3 (1-based) is
    argmax μ (the paper's δ list omits δ_3);
(b) unstable case, z = (0.94, 0.85, 0.94, 0.85, 0.95, 0.94) m, ẑ = 0.91 m: exactly one
    eigenvalue with a positive real part (then the sufficient condition necessarily fails,
    which is checked).

Among the feasible layouts whose positive eigenvalue lies in [eig_min, eig_max] (a slow
divergence, as in the paper's Fig. 3), it keeps the one with the largest uniform bound
δ = 1/Σ_{i≠j} μ_i (eq. 12; the paper reports 0.06). The result goes to
``assets/paper_layout.json`` (normalized s*, pixels, both depth sets, 3-D points in the
desired camera frame, search parameters, eigenvalues and margins).

    uv run scenarios/paper_figure.py find_layout            # writes assets/paper_layout.json
    uv run scenarios/paper_figure.py find_layout --out out/layout.json --samples 50000
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from controllers.camera import Intrinsics, normalized_to_pixels
from controllers.paper import default_layout_path
from controllers.stability import closed_loop_eigenvalues, predict, sufficient_mu
from scenarios.core.jsonio import write_json

Z_STABLE = (0.91, 0.83, 0.87, 0.86, 0.91, 0.89)
ZHAT_STABLE = 0.88
Z_UNSTABLE = (0.94, 0.85, 0.94, 0.85, 0.95, 0.94)
ZHAT_UNSTABLE = 0.91
J_PAPER = 2  # 0-based index of the paper's reference point j = 3


def evaluate(S: np.ndarray) -> dict[str, np.ndarray]:
    """Batched criteria for candidate layouts S (B, 6, 2): eigenvalues, μ, j, margin, δ bound."""
    zs, zu = np.asarray(Z_STABLE), np.asarray(Z_UNSTABLE)
    es = closed_loop_eigenvalues(S, zs, np.full(6, ZHAT_STABLE)).real
    eu = closed_loop_eigenvalues(S, zu, np.full(6, ZHAT_UNSTABLE)).real
    out = {"eig_stable_max": es.max(-1), "eig_unstable": eu}
    for name, z, zh in (("stable", zs, ZHAT_STABLE), ("unstable", zu, ZHAT_UNSTABLE)):
        mu = sufficient_mu(S, np.full(6, zh))
        j = mu.argmax(-1)
        gamma = zh / z
        delta = gamma[None, :] / gamma[j][:, None] - 1.0
        others = np.arange(6)[None, :] != j[:, None]
        out[f"j_{name}"] = j
        out[f"margin_{name}"] = np.sum(mu * np.abs(delta) * others, axis=-1)
        out[f"delta_bound_{name}"] = 1.0 / np.sum(mu * others, axis=-1)
    return out


def search(
    seed: int,
    samples: int,
    x_max: float,
    y_max: float,
    min_sep: float,
    eig_min: float,
    eig_max: float,
    chunk: int = 20000,
) -> tuple[np.ndarray, dict]:
    """Return (best s* (6, 2), statistics of the search). Deterministic for a given seed."""
    rng = np.random.default_rng(seed)
    best, best_bound = None, -np.inf
    n_sep = n_feasible = n_window = 0
    done = 0
    while done < samples:
        b = min(chunk, samples - done)
        done += b
        S = np.stack([rng.uniform(-x_max, x_max, (b, 6)), rng.uniform(-y_max, y_max, (b, 6))], -1)
        d = np.linalg.norm(S[:, :, None] - S[:, None], axis=-1) + 10.0 * np.eye(6)
        S = S[d.min(axis=(1, 2)) >= min_sep]
        n_sep += len(S)
        r = evaluate(S)
        n_pos = np.sum(r["eig_unstable"] > 0, axis=-1)
        ok = (
            (r["eig_stable_max"] < 0)
            & (r["margin_stable"] < 1)
            & (r["j_stable"] == J_PAPER)
            & (n_pos == 1)
            & (r["margin_unstable"] >= 1)
        )
        n_feasible += int(ok.sum())
        pos = r["eig_unstable"].max(-1)
        win = ok & (pos >= eig_min) & (pos <= eig_max)
        n_window += int(win.sum())
        if win.any():
            k = int(np.argmax(np.where(win, r["delta_bound_stable"], -np.inf)))
            if r["delta_bound_stable"][k] > best_bound:
                best, best_bound = S[k].copy(), float(r["delta_bound_stable"][k])
    stats = {
        "drawn": samples,
        "separated": n_sep,
        "feasible": n_feasible,
        "feasible_in_eigen_window": n_window,
    }
    return best, stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=default_layout_path(), help="output JSON")
    ap.add_argument("--seed", type=int, default=2003)
    ap.add_argument("--samples", type=int, default=400_000)
    ap.add_argument("--x-max", type=float, default=0.32, help="|x| bound (image: 0.331)")
    ap.add_argument("--y-max", type=float, default=0.24, help="|y| bound (image: 0.249)")
    ap.add_argument("--min-sep", type=float, default=0.04)
    ap.add_argument("--eig-min", type=float, default=0.01, help="smallest accepted λ+ of Q")
    ap.add_argument("--eig-max", type=float, default=0.04, help="largest accepted λ+ of Q")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    s, stats = search(
        args.seed, args.samples, args.x_max, args.y_max, args.min_sep, args.eig_min, args.eig_max
    )
    elapsed = time.perf_counter() - t0
    print(f"search: {stats} in {elapsed:.1f} s")
    if s is None:
        print("no layout satisfies the constraints; widen the search")
        return 1
    # order-independent tidy: keep the search order (point j = 3 is index 2 by construction)
    s = np.round(s, 4)
    width, height, fovy = 640, 480, 45.0
    K = Intrinsics.from_fovy(fovy, width, height).K
    cases, results = {}, {}
    for name, z, zh in (
        ("stable", Z_STABLE, ZHAT_STABLE),
        ("unstable", Z_UNSTABLE, ZHAT_UNSTABLE),
    ):
        z = np.asarray(z)
        zhat = np.full(6, zh)
        v = predict(s, z, zhat)
        X = z[:, None] * np.concatenate([s, np.ones((6, 1))], axis=1)
        cases[name] = {
            "z": z.tolist(),
            "z_hat": zhat.tolist(),
            "points_camera": np.round(X, 6).tolist(),
        }
        results[name] = v.to_dict()
        print(f"{name}:\n{v.summary()}")
    data = {
        "description": (
            "6-point desired layout for the paper's section IV-C experiment (Malis & Rives 2003), "
            "found by scenarios/paper_figure.py find_layout. s_star: normalized (x right, y down); "
            "points_camera: X_i = Z_i (x_i, y_i, 1) in the desired optical camera frame (m)."
        ),
        "s_star": s.tolist(),
        "pixels": np.round(normalized_to_pixels(s, K), 3).tolist(),
        "image": {"width": width, "height": height, "fovy_deg": fovy},
        "cases": cases,
        "search": {
            "seed": args.seed,
            "samples": args.samples,
            "x_max": args.x_max,
            "y_max": args.y_max,
            "min_sep": args.min_sep,
            "eig_min": args.eig_min,
            "eig_max": args.eig_max,
            "criterion": "feasible (a)+(b), λ+ in [eig_min, eig_max], max δ bound (eq. 12)",
            **stats,
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, data)
    print(f"wrote {args.out}")
    return 0
