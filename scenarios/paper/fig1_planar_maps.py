"""Fig. 1 of the paper: stability regions over the estimated plane normal n̂(θ̂, φ̂).

Image 500×500 px with K = [[500, 0, 250], [0, 500, 250], [0, 0, 1]] (scenarios.paper.common
.K500: the paper gives no intrinsics, a 53° field of view, chosen). True plane
n = n(0, π/6) ≈ (0.5, 0, 0.866), d = 1 m.
Layouts (pixels, chosen to resemble the numbering visible in the extracted figure ticks):
(a) points 1–3 (a triangle), (c) + point 4 inside the triangle, (e) + points 5–8,
(g) + points 9–16 spread over the image. Grid: θ̂, φ̂ ∈ [−90°, 90°] at ``--step`` degrees.

    uv run scenarios/paper_figure.py fig1 --out out/fig1
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from controllers.depth import plane_normal
from controllers.maps import cell_of, map_fractions, planar_stability_map
from scenarios.core.cli import OneLineParser, out_dir, positive_float
from scenarios.core.jsonio import write_json
from scenarios.paper.common import K500

N_TRUE = plane_normal(0.0, math.pi / 6)
D_TRUE = 1.0
POINTS = np.array(
    [
        [120, 100],  # 1
        [380, 150],  # 2
        [220, 260],  # 3
        [240, 170],  # 4 (inside triangle 1-2-3)
        [330, 230],  # 5
        [420, 50],  # 6
        [330, 450],  # 7
        [80, 380],  # 8
        [60, 440],  # 9
        [450, 380],  # 10
        [300, 180],  # 11
        [150, 180],  # 12
        [440, 260],  # 13
        [200, 330],  # 14
        [320, 320],  # 15
        [40, 220],  # 16
    ],
    dtype=float,
)
LAYOUTS = {"a_3": 3, "c_4": 4, "e_8": 8, "g_16": 16}


def grids(step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    g = np.radians(np.arange(-90.0, 90.0 + 1e-9, step_deg))
    return g, g


#: thresholds of the paper's Fig. 1 statements, fixed before the random-layout search was run
#: (but after the hand layouts had been seen):
#: "only slightly modifies" = fewer than CHANGE_SLIGHT of the cells change class (3 → 4 points);
#: "an important red region" remains = at least RED_IMPORTANT of the cells unstable (16 points).
CHANGE_SLIGHT = 0.10
RED_IMPORTANT = 0.05


def fronto_parallel_verdict(points: np.ndarray) -> str:
    """'stable' / 'unstable' / 'discarded' for the guess n̂ = (0, 0, 1) (θ̂ = φ̂ = 0), exactly."""
    g = planar_stability_map(points, K500, N_TRUE, D_TRUE, np.zeros(1), np.zeros(1))
    return ("stable", "unstable", "discarded")[int(g[0, 0])]


def maps_for(points: np.ndarray, step_deg: float) -> dict[str, np.ndarray]:
    """The four maps (a_3, c_4, e_8, g_16) of the first 3, 4, 8, 16 points of ``points``."""
    th, ph = grids(step_deg)
    return {
        name: planar_stability_map(points[:k], K500, N_TRUE, D_TRUE, th, ph)
        for name, k in LAYOUTS.items()
    }


def claims(maps: dict[str, np.ndarray], fronto_8: str) -> dict:
    """The paper's four Fig. 1 statements (section IV-A) evaluated on the four maps."""
    f = {k: map_fractions(g) for k, g in maps.items()}
    diff = float(np.mean(maps["a_3"] != maps["c_4"]))
    return {
        "interior_point_changes_little": {
            "cells_changed_fraction": diff,
            "threshold": CHANGE_SLIGHT,
            "holds": diff < CHANGE_SLIGHT,
        },
        "eight_points_shrink_stable": {
            "stable_4": f["c_4"]["stable"],
            "stable_8": f["e_8"]["stable"],
            "holds": f["e_8"]["stable"] < f["c_4"]["stable"],
        },
        "fronto_parallel_unstable_8": {"value": fronto_8, "holds": fronto_8 == "unstable"},
        "sixteen_points_enlarge_but_red_remains": {
            "stable_8": f["e_8"]["stable"],
            "stable_16": f["g_16"]["stable"],
            "unstable_16": f["g_16"]["unstable"],
            "threshold": RED_IMPORTANT,
            "holds": f["g_16"]["stable"] > f["e_8"]["stable"]
            and f["g_16"]["unstable"] >= RED_IMPORTANT,
        },
    }


def run_all(step_deg: float = 0.5, points: np.ndarray = POINTS) -> dict:
    th, ph = grids(step_deg)
    maps, out = {}, {"grid_step_deg": step_deg, "K": K500, "n_true": N_TRUE, "layouts": {}}
    for name, k in LAYOUTS.items():
        t = time.perf_counter()
        g = planar_stability_map(points[:k], K500, N_TRUE, D_TRUE, th, ph)
        el = time.perf_counter() - t
        maps[name] = g
        it, jt = cell_of(th, ph, 0.0, math.pi / 6)
        out["layouts"][name] = {
            "points": points[:k],
            **map_fractions(g),
            "fronto_parallel_guess": fronto_parallel_verdict(points[:k]),
            "true_normal_cell": int(g[it, jt]),
            "seconds": el,
        }
    out["claims"] = claims(maps, out["layouts"]["e_8"]["fronto_parallel_guess"])
    out["_maps"] = maps
    return out


def plot_maps(points: np.ndarray, maps: dict, res: dict, path: Path, suptitle: str = "") -> Path:
    """Paper-style figure: per layout the image points (left) and the map (right): θ̂
    vertical, φ̂ horizontal, in the project's colour code (scenarios.core.palette), the true normal
    (+) and the column φ̂ = 0, where n̂ = (0, 0, 1) whatever θ̂ (dashed)."""
    from matplotlib.lines import Line2D

    from scenarios.core import palette as fg

    fg.style()
    import matplotlib.pyplot as plt

    kinds = ("stable", "unstable", "discarded")
    fig, axes = plt.subplots(4, 2, figsize=(11, 20), layout="constrained")
    for row, (name, k) in enumerate(LAYOUTS.items()):
        ax = axes[row, 0]
        P = points[:k]
        ax.scatter(P[:, 0], P[:, 1], c="k", s=16)
        for i, (u, v) in enumerate(P):
            ax.annotate(str(i + 1), (u, v), textcoords="offset points", xytext=(4, 4))
        ax.set_xlim(0, 500)
        ax.set_ylim(500, 0)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title(f"({'aceg'[row]}) {k} image points")
        ax = axes[row, 1]
        ax.imshow(
            maps[name],
            cmap=fg.region_cmap(kinds),
            vmin=0,
            vmax=2,
            origin="lower",
            extent=(-90, 90, -90, 90),
            interpolation="nearest",
        )
        ax.axvline(0.0, color="k", ls="--", lw=1.2)
        ax.plot([30], [0], "k+", ms=14, mew=2.5)
        f = res["layouts"][name]
        ax.set_title(
            f"({'bdfh'[row]}) stable {100 * f['stable']:.1f} %, unstable "
            f"{100 * f['unstable']:.1f} %,\nnot physical {100 * f['discarded']:.1f} %; "
            f"n̂ = (0, 0, 1): {f['fronto_parallel_guess']}",
            fontsize=11,
        )
        ax.set_xlabel("φ̂ (deg)")
        ax.set_ylabel("θ̂ (deg)")
    extra = [
        Line2D([], [], color="k", marker="+", ls="", ms=10, mew=2, label="true n (θ = 0, φ = 30°)"),
        Line2D([], [], color="k", ls="--", label="φ̂ = 0: n̂ = (0, 0, 1) for every θ̂"),
    ]
    fg.region_legend(
        axes[0, 1], kinds, extra, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=1
    )
    if suptitle:
        fig.suptitle(suptitle)
    return fg.save(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig1"))
    ap.add_argument("--step", type=positive_float, default=0.5, help="grid step (degrees)")
    args = ap.parse_args(argv)
    res = run_all(args.step)
    maps = res.pop("_maps")
    args.out.mkdir(parents=True, exist_ok=True)
    plot_maps(POINTS, maps, res, args.out / "fig1_planar_maps.png", "hand-chosen layouts")
    write_json(args.out / "fig1_planar_maps.json", res)
    for name, f in res["layouts"].items():
        print(
            f"{name}: stable {f['stable']:.3f} unstable {f['unstable']:.3f} discarded "
            f"{f['discarded']:.3f}, n̂=(0,0,1) {f['fronto_parallel_guess']}, {f['seconds']:.2f} s"
        )
    print("claims:", res["claims"])
    return 0
