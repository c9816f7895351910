"""Figs. 3–4 of the paper: free-flying camera IBVS, stable and unstable depth sets, ± noise.

Layout: assets/paper_layout.json (scenarios/paper_figure.py find_layout). Settings (λ = 5 s⁻¹,
Δt = 0.04 s, initial displacement, outcome criteria, budget): scenarios/cases/free_paper_stable
.toml and free_paper_unstable.toml; σ = 1 px: scenarios/cases/paper_unstable_noise.toml
(scenarios/paper/common.py reads them).

Runs (single, seeded, through the one runner): stable / unstable × noise-free / σ = 1 px (seed
``--seed``), each classified by the outcome monitor, compared with the analysis' prediction
(eig Q, eq. 8). Monte-Carlo (batched, controllers.batch.servo_batch on the same scenarios):
``--mc`` noise seeds of the σ = 1 px runs for both cases, to say whether noise accelerates the
divergence in distribution, not for one lucky seed.

Writes under --out: fig3_4_free_camera.png, one .rrd per run, fig3_4_free_camera.json.

    uv run scenarios/paper_figure.py fig3_4 --out out/fig3_4
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.batch import servo_batch
from controllers.errors import ConfigurationError
from controllers.outcome import DEPARTURE_FACTOR, Outcome, departure_iteration
from scenarios.core.cli import OneLineParser, nonnegative_int, out_dir, positive_int
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc

#: the runner's summary entries kept per single run in the JSON
SUMMARY_KEYS = (
    "outcome",
    "outcome_iteration",
    "reason",
    "iterations",
    "prediction_agrees",
    "feature_error_px",
    "departure_iteration",
    "final_translation_error_mm",
    "final_rotation_error_deg",
    "final_twist_norm",
)


def run_all(seed: int = 0, mc: int = 64, max_iterations: int | None = None) -> dict:
    """Every number of this scenario (the runs themselves under the key ``_runs``, their
    scenarios under ``_scenarios``, the Monte-Carlo batches under ``_mc``);
    ``max_iterations`` None: the case files' budget."""
    noise_px = pc.fig4_noise_px()
    base = pc.free_paper("stable")
    steps = base.steps if max_iterations is None else int(max_iterations)
    settings = pc.settings(base, steps)
    if pc.settings(pc.free_paper("unstable"), steps) != settings:
        raise ConfigurationError(
            "free_paper_stable.toml and free_paper_unstable.toml must share the loop settings "
            "(the figure compares the two depth sets under one setting)"
        )
    out: dict = {
        "settings": {
            **settings,
            "noise_px": noise_px,
            "seed": seed,
            "departure_factor": DEPARTURE_FACTOR,
        },
        "cases": {},
        "_runs": {},
        "_mc": {},
        "_scenarios": {},
    }
    for case in pc.CASES:
        entry: dict = {}
        for noise in (0.0, noise_px):
            key = f"{case}_{'noise' if noise else 'clean'}"
            scn = pc.free_paper(case, name=key, noise_px=noise, steps=steps)
            t = time.perf_counter()
            res = run(scn, RunOptions(seed=seed))
            el = time.perf_counter() - t
            if noise == 0.0:
                entry["predicted"] = res.prediction.to_dict()
            entry["noise" if noise else "clean"] = {
                **{k: res.summary[k] for k in SUMMARY_KEYS},
                "seconds": el,  # the whole run: set-up, loop, summary
                "us_per_iteration": 1e3 * res.result.timings["loop_ms_per_step"],  # the loop's
            }
            out["_runs"][key], out["_scenarios"][key] = res, scn
        entry["noise_mc"], out["_mc"][case] = monte_carlo(
            pc.free_paper(case, steps=steps), mc, noise_px, seed + 1000, entry["clean"]
        )
        out["cases"][case] = entry
    return out


def monte_carlo(scn, runs: int, noise_px: float, seed0: int, clean: dict):
    """``runs`` σ = ``noise_px`` servos of ``scn`` at once (seeds seed0 …), beside the
    noise-free run's summary ``clean``: (their numbers, the batch result)."""
    X, z_hat_star, T0 = pc.batch_problem(scn)
    t = time.perf_counter()
    res = servo_batch(
        X,
        np.tile(z_hat_star, (runs, 1)),
        T0,
        **pc.batch_settings(scn),
        noise_px=noise_px,
        seeds=seed0 + np.arange(runs),
        check_every=100,
        keep_series=True,
    )
    el = time.perf_counter() - t
    div = np.array([o is Outcome.DIVERGED for o in res.outcomes])
    it = res.outcome_iteration[div]
    tn = res.translation_norm
    dep = departure_iteration(tn, DEPARTURE_FACTOR)
    numbers = {
        "runs": runs,
        "seeds": [seed0, seed0 + runs - 1],
        "counts": res.counts(),
        "diverged_fraction": float(div.mean()),
        "diverged_iteration_median": float(np.median(it)) if it.size else None,
        "diverged_iteration_min": int(it.min()) if it.size else None,
        "diverged_before_clean_fraction": (
            float(np.mean(div & (res.outcome_iteration < clean["outcome_iteration"])))
            if clean["outcome"] == "diverged"
            else None
        ),
        "departure_fraction": float(np.mean(dep >= 0)),
        "max_translation_mm_median": float(1e3 * np.median(np.nanmax(tn, axis=1))),
        "seconds": el,
        "run_iterations_per_second": float(res.iterations.sum() / el),
    }
    return numbers, res


def _mc_panels(axes, res: dict, runs: dict, mc: dict) -> None:
    """Row 4: the σ = 1 px runs of every Monte-Carlo seed (no seed picked), beside the
    noise-free runs: ‖t‖ of both cases, the decision iterations, ‖p − p*‖ of the unstable."""
    from scenarios.core import palette as fg

    un = res["cases"]["unstable"]
    for ax, case, colour in ((axes[0], "unstable", fg.UNSTABLE), (axes[2], "stable", fg.STABLE)):
        tn = 1e3 * mc[case].translation_norm
        ax.semilogy(tn.T, color=colour, lw=0.5, alpha=0.25)
        clean = runs[f"{case}_clean"].trace.translation_error
        ax.semilogy(1e3 * np.linalg.norm(clean, axis=1), "k", lw=1.5)
        ax.set_ylabel("‖t‖ (mm), log scale")
        ax.set_title(
            f"{case}: {mc[case].translation_norm.shape[0]} noise seeds (thin), noise-free (black)",
            fontsize=10,
        )
    it = mc["unstable"].outcome_iteration
    div = np.array([o is Outcome.DIVERGED for o in mc["unstable"].outcomes])
    sigma = f"σ = {res['settings']['noise_px']:g} px"
    axes[1].hist(it[div], bins=20, color=fg.UNSTABLE, alpha=0.8, label=f"{sigma} seeds")
    clean_it = un["clean"]["outcome_iteration"]
    axes[1].axvline(clean_it, color="k", lw=1.5, label=f"noise-free: {clean_it}")
    axes[1].set_ylabel("seeds (unstable case)")
    axes[1].set_title("iteration at which each seed diverged", fontsize=10)
    axes[1].legend(fontsize=9)
    fe = mc["unstable"].feature_error_px
    axes[3].semilogy(fe.T, color=fg.UNSTABLE, lw=0.5, alpha=0.35)
    axes[3].semilogy(runs["unstable_clean"].trace.feature_error_px, "k", lw=1.5)
    axes[3].set_ylabel("‖p − p*‖ (px), log scale")
    axes[3].set_title("unstable: image error of every seed", fontsize=10)
    for ax in axes:
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)


def _mc_title(res: dict) -> str:
    un, st = res["cases"]["unstable"], res["cases"]["stable"]
    m, sigma = un["noise_mc"], f"σ = {res['settings']['noise_px']:g} px"
    return (
        f"unstable depths, {sigma} — cf. Fig. 4, shown as the distribution over "
        f"{m['runs']} noise seeds (no seed picked): {m['counts'].get('diverged', 0)} diverge "
        f"(median iteration {m['diverged_iteration_median']}; noise-free "
        f"{un['clean']['outcome_iteration']}), {m['counts'].get('iteration_cap', 0)} reach the "
        f"{res['settings']['criteria']['max_iterations']}-iteration cap.\nNoise seeds "
        f"{m['seeds'][0]}…{m['seeds'][1]}; the single run with seed {res['settings']['seed']}: "
        f"{un['noise']['outcome']} at iteration {un['noise']['outcome_iteration']}. Stable "
        f"depths with {sigma}: "
        + ", ".join(f"{v} {k}" for k, v in st["noise_mc"]["counts"].items())
    )


def plot_figure(res: dict, runs: dict, mc: dict, path: Path) -> Path:
    """Figs. 3–4: three single runs (stable / unstable noise-free, stable with noise) and the
    noisy unstable case as the distribution over the Monte-Carlo seeds. ``runs``: the
    runner's results by key (``stable_clean``, ...), ``mc``: the batches by case."""
    from scenarios.core import palette as fg

    fg.style()
    import matplotlib.pyplot as plt

    def depths(key: str) -> str:
        zh = np.unique(np.round(runs[key].result.setup.z_hat_star, 3))
        return f"ẑ = {zh[0]:g} m" if zh.size == 1 else "ẑ per point"

    fig = plt.figure(figsize=(18, 16), layout="constrained")
    rows = fig.subfigures(4, 1, hspace=0.03)
    sigma, seed = res["settings"]["noise_px"], res["settings"]["seed"]
    titles = {
        "stable_clean": f"stable depths ({depths('stable_clean')}), no noise",
        "unstable_clean": f"unstable depths ({depths('unstable_clean')}), no noise — cf. Fig. 3",
        "stable_noise": f"stable depths, σ = {sigma:g} px (noise seed {seed})",
    }
    for row, key in zip(rows, titles):
        r = runs[key]
        end = r.outcome.value if r.outcome else "-"
        row.suptitle(f"{titles[key]}: {end} at iteration {r.outcome_iteration}", x=0.01, ha="left")
        pc.plot_run(row.subplots(1, 4), r.trace, "")
    rows[3].suptitle(_mc_title(res), x=0.01, ha="left", fontsize=12)
    _mc_panels(rows[3].subplots(1, 4), res, runs, mc)
    return fg.save(fig, path)


def write_outputs(res: dict, out: Path, rrd: bool = True) -> list[Path]:
    """The figure, one recording per single run (unless not ``rrd``) and the JSON of
    :func:`run_all`'s result ``res`` (its runs are taken out of it) under ``out``: the
    figure and the recordings written."""
    from scenarios.core.jsonio import write_json

    runs, mc, scenarios = res.pop("_runs"), res.pop("_mc"), res.pop("_scenarios")
    paths = [plot_figure(res, runs, mc, out / "fig3_4_free_camera.png")]
    if rrd:
        for key, r in runs.items():
            paths.append(pc.record_run(r, scenarios[key], out / f"{key}.rrd"))
    write_json(out / "fig3_4_free_camera.json", res)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig3_4"))
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    ap.add_argument("--mc", type=positive_int, default=64, help="noise seeds in the Monte-Carlo")
    ap.add_argument(
        "--max-iterations", type=positive_int, default=None, help="default: the case files'"
    )
    ap.add_argument("--no-rrd", action="store_true")
    args = ap.parse_args(argv)
    res = run_all(args.seed, args.mc, args.max_iterations)
    paths = write_outputs(res, args.out, not args.no_rrd)
    for case, e in res["cases"].items():
        p = e["predicted"]
        print(
            f"{case}: predicted {'stable' if p['stable'] else 'unstable'} "
            f"(max Re eig Q = {p['max_real']:+.4f})"
        )
        for k in ("clean", "noise"):
            s = e[k]
            fe = s["feature_error_px"]
            print(
                f"  {k}: {s['outcome']} at {s['outcome_iteration']}, feature error min "
                f"{fe['min']:.3g} px (it {fe['min_iteration']}) final {fe['final']:.3g} px, "
                f"‖t‖ final {s['final_translation_error_mm']:.3g} mm,"
                f" departure {s['departure_iteration']}, {s['us_per_iteration']:.1f} µs/it"
            )
        print(f"  noise Monte-Carlo: {e['noise_mc']}")
    print(f"wrote {paths[0]}" + ("" if args.no_rrd else f" and one .rrd per run in {args.out}"))
    return 0
