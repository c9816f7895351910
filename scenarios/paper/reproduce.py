"""Run every paper-reproduction scenario, write every figure (Figs. 1–4) and print the
claims table; with ``--readme`` also rewrite its generated block (docs/reproduction.md).

Figures (under --out): fig1/fig1_planar_maps.png, fig1_search/example_*.png,
fig2/fig2_three_points.png, fig2/fig2_four_points.png, fig3_4/fig3_4_free_camera.png and one
.rrd per free-camera run (fig3_4/*.rrd, the project's one recorder and layout); the JSON of
each script beside them. Without ``--readme`` no tracked file is touched. The block is
replaced through scenarios/readme_blocks (the page is re-read right before writing). Every
number in the block comes from this run.
The rows of :func:`cheap_rows` (analysis at s* and the Fig. 1 hand layouts: deterministic,
well under a second) are what tests/test_reproduction.py regenerates to check that the
README is not stale; the other rows take tens of seconds and the speed line is a timing.

    uv run scenarios/reproduce_paper.py --out out/reproduction
"""

from __future__ import annotations

import argparse
from pathlib import Path

from controllers.paper import load_paper_layout
from controllers.stability import predict
from scenarios.bench import analysis as bench_analysis
from scenarios.core import readme_blocks
from scenarios.core.jsonio import write_json
from scenarios.core.progress import progress
from scenarios.paper import (
    fig1_planar_maps,
    fig2_plots,
    fig2_sufficient_regions,
    fig3_4_free_camera,
    intrinsics_claim,
)
from scenarios.paper import layout_search as fig1_layout_search

BLOCK = "reproduction"
SCRIPT = "scenarios/reproduce_paper.py"


def _yn(b) -> str:
    return "yes" if b else "**no**"


def _row(*cells: str) -> str:
    return f"| {' | '.join(cells)} |"


def cheap_rows(out: Path | None = None) -> list[str]:
    """Deterministic rows that take well under a second: the analysis at s* of the paper's
    two cases and the four Fig. 1 statements on the hand-chosen layouts (0.5° maps)."""
    layout = load_paper_layout()
    vs = predict(layout.s_star, layout.stable.z, layout.stable.z_hat)
    vu = predict(layout.s_star, layout.unstable.z, layout.unstable.z_hat)
    f1 = fig1_planar_maps.run_all(0.5)
    maps = f1.pop("_maps")
    if out is not None:
        write_json(out / "fig1" / "fig1_planar_maps.json", f1)
        FIGURES.append(
            fig1_planar_maps.plot_maps(
                fig1_planar_maps.POINTS,
                maps,
                f1,
                out / "fig1" / "fig1_planar_maps.png",
                "hand-chosen layouts",
            )
        )
    L, c, sc = f1["layouts"], f1["claims"], vs.sufficient
    cmd1 = "`uv run scenarios/paper_figure.py fig1`"
    ci = c["interior_point_changes_little"]
    cr = c["sixteen_points_enlarge_but_red_remains"]
    return [
        _row(
            "stable case: sufficient condition, uniform δ bound (eq. 12)",
            "δ < 0.06, condition verified",
            f"Σμ\\|δ\\| = {sc.margin:.3f} < 1, δ bound {sc.delta_bound:.4f}, "
            f"max \\|δ_i\\| {abs(sc.delta).max():.4f}, j = {sc.j + 1}",
            f"{_yn(sc.holds)} (bound {sc.delta_bound:.3f} vs 0.06)",
            "`uv run scenarios/paper_figure.py find_layout`",
        ),
        _row(
            "unstable case: one positive eigenvalue, sufficient condition fails",
            "one eigenvalue > 0",
            f"{vu.n_unstable} positive (λ+ = {vu.max_real:+.4f}), Σμ\\|δ\\| = "
            f"{vu.sufficient.margin:.3f}",
            _yn(vu.n_unstable == 1 and not vu.sufficient.holds),
            "`uv run scenarios/paper_figure.py find_layout`",
        ),
        _row(
            "Fig. 1 (hand layout): interior 4th point changes the map only slightly",
            "slight change",
            f"{100 * ci['cells_changed_fraction']:.1f} % of cells change "
            f"(stable {100 * L['a_3']['stable']:.1f} → {100 * L['c_4']['stable']:.1f} %)",
            _yn(ci["holds"]) + f" ('slightly' = < {100 * ci['threshold']:.0f} % of the cells, "
            "set for the random-layout search after this hand layout was seen: weigh it so)",
            cmd1,
        ),
        _row(
            "Fig. 1 (hand layout): 8 points shrink the stable region",
            "reduced",
            f"stable {100 * L['c_4']['stable']:.1f} % (4 pts) → {100 * L['e_8']['stable']:.1f} %",
            _yn(c["eight_points_shrink_stable"]["holds"]),
            cmd1,
        ),
        _row(
            "Fig. 1 (hand layout): n̂ = (0, 0, 1) unstable for 8 points",
            "unstable",
            L["e_8"]["fronto_parallel_guess"],
            _yn(c["fronto_parallel_unstable_8"]["holds"]),
            cmd1,
        ),
        _row(
            "Fig. 1 (hand layout): 16 spread points enlarge it, red region remains",
            "larger, red remains",
            f"stable {100 * L['e_8']['stable']:.1f} % (8 pts) → {100 * L['g_16']['stable']:.1f} %"
            f", unstable {100 * L['g_16']['unstable']:.1f} %",
            _yn(cr["holds"]) + f" (red ≥ {100 * cr['threshold']:.0f} % of the cells)",
            cmd1,
        ),
    ]


_STATEMENT_TEXT = {
    "interior_point_changes_little": ("interior 4th point changes the map < 10 %", "slight"),
    "eight_points_shrink_stable": ("8 points shrink the stable region vs 4", "reduced"),
    "fronto_parallel_unstable_8": ("n̂ = (0, 0, 1) unstable with 8 points", "unstable"),
    "sixteen_points_enlarge_but_red_remains": (
        "16 spread points enlarge it vs 8, red ≥ 5 % remains",
        "larger, red remains",
    ),
}


def search_rows(out: Path) -> list[str]:
    """Fig. 1 statements over random layouts (scenarios/paper_figure.py layout_search)."""
    r = fig1_layout_search.run_all()
    FIGURES.extend(fig1_layout_search.plot_examples(r, r.pop("_layouts"), out / "fig1_search"))
    write_json(out / "fig1_search" / "fig1_layout_search.json", r)
    n = r["n_samples"]
    cmd = "`uv run scenarios/paper_figure.py layout_search`"
    rows = []
    for key, (text, paper) in _STATEMENT_TEXT.items():
        f = r["fraction_holds"][key]
        se = (f * (1 - f) / n) ** 0.5
        ex = r["examples"][key]
        rows.append(
            _row(
                f"Fig. 1 (random layouts): {text}",
                paper,
                f"holds in {100 * f:.1f} ± {100 * se:.1f} % of {n} seeded reasonable layouts "
                f"(2° maps); first example: sample {ex}",
                "for some layouts only" if 0 < f < 0.5 else ("mostly" if f >= 0.5 else "**no**"),
                cmd,
            )
        )
    fa = r["fraction_all_hold"]
    rows.append(
        _row(
            "Fig. 1 (random layouts): all four statements for one nested layout",
            "(a)–(h)",
            f"{100 * fa:.1f} % of {n} layouts; first: sample {r['examples']['all']} "
            "(`fig1_search/example_all.png` under --out, maps at 0.5°)",
            "rare" if fa > 0 else "**no**",
            cmd,
        )
    )
    return rows


def fig2_rows(out: Path) -> list[str]:
    """Fig. 2: μ of the paper vs the rank bound, the search, the exact/sufficient ratios."""
    r = fig2_sufficient_regions.run_all()
    FIGURES.extend(fig2_plots.plot_regions(r, out / "fig2"))
    r.pop("_regions")
    r.pop("_layouts")
    write_json(out / "fig2" / "fig2_sufficient_regions.json", r)
    L, b, s = r["layouts"], r["bound"], r["search"]
    cmd = "`uv run scenarios/paper_figure.py fig2`"

    def mus(key):
        return ", ".join(f"{m:.4f}" for m in L[key]["mu_others"])

    def rec(key):
        return ", ".join(f"{m:.4f}" for m in L[key]["reciprocal_mu_others"])

    def ratio(key, name):
        v = L[key][name]
        return ("" if L[key]["bounded"] else "≥ ") + f"{v:.3g}"

    return [
        _row(
            "Fig. 2(a): μ of 3 points",
            "μ1 = 0.1861, μ2 = 0.2188",
            f"impossible as μ_i = ‖Â_i^\\\\Â_i‖ of eq. (11): rank P_j ≤ 2 ⇒ Σ_(i≠j) μ_i ≥ 1 "
            f"(min over {b['n3']['samples']} random layouts {b['n3']['min_sum_mu_others']:.3f}; "
            f"paper's sum {b['paper_sum_3']:.4f}). Hand layout μ = {mus('hand_3')}; seeded "
            f"search (uniform Ẑ) gives 1/μ = {rec('search_3')} (μ = {mus('search_3')})",
            "**no** as μ; yes as 1/μ (the polygon's half-axes)",
            cmd,
        ),
        _row(
            "Fig. 2(b): μ of 4 points (4th off the plane)",
            "0.1861, 0.2188, 0.2235 (μ1, μ2 unchanged)",
            f"Σ_(i≠j) μ_i ≥ 1 again (min {b['n4']['min_sum_mu_others']:.3f}; paper "
            f"{b['paper_sum_4']:.4f}). Hand μ = {mus('hand_4')}; joint search (same 3 points "
            f"+ a 4th) 1/μ = {rec('search_4')}, residual {s['mismatch4']:.3f} (Σ\\|log\\|): "
            "the 4th point changes μ1, μ2",
            "**no** (not even as 1/μ, within the search)",
            cmd,
        ),
        _row(
            "Fig. 2: the sufficient region is conservative",
            "polytope inside the exact region",
            f"exact/sufficient area: hand {ratio('hand_3', 'area_ratio')}, search "
            f"{ratio('search_3', 'area_ratio')}; volume (4 points): hand "
            f"{ratio('hand_4', 'volume_ratio')}, search {ratio('search_4', 'volume_ratio')} "
            "(≥: exact region unbounded)",
            _yn(all(v["sufficient_inside_exact"] for v in L.values()))
            + " (polytope ⊂ exact region in all four)",
            cmd,
        ),
    ]


def fig3_4(out: Path) -> dict:
    """Figs. 3–4: the runs, the figure and one recording per run (under out/fig3_4)."""
    f34 = fig3_4_free_camera.run_all()
    FIGURES.extend(fig3_4_free_camera.write_outputs(f34, out / "fig3_4"))
    return f34


#: every figure (and recording) this run wrote, in order (said at the end)
FIGURES: list[Path] = []


def build_body(out: Path) -> str:
    stages = progress(total=6, desc="reproduction", unit="stage")
    rows0 = cheap_rows(out)
    stages.update()
    f34 = fig3_4(out)
    stages.update()
    ic = intrinsics_claim.run_all()
    write_json(out / "intrinsics_claim.json", ic)
    stages.update()
    rows_f2 = fig2_rows(out)
    stages.update()
    rows_s = search_rows(out)
    stages.update()
    b = bench_analysis.run_all()
    write_json(out / "bench_analysis.json", b)
    stages.update()
    stages.close()
    rows_f34 = free_camera_rows(f34, ic)
    return assemble(rows0, rows_f34, rows_s, rows_f2, b, f34["settings"])


def free_camera_rows(f34: dict, ic: dict) -> list[str]:
    """The claims table's rows of Figs. 3–4 and of the intrinsics claim."""
    st, un = f34["cases"]["stable"], f34["cases"]["unstable"]
    sc, uc = st["clean"], un["clean"]
    lam_dt = f34["settings"]["lambda"] * f34["settings"]["dt"]
    sigma = f"{f34['settings']['noise_px']:g}"
    return [
        _row(
            "stable case converges (free camera)",
            "stable",
            f"{sc['outcome']} at iteration {sc['outcome_iteration']}, "
            f"final {sc['feature_error_px']['final']:.3g} px",
            _yn(sc["outcome"] == "converged"),
            "`uv run scenarios/paper_figure.py fig3_4`",
        ),
        _row(
            "unstable case first looks stable, then errors grow (Fig. 3)",
            "growth after ~200 iterations",
            f"min {uc['feature_error_px']['min']:.3g} px at iteration "
            f"{uc['feature_error_px']['min_iteration']}, {uc['outcome']} at "
            f"{uc['outcome_iteration']} (‖t‖ {uc['final_translation_error_mm']:.0f} mm)",
            f"yes (time scale set by λΔt = {lam_dt:.2f}: divergence ∝ 1/(λΔt·λ+))",
            "`uv run scenarios/paper_figure.py fig3_4`",
        ),
        _row(
            f"σ = {sigma} px noise accelerates divergence (Fig. 4)",
            "diverges sooner",
            f"{un['noise_mc']['runs']} seeds: {100 * un['noise_mc']['diverged_fraction']:.0f} % "
            f"diverge (median iteration {un['noise_mc']['diverged_iteration_median']}), "
            f"{100 * un['noise_mc']['diverged_before_clean_fraction']:.0f} % before the "
            f"noise-free run; stable case with noise: "
            f"{100 * st['noise_mc']['diverged_fraction']:.0f} % diverge",
            "in distribution (not for every seed)",
            "`uv run scenarios/paper_figure.py fig3_4`",
        ),
        _row(
            "10 % intrinsics error destabilizes the stable case",
            "not stable any more",
            f"{ic['n_unstable']} of {ic['n_combinations']} ±10 % (fx, fy, cx, cy) combinations "
            f"unstable; worst max Re eig {ic['worst']['max_real']:+.3f}; none up to 50 % along "
            "single/all-parameter directions"
            if not any(ic["threshold_eps"].values())
            else f"{ic['n_unstable']} of {ic['n_combinations']} unstable",
            _yn(ic["n_unstable"] > 0),
            "`uv run scenarios/paper_figure.py intrinsics`",
        ),
    ]


def _vector(values, unit: str) -> str:
    """(−1, −1, −1) with the typographic minus, each value with its unit."""
    return "(" + ", ".join(f"{v:g}{unit}".replace("-", "−") for v in values) + ")"


def settings_text(settings: dict) -> str:
    """The settings sentence of the block, from the free-camera runs' ``settings`` (read from
    the case files by scenarios.paper.common.settings)."""
    t0 = _vector((1e3 * v for v in settings["t0_m"]), "")
    r0 = _vector((round(v, 9) for v in settings["r0_deg"]), "°")
    return (
        f"Settings: λ = {settings['lambda']:g} s⁻¹, Δt = {settings['dt']:g} s, t0 = {t0} mm, "
        f"θu0 = {r0}."
    )


def assemble(rows0, rows_f34, rows_s, rows_f2, b: dict, settings: dict) -> str:
    """The block: the settings (of the free-camera runs, ``settings``), the claims table in
    the paper's order, the speed line."""
    lines = [
        "",
        "## Reproduction of the paper (free-flying camera, exact projection)",
        "",
        "Layout: `assets/paper_layout.json` (seeded search). Fig. 1: hand-chosen layouts in "
        "`scenarios/paper_figure.py fig1` (the paper's figures are lost; the hand verdicts hold "
        "for those layouts only) and a seeded search over random reasonable layouts in "
        "`scenarios/paper_figure.py layout_search`. Fig. 2: `scenarios/paper_figure.py fig2` "
        "(hand layouts and a seeded search). " + settings_text(settings),
        "",
        "| claim | paper | this project | holds? | command |",
        "|---|---|---|---|---|",
        rows0[0],
        *rows_f34[:1],
        rows0[1],
        *rows_f34[1:],
        *rows0[2:],
        *rows_s,
        *rows_f2,
        "",
        f"Speed (`uv run scenarios/bench.py analysis`, a timing: varies run to run): 16-point "
        f"361×361 map {b['map_vectorized_s']:.3f} s vectorized vs "
        f"{b['map_loop_extrapolated_s']:.1f} s per-cell "
        f"loop (extrapolated from {b['map_loop_sampled_cells']} cells): "
        f"{b['map_speedup']:.0f}×; free camera "
        f"{b['free_camera_us_per_iteration']['clean']['us']:.0f} µs/iteration (6 points); batch "
        f"{b['batch_us_per_run_iteration']:.1f} µs per run-iteration.",
        "",
        "Regenerate: `uv run scenarios/reproduce_paper.py --readme` (figures under "
        "`out/reproduction/`).",
        "",
    ]
    return "\n".join(lines)


def publish(body: str, readme: bool, page: Path | None = None) -> Path | None:
    """Write the block into its page (docs/reproduction.md, or ``page``) only when ``readme``;
    the page written, or None."""
    if not readme:
        return None
    page = readme_blocks.page(BLOCK) if page is None else page
    readme_blocks.write_block(BLOCK, SCRIPT, body, readme=page)
    return page


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/reproduction"))
    ap.add_argument(
        "--readme",
        action="store_true",
        help="also rewrite the generated block of docs/reproduction.md (default: touch nothing)",
    )
    args = ap.parse_args(argv)
    FIGURES.clear()
    body = build_body(args.out)
    print(body)
    page = publish(body, args.readme)
    if page is not None:
        print(f"rewrote the block {BLOCK!r} of {page}")
    print("figures and recordings written:")
    for p in FIGURES:
        print(f"  {p}")
    return 0
