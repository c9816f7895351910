"""Figs. 3–4 of the paper: free-flying camera IBVS, stable and unstable depth sets, ± noise.

Layout: assets/paper_layout.json (scenarios/paper_figure.py find_layout). Settings (λ = 5 s⁻¹,
Δt = 0.04 s, initial displacement, σ = 1 px, outcome criteria): scenarios/paper_common.py.

Runs (single, seeded): stable / unstable × noise-free / σ = 1 px (seed ``--seed``), each
classified by the outcome monitor, compared with the analysis' prediction (eig Q, eq. 8).
Monte-Carlo (batched): ``--mc`` noise seeds of the σ = 1 px runs for both cases, to say whether
noise accelerates the divergence in distribution, not for one lucky seed.

Writes under --out: fig3_4_free_camera.png, one .rrd per run, fig3_4_free_camera.json.

    uv run scenarios/paper_figure.py fig3_4 --out out/fig3_4
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.outcome import Outcome, departure_iteration
from controllers.paper import load_paper_layout
from controllers.stability import predict
from scenarios.core.cli import OneLineParser, nonnegative_int, out_dir, positive_int
from scenarios.paper import common as pc
from scenarios.paper.free_camera import simulate, simulate_batch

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
        "_mc": {},
        "_scenes": {},
    }
    for case in ("stable", "unstable"):
        c = layout.case(case)
        verdict = predict(layout.s_star, c.z, c.z_hat)
        sc = pc.scene(layout, case)
        out["_scenes"][case] = sc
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
        out["_mc"][case] = res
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


def _mc_panels(axes, res: dict, runs: dict, mc: dict) -> None:
    """Row 4: the σ = 1 px runs of every Monte-Carlo seed (no seed picked), beside the
    noise-free runs: ‖t‖ of both cases, the decision iterations, ‖p − p*‖ of the unstable."""
    from scenarios.core import palette as fg

    un = res["cases"]["unstable"]
    for ax, case, colour in ((axes[0], "unstable", fg.UNSTABLE), (axes[2], "stable", fg.STABLE)):
        tn = 1e3 * mc[case].translation_norm
        ax.semilogy(tn.T, color=colour, lw=0.5, alpha=0.25)
        ax.semilogy(1e3 * np.linalg.norm(runs[f"{case}_clean"].translation, axis=1), "k", lw=1.5)
        ax.set_ylabel("‖t‖ (mm), log scale")
        ax.set_title(
            f"{case}: {mc[case].translation_norm.shape[0]} noise seeds (thin), noise-free (black)",
            fontsize=10,
        )
    it = mc["unstable"].outcome_iteration
    div = np.array([o is Outcome.DIVERGED for o in mc["unstable"].outcomes])
    axes[1].hist(it[div], bins=20, color=fg.UNSTABLE, alpha=0.8, label="σ = 1 px seeds")
    clean_it = un["clean"]["outcome_iteration"]
    axes[1].axvline(clean_it, color="k", lw=1.5, label=f"noise-free: {clean_it}")
    axes[1].set_ylabel("seeds (unstable case)")
    axes[1].set_title("iteration at which each seed diverged", fontsize=10)
    axes[1].legend(fontsize=9)
    fe = mc["unstable"].feature_error_px
    axes[3].semilogy(fe.T, color=fg.UNSTABLE, lw=0.5, alpha=0.35)
    axes[3].semilogy(runs["unstable_clean"].feature_error_px, "k", lw=1.5)
    axes[3].set_ylabel("‖p − p*‖ (px), log scale")
    axes[3].set_title("unstable: image error of every seed", fontsize=10)
    for ax in axes:
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)


def _mc_title(res: dict) -> str:
    un, st = res["cases"]["unstable"], res["cases"]["stable"]
    m = un["noise_mc"]
    return (
        "unstable depths, σ = 1 px — cf. Fig. 4, shown as the distribution over "
        f"{m['runs']} noise seeds (no seed picked): {m['counts'].get('diverged', 0)} diverge "
        f"(median iteration {m['diverged_iteration_median']}; noise-free "
        f"{un['clean']['outcome_iteration']}), {m['counts'].get('iteration_cap', 0)} reach the "
        f"{res['settings']['criteria']['max_iterations']}-iteration cap.\nNoise seeds "
        f"{res['settings']['seed'] + 1000}…{res['settings']['seed'] + 999 + m['runs']}; the single "
        f"run with seed {res['settings']['seed']}: {un['noise']['outcome']} at iteration "
        f"{un['noise']['outcome_iteration']}. Stable depths with σ = 1 px: "
        + ", ".join(f"{v} {k}" for k, v in st["noise_mc"]["counts"].items())
    )


def plot_figure(res: dict, runs: dict, mc: dict, path: Path, seed: int) -> Path:
    """Figs. 3–4: three single runs (stable / unstable noise-free, stable with noise, seed
    ``seed``) and the noisy unstable case as the distribution over the Monte-Carlo seeds."""
    from scenarios.core import palette as fg

    fg.style()
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(18, 16), layout="constrained")
    rows = fig.subfigures(4, 1, hspace=0.03)
    titles = {
        "stable_clean": "stable depths (ẑ = 0.88 m), no noise",
        "unstable_clean": "unstable depths (ẑ = 0.91 m), no noise — cf. Fig. 3",
        "stable_noise": f"stable depths, σ = 1 px (noise seed {seed})",
    }
    for row, key in zip(rows, titles):
        r = runs[key]
        end = r.outcome.value if r.outcome else "-"
        row.suptitle(f"{titles[key]}: {end} at iteration {r.outcome_iteration}", x=0.01, ha="left")
        pc.plot_run(row.subplots(1, 4), r, "")
    rows[3].suptitle(_mc_title(res), x=0.01, ha="left", fontsize=12)
    _mc_panels(rows[3].subplots(1, 4), res, runs, mc)
    return fg.save(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig3_4"))
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    ap.add_argument("--mc", type=positive_int, default=64, help="noise seeds in the Monte-Carlo")
    ap.add_argument("--max-iterations", type=positive_int, default=pc.MAX_ITERATIONS)
    ap.add_argument("--no-rrd", action="store_true")
    args = ap.parse_args(argv)
    res = run_all(args.seed, args.mc, args.max_iterations)
    runs, mc, scenes = res.pop("_runs"), res.pop("_mc"), res.pop("_scenes")
    png = plot_figure(res, runs, mc, args.out / "fig3_4_free_camera.png", args.seed)
    if not args.no_rrd:
        for key, r in runs.items():
            pc.log_run_rrd(r, args.out / f"{key}.rrd", key, scenes[key.split("_")[0]])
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
    print(f"wrote {png}" + ("" if args.no_rrd else f" and one .rrd per run in {args.out}"))
    return 0
