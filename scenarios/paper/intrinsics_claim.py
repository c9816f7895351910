"""The paper's claim (IV-C): "if an error of 10 % on the intrinsic parameters is added [to the
stable case], the visual servoing is not stable any more".

Perturbation, precisely: the controller uses K̂ with each of fx, fy, cx, cy multiplied by
(1 + ε_p), ε_p ∈ {−10 %, 0, +10 %} independently (all 3⁴ − 1 = 80 non-trivial combinations;
skew stays 0). The true camera is K (640×480, fovy 45°: fx = fy ≈ 579.4 px, cx = 319.5,
cy = 239.5). The analysis (eq. 8 with K̂ ≠ K: all six eigenvalues of Q = −L̂(ẑ, ŝ)⁺ H L) is
evaluated at s = s* for the stable depth set (ẑ = 0.88 m); then the smallest ε (0–50 %,
0.5 % steps) that destabilizes each single-parameter and all-same-sign direction; finally the
worst 10 % variant is run on the free-flying camera (scenarios/cases/free_paper_stable.toml with
K̂ of those factors, through the one runner).

    uv run scenarios/paper_figure.py intrinsics --out out/intrinsics
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from controllers.camera import normalized_to_pixels
from controllers.paper import load_paper_layout
from controllers.stability import closed_loop_eigenvalues_at, equilibrium_from_pixels
from scenarios.core.cli import OneLineParser, out_dir, unit_fraction
from scenarios.core.jsonio import write_json
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc

PARAMS = ("fx", "fy", "cx", "cy")


def max_real(layout, case: str, factors: dict) -> float:
    K = layout.intrinsics
    c = layout.case(case)
    p = normalized_to_pixels(layout.s_star, K.K)
    eq = equilibrium_from_pixels(p, c.z, c.z_hat, K.K, K.scaled(**factors).K)
    eig = closed_loop_eigenvalues_at(eq)
    return float(eig.real.max())


def run_all(eps: float = 0.10, case: str = "stable") -> dict:
    layout = load_paper_layout()
    combos = []
    for signs in itertools.product((-1, 0, 1), repeat=4):
        if not any(signs):
            continue
        f = {k: 1.0 + eps * s for k, s in zip(PARAMS, signs)}
        combos.append({"signs": signs, "max_real": max_real(layout, case, f)})
    unstable = [c for c in combos if c["max_real"] >= 0]
    worst = max(combos, key=lambda c: c["max_real"])
    grid = np.arange(0.0, 0.5001, 0.005)
    directions = {
        **{f"+{p}": {p: 1} for p in PARAMS},
        **{f"-{p}": {p: -1} for p in PARAMS},
        "+all": dict.fromkeys(PARAMS, 1),
        "-all": dict.fromkeys(PARAMS, -1),
        "+f": {"fx": 1, "fy": 1},
        "-f": {"fx": -1, "fy": -1},
    }
    thresholds = {}
    for name, d in directions.items():
        thr = None
        for e in grid[1:]:
            if max_real(layout, case, {k: 1 + e * s for k, s in d.items()}) >= 0:
                thr = float(e)
                break
        thresholds[name] = thr
    worst_factors = tuple(1.0 + eps * s for s in worst["signs"])  # in the order of PARAMS
    worst_run = run(pc.free_paper(case, intrinsics_factors=worst_factors), RunOptions())
    return {
        "case": case,
        "eps": eps,
        "n_combinations": len(combos),
        "n_unstable": len(unstable),
        "unstable_signs": [c["signs"] for c in unstable],
        "single_param": {
            f"{'+' if s > 0 else '-'}{p}": next(
                c["max_real"]
                for c in combos
                if c["signs"] == tuple(s if q == p else 0 for q in PARAMS)
            )
            for p in PARAMS
            for s in (1, -1)
        },
        "worst": worst,
        "max_real_nominal": max_real(layout, case, {}),
        "threshold_eps": thresholds,
        "worst_run": {
            k: worst_run.summary[k]
            for k in ("outcome", "outcome_iteration", "reason", "feature_error_px", "K_hat")
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/intrinsics"))
    ap.add_argument("--eps", type=unit_fraction, default=0.10)
    args = ap.parse_args(argv)
    res = run_all(args.eps)
    write_json(args.out / "intrinsics_claim.json", res)
    print(
        f"stable case, ±{100 * args.eps:.0f} % on (fx, fy, cx, cy): {res['n_unstable']} of "
        f"{res['n_combinations']} combinations unstable; worst signs {res['worst']['signs']} "
        f"max Re eig(Q) = {res['worst']['max_real']:+.4f} (nominal {res['max_real_nominal']:+.4f})"
    )
    print(f"single parameter: {res['single_param']}")
    print(f"smallest destabilizing ε per direction: {res['threshold_eps']}")
    print(f"worst variant in the free camera: {res['worst_run']}")
    return 0
