"""Figs. 3–4 of the paper: free-flying camera IBVS, stable and unstable depth sets, ± noise.

Layout: assets/paper_layout.json (scenarios/find_paper_layout.py). Settings (λ = 5 s⁻¹,
Δt = 0.04 s, initial displacement, σ = 1 px, outcome criteria): scenarios/paper_common.py.

Runs (single, seeded): stable / unstable × noise-free / σ = 1 px (seed ``--seed``), each
classified by the outcome monitor, compared with the analysis' prediction (eig Q, eq. 8).
Monte-Carlo (batched): ``--mc`` noise seeds of the σ = 1 px runs for both cases, to say whether
noise accelerates the divergence in distribution, not for one lucky seed.

Writes under --out: fig3_4_free_camera.png, one .rrd per run, fig3_4_free_camera.json.

    uv run scenarios/fig3_4_free_camera.py --out out/fig3_4
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.outcome import Outcome, departure_iteration
from controllers.paper import load_paper_layout
from controllers.stability import predict
from scenarios import paper_common as pc
from scenarios.cli import OneLineParser, nonnegative_int, out_dir, positive_int
from scenarios.free_camera import simulate, simulate_batch

DIVERGING = {Outcome.DIVERGED, Outcome.LOCAL_MINIMUM, Outcome.FEATURES_LOST}


def agrees(stable_predicted: bool, outcome: Outcome | None) -> bool:
    """The prediction agrees with a noise-free run: stable ↔ CONVERGED, unstable ↔ left s*."""
    return outcome is Outcome.CONVERGED if stable_predicted else outcome in DIVERGING


def run_all(seed: int = 0, mc: int = 64, max_iterations: int = pc.MAX_ITERATIONS) -> dict:
    """Every number of this scenario (the runs themselves under the key ``_runs``)."""
    layout = load_paper_layout()
    T0 = pc.initial_camera_pose()
    out: dict = {
        "settings": {
            "lambda": pc.LAM,
            "dt": pc.DT,
            "t0_m": pc.T_INIT,
            "r0_deg": pc.R_INIT_DEG,
            "noise_px": pc.NOISE_PX,
            "seed": seed,
            "criteria": pc.criteria(max_iterations).to_dict(),
            "departure_factor": pc.DEPARTURE_FACTOR,
        },
        "cases": {},
        "_runs": {},
    }
    for case in ("stable", "unstable"):
        c = layout.case(case)
        verdict = predict(layout.s_star, c.z, c.z_hat)
        sc = pc.scene(layout, case)
        entry = {"predicted": verdict.to_dict()}
        for noise in (0.0, pc.NOISE_PX):
            t = time.perf_counter()
            run = simulate(sc, T0, pc.config(noise, seed, max_iterations))
            el = time.perf_counter() - t
            key = f"{case}_{'noise' if noise else 'clean'}"
            s = run.summary()
            s["departure_iteration"] = pc.departure_iteration(run)
            s["seconds"] = el
            s["us_per_iteration"] = 1e6 * el / run.iterations
            if noise == 0.0:
                s["prediction_agrees"] = agrees(verdict.stable, run.outcome)
            entry["noise" if noise else "clean"] = s
            out["_runs"][key] = run
        # Monte-Carlo over noise seeds (batched)
        B = mc
        t = time.perf_counter()
        res = simulate_batch(
            sc.points,
            np.tile(sc.z_hat_star, (B, 1)),
            T0,
            sc.intrinsics,
            sc.width,
            sc.height,
            pc.config(pc.NOISE_PX, seed + 1000, max_iterations),
            check_every=100,
            keep_series=True,
        )
        el = time.perf_counter() - t
        div = np.array([o is Outcome.DIVERGED for o in res.outcomes])
        it = res.outcome_iteration[div]
        tn = res.translation_norm
        dep = departure_iteration(tn, pc.DEPARTURE_FACTOR)
        clean_it = entry["clean"]["outcome_iteration"]
        entry["noise_mc"] = {
            "runs": B,
            "counts": res.counts(),
            "diverged_fraction": float(div.mean()),
            "diverged_iteration_median": float(np.median(it)) if it.size else None,
            "diverged_iteration_min": int(it.min()) if it.size else None,
            "diverged_before_clean_fraction": (
                float(np.mean(div & (res.outcome_iteration < clean_it)))
                if entry["clean"]["outcome"] == "diverged"
                else None
            ),
            "departure_fraction": float(np.mean(dep >= 0)),
            "max_translation_mm_median": float(1e3 * np.median(np.nanmax(tn, axis=1))),
            "seconds": el,
            "run_iterations_per_second": float(res.iterations.sum() / el),
        }
        out["cases"][case] = entry
    return out


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig3_4"))
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    ap.add_argument("--mc", type=positive_int, default=64, help="noise seeds in the Monte-Carlo")
    ap.add_argument("--max-iterations", type=positive_int, default=pc.MAX_ITERATIONS)
    ap.add_argument("--no-rrd", action="store_true")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = run_all(args.seed, args.mc, args.max_iterations)
    runs = res.pop("_runs")
    fig, axes = plt.subplots(4, 4, figsize=(18, 14))
    titles = {
        "stable_clean": "stable depths (ẑ = 0.88 m), no noise",
        "unstable_clean": "unstable depths (ẑ = 0.91 m), no noise — cf. Fig. 3",
        "stable_noise": "stable depths, σ = 1 px",
        "unstable_noise": "unstable depths, σ = 1 px — cf. Fig. 4",
    }
    for row, key in enumerate(titles):
        r = runs[key]
        pc.plot_run(
            axes[row],
            r,
            f"{titles[key]}: {r.outcome.value if r.outcome else '-'} at {r.outcome_iteration}",
        )
        if not args.no_rrd:
            pc.log_run_rrd(r, args.out / f"{key}.rrd", key)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "fig3_4_free_camera.png", dpi=90)
    pc.write_json(args.out / "fig3_4_free_camera.json", res)
    for case, e in res["cases"].items():
        p = e["predicted"]
        print(
            f"{case}: predicted {'stable' if p['stable'] else 'unstable'} "
            f"(max Re eig Q = {p['max_real']:+.4f})"
        )
        for k in ("clean", "noise"):
            s = e[k]
            print(
                f"  {k}: {s['outcome']} at {s['outcome_iteration']}, feature error min "
                f"{s['feature_error_min_px']:.3g} px (it {s['feature_error_min_iteration']}) final "
                f"{s['feature_error_final_px']:.3g} px, "
                f"‖t‖ final {s['translation_final_mm']:.3g} mm,"
                f" departure {s['departure_iteration']}, {s['us_per_iteration']:.1f} µs/it"
            )
        print(f"  noise Monte-Carlo: {e['noise_mc']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
