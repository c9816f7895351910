"""Fig. 2 of the paper, drawn: the layouts and the δ-regions (exact, sufficient) of
:func:`scenarios.paper.fig2_sufficient_regions.run_all`'s result (``_regions`` and ``_layouts``
included), in the project's colour code (scenarios.core.palette).

:func:`plot_regions` writes fig2_three_points.png (3 points: the layout and the δ-plane) and
fig2_four_points.png (4 points: the layout and three δ-slices of the volume).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _draw_layout(ax, lay, j: int) -> None:
    """The image layout (500×500 px, v down) with each point's number and assumed depth."""
    ax.scatter(lay.pixels[:, 0], lay.pixels[:, 1], c="k", s=14)
    for i, (u, v) in enumerate(lay.pixels):
        tag = " (j)" if i == j else ""
        ax.annotate(
            f"{i + 1}{tag} Ẑ={lay.z_hat[i]:.2f}",
            (u, v),
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=10,
        )
    ax.set_xlim(0, 500)
    ax.set_ylim(500, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")


KINDS = ("unstable", "stable", "sufficient", "discarded")
DELTA_TEXT = (
    "δ_i = ψ_i − 1 with ψ_i = (Ẑ_i/Z_i) / (Ẑ_j/Z_j): the error of point i's assumed depth\n"
    "relative to that of the reference point j (δ = 0: every depth right up to one common scale)"
)


def _region_image(g1, g2, exact, suff, delta3=None) -> np.ndarray:
    """Class of each cell (index into KINDS): sufficient ⊂ stable, else unstable, and not
    physical where some δ_i ≤ −1 (ψ_i ≤ 0)."""
    G1, G2 = np.meshgrid(g1, g2, indexing="ij")
    bad = (G1 <= -1.0) | (G2 <= -1.0) | (delta3 is not None and delta3 <= -1.0)
    return np.where(suff, 2, np.where(exact, 1, np.where(bad, 3, 0))).T


def _draw_region(ax, g1, g2, exact, suff, title, lab, mu_o, delta3=None) -> None:
    """A δ-slice over the box, with an inset zoomed on the polytope (|δ_i| ≤ 1.3/μ_i) where
    "sufficient ⊂ exact" can be seen."""
    from scenarios.core import palette as fg

    img = _region_image(g1, g2, exact, suff, delta3)
    kw = dict(cmap=fg.region_cmap(KINDS), vmin=0, vmax=3, interpolation="nearest")
    ax.imshow(img, origin="lower", extent=(g1[0], g1[-1], g2[0], g2[-1]), aspect="auto", **kw)
    ax.contour(g1, g2, suff.T.astype(float), levels=[0.5], colors="w", linewidths=1.0)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel(f"δ{lab[0]}")
    ax.set_ylabel(f"δ{lab[1]}")
    ax.set_title(title, fontsize=11)
    zx, zy = 1.3 / mu_o[0], 1.3 / mu_o[1]
    if zx > 0.3 * g1[-1] and zy > 0.3 * g2[-1]:
        return  # the polytope is already large in the panel: no zoom needed
    ins = ax.inset_axes([0.56, 0.56, 0.42, 0.42])
    ins.imshow(img, origin="lower", extent=(g1[0], g1[-1], g2[0], g2[-1]), aspect="auto", **kw)
    ins.contour(g1, g2, suff.T.astype(float), levels=[0.5], colors="w", linewidths=1.0)
    ins.set_xlim(-zx, zx)
    ins.set_ylim(-zy, zy)
    ins.tick_params(labelsize=8)
    ins.set_title("zoom", fontsize=9, pad=2)
    ax.indicate_inset_zoom(ins, edgecolor="k")


def plot_regions(res: dict, out_dir: Path) -> list[Path]:
    """Both Fig. 2 figures under ``out_dir`` (see the module docstring); their paths."""
    from scenarios.core import palette as fg

    fg.style()
    import matplotlib.pyplot as plt

    regions, lays = res["_regions"], res["_layouts"]
    paths = []
    fig, axes = plt.subplots(2, 2, figsize=(12, 11.5), layout="constrained")
    for col, key in enumerate(("hand_3", "search_3")):
        r, lay = regions[key], lays[key]
        ax = axes[0, col]
        _draw_layout(ax, lay, r["j"])
        ax.set_title(f"({'ab'[col]}) {key}: 3 image points, reference j = {r['j'] + 1}")
        lab = [i + 1 for i in range(3) if i != r["j"]]
        mo = r["mu_others"]
        _draw_region(
            axes[1, col],
            *r["grid"],
            r["exact"],
            r["sufficient"],
            f"μ{lab[0]} = {mo[0]:.4f}, μ{lab[1]} = {mo[1]:.4f} (paper 0.1861, 0.2188)\n"
            f"exact / sufficient area = {'' if r['bounded'] else '≥ '}{r['area_ratio']:.2f}",
            lab,
            mo,
        )
    fig.suptitle(DELTA_TEXT, fontsize=11)
    fg.region_legend(axes[1, 1], KINDS, loc="lower left", fontsize=9)
    paths.append(fg.save(fig, out_dir / "fig2_three_points.png"))

    fig, axes = plt.subplots(2, 4, figsize=(20, 10), layout="constrained")
    for row, key in enumerate(("hand_4", "search_4")):
        r, lay = regions[key], lays[key]
        ax = axes[row, 0]
        _draw_layout(ax, lay, r["j"])
        mo = r["mu_others"]
        ax.set_title(
            f"{key}: 4 points, j = {r['j'] + 1}, μ = {', '.join(f'{m:.4f}' for m in mo)}\n"
            f"(paper 0.1861, 0.2188, 0.2235); volume ratio "
            f"{'' if r['bounded'] else '≥ '}{r['volume_ratio']:.2f}",
            fontsize=11,
        )
        lab = [i + 1 for i in range(4) if i != r["j"]]
        for c, sl in enumerate(r["slices"]):
            _draw_region(
                axes[row, c + 1],
                *r["grid"],
                sl["exact"],
                sl["sufficient"],
                f"slice δ{lab[2]} = {sl['delta3']:+.4f}",
                lab,
                mo,
                sl["delta3"],
            )
    fig.suptitle(DELTA_TEXT, fontsize=12)
    fg.region_legend(axes[0, 1], KINDS, loc="lower left", fontsize=9)
    paths.append(fg.save(fig, out_dir / "fig2_four_points.png"))
    return paths
